"""``vslam-replay dataset``: image–depth pairs from session logs into Parquet shards + info.json.

Layout of a dataset folder (LeRobot-style: plain files and one description)::

    info.json                  features, counts, the split by scene, statistics, the source logs
                               (each with the revision that recorded it), and ``versions``: the
                               code that wrote the dataset (``vslam-explore.revision`` in a checkout)
    data/train-00000.parquet   pairs of the train scenes (then val-…, test-…)

Each row is one camera frame: RGB (raw rgb8 bytes), depth (raw float32 metres,
0 = missing), height, width, intrinsics K = (fx, fy, cx, cy), the ground-truth
pose of /ground_truth/pose (4×4, row-major; null where the log has none), scene id, session
id, log time and frame index. The split is by scene, decided before any pixel
is read, so a scene's frames all land in one split and the shards of one split
hold no other scene. Memory stays bounded: logs are streamed, and at most one
row group per split is held before it is written.
"""

from __future__ import annotations

import hashlib
import json
import math
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Iterable, Sequence

import numpy as np

from replay.depth.errors import DepthError
from replay.depth.pairs import Pair, describe_log, find_logs, read_pairs
from replay.log.metadata import package_versions

FORMAT = "vslam-depth-pairs"
FORMAT_VERSION = 1
SPLITS = ("train", "val", "test")


def assign_splits(scenes: Iterable[str], val_frac: float = 0.1, test_frac: float = 0.1,
                  val_scenes: Sequence[str] = (), test_scenes: Sequence[str] = ()) -> dict[str, str]:
    """Scene → split. Explicit lists win; otherwise fractions of the scenes, in a fixed
    hash order (so adding a log does not reshuffle unrelated scenes), train kept non-empty
    unless the fractions take everything.

    Raises:
        DepthError: bad fractions, or a scene named in both lists.
    """
    scenes = sorted(set(scenes))
    both = set(val_scenes) & set(test_scenes)
    if both:
        raise DepthError(f"scene(s) {', '.join(sorted(both))} named for both val and test")
    if val_scenes or test_scenes:
        return {s: "test" if s in test_scenes else "val" if s in val_scenes else "train" for s in scenes}
    if not (0 <= val_frac <= 1 and 0 <= test_frac <= 1 and val_frac + test_frac <= 1):
        raise DepthError(f"split fractions val={val_frac} test={test_frac} must be in [0, 1] and sum to <= 1")
    order = sorted(scenes, key=lambda s: hashlib.sha256(s.encode()).hexdigest())
    n = len(order)
    n_test, n_val = round(test_frac * n), round(val_frac * n)
    n_val = min(n_val, n - n_test)
    if val_frac + test_frac < 1 and n > 0 and n_test + n_val >= n:
        if n_val > 0:
            n_val -= 1
        elif n_test > 0:
            n_test -= 1
    out = {}
    for i, s in enumerate(order):
        out[s] = "test" if i < n_test else "val" if i < n_test + n_val else "train"
    return out


def _split_options(val_frac: float, test_frac: float, val_scenes: Sequence[str],
                   test_scenes: Sequence[str]) -> str:
    """The options that chose the split, as the user gave them."""
    if val_scenes or test_scenes:
        named = [f"--{k}-scenes {','.join(v)}" for k, v in (("val", val_scenes), ("test", test_scenes)) if v]
        return " ".join(named)
    return f"--val-frac {val_frac:g} --test-frac {test_frac:g}"


def check_train_split(split_of: dict[str, str], val_frac: float = 0.1, test_frac: float = 0.1,
                      val_scenes: Sequence[str] = (), test_scenes: Sequence[str] = ()) -> None:
    """Refuse a split that leaves no scene for training.

    Raises:
        DepthError: naming the scenes of each split and the options that put them there.
    """
    if not split_of or any(sp == "train" for sp in split_of.values()):
        return
    where = "; ".join(f"{sp}: {', '.join(sorted(sc for sc, s in split_of.items() if s == sp))}"
                      for sp in SPLITS if sp in split_of.values())
    fix = ("leave at least one scene out of --val-scenes/--test-scenes" if val_scenes or test_scenes
           else "lower --val-frac/--test-frac to sum below 1")
    raise DepthError(
        f"the train split would be empty: {_split_options(val_frac, test_frac, val_scenes, test_scenes)} "
        f"holds out every scene ({where}); {fix}, or pass --eval-only for a dataset that only eval-depth reads")


