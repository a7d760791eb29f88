"""Discrete-action path follower with the paper's look-around and tracking-loss recovery.

Turns are open loop in time (turn_rate × elapsed): during a tracking loss the SLAM
heading is frozen, and the look-around must not depend on it either.
"""

from __future__ import annotations

import math

from recorder.agent.actions import Action
from recorder.agent.config import FollowerConfig
from replay.geometry import wrap_angle

_EPS = 1e-6
_RELAPSE_S = 1.0   # lost again within this of coming back: a relapse


def _to_segment(p, a, b) -> tuple[float, float, float]:
    """Distance from ``p`` to the segment a-b, the nearest point's fraction along it, and its
    length."""
    dx, dy = float(b[0]) - float(a[0]), float(b[1]) - float(a[1])
    ll = dx * dx + dy * dy
    u = 0.0 if ll <= 0.0 else ((p[0] - a[0]) * dx + (p[1] - a[1]) * dy) / ll
    w = min(max(u, 0.0), 1.0)
    return math.hypot(a[0] + w * dx - p[0], a[1] + w * dy - p[1]), u, math.sqrt(ll)


def along_path(path, p) -> tuple[float, float]:
    """The distance from ``p`` to the polyline ``path`` and the arc length from the path's start
    to the nearest point on it."""
    best, s = (math.inf, 0.0), 0.0
    for a, b in zip(path[:-1], path[1:]):
        d, u, ll = _to_segment(p, a, b)
        if d < best[0]:
            best = (d, s + min(max(u, 0.0), 1.0) * ll)
        s += ll
    return best


def steering_point(path, xy: tuple[float, float], tol: float) -> tuple[float, float] | None:
    """The path point the follower turns toward: the first after the start farther than ``tol``
    from the robot (None: the path's end is reached).  The orientation cost measures its turn
    to the same point, so that turning toward the chosen goal lowers that goal's cost."""
    for p in path[1:]:
        if math.hypot(p[0] - xy[0], p[1] - xy[1]) > tol:
            return float(p[0]), float(p[1])
    return None


