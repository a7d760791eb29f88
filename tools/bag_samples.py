"""Bags as other tools write them, made with rosbags: ROS 1, ROS 2 sqlite3 and ROS 2 MCAP.

The frames come from a real recorded log (``frames_of``), re-encoded the way a camera
driver publishes them: bgr8 or JPEG colour, 16UC1 millimetre or compressedDepth depth.

Shared by the import tests (tests/test_import.py; pytest puts tools/ on ``sys.path``,
pyproject.toml ``pythonpath``) and tools/bench_import.py.
"""

from __future__ import annotations

import struct
from pathlib import Path
from typing import Iterable

import cv2
import numpy as np
from rosbags.typesys import Stores, get_typestore

from replay.geometry import quaternion_from_matrix


def frames_of(log: Path, n: int | None = None) -> list[tuple[int, np.ndarray, np.ndarray, np.ndarray]]:
    """(t_ns, rgb, depth float32 m, true pose 4×4) of a log's frames."""
    from replay.log import LogReader
    out, cur = [], {}
    with LogReader(log) as r:
        for m in r.messages(["/camera/color/image_raw", "/camera/depth/image_raw", "/ground_truth/pose"]):
            cur.setdefault(m.log_time_ns, {})[m.topic] = m.value
    for t in sorted(cur):
        f = cur[t]
        if len(f) == 3:
            out.append((t, f["/camera/color/image_raw"], f["/camera/depth/image_raw"],
                        f["/ground_truth/pose"].matrix))
    return out[:n] if n else out


def camera_of(log: Path):
    from replay.log import LogReader
    with LogReader(log) as r:
        return r.camera()


