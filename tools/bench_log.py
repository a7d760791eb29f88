"""Benchmark the log layer against plain mcap on RGB-D frame streams.

Writes and reads 10 Hz RGB (uint8) + depth (float32) streams at 160×120 and
320×240 through LogWriter/LogReader and through a plain mcap Writer/reader
doing the same job by hand (rosbags CDR, zstd, 1 MiB chunks), interleaved in one
run. LogReader checks every chunk's CRC; the plain reader by default does not,
so a second read ratio compares against plain with CRC checks on. Prints write and read
throughput ratios (ours / plain), MB of log per
minute of session, and the reader's peak RSS (measured in a child process) for
a short and a 10× longer log.

    python tools/bench_log.py [--json] [--seconds 20] [--repeats 3]
"""

from __future__ import annotations

import argparse
import statistics
import sys
import tempfile
from pathlib import Path

import numpy as np

from mcap.reader import make_reader
from mcap.writer import CompressionType, Writer as McapWriter

from benchkit import add_json_flag, finish, run_measured, timed
from replay.log import LogReader, LogWriter, typestore
from replay.log.types import IMAGE, schema_text

RGB, DEPTH = "/camera/color/image_raw", "/camera/depth/image_raw"
PERIOD_NS = 100_000_000  # 10 Hz


