"""Benchmark SLAM where it breaks: closed-loop sessions in the 13 large bench31 flats, replayed.

Logs: one 240 s ``orient`` session per large flat (bench31 members over 60 m²), recorded once
with a fixed configuration, :func:`recording_args`, and cached in ``datasets/slam_large/`` (ignored
by git; a missing or torn log, or one recorded with another configuration, is recorded again,
unless ``--keep-logs``, which replays it as it is, with this code's SLAM defaults for the SLAM keys
it was recorded with otherwise, and lists the keys under ``stale_config``: a new SLAM parameter
compared on the same logs).
They are recorded with oracle localisation: the robot drives on its true pose, so the
trajectory explores the whole flat and does not depend on the SLAM under test (which only the
replay runs), and the map those poses build from the logged depth is the area the trajectory
saw.

Each log is replayed open loop with ``vslam-replay slam --localisation slam``: the images the
recorded run saw, every estimate new.  Per flat it prints ATE RMSE (aligned by the known start
pose, replay.metrics.trajectory), the largest heading error, map IoU against the ground truth
over the area the true trajectory saw (so it measures whether the map is right, not how much
was explored), over-coverage (SLAM-known cells outside the ground truth's known area, as a share
of it), loss events, and ms per frame of the whole step and of its odometry call; then the mean
and the worst flat.

Usage: python tools/bench_slam_large.py [--json] [--scenes 19,27] [--cache DIR] [--set Grid/CellSize=0.1] [--keep-logs]
"""

from __future__ import annotations

import argparse
import math
import os
import subprocess
import sys
from pathlib import Path

import numpy as np

from benchkit import Stopwatch, add_json_flag, finish, python_module
from odom_timer import OdomTimer

ROOT = Path(__file__).resolve().parents[1]
CACHE = ROOT / "datasets" / "slam_large"
SUITE = "bench31"
# the fixed recording; its name is part of every cached log's name
RECORDING_NAME = "orient-oracle-240s-s0"
RECORDING_DURATION = 240.0
RECORDING_OVERRIDES = ("recorder.localisation=oracle",)


def recording_job(scene: str):
    """The fixed recording of ``scene`` as a sweep job (what its log's configuration is checked against)."""
    from recorder.sweep import Job
    return Job(scene, "orient", "rgbd", 0, 0, RECORDING_DURATION, RECORDING_OVERRIDES)


def recording_args(scene: str) -> list[str]:
    """The session command's arguments of the fixed recording of ``scene``."""
    job = recording_job(scene)
    return ["--scene", scene, "--variant", job.variant, "--mode", job.mode, "--duration", f"{job.duration:g}",
            "--seed", str(job.seed), *(a for o in job.overrides for a in ("--set", o))]


def large_scenes(wanted: str | None) -> list[str]:
    from recorder.sim.suites import load_suite
    refs = [r for r in load_suite(SUITE) if r.size == "large"]
    if wanted:
        keys = {w.strip() for w in wanted.split(",")}
        refs = [r for r in refs if r.id in keys or r.id.split("/")[1] in keys]
        if not refs:
            raise SystemExit(f"bench_slam_large: --scenes {wanted!r} names no large {SUITE} flat")
    return [r.id for r in refs]


