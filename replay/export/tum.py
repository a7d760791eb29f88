"""Write a log as a TUM RGB-D dataset folder, for tools that read that layout (ORB-SLAM3, evo).

The folder::

    rgb/<t>.png          the colour images, lossless (8-bit, RGB order in the file, bit for bit)
    depth/<t>.png        16-bit depth, metres × 5000 (TUM's scale), 0 = no depth
    rgb.txt, depth.txt   ``timestamp filename`` per image (TUM headers)
    associations.txt     ``t_rgb rgb/<t>.png t_depth depth/<t>.png``: the frames logged with both
    groundtruth.txt      TUM trajectory (``timestamp tx ty tz qx qy qz qw``) from /ground_truth/pose
    slam.txt             the same from /slam/odom, moved into the ground truth's world frame
    camera.yaml          intrinsics as ORB-SLAM3 RGB-D settings, plus ``vslam.*`` keys

``<t>`` and every timestamp is the log time in seconds with nine decimals, formatted from the
integer nanoseconds (exact).  Poses are of the colour camera's optical frame, as TUM gives
them: ``pose · T_base_camera`` with ``T_base_camera`` the ``base_link → camera`` transform of
``/tf_static``.  ``slam.txt`` is ``T_world_map · odom · T_base_camera`` with the logged
``world → map`` (the start pose), so ``evo_ape tum groundtruth.txt slam.txt`` measures what
:func:`replay.metrics.trajectory.trajectory_error` does (planar robot, camera above the base).
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

import numpy as np

from replay.geometry import quaternion_from_matrix
from replay.log.errors import LogError, MissingTopicsError
from replay.log.output import atomic_output, check_output
from replay.log.reader import LogReader
from replay.log.topics import CAMERA_INFO_TOPIC, DEPTH_TOPIC, GT_POSE_TOPIC, RGB_TOPIC, SLAM_ODOM_TOPIC, TF_STATIC_TOPIC

KIND = "tum-folder"
# the output kind of this command (the rules of replay.log.output, one more folder kind)

COLOR, DEPTH, INFO = RGB_TOPIC, DEPTH_TOPIC, CAMERA_INFO_TOPIC
GT_POSE, ODOM, TF_STATIC = GT_POSE_TOPIC, SLAM_ODOM_TOPIC, TF_STATIC_TOPIC
BASE_FRAME, CAMERA_FRAME = "base_link", "camera_color_optical_frame"

DEPTH_FACTOR = 5000                     # TUM: a depth PNG value of 5000 is one metre
MAX_DEPTH_M = 65535 / DEPTH_FACTOR      # 13.107 m; deeper is clipped to 65535

# ORB-SLAM3's Examples/RGB-D/TUM1.yaml: ORB extractor and viewer settings, the Kinect-like
# virtual baseline and the close/far threshold (in baselines: 40 × 0.07732 m = 3.09 m)
ORB_EXTRACTOR = (("nFeatures", 1000), ("scaleFactor", 1.2), ("nLevels", 8), ("iniThFAST", 20), ("minThFAST", 7))
STEREO_B, STEREO_TH_DEPTH = 0.07732, 40.0
VIEWER = (("KeyFrameSize", 0.05), ("KeyFrameLineWidth", 1.0), ("GraphLineWidth", 0.9), ("PointSize", 2.0),
          ("CameraSize", 0.08), ("CameraLineWidth", 3.0), ("ViewpointX", 0.0), ("ViewpointY", -0.7),
          ("ViewpointZ", -1.8), ("ViewpointF", 500.0))


def stamp(t_ns: int) -> str:
    """Log time (ns) as TUM seconds with nine decimals, exact."""
    t_ns = int(t_ns)
    return f"{t_ns // 1_000_000_000}.{t_ns % 1_000_000_000:09d}"


def depth_to_png_values(depth: np.ndarray) -> tuple[np.ndarray, int]:
    """TUM depth (uint16, metres × 5000, 0 = none) of a logged depth image, and how many
    pixels were beyond :data:`MAX_DEPTH_M` (clipped to 65535).

    32FC1 is metres (0, NaN, ±inf, negative: no depth); 16UC1 is millimetres (× 5, exact).
    """
    d = np.asarray(depth)
    if d.ndim != 2:
        raise ValueError(f"depth image of shape {d.shape}, expected (H, W)")
    if d.dtype == np.uint16:
        v = d.astype(np.uint32) * (DEPTH_FACTOR // 1000)
    elif d.dtype == np.float32 or d.dtype == np.float64:
        m = d.astype(np.float64)
        ok = np.isfinite(m) & (m > 0)
        v = np.where(ok, np.rint(np.where(ok, m, 0.0) * DEPTH_FACTOR), 0.0)
    else:
        raise ValueError(f"depth image of dtype {d.dtype}, expected float32 (m) or uint16 (mm)")
    over = v > 65535
    clipped = int(np.count_nonzero(over))
    return np.where(over, 65535, v).astype(np.uint16), clipped


def _f9(x: float) -> str:
    s = f"{x:.9f}"
    return "0.000000000" if s == "-0.000000000" else s


def _tum_line(t_ns: int, T: np.ndarray) -> str:
    qx, qy, qz, qw = quaternion_from_matrix(T[:3, :3])
    return " ".join([stamp(t_ns), *(_f9(v) for v in (T[0, 3], T[1, 3], T[2, 3], qx, qy, qz, qw))])


def _real(x: float) -> str:
    """A float as OpenCV's YAML reads it back as a real (always a '.' or an exponent with one)."""
    s = repr(float(x) + 0.0)
    if "." not in s and "e" in s:
        s = s.replace("e", ".0e")
    elif "." not in s and "inf" not in s and "nan" not in s:
        s += ".0"
    return s


