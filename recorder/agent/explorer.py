"""The exploration agent: SLAM map + SLAM pose + tracking state → one action per control step.

Ties the pieces together at the paper's rates: bump detection and following every
control step (10 Hz), replanning at ``planner.frequency`` (5 Hz), frontier
re-evaluation at ``explore.planner_frequency`` (1 Hz).  Time is an argument; nothing
here reads a clock or draws a random number, so a replay reproduces every decision.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from recorder.agent.actions import Action
from recorder.agent.bump import BumpDetector
from recorder.agent.config import ExploreConfig, FollowerConfig, PlannerConfig
from recorder.agent.follower import PathFollower
from recorder.agent.frontiers import Frontier, find_frontiers, frontier_cost
from recorder.agent.mapproc import clear_disk, expand, stamp_occupied
from recorder.agent.planner import Plan, PlanningMap, make_planner
from replay.grid import OccupancyGrid

_EPS = 1e-9


@dataclass(frozen=True)
class ScoredFrontier:
    """A frontier with the cost it was ranked by (``inf``: no path; None: not evaluated,
    because its straight-line lower bound could not beat the best)."""

    frontier: Frontier
    cost: float | None


class Explorer:
    """explore_lite with the paper's enhancements, Theta* and the path follower.

    Args:
        explore: exploration configuration (a variant preset).
        planner: planner configuration.
        follower: follower configuration.
        turn_rate: the robot's turning speed (rad/s), for the follower's open-loop turns.

    After each :meth:`step` these attributes describe the agent for logging:
    ``goal`` (x, y) or None, ``frontiers`` (list of :class:`ScoredFrontier`),
    ``path`` (world points, robot → goal), ``plan`` (the last :class:`Plan`),
    ``map`` (the exploration map the planner saw), ``bump_marks``, ``blacklist``,
    ``finished`` (the last evaluation found nothing to explore) and ``mode``.
    """

    def __init__(self, explore: ExploreConfig | None = None, planner: PlannerConfig | None = None,
                 follower: FollowerConfig | None = None, turn_rate: float = math.radians(30.0)):
        self.cfg = explore or ExploreConfig()
        self.pcfg = planner or PlannerConfig()
        self.planner = make_planner(self.pcfg)
        self.follower = PathFollower(follower, turn_rate)
        self.bump = BumpDetector(self.cfg.bump_window, self.cfg.bump_min_motion, self.cfg.bump_ahead,
                                 self.cfg.bump_ttl)
        self.goal: tuple[float, float] | None = None
        self.frontiers: list[ScoredFrontier] = []
        self.path: list[tuple[float, float]] = []
        self.plan: Plan = Plan.none("not planned yet")
        self.map: OccupancyGrid | None = None
        self.blacklist: list[tuple[float, float]] = []
        self.finished = False
        self.stalled_since: float | None = None
        self._raw: OccupancyGrid | None = None
        self._pmaps: list[PlanningMap | None] = []
        self._last_action = Action.STAY
        self._next_eval = -math.inf
        self._next_plan = -math.inf
        self._progress_t = 0.0
        self._progress_d = math.inf
        self._progress_goal: tuple[float, float] | None = None

    @property
    def bump_marks(self) -> list[tuple[float, float]]:
        return self.bump.marks

    @property
    def mode(self) -> str:
        return self.follower.mode

    # -- the loop ------------------------------------------------------------------
    def step(self, grid: OccupancyGrid | None, pose: tuple[float, float, float],
             tracking_ok: bool, t: float) -> Action:
        """One control step.

        Args:
            grid: the latest SLAM map (pass the same object until SLAM publishes a new one;
                a new object triggers post-processing); None before the first map.
            pose: SLAM pose (x, y, yaw) in the map frame.
            tracking_ok: SLAM tracking state.
            t: session time (s).

        Returns:
            The action for the next control interval.
        """
        dirty = False
        if self.cfg.bump:
            dirty = self.bump.expire(t)
            if self.bump.step(t, self._last_action, pose, tracking_ok) is not None:
                dirty = True
        if grid is not None and (grid is not self._raw or dirty):
            self._raw = grid
            self._rebuild()
            self._next_plan = -math.inf
        if self.map is not None and tracking_ok:
            if t >= self._next_eval - _EPS:
                self._evaluate(pose, t)
            elif t >= self._next_plan - _EPS:
                self._replan(pose, t)
        action = self.follower.step(t, pose, tracking_ok, self.path)
        if self.follower.arrived and self.follower.mode == "follow":
            self._next_eval = -math.inf  # goal reached: choose the next frontier now
            self.goal, self.path = None, []
        self._last_action = action
        return action

    # -- pieces --------------------------------------------------------------------
    def _rebuild(self) -> None:
        g = self._raw
        if self.cfg.bump and self.bump.marks:
            g = stamp_occupied(g, self.bump.marks)
        self.map = expand(g) if self.cfg.expand else g
        # one planning map per clearance band, widest first; the tighter ones are built
        # only when a goal needs them
        self._pmaps = [None] * len(self._inflations())

    def _inflations(self) -> list[float]:
        """Planning clearances from obstacles, tried in this order: the robot's radius plus
        ``clearance``, then the radius alone.  Each is less what ``expand`` already grew the
        obstacles by (one cell of the pooled map), so the two do not add up.  Without the
        margin an any-angle path grazes the inflated corner of a door frame, and a few
        centimetres of SLAM error put the body against it; with it alone, a doorway that a
        noisy wall narrows in the SLAM map closes."""
        grown = self.map.resolution if self.cfg.expand else 0.0
        tight = max(0.0, self.pcfg.robot_radius - grown)
        wide = max(0.0, self.pcfg.robot_radius + self.pcfg.clearance - grown)
        return [wide, tight] if wide > tight else [tight]

    def _pmap(self, band: int) -> PlanningMap:
        if self._pmaps[band] is None:
            self._pmaps[band] = PlanningMap(self.map, self._inflations()[band], self.pcfg.unknown_cost)
        return self._pmaps[band]

    def _blacklisted(self, xy: tuple[float, float]) -> bool:
        r = self.cfg.blacklist_radius
        return any(abs(xy[0] - b[0]) < r and abs(xy[1] - b[1]) < r for b in self.blacklist)

    def _plan_to(self, pose, goal) -> Plan:
        """A path with the widest clearance that has one."""
        for band in range(len(self._pmaps)):
            plan = self.planner.plan(self._pmap(band), pose[:2], goal)
            if not plan.ok and plan.reason == "start in obstacle":
                # SLAM put an obstacle under the robot; the footprint cannot be occupied.
                cleared = clear_disk(self.map, pose[0], pose[1], self.pcfg.robot_radius)
                self._pmaps[band] = PlanningMap(cleared, self._inflations()[band], self.pcfg.unknown_cost)
                plan = self.planner.plan(self._pmaps[band], pose[:2], goal)
            if plan.ok:
                return plan
        return plan

    def _evaluate(self, pose, t: float, retry: bool = True) -> None:
        """Frontier re-evaluation (1 Hz): rank frontiers, pick the goal, plan to it."""
        self._next_eval = t + 1.0 / self.cfg.planner_frequency
        found = [f for f in find_frontiers(self.map, pose[:2], self.cfg.min_frontier_size)
                 if not self._blacklisted(f.centroid)]
        scored = self._score(found, pose)
        self.frontiers = scored
        ranked = sorted((s for s in scored if s.cost is not None and s.cost < math.inf),
                        key=lambda s: s.cost)  # stable: ties keep the search order
        self.finished = not found
        unreachable: list[tuple[float, float]] = []
        for s in ranked:
            goal = s.frontier.centroid
            plan = self._plan_to(pose, goal)
            if plan.ok:
                # explore_lite: unreachable goals are blacklisted; they are known to be so
                # once another goal is reachable from where the robot stands
                self.blacklist.extend(unreachable)
                unreachable = []
                if self._set_goal(goal, pose, t):
                    self._accept(plan, t)
                    return
                continue
            unreachable.append(goal)
        if found and retry and self.cfg.bump and self.bump.marks:
            # Nothing reachable although frontiers exist: the robot's own surroundings are
            # cut off, most likely by its bump marks (one ahead in a doorway it caught).
            # move_base's clear-costmap recovery: forget them and evaluate again.
            self.bump.forget()
            self._rebuild()
            self._evaluate(pose, t, retry=False)
            return
        # no frontier can be reached now; it may be transient (a fresh map, the robot
        # inside an inflated margin, a wall SLAM drew across its way), so nothing is
        # blacklisted and the caller decides from how long it lasts
        if self.stalled_since is None:
            self.stalled_since = t
        self.goal, self.path, self.plan = None, [], Plan.none("nothing to explore")

    def _score(self, found: list[Frontier], pose) -> list[ScoredFrontier]:
        cfg = self.cfg
        if not cfg.use_path_cost:
            return [ScoredFrontier(f, frontier_cost(f, pose, cfg)) for f in found]
        # Branch and bound: the straight line is a lower bound of the path, the turn term is >= 0.
        lb = [cfg.potential_scale * math.dist(pose[:2], f.centroid) - cfg.gain_scale * f.size
              for f in found]
        order = sorted(range(len(found)), key=lambda i: lb[i])
        costs: list[float | None] = [None] * len(found)
        best = math.inf
        for i in order:
            if lb[i] >= best:
                break
            plan = self._plan_to(pose, found[i].centroid)  # with the footprint fallback of goal planning
            costs[i] = frontier_cost(found[i], pose, cfg, plan.points, plan.length) if plan.ok else math.inf
            best = min(best, costs[i])
        return [ScoredFrontier(f, c) for f, c in zip(found, costs)]

    def _set_goal(self, goal, pose, t: float) -> bool:
        """explore_lite's progress rule: a goal that does not get closer for progress_timeout is
        blacklisted.  Returns whether ``goal`` is kept."""
        d = math.dist(pose[:2], goal)
        # the goal the progress clock runs for, also while a replan dropped it for a moment
        prev = self._progress_goal
        same = prev is not None and math.dist(prev, goal) < self.cfg.blacklist_radius
        if not same or d < self._progress_d - _EPS:
            self._progress_t, self._progress_d, self._progress_goal = t, d, goal
        if t - self._progress_t > self.cfg.progress_timeout:
            self.blacklist.append(goal)
            self.goal = None
            return False
        self.goal = goal
        return True

    def _replan(self, pose, t: float) -> None:
        """Replanning (5 Hz) to the current goal. A goal that cannot be reached now is dropped
        and the frontiers are evaluated again at once, where (as in explore_lite) it is
        blacklisted if another goal can be reached. Blacklisting it here instead made one
        bad map update final: a noisy wall that closes a doorway for a second, and the
        frontier behind it was never tried again."""
        if self.goal is None:
            return
        plan = self._plan_to(pose, self.goal)
        if plan.ok:
            self._accept(plan, t)
            return
        self.goal, self.path, self.plan = None, [], plan
        self._evaluate(pose, t)

    def stalled_for(self, t: float) -> float:
        """Seconds since frontier evaluation last found nothing reachable (0 if it did)."""
        return 0.0 if self.stalled_since is None else t - self.stalled_since

    def _accept(self, plan: Plan, t: float) -> None:
        self.stalled_since = None
        self.plan, self.path = plan, plan.points
        self._next_plan = t + 1.0 / self.pcfg.frequency