def cached_log(cache: Path, scene: str, keep: bool = False) -> tuple[Path, list[str]]:
    """The recorded session of ``scene``, recorded now if the cache lacks it, holds a torn one, or
    holds one recorded with another configuration than this code records (a default changed
    since: its trajectory and its true-pose map, the IoU's reference, are another experiment's),
    unless ``keep``: then such a log is replayed as it is.  Returns (log, the configuration keys
    it was recorded with otherwise)."""
    from recorder.sweep import config_differs
    path = cache / f"{scene.replace('/', '-')}_{RECORDING_NAME}.mcap"
    stale = config_differs(path, recording_job(scene))
    if stale:
        what = f"{path.name} was recorded with another configuration ({', '.join(sorted(stale)[:4])}" \
               f"{' ...' if len(stale) > 4 else ''})"
        print(f"{what}: {'replayed as it is (--keep-logs)' if keep else 'recording it again'}",
              file=sys.stderr, flush=True)
        if keep:
            return path, sorted(stale)
    if stale is None or stale:
        cache.mkdir(parents=True, exist_ok=True)
        print(f"recording {scene} ({RECORDING_NAME}) into {path} ...", file=sys.stderr, flush=True)
        r = subprocess.run(python_module("recorder.cli", "session", *recording_args(scene),
                                         "-o", str(path), "--force", "-q"), capture_output=True, text=True)
        if r.returncode != 0:
            raise SystemExit(f"bench_slam_large: recording {scene} failed: {r.stderr.strip().splitlines()[-1:]}")
    return path, []


def current_slam(keys: list[str]) -> list[str]:
    """``KEY=VALUE`` overrides that set the SLAM keys among ``keys`` (``slam.Odom/...``) to this
    code's defaults (TOML values); keys this code does not have are left out."""
    import json

    from replay.config import to_dict
    from replay.slam.config import SlamConfig
    defaults = to_dict(SlamConfig())
    out = []
    for k in keys:
        name = k.removeprefix("slam.")
        if k.startswith("slam.") and name in defaults:
            out.append(f"{name}={json.dumps(defaults[name])}")
    return out


def _final(path: Path, topic: str):
    from replay.log import LogReader
    last = None
    with LogReader(path, warn=False) as log:
        for m in log.messages([topic]):
            last = m.value
    return last


def map_scores(recorded: Path, derived: Path) -> tuple[float, float]:
    """(map IoU over the area the true trajectory saw, over-coverage) of the derived log's final map."""
    from replay.grid import UNKNOWN, OccupancyGrid
    from replay.log import LogReader
    from replay.metrics.align import agreement, resample_to

    with LogReader(recorded, warn=False) as log:
        gt = log.first("/ground_truth/map")
        T = next(tf.matrix for tf in log.first("/tf_static") if tf.parent == "world" and tf.child == "map")
    seen = resample_to(_final(recorded, "/slam/map"), T, gt) >= 0     # mapped from the true poses
    slam = resample_to(_final(derived, "/slam/map"), T, gt)
    gt_known = gt.data >= 0
    over = float(np.count_nonzero((slam >= 0) & ~gt_known)) / max(1, int(np.count_nonzero(gt_known)))
    within = np.where(seen, slam, UNKNOWN).astype(np.int8)
    gt_seen = OccupancyGrid(np.where(seen, gt.data, UNKNOWN).astype(np.int8), gt.resolution, gt.origin)
    return agreement(within, gt_seen)["map_iou"], over


