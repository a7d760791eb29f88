"""The frontier tour (``explore.tour_scale``): exact short tours, distances round walls, and the
goal it picks where explore_lite's one-at-a-time ranking leaves a frontier behind."""

from __future__ import annotations

import itertools
import math

import numpy as np

from recorder.agent.config import FollowerConfig, PlannerConfig
from recorder.agent.explorer import Explorer
from recorder.agent.planner import PlanningMap
from recorder.agent.tour import CoarseMap, open_tours
from recorder.config import variant_explore
from replay.grid import FREE, OCCUPIED, UNKNOWN, OccupancyGrid

TURN = math.radians(30.0)


def _brute_force(dist: np.ndarray, start: int) -> float:
    rest = [j for j in range(len(dist)) if j != start]
    return min((sum(dist[a, b] for a, b in zip((start,) + p, p)) for p in itertools.permutations(rest)),
               default=0.0)


def test_tours_are_the_shortest_open_paths_and_near_it_beyond_eight_points():
    rng = np.random.default_rng(7)
    for n in range(1, 9):
        pts = rng.random((n, 2)) * 10.0
        dist = np.linalg.norm(pts[:, None] - pts[None], axis=2)
        tours = open_tours(dist)
        for s in range(n):
            assert math.isclose(tours[s], _brute_force(dist, s), rel_tol=1e-12, abs_tol=1e-12)
    # beyond eight points the heuristic's tour is a real tour: no shorter than the straight
    # line to the farthest point, no longer than going out and back to each point in turn
    pts = rng.random((12, 2)) * 10.0
    dist = np.linalg.norm(pts[:, None] - pts[None], axis=2)
    for s, t in enumerate(open_tours(dist)):
        assert dist[s].max() - 1e-9 <= t <= 2 * dist[s].sum()
    # points that cannot reach each other are toured in their own groups
    dist = np.array([[0.0, 1.0, np.inf], [1.0, 0.0, np.inf], [np.inf, np.inf, 0.0]])
    assert open_tours(dist) == [1.0, 1.0, 0.0]


def test_coarse_distances_go_round_a_wall_and_through_its_door():
    d = np.full((60, 100), FREE, np.int8)
    d[0, :] = d[-1, :] = d[:, 0] = d[:, -1] = OCCUPIED
    d[:, 49:51] = OCCUPIED                      # a wall across the room at x = 2.5 m ...
    d[40:58, 49:51] = FREE                      # ... with a 0.9 m door at its south end
    g = OccupancyGrid(d, 0.05, (0.0, 0.0))
    pm = PlanningMap(g, 0.25)
    a, b = (2.0, 0.8), (3.0, 0.8)               # 1 m apart, either side of the wall
    dist = CoarseMap(pm, 0.2).distances([a, b])
    via_door = 2 * math.dist(a, (2.5, 2.45))    # the shortest way: to the door and back
    assert via_door - 0.5 < dist[0, 1] < via_door + 0.6
    assert dist[0, 1] == dist[1, 0]
    d[40:58, 49:51] = OCCUPIED                  # the door shut: no way at all
    assert CoarseMap(PlanningMap(OccupancyGrid(d, 0.05, (0.0, 0.0)), 0.25), 0.2).distances([a, b])[0, 1] == np.inf


def _corridor(doors: list[float]) -> OccupancyGrid:
    """A 12 m corridor, 1.2 m wide, closed at both ends, with 1.2 m openings into unknown space
    in its north wall centred at ``doors`` (x, m)."""
    d = np.full((80, 240), UNKNOWN, np.int8)
    d[0:2, :] = OCCUPIED
    d[2:24, 2:238] = FREE
    d[:26, 0:2] = OCCUPIED
    d[:26, 238:240] = OCCUPIED
    d[24:26, :] = OCCUPIED
    for x in doors:
        c = int(round(x / 0.05))
        d[24:26, c - 12:c + 12] = UNKNOWN
    return OccupancyGrid(d, 0.05, (0.0, 0.0))


def test_the_tour_takes_the_lone_frontier_first_where_the_nearest_one_leaves_it_behind():
    """The robot faces a wall with one door 1.2 m to its west and two to its east, 1.0 m and
    6 m away.  Nearest first, it takes the east door 1 m away, comes back west and then drives
    7 m east again; the tour takes the west door first and passes the other two on one run."""
    g = _corridor([1.8, 4.0, 9.0])
    pose = (3.0, 0.6, math.pi / 2)
    goals = {}
    for scale in (0.0, 3.0):
        cfg = variant_explore("orient")
        cfg.tour_scale = scale
        ex = Explorer(cfg, PlannerConfig(), FollowerConfig(look_around=False), TURN)
        ex.step(g, pose, True, 0.0)
        assert len(ex.frontiers) == 3 and ex.plan.ok
        goals[scale] = ex.goal
    assert goals[0.0] is not None and 3.5 < goals[0.0][0] < 4.5      # nearest first: east
    assert goals[3.0] is not None and 1.3 < goals[3.0][0] < 2.3      # the tour: west
