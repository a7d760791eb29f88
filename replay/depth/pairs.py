"""Image–depth pairs read from a session log: which logs, which scene and session, which frames."""

from __future__ import annotations

import json
import os
import warnings
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Iterator, Sequence

import numpy as np

from replay.depth.errors import DepthError
from replay.log.topics import CAMERA_INFO_TOPIC, DEPTH_TOPIC, GT_POSE_TOPIC, RGB_TOPIC

COLOR, DEPTH, INFO, GT_POSE = (RGB_TOPIC, DEPTH_TOPIC,
                               CAMERA_INFO_TOPIC, GT_POSE_TOPIC)


@dataclass
class Pair:
    """One camera frame of a log with its depth."""

    rgb: np.ndarray            # (H, W, 3) uint8
    depth: np.ndarray          # (H, W) float32 metres, 0 = missing
    K: tuple[float, float, float, float]
    pose: np.ndarray | None    # (4, 4) ground-truth camera pose
    scene: str
    session: str
    t_ns: int
    frame: int


@dataclass
class LogSource:
    """A log to read pairs from, with what its metadata says."""

    path: Path
    scene: str
    session: str
    mode: str = ""
    revision: str | None = None   # the code that recorded it (versions' vslam-explore.revision)


def find_logs(inputs: Sequence[str | os.PathLike[str]]) -> list[Path]:
    """The MCAP files named, or found (recursively, sorted) in the folders named.

    Raises:
        DepthError: an input does not exist, or no log was found.
    """
    from replay.log.errors import LogError
    from replay.log.files import find_logs as find
    try:
        return find(inputs)
    except LogError as err:
        raise DepthError(*err.args) from err


def describe_log(path: Path) -> LogSource:
    """Scene and session ids of a log, from its ``session`` / ``scene`` metadata.

    Raises:
        DepthError: the log has no depth or no color images (or is not a log).
    """
    from replay.log import LogReader, MissingTopicsError
    from replay.log.errors import LogError

    try:
        # the one open of each log that warns (an unfinished log, read by linear scan), as
        # info, slam, eval and export do; read_pairs opens it again without a second warning
        with LogReader(path, required_topics=[COLOR, DEPTH, INFO]) as log:
            meta = log.metadata()
    except MissingTopicsError as err:
        raise DepthError(f"{path}: cannot make image–depth pairs: {err}") from err
    except LogError as err:
        raise DepthError(str(err)) from err
    from replay.log.schema import SessionRecord
    sess = SessionRecord.read(meta)
    scene = sess.scene if sess else None
    if not scene and "spec" in meta.get("scene", {}):
        try:
            scene = json.loads(meta["scene"]["spec"]).get("id")
        except (ValueError, AttributeError):
            scene = None
    if not scene and meta.get("source", {}).get("name"):   # an imported recording: its source names it
        scene = meta["source"]["name"]
    if not scene:
        warnings.warn(f"{path}: no scene id in its metadata; using the file name as the scene", stacklevel=2)
        scene = path.stem
    parts = [] if sess is None else [v for v in (sess.variant, sess.mode, sess.seed) if v not in (None, "")]
    session = "/".join([str(scene), *map(str, parts)]) if parts else path.stem
    from replay.log.metadata import REVISION
    return LogSource(path, str(scene), session, sess.mode if sess else "", meta.get("versions", {}).get(REVISION))


def read_pairs(src: LogSource, stride: int = 1) -> Iterator[Pair]:
    """The log's frames that have both an RGB and a depth image, every ``stride``-th one.

    A frame's images and pose share one log time; 16UC1 depth (mm) becomes metres.
    """
    from replay.log import LogReader
    from replay.log.errors import LogError

    try:
        with LogReader(src.path, warn=False) as log:
            cam = log.camera()
            K = (float(cam.fx), float(cam.fy), float(cam.cx), float(cam.cy))
            cur: dict[str, Any] = {}
            t_cur: int | None = None
            n = 0
            for m in log.messages([COLOR, DEPTH, GT_POSE]):
                if m.log_time_ns != t_cur:
                    if COLOR in cur and DEPTH in cur:
                        if n % stride == 0:
                            yield _pair(cur, K, src, t_cur, n)
                        n += 1
                    cur, t_cur = {}, m.log_time_ns
                cur[m.topic] = m.value
            if COLOR in cur and DEPTH in cur and n % stride == 0:
                yield _pair(cur, K, src, t_cur, n)
    except LogError as err:
        raise DepthError(str(err)) from err


def _pair(cur: dict[str, Any], K: tuple, src: LogSource, t_ns: int | None, frame: int) -> Pair:
    rgb = np.asarray(cur[COLOR])
    depth = np.asarray(cur[DEPTH])
    if depth.dtype == np.uint16:
        depth = depth.astype(np.float32) / 1000.0
    depth = np.where(np.isfinite(depth), depth, 0.0).astype(np.float32)
    if rgb.ndim != 3 or rgb.shape[2] != 3 or rgb.dtype != np.uint8:
        raise DepthError(f"{src.path}: color image at {t_ns} ns is {rgb.dtype} {rgb.shape}, expected rgb8")
    if depth.shape != rgb.shape[:2]:
        raise DepthError(f"{src.path}: depth {depth.shape} and color {rgb.shape[:2]} sizes differ at {t_ns} ns")
    pose = cur.get(GT_POSE)
    return Pair(rgb, depth, K, None if pose is None else np.asarray(pose.matrix, np.float64),
                src.scene, src.session, int(t_ns or 0), frame)
