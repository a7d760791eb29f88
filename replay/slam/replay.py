"""Open-loop SLAM re-runs from a log: other parameters, another depth source, or a fidelity check.

The recorded sensor stream is fed to :class:`~replay.slam.slam.Slam` frame by frame,
streaming (one chunk of the source in memory at a time), and the new ``/slam/*``
topics go to a derived log together with the ground truth evaluation needs.  With
the recorded parameters and depth the outputs must equal the recorded ones bit for
bit; :func:`replay_slam` with ``check=True`` verifies that and names the first
divergence.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any, Callable, Sequence

import numpy as np

from replay.camera import PinholeCamera
from replay.config import ConfigError, apply_overrides, dict_to_toml, from_dict, to_dict
from replay.errors import VslamError
from replay.log import LogReader, LogWriter
from replay.log import types as T
from replay.log.files import sha256_file
from replay.log.fastcdr import value_from_cdr
from replay.recorded import LOCALISATIONS, CameraConfig, RecordedConfig
from replay.slam.config import SlamConfig
from replay.slam.messages import SLAM_TOPICS, slam_messages
from replay.log.topics import (CAMERA_INFO_TOPIC, CMD_VEL_TOPIC, DEPTH_TOPIC, GT_MAP_TOPIC, GT_POSE_TOPIC,
                               PREDICTED_DEPTH_TOPIC, RGB_TOPIC, TF_STATIC_TOPIC)

if TYPE_CHECKING:
    from replay.slam.oracle import OracleSlam
    from replay.slam.slam import Slam

RGB, DEPTH = RGB_TOPIC, DEPTH_TOPIC
GT_POSE = GT_POSE_TOPIC
PREDICTED = PREDICTED_DEPTH_TOPIC  # monocular sessions: the network depth SLAM consumed
COPIED = (TF_STATIC_TOPIC, GT_MAP_TOPIC, GT_POSE_TOPIC, CAMERA_INFO_TOPIC, CMD_VEL_TOPIC)
COPIED_METADATA = ("session", "scene", "seeds", "ground_truth", "source")


class ReplayError(VslamError):
    """A log cannot be replayed (no sensor stream, no configuration, a failed check)."""


@dataclass
class Divergence:
    """The first place a replay differs from the recording."""

    topic: str
    t_ns: int
    field: str
    recorded: Any
    replayed: Any

    def __str__(self) -> str:
        return (f"{self.topic} at {self.t_ns / 1e9:.3f} s: field {self.field}: recorded {self.recorded!r}, "
                f"replayed {self.replayed!r}")


@dataclass
class ReplayResult:
    """What a replay did."""

    source: str
    output: str | None
    frames: int
    losses: int
    keyframes: int
    loop_closures: int
    compared: int = 0
    divergence: Divergence | None = None
    mount_height: float | None = None
    mount_height_from: str = ""


def recorded_config(meta: dict[str, dict[str, str]], path: str) -> RecordedConfig:
    """The configuration a log was recorded with, typed (:class:`replay.recorded.RecordedConfig`).

    An imported recording without SLAM records none: its sections are the defaults, and
    :meth:`~replay.recorded.RecordedConfig.recorded` is false for every key.

    Raises:
        ReplayError: the log holds no configuration, or one this version cannot read.
    """
    try:
        cfg = RecordedConfig.from_metadata(meta)
    except ConfigError as err:
        raise ReplayError(f"{path}: recorded configuration: {err}") from err
    if cfg is None:
        if "source" in meta:
            return RecordedConfig()  # an imported recording without SLAM: SLAM's defaults
        raise ReplayError(f"{path}: no recorded configuration (metadata record 'config')")
    return cfg


def split_mount_height(items: list[str]) -> tuple[float | None, list[str]]:
    """``camera.mount_height=H`` out of ``--set`` items; the rest are SLAM parameters.

    Raises:
        ConfigError: a value that is not a height in the camera section's range.
    """
    h, rest = None, []
    for item in items:
        key, _, value = item.partition("=")
        if key.strip() == "camera.mount_height":
            try:
                v = float(value)
            except ValueError:
                raise ConfigError(f"camera.mount_height: expected a number, got {value.strip()!r}") from None
            # the camera section validates it: one range, one message
            h = from_dict(CameraConfig, {"mount_height": v}, prefix="camera.").mount_height
        else:
            rest.append(item)
    return h, rest


def resolve_slam_config(recorded: SlamConfig, overrides: list[str]) -> SlamConfig:
    """The recorded SLAM section with ``--set`` overrides (``Grid/CellSize=0.1`` or
    ``slam.Grid/CellSize=0.1``).

    Raises:
        ConfigError: an unknown SLAM parameter or a bad value, naming it.
    """
    cfg = recorded
    items = [o[len("slam."):] if o.startswith("slam.") else o for o in overrides]
    for o in items:
        key = o.split("=", 1)[0].strip()
        if "." in key:  # another section: a replay re-runs SLAM only
            raise ConfigError(f"slam parameter: {key!r} is not a SLAM parameter; a replay changes only "
                              f"slam.* keys (RTAB-Map names, e.g. Grid/CellSize=0.1)")
    try:
        return apply_overrides(cfg, items)
    except ConfigError as err:
        raise ConfigError(f"slam parameter: {err}") from err


def _first_difference(a: Any, b: Any, path: str = "") -> tuple[str, Any, Any] | None:
    """The first field where two decoded ROS messages differ."""
    if hasattr(a, "__dataclass_fields__"):
        for name in a.__dataclass_fields__:
            d = _first_difference(getattr(a, name), getattr(b, name), f"{path}.{name}" if path else name)
            if d:
                return d
        return None
    if isinstance(a, np.ndarray):
        if a.shape != b.shape:
            return (path + ".shape", a.shape, b.shape)
        diff = np.flatnonzero(a.view(np.uint8) != b.view(np.uint8)) if a.dtype == b.dtype else np.array([0])
        if diff.size:
            i = int(diff[0]) // max(a.itemsize, 1)
            return (f"{path}[{i}]", a.reshape(-1)[i].item(), b.reshape(-1)[i].item())
        return None
    if isinstance(a, (list, tuple)):
        if len(a) != len(b):
            return (path + ".length", len(a), len(b))
        for i, (x, y) in enumerate(zip(a, b)):
            d = _first_difference(x, y, f"{path}[{i}]")
            if d:
                return d
        return None
    if a != b and not (isinstance(a, float) and np.isnan(a) and np.isnan(b)):
        return (path, a, b)
    return None


def resolve_mount_height(static: list, recorded: RecordedConfig, log: LogReader | None = None,
                         camera: PinholeCamera | None = None, depth_topic: str = DEPTH,
                         given: float | None = None) -> tuple[float, str]:
    """The camera's height above the floor and where it came from: ``--set``, the log's
    ``/tf_static``, its recorded configuration, or (an imported recording that says
    nothing) the floor plane in its first depth images (read from ``log``; without a log,
    the camera section's default).

    Raises:
        ReplayError: an imported log that gives no height and shows no floor.
    """
    if given is not None:
        return given, "--set camera.mount_height"
    for tf in static:
        if tf.parent == "base_link":
            return float(tf.matrix[2, 3]), TF_STATIC_TOPIC
    if recorded.recorded("camera.mount_height"):
        return recorded.camera.mount_height, "the recorded configuration"
    if log is None or camera is None:
        return recorded.camera.mount_height, "the default"
    from replay.slam.floor import estimate_floor
    depths, seen = [], 0
    for m in log.messages([depth_topic]):   # every 5th of the first 200: views that differ
        if seen % 5 == 0:
            depths.append(m.value)
        seen += 1
        if seen >= 200:
            break
    est = estimate_floor(depths, camera)
    if est is None:
        raise ReplayError(f"{log.path}: the log does not say how high the camera is, and no floor plane is in "
                          f"its first {seen} depth images: give --set camera.mount_height=H")
    return round(est.height_m, 3), est.describe(seen)


def replay_slam(source: str | Path, output: str | Path | None, *, overrides: Sequence[str] = (),
                depth_source: Callable[[np.ndarray], np.ndarray] | None = None, depth_label: str = "sensor",
                check: bool = False, progress: bool = False, sensor_depth: bool = False,
                localisation: str | None = None) -> ReplayResult:
    """Re-run SLAM on a log's recorded sensor stream.

    Args:
        source: the recorded log.
        output: the derived log to write (its final name; the caller makes it atomic), or None.
        overrides: SLAM parameter overrides.
        depth_source: RGB → depth callable replacing the recorded depth (monocular mode). On a
            log recorded with RGB-D, SLAM then takes the monocular defaults
            (``replay.slam.config.MONO_DEFAULTS``) under ``overrides``.
        sensor_depth: use the sensor depth even where the log recorded predicted depth.
        depth_label: how the depth source is named in the derived log's metadata.
        check: compare every ``/slam/*`` message with the recorded one and stop at the first
            divergence.
        progress: a tqdm bar over frames.
        localisation: ``slam`` or ``oracle`` (map from the logged true pose); None: as recorded.

    Raises:
        LogError: the source cannot be read. ReplayError: it has no sensor stream or config.
        ConfigError: a bad override.
    """
    from replay.slam import Slam

    source = str(source)
    with LogReader(source) as log:
        meta = log.metadata()
        if check and "replay" in meta:
            raise ReplayError(f"{source} is a derived log (a SLAM re-run of {meta['replay'].get('source', '?')}): "
                              "it has nothing recorded to check against; check the source log")
        missing = [t for t in (RGB, DEPTH, CAMERA_INFO_TOPIC) if t not in log.topics]
        if missing:
            from replay.log import MissingTopicsError
            raise MissingTopicsError(f"{source}: missing required topic(s) {', '.join(missing)}; "
                                     f"has {', '.join(sorted(log.topics)) or 'none'}")
        recorded = recorded_config(meta, source)
        tree = recorded.tree
        mono_defaults: list[str] = []
        if depth_source is not None and recorded.recorder.mode != "mono":
            # network depth on an RGB-D log: SLAM as a monocular session runs it, under --set
            from replay.slam.config import mono_overrides
            mono_defaults = mono_overrides()
        given_height, slam_overrides = split_mount_height(list(overrides))
        slam_cfg = resolve_slam_config(recorded.slam, mono_defaults + slam_overrides)
        camera = log.camera()
        static = log.first(TF_STATIC_TOPIC) if TF_STATIC_TOPIC in log.topics else []
        height, height_from = resolve_mount_height(static, recorded, log, camera, given=given_height)
        recorded_loc = recorded.recorder.localisation
        loc = recorded_loc if localisation is None else localisation
        if loc not in LOCALISATIONS:
            raise ConfigError(f"unknown localisation {loc!r}: valid: {', '.join(LOCALISATIONS)}")
        if check and loc != recorded_loc:
            raise ReplayError(f"{source} was recorded with {recorded_loc} localisation: --check replays it "
                              f"as recorded")
        slam: Slam | OracleSlam
        if loc == "oracle":
            from replay.slam.oracle import OracleSlam
            if GT_POSE_TOPIC not in log.topics:
                raise ReplayError(f"{source}: oracle localisation needs the true pose, and the log has no "
                                  f"/ground_truth/pose")
            T_world_map = next((tf.matrix for tf in static if tf.parent == "world" and tf.child == "map"), None)
            if T_world_map is None:
                raise ReplayError(f"{source}: oracle localisation needs the world -> map transform in "
                                  f"/tf_static, and the log has none")
            if depth_source is not None:
                raise ReplayError("oracle localisation with a depth network is not supported by replay; "
                                  "record the session in mono mode instead")
            slam = OracleSlam(slam_cfg, camera, height, T_world_map)
        else:
            slam = Slam(slam_cfg, camera, mount_height=height, depth_source=depth_source)
        n_frames = log.topics[RGB].count
        writer = None
        if output is not None:
            # inline: SLAM holds the GIL nearly all the time, a writer thread only takes turns with it
            writer = LogWriter(output, chunk_seconds=recorded.recorder.chunk_seconds,
                               background=False)
            for name in COPIED_METADATA:
                if name in meta:
                    writer.add_metadata(name, meta[name])
            if "result" in meta:  # how the recorded session ended (its coverage is not this log's)
                writer.add_metadata("source_result", meta["result"])
            # the code that made this log, and the code that recorded its source
            from replay.log.metadata import package_versions
            writer.add_metadata("versions", package_versions())
            if "versions" in meta:
                writer.add_metadata("source_versions", meta["versions"])
            new_tree = dict(tree)
            new_tree["slam"] = to_dict(slam_cfg)
            new_tree["recorder"] = dict(tree.get("recorder", {}), localisation=loc)
            if height_from != TF_STATIC_TOPIC:
                new_tree["camera"] = dict(tree.get("camera", {}), mount_height=height)
            writer.add_metadata("config", {"toml": dict_to_toml(new_tree)})
            writer.add_metadata("replay", {
                "source": Path(source).name, "source_sha256": sha256_file(source),
                "overrides": json.dumps(list(overrides)), "depth": depth_label, "localisation": loc,
                "slam_parameters": dict_to_toml({"slam": to_dict(slam_cfg)}),
                "mount_height": repr(height), "mount_height_from": height_from})
        result = ReplayResult(source=source, output=str(output) if output is not None else None,
                              frames=0, losses=0, keyframes=0, loop_closures=0, mount_height=height,
                              mount_height_from=height_from)
        # a monocular log replays on the predicted depth it recorded, unless another source is asked for
        use_predicted = depth_source is None and depth_label == "sensor" and PREDICTED in log.topics \
            and not sensor_depth
        depth_topic = PREDICTED if use_predicted else DEPTH
        if use_predicted and writer is not None:
            writer.add_metadata("replay_depth", {"topic": PREDICTED})
        topics = [RGB, depth_topic] + [t for t in COPIED if t in log.topics]
        if check:
            topics += [t for t in SLAM_TOPICS if t in log.topics]
        store = T.typestore()
        bar = None
        if progress:
            from tqdm import tqdm
            bar = tqdm(total=n_frames, unit="frame", desc=Path(source).name, disable=None, leave=False)
        try:
            for msg in _grouped(log.messages(topics, decode="raw")):
                if not _process(msg, slam, writer, store, depth_topic, check, result, loc == "oracle"):
                    break
                if bar is not None:
                    bar.update(1)
        finally:
            if bar is not None:
                bar.close()
            if writer is not None:
                writer.close()
        return result


def _grouped(messages):
    """Messages grouped by log time: the frame's images, copies and recorded outputs."""
    group, t = [], None
    for m in messages:
        if t is not None and m.log_time_ns != t:
            yield group
            group = []
        t = m.log_time_ns
        group.append(m)
    if group:
        yield group


def _process(group, slam, writer, store, depth_topic: str, check: bool, result: ReplayResult,
             oracle: bool = False) -> bool:
    t_ns = group[0].log_time_ns
    by_topic: dict[str, Any] = {}
    recorded: dict[str, Any] = {}
    for m in group:
        if m.topic in SLAM_TOPICS:
            recorded[m.topic] = m
        elif m.topic in (RGB, depth_topic) or (oracle and m.topic == GT_POSE):
            by_topic[m.topic] = value_from_cdr(m.value, m.msgtype)
        elif writer is not None:
            if m.topic not in writer.message_counts:
                writer.register(m.topic, m.msgtype)
            writer.write_raw(m.topic, m.value, t_ns)
    if RGB not in by_topic:
        return True
    rgb = by_topic[RGB]
    depth = by_topic.get(depth_topic)
    if oracle:
        if GT_POSE not in by_topic:
            raise ReplayError(f"oracle localisation: no /ground_truth/pose at {t_ns / 1e9:.3f} s")
        out = slam.step(rgb, depth, t_ns, by_topic[GT_POSE].matrix)
    else:
        out = slam.step(rgb, depth, t_ns)
    result.frames += 1
    result.losses, result.keyframes, result.loop_closures = out.n_losses, out.n_keyframes, out.n_loop_closures
    msgs = slam_messages(out)
    for topic, value in msgs:
        if writer is not None:
            writer.write(topic, value, t_ns)
        if check and topic in SLAM_TOPICS:
            mine = _encode(store, topic, value, t_ns)
            rec = recorded.get(topic)
            if rec is None:
                result.divergence = Divergence(topic, t_ns, "(message)", "absent", "published")
                return False
            result.compared += 1
            if bytes(rec.value) != mine:
                a = store.deserialize_cdr(rec.value, rec.msgtype)
                b = store.deserialize_cdr(mine, rec.msgtype)
                d = _first_difference(a, b) or ("(bytes)", len(rec.value), len(mine))
                result.divergence = Divergence(topic, t_ns, *d)
                return False
    if check:
        published = {topic for topic, _ in msgs}
        for topic in recorded:
            if topic not in published:
                result.divergence = Divergence(topic, t_ns, "(message)", "published", "absent")
                return False
    return True


def _encode(store, topic: str, value: Any, t_ns: int) -> bytes:
    from replay.log.messages import to_ros
    spec = T.TOPICS[topic]
    return bytes(store.serialize_cdr(to_ros(value, spec.msgtype, t_ns, spec.frame_id), spec.msgtype))
