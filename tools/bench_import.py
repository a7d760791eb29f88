"""Benchmark ``vslam-replay import`` against rosbags reading the same bag.

Writes a ROS 1 bag the way the tests do (tools/bag_samples.py: a camera driver's bgr8
colour, 16UC1 depth, camera info and a motion-capture pose, 30 Hz, 640×480, render-like
frames), then, alternating in one run, times:
- read: rosbags' AnyReader reading and deserialising every message import uses;
- import: the whole import (topics found, pairing, decoding, writing the log), with each
  chunk compression (zstd, the default, then lz4 and none);
- copy: ``shutil.copyfile`` of the bag, the floor of anything that writes the bag's bytes
  out again (an import writes every image it reads).

Prints ``import_fps`` (frames per second of the import), ``import_over_read`` (the
median import time over the median read time; goal <= 1.5), ``copy_over_read`` (the copy's
over the read: the least any importer that writes its frames can reach) and the import's peak RSS
in a child process for a short and a 10× longer bag (``import_rss_mb_short`` /
``_long``: streaming keeps them level).

    python tools/bench_import.py [--json] [--seconds 60] [--repeats 3] [--rss 10,100]
"""

from __future__ import annotations

import argparse
import shutil
import statistics
import sys
import tempfile
from pathlib import Path

import numpy as np

from bag_samples import BagWriter
from benchkit import Stopwatch, add_json_flag, print_json, python_module, run_measured
from replay.camera import PinholeCamera
from replay.geometry import se2_to_matrix

PERIOD_NS = 33_333_333  # 30 Hz
COMPRESSIONS = ("zstd", "lz4", "none")   # zstd: the default, as recorded logs


def frames(width: int, height: int, n: int = 8) -> list[tuple[np.ndarray, np.ndarray]]:
    """bench_log's render-like frames as a camera driver sends them: bgr8 and 16UC1 mm."""
    from bench_log import frames as log_frames
    return [(np.ascontiguousarray(rgb[:, :, ::-1]), np.clip(depth * 1000.0, 0, 65535).astype(np.uint16))
            for rgb, depth in log_frames(width, height, n)]


def write_bag(path: Path, seconds: float, width: int = 640, height: int = 480) -> int:
    """A driver-like ROS 1 bag; returns its frame count."""
    cam = PinholeCamera.from_hfov(width, height, 69.0)
    fr = frames(width, height)
    n = int(round(seconds * 1e9 / PERIOD_NS))
    with BagWriter(path, "ros1") as w:
        for i in range(n):
            t = 1_700_000_000_000_000_000 + i * PERIOD_NS
            bgr, depth = fr[i % len(fr)]
            w.image("/camera/color/image_raw", t, bgr, "bgr8")
            w.camera_info("/camera/color/camera_info", t, cam)
            w.image("/camera/aligned_depth_to_color/image_raw", t + 1_000_000, depth, "16UC1")
            w.pose("/mocap/pose", t, se2_to_matrix(0.01 * i, 0.0, 0.001 * i))
    return n


def time_read(bag: Path) -> float:
    """rosbags reading and deserialising every message import uses."""
    from rosbags.highlevel import AnyReader
    with Stopwatch() as sw, AnyReader([bag]) as r:
        for c, _, raw in r.messages(connections=r.connections):
            r.deserialize(raw, c.msgtype)
    return sw.seconds


def time_import(bag: Path, out: Path, compression: str = "zstd") -> float:
    from replay.importing.bag import open_bag
    from replay.importing.core import import_source
    with Stopwatch() as sw:
        src = open_bag(bag)
        try:
            import_source(src, out, compression=compression)
        finally:
            src.close()
    return sw.seconds


def time_copy(bag: Path, out: Path) -> float:
    """A plain copy of the bag's bytes to a new file (written out, as an import's log is)."""
    with Stopwatch() as sw:
        shutil.copyfile(bag, out)
    return sw.seconds


def child_rss(bag: Path, out: Path) -> float:
    """Peak RSS (MB) of ``vslam-replay import`` in a fresh process."""
    return run_measured(python_module("replay.cli", "import", str(bag), "-o", str(out), "-q", "--force"))[1]


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=60.0, help="length of the timed bag")
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--rss", default="10,100", help="short and long bag lengths (s) for the RSS check")
    add_json_flag(ap)
    args = ap.parse_args()
    with tempfile.TemporaryDirectory(prefix="bench_import_") as tmp:
        tmp = Path(tmp)
        bag = tmp / "driver.bag"
        n = write_bag(bag, args.seconds)
        size_gb = bag.stat().st_size / 1e9
        print(f"bag: {n} frames, 640x480 bgr8 + 16UC1 at 30 Hz, {size_gb:.2f} GB (ROS 1)")
        time_read(bag)  # page cache warm for both
        reads, copies, imports = [], [], {c: [] for c in COMPRESSIONS}
        for _ in range(args.repeats):
            reads.append(time_read(bag))
            copies.append(time_copy(bag, tmp / "copy.bag"))
            (tmp / "copy.bag").unlink()
            for c in COMPRESSIONS:
                imports[c].append(time_import(bag, tmp / "out.mcap", c))
                (tmp / "out.mcap").unlink()
        tr = statistics.median(reads)
        tis = {c: statistics.median(v) for c, v in imports.items()}
        ti = tis["zstd"]
        tc = statistics.median(copies)
        print(f"read+deserialise (rosbags): {tr:.2f} s median of {args.repeats} "
              f"({', '.join(f'{x:.2f}' for x in reads)})")
        print(f"copy of the bag (the floor of writing its bytes): {tc:.2f} s median "
              f"({', '.join(f'{x:.2f}' for x in copies)}); copy/read {tc / tr:.2f}")
        for c, v in imports.items():
            print(f"import --compression {c}: {tis[c]:.2f} s median ({', '.join(f'{x:.2f}' for x in v)}); "
                  f"{n / tis[c]:.1f} frames/s; import/read {tis[c] / tr:.2f}"
                  + (" (goal <= 1.5)" if c == "zstd" else ""))
        bag.unlink()
        short_s, long_s = (float(x) for x in args.rss.split(","))
        rss = []
        for secs in (short_s, long_s):
            b = tmp / f"rss_{secs:g}.bag"
            write_bag(b, secs)
            rss.append(child_rss(b, tmp / "rss.mcap"))
            b.unlink()
            (tmp / "rss.mcap").unlink()
        print(f"peak RSS of import: {rss[0]:.0f} MB for {short_s:g} s, {rss[1]:.0f} MB for {long_s:g} s "
              f"(ratio {rss[1] / rss[0]:.2f})")
    if args.json:
        print_json({"import_fps": round(n / ti, 2), "import_over_read": round(ti / tr, 3),
                    "read_s": round(tr, 3), "import_s": round(ti, 3), "frames": n,
                    "copy_s": round(tc, 3), "copy_over_read": round(tc / tr, 3),
                    "import_over_read_lz4": round(tis["lz4"] / tr, 3),
                    "import_over_read_none": round(tis["none"] / tr, 3),
                    "import_rss_mb_short": round(rss[0], 1), "import_rss_mb_long": round(rss[1], 1),
                    "rss_seconds": [short_s, long_s]}, sort_keys=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
