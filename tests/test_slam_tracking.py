"""SLAM on frames rendered in the simulator: odometry, loss, relocalisation, loops, determinism."""

from __future__ import annotations

import dataclasses
import math
import time
from pathlib import Path

import numpy as np
import pytest

from recorder.agent.actions import Action
from recorder.sim import World, generate_apartment
from replay.camera import PinholeCamera
from replay.config import apply_overrides
from replay.geometry import matrix_to_se2, se2_to_matrix, wrap_angle
from replay.slam import Slam, SlamConfig, Tracking

DT_NS = 100_000_000
CAMERA = PinholeCamera.from_hfov(160, 120, 90.0)
# The simulator renders with its principal point half a pixel right of the nominal
# (W - 1) / 2 (measured: depth reprojection residuals drop 7x with it).  SLAM gets the
# camera the images really have.
SLAM_CAMERA = dataclasses.replace(CAMERA, cx=CAMERA.cx + 0.5)
# The corners as they were before GFTT/QualityLevel 0.001 and Odom/DegenerateCorners (both the
# defaults since): tests about a fault those two also mend set them back, so that the fault shows.
OLD_CORNERS = ["GFTT/QualityLevel=0.01", "Odom/DegenerateCorners=false"]


@pytest.fixture(scope="module")
def world():
    spec = generate_apartment(1, 40.0)
    with World(spec, CAMERA) as w:
        yield w


def _error(world, start, out) -> tuple[float, float]:
    """(position error m, |yaw error| deg) of a SLAM pose against the truth in the map frame."""
    truth = np.linalg.inv(se2_to_matrix(*start)) @ se2_to_matrix(*world.pose)
    x, y, yaw = matrix_to_se2(np.linalg.inv(truth) @ out.pose)
    return math.hypot(x, y), abs(math.degrees(wrap_angle(yaw)))


def _drive(scene: str, x: float, y: float, yaw_deg: float, actions, overrides) -> tuple[float, float, list]:
    """SLAM with ``overrides`` on a drive of ``actions`` from a pose in a bench scene: the final
    position and heading errors against the truth, and every frame's output."""
    from recorder.sim.suites import load_scene

    with World(load_scene(scene), CAMERA) as w:
        assert w.set_pose(x, y, math.radians(yaw_deg))
        slam = Slam(apply_overrides(SlamConfig(), overrides), SLAM_CAMERA)
        start, outs = _run(w, slam, actions)
        dist, dyaw = _error(w, start, outs[-1])
    return dist, dyaw, outs


def _open_heading(world, length: float) -> float:
    """A heading from the start along which the robot can drive ``length`` metres (plus margin)."""
    x0, y0, yaw0 = world.spec.start
    for k in range(36):
        yaw = yaw0 + math.radians(10 * k)
        if all(not world.collides(x0 + d * math.cos(yaw), y0 + d * math.sin(yaw))
               for d in np.arange(0.1, length + 0.6, 0.1)):
            return yaw
    raise AssertionError("no open heading at the start")


def _run(world, slam, actions, start=None):
    start = start or world.pose
    outs = []
    for k, a in enumerate(actions):
        rgb, depth = world.render()
        outs.append(slam.step(rgb, depth, k * DT_NS))
        if a is not None:
            world.step(a)
    return start, outs


def test_straight_drive_of_one_metre_is_estimated_within_3cm_and_1deg(world):
    x0, y0, _ = world.spec.start
    world.set_pose(x0, y0, _open_heading(world, 1.0))
    slam = Slam(SlamConfig(), SLAM_CAMERA)
    start, outs = _run(world, slam, [Action.FORWARD] * 40 + [None])
    assert all(o.tracking != Tracking.LOST for o in outs)
    dist, dyaw = _error(world, start, outs[-1])
    assert math.hypot(*outs[-1].pose2d[:2]) == pytest.approx(1.0, abs=0.03)
    assert dist < 0.03 and dyaw < 1.0


def test_turn_in_place_of_360_degrees_is_estimated_within_2deg_and_5cm(world):
    world.set_pose(*world.spec.start)
    cfg = apply_overrides(SlamConfig(), ["RGBD/LoopClosure=false"])
    slam = Slam(cfg, SLAM_CAMERA)
    start, outs = _run(world, slam, [Action.LEFT] * 120 + [None])
    assert all(o.tracking != Tracking.LOST for o in outs)
    dist, dyaw = _error(world, start, outs[-1])
    assert dyaw < 2.0 and dist < 0.05
    # the half-turn is seen as a half-turn, not as identity
    assert abs(outs[60].pose2d[2]) == pytest.approx(math.pi, abs=math.radians(3))


def test_textureless_or_depthless_frame_raises_lost_instead_of_returning_identity(world):
    world.set_pose(*world.spec.start)
    slam = Slam(SlamConfig(), SLAM_CAMERA)
    _, outs = _run(world, slam, [Action.LEFT] * 10)
    good = outs[-1]
    assert good.tracking == Tracking.OK and abs(good.pose2d[2]) > math.radians(20)
    h, w = CAMERA.height, CAMERA.width
    # a plain wall filling the view: no texture and one plane, nothing constrains the motion
    plain = slam.step(np.full((h, w, 3), 128, np.uint8), np.full((h, w), 0.6, np.float32), 10 * DT_NS)
    assert plain.tracking == Tracking.LOST and plain.n_losses == 1
    assert np.array_equal(plain.pose, good.pose)       # the last good pose, not identity
    nodepth = slam.step(world.render()[0], np.zeros((h, w), np.float32), 11 * DT_NS)
    assert nodepth.tracking == Tracking.LOST and nodepth.n_losses == 1   # one loss event, still lost
    nan = slam.step(world.render()[0], np.full((h, w), np.nan, np.float32), 12 * DT_NS)
    assert nan.tracking == Tracking.LOST


def test_revisiting_a_place_after_a_loss_relocalises_and_resumes_tracking(world):
    world.set_pose(*world.spec.start)
    slam = Slam(SlamConfig(), SLAM_CAMERA)
    start, outs = _run(world, slam, [Action.LEFT] * 40)    # keyframes over 120° of view
    h, w = CAMERA.height, CAMERA.width
    t = len(outs)
    # blinded for 2 s while turning back 60°
    for _ in range(20):
        out = slam.step(world.render()[0], np.zeros((h, w), np.float32), t * DT_NS)
        assert out.tracking == Tracking.LOST
        world.step(Action.RIGHT)
        t += 1
    states = []
    for _ in range(10):
        rgb, depth = world.render()
        out = slam.step(rgb, depth, t * DT_NS)
        states.append(out.tracking)
        t += 1
    assert Tracking.RELOCALISED in states
    assert states[-1] == Tracking.OK and out.n_losses == 1
    dist, dyaw = _error(world, start, out)
    assert dist < 0.05 and dyaw < 2.0


def _out_and_back(world) -> list:
    """Look around, drive out 1 m, turn back, return, turn to the start heading."""
    x0, y0, yaw0 = world.spec.start
    heading = _open_heading(world, 1.0)
    world.set_pose(x0, y0, yaw0)
    turn = int(round(math.degrees(wrap_angle(heading - yaw0)) / 3.0)) % 120
    return ([Action.LEFT] * (120 + turn) + [Action.FORWARD] * 40 + [Action.LEFT] * 60
            + [Action.FORWARD] * 40 + [Action.LEFT] * 60 + [None])


def test_loop_back_to_the_start_closes_and_shrinks_the_final_error(world):
    # one drive, rendered once: both SLAM runs see the same frames (renders are deterministic)
    actions = _out_and_back(world)
    start = world.pose
    frames = []
    for a in actions:
        frames.append(world.render())
        if a is not None:
            world.step(a)
    errors = {}
    for loop in (False, True):
        cfg = apply_overrides(SlamConfig(), [f"RGBD/LoopClosure={'true' if loop else 'false'}"])
        slam = Slam(cfg, SLAM_CAMERA)
        outs = [slam.step(rgb, depth, k * DT_NS) for k, (rgb, depth) in enumerate(frames)]
        dist, dyaw = _error(world, start, outs[-1])
        errors[loop] = (dist, dyaw, outs[-1].n_loop_closures)
    assert errors[False][2] == 0 and errors[True][2] >= 1
    assert errors[True][0] < errors[False][0]
    assert errors[True][0] < 0.03 and errors[True][1] < 1.0


