"""Short simulator logs for the depth tests: a random walk through a real scene, RGB-D recorded."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from replay.geometry import se2_to_matrix
from replay.camera import PinholeCamera
from replay.log import LogWriter, Pose


def walk_log(path: Path, scene_id: str = "bench31/03", frames: int = 12, seed: int = 0, *,
             size: tuple[int, int] = (64, 48), depth_16: bool = False, with_depth: bool = True,
             with_session: bool = True) -> Path:
    """Record ``frames`` frames of a seeded random walk (forward, turning when blocked)."""
    from recorder.agent.actions import Action
    from recorder.sim.suites import load_scene
    from recorder.sim.world import World

    rng = np.random.default_rng(seed)
    spec = load_scene(scene_id)
    cam = PinholeCamera.from_hfov(size[0], size[1], 90.0)
    with World(spec, cam) as w, LogWriter(path) as log:
        if with_session:
            log.add_metadata("session", {"scene": spec.id, "variant": "walk", "mode": "rgbd", "seed": str(seed)})
        log.add_metadata("scene", {"spec": spec.to_json()})
        turn = Action.LEFT
        for i in range(frames):
            t = i * 100_000_000
            rgb, depth = w.render()
            log.write("/camera/color/image_raw", rgb, t)
            if with_depth:
                d = np.round(np.clip(depth, 0, 65.535) * 1000).astype(np.uint16) if depth_16 else depth
                log.write("/camera/depth/image_raw", d, t)
            log.write("/camera/color/camera_info", cam, t)
            x, y, yaw = w.pose
            m = se2_to_matrix(x, y, yaw)
            log.write("/ground_truth/pose", Pose(m, "world"), t)
            a = Action.FORWARD if rng.random() < 0.6 else turn
            if not w.step(a):
                turn = Action.LEFT if rng.random() < 0.5 else Action.RIGHT
                for _ in range(6):
                    w.step(turn)
    return path


@pytest.fixture(scope="module", autouse=True)
def one_thread():
    """Torch on one thread for a module's tests (bit-identical training; a fair share of 2 cores)."""
    import torch
    old = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(old)