class BagWriter:
    """One bag of any of the three kinds, messages built from the matching typestore."""

    def __init__(self, path: Path, kind: str) -> None:
        self.kind = kind
        self.ros1 = kind == "ros1"
        self.store = get_typestore(Stores.ROS1_NOETIC if self.ros1 else Stores.ROS2_HUMBLE)
        if "tf2_msgs/msg/TFMessage" not in self.store.types:   # Noetic's store lacks tf2_msgs
            from rosbags.typesys import get_types_from_msg
            self.store.register(get_types_from_msg("geometry_msgs/TransformStamped[] transforms",
                                                   "tf2_msgs/msg/TFMessage"))
        if self.ros1:
            from rosbags.rosbag1 import Writer
            self.w = Writer(path)
        else:
            from rosbags.rosbag2 import StoragePlugin, Writer
            plugin = StoragePlugin.MCAP if kind == "ros2-mcap" else StoragePlugin.SQLITE3
            self.w = Writer(path, version=8, storage_plugin=plugin)
        self.w.open()
        self.conns: dict[str, object] = {}
        self.T = self.store.types

    def close(self) -> None:
        self.w.close()

    def __enter__(self):
        return self

    def __exit__(self, *a):
        self.close()

    def header(self, t_ns: int, frame: str):
        sec, ns = divmod(t_ns, 1_000_000_000)
        stamp = self.T["builtin_interfaces/msg/Time"](sec=sec, nanosec=ns)
        if self.ros1:
            return self.T["std_msgs/msg/Header"](seq=0, stamp=stamp, frame_id=frame)
        return self.T["std_msgs/msg/Header"](stamp=stamp, frame_id=frame)

    def write(self, topic: str, msgtype: str, msg, t_ns: int) -> None:
        if topic not in self.conns:
            self.conns[topic] = self.w.add_connection(topic, msgtype, typestore=self.store)
        data = self.store.serialize_ros1(msg, msgtype) if self.ros1 else self.store.serialize_cdr(msg, msgtype)
        self.w.write(self.conns[topic], t_ns, data)

    # --- messages --------------------------------------------------------------------

    def image(self, topic: str, t_ns: int, a: np.ndarray, encoding: str, frame: str = "camera_color_optical_frame",
              recv_ns: int | None = None) -> None:
        a = np.ascontiguousarray(a)
        h, w = a.shape[:2]
        msg = self.T["sensor_msgs/msg/Image"](header=self.header(t_ns, frame), height=h, width=w, encoding=encoding,
                                              is_bigendian=0, step=a.strides[0],
                                              data=a.view(np.uint8).reshape(-1))
        self.write(topic, "sensor_msgs/msg/Image", msg, t_ns if recv_ns is None else recv_ns)

    def compressed(self, topic: str, t_ns: int, data: bytes, fmt: str,
                   frame: str = "camera_color_optical_frame") -> None:
        msg = self.T["sensor_msgs/msg/CompressedImage"](header=self.header(t_ns, frame), format=fmt,
                                                        data=np.frombuffer(data, np.uint8))
        self.write(topic, "sensor_msgs/msg/CompressedImage", msg, t_ns)

    def camera_info(self, topic: str, t_ns: int, cam, frame: str = "camera_color_optical_frame") -> None:
        K = np.array([cam.fx, 0, cam.cx, 0, cam.fy, cam.cy, 0, 0, 1], float)
        R = np.eye(3).reshape(-1)
        P = np.array([cam.fx, 0, cam.cx, 0, 0, cam.fy, cam.cy, 0, 0, 0, 1, 0], float)
        roi = self.T["sensor_msgs/msg/RegionOfInterest"](x_offset=0, y_offset=0, height=0, width=0, do_rectify=False)
        kw = dict(header=self.header(t_ns, frame), height=cam.height, width=cam.width, distortion_model="plumb_bob",
                  binning_x=0, binning_y=0, roi=roi)
        if self.ros1:
            msg = self.T["sensor_msgs/msg/CameraInfo"](D=np.zeros(5), K=K, R=R, P=P, **kw)
        else:
            msg = self.T["sensor_msgs/msg/CameraInfo"](d=np.zeros(5), k=K, r=R, p=P, **kw)
        self.write(topic, "sensor_msgs/msg/CameraInfo", msg, t_ns)

    def _tf(self, M: np.ndarray, t_ns: int, parent: str, child: str):
        qx, qy, qz, qw = quaternion_from_matrix(M[:3, :3])
        tr = self.T["geometry_msgs/msg/Transform"](
            translation=self.T["geometry_msgs/msg/Vector3"](x=float(M[0, 3]), y=float(M[1, 3]), z=float(M[2, 3])),
            rotation=self.T["geometry_msgs/msg/Quaternion"](x=qx, y=qy, z=qz, w=qw))
        return self.T["geometry_msgs/msg/TransformStamped"](header=self.header(t_ns, parent), child_frame_id=child,
                                                             transform=tr)

    def tf(self, topic: str, t_ns: int, items: Iterable[tuple[np.ndarray, str, str]]) -> None:
        msg = self.T["tf2_msgs/msg/TFMessage"](transforms=[self._tf(M, t_ns, p, c) for M, p, c in items])
        self.write(topic, "tf2_msgs/msg/TFMessage", msg, t_ns)

    def pose(self, topic: str, t_ns: int, M: np.ndarray, frame: str = "world") -> None:
        qx, qy, qz, qw = quaternion_from_matrix(M[:3, :3])
        pose = self.T["geometry_msgs/msg/Pose"](
            position=self.T["geometry_msgs/msg/Point"](x=float(M[0, 3]), y=float(M[1, 3]), z=float(M[2, 3])),
            orientation=self.T["geometry_msgs/msg/Quaternion"](x=qx, y=qy, z=qz, w=qw))
        msg = self.T["geometry_msgs/msg/PoseStamped"](header=self.header(t_ns, frame), pose=pose)
        self.write(topic, "geometry_msgs/msg/PoseStamped", msg, t_ns)


def compressed_depth_png(depth_mm: np.ndarray) -> bytes:
    """image_transport's compressedDepth payload for 16UC1: a 12-byte header, then a PNG."""
    ok, png = cv2.imencode(".png", depth_mm)
    assert ok
    return struct.pack("<iff", 0, 0.0, 0.0) + png.tobytes()


def compressed_depth_inverse(depth_m: np.ndarray, quant: float = 100.0, depth_max: float = 10.0) -> bytes:
    """compressedDepth for 32FC1: inverse depth quantised to 16 bits (the plugin's encoder)."""
    qa = quant * (quant + 1.0)
    qb = 1.0 - qa / depth_max
    valid = np.isfinite(depth_m) & (depth_m > 0) & (depth_m < depth_max)
    inv = np.zeros(depth_m.shape, np.uint16)
    inv[valid] = (qa / depth_m[valid] + qb).astype(np.uint16)
    ok, png = cv2.imencode(".png", inv)
    assert ok
    return struct.pack("<iff", 0, qa, qb) + png.tobytes()


def depth_mm(depth_m: np.ndarray) -> np.ndarray:
    d = np.nan_to_num(depth_m, nan=0.0, posinf=0.0)
    return np.clip(np.round(d * 1000.0), 0, 65535).astype(np.uint16)