def _same_estimate(a, b) -> bool:
    return a.pose.tobytes() == b.pose.tobytes() and \
        (a.fitness, a.inlier_rmse, a.tracking, a.n_keyframes, a.n_loop_closures, a.n_losses) == \
        (b.fitness, b.inlier_rmse, b.tracking, b.n_keyframes, b.n_loop_closures, b.n_losses)


def _same_grid(a, b) -> bool:
    if a.grid is None or b.grid is None:
        return a.grid is None and b.grid is None
    return a.grid.origin == b.grid.origin and a.grid.data.tobytes() == b.grid.data.tobytes()


def test_the_loop_detection_thread_shows_each_loop_one_frame_later_whatever_its_timing(world, monkeypatch):
    """Rtabmap/DetectionThread: the loop detection of a map update runs beside the next frame's
    tracking.  On the same frames, every estimate is the one-thread run's but on the map updates
    that closed a loop, whose pose is still the one before it (the next frame has the
    correction); the map, which moves a keyframe's scan only when the graph moved it by half a
    cell or 0.3 deg, differs in a few cells; and a detection slowed down changes no byte."""
    from replay.slam.loops import LoopCloser

    actions = _out_and_back(world)
    frames = []
    for a in actions:
        frames.append(world.render())
        if a is not None:
            world.step(a)

    def run(thread: bool) -> list:
        slam = Slam(apply_overrides(SlamConfig(), [f"Rtabmap/DetectionThread={str(thread).lower()}"]), SLAM_CAMERA)
        return [slam.step(rgb, depth, k * DT_NS) for k, (rgb, depth) in enumerate(frames)]

    one, two = run(False), run(True)
    closed = [k for k in range(1, len(one)) if one[k].n_loop_closures > one[k - 1].n_loop_closures]
    assert closed, "the drive closes no loop"
    differ = [k for k in range(len(one)) if not _same_estimate(one[k], two[k])]
    assert differ and set(differ) <= set(closed), (differ, closed)
    for k in differ:
        assert two[k].n_loop_closures == one[k - 1].n_loop_closures   # not yet counted
        if k + 1 < len(one):
            assert _same_estimate(one[k + 1], two[k + 1])
    for a, b in zip(one, two):
        assert (a.grid is None) == (b.grid is None)
        if a.grid is not None:
            assert a.grid.origin == b.grid.origin and a.grid.data.shape == b.grid.data.shape
            known = np.count_nonzero((a.grid.data >= 0) | (b.grid.data >= 0))
            assert np.count_nonzero(a.grid.data != b.grid.data) <= 0.005 * known

    detect = LoopCloser.detect

    def slow(self):
        time.sleep(0.03)
        return detect(self)

    monkeypatch.setattr(LoopCloser, "detect", slow)
    slowed = run(True)
    assert all(_same_estimate(a, b) and _same_grid(a, b) for a, b in zip(two, slowed))


def test_corners_tracked_in_two_halves_are_those_of_one_call(world):
    """The corners' Lucas–Kanade tracking, split over two cores (replay/slam/flow.py), gives the
    one call's tracks and statuses bit for bit, both ways."""
    import cv2

    from replay.slam import flow
    from replay.slam.threads import cores

    if cores() < 2:
        pytest.skip("one core: the corners are tracked in one piece")
    world.set_pose(*world.spec.start)
    grays = []
    for a in (Action.LEFT, Action.FORWARD, None):
        grays.append(cv2.cvtColor(world.render()[0], cv2.COLOR_RGB2GRAY))
        if a is not None:
            world.step(a)
    for prev, cur in zip(grays[:-1], grays[1:]):
        pts = cv2.goodFeaturesToTrack(prev, maxCorners=500, qualityLevel=0.001, minDistance=5, blockSize=5)
        assert len(pts) >= 2 * flow._SPLIT_MIN
        whole = flow._track_both_ways(prev, cur, pts, 15, 2)
        halves = flow.track_both_ways(prev, cur, pts, 15, 2)
        assert all(a.tobytes() == b.tobytes() and a.shape == b.shape for a, b in zip(whole, halves))
        assert np.count_nonzero(whole[1]) > 0.5 * len(pts)


def test_two_runs_on_the_same_frames_give_identical_outputs(world):
    world.set_pose(*world.spec.start)
    frames = []
    for a in [Action.LEFT] * 30 + [Action.FORWARD] * 15:
        frames.append(world.render())
        world.step(a)
    runs = []
    for _ in range(2):
        slam = Slam(SlamConfig(), SLAM_CAMERA)
        runs.append([slam.step(rgb, d, k * DT_NS) for k, (rgb, d) in enumerate(frames)])
    for a, b in zip(*runs):
        assert a.pose.tobytes() == b.pose.tobytes()
        assert (a.fitness, a.inlier_rmse, a.tracking, a.n_keyframes) == (b.fitness, b.inlier_rmse, b.tracking,
                                                                          b.n_keyframes)
        assert (a.grid is None) == (b.grid is None)
        if a.grid is not None:
            assert a.grid.origin == b.grid.origin and a.grid.data.tobytes() == b.grid.data.tobytes()


def test_reset_countdown_restarts_tracking_from_the_last_pose_when_relocalisation_fails(world):
    world.set_pose(*world.spec.start)
    # relocalisation made impossible: no near keyframes searched, no appearance match enough (and no
    # loop: across the restart one closes at once, correcting the 3° the robot turned while lost)
    cfg = apply_overrides(SlamConfig(), ["Odom/ResetCountdown=5", "RGBD/LocalRadius=0.0",
                                         "Vis/MinInliers=10000", "RGBD/LoopClosure=false"])
    slam = Slam(cfg, SLAM_CAMERA)
    _, outs = _run(world, slam, [Action.LEFT] * 5)
    last = outs[-1]
    h, w = CAMERA.height, CAMERA.width
    lost = slam.step(world.render()[0], np.zeros((h, w), np.float32), 5 * DT_NS)
    assert lost.tracking == Tracking.LOST
    states = [slam.step(*world.render(), (6 + k) * DT_NS) for k in range(6)]
    assert [o.tracking for o in states[:4]] == [Tracking.LOST] * 4
    assert states[4].tracking == Tracking.OK and states[4].is_keyframe
    assert np.array_equal(states[4].pose, last.pose) and states[-1].n_losses == 1


def test_a_heading_broken_by_a_reset_is_repaired_by_a_loop_found_by_appearance(world):
    """Blind while turning back 60°, tracking restarts at the last pose (Odom/ResetCountdown): its
    heading is 60° off, so no keyframe near the estimate shows what the camera sees. Turning on
    over the places seen before the loss, a loop found by appearance (RGBD/LoopByAppearance)
    corrects the heading; without it, the error stays."""
    world.set_pose(*world.spec.start)
    h, w = CAMERA.height, CAMERA.width
    frames, actions = [], [Action.LEFT] * 40 + [Action.RIGHT] * 20 + [Action.RIGHT] * 30 + [None]
    for k, a in enumerate(actions):
        rgb, depth = world.render()
        frames.append((rgb, np.zeros((h, w), np.float32) if 40 <= k < 60 else depth))
        if a is not None:
            world.step(a)
    start = world.spec.start
    errors = {}
    for appearance in (False, True):
        # relocalisation against near keyframes off, so that tracking restarts (the 20th lost
        # frame is not one that also tries appearance)
        cfg = apply_overrides(SlamConfig(), ["Odom/ResetCountdown=1", "RGBD/LocalRadius=0.0",
                                             f"RGBD/LoopByAppearance={'true' if appearance else 'false'}",
                                             "RGBD/ProximityMinAge=5"])
        slam = Slam(cfg, SLAM_CAMERA)
        outs = [slam.step(rgb, depth, k * DT_NS) for k, (rgb, depth) in enumerate(frames)]
        assert outs[60].tracking == Tracking.OK and outs[60].n_losses == 1   # restarted, not relocalised
        errors[appearance] = (*_error(world, start, outs[-1]), outs[-1].n_loop_closures)
    assert errors[False][1] > 45.0                          # the reset's heading, never repaired
    assert errors[True][2] >= 1 and errors[True][1] < 3.0 and errors[True][0] < 0.1


@pytest.mark.parametrize("prior,features,planar", [(True, False, False), (False, True, False),
                                                    (False, False, True), (False, False, False)])
