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
        self._refresh_until: float | None = None
        # path points reached on the way to the current goal (see _follow)
        self._reached: list[tuple[float, float]] = []
        self._reached_goal: tuple[float, float] | None = None

    def refresh(self, t: float) -> None:
        """Start a 360° turn in place at ``t`` (move_base's rotate recovery)."""
        self._refresh_until = t + 2.0 * math.pi / self.turn_rate
        self._turn_to = None
        if self.mode == "follow":
            self.mode = "refresh"

    def end_refresh(self) -> None:
        """A goal is reachable again: the refresh turn is no longer needed."""
        self._refresh_until = None
        if self.mode == "refresh":
            self.mode = "follow"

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
        if not tracking_ok:
            self._turn_to = None
            return self._recover(t)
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
        """
        self.arrived = False
        if not path:
            self._turn_to = None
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
            self._turn_to = None
            self.arrived = True
            return Action.STAY
        lock = self._turn_to
        if lock is not None and \
                math.hypot(goal[0] - self._turn_goal[0], goal[1] - self._turn_goal[1]) <= tol and \
                math.hypot(lock[0] - x, lock[1] - y) > tol:
            target = lock
        err = wrap_angle(math.atan2(target[1] - y, target[0] - x) - yaw)
        if abs(err) < math.radians(self.cfg.heading_tolerance_deg):
            self._turn_to = None
            return Action.FORWARD
        self._turn_to, self._turn_goal = (float(target[0]), float(target[1])), goal
        return Action.LEFT if err > 0 else Action.RIGHT
