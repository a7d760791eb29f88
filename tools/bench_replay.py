"""Replay speed: real-time factor, replay over odometry-only, reader throughput, memory vs log length.

Usage: python tools/bench_replay.py [--scene bench31/03] [--short 4] [--long 40] [--rounds 2] [--json]

Records a short and a 10x longer real session (variant orient, 160x120, seed 0) into a
temporary folder, then measures, in one run:
    replay_rtf_160      simulated seconds of log per wall second of ``replay_slam(src, out)``
                        (open-loop SLAM re-run writing a derived log), on the long log, in-process
                        (best of --rounds); the children's factors (with start-up) are printed too
    replay_over_odom    replay wall time over the tracking odometry time of the same frames,
                        both from the same replay: the first ``Odometry.register`` call of each
                        ``Slam.step`` is timed inside the replay (as tools/bench_record.py does).
                        Also printed: replay over a pure frame-to-frame odometry pass on the same
                        frames (read + decode + register each on the previous), run interleaved
                        with the replays, and over its register calls alone
    reader              LogReader over all messages with decode="value": MB/s and frames/s
    rss_mb_short/long   peak RSS of a fresh subprocess that replays the short / long log
                        (its ru_maxrss, as the kernel reports it to the parent)
Defaults are 4 s and 40 s on bench31/03: seed 0 there is done exploring at 40 s, so an 80 s
recording is only 5x an 8 s one (bench31/22 ends at 46 s; bench31/31 runs 80 s but is lost
most of the time, 319 losses).  The printed length ratio says what was got.
Goals (printed, not judged): replay_over_odom <= 1.2; memory flat in log length.
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
from pathlib import Path

from benchkit import Stopwatch, add_json_flag, last_json, print_json, run_measured, timed
from odom_timer import OdomTimer

RGB, DEPTH = "/camera/color/image_raw", "/camera/depth/image_raw"


def timed_replay(src: Path, out: Path, timer: OdomTimer) -> dict:
    from replay.slam.replay import replay_slam
    out.unlink(missing_ok=True)
    odom0, calls0 = timer.odom_s, timer.frames
    res, wall = timed(replay_slam, src, out)
    return {"wall": wall, "odom": timer.odom_s - odom0, "odom_calls": timer.frames - calls0, "frames": res.frames}


def pure_odometry(src: Path) -> dict:
    """Frame-to-frame odometry on the log's frames: read, decode, register each frame on the previous one."""
    import numpy as np

    from replay.log import LogReader
    from replay.slam.frames import validate_frame
    from replay.slam.odometry import Odometry, make_rgbd, pin_threads
    from replay.slam.replay import recorded_config, resolve_mount_height, resolve_slam_config

    pin_threads()
    total = Stopwatch()
    reg_s = 0.0
    n = 0
    with LogReader(src) as log:
        recorded = recorded_config(log.metadata(), str(src))
        c = resolve_slam_config(recorded.slam, [])
        camera = log.camera()
        static = log.first("/tf_static") if "/tf_static" in log.topics else []
        odom = Odometry(camera, resolve_mount_height(static, recorded)[0], c.odom_strategy, c.odom_depth_max,
                        c.odom_iterations, c.odom_planar, c.odom_fallback_iterations)
        prev, frame, eye = None, {}, np.eye(4)
        for m in log.messages([RGB, DEPTH], decode="value"):
            frame[m.topic] = m.value
            if len(frame) < 2:
                continue
            rgb, depth = validate_frame(frame[RGB], frame[DEPTH], camera)
            frame = {}
            cur = make_rgbd(rgb, depth)
            if prev is not None:
                reg_s += timed(odom.register, cur, prev, eye)[1]
            prev = cur
            n += 1
    return {"wall": total.seconds, "register": reg_s, "frames": n}


def reader_throughput(src: Path) -> dict:
    from replay.log import LogReader
    size = src.stat().st_size
    n = frames = 0
    with Stopwatch() as sw, LogReader(src) as log:
        for m in log.messages(decode="value"):
            n += 1
            frames += m.topic == RGB
    wall = sw.seconds
    return {"wall": wall, "mb_s": size / 1e6 / wall, "frames_s": frames / wall, "msgs_s": n / wall,
            "mb": size / 1e6}


def child(src: str, out: str) -> None:
    """Replay one log in this fresh process and print its wall time as JSON (the parent reads its peak RSS)."""
    from replay.slam.replay import replay_slam
    res, wall = timed(replay_slam, src, out)
    print_json({"wall": wall, "frames": res.frames})


def run_child(src: Path, out: Path) -> dict:
    out.unlink(missing_ok=True)
    stdout, rss_mb = run_measured([sys.executable, os.path.abspath(__file__), "--child", str(src), str(out)])
    return {**last_json(stdout), "rss_mb": rss_mb}


