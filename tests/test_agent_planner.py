"""Theta* and A* on hand-made and random maps."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from recorder.agent.planner import AStar, PlanningMap, ThetaStar, line_of_sight
from replay.grid import FREE, OCCUPIED, UNKNOWN, OccupancyGrid


def pmap(data, res=0.1, radius=0.0, unknown_cost=2.0) -> PlanningMap:
    return PlanningMap(OccupancyGrid(np.asarray(data, np.int8), res, (0.0, 0.0)), radius, unknown_cost)


def wall_map(n=30):
    d = np.zeros((n, n), np.int8)
    d[0:20, 10] = OCCUPIED
    d[10:30, 20] = OCCUPIED
    return d


def segment_is_clear(pm: PlanningMap, p, q) -> bool:
    """Dense sampling: no point of p→q lies in (or within 1e-6 of) a blocked cell."""
    n = int(math.dist(p, q) / pm.resolution * 50) + 2
    for t in np.linspace(0, 1, n):
        x, y = p[0] + t * (q[0] - p[0]), p[1] + t * (q[1] - p[1])
        idx = pm.index_of(x, y)
        if idx is None or pm.blocked.flat[idx]:
            return False
    return True


def test_theta_star_path_has_line_of_sight_and_never_crosses_an_occupied_cell():
    pm = pmap(wall_map(), radius=0.1)
    plan = ThetaStar().plan(pm, (0.25, 0.25), (2.75, 0.25))
    assert plan.ok
    for p, q in zip(plan.points, plan.points[1:]):
        assert segment_is_clear(pm, p, q)
        assert line_of_sight(pm, pm.index_of(*p), pm.index_of(*q)) > 0


def test_theta_star_is_any_angle_and_shorter_than_a_star():
    pm = pmap(wall_map())
    th = ThetaStar().plan(pm, (0.25, 0.25), (2.75, 0.25))
    a = AStar().plan(pm, (0.25, 0.25), (2.75, 0.25))
    assert th.ok and a.ok
    assert th.length < a.length
    assert len(th.points) < len(a.points)


def test_open_space_path_is_the_straight_line():
    pm = pmap(np.zeros((20, 20)))
    plan = ThetaStar().plan(pm, (0.15, 0.25), (1.75, 1.05))
    assert len(plan.points) == 2
    assert plan.length == pytest.approx(math.dist((0.15, 0.25), (1.75, 1.05)))


def test_no_path_when_the_goal_is_walled_off():
    d = np.zeros((20, 20), np.int8)
    d[5:15, 5] = d[5:15, 14] = d[5, 5:15] = d[14, 5:15] = OCCUPIED
    pm = pmap(d)
    for planner in (ThetaStar(), AStar()):
        plan = planner.plan(pm, (0.15, 0.15), (1.0, 1.0))
        assert not plan.ok and plan.reason == "unreachable"


def test_bad_input_is_a_value_not_an_exception():
    d = np.zeros((10, 10), np.int8)
    d[5, 5] = OCCUPIED
    pm = pmap(d)
    th = ThetaStar()
    assert th.plan(pm, (0.15, 0.15), (5.0, 5.0)).reason == "goal outside map"
    assert th.plan(pm, (-1.0, 0.15), (0.5, 0.5)).reason == "start outside map"
    assert th.plan(pm, (0.55, 0.55), (0.15, 0.15)).reason == "start in obstacle"
    empty = pmap(np.full((10, 10), UNKNOWN))
    assert th.plan(empty, (0.15, 0.15), (0.55, 0.55)).reason == "empty map"
    zero = PlanningMap(OccupancyGrid(np.zeros((0, 0), np.int8), 0.1, (0.0, 0.0)))
    assert th.plan(zero, (0.0, 0.0), (0.1, 0.1)).reason == "empty map"


def test_unknown_cells_are_traversable_but_cost_more():
    d = np.zeros((10, 30), np.int8)
    d[0:8, 10:20] = UNKNOWN          # a short cut through unknown, a detour through free
    pm = pmap(d, unknown_cost=3.0)
    plan = ThetaStar().plan(pm, (0.55, 0.25), (2.55, 0.25))
    assert plan.ok
    for p, q in zip(plan.points, plan.points[1:]):  # the detour through free space is cheaper
        for s in np.linspace(0, 1, 200):
            x, y = p[0] + s * (q[0] - p[0]), p[1] + s * (q[1] - p[1])
            assert not pm.unknown.flat[pm.index_of(x, y)]
    goal_in_unknown = ThetaStar().plan(pm, (0.55, 0.25), (1.55, 0.45))
    assert goal_in_unknown.ok
    cheap = ThetaStar().plan(pmap(d, unknown_cost=1.0), (0.55, 0.25), (2.55, 0.25))
    assert cheap.length < plan.length


def test_start_inside_the_inflation_leaves_through_the_nearest_free_cell():
    d = np.zeros((20, 20), np.int8)
    d[:, 5] = OCCUPIED
    pm = pmap(d, radius=0.2)
    plan = ThetaStar().plan(pm, (0.75, 0.55), (1.75, 1.55))  # 0.2 m from the wall
    assert plan.ok and plan.points[0] == (0.75, 0.55)
    assert not pm.blocked.flat[pm.index_of(*plan.points[1])]


def test_plan_many_matches_single_plans_in_length():
    pm = pmap(wall_map())
    th = ThetaStar()
    goals = [(2.75, 0.25), (1.55, 2.55), (0.25, 2.85)]
    many = th.plan_many(pm, (0.25, 0.25), goals)
    for g, m in zip(goals, many):
        one = th.plan(pm, (0.25, 0.25), g)
        assert m.ok and m.points[0] == (0.25, 0.25) and m.points[-1] == pytest.approx(one.points[-1])
        assert m.length == pytest.approx(one.length, rel=0.03)


@settings(max_examples=25, deadline=None)
@given(seed=st.integers(0, 10_000))
def test_theta_star_is_never_longer_than_a_star_and_always_clear(seed):
    rng = np.random.default_rng(seed)
    d = np.where(rng.random((25, 25)) < 0.25, OCCUPIED, FREE).astype(np.int8)
    d[0, 0] = d[24, 24] = FREE
    pm = pmap(d)
    th = ThetaStar().plan(pm, (0.05, 0.05), (2.45, 2.45))
    a = AStar().plan(pm, (0.05, 0.05), (2.45, 2.45))
    assert th.ok == a.ok
    if th.ok:
        assert th.length <= a.length + 1e-9
        for p, q in zip(th.points, th.points[1:]):
            assert segment_is_clear(pm, p, q)