def test_turning_in_front_of_a_plain_wall_is_tracked_with_the_degenerate_motion_prior(prior, features, planar):
    # bench31/07 starts 0.5 m from a plain wall: every surface in view is that wall, so the
    # registration slides along it; only the motion guess says the robot did not.  The
    # frame-to-frame feature odometry (Odom/FeatureFallback, with Odom/FeatureCheck and the
    # corners' start, Odom/GuessCorners) holds the turn too, and so does the planar fallback
    # alone (Odom/PlanarFallback, on by default).
    from recorder.sim.suites import load_scene

    spec = load_scene("bench31/07")
    with World(spec, CAMERA) as w:
        w.set_pose(*spec.start)
        slam = Slam(apply_overrides(SlamConfig(), [f"Odom/DegenerateMotionPrior={str(prior).lower()}",
                                                   f"Odom/FeatureFallback={str(features).lower()}",
                                                   f"Odom/FeatureCheck={str(features).lower()}",
                                                   f"Odom/PlanarFallback={0.01 if planar else 0}",
                                                   f"Odom/GuessCorners={str(features).lower()}",
                                                   # with the prior off, the turn from planes keeps
                                                   # hybrid's slide: 16 cm on the planar fallback
                                                   # alone (1 cm at the defaults)
                                                   "Odom/DegenerateTurnFromPlanes=false"]),
                    SLAM_CAMERA)
        start, outs = _run(w, slam, [Action.LEFT] * 30 + [None])
        lost = sum(o.tracking == Tracking.LOST for o in outs)
        if prior or features or planar:
            dist, dyaw = _error(w, start, outs[-1])
            assert lost == 0 and dyaw < 2.0 and dist < (0.1 if features else 0.05)
        else:
            assert lost > 20   # what they are for: without any of them the whole turn is lost


def test_turning_back_and_forth_at_a_slanted_plain_wall_is_tracked_by_the_last_resort_strategy():
    # bench31/08, 0.45 m from a wall seen at a slant (a pose a closed-loop session reached):
    # point-to-plane slides along the wall and intensity finds too little texture on a
    # 3° turn, hybrid holds.  Losing track here made the recovery turn and the path
    # follower undo each other for 30 s, frame after frame.
    from recorder.sim.suites import load_scene

    with World(load_scene("bench31/08"), CAMERA) as w:
        assert w.set_pose(5.2419, 2.0400, math.radians(24.12))
        slam = Slam(SlamConfig(), SLAM_CAMERA)
        start, outs = _run(w, slam, [Action.RIGHT, Action.LEFT] * 10 + [None])
        assert [o.tracking for o in outs].count(Tracking.LOST) == 0
        dist, dyaw = _error(w, start, outs[-1])
        assert dist < 0.03 and dyaw < 1.0


def _planar_config(*extra: str) -> SlamConfig:
    return apply_overrides(SlamConfig(), ["Odom/Strategy=planar_intensity", "Odom/FallbackStrategy=intensity",
                                          "Odom/DepthOutlierTrunc=0.3", "Odom/DepthHuberDelta=0.2", *extra])


def test_the_feature_check_does_not_trust_the_corners_forward_motion_over_the_dense_estimate(world):
    """The corners' forward motion is noisier than a dense estimate's.  Checked at 2 cm
    (Odom/FeatureCheckTranslation), the check took it over planar_intensity's where the two
    differed, and a 1 m drive ended 12 cm off; at the default the turn alone is checked.  With
    the photometric judge (Odom/FeatureCheckPhotometric, the default) even the 2 cm check keeps
    the dense estimate where the view agrees with the keyframe better there."""
    x0, y0, _ = world.spec.start
    drift = {}
    for name, extra in (("2 cm", ["Odom/FeatureCheckTranslation=0.02", "Odom/FeatureCheckPhotometric=false"]),
                        ("2 cm, judged", ["Odom/FeatureCheckTranslation=0.02"]), ("default", []),
                        ("off", ["Odom/FeatureCheck=false"])):
        world.set_pose(x0, y0, _open_heading(world, 1.0))
        slam = Slam(_planar_config("RGBD/LoopClosure=false", *extra), SLAM_CAMERA)
        start, outs = _run(world, slam, [Action.FORWARD] * 40 + [None])
        drift[name] = _error(world, start, outs[-1])[0]
    assert drift["2 cm"] > 0.05 and drift["2 cm, judged"] < 0.03 and drift["default"] < 0.03 and drift["off"] < 0.03


def _wobbly(depth: np.ndarray, k: int) -> np.ndarray:
    """Depth as a network gets it wrong: each frame off by its own smooth factor of up to ±6 %."""
    h, w = depth.shape
    rng = np.random.default_rng(k)
    a, b, c = rng.uniform(-0.03, 0.03, 3)
    xs, ys = np.meshgrid(np.linspace(-1, 1, w), np.linspace(-1, 1, h))
    return (depth * (1.0 + a + b * xs + c * ys)).astype(np.float32)


@pytest.mark.parametrize("wobble", [False, True])
def test_planar_photometric_odometry_tracks_a_drive_and_a_turn_on_sensor_or_wobbly_depth(world, wobble):
    x0, y0, _ = world.spec.start
    world.set_pose(x0, y0, _open_heading(world, 1.0))
    slam = Slam(_planar_config("RGBD/LoopClosure=false", "Odom/FeatureCheck=false"), SLAM_CAMERA)
    T0 = np.linalg.inv(se2_to_matrix(*world.pose))
    errors = []
    for k, a in enumerate([Action.FORWARD] * 40 + [Action.LEFT] * 60 + [None]):
        rgb, depth = world.render()
        out = slam.step(rgb, _wobbly(depth, k) if wobble else depth, k * DT_NS)
        assert out.tracking != Tracking.LOST, f"lost at frame {k}"
        x, y, yaw = matrix_to_se2(np.linalg.inv(T0 @ se2_to_matrix(*world.pose)) @ out.pose)
        errors.append((math.hypot(x, y), abs(math.degrees(wrap_angle(yaw)))))
        if a is not None:
            world.step(a)
    drive, turn = errors[40], errors[-1]  # after 1 m forward; after a further 180° turn
    assert drive[0] < (0.08 if wobble else 0.03) and drive[1] < 1.0
    assert turn[0] < 0.08 and turn[1] < 2.0


@pytest.mark.parametrize("method", ["point_to_plane", "intensity", "hybrid"])
def test_a_registration_does_not_depend_on_where_its_images_lie_in_memory(recorded_log, method):
    """The same two frames, copied to other addresses (with other allocations between), register
    to the same bits.  Open3D's own pyramid (Intel IPP blur) did not: two copies 16 bytes apart
    filtered to different last bits, so a recording and its replay drifted apart."""
    from replay.log import LogReader
    from replay.slam.odometry import Odometry, make_rgbd, pin_threads

    pin_threads()
    frames: dict[int, dict[str, np.ndarray]] = {}
    with LogReader(recorded_log) as log:
        cam = log.camera()
        for m in log.messages(["/camera/color/image_raw", "/camera/depth/image_raw"]):
            frames.setdefault(m.log_time_ns, {})[m.topic] = m.value
    times = sorted(frames)
    a, b = frames[times[20]], frames[times[23]]
    rng = np.random.default_rng(0)
    results, keep = set(), []
    for _ in range(12):
        keep.append(np.zeros(int(rng.integers(1, 200_000)), np.uint8))   # move the heap along
        odo = Odometry(cam, 1.25, method, 4.0, [20, 10, 5], depth_outlier=0.07, depth_huber=0.05)
        src = make_rgbd(a["/camera/color/image_raw"].copy(), a["/camera/depth/image_raw"].copy())
        dst = make_rgbd(b["/camera/color/image_raw"].copy(), b["/camera/depth/image_raw"].copy())
        reg = odo.register(src, dst, np.eye(4))
        results.add((reg.T.tobytes(), reg.fitness, reg.inlier_rmse, reg.solved))
    assert len(results) == 1


