"""How a depth network's errors turn floor into obstacles in the occupancy grid.

The grid (replay/slam/mapping.py) lifts each depth pixel to 3D with the camera's mount
height and calls it an obstacle when its height lies in [Grid/MinGroundHeight,
Grid/MaxObstacleHeight]. A floor pixel whose depth is short by a fraction e lands
e × mount_height above the floor, so at RGB-D's floor band (0.05 m) a few per cent of
depth error is enough to draw an obstacle.

For each candidate Grid/MinGroundHeight this prints, over the image-depth pairs of a
dataset split (true depth within Grid/RangeMax):
- floor→obstacle: the share of true floor pixels (true height below 0.05 m) that the
  network's depth makes obstacles;
- obstacles kept: the share of true obstacle pixels between 0.4 m and Grid/MaxObstacleHeight
  that stay obstacles (what a higher band costs).

Usage:
    python tools/mono_floor.py DATA CKPT [--split test] [--mount-height 1.25] [--json]

With --json the table is followed by one line of JSON, the figures, as the benchmarks do.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

from benchkit import add_json_flag, finish

BANDS = (0.05, 0.1, 0.15, 0.2, 0.25, 0.3, 0.35, 0.4)


def floor_rates(data: str, ckpt: str, split: str = "test", mount_height: float = 1.25,
                range_max: float = 4.0, max_height: float = 1.4, floor_band: float = 0.05,
                bands: tuple[float, ...] = BANDS) -> dict:
    """Per band: floor pixels made obstacles and true obstacles kept, in % (see the module)."""
    import pyarrow.parquet as pq

    from replay.depth import load_depth_source
    from replay.depth.errors import DepthError

    files = sorted(Path(data, "data").glob(f"{split}-*.parquet"))
    if not files:
        raise DepthError(f"{data}: no {split} shards (data/{split}-*.parquet)")
    src = load_depth_source(ckpt, threads=1)
    n_floor = n_obst = frames = 0
    floor_hit = np.zeros(len(bands), np.int64)
    obst_kept = np.zeros(len(bands), np.int64)
    rel = []
    for f in files:
        t = pq.read_table(f, columns=["rgb", "depth", "height", "width", "K"])
        for i in range(t.num_rows):
            h, w = t["height"][i].as_py(), t["width"][i].as_py()
            rgb = np.frombuffer(t["rgb"][i].as_py(), np.uint8).reshape(h, w, 3)
            d = np.frombuffer(t["depth"][i].as_py(), np.float32).reshape(h, w)
            _, fy, _, cy = t["K"][i].as_py()
            p = src(rgb)
            yo = ((np.arange(h, dtype=np.float32) - cy) / fy)[:, None]  # level camera: height = h0 - y·z
            true_h, pred_h = mount_height - yo * d, mount_height - yo * p
            ok = (d > 0) & (d <= range_max)
            floor = ok & (true_h < floor_band)
            obst = ok & (true_h >= 0.4) & (true_h <= max_height)
            pred_ok = (p <= range_max) & (pred_h <= max_height)
            n_floor += int(floor.sum())
            n_obst += int(obst.sum())
            for j, b in enumerate(bands):
                floor_hit[j] += int((floor & pred_ok & (pred_h >= b)).sum())
                obst_kept[j] += int((obst & pred_ok & (pred_h >= b)).sum())
            rel.append(np.abs(p[floor] - d[floor]) / d[floor])
            frames += 1
    r = np.concatenate(rel) if rel else np.zeros(1)
    return {"frames": frames, "floor_pixels": n_floor, "obstacle_pixels": n_obst,
            "floor_absrel": round(float(r.mean()), 4), "floor_relerr_p90": round(float(np.quantile(r, 0.9)), 4),
            "bands": [{"min_ground_height": b,
                       "floor_to_obstacle_pct": round(100.0 * floor_hit[j] / max(n_floor, 1), 2),
                       "obstacles_kept_pct": round(100.0 * obst_kept[j] / max(n_obst, 1), 2)}
                      for j, b in enumerate(bands)]}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("data", help="dataset folder (vslam-replay dataset)")
    ap.add_argument("ckpt", help="depth network checkpoint")
    ap.add_argument("--split", default="test")
    ap.add_argument("--mount-height", type=float, default=1.25, help="camera height above the floor (m)")
    ap.add_argument("--range-max", type=float, default=4.0, help="Grid/RangeMax (m)")
    add_json_flag(ap)
    args = ap.parse_args(argv)
    from replay.depth.errors import DepthError
    try:
        res = floor_rates(args.data, args.ckpt, args.split, args.mount_height, args.range_max)
    except DepthError as err:
        print(f"mono_floor: error: {err}", file=sys.stderr)
        return 2
    print(f"{res['frames']} frames, {res['floor_pixels']} floor pixels: floor depth AbsRel "
          f"{res['floor_absrel']:.3f}, 90th percentile {res['floor_relerr_p90']:.3f}")
    print("Grid/MinGroundHeight  floor→obstacle %  obstacles kept %")
    for b in res["bands"]:
        print(f"{b['min_ground_height']:20.2f}  {b['floor_to_obstacle_pct']:16.2f}  {b['obstacles_kept_pct']:16.2f}")
    return finish(res, args.json)


if __name__ == "__main__":
    raise SystemExit(main())
