"""Sweep scheduling: 1 vs 2 local workers, scheduling overhead against direct runs, Ray vs local.

Usage: python tools/bench_sweep.py [--jobs 8] [--duration 4] [--json]

Runs N short real sessions (scenes bench31/01..N, variant orient, rgbd, seed 0) with
``recorder.sweep.make_jobs`` + ``run_sweep``, each run into its own fresh output folder,
in this order in one run (so that each ratio compares neighbours in time):

    direct      the same N sessions run one after another as the very command ``run_job``
                runs (``python -m recorder.cli session ... -q``), one subprocess each: both
                sides pay the same process start-up, so the difference is scheduling
    local 1     run_sweep(workers=1)
    local 2 (a) run_sweep(workers=2)
    ray 2       run_sweep(backend="ray", workers=2): includes ray.init(num_cpus=2) and
                ray.shutdown(), as ``vslam-record sweep --backend ray`` pays them
    local 2 (b) run_sweep(workers=2) again
    ray 2 warm  run_sweep(backend="ray", workers=2) with Ray already started (init timed apart)

Figures:
    speedup_2_over_1   local 1 / mean(local 2 a, b)            goal >= 1.8
    ray_over_local     ray 2 / mean(local 2 a, b)              goal <= 1.15
    sched_overhead_1   (local 1 − direct) / direct
"""

from __future__ import annotations

import argparse
import os
import subprocess
import tempfile
from pathlib import Path

os.environ["RAY_USAGE_STATS_ENABLED"] = "0"

from benchkit import Stopwatch, add_json_flag, print_json, python_module, timed
from recorder.sweep import make_jobs, run_sweep


def direct(jobs, out: Path) -> float:
    """The jobs' sessions run one after another, one subprocess each (same argv as run_job)."""
    out.mkdir(parents=True)
    with Stopwatch() as sw:
        for job in jobs:
            argv = python_module("recorder.cli", "session", "--scene", job.scene, "--variant", job.variant,
                                 "--mode", job.mode, "--duration", repr(job.duration), "--seed", str(job.seed),
                                 "-o", str(out / job.name), "--force", "-q")
            subprocess.run(argv, capture_output=True, text=True, check=True)
    return sw.seconds


def swept(jobs, out: Path, **kw) -> float:
    out.mkdir(parents=True)
    res, wall = timed(run_sweep, jobs, out, progress=False, **kw)
    if res.count("done") != len(jobs):
        bad = [r for r in res.results if r.status != "done"]
        raise SystemExit(f"sweep {kw}: {len(bad)} jobs not done: {bad[0].name}: {bad[0].error}")
    return wall


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--jobs", type=int, default=8, help="sessions per sweep (scenes bench31/01..N)")
    ap.add_argument("--duration", type=float, default=4.0, help="simulated seconds per session")
    ap.add_argument("--no-warm-ray", action="store_true", help="skip the run on an already started Ray")
    add_json_flag(ap)
    args = ap.parse_args()
    scenes = [f"bench31/{i:02d}" for i in range(1, args.jobs + 1)]
    jobs = make_jobs(scenes, ["orient"], 1, duration=args.duration)
    total = Stopwatch()
    w: dict[str, float] = {}
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        w["direct"] = direct(jobs, tmp / "direct")
        w["local1"] = swept(jobs, tmp / "local1", workers=1)
        w["local2a"] = swept(jobs, tmp / "local2a", workers=2)
        w["ray2"] = swept(jobs, tmp / "ray2", workers=2, backend="ray")
        w["local2b"] = swept(jobs, tmp / "local2b", workers=2)
        if not args.no_warm_ray:
            import ray
            w["ray_init"] = timed(ray.init, num_cpus=2, include_dashboard=False, log_to_driver=False)[1]
            try:
                w["ray2_warm"] = swept(jobs, tmp / "ray2warm", workers=2, backend="ray")
            finally:
                w["ray_shutdown"] = timed(ray.shutdown)[1]
    local2 = (w["local2a"] + w["local2b"]) / 2
    out = {
        "speedup_2_over_1": w["local1"] / local2,
        "ray_over_local": w["ray2"] / local2,
        "sched_overhead_1": (w["local1"] - w["direct"]) / w["direct"],
        "local1_over_direct": w["local1"] / w["direct"],
        **({"ray_warm_over_local": w["ray2_warm"] / local2} if "ray2_warm" in w else {}),
        **{f"{k}_s": v for k, v in w.items()},
        "local2_mean_s": local2,
        "per_job_direct_s": w["direct"] / len(jobs),
        "total_s": total.seconds,
    }
    print(f"{len(jobs)} sessions of {args.duration:g} s simulated (scenes {scenes[0]}..{scenes[-1]}, variant orient), "
          f"each run into a fresh folder; one subprocess per session on every side")
    print(f"{'run':44s} {'wall s':>8s}")
    names = [("direct, sequential subprocesses", "direct"), ("run_sweep local, 1 worker", "local1"),
             ("run_sweep local, 2 workers (a)", "local2a"), ("run_sweep ray, 2 workers (with init)", "ray2"),
             ("run_sweep local, 2 workers (b)", "local2b"), ("ray.init(num_cpus=2)", "ray_init"),
             ("run_sweep ray, 2 workers (Ray started)", "ray2_warm"), ("ray.shutdown()", "ray_shutdown")]
    for label, k in names:
        if k in w:
            print(f"{label:44s} {w[k]:8.2f}")
    print(f"{'figure':44s} {'value':>8s}   goal")
    for label, k, goal in [("speedup 2 workers over 1", "speedup_2_over_1", ">= 1.8"),
                           ("ray over local (2 workers, ray incl. init)", "ray_over_local", "<= 1.15"),
                           ("ray (already started) over local", "ray_warm_over_local", ""),
                           ("scheduling overhead, local 1 vs direct", "sched_overhead_1", "")]:
        if k in out:
            v = f"{100 * out[k]:+.1f} %" if k == "sched_overhead_1" else f"{out[k]:.2f}"
            print(f"{label:44s} {v:>8s}   {goal}")
    print(f"load average at end: {' '.join(f'{x:.2f}' for x in os.getloadavg())} on {os.cpu_count()} CPUs; "
          f"total {out['total_s']:.0f} s")
    if args.json:
        print_json(out, ndigits=4)


if __name__ == "__main__":
    main()