@pytest.mark.parametrize("reverse", ["each", "first"])
def test_a_wrong_loop_by_appearance_is_not_closed_until_successive_views_agree(monkeypatch, reverse):
    """bench31/08's scripted loop (tools/bench_slam.py): 38 s in, a view of the loop's far side
    matches a look-around keyframe near the start so well that PnP, the dense registration both
    ways and the graph check all pass, and closing it alone pulls the estimate 0.6 m off.  No
    later view confirms that correction; the true loops a few seconds on agree with each other,
    and closing those keeps the estimate within centimetres.  Both views leave the motion along
    the corridor unconstrained: held to the drift budget along it (RGBD/LoopDegenerateBudget, the
    default), the wrong loop moves the map no more than the true ones, closed at once or not."""
    import importlib

    from recorder.sim import ground_truth_map
    from recorder.sim.suites import load_scene

    monkeypatch.syspath_prepend(str(Path(__file__).resolve().parents[1] / "tools"))
    bench = importlib.import_module("bench_slam")
    spec = load_scene("bench31/08")
    poses = bench.loop_trajectory(spec, ground_truth_map(spec))[:470]
    frames = bench.render_sequence(spec, CAMERA, poses)
    T0 = np.linalg.inv(se2_to_matrix(*spec.start))
    worst, loops = {}, {}
    # (RGBD/LoopConsistency, RGBD/LoopDegenerateBudget); the budget at the default's consistency only
    arms = [(1, False), (2, False)] + ([(1, True)] if reverse == "first" else [])
    for k, budget in arms:
        # the odometry as when the wrong loop was found (from the constant-velocity guess, hybrid's
        # heading): from the corners' step (Odom/GuessCorners) or with point-to-plane's heading
        # (Odom/DegenerateTurnFromPlanes), both default since, the estimate is near enough the
        # truth by then that the wrong candidate fails the graph check
        cfg = apply_overrides(SlamConfig(), ["RGBD/LoopByAppearance=true", f"RGBD/LoopConsistency={k}",
                                             f"RGBD/LoopConsistencyReverse={reverse}", "Odom/GuessCorners=false",
                                             "Odom/DegenerateTurnFromPlanes=false",
                                             f"RGBD/LoopDegenerateBudget={str(budget).lower()}"])
        slam = Slam(cfg, SLAM_CAMERA)
        errs = []
        for i, (rgb, depth) in enumerate(frames):
            out = slam.step(rgb, depth, i * DT_NS)
            x, y, _ = matrix_to_se2(T0 @ se2_to_matrix(*poses[i]))
            errs.append(math.hypot(x - out.pose2d[0], y - out.pose2d[1]))
        worst[k, budget], loops[k, budget] = max(errs), out.n_loop_closures
    assert worst[1, False] > 0.3                     # the wrong loop, closed at once
    assert worst[2, False] < 0.05 and loops[2, False] >= 3  # not closed; the true ones are
    if reverse == "first":
        # both views look along a corridor: held to the drift budget along it, the wrong loop does
        # no harm even closed at once
        assert worst[1, True] < 0.05 and loops[1, True] >= 3


@pytest.mark.parametrize("budget", [False, True])
def test_a_loop_down_a_corridor_repairs_the_heading_and_keeps_the_position_along_it(budget):
    """bench31/31, a closed-loop session (orient, seed 0): looking west down the corridor from
    16 m, the view matches the start's look-around 5.5 m farther down, facing the same way, so
    well that PnP and the dense registration put the two views 0.1 m apart.  Both views leave
    the motion along the corridor unconstrained; across it, and in heading, the match is right.
    Rebuilt here: the two views and two of the robot's farther down, an estimate right but for
    the last two keyframes' heading (6 deg off), 240 keyframes of odometry between that match
    nothing.  Held to the drift budget along the corridor (RGBD/LoopDegenerateBudget), the loops
    are closed and repair the heading without moving the keyframes along it; without, the loops
    ask for the 5.5 m and the graph refuses them (in the session, over 190 s of turns, it held
    them, and the map jumped 5.5 m)."""
    from recorder.sim.suites import load_scene
    from replay.slam.graph import ODOM_SIGMA, Edge
    from replay.slam.odometry import make_rgbd

    start, far = (10.55, 5.54, math.pi), [(16.0, 5.4, math.radians(175)), (16.3, 5.4, math.radians(175))]
    with World(load_scene("bench31/31"), CAMERA) as w:
        views = []
        for p in [start, *far]:
            assert w.set_pose(*p)
            views.append(w.render())
    n = 240
    blank = (np.zeros_like(views[0][0]), np.zeros_like(views[0][1]))
    truths = [se2_to_matrix(*start)] + \
        [se2_to_matrix(start[0] + (far[0][0] - start[0]) * (k + 1) / (n + 1),
                       start[1] + (far[0][1] - start[1]) * (k + 1) / (n + 1), math.pi) for k in range(n)] + \
        [se2_to_matrix(*p) for p in far]
    T0 = np.linalg.inv(truths[0])
    slam = Slam(apply_overrides(SlamConfig(), [f"RGBD/LoopDegenerateBudget={str(budget).lower()}"]), SLAM_CAMERA)
    mem = slam.memory
    for k, (T, (rgb, depth)) in enumerate(zip(truths, [views[0]] + [blank] * n + views[1:])):
        est = T0 @ T @ (se2_to_matrix(0.0, 0.0, math.radians(6.0)) if k > n else np.eye(4))
        edge = None if k == 0 else Edge(k - 1, -1, np.linalg.inv(mem.pose(k - 1)) @ est, *ODOM_SIGMA, False)
        slam._add_keyframe(k * DT_NS, make_rgbd(rgb, depth), rgb, depth, est, edge)
        if k > n:
            slam.loops.detect()
    assert mem[0].free_dir is not None and mem[n + 1].free_dir is not None   # degenerate views
    errs = []
    for k in (n + 1, n + 2):
        x, y, yaw = matrix_to_se2(np.linalg.inv(T0 @ truths[k]) @ mem.pose(k))
        errs.append((math.hypot(x, y), abs(math.degrees(wrap_angle(yaw)))))
    if budget:
        assert slam.loops.n_loop_closures == 2
        assert all(d < 0.05 and dyaw < 1.0 for d, dyaw in errs)
    else:
        assert slam.loops.n_loop_closures == 0
        assert all(d < 0.01 and dyaw > 5.0 for d, dyaw in errs)


@pytest.mark.parametrize("overrides,holds", [([], True), (["Odom/Holonomic=false", "Odom/FeatureArc=false"], True),
                                              (["Odom/FeatureArc=false", "Odom/FeatureCheck=false"], True),
                                              (["Odom/FeatureArc=false", "Odom/FeatureCheck=false",
                                                "Odom/PlanarFallback=0", "Odom/GuessCorners=false",
                                                "Odom/GuessFitnessMethods=false",
                                                "Odom/DegenerateTurnFromPlanes=false"], False)])
def test_a_turn_in_a_corridor_keeps_its_heading_when_steps_must_be_arcs(overrides, holds):
    """bench31/23, 43.8 s into a recorded session: driving down a corridor, then a 90° turn in
    place.  On the turn's first frames the dense registration trades the turn for a sideways
    slide (the corridor constrains sideways motion weakly), and tracking is lost.  The
    frame-to-frame features hold the turn when solved along the arc of a differential drive
    (Odom/FeatureArc, the default), as does Odom/Holonomic false; a free (x, y, yaw) solve
    trades the turn for a sideways step too, and the heading breaks (with Odom/FeatureCheck
    off: on, the corners check the turn's first frames, and it never gets so far), unless the
    planar fallback (Odom/PlanarFallback, on by default) places the frames every other method
    lost, or the dense registration starts from the corners' step (Odom/GuessCorners), or a frame
    whose fitness fell is registered with the other methods too (Odom/GuessFitnessMethods), or
    the heading is point-to-plane's (Odom/DegenerateTurnFromPlanes)."""
    from recorder.sim.suites import load_scene

    with World(load_scene("bench31/23"), CAMERA) as w:
        assert w.set_pose(5.7189, 3.876, math.radians(-103.9))
        slam = Slam(apply_overrides(SlamConfig(), overrides), SLAM_CAMERA)
        start, outs = _run(w, slam, [Action.FORWARD] * 6 + [Action.LEFT] * 30 + [None])
        dist, dyaw = _error(w, start, outs[-1])
        lost = sum(o.tracking == Tracking.LOST for o in outs)
    if holds:
        assert lost == 0 and dyaw < 2.0 and dist < 0.05
    else:
        assert lost > 20 and dyaw > 45.0


@pytest.mark.parametrize("overrides,holds", [([], True), (["Odom/FeatureCheck=false"], True),
                                             (["Odom/FeatureCheck=false", "Odom/GuessCorners=false"], True),
                                             (["Odom/FeatureCheck=false", "Odom/GuessCorners=false",
                                               "Odom/GuessFitnessMethods=false"], False)])
