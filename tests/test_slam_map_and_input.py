"""SLAM's occupancy grid, its configuration, depth sources and bad input."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from scipy import ndimage

from recorder.agent.actions import Action
from recorder.sim import World, generate_apartment, ground_truth_map
from recorder.sim.suites import load_scene
from replay.camera import PinholeCamera
from replay.config import ConfigError, describe, from_dict, to_toml, from_toml
from replay.errors import VslamError
from replay.geometry import se2_to_matrix
from replay.grid import FREE, OCCUPIED
from replay.slam import Slam, SlamConfig, SlamError, Tracking
from replay.slam.mapping import GlobalGrid, KeyframeMap, ScanBuilder

DT_NS = 100_000_000
CAMERA = PinholeCamera.from_hfov(160, 120, 90.0)
SLAM_CAMERA = dataclasses.replace(CAMERA, cx=CAMERA.cx + 0.5)  # see test_slam_tracking


@pytest.fixture(scope="module")
def scene():
    spec = generate_apartment(1, 40.0)
    return spec, ground_truth_map(spec)


@pytest.fixture(scope="module")
def look_around(scene):
    """Outputs of a 360° turn at the start, the final map and keyframe poses."""
    spec, _ = scene
    with World(spec, CAMERA) as world:
        slam = Slam(SlamConfig(), SLAM_CAMERA)
        outs = []
        for k in range(121):
            outs.append(slam.step(*world.render(), k * DT_NS))
            world.step(Action.LEFT)
        return outs, slam.map(), slam.keyframe_poses()


def _to_scene(grid, spec, rows, cols):
    """Scene-frame (x, y) of map cells, through the known start pose."""
    T = se2_to_matrix(*spec.start)
    xs = grid.origin[0] + (cols + 0.5) * grid.resolution
    ys = grid.origin[1] + (rows + 0.5) * grid.resolution
    return T[0, 0] * xs + T[0, 1] * ys + T[0, 3], T[1, 0] * xs + T[1, 1] * ys + T[1, 3]


def test_grid_is_emitted_once_a_second_of_simulated_time(look_around):
    outs, _, _ = look_around
    emitted = [k for k, o in enumerate(outs) if o.grid is not None]
    assert emitted == list(range(0, 121, 10))
    g = outs[-1].grid
    assert g.data.dtype == np.int8 and set(np.unique(g.data)) <= {-1, 0, 100}
    assert g.resolution == pytest.approx(0.05)


def test_look_around_map_agrees_with_the_ground_truth(scene, look_around):
    spec, gt = scene
    _, grid, _ = look_around
    near_occ = ndimage.binary_dilation(gt.data == OCCUPIED, structure=np.ones((5, 5), bool))
    for label, truth, min_agree in ((OCCUPIED, near_occ, 0.8), (FREE, gt.data == FREE, 0.9)):
        rows, cols = np.nonzero(grid.data == label)
        x, y = _to_scene(grid, spec, rows, cols)
        gc = np.floor((x - gt.origin[0]) / gt.resolution).astype(int)
        gr = np.floor((y - gt.origin[1]) / gt.resolution).astype(int)
        ok = (gr >= 0) & (gr < gt.shape[0]) & (gc >= 0) & (gc < gt.shape[1])
        agree = np.count_nonzero(truth[gr[ok], gc[ok]]) / max(1, len(rows))
        assert agree >= min_agree, (label, agree)
    assert grid.known_area_m2() > 5.0


def test_keyframe_poses_of_a_turn_in_place_stay_at_the_start_and_go_round(look_around):
    outs, _, poses = look_around
    assert len(poses) == outs[-1].n_keyframes > 1
    # the graph's reference node: held, to rounding (Levenberg-Marquardt's update, projected to SE(2))
    assert np.allclose(poses[0], np.eye(4), rtol=0.0, atol=1e-12)
    assert max(math.hypot(p[0, 3], p[1, 3]) for p in poses) < 0.15
    yaws = sorted(math.degrees(math.atan2(p[1, 0], p[0, 0])) % 360.0 for p in poses)
    gaps = np.diff(yaws + [yaws[0] + 360.0])
    assert gaps.max() < 2 * SlamConfig().odom_keyframe_rotation + 2.0
    poses[0][0, 3] = 5.0                 # a copy: the graph keeps its own
    assert len(outs) == 121


def test_nan_and_zero_depth_are_missing_not_obstacles():
    cfg = SlamConfig()
    builder = ScanBuilder(CAMERA, 1.25, cfg.grid_cell_size, cfg.grid_range_min, cfg.grid_range_max,
                          cfg.grid_min_obstacle_height, cfg.grid_max_obstacle_height, 1, True)
    depth = np.full((CAMERA.height, CAMERA.width), 2.0, np.float32)   # a wall 2 m ahead
    depth[:, :80] = 0.0
    scan = builder.build(depth)
    assert len(scan.hits) > 0 and np.all(scan.hits[:, 0] > 1.9)
    # the left half (y > 0 in base_link) had no depth: no obstacle, no free space there
    assert np.all(scan.hits[:, 1] <= 0.05) and np.all(scan.ray_ends[:, 1] <= 0.05)
    slam = Slam(cfg, SLAM_CAMERA)
    nan = depth.copy()
    nan[:, :80] = np.nan
    out = slam.step(np.zeros((120, 160, 3), np.uint8), nan, 0)
    grid = slam.map()
    rows, cols = np.nonzero(grid.data == OCCUPIED)
    ys = grid.origin[1] + (rows + 0.5) * grid.resolution
    assert len(rows) > 0 and np.all(ys <= 0.05)
    assert out.tracking == Tracking.OK


def test_global_grid_follows_a_moved_keyframe():
    cfg = SlamConfig()
    builder = ScanBuilder(CAMERA, 1.25, 0.05, 0.1, 4.0, 0.05, 1.4, 2, True)
    depth = np.full((CAMERA.height, CAMERA.width), 2.0, np.float32)
    scan = builder.build(depth)
    g = GlobalGrid(0.05, cfg.grid_occupied_ratio)
    g.add(scan, np.eye(4))
    before = g.to_grid()
    g.add(scan, np.eye(4), -1)
    g.add(scan, se2_to_matrix(0.0, 0.0, math.pi / 2))
    after = g.to_grid()
    occ_before = np.argwhere(before.data == OCCUPIED)
    occ_after = np.argwhere(after.data == OCCUPIED)
    # the wall ahead (+x) moved to the left (+y)
    xb = before.origin[0] + occ_before[:, 1].mean() * 0.05
    ya = after.origin[1] + occ_after[:, 0].mean() * 0.05
    assert xb > 1.8 and ya > 1.8
    assert np.count_nonzero(after.data >= 0) == pytest.approx(np.count_nonzero(before.data >= 0), rel=0.1)
    # the SLAM map keeps each keyframe's scan at its pose in the graph: moved, it is moved
    km = KeyframeMap(0.05, cfg.grid_occupied_ratio)
    km.update([scan], [np.eye(4)])
    assert np.array_equal(km.to_grid().data, before.data)
    km.update([scan], [se2_to_matrix(0.01, 0.0, 0.0)])          # under half a cell: left as it is
    assert np.array_equal(km.to_grid().data, before.data)
    km.update([scan], [se2_to_matrix(0.0, 0.0, math.pi / 2)])
    moved = km.to_grid()
    assert np.array_equal(moved.data, after.data) and moved.origin == after.origin


def test_depth_edge_step_leaves_the_ramp_of_a_blurred_edge_out_of_the_grid():
    from replay.slam.mapping import depth_edges

    # a wall at 2 m with a far room at 6 m behind its right half, the edge blurred over 4 px
    # (as a network draws it), and a strip of missing pixels at the bottom
    w = CAMERA.width
    cols = np.arange(w, dtype=np.float32)
    row = np.clip(2.0 + (cols - (w // 2 - 2)) * 1.0, 2.0, 6.0)
    depth = np.tile(row, (CAMERA.height, 1)).astype(np.float32)
    depth[-4:] = 0.0
    edges = depth_edges(depth, 0.1)
    ramp = (depth > 2.0) & (depth < 6.0)
    assert edges[ramp].all()
    assert not edges[(depth == 2.0) & (np.roll(depth, -1, 1) == 2.0) & (np.roll(depth, 1, 1) == 2.0)].any()
    assert not edges[depth == 0].any()  # missing pixels are neither marked nor neighbours
    # the wall and the far room stay in the grid, the ramp's points in between do not
    cfg = SlamConfig()
    on = ScanBuilder(CAMERA, 1.25, 0.05, 0.1, 10.0, 0.3, 1.4, 1, False, edge_step=0.1).build(depth)
    off = ScanBuilder(CAMERA, 1.25, 0.05, 0.1, 10.0, 0.3, 1.4, 1, False).build(depth)
    mid = lambda hits: int(np.count_nonzero((hits[:, 0] > 2.2) & (hits[:, 0] < 5.8)))  # noqa: E731
    assert mid(off.hits) > 0 and mid(on.hits) == 0
    assert np.any(on.hits[:, 0] < 2.1) and np.any(on.hits[:, 0] > 5.9)
    assert cfg.grid_depth_edge_step == 0.0  # off unless asked for: sensor depth keeps every pixel


def test_depth_source_callable_replaces_sensor_depth():
    calls = []

    def net(rgb):
        calls.append(rgb.shape)
        return np.full(rgb.shape[:2], 2.0, np.float32)

    slam = Slam(SlamConfig(), SLAM_CAMERA, depth_source=net)
    out = slam.step(np.zeros((120, 160, 3), np.uint8), None, 0)
    assert calls == [(120, 160, 3)] and out.n_keyframes == 1
    assert np.count_nonzero(slam.map().data == OCCUPIED) > 0

    def broken(rgb):
        raise RuntimeError("model not loaded")

    with pytest.raises(SlamError, match="depth source failed: model not loaded"):
        Slam(SlamConfig(), SLAM_CAMERA, depth_source=broken).step(np.zeros((120, 160, 3), np.uint8), None, 0)


@pytest.mark.parametrize("rgb, depth, match", [
    (np.zeros((120, 160), np.uint8), np.zeros((120, 160), np.float32), "rgb must be a uint8 array"),
    (np.zeros((120, 160, 3), np.float32), np.zeros((120, 160), np.float32), "rgb must be a uint8 array"),
    (np.zeros((240, 320, 3), np.uint8), np.zeros((240, 320), np.float32), r"shape \(120, 160, 3\)"),
    (np.zeros((120, 160, 3), np.uint8), np.zeros((120, 161), np.float32), r"depth must be an array of shape"),
    (np.zeros((120, 160, 3), np.uint8), np.zeros((120, 160), np.int32), "float32/float64 metres or uint16"),
    (np.zeros((120, 160, 3), np.uint8), None, "depth must be an array"),
])
def test_wrong_image_shape_or_dtype_is_a_clear_error(rgb, depth, match):
    slam = Slam(SlamConfig(), SLAM_CAMERA)
    with pytest.raises(SlamError, match=match) as info:
        slam.step(rgb, depth, 0)
    assert isinstance(info.value, ValueError) and isinstance(info.value, VslamError)


def test_uint16_millimetre_depth_is_read_as_metres():
    a, b = Slam(SlamConfig(), SLAM_CAMERA), Slam(SlamConfig(), SLAM_CAMERA)
    rgb = np.zeros((120, 160, 3), np.uint8)
    a.step(rgb, np.full((120, 160), 2.0, np.float32), 0)
    b.step(rgb, np.full((120, 160), 2000, np.uint16), 0)
    assert np.array_equal(a.map().data, b.map().data)


def test_config_uses_rtabmap_names_and_rejects_unknown_keys():
    cfg = from_dict(SlamConfig, {"Grid/CellSize": 0.1, "Odom/Strategy": "intensity", "Vis/MinInliers": 30})
    assert (cfg.grid_cell_size, cfg.odom_strategy, cfg.vis_min_inliers) == (0.1, "intensity", 30)
    assert from_toml(SlamConfig, to_toml(cfg)) == cfg
    with pytest.raises(ConfigError, match="Grid/CellSize"):
        from_dict(SlamConfig, {"Grid/CellSiz": 0.1})
    with pytest.raises(ConfigError, match="not one of"):
        from_dict(SlamConfig, {"Odom/Strategy": "icp"})
    with pytest.raises(ConfigError, match="out of range"):
        from_dict(SlamConfig, {"Odom/KeyFrameThr": 1.5})
    keys = [row[0] for row in describe(SlamConfig)]
    for k in ("Grid/CellSize", "Grid/RangeMax", "Grid/RangeMin", "Grid/MaxObstacleHeight", "Grid/RayTracing",
              "Odom/Strategy", "Odom/KeyFrameThr", "Vis/MinInliers", "RGBD/ProximityBySpace",
              "RGBD/OptimizeMaxError", "Rtabmap/DetectionRate"):
        assert k in keys


def test_docs_table_lists_every_slam_parameter_as_the_code_declares_it():
    """docs/slam.md's parameter table holds each key's row as the declaration renders it (type,
    range, default, meaning): a description or default changed in the code and not in the page
    fails here (the page once said RGBD/RelocMaxSpeed adds 0.2 m where the code adds 5 cm)."""
    from pathlib import Path

    text = (Path(__file__).resolve().parents[1] / "docs" / "slam.md").read_text()
    for key, tp, default, doc in describe(SlamConfig):
        assert f"| `{key}` |" in text, f"docs/slam.md lacks {key}"
        row = f"| `{key}` | {tp} | `{default}` | {doc} |"
        assert row in text, f"docs/slam.md's row of {key} differs from its declaration: {row}"


def test_empty_odometry_iterations_are_refused_by_name():
    cfg = from_dict(SlamConfig, {"Odom/Iterations": []})
    with pytest.raises(SlamError, match="Odom/Iterations"):
        Slam(cfg, SLAM_CAMERA)


def test_a_wall_seen_over_a_sofa_does_not_clear_the_sofa():
    # bench31/08's sofa (2.0 × 0.9 m, 0.85 m high, below the camera at 1.25 m) against the south
    # wall, seen from 5 m away as in the scripted loop of tools/bench_slam.py: the rays to the
    # wall behind it pass between the sofa's own bearing bins (the pose of a keyframe there)
    spec = load_scene("bench31/08")
    sofa = next(b for b in spec.furniture if abs(b.cx - 5.8658) < 0.01)
    pose = se2_to_matrix(1.11, 3.35, 0.0)
    with World(spec, CAMERA) as world:
        world.set_pose(1.11, 3.35, 0.0)
        _, depth = world.render()
    cfg = SlamConfig()
    grids = {}
    for stop in (False, True):
        builder = ScanBuilder(CAMERA, 1.25, cfg.grid_cell_size, cfg.grid_range_min, cfg.grid_range_max,
                              cfg.grid_min_obstacle_height, cfg.grid_max_obstacle_height, cfg.grid_decimation,
                              True, ray_stop=stop)
        g = GlobalGrid(cfg.grid_cell_size, cfg.grid_occupied_ratio)
        g.add(builder.build(depth), pose)
        grids[stop] = g.to_grid()

    def free_on_sofa(grid):
        rows, cols = np.nonzero(grid.data == FREE)
        x = grid.origin[0] + (cols + 0.5) * grid.resolution
        y = grid.origin[1] + (rows + 0.5) * grid.resolution
        x0, y0, x1, y1 = sofa.bounds
        return int(np.count_nonzero((x > x0 + 0.05) & (x < x1 - 0.05) & (y > y0 + 0.05) & (y < y1 - 0.05)))

    assert free_on_sofa(grids[False]) > 20
    assert free_on_sofa(grids[True]) == 0
    # the floor in front of the sofa stays free: the rays stop at the sofa, not before it
    assert np.count_nonzero(grids[True].data == FREE) > 0.9 * np.count_nonzero(grids[False].data == FREE)
    assert cfg.grid_ray_stop and SlamConfig.__dataclass_fields__["grid_ray_stop"].metadata["absent"] is False