def record(scene: str, duration: float, path: Path) -> tuple[float, float]:
    from recorder.config import make_config
    from recorder.session import Session
    from replay.log import LogReader
    with Stopwatch() as sw:
        Session(scene, make_config("orient", [f"recorder.duration={duration:g}"]), seed=0).run(path)
    with LogReader(path) as log:
        return log.duration_s, sw.seconds


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scene", default="bench31/03")
    ap.add_argument("--short", type=float, default=4.0, help="simulated seconds of the short log")
    ap.add_argument("--long", type=float, default=40.0, help="simulated seconds of the long log")
    ap.add_argument("--rounds", type=int, default=2, help="interleaved replay / pure-odometry rounds")
    add_json_flag(ap)
    ap.add_argument("--child", nargs=2, metavar=("SRC", "OUT"), help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.child:
        child(*args.child)
        return

    total = Stopwatch()
    timer = OdomTimer()
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        short, long_ = tmp / "short.mcap", tmp / "long.mcap"
        dur_s, rec_s = record(args.scene, args.short, short)
        dur_l, rec_l = record(args.scene, args.long, long_)

        replays, pures = [], []
        for _ in range(args.rounds):
            replays.append(timed_replay(long_, tmp / "derived.mcap", timer))
            pures.append(pure_odometry(long_))
        rd = reader_throughput(long_)
        c_short = run_child(short, tmp / "c_short.mcap")
        c_long = run_child(long_, tmp / "c_long.mcap")

    best = min(replays, key=lambda r: r["wall"])
    pure = min(pures, key=lambda r: r["wall"])
    out = {
        "replay_rtf_160": dur_l / best["wall"],
        "replay_over_odom": best["wall"] / best["odom"],
        "replay_over_pure_odom": best["wall"] / pure["wall"],
        "replay_over_pure_register": best["wall"] / pure["register"],
        "replay_rtf_160_short_child": dur_s / c_short["wall"],
        "replay_rtf_160_long_child": dur_l / c_long["wall"],
        "reader_mb_s": rd["mb_s"],
        "reader_frames_s": rd["frames_s"],
        "rss_mb_short": c_short["rss_mb"],
        "rss_mb_long": c_long["rss_mb"],
        "rss_long_over_short": c_long["rss_mb"] / c_short["rss_mb"],
        "replay_s": best["wall"],
        "replay_odom_s": best["odom"],
        "pure_odom_s": pure["wall"],
        "pure_register_s": pure["register"],
        "short_sim_s": dur_s,
        "long_sim_s": dur_l,
        "long_over_short_length": dur_l / dur_s,
        "record_short_s": rec_s,
        "record_long_s": rec_l,
        "child_short_s": c_short["wall"],
        "child_long_s": c_long["wall"],
        "total_s": total.seconds,
    }
    fr = best["frames"]
    print(f"scene {args.scene}, variant orient, 160x120; logs of {dur_s:.1f} s and {dur_l:.1f} s simulated "
          f"(recorded in {rec_s:.1f} s and {rec_l:.1f} s wall)")
    print(f"{'measure':44s} {'value':>12s}   goal")
    rows = [
        ("replay real-time factor (long log, best of %d)" % args.rounds, f"{out['replay_rtf_160']:.2f}", ""),
        ("  replay wall, s  (%d frames)" % fr, f"{best['wall']:.2f}", ""),
        ("  tracking odometry inside replay, s", f"{best['odom']:.2f}", ""),
        ("  per frame: replay / tracking odom, ms",
         f"{1000 * best['wall'] / fr:.1f} / {1000 * best['odom'] / fr:.1f}", ""),
        ("replay_over_odom (replay / its tracking odom)", f"{out['replay_over_odom']:.2f}", "<= 1.2"),
        ("pure f2f odometry pass (read+decode+reg), s", f"{pure['wall']:.2f}", ""),
        ("  of which register, s", f"{pure['register']:.2f}", ""),
        ("replay / pure f2f odometry pass", f"{out['replay_over_pure_odom']:.2f}", ""),
        ("replay / pure f2f register only", f"{out['replay_over_pure_register']:.2f}", ""),
        ("replay real-time factor, child: short / long",
         f"{out['replay_rtf_160_short_child']:.2f} / {out['replay_rtf_160_long_child']:.2f}", ""),
        ("reader (long log, decode=value), MB/s", f"{rd['mb_s']:.1f}", ""),
        ("reader frames/s", f"{rd['frames_s']:.0f}", ""),
        ("reader messages/s  (%.1f MB in %.2f s)" % (rd["mb"], rd["wall"]), f"{rd['msgs_s']:.0f}", ""),
        ("peak RSS, replay of short log (child), MB", f"{c_short['rss_mb']:.0f}", ""),
        ("peak RSS, replay of long log (child), MB", f"{c_long['rss_mb']:.0f}", "flat in length"),
        ("  long / short", f"{out['rss_long_over_short']:.2f}", "~1"),
        ("  child wall, s: short / long", f"{c_short['wall']:.1f} / {c_long['wall']:.1f}", ""),
    ]
    for name, val, goal in rows:
        print(f"{name:44s} {val:>12s}   {goal}")
    if dur_l < 9 * dur_s:
        print(f"note: the long log is only {dur_l / dur_s:.1f}x the short one (the session ended early: "
              f"exploration done); pick a larger --scene for a 10x log")
    print("replay rounds (wall s / odom s): " + ", ".join(f"{r['wall']:.2f}/{r['odom']:.2f}" for r in replays)
          + "; pure f2f: " + ", ".join(f"{p['wall']:.2f}" for p in pures))
    print(f"total {out['total_s']:.0f} s wall")
    if args.json:
        print_json(out, ndigits=4)


if __name__ == "__main__":
    main()
