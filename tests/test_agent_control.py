"""Bump detector, path follower and the whole explorer on hand-made maps."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from recorder.agent.actions import Action
from recorder.agent.bump import BumpDetector
from recorder.agent.config import FollowerConfig, PlannerConfig
from recorder.agent.explorer import Explorer
from recorder.agent.follower import PathFollower
from recorder.agent.mapproc import clear_trail, remove_specks
from recorder.config import variant_explore
from replay.grid import FREE, OCCUPIED, UNKNOWN, OccupancyGrid
from replay.geometry import wrap_angle

DT = 0.1
TURN = math.radians(30.0)


# -- bump detector -----------------------------------------------------------------
def test_bump_marks_the_point_ahead_after_one_second_of_forward_without_motion():
    b = BumpDetector(window=1.0, min_motion=0.05, ahead=0.25)
    pose = (1.0, 2.0, math.pi / 2)
    marks = [b.step(round(k * DT, 6), Action.FORWARD, pose) for k in range(11)]
    assert marks[:10] == [None] * 10  # the first step only sees the start of the run
    assert marks[10] == pytest.approx((1.0, 2.25))
    assert b.marks == [marks[10]]


def test_no_bump_while_moving_turning_or_lost():
    b = BumpDetector()
    for k in range(30):
        assert b.step(k * DT, Action.FORWARD, (0.025 * k, 0.0, 0.0)) is None  # 0.25 m/s
    b = BumpDetector()
    for k in range(30):
        assert b.step(k * DT, Action.LEFT, (0.0, 0.0, 0.0)) is None
    b = BumpDetector()
    for k in range(30):
        assert b.step(k * DT, Action.FORWARD, (0.0, 0.0, 0.0), tracking_ok=False) is None


def test_a_bump_mark_is_forgotten_after_its_lifetime():
    b = BumpDetector(window=1.0, min_motion=0.05, ahead=0.25, ttl=20.0)
    for k in range(11):
        b.step(round(k * DT, 6), Action.FORWARD, (1.0, 2.0, 0.0))
    assert b.marks == [pytest.approx((1.25, 2.0))]
    assert not b.expire(20.9)          # made at 1.0 s: still there 19.9 s later
    assert b.marks
    assert b.expire(21.0) and b.marks == []
    assert not b.expire(30.0)          # nothing left to forget


def test_pushing_in_bursts_between_turns_is_a_bump_and_moving_restarts_the_window():
    # the follower pushes half a second, turns a step, pushes again: forward time adds up
    b = BumpDetector()
    acts = [Action.FORWARD] * 6 + [Action.LEFT] * 3 + [Action.FORWARD] * 6
    marks = [b.step(round(k * DT, 6), a, (0.0, 0.0, 0.0)) for k, a in enumerate(acts)]
    assert marks[:9] == [None] * 9 and any(m is not None for m in marks[9:])
    # the same bursts with the robot getting somewhere in between: no bump
    b = BumpDetector()
    x = 0.0
    for k, a in enumerate(acts):
        if k == 7:
            x += 0.1   # it moved 10 cm (more than min_motion) during the turn
        assert b.step(round(k * DT, 6), a, (x, 0.0, 0.0)) is None


# -- follower ----------------------------------------------------------------------
def follower(**kw) -> PathFollower:
    return PathFollower(FollowerConfig(**kw), TURN)


def test_follower_turns_toward_the_next_point_the_short_way():
    f = follower(look_around=False)
    pose = (0.0, 0.0, 0.0)
    assert f.step(0.0, pose, True, [(0, 0), (1.0, 0.5)]) == Action.LEFT    # target CCW
    assert f.step(0.1, pose, True, [(0, 0), (1.0, -0.5)]) == Action.RIGHT  # target CW
    assert f.step(0.2, pose, True, [(0, 0), (1.0, 0.05)]) == Action.FORWARD  # within 5°
    assert f.step(0.3, (0, 0, math.radians(179)), True, [(0, 0), (-1.0, -0.1)]) == Action.LEFT
    assert f.step(0.4, pose, True, [(0, 0), (0.1, 0.0), (0.1, 1.0)]) == Action.LEFT  # first point reached


def test_a_turn_in_place_is_not_undone_by_a_path_that_flips_with_millimetres_of_slam_jitter():
    # Two paths to the same goal, as the planner returns them from positions 4 mm apart:
    # their first points lie 136° and 115° away, on either side of the heading (125°).
    # Recorded in a session: turning toward whichever came first went left, right, left...
    # on the spot until the goal was given up.
    goal = (-0.4, 3.3)
    paths = [[(-0.588, 1.451), (-0.85, 1.7), (-0.85, 2.5), goal],
             [(-0.591, 1.449), (-0.85, 2.0), (-0.85, 2.5), goal]]
    f = follower(look_around=False)
    x, y, yaw = -0.59, 1.45, math.radians(125.0)
    actions = []
    for k in range(40):
        a = f.step(k * DT, (x + 0.001 * (k % 2), y, yaw), True, paths[k % 2])
        actions.append(a)
        if a == Action.FORWARD:
            break
        yaw += TURN * DT * (1 if a == Action.LEFT else -1)
    assert actions[-1] == Action.FORWARD and len(actions) <= 6
    assert len(set(actions[:-1])) == 1  # one way, never back
    # a new goal drops the turn under way
    f = follower(look_around=False)
    assert f.step(0.0, (0, 0, 0), True, [(0, 0), (1.0, 0.5)]) == Action.LEFT
    assert f.step(0.1, (0, 0, 0), True, [(0, 0), (1.0, -0.5)]) == Action.RIGHT


def test_a_point_just_reached_is_not_turned_back_to_when_a_tick_forward_leaves_its_tolerance():
    # bench31/14, oracle, seed 0, 55-87 s: the planner's path from the robot's (inflated) cell
    # began by stepping back to (0.5, -1.4), then went north.  Within the 0.15 m tolerance of it
    # the robot turned north; one tick forward put the point 0.152 m away, it became the next
    # point again, and the robot turned 120° back: left, right, a tick forward, for 30 s, until
    # the 10 m frontier beyond was blacklisted for no progress.
    tail = [(0.6, -1.4), (0.5, -1.4), (0.5, -0.6), (1.4, 3.8)]
    f = follower(look_around=False)
    x, y, yaw = 0.62, -1.30, math.atan2(-1.4 + 1.30, 0.5 - 0.62)
    turns = []
    for k in range(300):
        # the planner steps back to (0.5, -1.4) while the robot is in the cell it must leave
        # (within 0.2 m of where it stood), and goes straight north from beyond
        inside = math.hypot(x - 0.62, y + 1.30) < 0.2
        a = f.step(k * DT, (x, y, yaw), True, [(x, y)] + (tail if inside else tail[2:]))
        if a == Action.FORWARD:
            x, y = x + 0.025 * math.cos(yaw), y + 0.025 * math.sin(yaw)
        elif a in (Action.LEFT, Action.RIGHT):
            yaw = wrap_angle(yaw + TURN * DT * (1 if a == Action.LEFT else -1))
            if not turns or turns[-1] != a:
                turns.append(a)
        if y > -0.9:
            break
    assert y > -0.9, (x, y, turns)     # on its way north, to the point after
    assert len(turns) <= 2, turns      # toward (0.5, -1.4), then north; never back


def test_two_near_equal_routes_that_flip_with_each_tick_forward_do_not_turn_it_back_and_forth():
    # bench31/26, SLAM, seed 2, 66-77 s: in the inflation zone at (2.05, -0.57) the planner's
    # path went north by (2.10, -0.40) while the robot turned, and straight to (1.90, -0.20)
    # after each tick forward, one route in both cases.  Steering to whichever came first turned
    # it 35° right, a tick forward, 35° left, a tick forward...: seven reversals in 10 s.
    goal = (-0.8, 1.5)
    north = [(2.10, -0.40), (0.50, 0.20), (0.30, 1.40), goal]
    direct = [(2.10, -0.50), (1.90, -0.20), (0.60, 0.10), (0.30, 0.90), (0.30, 1.40), goal]
    f = follower(look_around=False)
    x, y, yaw = 2.05, -0.57, math.radians(99.0)
    a, reversals, turn = Action.STAY, 0, None
    for k in range(150):
        a = f.step(k * DT, (x, y, yaw), True, [(x, y)] + (direct if a == Action.FORWARD else north))
        if a == Action.FORWARD:
            x, y = x + 0.025 * math.cos(yaw), y + 0.025 * math.sin(yaw)
        elif a in (Action.LEFT, Action.RIGHT):
            yaw = wrap_angle(yaw + TURN * DT * (1 if a == Action.LEFT else -1))
            reversals += turn is not None and a != turn
            turn = a
        if x < 1.2:
            break
    assert x < 1.2, (k, x, y, reversals)   # 0.9 m on its way west within 15 s
    assert reversals <= 1, reversals
    # a point it drives to is dropped when the new path leaves it: an obstacle found ahead
    f = follower(look_around=False)
    assert f.step(0.0, (0, 0, 0), True, [(0, 0), (1.0, 0.0), (2.0, 0.0)]) == Action.FORWARD
    assert f.step(0.1, (0.025, 0, 0), True, [(0.025, 0), (0.3, 0.6), (2.0, 0.0)]) == Action.LEFT
    # ... and when the new path bends round a corner on the way by more than the clearance
    # margin, though it passes through the point: the straight line would graze the obstacle
    f = follower(look_around=False)
    assert f.step(0.0, (0, 0, 0), True, [(0, 0), (1.0, 0.0), (2.0, 0.0)]) == Action.FORWARD
    assert f.step(0.1, (0.025, 0, 0), True, [(0.025, 0), (0.5, 0.12), (1.0, 0.0), (2.0, 0.0)]) == Action.LEFT
    f = follower(look_around=False)
    assert f.step(0.0, (0, 0, 0), True, [(0, 0), (1.0, 0.0), (2.0, 0.0)]) == Action.FORWARD
    assert f.step(0.1, (0.025, 0, 0), True, [(0.025, 0), (0.5, 0.03), (1.0, 0.0), (2.0, 0.0)]) == Action.FORWARD


@pytest.mark.parametrize("limit", [4, 0])
def test_a_turn_in_place_that_keeps_reversing_keeps_its_direction_after_the_limit(limit):
    # whatever sends it (here two goals 60° left and 60° right, swapped every tick: the cause
    # the explorer's hysteresis settles), a turn that reverses tick after tick keeps its way
    # after reversal_limit reversals, until the robot faces its target
    f = PathFollower(FollowerConfig(look_around=False, reversal_limit=limit), TURN)
    x, y, yaw = 0.0, 0.0, 0.0
    left, right = (math.cos(1.05), math.sin(1.05)), (math.cos(-1.05), math.sin(-1.05))
    acts = []
    for k in range(200):
        goal = left if k % 2 == 0 else right
        a = f.step(k * DT, (x, y, yaw), True, [(x, y), goal])
        acts.append(a)
        if a in (Action.LEFT, Action.RIGHT):
            yaw = wrap_angle(yaw + TURN * DT * (1 if a == Action.LEFT else -1))
    runs, run = [], 0
    for a, b in zip(acts, acts[1:]):
        run = run + 1 if {a, b} == {Action.LEFT, Action.RIGHT} else 0
        runs.append(run)
    if limit:
        assert max(runs) == limit - 1 and Action.FORWARD in acts
    else:
        assert max(runs) == len(acts) - 1      # left, right, left... to the end


def test_a_turn_that_lost_tracking_is_taken_the_other_way_round_from_the_same_place():
    # bench31/29, SLAM, seed 0, 127-239 s: turning right toward a goal behind it, SLAM lost track
    # facing one view (heading -62°), relocalised partway through the recovery's left turn, and
    # the follower turned right toward the same goal again: lost at the same heading every
    # 2.4 s, 34 times.  Here SLAM loses track whenever the heading lies in [-70°, -55°] and
    # comes back 1.1 s into the recovery's turn.
    def lost_view(yaw):
        return math.radians(-70.0) <= wrap_angle(yaw) <= math.radians(-55.0)

    def run(**kw):
        f = follower(look_around=False, **kw)
        yaw, ok, back, losses = math.radians(1.0), True, 0.0, 0
        path = [(3.4, -2.3), (1.2, -2.4), (-2.8, -2.1)]   # the goal lies behind, a little to the right
        for k in range(400):
            t = k * DT
            a = f.step(t, (3.4, -2.3, yaw), ok, path)
            if a == Action.FORWARD:
                return losses, wrap_angle(yaw)
            yaw += TURN * DT * (1 if a == Action.LEFT else -1 if a == Action.RIGHT else 0)
            if ok and lost_view(yaw):
                ok, back, losses = False, t + 1.1, losses + 1
            elif not ok and t >= back and not lost_view(yaw):
                ok = True
        return losses, None

    losses, heading = run()
    assert losses == 1 and heading is not None                    # once, then the other way round
    assert abs(wrap_angle(heading - math.atan2(-0.1, -2.2))) < math.radians(5.0)
    losses, heading = run(lost_turn_radius=0.0)                   # without the memory
    assert losses > 5 and heading is None


def test_relocalising_in_one_view_and_losing_it_in_the_next_does_not_go_on_forever():
    # bench31/26, SLAM with RGBD/RelocPhotometric, seed 1, from 73.6 s to the end: relocalised
    # facing one view, the turn toward the goal lost it on the first tick (3° on, where no
    # registration succeeds), the recovery turned back into the first view, relocalised: 831 times.  The
    # lost heading is where the turn started, so the lost-turn memory does not see it swept.
    def run(**kw):
        f = follower(look_around=False, **kw)
        yaw, start, ok, relapses, last = 0.0, 0.0, True, 0, []
        path = [(0.0, 0.0), (0.0, -2.0)]                   # the goal lies 90° to the right
        for k in range(400):
            t = round(k * DT, 6)
            a = f.step(t, (0.0, 0.0, start if not ok else yaw), ok, path)
            last.append(a)
            if a == Action.FORWARD and f.mode == "follow":
                return relapses, wrap_angle(yaw), last
            yaw += TURN * DT * (1 if a == Action.LEFT else -1 if a == Action.RIGHT else 0)
            was = ok
            ok = abs(wrap_angle(yaw - math.radians(-3.0))) > math.radians(1.0)   # lost 3° right
            relapses += was and not ok and k > 0
        return relapses, None, last

    relapses, heading, acts = run()
    assert heading is not None and relapses <= 6          # it got past the view, and facing the goal
    assert abs(wrap_angle(heading + math.pi / 2)) < math.radians(5.0)
    # what broke the cycle is the paper's recovery carried out in full: 180° left, forward, 180° left
    assert "L" * 60 + "F" * 5 + "L" * 60 in "".join(a.name[0] for a in acts)
    relapses, heading, _ = run(relapse_limit=0)            # without the rule
    assert heading is None and relapses > 100


def test_follower_stays_without_a_path_and_at_the_goal():
    f = follower(look_around=False)
    assert f.step(0.0, (0, 0, 0), True, []) == Action.STAY
    assert f.step(0.1, (0, 0, 0), True, None) == Action.STAY
    assert f.step(0.2, (0, 0, 0), True, [(0, 0), (0.05, 0.0)]) == Action.STAY
    assert f.arrived


def test_look_around_turns_left_a_full_circle_first():
    f = follower()
    acts = [f.step(round(k * DT, 6), (0, 0, 0), True, [(0, 0), (1.0, 0.0)]) for k in range(125)]
    n_left = 360 / 30 / DT  # 120 steps of 3°
    assert acts[:120] == [Action.LEFT] * int(n_left)
    assert acts[120:] == [Action.FORWARD] * 5


def test_recovery_turns_180_left_goes_forward_turns_180_left_and_repeats_until_tracking():
    f = follower(look_around=False, recovery_forward=0.5)
    acts = [f.step(round(k * DT, 6), (0, 0, 0), False, None) for k in range(2 * (60 + 5 + 60) + 3)]
    cycle = [Action.LEFT] * 60 + [Action.FORWARD] * 5 + [Action.LEFT] * 60
    assert acts[:125] == cycle
    assert acts[125:250] == cycle
    assert f.mode == "recovery"
    assert f.step(25.3, (0, 0, 0), True, [(0, 0), (1.0, 0.0)]) == Action.FORWARD
    assert f.mode == "follow"


def test_look_around_resumes_after_a_recovery():
    f = follower()
    for k in range(10):
        assert f.step(k * DT, (0, 0, 0), True, None) == Action.LEFT
    assert f.step(1.0, (0, 0, 0), False, None) == Action.LEFT
    assert f.mode == "recovery"
    acts = [f.step(1.1 + k * DT, (0, 0, 0), True, [(0, 0), (1, 0)]) for k in range(115)]
    assert acts[:110] == [Action.LEFT] * 110 and acts[-1] == Action.FORWARD


# -- explorer ----------------------------------------------------------------------
def corridor_map() -> OccupancyGrid:
    """A 4 m × 1 m free corridor, 0.05 m cells, open (unknown) at the +x end."""
    d = np.full((24, 100), UNKNOWN, np.int8)
    d[2:22, 0:80] = FREE
    d[0:2, 0:80] = OCCUPIED
    d[22:24, 0:80] = OCCUPIED
    d[:, 0:2] = OCCUPIED
    return OccupancyGrid(d, 0.05, (0.0, 0.0))


def test_explorer_picks_the_frontier_plans_and_drives_toward_it():
    ex = Explorer(variant_explore("orient"), PlannerConfig(),
                  FollowerConfig(look_around=False), TURN)
    g = corridor_map()
    a = ex.step(g, (1.0, 0.6, 0.0), True, 0.0)
    assert ex.goal is not None and ex.goal[0] > 3.9
    assert ex.path[0] == (1.0, 0.6) and ex.plan.ok
    assert len(ex.frontiers) == 1 and ex.frontiers[0].cost is not None
    assert a == Action.FORWARD
    assert not ex.finished


def test_explorer_with_nothing_to_explore_stays():
    ex = Explorer(variant_explore("base"), follower=FollowerConfig(look_around=False))
    d = np.zeros((20, 20), np.int8)
    d[0, :] = d[-1, :] = d[:, 0] = d[:, -1] = OCCUPIED
    a = ex.step(OccupancyGrid(d, 0.05, (0.0, 0.0)), (0.5, 0.5, 0.0), True, 0.0)
    assert a == Action.STAY and ex.finished and ex.goal is None
    assert ex.plan.reason == "nothing to explore"
    assert ex.step(None, (0.5, 0.5, 0.0), True, 0.1) == Action.STAY


def test_bump_mark_appears_and_persists_across_map_updates():
    ex = Explorer(variant_explore("bump"), follower=FollowerConfig(look_around=False))
    pose = (1.0, 0.6, 0.0)
    acts = []
    for k in range(15):  # the map is replaced every step, the robot never moves
        acts.append(ex.step(corridor_map(), pose, True, round(k * DT, 6)))
    assert acts[0] == Action.FORWARD
    assert len(ex.bump_marks) >= 1
    mx, my = ex.bump_marks[0]
    assert mx == pytest.approx(1.25) and my == pytest.approx(0.6)
    ex.step(corridor_map(), pose, True, 2.0)   # a fresh SLAM map without the obstacle
    r, c = ex.map.world_to_cell(mx, my)
    assert ex.map.data[r, c] == OCCUPIED


def test_bump_mark_leaves_the_exploration_map_after_its_lifetime_without_a_new_slam_map():
    cfg = variant_explore("bump")
    cfg.bump_ttl = 5.0
    ex = Explorer(cfg, follower=FollowerConfig(look_around=False))
    g, pose = corridor_map(), (1.0, 0.6, 0.0)
    for k in range(15):
        ex.step(g, pose, True, round(k * DT, 6))
    mx, my = ex.bump_marks[0]
    r, c = ex.map.world_to_cell(mx, my)
    assert ex.map.data[r, c] == OCCUPIED
    ex.step(g, pose, True, 6.5)        # same SLAM map object: only the expiry can rebuild
    assert ex.bump_marks == [] and ex.map.data[r, c] == g.data[r, c] == FREE


def test_a_cut_off_robot_turns_then_forgets_its_bump_marks_and_blacklists_nothing():
    # the robot caught a door frame: its bump mark lies ahead in the doorway, the only way on
    ex = Explorer(variant_explore("bump"), PlannerConfig(), FollowerConfig(look_around=False), TURN)
    g = doorway_map(16)
    pose = (1.7, 1.5, 0.0)                     # facing the doorway, 0.3 m before it
    ex.bump.marks.append((2.05, 1.5))
    ex.bump._made.append(0.0)
    # first recovery: a 360° turn in place to refresh the map, the mark kept
    assert ex.step(g, pose, True, 0.5) == Action.LEFT
    assert ex.mode == "refresh" and ex.bump_marks and ex.blacklist == [] and not ex.finished
    t, acts = 0.5, []
    while t < 19.0 and ex.goal is None:
        t = round(t + DT, 6)
        acts.append(ex.step(g, pose, True, t))
    # the turn took 12 s; stall_timeout (2 s) after it the marks were forgotten (before their
    # 20 s lifetime) and the doorway was open again
    assert acts[:110] == [Action.LEFT] * 110 and 14.0 <= t <= 16.0
    assert ex.bump_marks == [] and ex.goal is not None and ex.plan.ok and ex.blacklist == []
    assert ex.recoveries == 1


def test_frontiers_still_unreachable_after_the_recovery_are_blacklisted_and_end_it_walled_off():
    d = doorway_map(16).data.copy()
    d[28:33, 40:42] = OCCUPIED                 # a wall across the doorway (SLAM drew one)
    ex = Explorer(variant_explore("base"), PlannerConfig(), FollowerConfig(look_around=False), TURN)
    g = OccupancyGrid(d, 0.05, (0.0, 0.0))
    pose = (1.7, 1.5, 0.0)
    ex.step(g, pose, True, 0.0)
    assert not ex.plan.ok and ex.blacklist == [] and not ex.finished and ex.mode == "refresh"
    t = 0.0
    while t < 20.0 and not ex.finished:
        t = round(t + DT, 6)
        ex.step(g, pose, True, t)
    assert ex.finished and ex.end_reason == "walled_off"
    assert ex.blacklist and set(ex.blacklist_why) == {"walled_off"}
    assert 14.0 <= t <= 16.0                   # the 12 s turn, stall_timeout (2 s), one evaluation


@pytest.mark.parametrize("noise_recovery", [True, False])
def test_a_speck_of_map_noise_splitting_a_doorway_is_left_out_by_the_last_recovery(noise_recovery):
    # SLAM drew a wall end 2 x 2 cells into the middle of a 0.8 m doorway: two 0.35 m gaps,
    # neither wide enough for the body, and the refresh turn does not clear it
    d = doorway_map(16).data.copy()
    d[29:31, 40:42] = OCCUPIED
    g = OccupancyGrid(d, 0.05, (0.0, 0.0))
    cfg = dataclasses.replace(variant_explore("base"), noise_recovery=noise_recovery)
    ex = Explorer(cfg, PlannerConfig(), FollowerConfig(look_around=False), TURN)
    pose = (1.7, 1.5, 0.0)
    ex.step(g, pose, True, 0.0)
    assert not ex.plan.ok and ex.mode == "refresh"
    t = 0.0
    while t < 20.0 and not ex.finished and not ex.plan.ok:
        t = round(t + DT, 6)
        ex.step(g, pose, True, t)
    assert 14.0 <= t <= 16.0                   # the 12 s turn, stall_timeout (2 s), one evaluation
    if noise_recovery:
        # through the doorway, past the speck: the SLAM map itself is not changed
        assert ex.plan.ok and not ex.finished and ex.blacklist == [] and ex.goal[0] > 2.1
        assert any(x > 2.1 for x, _ in ex.path) and g.data[29, 40] == OCCUPIED
    else:
        assert ex.finished and ex.end_reason == "walled_off"


@pytest.mark.parametrize("noise_recovery", [True, False])
def test_a_doorway_the_robot_came_through_and_slam_drew_shut_is_reopened_by_its_trail(noise_recovery):
    # the robot drove from the right room through the doorway into the left one; then SLAM drew
    # a wall across most of the doorway (the wall twice, a few degrees apart) with a 0.1 m gap:
    # the frontier search gets through, the body does not
    cfg = dataclasses.replace(variant_explore("base"), noise_recovery=noise_recovery)
    ex = Explorer(cfg, PlannerConfig(), FollowerConfig(look_around=False), TURN)
    open_map = doorway_map(16)
    t = 0.0
    for i in range(16):                        # the way in, x 3.0 -> 1.5 m along y = 1.5 m
        ex.step(open_map, (3.0 - 0.1 * i, 1.5, math.pi), True, t)
        t = round(t + DT, 6)
    d = open_map.data.copy()
    d[22:36, 39:41] = OCCUPIED                 # 28 cells: a wall, not a speck
    shut = OccupancyGrid(d, 0.05, (0.0, 0.0))
    pose = (1.5, 1.5, math.pi)
    ex.step(shut, pose, True, t)
    while t < 40.0 and not ex.finished and not (ex.plan.ok and ex.goal[0] > 2.1):
        t = round(t + DT, 6)
        ex.step(shut, pose, True, t)
    if noise_recovery:
        assert ex.plan.ok and not ex.finished and ex.blacklist == []
        assert any(x > 2.1 for x, _ in ex.path) and shut.data[30, 39] == OCCUPIED
    else:
        assert ex.finished and ex.end_reason == "walled_off"


def test_clear_trail_frees_obstacles_within_the_radius_of_the_trail_only():
    d = np.full((20, 40), FREE, np.int8)
    d[:, 20] = OCCUPIED                        # a wall across at x = 1.0-1.05 m
    d[3, 5] = UNKNOWN
    g = OccupancyGrid(d, 0.05, (0.0, 0.0))
    out = clear_trail(g, [(0.5, 0.5), (0.8, 0.5), (1.1, 0.5), (5.0, 5.0)], 0.25)
    rows = np.nonzero(out.data[:, 20] == FREE)[0]
    # (1.1, 0.5) lies in cell (10, 22); cells (r, 20) with centres within 0.25 m of its centre
    assert rows.tolist() == list(range(6, 15))
    assert out.data[3, 5] == UNKNOWN and (g.data == d).all()


def test_remove_specks_frees_small_obstacle_groups_only():
    d = np.full((20, 20), FREE, np.int8)
    d[0, :] = OCCUPIED                          # a wall
    d[5:7, 5:7] = OCCUPIED                      # 4 cells: a speck
    d[10, 10:15] = OCCUPIED                     # 5 cells: kept
    d[15, 3] = d[16, 4] = OCCUPIED              # diagonal neighbours: one group of 2
    d[18, 18] = UNKNOWN
    g = OccupancyGrid(d, 0.05, (0.0, 0.0))
    out = remove_specks(g, 4)
    assert (out.data[0] == OCCUPIED).all() and (out.data[10, 10:15] == OCCUPIED).all()
    assert (out.data[5:7, 5:7] == FREE).all() and out.data[15, 3] == out.data[16, 4] == FREE
    assert out.data[18, 18] == UNKNOWN and (g.data == d).all()
    assert (remove_specks(g, 0).data == d).all()


def doorway_map(width_cells: int) -> OccupancyGrid:
    """Two rooms, 0.05 m cells, joined by a doorway of ``width_cells`` cells in a wall at
    x = 2.0 m; the right room is open (unknown) at its far end."""
    d = np.full((60, 100), UNKNOWN, np.int8)
    d[2:58, 2:80] = FREE
    d[0:2, 0:80] = d[58:60, 0:80] = OCCUPIED
    d[:, 0:2] = OCCUPIED
    d[2:58, 40:42] = OCCUPIED
    lo = 30 - width_cells // 2
    d[lo:lo + width_cells, 40:42] = FREE
    return OccupancyGrid(d, 0.05, (0.0, 0.0))


def _clearance(grid: OccupancyGrid, path) -> float:
    """Least distance from the path's segments (sampled every 1 cm) to an occupied cell centre."""
    rows, cols = np.nonzero(grid.data == OCCUPIED)
    obs = np.c_[grid.origin[0] + (cols + 0.5) * grid.resolution, grid.origin[1] + (rows + 0.5) * grid.resolution]
    best = math.inf
    for (x0, y0), (x1, y1) in zip(path, path[1:]):
        n = max(2, int(math.hypot(x1 - x0, y1 - y0) / 0.01))
        pts = np.c_[np.linspace(x0, x1, n), np.linspace(y0, y1, n)]
        best = min(best, float(np.sqrt(((pts[:, None, :] - obs[None]) ** 2).sum(-1)).min()))
    return best