def frames(width: int, height: int, n: int = 16, seed: int = 0) -> list[tuple[np.ndarray, np.ndarray]]:
    """Render-like frames: smooth shaded surfaces with fine texture and sensor noise."""
    rng = np.random.default_rng(seed)
    yy, xx = np.mgrid[0:height, 0:width].astype(np.float32)
    out = []
    for i in range(n):
        base = np.kron(rng.uniform(40, 220, (height // 8, width // 8, 3)), np.ones((8, 8, 1)))
        shade = (0.6 + 0.4 * np.sin((xx + 3 * i) / width * 6.0))[..., None]
        rgb = np.clip(base * shade + rng.normal(0, 3, base.shape), 0, 255).astype(np.uint8)
        depth = (1.0 + 3.0 * (yy / height) + 0.5 * np.sin(xx / 17.0 + i)).astype(np.float32)
        depth += rng.normal(0, 0.002, depth.shape).astype(np.float32)
        out.append((rgb, depth))
    return out


def write_ours(path: Path, fr: list, n: int) -> None:
    with LogWriter(path) as log:
        for i in range(n):
            rgb, depth = fr[i % len(fr)]
            log.write(RGB, rgb, i * PERIOD_NS)
            log.write(DEPTH, depth, i * PERIOD_NS)


def _image_msg(a: np.ndarray, encoding: str, t: int) -> object:
    m = typestore().types
    sec, nsec = divmod(t, 1_000_000_000)
    return m[IMAGE](header=m["std_msgs/msg/Header"](stamp=m["builtin_interfaces/msg/Time"](sec=sec, nanosec=nsec),
                                                    frame_id="camera"),
                    height=a.shape[0], width=a.shape[1], encoding=encoding, is_bigendian=0,
                    step=a.strides[0], data=a.reshape(-1).view(np.uint8))


def write_plain(path: Path, fr: list, n: int) -> None:
    store = typestore()
    with open(path, "wb") as f:
        w = McapWriter(f, chunk_size=1 << 20, compression=CompressionType.ZSTD)
        w.start(profile="ros2", library="bench")
        sid = w.register_schema(IMAGE, "ros2msg", schema_text(IMAGE).encode())
        c_rgb = w.register_channel(RGB, "cdr", sid)
        c_depth = w.register_channel(DEPTH, "cdr", sid)
        for i in range(n):
            rgb, depth = fr[i % len(fr)]
            t = i * PERIOD_NS
            w.add_message(c_rgb, t, bytes(store.serialize_cdr(_image_msg(rgb, "rgb8", t), IMAGE)), t)
            w.add_message(c_depth, t, bytes(store.serialize_cdr(_image_msg(depth, "32FC1", t), IMAGE)), t)
        w.finish()


def read_ours(path: Path) -> int:
    n = 0
    with LogReader(path) as log:
        for m in log.messages([RGB, DEPTH]):
            n += m.value.size
    return n


def read_plain(path: Path, validate_crcs: bool = False) -> int:
    store, n = typestore(), 0
    with open(path, "rb") as f:
        for _, _ch, msg in make_reader(f, validate_crcs=validate_crcs).iter_messages(topics=[RGB, DEPTH]):
            img = store.deserialize_cdr(msg.data, IMAGE)
            dt = np.uint8 if img.encoding == "rgb8" else np.float32
            n += np.frombuffer(img.data.tobytes(), dt).reshape(img.height, img.width, -1).size
    return n


def read_all(path: Path) -> int:
    """Read and decode every message of ``path`` (the reader-memory child's work)."""
    n = 0
    with LogReader(path) as log:
        for m in log.messages():
            n += m.value.size
    return n


def reader_rss_mb(path: Path) -> float:
    """Peak RSS (MB) of a fresh process that reads every message of ``path``."""
    return run_measured([sys.executable, str(Path(__file__).resolve()), "--read-child", str(path)])[1]


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    add_json_flag(ap)
    ap.add_argument("--seconds", type=float, default=60.0, help="session length of the timed logs")
    ap.add_argument("--repeats", type=int, default=5, help="interleaved repeats per measurement")
    ap.add_argument("--read-child", metavar="LOG", help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.read_child:
        read_all(Path(args.read_child))
        return 0
    n = int(args.seconds * 10)
    res: dict[str, float] = {}
    rows = []
    write_ratios, read_ratios, read_crc_ratios = [], [], []
    with tempfile.TemporaryDirectory() as d:
        tmp = Path(d)
        for w, h in ((160, 120), (320, 240)):
            fr = frames(w, h)
            ours, plain = tmp / f"ours{w}.mcap", tmp / f"plain{w}.mcap"
            tw_o, tw_p, tr_o, tr_p, tr_c = [], [], [], [], []
            for _ in range(args.repeats):
                tw_o.append(timed(write_ours, ours, fr, n)[1])
                tw_p.append(timed(write_plain, plain, fr, n)[1])
                tr_o.append(timed(read_ours, ours)[1])
                tr_p.append(timed(read_plain, ours)[1])  # the same file, read both ways
                tr_c.append(timed(read_plain, ours, True)[1])
            mw_o, mw_p, mr_o, mr_p, mr_c = map(statistics.median, (tw_o, tw_p, tr_o, tr_p, tr_c))
            read_crc_ratios.append(mr_c / mr_o)
            write_ratios.append(mw_p / mw_o)
            read_ratios.append(mr_p / mr_o)
            mb_min = ours.stat().st_size / 1e6 / (n / 10 / 60)
            res[f"mb_per_min_{w}"] = round(mb_min, 2)
            raw_mb = n * fr[0][0].nbytes * 2.333 / 1e6
            rows.append((f"{w}x{h}", n, mw_o, mw_p, mr_o, mr_p, mb_min,
                         plain.stat().st_size / 1e6 / (n / 10 / 60), raw_mb / (n / 10 / 60)))
        # reader memory: a short and a 10× longer log at 160×120
        fr = frames(160, 120)
        short, long_ = tmp / "short.mcap", tmp / "long.mcap"
        write_ours(short, fr, 100)
        write_ours(long_, fr, 1000)
        res["read_rss_mb_short"] = round(reader_rss_mb(short), 1)
        res["read_rss_mb_long"] = round(reader_rss_mb(long_), 1)
        sizes = (short.stat().st_size / 1e6, long_.stat().st_size / 1e6)
    res["write_ratio"] = round(min(write_ratios), 3)
    res["read_ratio"] = round(min(read_ratios), 3)
    res["read_ratio_both_crc"] = round(min(read_crc_ratios), 3)

    print(f"log benchmark: {args.seconds:g} s sessions at 10 Hz, RGB uint8 + depth float32, "
          f"zstd, median of {args.repeats} interleaved runs")
    print(f"{'size':>8} {'frames':>6} {'write ours':>10} {'plain':>7} {'read ours':>10} {'plain':>7}"
          f" {'MB/min ours':>11} {'plain':>7} {'raw':>7}")
    for r in rows:
        print(f"{r[0]:>8} {r[1]:>6} {r[2]:>9.3f}s {r[3]:>6.3f}s {r[4]:>9.3f}s {r[5]:>6.3f}s"
              f" {r[6]:>11.1f} {r[7]:>7.1f} {r[8]:>7.1f}")
    print(f"write ratio (ours/plain throughput, worst size): {res['write_ratio']:.3f}  (goal >= 0.8)")
    print(f"read ratio  (ours/plain throughput, worst size): {res['read_ratio']:.3f}  (goal >= 0.8)")
    print(f"read ratio with plain also checking chunk CRCs, as LogReader does: "
          f"{res['read_ratio_both_crc']:.3f}")
    print(f"reader peak RSS: {res['read_rss_mb_short']:.1f} MB for a 10 s log ({sizes[0]:.1f} MB), "
          f"{res['read_rss_mb_long']:.1f} MB for a 100 s log ({sizes[1]:.1f} MB)")
    return finish(res, args.json, sort_keys=True)


if __name__ == "__main__":
    sys.exit(main())