class _Stats:
    """Streaming per-channel RGB and depth statistics (sums in float64)."""

    def __init__(self) -> None:
        self.rgb_sum = np.zeros(3)
        self.rgb_sq = np.zeros(3)
        self.rgb_n = 0
        self.d_sum = self.d_sq = 0.0
        self.d_n = self.d_total = 0
        self.d_min, self.d_max = math.inf, -math.inf

    def add(self, rgb: np.ndarray, depth: np.ndarray) -> None:
        x = rgb.reshape(-1, 3).astype(np.float64) / 255.0
        self.rgb_sum += x.sum(0)
        self.rgb_sq += (x * x).sum(0)
        self.rgb_n += x.shape[0]
        v = depth[depth > 0].astype(np.float64)
        self.d_total += depth.size
        if v.size:
            self.d_sum += v.sum()
            self.d_sq += (v * v).sum()
            self.d_n += v.size
            self.d_min, self.d_max = min(self.d_min, v.min()), max(self.d_max, v.max())

    def to_json(self) -> dict[str, Any]:
        if not self.rgb_n:
            return {}
        mean = self.rgb_sum / self.rgb_n
        std = np.sqrt(np.maximum(self.rgb_sq / self.rgb_n - mean ** 2, 0.0))
        out: dict[str, Any] = {"rgb": {"mean": _r(mean), "std": _r(std), "range": "[0, 1]"}}
        if self.d_n:
            dm = self.d_sum / self.d_n
            out["depth"] = {"mean": round(dm, 6), "std": round(math.sqrt(max(self.d_sq / self.d_n - dm * dm, 0)), 6),
                            "min": round(float(self.d_min), 6), "max": round(float(self.d_max), 6),
                            "valid_fraction": round(self.d_n / self.d_total, 6)}
        else:
            out["depth"] = {"valid_fraction": 0.0}
        return out


def _r(a: np.ndarray) -> list[float]:
    return [round(float(v), 6) for v in a]


def _schema():
    import pyarrow as pa
    fields: list[tuple[str, pa.DataType]] = [
        ("rgb", pa.binary()), ("depth", pa.binary()), ("height", pa.int32()), ("width", pa.int32()),
        ("K", pa.list_(pa.float64(), 4)), ("pose", pa.list_(pa.float64(), 16)),
        ("scene", pa.string()), ("session", pa.string()), ("t_ns", pa.int64()), ("frame", pa.int32())]
    return pa.schema(fields)


@dataclass
class _SplitWriter:
    """Rows of one split → shards of at most ``shard_rows`` rows, row groups of ``group_rows``."""

    folder: Path
    split: str
    group_rows: int
    shard_rows: int
    shards: list[str] = field(default_factory=list)
    pairs: int = 0
    _rows: list[Pair] = field(default_factory=list)
    _writer: Any = None
    _in_shard: int = 0
    stats: _Stats = field(default_factory=_Stats)
    scenes: set[str] = field(default_factory=set)
    shapes: set[tuple[int, int]] = field(default_factory=set)

    def add(self, p: Pair) -> None:
        self._rows.append(p)
        self.stats.add(p.rgb, p.depth)
        self.scenes.add(p.scene)
        self.shapes.add(p.depth.shape)
        self.pairs += 1
        if len(self._rows) >= self.group_rows:
            self._flush()

    def _flush(self) -> None:
        import pyarrow as pa
        import pyarrow.parquet as pq
        if not self._rows:
            return
        if self._writer is None:
            name = f"{self.split}-{len(self.shards):05d}.parquet"
            self._writer = pq.ParquetWriter(self.folder / name, _schema(), compression="zstd")
            self.shards.append(f"data/{name}")
        rows = self._rows
        table = pa.table({
            "rgb": [np.ascontiguousarray(p.rgb).tobytes() for p in rows],
            "depth": [np.ascontiguousarray(p.depth, dtype=np.float32).tobytes() for p in rows],
            "height": pa.array([p.depth.shape[0] for p in rows], pa.int32()),
            "width": pa.array([p.depth.shape[1] for p in rows], pa.int32()),
            "K": [list(p.K) for p in rows],
            "pose": [None if p.pose is None else p.pose.reshape(-1).tolist() for p in rows],
            "scene": [p.scene for p in rows], "session": [p.session for p in rows],
            "t_ns": pa.array([p.t_ns for p in rows], pa.int64()),
            "frame": pa.array([p.frame for p in rows], pa.int32())}, schema=_schema())
        self._writer.write_table(table)
        self._in_shard += len(rows)
        self._rows = []
        if self._in_shard >= self.shard_rows:
            self._close_shard()

    def _close_shard(self) -> None:
        if self._writer is not None:
            self._writer.close()
            self._writer = None
            self._in_shard = 0

    def close(self) -> None:
        self._flush()
        self._close_shard()

    def abort(self) -> None:
        """Let go of the open shard without writing more: the dataset failed, and its folder is
        discarded (a failed write has closed pyarrow's file already; writing again would raise
        over the error that ended the dataset)."""
        self._rows = []
        if self._writer is not None:
            try:
                self._writer.close()
            except (OSError, ValueError):   # pyarrow's errors are both (ArrowIOError, ArrowInvalid)
                pass
            self._writer = None