def _png(img: np.ndarray) -> bytes:
    import cv2
    ok, buf = cv2.imencode(".png", img, [cv2.IMWRITE_PNG_COMPRESSION, 3])
    if not ok:
        raise LogError("cannot encode a PNG image")
    return buf.tobytes()


def _write_text(path: Path, lines: list[str]) -> None:
    path.write_text("".join(line + "\n" for line in lines), encoding="utf-8")


def _fps(times: list[int], meta: dict[str, dict[str, str]]) -> int:
    """Camera rate (Hz, an integer, as ORB-SLAM3 reads it) from the colour frame times."""
    if len(times) >= 2:
        dt = float(np.median(np.diff(np.asarray(sorted(times), dtype=np.int64))))
        if dt > 0:
            return max(1, round(1e9 / dt))
    from replay.log.schema import SessionRecord
    sess = SessionRecord.read(meta)
    if sess is not None and sess.control_rate_hz == sess.control_rate_hz:
        return max(1, round(sess.control_rate_hz))
    return 30


def _mount_height(T_bc: np.ndarray | None, meta: dict[str, dict[str, str]]) -> float:
    if T_bc is not None:
        return float(T_bc[2, 3])
    from replay.config import ConfigError
    from replay.recorded import RecordedConfig
    try:
        cfg = RecordedConfig.from_metadata(meta)
    except ConfigError:
        return 0.0
    return cfg.camera.mount_height if cfg is not None and cfg.recorded("camera.mount_height") else 0.0


