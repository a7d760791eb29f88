"""The import pipeline shared by every source: pair, interpolate, resize, write a log.

A source yields time-ordered events (a colour or depth image not yet decoded, a true pose,
static transforms).  Colour and depth are paired by the TUM rule within ``max_dt``
(:mod:`replay.importing.associate`), the true pose is interpolated at each frame's time,
and each frame goes to the log at its colour image's stamp, shifted so the log starts at
0.  Nothing but a few frames is held in memory, so a recording of any length imports in
the same memory.
"""

from __future__ import annotations

import json
import math
from collections import deque
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Iterator, Sequence

import numpy as np

from replay.camera import PinholeCamera
from replay.errors import VslamError
from replay.geometry import matrix_from_quaternion, quaternion_from_matrix
from replay.importing.associate import Associator
from replay.importing.images import resize_color, resize_depth
from replay.log.topics import CAMERA_INFO_TOPIC, DEPTH_TOPIC, GT_POSE_TOPIC, RGB_TOPIC, TF_STATIC_TOPIC

RGB, DEPTH, INFO = RGB_TOPIC, DEPTH_TOPIC, CAMERA_INFO_TOPIC
GT_POSE = GT_POSE_TOPIC
FLOOR_FRAMES = 40          # frames SLAM waits for: the camera height is estimated from them
GT_WAIT_NS = 2_000_000_000  # a frame waits this long (sensor time) for a true pose after it


class ImportError_(VslamError):
    """A recording cannot be imported (a missing topic or file, an unknown encoding, ...)."""


@dataclass
class Event:
    """One item of a source, in time order.

    kind: ``rgb`` / ``depth`` (payload: a callable returning the decoded image), ``gt``
    (payload: a 4×4 pose), ``static`` (payload: a list of ``Transform``).
    """

    kind: str
    stamp_ns: int
    payload: Any


@dataclass
class Source:
    """What a source reader gives the pipeline."""

    format: str                      # ros1-bag, ros2-bag, tum
    path: Path
    camera: PinholeCamera
    events: Callable[[], Iterator[Event]]
    topics: dict[str, str] = field(default_factory=dict)   # role → topic or file
    picked: list[str] = field(default_factory=list)       # what was found without an option, and why
    gt_frame: str = "world"
    gt_desc: str | None = None       # what the true pose is (topic and body), None: no ground truth
    notes: list[str] = field(default_factory=list)        # said to the user (distortion, ...)
    close: Callable[[], None] = lambda: None
    camera_frame: str = "camera_color_optical_frame"
    # the true pose is the base's in a planar world: its first value is the start pose SLAM's
    # map frame begins at (world → map on /tf_static, how trajectories are aligned)
    start_from_gt: bool = False


@dataclass
class ImportResult:
    output: str
    source: str
    format: str
    frames: int = 0
    rgb_images: int = 0
    depth_images: int = 0
    unpaired_rgb: int = 0
    unpaired_depth: int = 0
    gt_poses: int = 0
    frames_without_gt: int = 0
    max_pair_dt_ms: float = 0.0
    start_stamp_ns: int | None = None
    duration_s: float = 0.0
    width: int = 0
    height: int = 0
    picked: list[str] = field(default_factory=list)
    notes: list[str] = field(default_factory=list)
    slam: dict[str, Any] | None = None

    def to_json(self) -> dict[str, Any]:
        return {k: v for k, v in self.__dict__.items()}


def _slerp_pose(A: np.ndarray, B: np.ndarray, f: float) -> np.ndarray:
    qa = np.array(quaternion_from_matrix(A[:3, :3]))
    qb = np.array(quaternion_from_matrix(B[:3, :3]))
    dot = float(qa @ qb)
    if dot < 0:
        qb, dot = -qb, -dot
    if dot > 0.9995:
        q = qa + f * (qb - qa)
    else:
        th = math.acos(dot)
        q = (math.sin((1 - f) * th) * qa + math.sin(f * th) * qb) / math.sin(th)
    M = np.eye(4)
    M[:3, :3] = matrix_from_quaternion(*map(float, q))
    M[:3, 3] = (1 - f) * A[:3, 3] + f * B[:3, 3]
    return M


class _GroundTruth:
    """True poses as they stream in; the pose at a frame's time by interpolation."""

    def __init__(self, max_gap_ns: int) -> None:
        self.samples: deque[tuple[int, np.ndarray]] = deque()
        self.last_ns: int | None = None
        self.max_gap_ns = max_gap_ns
        self.count = 0

    def add(self, t: int, M: np.ndarray) -> None:
        if self.last_ns is not None and t <= self.last_ns:
            if t == self.last_ns:
                return
            # out of order: keep the stream sorted (rare; a few samples at most)
            items = sorted([*self.samples, (t, M)], key=lambda s: s[0])
            self.samples = deque(items)
        else:
            self.samples.append((t, M))
        self.last_ns = max(t, self.last_ns or t)
        self.count += 1

    def at(self, t: int) -> np.ndarray | None:
        s = self.samples
        while len(s) >= 2 and s[1][0] <= t:   # drop what no later frame needs
            s.popleft()
        if not s:
            return None
        t0, A = s[0]
        if t0 == t:
            return A
        if t0 > t or len(s) < 2:
            return None
        t1, B = s[1]
        if t1 - t0 > self.max_gap_ns:
            return None
        return _slerp_pose(A, B, (t - t0) / (t1 - t0))


