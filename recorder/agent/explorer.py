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
from recorder.agent.frontiers import Frontier, find_frontiers, frontier_cost, frontier_gain, with_unknown_area
from recorder.agent.mapproc import clear_disk, clear_trail, expand, remove_specks, stamp_occupied
from recorder.agent.planner import Plan, PlanningMap, make_planner
from recorder.agent.tour import tour_lengths
from replay.grid import FREE, OCCUPIED, OccupancyGrid

_EPS = 1e-9


@dataclass(frozen=True)
class ScoredFrontier:
    """A frontier with the cost it was ranked by (``inf``: no path; None: not evaluated,
    because its straight-line lower bound could not beat the best)."""

    frontier: Frontier
    cost: float | None


def _cost(s: ScoredFrontier) -> float:
    """The cost of a frontier that was evaluated (ranked frontiers all were)."""
    assert s.cost is not None, "a frontier that was not evaluated"
    return s.cost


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
    ``blacklist_why`` (why each entry is there), ``finished`` (the last evaluation found
    nothing left to explore), ``end_reason`` (why) and ``mode``.

    End reasons: ``explored`` (no frontier cell reachable), ``fragmented`` (frontier cells,
    but every group shorter than ``min_frontier_size``), ``blacklisted`` (frontiers of the
    minimum size left, each blacklisted after ``progress_timeout`` without progress, or
    reached while it stood),
    ``walled_off`` (left, and unreachable after the recovery: forgotten bump marks, the
    tighter clearance bands, a 360° turn to refresh the map, the robot's trail and the map's
    specks set free; map noise or a real wall).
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
        self.map: OccupancyGrid | None = None       # the planning map (post-processed)
        self.frontier_map: OccupancyGrid | None = None
        self.blacklist: list[tuple[float, float]] = []
        self.blacklist_why: list[str] = []
        self.finished = False
        self.end_reason: str | None = None
        self.recoveries = 0
        self._raw: OccupancyGrid | None = None
        self._stamped: OccupancyGrid | None = None
        self._bands: list[tuple[OccupancyGrid, float]] = []
        self._pmaps: list[PlanningMap | None] = []
        self._last_action = Action.STAY
        self._next_eval = -math.inf
        self._next_plan = -math.inf
        # progress clocks: [goal, last pursued, time pursued without progress, best path length],
        # kept across goal changes, so that goals that alternate cannot reset each other's clock
        self._progress: list[list] = []
        self._recovery_end: float | None = None   # when the recovery turn ended (stall clock)
        self._recovered = False                   # a recovery ran since a goal was last reachable
        self._without_noise = False               # the last recovery: a band without map noise
        self._trail: list[tuple[float, float]] = []  # SLAM poses every trail_step while tracking
        self._tour: dict[int, float] = {}          # id(frontier) -> its tour term, this evaluation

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
        if self.cfg.noise_recovery and tracking_ok and (not self._trail or
                            math.dist(self._trail[-1], pose[:2]) >= self.cfg.trail_step - 1e-9):
            self._trail.append((float(pose[0]), float(pose[1])))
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
            if self.goal is not None:
                # a frontier still there once the robot stands on it cannot be seen from there
                # (explore_lite would blacklist it when move_base succeeds and it remains);
                # before, it was chosen again at once, reached again, and the robot stood
                # still until its progress clock ran out (20-36 % of some oracle sessions)
                self._add_blacklist(self.goal, "reached")
            self.goal, self.path = None, []
            self._end_noise_band()   # the goal the noise-free band led to is reached
        self._last_action = action
        return action

    # -- pieces --------------------------------------------------------------------
    def _rebuild(self) -> None:
        raw = self._raw
        assert raw is not None, "rebuilt before the first map"
        self._stamped = g = self._stamp(raw)
        self.map = m = expand(g) if self.cfg.expand else g
        self.frontier_map = g if self.cfg.frontier_map == "slam" else m
        # planning bands, widest first; the tighter ones are built only when a goal needs them
        self._bands = self._band_list(m, g)
        if self._without_noise:
            clean = clear_trail(remove_specks(raw, self.cfg.speck_cells), self._trail,
                                self.pcfg.robot_radius + raw.resolution)
            self._bands.append((self._stamp(clean), self.pcfg.robot_radius))
        self._pmaps = [None] * len(self._bands)

    def _stamp(self, grid: OccupancyGrid) -> OccupancyGrid:
        """``grid`` with the bump marks stamped occupied (itself without marks)."""
        return stamp_occupied(grid, self.bump.marks) if self.cfg.bump and self.bump.marks else grid

    def _end_noise_band(self) -> None:
        """Drop the last recovery's noise-free band, where it is on."""
        if self._without_noise:
            self._without_noise = False
            self._rebuild()

    def _band_list(self, pmap: OccupancyGrid, stamped: OccupancyGrid) -> list[tuple[OccupancyGrid, float]]:
        """(map, inflation) of each planning band, tried in this order: the post-processed map
        ``pmap`` with the robot's radius plus ``clearance``, then with the radius alone, then
        (with ``expand``) the SLAM map itself (``stamped``, with the bump marks) with the radius.
        Inflation on the pooled map is less what ``expand`` already grew the obstacles by (one
        pooled cell), so the two do not add up.  Without the margin an any-angle path grazes the
        inflated corner of a door frame, and a few centimetres of SLAM error put the body against
        it; with it alone, a doorway that a noisy wall narrows in the SLAM map closes.  The last
        band is where the body physically fits: pooling (occupied wins) and growth close doorways
        the robot stands in (bench31/25 orient stopped in one at 39 s and reported done)."""
        grown = pmap.resolution if self.cfg.expand else 0.0
        tight = max(0.0, self.pcfg.robot_radius - grown)
        wide = max(0.0, self.pcfg.robot_radius + self.pcfg.clearance - grown)
        bands = [(pmap, wide), (pmap, tight)] if wide > tight else [(pmap, tight)]
        if self.cfg.expand:
            bands.append((stamped, self.pcfg.robot_radius))
        return bands

    def _pmap(self, band: int) -> PlanningMap:
        pm = self._pmaps[band]
        if pm is None:
            g, infl = self._bands[band]
            self._pmaps[band] = pm = PlanningMap(g, infl, self.pcfg.unknown_cost)
        return pm

    def _blacklisted(self, xy: tuple[float, float]) -> bool:
        r = self.cfg.blacklist_radius
        return any(abs(xy[0] - b[0]) < r and abs(xy[1] - b[1]) < r for b in self.blacklist)

    def _add_blacklist(self, goal: tuple[float, float], why: str) -> None:
        self.blacklist.append((float(goal[0]), float(goal[1])))
        self.blacklist_why.append(why)

    def _plan_to(self, pose, goal) -> Plan:
        """The path of the widest clearance band that has one, unless a narrower band's costs
        less by the factor ``planner.band_detour``: the margin is a preference, not worth any
        detour (as move_base's inflation cost is a price, not a wall).  Taking the first band
        with a path, the pooled map's detour won over the SLAM map's doorway: bench31/27
        (orient, seed 0) drove 12 m round the north of the flat toward a goal 7 m away by the
        doorway the body fits through, until at 197 s the detour closed too (23 m) and it
        turned back across the flat.  A narrower band is planned only when it could win: no
        path is shorter than the straight line."""
        plan = Plan.none("no planning map")
        best: Plan | None = None
        factor = self.pcfg.band_detour
        bound = math.dist(pose[:2], goal)
        for band in range(len(self._pmaps)):
            if best is not None and best.cost <= factor * bound:
                break
            plan = self._plan_band(band, pose, goal)
            if plan.ok and (best is None or best.cost > factor * plan.cost):
                best = plan
        return best if best is not None else plan

    def _plan_band(self, band: int, pose, goal) -> Plan:
        plan = self.planner.plan(self._pmap(band), pose[:2], goal)
        if not plan.ok and plan.reason == "start in obstacle":
            # SLAM put an obstacle under the robot; the footprint cannot be occupied.
            g, infl = self._bands[band]
            cleared = clear_disk(g, pose[0], pose[1], self.pcfg.robot_radius)
            self._pmaps[band] = pm = PlanningMap(cleared, infl, self.pcfg.unknown_cost)
            plan = self.planner.plan(pm, pose[:2], goal)
        return plan

    def _evaluate(self, pose, t: float) -> None:
        """Frontier re-evaluation (1 Hz): rank frontiers, pick the goal, plan to it."""
        self._next_eval = t + 1.0 / self.cfg.planner_frequency
        assert self.frontier_map is not None, "evaluated before the first map"
        cells = self._search_frontiers(pose)
        sized = [f for f in cells if f.size >= self.cfg.min_frontier_size - 1e-9]
        found = [f for f in sized if not self._blacklisted(f.centroid)]
        if self.cfg.preferred_frontier_size > self.cfg.min_frontier_size:
            # the long frontiers first: chasing every short gap round furniture while a corridor
            # stands open cost bench31/25-31 12 points of coverage (docs/agent.md); the short
            # ones are explored once no long one is left, so a room behind a door seen at an
            # angle is not given up (bench31/14 ended at 88 % with a 0.95 m frontier left)
            long = [f for f in found if f.size >= self.cfg.preferred_frontier_size - 1e-9]
            found = long or found
        if not found:
            self._finish("explored" if not cells else "fragmented" if not sized else
                         ("walled_off" if self.blacklist_why and self.blacklist_why[-1] == "walled_off"
                          else "blacklisted"))
            return
        self.finished, self.end_reason = False, None
        if self.cfg.gain_measure == "area":
            found = with_unknown_area(self.frontier_map, found, self.cfg.gain_radius)
        scored = self._score(found, pose)
        self.frontiers = scored
        ranked = sorted((s for s in scored if s.cost is not None and s.cost < math.inf),
                        key=_cost)  # stable: ties keep the search order
        ranked = self._keep_current(ranked, scored, pose)
        for s in ranked:
            goal = s.frontier.centroid
            plan = self._plan_to(pose, goal)
            if plan.ok:
                if self._set_goal(goal, plan, t):
                    self._accept(plan, t)
                    return
        self._stall(found, t)

    def _search_frontiers(self, pose) -> list[Frontier]:
        """Frontiers of the frontier map reachable from the robot.  The search starts from the
        robot's cell, or from the nearest free cell when the robot's is not free (explore_lite's
        ``nearestCell``), and with map noise round the robot that cell can be a pocket walled in
        by it, from which the search finds nothing; so the footprint is where the robot stands:
        - an obstacle on the robot's own cell is cleared from the footprint before the search, as
          planning does ("start in obstacle"): bench31/31 (SLAM, orient, seed 2) ended ``explored``
          at 46 % at 116 s with 15 frontiers reachable round a one-cell pocket inside it;
        - a robot off a free cell whose search leaves no frontier of the minimum size is searched
          again with the footprint free, obstacles and unknown alike: bench31/27 (SLAM, base and
          bump, seed 0, at e14a1ba) ended ``fragmented`` at 179 s, 74 %, its cell unknown inside a
          ring of noise, the pocket one free cell, 5 frontiers reachable round it.
        Otherwise the map is searched as it is."""
        g = self.frontier_map
        assert g is not None, "searched before the first map"
        r, c = g.world_to_cell(pose[0], pose[1])
        cell = int(g.data[r, c]) if 0 <= r < g.shape[0] and 0 <= c < g.shape[1] else None
        radius = self.pcfg.robot_radius
        cells = find_frontiers(clear_disk(g, pose[0], pose[1], radius) if cell == OCCUPIED else g, pose[:2], 0.0)
        if cell != FREE and all(f.size < self.cfg.min_frontier_size - 1e-9 for f in cells):
            cells = find_frontiers(clear_disk(g, pose[0], pose[1], radius, unknown=True), pose[:2], 0.0)
        return cells

    def _keep_current(self, ranked: list[ScoredFrontier], scored: list[ScoredFrontier],
                      pose) -> list[ScoredFrontier]:
        """Hysteresis: the frontier of the current goal stays first unless another is cheaper by
        ``goal_switch_margin``, so that two near-equal goals do not swap on map noise."""
        goal = self.goal
        if goal is None or not ranked:
            return ranked
        near = [s for s in scored if math.dist(s.frontier.centroid, goal) < self.cfg.progress_radius]
        if not near:
            return ranked
        cur = min(near, key=lambda s: math.dist(s.frontier.centroid, goal))
        cost = cur.cost
        if cost is None:  # not evaluated (branch and bound): cost it now
            cost = self._path_cost(cur.frontier, pose) + self._tour.get(id(cur.frontier), 0.0)
        if cost == math.inf or _cost(ranked[0]) < cost - self.cfg.goal_switch_margin:
            return ranked
        return [cur] + [s for s in ranked if s is not cur]

    def _stall(self, found: list[Frontier], t: float) -> None:
        """No frontier can be reached from where the robot stands.  It may be transient (a fresh
        map, the robot inside an inflated margin, a wall SLAM drew across its way), so first
        recover, in move_base's order: every clearance band is tried (``_plan_to``), the robot
        turns 360° in place to refresh the map, then the bump marks are forgotten (the
        clear-costmap recovery; a mark ahead in a doorway the robot caught cuts it off).  Only
        what is still unreachable ``stall_timeout`` after all that is blacklisted, as
        explore_lite blacklists the goals move_base gave up on after its recoveries.  Marks
        were forgotten at once before; a real low obstacle the robot had just found was then
        pushed against again (bench31/03 orient, 30 s).  Last (``noise_recovery``), planning is
        tried once more with a band on the SLAM map with the robot's own trail and obstacle
        specks set free, kept until the goal it finds is reached: in bench31/31 (orient, seed 0,
        08436c4) a wall drawn twice, a few degrees apart, narrowed the doorway the robot had
        come in by to 0.22 m, and it stood through two refresh turns (a hit outweighs ten free
        views, ``Grid/OccupiedRatio``) and ended the session ``walled_off`` at 50 %."""
        self.goal, self.path, self.plan = None, [], Plan.none("no frontier reachable")
        if not self._recovered:
            self._recovered = True
            self.recoveries += 1
            self._recovery_end = None
            self.follower.refresh(t)
            return
        if self.follower.refreshing:
            return
        if self._recovery_end is None:
            self._recovery_end = t
        if t - self._recovery_end < self.cfg.stall_timeout - _EPS:
            return
        if self.cfg.bump and self.bump.marks:
            self.bump.forget()
            self._rebuild()
            self._next_eval = -math.inf
            return
        if self.cfg.noise_recovery and not self._without_noise:
            self._without_noise = True
            self._rebuild()
            self._next_eval = -math.inf
            return
        for f in found:
            self._add_blacklist(f.centroid, "walled_off")
        self._recovered = False
        self._end_noise_band()
        self._next_eval = -math.inf

    def _finish(self, reason: str) -> None:
        self.finished, self.end_reason = True, reason
        self.frontiers = []
        self.goal, self.path, self.plan = None, [], Plan.none("nothing to explore")

    def _tour_terms(self, found: list[Frontier]) -> list[float]:
        """``tour_scale`` × each frontier's tour through the others (recorder.agent.tour); zeros
        when the option is off."""
        self._tour = {}
        if not self.cfg.tour_scale or len(found) < 2:
            return [0.0] * len(found)
        lengths = tour_lengths(self._pmap(0), [f.centroid for f in found], self.cfg.tour_cell)
        terms = [self.cfg.tour_scale * t for t in lengths]
        self._tour = {id(f): t for f, t in zip(found, terms)}
        return terms

    def _score(self, found: list[Frontier], pose) -> list[ScoredFrontier]:
        cfg = self.cfg
        tol = self.follower.cfg.waypoint_tolerance
        tour = self._tour_terms(found)
        if not cfg.use_path_cost:
            return [ScoredFrontier(f, frontier_cost(f, pose, cfg, steer_tolerance=tol) + t)
                    for f, t in zip(found, tour)]
        # Branch and bound: the straight line is a lower bound of the path, the turn term is >= 0.
        lb = [cfg.potential_scale * math.dist(pose[:2], f.centroid) - cfg.gain_scale * frontier_gain(f, cfg)
              + t for f, t in zip(found, tour)]
        order = sorted(range(len(found)), key=lambda i: lb[i])
        costs: list[float | None] = [None] * len(found)
        best = math.inf
        for i in order:
            if lb[i] >= best:
                break
            costs[i] = c = self._path_cost(found[i], pose) + tour[i]
            best = min(best, c)
        return [ScoredFrontier(f, c) for f, c in zip(found, costs)]

    def _path_cost(self, frontier: Frontier, pose) -> float:
        """``orient``'s cost of a frontier along its planned path (``inf``: no path), planned with
        the footprint fallback of goal planning."""
        plan = self._plan_to(pose, frontier.centroid)
        if not plan.ok:
            return math.inf
        return frontier_cost(frontier, pose, self.cfg, plan.points, plan.length,
                             self.follower.cfg.waypoint_tolerance)

    def _set_goal(self, goal, plan: Plan, t: float) -> bool:
        """explore_lite's progress rule, on real progress: a goal whose planned path has not got
        ``progress_min`` shorter than its best for ``progress_timeout`` is blacklisted.  Pose
        jitter of millimetres is no progress (before, it reset the clock at every step, and
        bench31/22 turned left and right on the spot for 180 s); the clock belongs to the place,
        not to the last choice, so goals that alternate do not reset each other's.  Returns
        whether ``goal`` is kept.

        Two clocks run: one against the best length the place was ever pursued at, one against
        the best since it was last taken up again after a pause; a goal is given up only when
        neither saw progress for the timeout.  With the first alone, a goal taken up again from
        farther away than before never made progress: bench31/15 (oracle, seed 1) pursued a
        frontier for 3 s from the start (4.5 m), took it up again at 44 s from a room elsewhere
        (7.5 m), drove 2.2 m toward it and had it blacklisted at 68 s with the path still
        shrinking, and ended done at 76.5 % with the room behind it unseen.  Goals that alternate
        are pursued without a pause, so both clocks charge them in full."""
        rec = None
        for r in self._progress:
            if math.dist(r[0], goal) < self.cfg.progress_radius:
                rec = r
                break
        if rec is None:
            # goal, last pursued, then (time without progress, best length) for each clock
            rec = [goal, t, 0.0, math.inf, 0.0, math.inf]
            self._progress.append(rec)
        # the time since it was last pursued counts, up to two evaluation periods: a goal taken
        # up again after a while is not charged for the while, one that alternates with
        # another is charged in full
        window = 2.0 / self.cfg.planner_frequency
        if t - rec[1] > window + _EPS:
            rec[5] = plan.length          # taken up again: the second clock measures from here
        charge = min(t - rec[1], window)
        rec[0], rec[1] = goal, t
        for k in (2, 4):
            rec[k] += charge
            if plan.length < rec[k + 1] - self.cfg.progress_min:
                rec[k], rec[k + 1] = 0.0, plan.length
        if rec[2] > self.cfg.progress_timeout and rec[4] > self.cfg.progress_timeout:
            self._add_blacklist(goal, "no_progress")
            self._progress.remove(rec)
            self.goal = None
            return False
        self.goal = goal
        return True

    def _replan(self, pose, t: float) -> None:
        """Replanning (5 Hz) to the current goal. A goal that cannot be reached now is dropped
        and the frontiers are evaluated again at once.  Blacklisting it here instead made one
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

    def _accept(self, plan: Plan, t: float) -> None:
        self._recovered = False
        self.follower.end_refresh()
        self.plan, self.path = plan, plan.points
        self._next_plan = t + 1.0 / self.pcfg.frequency