def test_paths_keep_the_clearance_margin_where_there_is_room_and_use_narrow_doorways_anyway():
    pcfg = PlannerConfig()
    start, goal = (1.0, 0.5), (3.5, 2.6)   # the straight line would graze the door frame
    wide, narrow = doorway_map(16), doorway_map(9)   # 0.8 m and 0.45 m doorways
    for grid, least in [(wide, pcfg.robot_radius + pcfg.clearance), (narrow, pcfg.robot_radius)]:
        ex = Explorer(variant_explore("base"), pcfg, FollowerConfig(look_around=False), TURN)
        ex.step(grid, (*start, 0.0), True, 0.0)
        plan = ex._plan_to((*start, 0.0), goal)
        assert plan.ok
        # the margin is kept where it fits; a doorway too narrow for it is still used, at the
        # body's own clearance (cell quantisation costs at most half a cell)
        assert _clearance(grid, plan.points) >= least - grid.resolution / 2
    ex = Explorer(variant_explore("base"), PlannerConfig(clearance=0.0), FollowerConfig(look_around=False), TURN)
    ex.step(wide, (*start, 0.0), True, 0.0)
    assert _clearance(wide, ex._plan_to((*start, 0.0), goal).points) < pcfg.robot_radius + pcfg.clearance - 0.025