def test_turning_back_and_forth_where_a_corridor_opens_keeps_the_heading(overrides, holds):
    """bench31/24, 190 s into a recorded session: the robot turns left 66° in place where a
    corridor opens beside it, back 30° and left again.  Every dense frame-to-keyframe estimate
    of the turn was plausible and wrong: the surfaces fit a 2–5 cm sideways step with hardly
    any turn, the constant-velocity guess learnt that, and the heading was 19° off after the
    turns (in the session, 100° after a few more).  The corners tracked from frame to frame
    see the turn (Odom/FeatureCheck), and the heading holds; so it does where the dense
    registration starts from their step (Odom/GuessCorners) without the check, and without both
    where a frame whose fitness fell is registered with the other methods too
    (Odom/GuessFitnessMethods)."""
    L, R, F = Action.LEFT, Action.RIGHT, Action.FORWARD
    actions = [F, F, F, L, F] + [L] * 21 + [F] + [R] * 10 + [F] * 4 + [R, F] + [L] * 11 + [F] * 4 + [None]
    dist, dyaw, outs = _drive("bench31/24", 1.5850, 6.2527, -78.36, actions, overrides)
    assert all(o.tracking != Tracking.LOST for o in outs)
    if holds:
        # the check looks at the turn alone (Odom/FeatureCheckTranslation): some of the slide stays
        assert dyaw < 2.0 and dist < 0.1
    else:
        assert dyaw > 10.0


def test_corners_on_depth_outlines_are_left_out_of_the_frame_to_frame_motion():
    """bench31/31, 38 s into a recorded session: driving straight into a room of plain walls.
    The strongest corners are outlines (a cabinet against the wall, the doorway's edge), which
    move with neither surface: the corners' turn summed to 7° over 1.5 s of driving straight.
    Left out (Odom/FeatureDepthEdge 0.1; off by default, docs/slam.md), the rest sum to under
    half of that."""
    import cv2

    from recorder.sim.suites import load_scene
    from replay.geometry import base_to_camera_optical
    from replay.slam.flow import feature_motion

    T_bc = base_to_camera_optical(1.25)
    with World(load_scene("bench31/31"), CAMERA) as w:
        assert w.set_pose(11.8331, 4.7930, math.radians(-104.302))
        frames = []
        for _ in range(16):
            rgb, depth = w.render()
            frames.append((cv2.cvtColor(rgb, cv2.COLOR_RGB2GRAY), depth))
            w.step(Action.FORWARD)
    turn = {}
    for edge in (0.0, 0.1):
        steps = [feature_motion(g0, d0, g1, SLAM_CAMERA, T_bc, np.eye(4), 500, 20, 3.0, holonomic=False,
                                depth_edge=edge)[0] for (g0, d0), (g1, _) in zip(frames, frames[1:])]
        assert all(s is not None for s in steps)
        turn[edge] = abs(sum(math.degrees(matrix_to_se2(s)[2]) for s in steps))
    assert turn[0.0] > 5.0 and turn[0.1] < 0.5 * turn[0.0]


@pytest.mark.parametrize("reverse", ["each", "first"])
def test_a_later_view_s_loop_that_agrees_closes_a_confirmed_one_without_its_own_reverse_check(reverse):
    """bench31/27 (the large-flat benchmark's log, 173.9 s): a view back near the start matches two
    old keyframes 0.11 m from it, both confirmed by the reverse registration; the next views'
    loops agree with them, but their reverse registrations fit 0.644, 0.585 and 0.394 (RGBD/MinFitness
    0.65), so RGBD/LoopConsistency never saw two views and the loop stayed open to the end.  With
    RGBD/LoopConsistencyReverse ``first`` the later view's agreeing loop closes it; a loop without
    the reverse check never starts one, nor joins one it disagrees with."""
    from replay.slam.graph import Edge, PoseGraph
    from replay.slam.odometry import Registration

    slam = Slam(apply_overrides(SlamConfig(), [f"RGBD/LoopConsistencyReverse={reverse}"]), SLAM_CAMERA)
    graph = PoseGraph()
    step = se2_to_matrix(1.0, 0.0, 0.0)
    drift = se2_to_matrix(1.0, 0.0, math.radians(2.0))   # odometry turned 2° a step the robot did not
    pose = np.eye(4)
    graph.add_node(pose)
    for k in range(6):
        pose = pose @ drift
        graph.add_node(pose)
        graph.add_edge(Edge(k, k + 1, drift, 0.05, math.radians(5.0), False))
    slam.memory.graph = graph
    loops = slam.loops
    true = [np.eye(4)]
    for _ in range(6):
        true.append(true[-1] @ step)

    def loop(old, new, yaw_off=0.0):   # the measured loop: the truth (or another place)
        T = np.linalg.inv(true[old]) @ true[new] @ se2_to_matrix(0.0, 0.0, math.radians(yaw_off))
        return Registration(T, 0.9, 0.0, 0.0, True)

    class View:
        def __init__(self, i):
            self.id = i

    def detect(new, old, confirmed, yaw_off=0.0):
        loops._round += 1
        return loops._consistent(View(new), old, loop(old, new, yaw_off), confirmed)

    assert not detect(4, 0, confirmed=False)        # unconfirmed, nothing pending: not a start
    assert loops._hypotheses == []
    assert not detect(5, 0, confirmed=True)         # confirmed: pending, one view so far
    assert not detect(6, 1, confirmed=False, yaw_off=30.0)   # disagrees: joins nothing
    closed = detect(6, 1, confirmed=False)          # the next view agrees, its reverse check failed
    assert closed == (reverse == "first")
    if closed:
        assert loops.n_loop_closures == 2
        # the newest view's 12° of drift taken out
        assert abs(math.degrees(wrap_angle(matrix_to_se2(slam.graph.poses[6])[2]))) < 1.0
    else:
        assert loops.n_loop_closures == 0 and len(slam.graph.edges) == 6


@pytest.mark.parametrize("wrong_deg", [90.0, 178.0])
def test_consistent_loops_switch_off_a_wrong_relocalisation_the_graph_cannot_hold(wrong_deg):
    """A relocalisation after a long loss put the rest of the chain turned round (a corridor
    matched the other way round).  Two appearance loops that agree (RGBD/LoopConsistency)
    contradict it: the graph cannot hold them with it, so the relocalisation edge is switched
    off (RGBD/LoopSwitchesRelocalisation) and the optimised chain is straight again; with the
    switch off, the loops are refused and the map stays broken."""
    from replay.slam.graph import Edge, PoseGraph
    from replay.slam.odometry import Registration

    step = se2_to_matrix(1.0, 0.0, 0.0)
    wrong = se2_to_matrix(1.0, 0.0, math.radians(wrong_deg))
    for switch in (True, False):
        slam = Slam(apply_overrides(SlamConfig(), [f"RGBD/LoopSwitchesRelocalisation={str(switch).lower()}"]),
                    SLAM_CAMERA)
        graph = PoseGraph()
        pose = np.eye(4)
        graph.add_node(pose)
        for k in range(5):
            T = wrong if k == 2 else step
            pose = pose @ T
            graph.add_node(pose)
            graph.add_edge(Edge(k, k + 1, T, 0.02, math.radians(1.0), False, relocalisation=(k == 2)))
        slam.memory.graph = graph
        loops = [(1, 4, Registration(se2_to_matrix(3.0, 0.0, 0.0), 0.9, 0.0, 0.0, True)),
                 (0, 5, Registration(se2_to_matrix(5.0, 0.0, 0.0), 0.9, 0.0, 0.0, True))]
        added = slam.loops.add_loops(loops, switch=True)
        x, y, yaw = matrix_to_se2(slam.graph.poses[5])
        if switch:
            assert added and slam.loops.n_switched == 1 and slam.graph.edges[2].reset
            assert math.hypot(x - 5.0, y) < 0.05 and abs(math.degrees(wrap_angle(yaw))) < 1.0
        else:
            assert not added and len(slam.graph.edges) == 5
            assert abs(math.degrees(wrap_angle(yaw))) > wrong_deg - 1.0


@pytest.mark.parametrize("overrides,holds", [(["Odom/GuessReverse=1", *OLD_CORNERS], True), (OLD_CORNERS, False),
                                             ([], True)])