def camera_yaml(cam: Any, fps: int, T_bc: np.ndarray, mount_height: float, pose_frame: str,
                source: str) -> str:
    """ORB-SLAM3 RGB-D settings (``File.version`` 1.0) as OpenCV FileStorage YAML."""
    out = ["%YAML:1.0", "---",
           f"# {source} exported by vslam-replay export --to tum",
           "# ORB-SLAM3 RGB-D settings (File.version 1.0); ORB and viewer values as its TUM1.yaml",
           'File.version: "1.0"',
           'Camera.type: "PinHole"',
           f"Camera1.fx: {_real(cam.fx)}",
           f"Camera1.fy: {_real(cam.fy)}",
           f"Camera1.cx: {_real(cam.cx)}",
           f"Camera1.cy: {_real(cam.cy)}",
           "Camera1.k1: 0.0", "Camera1.k2: 0.0", "Camera1.p1: 0.0", "Camera1.p2: 0.0",
           f"Camera.width: {int(cam.width)}",
           f"Camera.height: {int(cam.height)}",
           f"Camera.fps: {int(fps)}",
           "# colour order of the images (0: BGR, 1: RGB)",
           "Camera.RGB: 1",
           "# close/far threshold, in baselines (Stereo.b: a virtual baseline, m)",
           f"Stereo.ThDepth: {_real(STEREO_TH_DEPTH)}",
           f"Stereo.b: {_real(STEREO_B)}",
           "# depth PNG value per metre",
           f"RGBD.DepthMapFactor: {_real(DEPTH_FACTOR)}"]
    for k, v in ORB_EXTRACTOR:
        out.append(f"ORBextractor.{k}: {_real(v) if isinstance(v, float) else v}")
    for k, v in VIEWER:
        out.append(f"Viewer.{k}: {_real(v)}")
    out += ["# vslam-explore: the poses of groundtruth.txt / slam.txt are of vslam.pose_frame;",
            "# base pose = pose * inverse(vslam.T_base_camera) (4x4, row-major)",
            f'vslam.pose_frame: "{pose_frame}"',
            "vslam.T_base_camera: [ " + ", ".join(_real(v) for v in np.asarray(T_bc, float).reshape(-1)) + " ]",
            f"vslam.mount_height: {_real(mount_height)}",
            f"vslam.depth_max_m: {_real(MAX_DEPTH_M)}"]
    return "\n".join(out) + "\n"


