"""Small sample sessions for the log tests: every topic of the table, random images."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from replay.camera import PinholeCamera
from replay.geometry import base_to_camera_optical, se2_to_matrix
from replay.grid import OccupancyGrid
from replay.log import (LogWriter, Marker, Odometry, Path as LogPath, Pose, SlamStatus, Transform,
                        Twist, write_session)

CAMERA = PinholeCamera.from_hfov(32, 24, 90.0)


def sample_values(i: int, rng: np.random.Generator) -> dict[str, object]:
    """One frame's value for every topic of the table."""
    pose = se2_to_matrix(0.1 * i, -0.05 * i, 0.2 * i)
    grid = rng.choice(np.array([-1, 0, 100], np.int8), size=(7, 9))
    return {
        "/camera/color/image_raw": rng.integers(0, 256, (24, 32, 3), dtype=np.uint8),
        "/camera/depth/image_raw": rng.uniform(0.1, 8.0, (24, 32)).astype(np.float32),
        "/camera/color/camera_info": CAMERA,
        "/tf": [Transform("map", "odom", np.eye(4)), Transform("odom", "base_link", pose)],
        "/cmd_vel": Twist(0.25, 0.0 if i % 3 else 0.5236),
        "/slam/odom": Odometry(pose, "map", "base_link", 0.25, -0.1),
        "/slam/map": OccupancyGrid(grid, 0.05, (-1.5, 2.25)),
        "/slam/status": SlamStatus(SlamStatus.TRACKING if i % 5 else SlamStatus.LOST,
                                   0.8, 0.012, i // 3, i // 7, i // 5),
        "/explore/frontiers": [Marker("frontiers", k, rng.uniform(-3, 3, (4, 3))) for k in range(2)],
        "/explore/goal": Pose(se2_to_matrix(1.0, 2.0, 0.5)),
        "/plan": LogPath(rng.uniform(-3, 3, (5, 2))),
        "/ground_truth/pose": Pose(pose),
    }


def write_sample(path: Path, frames: int = 20, period_ns: int = 100_000_000, seed: int = 0,
                 extra_depth_16: bool = False, **writer_kw: object) -> dict[str, list[tuple[int, object]]]:
    """Write a session of ``frames`` camera frames; returns topic → [(t, value)] written."""
    rng = np.random.default_rng(seed)
    written: dict[str, list[tuple[int, object]]] = {}
    with LogWriter(path, **writer_kw) as log:
        gt = OccupancyGrid(rng.choice(np.array([-1, 0, 100], np.int8), size=(6, 8)), 0.05, (0.0, 0.0))
        write_session(log, scene_spec={"rooms": 3, "area_m2": 42.0}, seeds={"scene": 7, "session": seed},
                      config_toml="[slam]\n\"Grid/CellSize\" = 0.05\n", ground_truth=gt,
                      versions={"python": "3.11"})
        log.write("/tf_static", [Transform("base_link", "camera", base_to_camera_optical(1.25))], 0)
        log.write("/ground_truth/map", gt, 0)
        written["/tf_static"] = [(0, None)]
        written["/ground_truth/map"] = [(0, gt)]
        for i in range(frames):
            t = i * period_ns
            for topic, value in sample_values(i, rng).items():
                log.write(topic, value, t)
                written.setdefault(topic, []).append((t, value))
            if extra_depth_16:
                d = rng.integers(0, 10000, (24, 32), dtype=np.uint16)
                log.write("/camera/depth/image_mm", d, t)
                written.setdefault("/camera/depth/image_mm", []).append((t, d))
    return written