def test_a_turn_that_reverses_after_the_look_around_keeps_the_heading_with_the_reversed_guess(overrides, holds):
    """bench31/27 from its start: the 360° look-around to the left, then the path follower turns
    right.  The constant-velocity guess is then a left step for a right one, twice the step off,
    and standing still is once off; from both, the first two frames of the right turn settled at
    -0.2° for -3° each, and 5.5° of heading were lost for good (the recorded session, SLAM, seed 0,
    12.1 s).  Registered from the last motion reversed as well (Odom/GuessReverse 1°), the turn is
    measured.  The option is off by default (closed loop it lost coverage, docs/slam.md); off, the
    estimate is the old one.  The corners of GFTT/QualityLevel 0.001 (the default since) measure
    the turn as well, and the dense registration starts from them (Odom/GuessCorners)."""
    from recorder.sim.suites import load_scene

    L, R, F = Action.LEFT, Action.RIGHT, Action.FORWARD
    with World(load_scene("bench31/27"), CAMERA) as w:
        slam = Slam(apply_overrides(SlamConfig(), overrides), SLAM_CAMERA)
        start, outs = _run(w, slam, [L] * 120 + [R] * 5 + [F] * 5 + [None])
        dist, dyaw = _error(w, start, outs[-1])
    assert all(o.tracking != Tracking.LOST for o in outs)
    if holds:
        assert dyaw < 1.0 and dist < 0.05
    else:
        assert dyaw > 3.0


def test_a_straight_drive_along_a_patterned_wall_keeps_its_heading_with_the_check_over_several_frames(tmp_path):
    """bench31/15, orient, seed 0, closed loop: from 21.9 s the robot drives straight along a wall
    with a repeated diamond pattern, and the dense steps turn -0.2 to -0.9° a frame, each under the
    per-frame check's 2°, while the corners measure the true 0°: 9° of heading lost by 24 s, and
    the rotated map later walls the flat off (the ablation's session ends done at 76.8 %).
    Replayed with Odom/FeatureCheckDrift 0.5° (off by default), the corners chained from the
    keyframe hold the heading.  The recorded estimate is the default's (replay is bit-exact), so
    its error is asserted too: if this scene stops showing the drift, the test must move."""
    recorded, fixed = _recorded_and_replayed(tmp_path, "bench31/15", 25, "Odom/FeatureCheckDrift=0.5")
    assert recorded.yaw_err_deg_max > 5.0
    assert fixed.yaw_err_deg_max < 2.0 and fixed.ate_rmse_m < 0.05


# the keys added after the session above was traced, at the values that ran then (off, or the
# behaviour before the key): each changes the closed-loop route, and with it the traced fault
TRACED_SINCE = ["Odom/DegenerateStepCheck=0", "Odom/PlanarFallback=0", "Odom/GuessFitnessMethods=false",
                "RGBD/LoopConsistencyReverse=each", "Odom/FeatureCheckStall=0", "Rtabmap/DetectionThread=false",
                "Grid/RayTracingStopAtObstacles=false"]


def _recorded_and_replayed(tmp_path, scene: str, duration: int, override: str):
    """The trajectory errors of a closed-loop orient session (seed 0) as recorded, with the
    defaults of the session traced (Grid/RangeMax 4 m: the grid sees 5 m since, so the agent
    drives another route; the dense registration from the constant-velocity guess and the planar
    fallback's prior on it: Odom/GuessCorners, Odom/FeatureCheckPhotometric and
    Odom/PlanarFallbackArc are on since, as are Odom/DegenerateTurnFromPlanes,
    RGBD/LoopDegenerateBudget, GFTT/QualityLevel 0.001 and Odom/DegenerateCorners, and the keys of
    TRACED_SINCE), and replayed open loop with ``override``."""
    from recorder.cli import main as record
    from replay.cli import main as replay
    from replay.metrics.trajectory import trajectory_error

    log, out = tmp_path / "s.mcap", tmp_path / "r.mcap"
    assert record(["session", "--scene", scene, "--variant", "orient", "--duration", str(duration), "--seed", "0",
                   "--set", "slam.Grid/RangeMax=4.0", "--set", "slam.Odom/GuessCorners=false",
                   "--set", "slam.Odom/FeatureCheckPhotometric=false", "--set", "slam.Odom/PlanarFallbackArc=false",
                   "--set", "slam.Odom/DegenerateTurnFromPlanes=false", "--set", "slam.RGBD/LoopDegenerateBudget=false",
                   *(a for o in OLD_CORNERS + TRACED_SINCE for a in ("--set", f"slam.{o}")), "-q", "-o", str(log)]) == 0
    assert replay(["slam", str(log), "--set", override, "-o", str(out), "-q"]) == 0
    return trajectory_error(log), trajectory_error(out)


@pytest.mark.parametrize("overrides,ahead", [(["Odom/DegenerateStepCheck=0", *OLD_CORNERS], (0.0, 0.25)),
                                              (OLD_CORNERS, (0.33, 0.7)),
                                              (["Odom/DegenerateStepStart=true", "Odom/DegenerateTurnFromPlanes=false",
                                                *OLD_CORNERS], (0.55, 0.95)),
                                              ([], (0.8, 1.0))])
def test_a_drive_down_a_corridor_whose_view_repeats_is_not_stopped_short(overrides, ahead):
    """bench31/25, 166.4 s into an oracle recording replayed with SLAM (tools/bench_slam_large.py):
    0.9 m straight down a corridor with plain walls toward a wall 8.4 m ahead.  Against its
    keyframe the view fits itself 0.5 m further on as well as where it is, and the estimate
    stops after 0.17 m without Odom/DegenerateStepCheck (0).  With it (the default, 0.1 m) the
    estimate follows the chain of frame-to-frame steps once the far wall is within Odom/DepthMax,
    0.4 m into the drive (before that nothing in view measures motion along the corridor: the
    chain then follows the estimate), but only where the two are 0.1 m apart: 0.37 m ahead at the
    end (0.50 m with the dense registration started from the constant-velocity guess, as before
    Odom/GuessCorners: one frame's registration fell into the far basin there, from a start 2 mm
    from this one's).  Started from the chain along the corridor as well (Odom/DegenerateStepStart,
    off by default: the scripted loops' drift doubled), each registration settles in the chain's
    basin: 0.61 m.  (These three with the corners as they were; with the walls' faint corners
    giving the position along the corridor, GFTT/QualityLevel 0.001 and Odom/DegenerateCorners,
    the defaults since: 0.88 m.)"""
    from recorder.sim.suites import load_scene

    with World(load_scene("bench31/25"), CAMERA) as w:
        assert w.set_pose(8.4314, 4.8391, math.radians(176.89))
        slam = Slam(apply_overrides(SlamConfig(), overrides), SLAM_CAMERA)
        start, outs = _run(w, slam, [Action.FORWARD] * 36 + [None])
        truth = matrix_to_se2(np.linalg.inv(se2_to_matrix(*start)) @ se2_to_matrix(*w.pose))[0]
    assert truth == pytest.approx(0.9, abs=0.01)
    assert all(o.tracking != Tracking.LOST for o in outs)
    assert ahead[0] < outs[-1].pose2d[0] < ahead[1]


def test_a_wall_at_the_end_of_a_corridor_constrains_motion_along_it_only_within_range():
    """The planar constraint along a direction (replay.slam.odometry.constraint_along): in a
    corridor the side walls constrain sideways motion, and motion along the corridor only
    the far wall does, where it is within the depth range."""
    from recorder.sim.suites import load_scene
    from replay.geometry import base_to_camera_optical
    from replay.slam.odometry import constraint_along, weakest_direction

    with World(load_scene("bench31/25"), CAMERA) as w:
        assert w.set_pose(7.53, 4.888, math.radians(176.89))   # the far wall 7.5 m ahead
        _, depth = w.render()
    T_bc = base_to_camera_optical(w.mount_height)
    lam, u = weakest_direction(depth, SLAM_CAMERA, T_bc, 8.0)
    assert abs(u[0]) > 0.95                                   # the weak direction is along the corridor
    assert constraint_along(depth, SLAM_CAMERA, T_bc, 8.0, (0.0, 1.0)) > 0.3
    assert constraint_along(depth, SLAM_CAMERA, T_bc, 8.0, (1.0, 0.0)) > 0.02
    assert constraint_along(depth, SLAM_CAMERA, T_bc, 7.0, (1.0, 0.0)) < 0.01