def bench_flat(scene: str, log: Path, derived: Path, overrides: list[str]) -> dict:
    from replay.metrics.trajectory import trajectory_error
    from replay.slam.replay import replay_slam

    tmp = derived.with_name(f".{derived.name}.partial")
    tmp.unlink(missing_ok=True)
    with OdomTimer() as timer, Stopwatch() as sw:
        res = replay_slam(log, tmp, overrides=overrides, localisation="slam")
    wall = sw.seconds
    os.replace(tmp, derived)
    err = trajectory_error(derived)
    iou, over = map_scores(log, derived)
    n = max(1, timer.frames)
    return {"scene": scene, "frames": res.frames, "ate_rmse_m": round(err.ate_rmse_m, 4),
            "yaw_err_deg_max": round(err.yaw_err_deg_max, 2), "yaw_err_deg_rmse": round(err.yaw_err_deg_rmse, 2),
            "map_iou": round(iou, 4), "over_coverage": round(over, 4), "losses": res.losses,
            "loop_closures": res.loop_closures, "step_ms": round(1e3 * timer.step_s / n, 2),
            "odom_ms": round(1e3 * timer.odom_s / n, 2), "replay_s": round(wall, 1)}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    add_json_flag(ap)
    ap.add_argument("--scenes", help="a subset of the large flats: member numbers or ids (19,27)")
    ap.add_argument("--cache", default=str(CACHE), help=f"where the recorded logs are kept (default {CACHE})")
    ap.add_argument("--set", action="append", default=[], metavar="PARAM=VALUE",
                    help="SLAM parameter override for the replay (RTAB-Map names)")
    ap.add_argument("--keep-logs", action="store_true",
                    help="replay cached logs recorded with another configuration as they are, not "
                         "recorded again (to compare a new parameter on the same logs), with this "
                         "code's SLAM defaults for the SLAM keys they differ in; the keys are "
                         "listed under stale_config")
    args = ap.parse_args()
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    cache = Path(args.cache)
    rows, stale = [], set()
    for scene in large_scenes(args.scenes):
        log, differs = cached_log(cache, scene, args.keep_logs)
        stale.update(differs)
        # a kept log replays the SLAM under test, as a current one does: today's defaults for the
        # SLAM keys it was recorded with otherwise, then --set
        overrides = [*current_slam(differs), *args.set]
        derived = cache / "derived" / (log.stem + ".slam.mcap")
        derived.parent.mkdir(parents=True, exist_ok=True)
        r = bench_flat(scene, log, derived, overrides)
        rows.append(r)
        print(f"{scene}: ATE {r['ate_rmse_m']:.3f} m, heading error max {r['yaw_err_deg_max']:.1f}° "
              f"(RMSE {r['yaw_err_deg_rmse']:.1f}°), map IoU {r['map_iou']:.3f}, over-coverage "
              f"{100 * r['over_coverage']:.1f} %, losses {r['losses']}, loops {r['loop_closures']}, "
              f"{r['step_ms']:.1f} ms/frame (odometry {r['odom_ms']:.1f})", flush=True)
    step = sum(r["step_ms"] * r["frames"] for r in rows) / max(1, sum(r["frames"] for r in rows))
    odom = sum(r["odom_ms"] * r["frames"] for r in rows) / max(1, sum(r["frames"] for r in rows))
    worst = max(rows, key=lambda r: r["ate_rmse_m"])
    summary = {
        "scenes": len(rows), "recording": RECORDING_NAME,
        "ate_rmse_m_mean": round(float(np.mean([r["ate_rmse_m"] for r in rows])), 4),
        "ate_rmse_m_max": max(r["ate_rmse_m"] for r in rows),
        "yaw_err_deg_max": max(r["yaw_err_deg_max"] for r in rows),
        "map_iou_mean": round(float(np.mean([r["map_iou"] for r in rows])), 4),
        "map_iou_min": min(r["map_iou"] for r in rows),
        "over_coverage_max": max(r["over_coverage"] for r in rows),
        "losses_total": sum(r["losses"] for r in rows),
        "step_ms_160": round(step, 2), "step_over_odom_160": round(step / odom, 3) if odom > 0 else math.nan,
        "worst": worst["scene"], "flats": rows,
    }
    if stale:
        summary["stale_config"] = sorted(stale)
    print(f"mean over {len(rows)} flats: ATE {summary['ate_rmse_m_mean']:.3f} m, map IoU "
          f"{summary['map_iou_mean']:.3f}; worst: ATE {summary['ate_rmse_m_max']:.3f} m ({worst['scene']}), "
          f"heading error {summary['yaw_err_deg_max']:.1f}°, map IoU {summary['map_iou_min']:.3f}, over-coverage "
          f"{100 * summary['over_coverage_max']:.1f} %; losses {summary['losses_total']}; "
          f"{step:.1f} ms/frame, {summary['step_over_odom_160']:.2f}x the odometry call")
    return finish(summary, args.json, sort_keys=True)


if __name__ == "__main__":
    sys.exit(main())
