"""Exploration that finishes: oracle localisation, frontiers that survive expand, no livelock,
recovery before done, and why a session ended."""

from __future__ import annotations

import math
import subprocess
import sys

import numpy as np
import pytest

from recorder.agent.config import FollowerConfig, PlannerConfig
from recorder.agent.explorer import Explorer
from recorder.agent.frontiers import find_frontiers
from recorder.agent.mapproc import expand
from recorder.agent.planner import Plan
from recorder.config import make_config, variant_explore
from recorder.session import Session
from replay.grid import FREE, OCCUPIED, UNKNOWN, OccupancyGrid
from replay.log import LogReader, LogWriter
from replay.log.messages import SlamStatus
from replay.metrics.frontiers import reachable_frontiers
from replay.metrics.session import evaluate_log
from replay.slam.replay import ReplayError, replay_slam

TURN = math.radians(30.0)
DT = 0.1


@pytest.fixture(scope="module")
def oracle_log(tmp_path_factory):
    path = tmp_path_factory.mktemp("oracle") / "oracle.mcap"
    cfg = make_config("orient", ["recorder.duration=6", "recorder.localisation=oracle"])
    Session("bench31/03", cfg, seed=1).run(path)
    return path


def test_oracle_odometry_is_the_logged_true_pose_in_the_map_frame(oracle_log):
    with LogReader(oracle_log) as log:
        meta = log.metadata()
        T_wm = next(tf.matrix for tf in log.first("/tf_static") if tf.parent == "world" and tf.child == "map")
        gt = {m.log_time_ns: m.value.matrix for m in log.messages(["/ground_truth/pose"])}
        odom = {m.log_time_ns: m.value.matrix for m in log.messages(["/slam/odom"])}
        states = {m.value.state for m in log.messages(["/slam/status"])}
    assert meta["session"]["localisation"] == "oracle"
    assert states == {SlamStatus.ORACLE}
    assert len(odom) == 60 and odom.keys() == gt.keys()
    moved = 0.0
    for t, M in odom.items():
        want = np.linalg.inv(T_wm) @ gt[t]
        assert np.allclose(M[:2, 3], want[:2, 3], atol=1e-9)
        assert math.isclose(math.atan2(M[1, 0], M[0, 0]), math.atan2(want[1, 0], want[0, 0]), abs_tol=1e-9)
        moved = max(moved, abs(math.atan2(M[1, 0], M[0, 0])))
    assert moved > 0.5  # the look-around turned: the poses are not all the start


def test_oracle_log_replays_bit_exact_and_is_labelled_oracle(oracle_log):
    res = replay_slam(oracle_log, None, check=True)
    assert res.divergence is None and res.compared >= 120 and res.losses == 0
    assert evaluate_log(oracle_log).label == "orient [oracle]"


def test_a_session_recorded_off_its_preset_says_so_in_its_label(tmp_path):
    """A result's label says what ran: keys set away from the variant's preset are named in it, so
    a report of such sessions alone is not taken for the preset's (the session length, mode and
    localisation are the session's, not the preset's, and the oracle log above is plain)."""
    path = tmp_path / "set.mcap"
    cfg = make_config("orient", ["recorder.duration=1", "explore.preferred_frontier_size=1.5",
                                 "recorder.compression=lz4"])
    Session("bench31/03", cfg, seed=0).run(path)
    with LogReader(path) as log:
        assert log.metadata()["session"]["changes"] == '["explore.preferred_frontier_size=1.5"]'
    assert evaluate_log(path).label == "orient [set: explore.preferred_frontier_size=1.5]"


def test_a_key_the_label_names_as_set_is_not_named_again_beside_the_preset(tmp_path):
    from replay.metrics.report import name_groups
    paths = [tmp_path / "plain.mcap", tmp_path / "set.mcap"]
    for path, extra in zip(paths, ([], ["Odom/GuessReverse=1"])):
        Session("bench31/03", make_config("orient", ["recorder.duration=1"] + extra), seed=0).run(path)
    names, warn = name_groups([evaluate_log(p, keep_maps=False) for p in paths])
    assert names == ["orient", "orient [set: slam.Odom/GuessReverse=1.0]"] and warn == []


