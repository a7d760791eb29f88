"""Direct CDR encoders for the messages the recorder writes every tick, and an image decoder.

The generic path builds rosbags message objects and serializes them (50–90 µs for a
tf or odometry message, 75 µs for an image); these write the same bytes straight
from the plain values (a few µs, one copy of an image's pixels).  Each encoder
produces byte for byte what ``typestore().serialize_cdr(to_ros(value, ...))`` gives:
the tests compare them on random values.  ROS 2 CDR, little-endian: a 4-byte
encapsulation header, then every primitive aligned to its size counted from the end
of that header; strings are a uint32 length (with the NUL) and the bytes with a NUL.

Reading goes the other way only for images, the bulk of every replay: rosbags builds a
message object (about 70 µs an image here); :func:`image_from_cdr` gives the array that
``from_ros(deserialize_cdr(...))`` gives, straight from the bytes.
"""

from __future__ import annotations

import struct
from typing import Any, Callable

import numpy as np

from replay.camera import PinholeCamera
from replay.geometry import quaternion_from_matrix
from replay.log import types as T
from replay.log.messages import (_IMAGE_ENCODINGS, Odometry, Pose, Transform, from_ros, image_array,
                                 image_encoding)

_HEADER = b"\x00\x01\x00\x00"
_ZEROS36 = struct.pack("<36d", *([0.0] * 36))


class _Buf:
    __slots__ = ("b",)

    def __init__(self) -> None:
        self.b = bytearray(_HEADER)

    def align(self, n: int) -> None:
        pad = -(len(self.b) - 4) % n
        if pad:
            self.b += b"\0" * pad

    def u32(self, *v: int) -> None:
        self.align(4)
        self.b += struct.pack(f"<{len(v)}I", *v)

    def string(self, s: str) -> None:
        e = s.encode() + b"\0"
        self.u32(len(e))
        self.b += e

    def f64(self, *v: float) -> None:
        self.align(8)
        self.b += struct.pack(f"<{len(v)}d", *v)

    def stamp(self, stamp_ns: int, frame_id: str) -> None:
        sec, nsec = divmod(int(stamp_ns), 1_000_000_000)
        self.align(4)
        self.b += struct.pack("<iI", sec, nsec)
        self.string(frame_id)


def _pose(buf: _Buf, matrix: np.ndarray) -> None:
    M = np.asarray(matrix, dtype=float)
    qx, qy, qz, qw = quaternion_from_matrix(M[:3, :3])
    buf.f64(float(M[0, 3]), float(M[1, 3]), float(M[2, 3]), qx, qy, qz, qw)


def image_cdr(image: np.ndarray, stamp_ns: int, frame_id: str) -> bytes:
    """sensor_msgs/msg/Image as ``encode_image`` makes it, in one copy of the pixels."""
    enc = image_encoding(image)
    a = np.ascontiguousarray(image, dtype=_IMAGE_ENCODINGS[enc][0])
    buf = _Buf()
    buf.stamp(stamp_ns, frame_id)
    buf.u32(a.shape[0], a.shape[1])
    buf.string(enc)
    buf.b += b"\0"                          # is_bigendian
    buf.u32(a.strides[0], a.nbytes)
    return bytes(buf.b) + a.tobytes()


def tf_cdr(transforms: list[Transform], stamp_ns: int, frame_id: str) -> bytes:
    """tf2_msgs/msg/TFMessage."""
    buf = _Buf()
    buf.u32(len(transforms))
    for tr in transforms:
        buf.stamp(stamp_ns, tr.parent)
        buf.string(tr.child)
        _pose(buf, tr.matrix)
    return bytes(buf.b)


def pose_cdr(pose: Pose, stamp_ns: int, frame_id: str) -> bytes:
    """geometry_msgs/msg/PoseStamped (the frame is the pose's own, as in the generic codec)."""
    buf = _Buf()
    buf.stamp(stamp_ns, pose.frame_id)
    _pose(buf, pose.matrix)
    return bytes(buf.b)