@pytest.mark.parametrize("overrides,holds", [(["Odom/PlanarFallback=0"], False), ([], True)])
def test_a_turn_in_place_past_one_plain_wall_keeps_track_with_the_planar_fallback(overrides, holds):
    """bench31/01's look-around (SLAM, every variant, 4.1 s): facing one plain wall 0.6-1.7 m away,
    all nine registrations tried came back unsolved (one plane, no texture: a singular 6-DoF
    system) and the frame was lost for 8 s.  One vertical plane still fixes the heading and the
    distance to it: Odom/PlanarFallback solves the floor-plane motion with a prior on the slide."""
    from recorder.sim.suites import load_scene

    with World(load_scene("bench31/01"), CAMERA) as w:
        assert w.set_pose(2.98, 1.233, math.radians(-136.66))
        slam = Slam(apply_overrides(SlamConfig(), overrides), SLAM_CAMERA)
        start, outs = _run(w, slam, [Action.LEFT] * 40 + [None])
        dist, dyaw = _error(w, start, outs[-1])
    lost = any(o.tracking == Tracking.LOST for o in outs)
    if holds:
        # with point-to-plane's heading (Odom/DegenerateTurnFromPlanes) 0.04 deg and 5.1 cm off;
        # 0.86 deg and 3.6 cm without it
        assert not lost and dyaw < 2.0 and dist < 0.06
    else:
        assert lost


def test_a_local_keyframe_that_slides_along_a_plain_wall_is_not_taken_for_the_robot_s_motion():
    """bench31/19, oracle-driven (the large-flat benchmark's log), 107-116 s: driving toward a
    plain wall at a slant and turning before it.  With one plane in view the registration
    against the reference fails, and the local keyframes' registrations slid along the wall
    (3.9, 2.6 and 9.4 cm per frame at 2.5 cm); the 9.4 cm step was taken, the planar fallback's
    prior then started from it, and the frame was lost for 41 s.  A local keyframe's
    registration must be a step the robot can make (Odom/MaxSpeed), as every other is."""
    from recorder.sim.suites import load_scene

    commands = "F" * 33 + "L" + "F" * 14 + "LFFFFRRFFFR" + "F" * 11 + "RF" + "R" * 11 + "FFLLFFFR"
    actions = {"F": Action.FORWARD, "L": Action.LEFT, "R": Action.RIGHT}
    with World(load_scene("bench31/19"), CAMERA) as w:
        assert w.set_pose(1.8538, 6.4297, math.radians(67.01))
        slam = Slam(SlamConfig(), SLAM_CAMERA)
        start, outs = _run(w, slam, [actions[c] for c in commands] + [None])
        dist, dyaw = _error(w, start, outs[-1])
    assert [o.tracking for o in outs].count(Tracking.LOST) == 0
    assert dyaw < 2.0 and dist < 0.1


GUESS_CORNERS_OFF = ["Odom/GuessCorners=false", "Odom/FeatureCheckPhotometric=false"]


@pytest.mark.parametrize("overrides,holds", [(GUESS_CORNERS_OFF + ["Odom/GuessSteady=0"], False),
                                             (GUESS_CORNERS_OFF[1:] + ["Odom/GuessSteady=0"], False), ([], True)])
def test_turns_and_steps_that_alternate_tick_by_tick_keep_the_heading_from_the_corners_guess(overrides, holds):
    """bench31/28, the large-flat benchmark's log (oracle-driven, orient, seed 0), 143-168.5 s: the
    robot drives to a doorway and through it, turning between steps, turns in place in a room's
    corner and goes on through the next door, its action changing from one tick to the next.

    The dense registration starts from the constant-velocity guess, 3° off wherever a turn follows
    a step or a step a turn, and from there point-to-plane slides 5-14 cm sideways and keeps part
    of the wrong turn, each frame under the feature check's 2° (12° of heading lost by 167 s in
    the replay, benchmark heading error 19°).  Started from the motion of the corners tracked
    from the previous frame (Odom/GuessCorners) it settles on the true step; but in the room's
    corner, papered with a fine repeated pattern, the corners lock one period off (0.8° for a
    3° step) where the dense registration gets 3.0° from any start, and the feature check took
    the corners: 2.2° lost a frame on two frames.  Odom/FeatureCheckPhotometric keeps the dense
    estimate there, where the view agrees better with the keyframe.  (Both on by default.  Their
    "without" arms switch Odom/GuessSteady off too: in that corner's long turn in place it holds
    the steady turn where the corners lock one period off, and keeps the heading within 2.1°.)"""
    from recorder.sim.suites import load_scene

    commands = ("F" * 10 + "LLFFFRRRR" + "F" * 6 + "RF" + "F" * 11 + "RFR" + "F" * 9 + "RRR" + "F" * 35 + "R"
                + "F" * 16 + "R" + "F" * 5 + "R" * 19 + "L" * 85 + "FL" + "F" * 13 + "LFFF" + "L" * 11
                + "FRRRFFFRFLLL")
    actions = {"F": Action.FORWARD, "L": Action.LEFT, "R": Action.RIGHT}
    with World(load_scene("bench31/28"), CAMERA) as w:
        assert w.set_pose(14.4022, 6.4578, math.radians(-78.552))
        slam = Slam(apply_overrides(SlamConfig(), overrides), SLAM_CAMERA)
        start = w.pose
        worst = 0.0
        for k, a in enumerate([actions[c] for c in commands] + [None]):
            rgb, depth = w.render()
            out = slam.step(rgb, depth, k * DT_NS)
            dist, dyaw = _error(w, start, out)
            worst = max(worst, dyaw)
            assert out.tracking != Tracking.LOST
            if a is not None:
                w.step(a)
    if holds:
        assert worst < 2.0 and dist < 0.05
    else:
        assert worst > 3.0


@pytest.mark.parametrize("overrides,holds", [(["Odom/PlanarFallbackArc=false", "Odom/DegenerateTurnFromPlanes=false"],
                                               False), ([], True)])
def test_turning_in_place_at_a_plain_wall_does_not_slide_sideways_on_the_planar_fallback_s_prior(overrides, holds):
    """bench31/19, orient, seed 0, closed loop (at f38ef5a, Odom/GuessCorners on), 106-113 s: the
    robot drives up to a plain wall and turns left and right in front of it.  Every dense
    registration fails there and Odom/PlanarFallback places the frames, with its prior on the slide
    along the wall toward the constant-velocity guess; the first such frames came out 2.3 cm
    sideways, the velocity learnt it, and each later frame slid 2.7 cm sideways while the robot
    turned in place: 0.8 m in 3 s in the session, 1.4 m here.  With the prior on the last step
    moved onto the arc of a differential drive (Odom/PlanarFallbackArc, the default), the
    sideways part is not carried on."""
    from recorder.sim.suites import load_scene

    commands = "FFFFLFRRRRRRFRFRFFFFFFFFFFFFRFLLLLLLRRRFLLLLRRRFRRRFLRRFFRRRRRRRRRFFRF"
    actions = {"F": Action.FORWARD, "L": Action.LEFT, "R": Action.RIGHT}
    with World(load_scene("bench31/19"), CAMERA) as w:
        assert w.set_pose(2.253, 7.4455, math.radians(82.012))
        slam = Slam(apply_overrides(SlamConfig(), overrides), SLAM_CAMERA)
        start, outs = _run(w, slam, [actions[c] for c in commands] + [None])
        dist, dyaw = _error(w, start, outs[-1])
    assert all(o.tracking != Tracking.LOST for o in outs)
    if holds:
        assert dist < 0.05 and dyaw < 1.0
    else:
        assert dist > 0.5


@pytest.mark.parametrize("overrides,holds", [(["Odom/GuessFitnessMethods=false", "Odom/DegenerateTurnFromPlanes=false",
                                                *OLD_CORNERS], False), ([], True)])
def test_a_turn_after_a_drive_past_a_plain_wall_keeps_its_heading_with_the_other_methods(overrides, holds):
    """bench31/27, the large-flat benchmark's log (oracle-driven, orient, seed 0), 96.1-97.7 s: eleven
    steps forward beside a plain wall, then one 3° turn to the left, then on.  The view is
    degenerate, hybrid leads, and the corners give no step; on the turn the constant-velocity
    guess is the forward step, and hybrid from it and from standing still both kept -0.3 to -0.6°
    of the +3° at fitness 0.37 (the frame before fitted 0.73): 3.7° of heading lost in one frame
    (in the replay the frame became a keyframe and the heading 4° off by 98 s).  Registered with
    the other methods too where the fitness stays that far down (Odom/GuessFitnessMethods), the
    turn is measured."""
    actions = [Action.FORWARD] * 11 + [Action.LEFT] + [Action.FORWARD] * 4 + [None]
    dist, dyaw, outs = _drive("bench31/27", 4.9854, 3.5031, 123.134, actions, overrides)
    assert all(o.tracking != Tracking.LOST for o in outs)
    if holds:
        assert dyaw < 1.0 and dist < 0.05
    else:
        assert dyaw > 3.0