def test_a_slam_log_rebuilt_on_the_true_pose_and_a_log_without_one(recorded_log, tmp_path):
    out = tmp_path / "oracle_replay.mcap"
    res = replay_slam(recorded_log, out, localisation="oracle")
    assert res.losses == 0 and out.exists()
    m = evaluate_log(out)
    assert m.localisation == "oracle" and "localisation=oracle" in m.label
    # the same log without /ground_truth/pose: oracle localisation is a clear error
    bare = tmp_path / "bare.mcap"
    with LogReader(recorded_log) as log, LogWriter(bare, background=False) as w:
        for name, rec in log.metadata().items():
            w.add_metadata(name, rec)
        for msg in log.messages(decode="raw"):
            if msg.topic == "/ground_truth/pose":
                continue
            if msg.topic not in w.message_counts:
                w.register(msg.topic, msg.msgtype)
            w.write_raw(msg.topic, msg.value, msg.log_time_ns)
    with pytest.raises(ReplayError, match="/ground_truth/pose"):
        replay_slam(bare, None, localisation="oracle")


def test_an_unknown_localisation_names_the_allowed_ones(tmp_path):
    r = subprocess.run([sys.executable, "-m", "recorder.cli", "session", "--scene", "bench31/03", "--duration",
                        "1", "--set", "recorder.localisation=gps", "-o", str(tmp_path / "x.mcap")],
                       capture_output=True, text=True)
    assert r.returncode == 2
    assert len(r.stderr.strip().splitlines()) == 1 and "slam, oracle" in r.stderr
    assert not (tmp_path / "x.mcap").exists()


def noisy_wall_room() -> OccupancyGrid:
    """A 3 m × 2 m room, 0.05 m cells, open to the unknown along its whole 3 m top side, where
    the far wall SLAM half saw left single obstacle hits every 0.5 m, one cell beyond the
    edge of the free space."""
    d = np.full((60, 80), UNKNOWN, np.int8)
    d[2:40, 2:62] = FREE
    d[0:2, 0:64] = OCCUPIED
    d[0:40, 0:2] = OCCUPIED
    d[0:40, 62:64] = OCCUPIED
    d[41, 5:60:10] = OCCUPIED
    return OccupancyGrid(d, 0.05, (0.0, 0.0))


def test_a_long_noisy_frontier_survives_expand():
    g = noisy_wall_room()
    robot = (1.5, 1.0)
    # on the pooled, grown map the 3 m opening falls apart into pieces under 0.75 m ...
    pooled = find_frontiers(expand(g), robot, 0.0)
    assert pooled and max(f.size for f in pooled) < 0.75
    # ... on the SLAM map, where the explorer looks, it is one frontier of nearly 3 m
    ex = Explorer(variant_explore("expand"), PlannerConfig(), FollowerConfig(look_around=False), TURN)
    ex.step(g, (robot[0], robot[1], math.pi / 2), True, 0.0)
    assert not ex.finished and ex.goal is not None and ex.plan.ok
    assert max(s.frontier.size for s in ex.frontiers) > 2.5
    # the paper's reading (frontiers on the planning map) ends exploration here
    cfg = variant_explore("expand")
    cfg.frontier_map = "planning"
    ex = Explorer(cfg, PlannerConfig(), FollowerConfig(look_around=False), TURN)
    ex.step(g, (robot[0], robot[1], math.pi / 2), True, 0.0)
    assert ex.finished and ex.end_reason == "fragmented"


def test_an_obstacle_drawn_over_the_robot_does_not_end_exploration():
    """bench31/31 (SLAM, orient, seed 2) ended "explored" at 46 % with 15 frontiers reachable:
    SLAM had drawn an obstacle over the robot's cell, the nearest free cell was a pocket of one
    cell inside it, and the frontier search from there found nothing."""
    d = np.full((60, 80), FREE, np.int8)
    d[0, :] = d[-1, :] = d[:, 0] = OCCUPIED
    d[:, 79] = UNKNOWN                      # the room is open to the east: a 2.9 m frontier
    d[1:59, 78] = FREE
    d[28:33, 18:23] = OCCUPIED              # noise over the robot at cell (30, 20) ...
    d[30, 21] = FREE                        # ... walling in one free cell next to it
    g = OccupancyGrid(d, 0.05, (0.0, 0.0))
    robot = (20.5 * 0.05, 30.5 * 0.05)
    assert find_frontiers(g, robot, 0.0) == []          # the search from that pocket
    ex = Explorer(variant_explore("orient"), PlannerConfig(), FollowerConfig(look_around=False), TURN)
    ex.step(g, (robot[0], robot[1], 0.0), True, 0.0)
    assert not ex.finished and ex.end_reason is None
    assert ex.goal is not None and ex.goal[0] > 3.5 and ex.plan.ok
    assert [round(s.frontier.size, 2) for s in ex.frontiers] == [2.9]   # the east opening, 58 cells