def odometry_cdr(od: Odometry, stamp_ns: int, frame_id: str) -> bytes:
    """nav_msgs/msg/Odometry with zero covariances."""
    buf = _Buf()
    buf.stamp(stamp_ns, od.frame_id)
    buf.string(od.child_frame_id)
    _pose(buf, od.matrix)
    buf.b += _ZEROS36                       # aligned: 7 doubles precede it
    buf.f64(float(od.linear_x), 0.0, 0.0, 0.0, 0.0, float(od.angular_z))
    buf.b += _ZEROS36
    return bytes(buf.b)


def camera_info_cdr(cam: PinholeCamera, stamp_ns: int, frame_id: str) -> bytes:
    """sensor_msgs/msg/CameraInfo of a pinhole camera (plumb_bob, no distortion)."""
    buf = _Buf()
    buf.stamp(stamp_ns, frame_id)
    buf.u32(cam.height, cam.width)
    buf.string("plumb_bob")
    buf.u32(5)
    buf.f64(*([0.0] * 5))
    buf.f64(cam.fx, 0.0, cam.cx, 0.0, cam.fy, cam.cy, 0.0, 0.0, 1.0)
    buf.f64(1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0)
    buf.f64(cam.fx, 0.0, cam.cx, 0.0, 0.0, cam.fy, cam.cy, 0.0, 0.0, 0.0, 1.0, 0.0)
    buf.u32(0, 0, 0, 0, 0, 0)               # binning x, y; roi x_offset, y_offset, height, width
    buf.b += b"\0"                          # roi.do_rectify
    return bytes(buf.b)


# message type -> (plain value type, encoder)
FAST: dict[str, tuple[type[Any], Callable[[Any, int, str], bytes]]] = {
    T.IMAGE: (np.ndarray, image_cdr),
    T.CAMERA_INFO: (PinholeCamera, camera_info_cdr),
    T.TF: (list, tf_cdr),
    T.POSE_STAMPED: (Pose, pose_cdr),
    T.ODOMETRY: (Odometry, odometry_cdr),
}


def fast_cdr(value: Any, msgtype: str, stamp_ns: int, frame_id: str) -> bytes | None:
    """The CDR bytes of a plain value by a direct encoder, or None where there is none."""
    entry = FAST.get(msgtype)
    if entry is None or not isinstance(value, entry[0]):
        return None
    if entry[0] is list and not all(isinstance(v, Transform) for v in value):
        return None
    return entry[1](value, stamp_ns, frame_id)


def image_from_cdr(data: bytes | memoryview) -> np.ndarray:
    """The array of a sensor_msgs/msg/Image's CDR bytes, as ``decode_image`` gives it.

    Raises:
        ValueError: bytes that are not a little-endian CDR image (truncated, wrong lengths).
        LogError: an encoding without a codec.
    """
    mv = memoryview(data)
    n = len(mv)
    if n < 4 or bytes(mv[:4]) != _HEADER:
        raise ValueError("not little-endian CDR")
    u32 = struct.Struct("<I").unpack_from

    def need(off: int, k: int) -> None:
        if off + k > n:
            raise ValueError("truncated image message")

    off = 4 + 8                                   # stamp: sec, nanosec
    need(off, 4)
    (k,) = u32(mv, off)
    off += 4 + k                                  # frame_id
    off += -(off - 4) % 4
    need(off, 12)
    height, width, k = struct.unpack_from("<3I", mv, off)
    off += 12
    need(off, k + 1)
    if k == 0 or mv[off + k - 1] != 0:
        raise ValueError("bad encoding string")
    encoding = bytes(mv[off:off + k - 1]).decode()
    off += k
    bigendian = mv[off]
    off += 1
    off += -(off - 4) % 4
    need(off, 8)
    step, k = struct.unpack_from("<2I", mv, off)
    off += 8
    need(off, k)
    if k < height * step:
        raise ValueError("image data shorter than height x step")
    return image_array(encoding, bigendian, height, width, step, np.frombuffer(mv, np.uint8, k, off))


def value_from_cdr(data: bytes | memoryview, msgtype: str) -> Any:
    """The plain value of a message's CDR bytes: images by :func:`image_from_cdr`, the rest
    through the typestore and ``from_ros``.

    Raises:
        Whatever the bytes make the decoder raise (ValueError, LogError, rosbags' errors).
    """
    if msgtype == T.IMAGE:
        return image_from_cdr(data)
    return from_ros(T.typestore().deserialize_cdr(data, msgtype), msgtype)
