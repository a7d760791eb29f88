"""The simulated world: procedural apartments, ground truth, collisions, camera."""

from __future__ import annotations

import math
import subprocess
import sys

import numpy as np
import pytest

from recorder.agent.actions import Action
from recorder.sim.generator import generate_apartment
from recorder.sim.gtmap import ground_truth_map, reachable_rooms
from recorder.sim.scene import Box, SceneError, SceneSpec
from recorder.sim.suites import load_scene, load_suite, resolve_scene
from recorder.sim.world import World
from replay.camera import PinholeCamera

CAM = PinholeCamera.from_hfov(160, 120, 90.0)


def test_same_seed_and_area_give_the_same_scene():
    a = generate_apartment(7, 80)
    b = generate_apartment(7, 80)
    assert a.to_json() == b.to_json()
    assert generate_apartment(8, 80).to_json() != a.to_json()


def test_scene_spec_round_trips_through_json():
    spec = generate_apartment(11, 120)
    again = SceneSpec.from_json(spec.to_json())
    assert again == spec


@pytest.mark.parametrize("area", [28, 45, 59, 61, 140, 251])
def test_apartments_have_rooms_doors_and_the_requested_area(area):
    spec = generate_apartment(3, area)
    x0, y0, x1, y1 = spec.bounds
    assert (x1 - x0) * (y1 - y0) == pytest.approx(area, rel=1e-3)
    assert len(spec.rooms) >= 2
    for room in spec.rooms:
        if not room.name.startswith("corridor"):
            assert 6.0 - 1e-6 <= room.area <= 30.0 + 1e-6, room
    assert all(0.8 <= d.width <= 1.0 for d in spec.doorways)
    assert len(spec.doorways) >= len(spec.rooms) - 1
    assert 0 <= len(spec.low_obstacles) <= 3
    assert all(0.1 <= b.sz <= 0.3 for b in spec.low_obstacles)


def test_impossible_requests_are_refused_with_a_clear_error():
    with pytest.raises(SceneError, match="impossible"):
        generate_apartment(1, 5)
    with pytest.raises(SceneError, match="non-negative"):
        generate_apartment(-1, 40)
    with pytest.raises(SceneError, match="impossible"):
        resolve_scene("apartment:1:5")
    with pytest.raises(SceneError, match="unknown suite"):
        resolve_scene("nosuch/01")
    with pytest.raises(SceneError, match="members 01 to 31"):
        resolve_scene("bench31/32")


def test_bench31_has_18_small_and_13_large_scenes_spanning_28_to_251():
    refs = load_suite("bench31")
    assert len(refs) == 31
    assert sum(r.size == "small" for r in refs) == 18
    assert sum(r.size == "large" for r in refs) == 13
    areas = [r.area_m2 for r in refs]
    assert min(areas) == pytest.approx(28, abs=1) and max(areas) == pytest.approx(251, abs=1)
    train = load_suite("train")
    assert not {r.seed for r in train} & {r.seed for r in refs}


@pytest.mark.parametrize("scene_id", [f"bench31/{i:02d}" for i in (1, 5, 12, 18, 19, 24, 31)])
def test_every_room_is_reachable_and_ground_truth_area_matches_the_spec(scene_id):
    spec = load_scene(scene_id)
    grid = ground_truth_map(spec)
    assert sorted(reachable_rooms(spec, grid)) == sorted(r.name for r in spec.rooms)
    # floor not under furniture, less the wall footprint and the corners a 0.2 m disc cannot sweep
    furniture = sum(b.sx * b.sy for b in spec.furniture + spec.low_obstacles)
    free = float(np.count_nonzero(grid.data == 0)) * grid.resolution ** 2
    assert 0.8 * (spec.area_m2 - furniture) <= free <= spec.area_m2 - furniture
    assert grid.known_area_m2() > free