def test_a_pocket_of_noise_round_an_unknown_robot_cell_does_not_end_exploration():
    """bench31/27 (SLAM, base and bump, seed 0, at e14a1ba) ended "fragmented" at 74 % with 5
    frontiers reachable: the robot's cell was unknown inside a ring SLAM had drawn round it, the
    nearest free cell was a one-cell pocket in the ring, and the search from there found only a
    frontier shorter than the minimum.  Not an obstacle on the robot, so the occupied-cell rule
    did not apply."""
    d = np.full((60, 80), FREE, np.int8)
    d[0, :] = d[-1, :] = d[:, 0] = OCCUPIED
    d[:, 79] = UNKNOWN                      # the room is open to the east: a 2.9 m frontier
    d[1:59, 78] = FREE
    d[28:33, 18:23] = OCCUPIED              # a ring of noise round the robot at cell (30, 20) ...
    d[29:32, 19:22] = UNKNOWN               # ... unknown inside, the robot's cell too ...
    d[30, 21] = FREE                        # ... but for one free cell next to it
    g = OccupancyGrid(d, 0.05, (0.0, 0.0))
    robot = (20.5 * 0.05, 30.5 * 0.05)
    cfg = variant_explore("base")
    assert all(f.size < cfg.min_frontier_size for f in find_frontiers(g, robot, 0.0))  # from the pocket
    ex = Explorer(cfg, PlannerConfig(), FollowerConfig(look_around=False), TURN)
    ex.step(g, (robot[0], robot[1], 0.0), True, 0.0)
    assert not ex.finished and ex.end_reason is None
    assert ex.goal is not None and ex.goal[0] > 3.5 and ex.plan.ok
    # a robot on a free cell is searched from as it stands: a pocket round it is its own business
    d2 = d.copy()
    d2[30, 20] = FREE
    ex = Explorer(cfg, PlannerConfig(), FollowerConfig(look_around=False), TURN)
    ex.step(OccupancyGrid(d2, 0.05, (0.0, 0.0)), (robot[0], robot[1], 0.0), True, 0.0)
    assert ex.finished and ex.end_reason == "fragmented"


def test_nothing_left_ends_with_explored():
    ex = Explorer(variant_explore("orient"), follower=FollowerConfig(look_around=False))
    d = np.zeros((20, 20), np.int8)
    d[0, :] = d[-1, :] = d[:, 0] = d[:, -1] = OCCUPIED
    assert ex.step(OccupancyGrid(d, 0.05, (0.0, 0.0)), (0.5, 0.5, 0.0), True, 0.0).name == "STAY"
    assert ex.finished and ex.end_reason == "explored"


def test_two_goals_that_alternate_are_both_blacklisted_within_the_progress_timeout():
    ex = Explorer(variant_explore("orient"), follower=FollowerConfig(look_around=False))
    a, b = (1.0, 0.0), (-1.0, 0.0)
    far = Plan(True, [(0.0, 0.0), (1.0, 0.0)], 1.0, 1.0)
    t, kept = 0.0, []
    while t < 120.0 and len(ex.blacklist) < 2:
        goal = a if round(t) % 2 == 0 else b
        # pose jitter: the paths get a millimetre shorter now and then, which is no progress
        plan = Plan(True, far.points, far.length - 0.001 * (round(t) % 3), far.cost)
        kept.append(ex._set_goal(goal, plan, t))
        t = round(t + 1.0, 6)
    assert sorted(ex.blacklist) == [b, a] and set(ex.blacklist_why) == {"no_progress"}
    assert t <= ex.cfg.progress_timeout + 4.0   # the timeout, and one evaluation period for each
    # real progress (the path 0.1 m shorter each second) keeps a goal for as long as it lasts
    ex = Explorer(variant_explore("orient"), follower=FollowerConfig(look_around=False))
    for k in range(60):
        assert ex._set_goal(a, Plan(True, far.points, 10.0 - 0.15 * k, 1.0), float(k))
    assert ex.blacklist == []


