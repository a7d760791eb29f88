"""Recorder speed: real-time factor, stage shares, logging overhead, memory and log size.

Usage: python tools/bench_record.py [--scene bench31/03] [--duration 30] [--json]

Runs the real closed loop (sim → SLAM → agent → log) and measures, in one run:
    rtf_160 / rtf_320       simulated seconds per wall second at 160×120 and 320×240
    shares                  each stage's share of a step (render, slam, agent, log, sim)
    step_over_render_odom   the whole step over render plus the tracking odometry call
    log_overhead            (time with logging − time without) / time without, sessions
                            with logging on and off run interleaved
    peak_rss_mb             peak resident memory of this process
    mb_per_min              MB of log per minute of session at 160×120
"""

from __future__ import annotations

import argparse
import tempfile
from pathlib import Path

from benchkit import Stopwatch, add_json_flag, peak_rss_mb, print_json
from odom_timer import OdomTimer
from recorder.config import make_config
from recorder.session import Session


def run(scene: str, width: int, duration: float, log: bool, out: Path | None, timer: OdomTimer):
    cfg = make_config("orient", [f"recorder.duration={duration}", f"camera.width={width}",
                                 f"camera.height={width * 3 // 4}"])
    odom0 = timer.odom_s
    with Stopwatch() as sw:
        res = Session(scene, cfg, seed=0).run(out, write_log=log)
    return res, sw.seconds, timer.odom_s - odom0


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scene", default="bench31/03")
    ap.add_argument("--duration", type=float, default=30.0, help="simulated seconds per session")
    ap.add_argument("--rounds", type=int, default=5, help="interleaved on/off rounds for the overhead (best of each)")
    add_json_flag(ap)
    args = ap.parse_args()
    timer = OdomTimer()
    with tempfile.TemporaryDirectory() as tmp:
        on, off, sizes, results = [], [], [], {}
        for i in range(args.rounds):
            p = Path(tmp) / f"s{i}.mcap"
            res, wall, odom = run(args.scene, 160, args.duration, True, p, timer)
            on.append(wall)
            sizes.append(p.stat().st_size / 1e6 / (res.duration_s / 60.0))
            results.setdefault(160, (res, wall, odom))
            _, wall_off, _ = run(args.scene, 160, args.duration, False, None, timer)
            off.append(wall_off)
        res320, wall320, odom320 = run(args.scene, 320, args.duration, True, Path(tmp) / "w.mcap", timer)
    res160, wall160, odom160 = results[160]
    stages = res160.timings
    step_total = sum(stages.values())
    out = {
        "rtf_160": res160.duration_s / wall160,
        "rtf_320": res320.duration_s / wall320,
        "step_over_render_odom": step_total / (stages["render"] + odom160),
        "log_overhead": (min(on) - min(off)) / min(off),
        "peak_rss_mb": peak_rss_mb(),
        "mb_per_min": sum(sizes) / len(sizes),
    }
    print(f"scene {args.scene}, {args.duration:g} s sessions, variant orient")
    print(f"real-time factor   160x120 {out['rtf_160']:.2f}   320x240 {out['rtf_320']:.2f}")
    print("stage shares (160x120): " + ", ".join(f"{k} {100 * v / step_total:.1f} %" for k, v in stages.items()))
    print(f"  odometry call alone {1000 * odom160 / res160.ticks:.1f} ms/step, render "
          f"{1000 * stages['render'] / res160.ticks:.1f} ms/step, whole step {1000 * step_total / res160.ticks:.1f} ms")
    print(f"whole step / (render + odometry)  {out['step_over_render_odom']:.2f}")
    print(f"logging on {min(on):.2f} s, off {min(off):.2f} s (best of {args.rounds}): overhead "
          f"{100 * out['log_overhead']:.1f} %")
    print(f"peak RSS {out['peak_rss_mb']:.0f} MB, log {out['mb_per_min']:.1f} MB per minute at 160x120")
    print(f"session: {res160.summary()}")
    if args.json:
        print_json(out, ndigits=4)


if __name__ == "__main__":
    main()