def two_door_map(wide_at: float) -> OccupancyGrid:
    """Two rooms, 0.05 m cells, 5 m × 6 m, split by a wall at x = 2.0 m with a 0.45 m doorway
    at y = 1 m (the body fits, the clearance margin does not) and a 1.0 m opening centred at
    y = ``wide_at``."""
    d = np.full((120, 100), FREE, np.int8)
    d[0:2, :] = d[-2:, :] = OCCUPIED
    d[:, 0:2] = d[:, -2:] = OCCUPIED
    d[:, 40:42] = OCCUPIED
    d[16:25, 40:42] = FREE                   # 0.45 m, centred at y = 1.0 m
    c = int(round(wide_at / 0.05))
    d[c - 10:c + 10, 40:42] = FREE           # 1.0 m
    return OccupancyGrid(d, 0.05, (0.0, 0.0))


def _crosses_wall_at(path) -> float:
    """y where the path crosses x = 2.025 m (the wall's middle)."""
    for (x0, y0), (x1, y1) in zip(path, path[1:]):
        if (x0 - 2.025) * (x1 - 2.025) <= 0 and x0 != x1:
            return y0 + (y1 - y0) * (2.025 - x0) / (x1 - x0)
    raise AssertionError("the path does not cross the wall")


@pytest.mark.parametrize("variant", ["base", "orient"])
def test_the_clearance_margin_is_not_worth_a_long_detour(variant):
    start, goal = (1.0, 1.0), (3.0, 1.0)
    far = two_door_map(5.0)       # round by the wide opening: ~10 m against 2 m by the doorway
    near = two_door_map(2.0)      # round by the wide opening: ~2.6 m
    cases = [(far, PlannerConfig(), 1.0), (far, PlannerConfig(band_detour=1e6), 5.0),
             (near, PlannerConfig(), 2.0)]
    for grid, pcfg, crossing in cases:
        ex = Explorer(variant_explore(variant), pcfg, FollowerConfig(look_around=False), TURN)
        ex.step(grid, (*start, 0.0), True, 0.0)
        plan = ex._plan_to((*start, 0.0), goal)
        assert plan.ok
        assert _crosses_wall_at(plan.points) == pytest.approx(crossing, abs=0.3)
        if crossing == 1.0:
            assert plan.length < 2.5
            assert _clearance(grid, plan.points) >= pcfg.robot_radius - grid.resolution / 2
        else:
            assert _clearance(grid, plan.points) >= pcfg.robot_radius + pcfg.clearance - grid.resolution / 2