def test_ground_truth_marks_a_hand_built_room_exactly():
    # a 4 m × 3 m room with 0.1 m walls centred on its edges
    walls = [Box(2.0, 0.0, 4.1, 0.1, 0, 2.6, "m"), Box(2.0, 3.0, 4.1, 0.1, 0, 2.6, "m"),
             Box(0.0, 1.5, 0.1, 3.1, 0, 2.6, "m"), Box(4.0, 1.5, 0.1, 3.1, 0, 2.6, "m")]
    spec = SceneSpec(id="box", seed=0, area_m2=12.0, bounds=(0, 0, 4, 3), wall_height=2.6, boxes=walls,
                     start=(2.0, 1.5, 0.0))
    grid = ground_truth_map(spec, robot_radius=0.2)
    free = np.count_nonzero(grid.data == 0) * 0.0025
    # interior 3.9 × 2.9 minus the four corners a disc cannot sweep: (4 - π) r² = 0.034 m²
    assert free == pytest.approx(3.9 * 2.9 - 0.034, abs=0.1)
    row, col = grid.world_to_cell(2.0, 0.0)
    assert grid.data[row, col] == 100


def test_robot_cannot_pass_through_a_wall():
    spec = load_scene("bench31/03")
    with World(spec, CAM) as world:
        # face the nearest wall along +x from the start and drive far past it
        x, y, _ = spec.start
        world.set_pose(x, y, 0.0)
        for _ in range(400):
            world.step(Action.FORWARD)
        wall_x = min(b.bounds[0] for b in spec.obstacles(1.3)
                     if b.bounds[1] - 0.2 < y < b.bounds[3] + 0.2 and b.bounds[0] > x)
        assert world.pose[0] <= wall_x - 0.2 + 0.01
        assert world.pose[0] > wall_x - 0.2 - 0.07  # stopped at the wall, not short of it
        assert world.pose[1] == y
        assert not world.step(Action.FORWARD)


def test_turn_actions_turn_by_the_configured_rate():
    spec = load_scene("bench31/03")
    with World(spec, CAM) as world:
        yaw0 = world.pose[2]
        for _ in range(3):
            world.step(Action.LEFT)
        assert math.degrees(world.pose[2] - yaw0) == pytest.approx(9.0)
        world.step(Action.RIGHT)
        world.step(Action.STAY)
        assert math.degrees(world.pose[2] - yaw0) == pytest.approx(6.0)


def test_depth_to_a_known_wall_matches_the_geometry_within_1cm():
    wall = Box(3.0, 0.0, 0.1, 8.0, 0.0, 2.6, "m")
    spec = generate_apartment(1, 40)
    spec.boxes = [wall]
    spec.materials = {"m": next(iter(generate_apartment(1, 40).materials.values()))}
    with World(spec, CAM) as world:
        world.set_pose(0.5, 0.0, 0.0)
        _, depth = world.render()
    # the wall's face is at x = 2.95, 2.45 m ahead: z-depth is constant over a fronto-parallel wall
    centre = depth[50:70, 70:90]
    assert np.all(np.abs(centre - 2.45) < 0.01)
    assert np.all(depth[depth > 0] < 10.0)


def test_camera_has_a_90_degree_horizontal_field_of_view():
    assert math.degrees(2 * math.atan(CAM.width / 2 / CAM.fx)) == pytest.approx(90.0)


RENDER_SCRIPT = """
import hashlib, sys
from recorder.sim.suites import load_scene
from recorder.sim.world import World
from replay.camera import PinholeCamera
spec = load_scene('bench31/05')
with World(spec, PinholeCamera.from_hfov(160, 120, 90.0)) as w:
    h = hashlib.sha256()
    for a in [0, 1, 1, 0, 2]:
        w.step(a)
        rgb, depth = w.render()
        h.update(rgb.tobytes()); h.update(depth.tobytes())
print(h.hexdigest())
"""


def test_renders_are_byte_identical_across_two_processes():
    digests = [subprocess.run([sys.executable, "-c", RENDER_SCRIPT], capture_output=True, text=True,
                              check=True).stdout.strip() for _ in range(2)]
    assert digests[0] == digests[1] and len(digests[0]) == 64


def test_rgb_frames_are_textured_and_some_surfaces_are_plain():
    spec = load_scene("bench31/29")
    kinds = {m.kind for m in spec.materials.values()}
    assert {"wood", "plain"} <= kinds and ({"wallpaper", "plaster"} & kinds)
    with World(spec, CAM) as world:
        rgb, depth = world.render()
    assert rgb.shape == (120, 160, 3) and rgb.dtype == np.uint8
    assert depth.shape == (120, 160) and depth.dtype == np.float32
    assert rgb.std() > 5.0