def import_source(src: Source, out: str | Path, *, max_dt_s: float = 0.02, resize: tuple[int, int] | None = None,
                  max_gt_gap_s: float = 0.5, slam: bool = False, slam_overrides: Sequence[str] = (),
                  mount_height: float | None = None, compression: str = "zstd", progress: bool = False) -> ImportResult:
    """Import ``src`` into the log ``out`` (its final name; the caller makes the write atomic).

    Args:
        src: an opened source (the caller closes it).
        out: the log to write.
        max_dt_s: colour and depth closer than this pair (TUM associate.py's rule).
        resize: (width, height) for every image; intrinsics scale with it.
        max_gt_gap_s: a true pose is interpolated between samples at most this far apart.
        slam: run SLAM on the frames and log its ``/slam/*`` topics, as the recorder does
            (then ``vslam-replay slam --check`` verifies the log).
        slam_overrides: SLAM parameters (RTAB-Map names) for ``slam``.
        mount_height: the camera's height above the floor (``--set camera.mount_height``);
            None: from the source's static transform base_link → camera, else estimated
            from depth.

    Raises:
        ImportError_: no frame pairs, mismatched sizes, bad images.
    """
    from replay.log import LogWriter
    from replay.log.messages import Pose
    from replay.log.metadata import package_versions

    res = ImportResult(output=str(out), source=str(src.path), format=src.format,
                       picked=list(src.picked), notes=list(src.notes))
    cam_in = src.camera
    if resize is not None:
        cam = cam_in.scaled(*resize)
    else:
        cam = cam_in
    res.width, res.height = cam.width, cam.height
    assoc = Associator(int(round(max_dt_s * 1e9)))
    gt = _GroundTruth(int(round(max_gt_gap_s * 1e9))) if src.gt_desc else None
    waiting: deque[tuple[int, Any, int, Any]] = deque()
    state: dict[str, Any] = {"t0": None, "sensor_ns": None, "slam": None, "buffer": [],
                             "dt_max": 0, "static_mount": None, "last_t": 0}
    statics: list = []
    writer = LogWriter(out, compression=compression)
    bar = None
    if progress:
        from tqdm import tqdm
        bar = tqdm(unit="frame", desc=src.path.name, disable=None, leave=False)

    def write_frame(t: int, rgb: np.ndarray, depth: np.ndarray, pose: np.ndarray | None) -> None:
        writer.write(RGB, rgb, t)
        writer.write(DEPTH, depth, t)
        writer.write(INFO, cam, t)
        if pose is not None:
            writer.write(GT_POSE, Pose(matrix=pose, frame_id=src.gt_frame), t, frame_id=src.gt_frame)
        if state["slam"] is not None:
            from replay.slam.messages import slam_messages
            for topic, value in slam_messages(state["slam"].step(rgb, depth, t)):
                writer.write(topic, value, t)
        if bar is not None:
            bar.update(1)

    def start_slam() -> None:
        """SLAM from the first frames' floor (or the given height), then the frames held for it."""
        from replay.slam import Slam
        from replay.slam.floor import estimate_floor
        from replay.slam.config import SlamConfig
        from replay.slam.replay import resolve_slam_config
        from replay.config import dict_to_toml, to_dict
        cfg = resolve_slam_config(SlamConfig(), list(slam_overrides))
        if mount_height is not None:
            h, how = mount_height, "--set camera.mount_height"
        elif state["static_mount"] is not None:
            h, how = state["static_mount"], f"the static transform base_link -> {src.camera_frame}"
        else:
            est = estimate_floor([d for _, _, d, _ in state["buffer"]], cam)
            if est is None:
                raise ImportError_(f"{src.path}: no floor plane in the first {len(state['buffer'])} depth images: "
                                   f"give the camera height with --set camera.mount_height=H")
            h = round(est.height_m, 3)
            how = est.describe(len(state["buffer"]))
            if est.tilt_deg > 5:
                res.notes.append(f"the floor is {est.tilt_deg:.1f}° from level in the camera's view; SLAM "
                                 f"assumes a level camera")
        state["slam"] = Slam(cfg, cam, mount_height=h)
        res.slam = {"mount_height_m": h, "mount_height_from": how, "overrides": list(slam_overrides)}
        writer.add_metadata("config", {"toml": dict_to_toml({"camera": {"mount_height": h},
                                                              "slam": to_dict(cfg)})})
        for item in state["buffer"]:
            write_frame(*item)
        state["buffer"] = []

    def emit(t_rgb: int, rgb_fn, t_depth: int, depth_fn) -> None:
        rgb, depth = rgb_fn(), depth_fn()
        if state["t0"] is None:   # the first frame
            _check_sizes(src, cam_in, rgb, depth, resize)
            state["t0"] = t_rgb
            state["sizes"] = (rgb.shape[:2], depth.shape[:2])
            res.start_stamp_ns = t_rgb
            writer.add_metadata("versions", package_versions())
            tfs = [tf for group in statics for tf in group]
            if src.start_from_gt and gt is not None and not any(tf.child == "map" for tf in tfs):
                start = gt.at(t_rgb)
                if start is not None:
                    from replay.log.messages import Transform
                    tfs.append(Transform(src.gt_frame, "map", start))
            for tf in tfs:
                if tf.parent == "base_link" and tf.child == src.camera_frame:
                    state["static_mount"] = float(tf.matrix[2, 3])
            if tfs:
                writer.write(TF_STATIC_TOPIC, tfs, 0)
            statics.clear()
        elif (rgb.shape[:2], depth.shape[:2]) != state["sizes"]:
            raise ImportError_(f"{src.path}: the image size changes at {(t_rgb - state['t0']) / 1e9:.3f} s "
                               f"(to {rgb.shape[1]}x{rgb.shape[0]} colour, {depth.shape[1]}x{depth.shape[0]} "
                               f"depth)")
        if resize is not None:
            rgb, depth = resize_color(rgb, resize), resize_depth(depth, resize)
        t = t_rgb - state["t0"]
        state["last_t"] = t
        pose = None
        if gt is not None:
            pose = gt.at(t_rgb)
            if pose is None:
                res.frames_without_gt += 1
            else:
                res.gt_poses += 1
        state["dt_max"] = max(state["dt_max"], abs(t_rgb - t_depth))
        res.frames += 1
        if slam and state["slam"] is None:
            state["buffer"].append((t, rgb, depth, pose))
            if len(state["buffer"]) >= FLOOR_FRAMES:
                start_slam()
            return
        write_frame(t, rgb, depth, pose)

    def release(final: bool) -> None:
        while waiting:
            t_rgb = waiting[0][0]
            if not final and gt is not None and (gt.last_ns is None or gt.last_ns < t_rgb) \
                    and (state["sensor_ns"] is None or state["sensor_ns"] < t_rgb + GT_WAIT_NS):
                return
            emit(*waiting.popleft())

    ok = False
    try:
        for ev in src.events():
            if ev.kind == "gt":
                assert gt is not None, "ground truth from a source without gt_desc"
                gt.add(ev.stamp_ns, ev.payload)
                release(False)
            elif ev.kind == "static":
                if state["t0"] is None:
                    statics.append(ev.payload)
                else:  # late static transforms: logged at the time they come
                    writer.write(TF_STATIC_TOPIC, ev.payload, max(0, ev.stamp_ns - state["t0"]))
            else:
                if ev.kind == "rgb":
                    res.rgb_images += 1
                else:
                    res.depth_images += 1
                state["sensor_ns"] = max(ev.stamp_ns, state["sensor_ns"] or ev.stamp_ns)
                waiting.extend(assoc.push(ev.kind, ev.stamp_ns, ev.payload))
                release(False)
        waiting.extend(assoc.finish())
        release(True)
        if slam and state["slam"] is None and state["buffer"]:
            start_slam()
        res.unpaired_rgb, res.unpaired_depth = assoc.unpaired_rgb, assoc.unpaired_depth
        if res.frames == 0:
            raise ImportError_(f"{src.path}: no colour image has a depth image within {max_dt_s * 1000:g} ms "
                               f"({res.rgb_images} colour, {res.depth_images} depth images); raise --max-dt")
        res.max_pair_dt_ms = state["dt_max"] / 1e6
        res.duration_s = state["last_t"] / 1e9
        writer.add_metadata("source", {
            "format": src.format, "name": src.path.name, "topics": json.dumps(src.topics, sort_keys=True),
            "start_stamp_ns": str(res.start_stamp_ns), "max_dt_s": repr(float(max_dt_s)),
            "resize": "" if resize is None else f"{resize[0]}x{resize[1]}",
            "frames": str(res.frames), "unpaired_rgb": str(res.unpaired_rgb),
            "unpaired_depth": str(res.unpaired_depth), "ground_truth": src.gt_desc or "",
            "frames_without_ground_truth": str(res.frames_without_gt),
            "written_by": "vslam-replay import"})
        if res.slam is not None:
            writer.add_metadata("import_slam", {k: json.dumps(v) if not isinstance(v, str) else v
                                                for k, v in res.slam.items()})
        ok = True
    finally:
        if bar is not None:
            bar.close()
        if ok:
            writer.close()
        else:
            writer.abort()
    return res


def _check_sizes(src: Source, cam: PinholeCamera, rgb: np.ndarray, depth: np.ndarray,
                 resize: tuple[int, int] | None) -> None:
    ch, cw = rgb.shape[:2]
    dh, dw = depth.shape[:2]
    if (ch, cw) != (dh, dw) and resize is None:
        raise ImportError_(f"{src.path}: colour images are {cw}x{ch} and depth images {dw}x{dh}: give --resize "
                           f"WxH to bring both to one size (depth must be registered to the colour camera)")
    if (cam.width, cam.height) != (cw, ch):
        raise ImportError_(f"{src.path}: the camera info is for {cam.width}x{cam.height} images, the colour "
                           f"images are {cw}x{ch}")