def test_a_goal_taken_up_again_from_farther_away_is_kept_while_its_path_shrinks():
    """bench31/15 (oracle, seed 1): a frontier pursued for a few seconds from 4.5 m, left for a
    room elsewhere, taken up again from 7.5 m and driven toward was blacklisted for no progress
    with its path still shrinking (the best length was the one from the start), and the session
    ended done at 76.5 % with that room unseen."""
    ex = Explorer(variant_explore("orient"), follower=FollowerConfig(look_around=False))
    a, other = (-2.8, 3.6), (-3.5, -1.5)
    pts = [(0.0, 0.0), (1.0, 0.0)]
    for k in range(4):                           # pursued from the start, 4.5 m, no progress
        assert ex._set_goal(a, Plan(True, pts, 4.5, 1.0), float(k))
    for k in range(4, 40):                       # another room explored meanwhile
        assert ex._set_goal(other, Plan(True, pts, 5.0 - 0.1 * k, 1.0), float(k))
    for k in range(40, 80):                      # back from 7.5 m, 0.05 m nearer each second
        assert ex._set_goal(a, Plan(True, pts, 7.5 - 0.05 * (k - 40), 1.0), float(k)), k
    assert ex.blacklist == []
    # taken up again and not driven toward, it is still blacklisted in time
    for k in range(80, 160):
        if not ex._set_goal(other, Plan(True, pts, 9.0, 1.0), float(k)):
            break
    assert ex.blacklist == [other] and k <= 80 + ex.cfg.progress_timeout + 2


def test_a_session_cut_by_its_duration_says_so(recorded_log):
    with LogReader(recorded_log) as log:
        result = log.metadata()["result"]
    assert result["end_reason"] == "duration" and result["done"] == "false"
    m = evaluate_log(recorded_log)
    assert m.end_reason == "duration" and m.reachable_left is None
    assert m.time_shares is not None and abs(sum(m.time_shares.values()) - 1.0) < 1e-5
    assert m.time_shares["look_around"] == pytest.approx(1.0)  # 8 s: the 12 s look-around is under way


def test_the_done_check_finds_a_reachable_frontier_and_respects_walls():
    # an open side 1 m wide that the robot can drive to
    d = np.full((40, 60), UNKNOWN, np.int8)
    d[2:38, 2:40] = FREE
    d[0:2, 0:42] = d[38:40, 0:42] = OCCUPIED
    d[:, 0:2] = OCCUPIED
    d[2:38, 40:42] = OCCUPIED
    d[14:34, 40:42] = FREE                        # a 1 m gap in the right wall, unknown beyond
    g = OccupancyGrid(d, 0.05, (0.0, 0.0))
    found = reachable_frontiers(g, (0.5, 0.5), 0.2, 0.25)
    assert len(found) == 1 and found[0][2] == pytest.approx(1.0)
    assert reachable_frontiers(g, (0.5, 0.5), 0.2, 0.25, exclude=[found[0][:2]]) == []
    # the gap narrowed to 0.3 m: the 0.4 m body cannot pass, so nothing is reachable
    d2 = d.copy()
    d2[14:34, 40:42] = OCCUPIED
    d2[22:28, 40:42] = FREE
    assert reachable_frontiers(OccupancyGrid(d2, 0.05, (0.0, 0.0)), (0.5, 0.5), 0.2, 0.25) == []


@pytest.mark.slow
def test_a_session_that_reports_done_leaves_no_reachable_frontier(tmp_path):
    path = tmp_path / "done.mcap"
    res = Session("bench31/03", make_config("orient", ["recorder.duration=240"]), seed=0).run(path)
    assert res.done and res.end_reason in ("explored", "fragmented", "blacklisted", "walled_off")
    m = evaluate_log(path)
    assert m.end_reason == res.end_reason
    assert m.reachable_left == 0


def _rows(variant: str, cov: float, finished_every: int, rng) -> list[dict]:
    rows = []
    for sc in range(8):
        for seed in range(3):
            rows.append(dict(label=variant, variant=variant, mode="rgbd", localisation="slam", scene=f"s{sc}",
                             seed=seed, size="large" if sc >= 4 else "small",
                             coverage_rel_240=cov + float(rng.normal(0, 0.03)), finished=sc % finished_every == 0,
                             finish_time_s=100.0, planned_s=240.0, duration_s=240.0, losses=int(rng.integers(0, 3))))
    return rows


def test_effects_have_bootstrap_intervals_that_see_a_real_gain_and_not_an_absent_one():
    from replay.metrics.report import effects
    rng = np.random.default_rng(7)
    rows = _rows("base", 0.60, 2, rng) + _rows("bump", 0.75, 1, rng) + _rows("expand", 0.75, 1, rng)
    eff = {(e["from"], e["to"]): e for e in effects(rows)}
    gain = eff[("base", "bump")]
    lo, hi = gain["coverage_rel_large_240"]["ci95"]
    assert 0.0 < lo < 0.15 < hi              # a real +15 points: the interval excludes 0
    assert gain["finished"]["diff"] == pytest.approx(4.0)   # 4 more of 8 scenes finish
    lo, hi = eff[("bump", "expand")]["coverage_rel_large_240"]["ci95"]
    assert lo < 0.0 < hi                     # no effect: the interval holds 0
    assert effects(rows) == effects(rows)    # seeded: the same report twice