def export_tum(log: str | os.PathLike[str], out: str | os.PathLike[str], *, force: bool = False) -> dict[str, Any]:
    """Export ``log`` as a TUM RGB-D folder at ``out``.

    Args:
        log: the MCAP log (an unfinished one is read by linear scan, with a warning).
        out: the folder to write.
        force: replace ``out`` if it is a TUM folder this project exported.

    Returns:
        What was written: ``frames`` (colour images), ``depth_frames``, ``associated``,
        ``trajectories`` (file → poses), ``pose_frame``, ``slam_frame``, ``depth_clipped_px``,
        ``fps``.

    Raises:
        LogError: unreadable log, one without colour, depth or camera info (MissingTopicsError),
            existing output without ``force``, or a write failure.
    """
    check_output(out, force, kind=KIND, inputs=[log])  # refused before the log is read
    name = Path(log).name
    with LogReader(log, required_topics=(COLOR, DEPTH, INFO)) as reader:
        topics = reader.topics
        cam = reader.camera()
        static = reader.first(TF_STATIC) if topics.get(TF_STATIC, (None, 0))[1] else []
        meta = reader.metadata()
        T_bc = next((np.asarray(tf.matrix, float) for tf in static
                     if tf.parent == BASE_FRAME and tf.child == CAMERA_FRAME), None)
        T_wm = next((np.asarray(tf.matrix, float) for tf in static if tf.parent == "world" and tf.child == "map"),
                    None)
        pose_frame = CAMERA_FRAME if T_bc is not None else BASE_FRAME
        slam_frame = "world" if T_wm is not None else "map"
        T_c = T_bc if T_bc is not None else np.eye(4)
        wanted = [t for t in (COLOR, DEPTH, GT_POSE, ODOM) if t in topics]
        with atomic_output(out, force, kind=KIND, inputs=[log], written_by="vslam-replay export") as tmp:
            (tmp / "rgb").mkdir(parents=True)
            (tmp / "depth").mkdir()
            rgb_t: list[int] = []
            depth_t: list[int] = []
            seen: dict[str, set[int]] = {COLOR: set(), DEPTH: set()}
            traj: dict[str, list[str]] = {GT_POSE: [], ODOM: []}
            gt_frame = "world"
            clipped = 0
            for m in reader.messages(wanted):
                t = m.log_time_ns
                if m.topic in seen:
                    if t in seen[m.topic]:  # one image per stamp: its file is named by the stamp
                        continue
                    seen[m.topic].add(t)
                if m.topic == COLOR:
                    img = np.asarray(m.value)
                    if img.ndim != 3 or img.shape[2] != 3 or img.dtype != np.uint8:
                        raise LogError(f"{log}: colour image at {t} ns is {img.dtype} {img.shape}, expected rgb8")
                    (tmp / "rgb" / f"{stamp(t)}.png").write_bytes(_png(np.ascontiguousarray(img[:, :, ::-1])))
                    rgb_t.append(t)
                elif m.topic == DEPTH:
                    try:
                        v, n = depth_to_png_values(m.value)
                    except ValueError as err:
                        raise LogError(f"{log}: depth image at {t} ns: {err}") from err
                    clipped += n
                    (tmp / "depth" / f"{stamp(t)}.png").write_bytes(_png(v))
                    depth_t.append(t)
                elif m.topic == GT_POSE:
                    gt_frame = m.value.frame_id or gt_frame
                    traj[GT_POSE].append(_tum_line(t, np.asarray(m.value.matrix, float) @ T_c))
                else:
                    E = np.asarray(m.value.matrix, float)
                    if T_wm is not None:
                        E = T_wm @ E
                    traj[ODOM].append(_tum_line(t, E @ T_c))
            if not rgb_t and not depth_t:
                raise MissingTopicsError(f"{log}: no image on {COLOR} or {DEPTH}")
            _write_text(tmp / "rgb.txt", ["# color images", f"# file: '{name}'", "# timestamp filename",
                                          *(f"{stamp(t)} rgb/{stamp(t)}.png" for t in rgb_t)])
            _write_text(tmp / "depth.txt", ["# depth maps", f"# file: '{name}'", "# timestamp filename",
                                            *(f"{stamp(t)} depth/{stamp(t)}.png" for t in depth_t)])
            both = sorted(seen[COLOR] & seen[DEPTH])
            # no header: ORB-SLAM3's rgbd_tum reads every line of this file as a pair
            _write_text(tmp / "associations.txt",
                        [f"{stamp(t)} rgb/{stamp(t)}.png {stamp(t)} depth/{stamp(t)}.png" for t in both])
            files: dict[str, int] = {}
            for topic, fname, title in ((GT_POSE, "groundtruth.txt", "ground truth trajectory"),
                                        (ODOM, "slam.txt", "slam trajectory")):
                if topic not in topics:
                    continue
                frame = gt_frame if topic == GT_POSE else slam_frame
                _write_text(tmp / fname, [f"# {title} ({topic}): {pose_frame} in {frame}", f"# file: '{name}'",
                                          "# timestamp tx ty tz qx qy qz qw", *traj[topic]])
                files[fname] = len(traj[topic])
            fps = _fps(rgb_t or depth_t, meta)
            (tmp / "camera.yaml").write_text(
                camera_yaml(cam, fps, T_c, _mount_height(T_bc, meta), pose_frame, name), encoding="utf-8")
    return {"output": str(out), "format": "tum", "frames": len(rgb_t), "depth_frames": len(depth_t),
            "associated": len(both), "trajectories": files, "pose_frame": pose_frame, "slam_frame": slam_frame,
            "depth_clipped_px": clipped, "depth_max_m": MAX_DEPTH_M, "fps": fps}


def summary_line(s: dict[str, Any]) -> str:
    """The command's one-line summary of :func:`export_tum`'s result."""
    trajs = ", ".join(f"{f} {n} poses" for f, n in s["trajectories"].items()) or "no trajectory"
    line = (f"{s['output']}: {s['frames']} rgb and {s['depth_frames']} depth frames "
            f"({s['associated']} associated), {trajs} (tum)")
    notes = []
    if s["pose_frame"] != CAMERA_FRAME:
        notes.append(f"poses are of {s['pose_frame']}: the log has no {BASE_FRAME} -> {CAMERA_FRAME} "
                     "transform in /tf_static")
    if "slam.txt" in s["trajectories"] and s["slam_frame"] != "world":
        notes.append("slam.txt is in the map frame: the log has no world -> map transform in /tf_static")
    if s["depth_clipped_px"]:
        notes.append(f"{s['depth_clipped_px']} depth pixels beyond {s['depth_max_m']:.3f} m clipped")
    return line + "".join(f"; {n}" for n in notes)