@dataclass
class DatasetSummary:
    """What :func:`write_dataset` wrote."""

    path: Path
    pairs: int
    logs: int
    splits: dict[str, dict[str, Any]]
    bytes: int

    def describe(self) -> str:
        from replay.errors import plural
        parts = [f"{k} {plural(v['pairs'], 'pair')} / {plural(len(v['scenes']), 'scene')}"
                 for k, v in self.splits.items() if v["pairs"]]
        return (f"{plural(self.pairs, 'pair')} from {plural(self.logs, 'log')} ({'; '.join(parts)}), "
                f"{self.bytes / 1e6:.1f} MB")


def write_dataset(inputs: Sequence[str | os.PathLike[str]], out: str | os.PathLike[str], *, stride: int = 1,
                  val_frac: float = 0.1, test_frac: float = 0.1, val_scenes: Sequence[str] = (),
                  test_scenes: Sequence[str] = (), force: bool = False, group_rows: int = 64,
                  shard_rows: int = 1024, progress: bool = False, require_train: bool = False) -> DatasetSummary:
    """Write the image–depth pairs of logs into a dataset folder (atomically).

    Args:
        inputs: logs, or folders searched for ``*.mcap``.
        out: the dataset folder; refused if it exists, unless ``force``.
        stride: keep every stride-th frame of each log.
        val_frac, test_frac, val_scenes, test_scenes: the split by scene (:func:`assign_splits`).
        group_rows, shard_rows: rows per Parquet row group and per shard file.
        progress: a tqdm bar over the logs.
        require_train: refuse a split that leaves the train split empty, before anything is
            written (``vslam-replay dataset`` sets it unless ``--eval-only``; off here, for
            held-out datasets that are only evaluated).

    Raises:
        DepthError: no logs, a log without depth or color, no pairs at all, bad split, an
            empty train split with ``require_train``.
        LogError: the output exists without ``force``, or is or holds an input.
    """
    from replay.log.output import atomic_output

    if stride < 1:
        raise DepthError(f"stride must be >= 1, got {stride}")
    logs = find_logs(inputs)
    sources = [describe_log(p) for p in logs]
    split_of = assign_splits([s.scene for s in sources], val_frac, test_frac, val_scenes, test_scenes)
    unknown = sorted((set(val_scenes) | set(test_scenes)) - set(split_of))
    if unknown:
        raise DepthError(f"split names scene(s) {', '.join(unknown)} that no log holds; "
                         f"scenes: {', '.join(sorted(split_of))}")
    if require_train:
        check_train_split(split_of, val_frac, test_frac, val_scenes, test_scenes)
    with atomic_output(out, force, kind="dataset", inputs=[*inputs, *logs]) as tmp:
        (tmp / "data").mkdir(parents=True)
        writers = {s: _SplitWriter(tmp / "data", s, group_rows, shard_rows) for s in SPLITS}
        sessions = []
        bar = None
        if progress:
            from tqdm import tqdm
            bar = tqdm(total=len(sources), unit="log", desc="dataset", disable=None)
        try:
            for src in sources:
                w = writers[split_of[src.scene]]
                before = w.pairs
                for p in read_pairs(src, stride):
                    w.add(p)
                sessions.append({"log": str(src.path), "session": src.session, "scene": src.scene,
                                 "mode": src.mode, "split": split_of[src.scene], "pairs": w.pairs - before,
                                 "revision": src.revision})
                if bar is not None:
                    bar.update(1)
                    bar.set_postfix(pairs=sum(x.pairs for x in writers.values()))
            for w in writers.values():
                w.close()
        except BaseException:
            for w in writers.values():
                w.abort()
            raise
        finally:
            if bar is not None:
                bar.close()
        total = sum(w.pairs for w in writers.values())
        if total == 0:
            raise DepthError(f"no image–depth pairs in {', '.join(map(str, logs))}")
        if require_train and writers["train"].pairs == 0:
            scenes = sorted(sc for sc, sp in split_of.items() if sp == "train")
            raise DepthError(f"the train split would be empty: its scene(s) {', '.join(scenes)} gave no "
                             f"image–depth pairs; nothing was written")
        shapes = set().union(*(w.shapes for w in writers.values()))
        hw: list[int | None] = list(next(iter(shapes))) if len(shapes) == 1 else [None, None]
        all_stats = _Stats()
        for w in writers.values():
            s = w.stats
            all_stats.rgb_sum += s.rgb_sum
            all_stats.rgb_sq += s.rgb_sq
            all_stats.rgb_n += s.rgb_n
            all_stats.d_sum += s.d_sum
            all_stats.d_sq += s.d_sq
            all_stats.d_n += s.d_n
            all_stats.d_total += s.d_total
            all_stats.d_min, all_stats.d_max = min(all_stats.d_min, s.d_min), max(all_stats.d_max, s.d_max)
        splits = {s: {"scenes": sorted(sc for sc, sp in split_of.items() if sp == s), "pairs": writers[s].pairs,
                      "shards": writers[s].shards, "stats": writers[s].stats.to_json()} for s in SPLITS}
        info = {
            "format": FORMAT, "version": FORMAT_VERSION, "pairs": total, "stride": stride,
            "features": {
                "rgb": {"dtype": "uint8", "shape": [*hw, 3], "names": ["height", "width", "channel"],
                        "encoding": "raw rgb8 bytes, row-major"},
                "depth": {"dtype": "float32", "shape": hw, "names": ["height", "width"], "unit": "m",
                          "missing": 0, "encoding": "raw little-endian float32 bytes, row-major"},
                "height": {"dtype": "int32", "shape": [1]}, "width": {"dtype": "int32", "shape": [1]},
                "K": {"dtype": "float64", "shape": [4], "names": ["fx", "fy", "cx", "cy"]},
                "pose": {"dtype": "float64", "shape": [4, 4], "frame": "ground-truth body pose (/ground_truth/pose)",
                         "nullable": True},
                "scene": {"dtype": "string", "shape": [1]}, "session": {"dtype": "string", "shape": [1]},
                "t_ns": {"dtype": "int64", "shape": [1], "unit": "ns (session clock)"},
                "frame": {"dtype": "int32", "shape": [1], "names": ["index of the pair in its log before stride"]},
            },
            "splits": splits, "split_by": "scene", "stats": all_stats.to_json(), "sessions": sessions,
            "versions": package_versions(),   # the code that wrote the dataset
        }
        (tmp / "info.json").write_text(json.dumps(info, indent=1, sort_keys=True) + "\n")
        size = sum(f.stat().st_size for f in tmp.rglob("*") if f.is_file())
    return DatasetSummary(Path(out), total, len(sources), splits, size)


def read_info(root: str | os.PathLike[str]) -> dict[str, Any]:
    """A dataset's info.json.

    Raises:
        DepthError: not a dataset folder, or another format.
    """
    p = Path(root) / "info.json"
    if not p.is_file():
        raise DepthError(f"{root}: not a depth dataset (no info.json); make one with `vslam-replay dataset`")
    try:
        info = json.loads(p.read_text())
    except ValueError as err:
        raise DepthError(f"{p}: not valid JSON: {err}") from err
    if info.get("format") != FORMAT or info.get("version") != FORMAT_VERSION:
        raise DepthError(f"{p}: format {info.get('format')!r} v{info.get('version')} is not "
                         f"{FORMAT!r} v{FORMAT_VERSION}")
    return info


def fingerprint(root: str | os.PathLike[str]) -> str:
    """SHA-256 of a dataset's info.json: which pairs, splits and sources it holds."""
    return hashlib.sha256((Path(root) / "info.json").read_bytes()).hexdigest()