def test_explorer_is_deterministic():
    def run():
        ex = Explorer(variant_explore("orient"), follower=FollowerConfig(look_around=True))
        g = corridor_map()
        return [ex.step(g, (1.0, 0.6, 0.3), k % 40 != 39, round(k * DT, 6)) for k in range(60)]
    assert run() == run()


def two_openings_room(east_open: bool = True) -> OccupancyGrid:
    """A 4 m × 2 m room: a 0.8 m doorway in the north wall near x = 1 m and, when ``east_open``,
    a 1.5 m opening in the east wall; unknown beyond both."""
    d = np.full((50, 90), UNKNOWN, np.int8)
    d[0:42, 0:82] = FREE
    d[0:2, 0:82] = OCCUPIED                 # south wall
    d[40:42, 0:82] = OCCUPIED               # north wall, y 2.0-2.1
    d[:42, 0:2] = OCCUPIED
    d[:42, 80:82] = OCCUPIED                # east wall, x 4.0-4.1
    d[40:42, 12:28] = FREE                  # the doorway, x 0.6-1.4 (0.8 m)
    if east_open:
        d[5:35, 80:82] = FREE               # the opening, y 0.25-1.75 (1.5 m)
    return OccupancyGrid(d, 0.05, (0.0, 0.0))


def test_orient_goes_for_the_long_frontiers_first_and_the_short_ones_after_instead_of_stopping():
    """orient's frontiers of 1 m and more are its goals while any is left: the long opening far
    off before the doorway next to the robot (the short gaps round furniture cost bench31/25-31
    12 points of coverage).  Once no long one is left, a doorway under 1 m is still explored,
    not taken as the end (a room of bench31/14 was given up behind a 0.95 m frontier)."""
    pose = (1.0, 1.5, math.pi / 2)                           # facing the doorway
    ex = Explorer(variant_explore("orient"), PlannerConfig(), FollowerConfig(look_around=False), TURN)
    ex.step(two_openings_room(), pose, True, 0.0)
    assert ex.goal is not None and ex.goal[0] > 3.9          # the east opening
    ex = Explorer(variant_explore("orient"), PlannerConfig(), FollowerConfig(look_around=False), TURN)
    ex.step(two_openings_room(east_open=False), pose, True, 0.0)
    assert not ex.finished and ex.goal is not None and ex.goal[1] > 1.9   # the doorway
    # without the preference the nearer doorway wins at once; with 1 m as the minimum the room
    # behind the doorway is given up
    plain = variant_explore("orient")
    plain.preferred_frontier_size = 0.0
    ex = Explorer(plain, PlannerConfig(), FollowerConfig(look_around=False), TURN)
    ex.step(two_openings_room(), pose, True, 0.0)
    assert ex.goal is not None and ex.goal[1] > 1.9
    strict = variant_explore("orient")
    strict.min_frontier_size, strict.preferred_frontier_size = 1.0, 0.0
    ex = Explorer(strict, PlannerConfig(), FollowerConfig(look_around=False), TURN)
    ex.step(two_openings_room(east_open=False), pose, True, 0.0)
    assert ex.finished and ex.end_reason == "fragmented"