class PathFollower:
    """Turns toward the next path point, or goes forward when facing it (paper, "Path Follower").

    Modes: ``look_around`` (turn 360° left at the start), ``follow``, ``recovery``
    (while SLAM is lost: 180° left, forward ``recovery_forward`` s, 180° left, again…),
    ``refresh`` (the explorer's recovery when no frontier is reachable: one 360° turn in
    place to refresh the map, :meth:`refresh`).

    Args:
        cfg: follower configuration.
        turn_rate: the robot's turning speed (rad/s).
    """

    def __init__(self, cfg: FollowerConfig | None = None, turn_rate: float = math.radians(30.0)):
        self.cfg = cfg or FollowerConfig()
        self.turn_rate = float(turn_rate)
        self.mode = "look_around" if self.cfg.look_around else "follow"
        self.arrived = False            # the last follow step found the path's end reached
        self._look_until: float | None = None
        self._look_left = 2.0 * math.pi / self.turn_rate
        self._phase = 0
        self._phase_start = 0.0
        self._resume = self.mode
        self._turn_to: tuple[float, float] | None = None  # the target of the turn in place under way
        self._turn_goal: tuple[float, float] = (0.0, 0.0)  # the end of the path it was taken from
        self._facing = False  # the heading toward _turn_to was reached: driving to it (see _follow)
        self._refresh_until: float | None = None
        # path points reached on the way to the current goal (see _follow)
        self._reached: list[tuple[float, float]] = []
        self._reached_goal: tuple[float, float] | None = None
        # (x, y, heading) where tracking was lost during a turn in place (see _turn_way)
        self._lost_turns: list[tuple[float, float, float]] = []
        self._last_action = Action.STAY
        self._last_ok_yaw = 0.0
        # relapses: tracking lost again within _RELAPSE_S of coming back (see step)
        self._back_at: float | None = None    # when tracking last came back (None: lost now)
        self._lost = False
        self._relapses = 0
        self._full_until: float | None = None  # a recovery that runs to its end, until then
        self._last_t: float | None = None
        # turn reversals tick after tick, and the direction kept once they reach the limit
        self._reversals = 0
        self._kept_turn: Action | None = None

    def refresh(self, t: float) -> None:
        """Start a 360° turn in place at ``t`` (move_base's rotate recovery)."""
        self._refresh_until = t + 2.0 * math.pi / self.turn_rate
        self._drop_turn()
        if self.mode == "follow":
            self.mode = "refresh"

    def end_refresh(self) -> None:
        """A goal is reachable again: the refresh turn is no longer needed."""
        self._refresh_until = None
        if self.mode == "refresh":
            self.mode = "follow"

    def _drop_turn(self) -> None:
        """Forget the turn in place under way: its target, its heading reached, its reversals."""
        self._turn_to, self._facing = None, False
        self._reversals, self._kept_turn = 0, None

    @property
    def refreshing(self) -> bool:
        return self._refresh_until is not None

    def _phases(self) -> tuple[tuple[Action, float], ...]:
        half = math.pi / self.turn_rate
        return ((Action.LEFT, half), (Action.FORWARD, self.cfg.recovery_forward), (Action.LEFT, half))

    def step(self, t: float, pose: tuple[float, float, float], tracking_ok: bool,
             path: list[tuple[float, float]] | None) -> Action:
        """The action for the control interval starting at ``t``.

        Args:
            t: time (s).
            pose: SLAM pose (x, y, yaw).
            tracking_ok: SLAM tracking state.
            path: world points from the robot to the goal; None or empty → stay.
        """
        dt, self._last_t = (t - self._last_t if self._last_t is not None else 0.0), t
        if not tracking_ok:
            turned = self._last_action if self.mode == "follow" else None
            if turned in (Action.LEFT, Action.RIGHT) and self.cfg.lost_turn_radius > 0.0:
                self._lost_turns = (self._lost_turns + [(float(pose[0]), float(pose[1]), self._last_ok_yaw)])[-16:]
            if not self._lost and self._back_at is not None and t - self._back_at < _RELAPSE_S - _EPS:
                self._relapses += 1
            self._lost, self._back_at = True, None
            self._drop_turn()
            starting = self.mode != "recovery"
            self._last_action = self._recover(t)
            if starting and 0 < self.cfg.relapse_limit <= self._relapses:
                # lost again and again as soon as it relocalises: the view it relocalises in and
                # the one the next step turns to alternate (bench31/26, SLAM with
                # RGBD/RelocPhotometric, seed 1: relocalised facing one view, lost 3° to the
                # right, where no registration succeeds, 831 times from 73.6 s to the end); the
                # paper's recovery, 180° left, forward, 180° left, is then carried out in full
                self._full_until = t + sum(d for _, d in self._phases())
                self._relapses = 0
                if turned in (Action.LEFT, Action.RIGHT) and self.cfg.lost_turn_radius > 0.0:
                    # the view it loses is one tick into the turn, not the heading the turn
                    # started from (which the lost-turn memory never counts as swept): after
                    # the recovery, that turn is taken the other way round
                    h = self._last_ok_yaw + (1.0 if turned == Action.LEFT else -1.0) * self.turn_rate * dt
                    self._lost_turns = (self._lost_turns + [(float(pose[0]), float(pose[1]), h)])[-16:]
            return self._last_action
        if self._lost:
            self._lost, self._back_at = False, t
        elif self._back_at is not None and t - self._back_at >= _RELAPSE_S - _EPS:
            self._relapses = 0
        if self.mode == "recovery" and self._full_until is not None:
            if t < self._full_until - _EPS:
                self._last_action = self._recover(t)
                return self._last_action
            self._full_until = None
        self._last_ok_yaw = float(pose[2])
        self._last_action = self._tracked(t, pose, path)
        return self._last_action

    def _tracked(self, t: float, pose, path) -> Action:
        if self.mode == "recovery":
            self.mode = self._resume
            if self.mode == "look_around":
                self._look_until = t + self._look_left
        if self.mode == "look_around":
            if self._look_until is None:
                self._look_until = t + self._look_left
            if t < self._look_until - _EPS:
                return Action.LEFT
            self.mode = "follow"
            if self._refresh_until is not None:
                self.mode = "refresh"
        if self.mode == "refresh":
            if self._refresh_until is not None and t < self._refresh_until - _EPS:
                return Action.LEFT
            self._refresh_until = None
            self.mode = "follow"
        return self._follow(pose, path)

    def _near_reached(self, p: tuple[float, float], x: float, y: float, tol: float) -> bool:
        """``p`` was reached for the current goal and lies within twice the tolerance: a step
        back, not a point still ahead (one farther back, a doorway the path returns through,
        is not skipped)."""
        return math.hypot(p[0] - x, p[1] - y) <= 2.0 * tol and self._was_reached(p)

    def _was_reached(self, p) -> bool:
        return any(math.hypot(p[0] - q[0], p[1] - q[1]) < 0.03 for q in self._reached)

    def _still_on(self, p, path, x: float, y: float, yaw: float, tol: float) -> bool:
        """A point the robot turned to and drives toward is kept while it is not behind the
        robot, the new path still passes within ``tol`` of it, and the new path's points on
        the way there lie within ``commit_deviation`` of the straight line to it: the new path
        is the same route, not one round an obstacle found in between (a vertex of the new
        path is a corner of the inflated obstacles, and a line farther from it than the
        planner's clearance margin puts the body against the obstacle).  Points within ``tol``
        of the robot or behind it are left out (from a cell in the inflation zone the path can
        start with a step back)."""
        if abs(wrap_angle(math.atan2(p[1] - y, p[0] - x) - yaw)) >= math.pi / 4.0:
            return False
        d, s = along_path(path, p)
        if d > tol:
            return False
        run = 0.0
        for a, b in zip(path[:-1], path[1:]):
            run += math.hypot(b[0] - a[0], b[1] - a[1])
            if run >= s:
                break
            off, u, _ = _to_segment(b, (x, y), p)
            if math.hypot(b[0] - x, b[1] - y) > tol and u > 0.0 and off > self.cfg.commit_deviation:
                return False
        return True

    def _recover(self, t: float) -> Action:
        phases = self._phases()
        if self.mode != "recovery":
            if self.mode == "look_around" and self._look_until is not None:
                self._look_left = max(self._look_until - t, 0.0)
            self._resume = self.mode
            self.mode = "recovery"
            self._phase, self._phase_start = 0, t
        while t - self._phase_start >= phases[self._phase][1] - _EPS:
            self._phase_start += phases[self._phase][1]
            self._phase = (self._phase + 1) % len(phases)
            if phases[self._phase][1] <= _EPS and all(d <= _EPS for _, d in phases):
                break
        return phases[self._phase][0]

    def _follow(self, pose, path) -> Action:
        """Turn toward the path's next point, or go forward when facing it.

        A turn in place keeps the point it started toward until the heading is reached
        (unless the path's goal changes or the robot gets within the tolerance of it). The
        robot does not move while it turns, but SLAM's position still moves by millimetres,
        and the planner's path from there may start with another point on the other side of
        the heading: turning toward whichever point is first then alternates left and right
        on the spot for as long as the two paths alternate.

        Once the heading is reached the robot drives to that point while the new path still
        passes within the tolerance of it with no detour (:meth:`_still_on`).  From a cell in
        the inflation zone the planner's first point flips between two near-equal routes as the
        pose moves by centimetres, and turning to each in turn after every tick forward is the
        same left-right livelock, a tick at a time (bench31/26, SLAM, seed 2, 66-77 s: turns of
        35° right and left, seven reversals in 10 s, each costing SLAM heading).
        """
        self.arrived = False
        if not path:
            self._drop_turn()
            return Action.STAY
        x, y, yaw = pose
        tol = self.cfg.waypoint_tolerance
        goal = (float(path[-1][0]), float(path[-1][1]))
        if self._reached_goal is None or math.hypot(goal[0] - self._reached_goal[0],
                                                    goal[1] - self._reached_goal[1]) > tol:
            self._reached, self._reached_goal = [], goal
        for p in path[1:-1]:
            q = (float(p[0]), float(p[1]))
            if math.hypot(q[0] - x, q[1] - y) <= tol and not self._was_reached(q):
                self._reached = (self._reached + [q])[-16:]
        target = steering_point(path, (x, y), tol)
        if target is not None and self._near_reached(target, x, y, tol):
            # a point the robot already reached for this goal, just behind it again: the planner's
            # path from a cell it must leave first (an inflated one) can start by stepping back to
            # that point, and one forward tick puts it out of the tolerance again.  Turning to it,
            # then to the point after, then back (bench31/14, oracle, seed 0, 55-87 s: 120° left,
            # 120° right, a tick forward, for 30 s, until the 10 m frontier was blacklisted) never
            # ends; the next point does.
            ahead = [(float(p[0]), float(p[1])) for p in path[1:]
                     if math.hypot(p[0] - x, p[1] - y) > tol and not self._near_reached(p, x, y, tol)]
            if ahead:
                target = ahead[0]
        if target is None:
            self._drop_turn()
            self.arrived = True
            return Action.STAY
        lock = self._turn_to
        if lock is not None and \
                math.hypot(goal[0] - self._turn_goal[0], goal[1] - self._turn_goal[1]) <= tol and \
                math.hypot(lock[0] - x, lock[1] - y) > tol and \
                (not self._facing or self._still_on(lock, path, x, y, yaw, tol)):
            target = lock
        target = (float(target[0]), float(target[1]))
        if target != lock:
            self._facing = False
        self._turn_to, self._turn_goal = target, goal
        err = wrap_angle(math.atan2(target[1] - y, target[0] - x) - yaw)
        if abs(err) < math.radians(self.cfg.heading_tolerance_deg):
            self._facing = True
            self._reversals, self._kept_turn = 0, None
            return Action.FORWARD
        if abs(err) >= math.pi / 4.0:
            self._facing = False  # a new turn toward it, not a correction on the way
        return self._keep_turning(self._turn_way(x, y, yaw, err))

    def _keep_turning(self, turn: Action) -> Action:
        """``turn``, unless it would be the ``reversal_limit``-th reversal of the turn in place
        in a row (left after right or right after left, tick after tick): then the direction
        the turn had is kept until the robot faces its target (or has no path).  Each rule
        above settles one cause of a left-right alternation, and another cause alternates all
        the same: bench31/25 (SLAM, orient, seed 0, at 08436c4) turned left and right on the
        spot from 224.0 s to the end, 159 reversals: the pose SLAM gave at each of the two
        headings sent it to the other (the lost-turn memory's 0.5 m circle and arc went in and
        out with 3 cm of position jump).  With the direction kept the robot sweeps on to the
        target's heading (360° at most), so the alternation is bounded, not merely rarer."""
        last = self._last_action
        if self._kept_turn is not None:
            return self._kept_turn
        if self.mode == "follow" and {last, turn} == {Action.LEFT, Action.RIGHT}:
            self._reversals += 1
            if 0 < self.cfg.reversal_limit <= self._reversals:
                self._kept_turn = last
                return last
        else:
            self._reversals = 0
        return turn

    def _turn_way(self, x: float, y: float, yaw: float, err: float) -> Action:
        """The short way round, unless it sweeps a heading at which tracking was lost during a
        turn near here and the long way does not.  SLAM tracking fails facing some views (a
        blank wall, a mirror-like repeat), and it relocalises partway through the recovery's
        turn; turning toward the same target the same way then lost it again at the same
        heading, every 2.4 s: bench31/29 (SLAM, seed 0) 34 losses in 110 s from 129 s, three
        reachable goals blacklisted for no progress, and bench31/19 (seed 1) 9."""
        short = Action.LEFT if err > 0 else Action.RIGHT
        near = [h for (lx, ly, h) in self._lost_turns
                if math.hypot(lx - x, ly - y) <= self.cfg.lost_turn_radius]
        if not near:
            return short
        margin = math.radians(max(self.cfg.heading_tolerance_deg, 10.0))

        def sweeps(sign: float, arc: float) -> bool:
            # a lost heading strictly inside the arc (not at its end: the target's own view)
            return any(0.0 < (sign * (h - yaw)) % (2.0 * math.pi) < arc - margin for h in near)
        if sweeps(math.copysign(1.0, err), abs(err)) and \
                not sweeps(-math.copysign(1.0, err), 2.0 * math.pi - abs(err)):
            return Action.RIGHT if short == Action.LEFT else Action.LEFT
        return short