def test_the_turn_from_planes_does_not_stand_still_where_the_view_has_no_surface_to_keep(monkeypatch):
    """bench31/26's scripted loop (tools/bench_slam.py), 42-66 s: a turn at the loop's far corner,
    then 4.4 m back down a corridor whose walls are out of range at the per-frame check's coarse
    step, so the view's weakest direction came out as none.  Odom/DegenerateTurnFromPlanes then
    took point-to-plane's pose whole, which fits standing still there: the estimate stood still
    for 10 s and ended 2.4 m short.  Such a view is left to the degenerate strategy."""
    import importlib

    from recorder.sim import ground_truth_map
    from recorder.sim.suites import load_scene

    monkeypatch.syspath_prepend(str(Path(__file__).resolve().parents[1] / "tools"))
    bench = importlib.import_module("bench_slam")
    spec = load_scene("bench31/26")
    poses = bench.loop_trajectory(spec, ground_truth_map(spec))[420:660]
    frames = bench.render_sequence(spec, CAMERA, poses)
    slam = Slam(apply_overrides(SlamConfig(), ["Odom/DegenerateTurnFromPlanes=true", "RGBD/LoopClosure=false"]),
                SLAM_CAMERA)
    outs = [slam.step(rgb, depth, k * DT_NS) for k, (rgb, depth) in enumerate(frames)]
    x, y, yaw = matrix_to_se2(np.linalg.inv(se2_to_matrix(*poses[0])) @ se2_to_matrix(*poses[-1]))
    assert math.hypot(x, y) > 4.0                       # the drive back down the corridor
    assert all(o.tracking != Tracking.LOST for o in outs)
    ex, ey, eyaw = outs[-1].pose2d
    assert math.hypot(ex - x, ey - y) < 0.05 and abs(math.degrees(wrap_angle(eyaw - yaw))) < 1.0


@pytest.mark.parametrize("overrides,holds", [(OLD_CORNERS, False), ([], True)])
def test_a_drive_down_a_corridor_with_its_far_end_out_of_range_keeps_its_position_by_the_corners(overrides, holds):
    """bench31/27, the large-flat benchmark's log (oracle-driven, orient, seed 0), 141.5-149.6 s: 2 m
    east down a narrow corridor with plain walls, its far end 9.8 m off, with eight 3 deg turns on
    the way.  Only texture measures the motion along it: hybrid measured -3.5 to +5 cm for each
    2.5 cm step and the estimate fell about a metre behind.  With the walls' faint corners
    (GFTT/QualityLevel 0.001; at 0.01 too few to track) giving the position along the corridor
    (Odom/DegenerateCorners) it stays within 15 cm."""
    actions = {"F": Action.FORWARD, "L": Action.LEFT, "R": Action.RIGHT}
    seq = "FFFFFFFFFFFFFRRRFFFLLFFFFRRRFFFFFFFFFLLLFRRRFFFFFFFFFFFFFFFFFFFFFFFFFFFFFFFFFFFFF"
    dist, dyaw, outs = _drive("bench31/27", 0.9776, 3.9830, 15.134, [actions[c] for c in seq] + [None],
                              overrides + ["RGBD/LoopClosure=false"])
    assert all(o.tracking != Tracking.LOST for o in outs)
    if holds:
        assert dist < 0.15 and dyaw < 1.0
    else:
        assert dist > 0.5


@pytest.mark.parametrize("overrides,holds", [(["Odom/DegenerateTurnFromPlanes=false", *OLD_CORNERS], False),
                                             ([], True)])
def test_a_straight_drive_down_a_degenerate_corridor_keeps_its_heading_with_the_turn_from_planes(overrides, holds):
    """bench31/26, the large-flat benchmark's log (oracle-driven, orient, seed 0), 114.5-117 s: two
    steps, a 3° turn and 22 steps straight down a corridor.  The view leaves motion along it
    unconstrained, so hybrid leads, and from the constant-velocity guess it turned -0.2 to -0.7°
    a frame with the truth at 0 (the guess carries each frame's error into the next): 5.7° off
    here after 2.5 s.  Point-to-plane from hybrid's estimate gets the heading from any start
    there; with the pose from it but for the position along the corridor
    (Odom/DegenerateTurnFromPlanes, on by default) the heading holds."""
    actions = {"F": Action.FORWARD, "L": Action.LEFT}
    dist, dyaw, outs = _drive("bench31/26", 5.3525, 5.7858, 179.504,
                              [actions[c] for c in "FFLFFFFFFFFFFFFFFFFFFFFFF"] + [None], overrides)
    assert all(o.tracking != Tracking.LOST for o in outs)
    if holds:
        assert dyaw < 1.0 and dist < 0.03
    else:
        assert dyaw > 3.0


# (scene, true start pose x, y, yaw deg, actions, the rule's switch): the drives of the stall check
STALLS = {
    # bench31/31, the large-flat benchmark's log (oracle-driven, orient, seed 0), 182.1-184.5 s: 23
    # steps west and a 3 deg turn.  Against the first keyframe the dense estimate steps back and then
    # stands still for ten frames, each frame's shortfall under the feature check's 10 cm, and ends
    # 0.3 m behind; the corners' chain since the keyframe, more than 5 cm ahead of it and twice as
    # far as the estimate along it, takes it there (Odom/FeatureCheckStall)
    "stands_still": ("bench31/31", 18.4781, 5.0539, -179.302, "FFFFFFFFFFFFFFFFFLFFFFFF", "Odom/FeatureCheckStall=0"),
    # bench31/23, the final code's oracle recording (orient, seed 0), 128.6-131.3 s: 27 steps west
    # from where a keyframe was taken after a 3 deg turn.  The dense estimate settles a few
    # centimetres behind each frame's start; by the time it is half the corners' chain behind, the
    # chain's position is more than a frame's motion from the frame's guess, and judged as one step
    # it is refused: 0.6 m lost.  Taken as a correction of the frames before it too
    # (Odom/FeatureCheckStallMoves), the position holds
    "found_late": ("bench31/23", 7.6609, 4.0264, -178.900, "F" * 27, "Odom/FeatureCheckStallMoves=false"),
}


@pytest.mark.parametrize("holds", [False, True])
@pytest.mark.parametrize("drive", sorted(STALLS))
def test_a_drive_whose_dense_estimate_stalls_is_caught_by_the_corners_chain(drive, holds):
    """A dense estimate that stalls while the robot drives on is taken to the corners' chain since
    the keyframe (STALLS: each drive, with its rule off and with the defaults)."""
    scene, x, y, yaw, seq, off = STALLS[drive]
    actions = {"F": Action.FORWARD, "L": Action.LEFT}
    dist, dyaw, outs = _drive(scene, x, y, yaw, [actions[c] for c in seq] + [None],
                              ([] if holds else [off]) + ["RGBD/LoopClosure=false"])
    assert all(o.tracking != Tracking.LOST for o in outs)
    assert dyaw < 1.0
    if holds:
        assert dist < 0.05
    else:
        assert dist > 0.2


@pytest.mark.parametrize("overrides,holds", [(["Odom/GuessSteady=0"], False), ([], True)])
def test_a_turn_in_place_facing_a_texture_whose_period_is_the_turns_shift_keeps_its_heading(overrides, holds):
    """bench31/29, the final code's oracle recording (orient, seed 0), 234-238.2 s: 42 frames of a
    right turn in place at 3 deg a frame, ending at a wall whose dot grid repeats every 4.6 px,
    the image shift of one 3 deg step, beside a striped door jamb.  There the corners and the
    dense registration from their step both found no turn, and the heading was 7 deg off after
    two frames.  The steady motion before is the only cue (Odom/GuessSteady)."""
    dist, dyaw, outs = _drive("bench31/29", 9.2089, 3.4205, -164.376, [Action.RIGHT] * 41 + [Action.FORWARD, None],
                              overrides + ["RGBD/LoopClosure=false"])
    assert all(o.tracking != Tracking.LOST for o in outs)
    if holds:
        assert dyaw < 1.5
    else:
        assert dyaw > 4.0
