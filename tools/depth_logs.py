"""Record short RGB-D logs of a seeded random walk through a scene (depth-network training data).

A walk is cheaper than a closed-loop session (no SLAM, no planning), and gives the
same kind of pairs: the robot's camera at its height, moving forward and turning.
Closed-loop logs from ``vslam-record session`` are used the same way.

Usage:
    python tools/depth_logs.py SCENE... -o DIR [--frames 400] [--seed 0]
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

from replay.geometry import se2_to_matrix
from replay.camera import PinholeCamera
from replay.log import LogWriter, Pose


def record_walk(scene_id: str, path: Path, frames: int = 400, seed: int = 0,
                size: tuple[int, int] = (160, 120), hfov_deg: float = 90.0) -> Path:
    """Write one walk log: forward 70 % of ticks, bursts of turning, a new heading after a bump."""
    from recorder.agent.actions import Action
    from recorder.sim.suites import load_scene
    from recorder.sim.world import World

    rng = np.random.default_rng(seed)
    spec = load_scene(scene_id)
    cam = PinholeCamera.from_hfov(size[0], size[1], hfov_deg)
    tmp = path.with_suffix(".partial")
    with World(spec, cam, seed=seed) as w, LogWriter(tmp) as log:
        log.add_metadata("session", {"scene": spec.id, "variant": "walk", "mode": "rgbd", "seed": str(seed)})
        log.add_metadata("scene", {"spec": spec.to_json()})
        turn, burst = Action.LEFT, 0
        for i in range(frames):
            t = i * 100_000_000
            rgb, depth = w.render()
            log.write("/camera/color/image_raw", rgb, t)
            log.write("/camera/depth/image_raw", depth, t)
            log.write("/camera/color/camera_info", cam, t)
            x, y, yaw = w.pose
            m = se2_to_matrix(x, y, yaw)
            log.write("/ground_truth/pose", Pose(m, "world"), t)
            if burst > 0:
                w.step(turn)
                burst -= 1
            elif rng.random() < 0.7:
                if not w.step(Action.FORWARD):
                    turn, burst = (Action.LEFT if rng.random() < 0.5 else Action.RIGHT), int(rng.integers(6, 30))
            else:
                turn, burst = (Action.LEFT if rng.random() < 0.5 else Action.RIGHT), int(rng.integers(1, 12))
    tmp.replace(path)
    return path


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("scenes", nargs="+", help="scene ids (SUITE/NN) or a suite name")
    ap.add_argument("-o", "--output", required=True, help="folder for the logs")
    ap.add_argument("--frames", type=int, default=400)
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args(argv)
    from recorder.sim.suites import load_suite
    from tqdm import tqdm

    ids = [s for x in args.scenes for s in ([x] if "/" in x else [r.id for r in load_suite(x)])]
    out = Path(args.output)
    out.mkdir(parents=True, exist_ok=True)
    for sid in tqdm(ids, unit="log"):
        p = out / f"{sid.replace('/', '_')}_walk{args.seed}.mcap"
        if not p.exists():
            record_walk(sid, p, args.frames, args.seed)
    return 0


if __name__ == "__main__":
    sys.exit(main())
