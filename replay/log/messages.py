"""Typed values of the log and their codecs to and from ROS 2 messages.

A codec turns a plain value (a numpy image, a :class:`~replay.camera.PinholeCamera`,
an :class:`~replay.grid.OccupancyGrid`, the small dataclasses below) into a
rosbags message object and back. Images are stored bit for bit: what SLAM
consumed live is what replay decodes.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Callable

import numpy as np

from replay.camera import PinholeCamera
from replay.geometry import matrix_from_quaternion, quaternion_from_matrix
from replay.grid import OccupancyGrid
from replay.log import types as T
from replay.log.errors import LogError


@dataclass
class Transform:
    """One edge of the tf tree: ``matrix`` maps ``child`` coordinates into ``parent``."""

    parent: str
    child: str
    matrix: np.ndarray  # 4×4 homogeneous transform


@dataclass
class Twist:
    """A velocity command in base_link: forward speed (m/s) and yaw rate (rad/s)."""

    linear_x: float = 0.0
    angular_z: float = 0.0


@dataclass
class Pose:
    """A stamped pose: ``matrix`` is the body's 4×4 transform in ``frame_id``."""

    matrix: np.ndarray
    frame_id: str = "map"


@dataclass
class Odometry:
    """An estimated pose of ``child_frame_id`` in ``frame_id``, with its planar velocity."""

    matrix: np.ndarray
    frame_id: str = "map"
    child_frame_id: str = "base_link"
    linear_x: float = 0.0
    angular_z: float = 0.0


@dataclass
class Path:
    """A planned path: (N, 2) way points (x, y) in ``frame_id``."""

    points: np.ndarray
    frame_id: str = "map"


@dataclass
class Marker:
    """A visualisation marker: a set of points (N, 3) drawn as ``type`` (POINTS by default)."""

    ns: str
    id: int
    points: np.ndarray
    type: int = 8                 # visualization_msgs/Marker.POINTS
    scale: float = 0.05
    color: tuple[float, float, float, float] = (1.0, 0.0, 0.0, 1.0)
    text: str = ""
    frame_id: str = "map"


@dataclass
class SlamStatus:
    """The SLAM's health at one frame (``vslam_explore_msgs/msg/SlamStatus``)."""

    INITIALIZING = 0
    TRACKING = 1
    LOST = 2
    RELOCALIZED = 3
    ORACLE = 4          # the pose is the ground truth, not an estimate (oracle-localisation ablation)

    state: int = 0
    fitness: float = 0.0
    inlier_rmse: float = 0.0
    n_keyframes: int = 0
    n_loop_closures: int = 0
    n_losses: int = 0


_IMAGE_ENCODINGS: dict[str, tuple[np.dtype, int]] = {  # encoding → (dtype, channels)
    "rgb8": (np.dtype(np.uint8), 3),
    "32FC1": (np.dtype("<f4"), 1),
    "16UC1": (np.dtype("<u2"), 1),
    "mono8": (np.dtype(np.uint8), 1),
    # read from other tools' recordings (replay.importing); the log itself stores the four above
    "bgr8": (np.dtype(np.uint8), 3),
    "rgba8": (np.dtype(np.uint8), 4),
    "bgra8": (np.dtype(np.uint8), 4),
    "mono16": (np.dtype("<u2"), 1),
}


def image_encoding(image: np.ndarray) -> str:
    """The ROS encoding of an image array: rgb8 (H,W,3 uint8), 32FC1 (float32), 16UC1 (uint16)."""
    if image.dtype == np.uint8 and image.ndim == 3 and image.shape[2] == 3:
        return "rgb8"
    if image.ndim == 2 and image.dtype == np.float32:
        return "32FC1"
    if image.ndim == 2 and image.dtype == np.uint16:
        return "16UC1"
    if image.ndim == 2 and image.dtype == np.uint8:
        return "mono8"
    raise LogError(f"cannot store an image of shape {image.shape} and dtype {image.dtype}: "
                   "expected (H,W,3) uint8, (H,W) float32, (H,W) uint16 or (H,W) uint8")


def _m():
    return T.typestore().types


def _header(stamp_ns: int, frame_id: str) -> Any:
    m = _m()
    sec, nsec = divmod(int(stamp_ns), 1_000_000_000)
    return m["std_msgs/msg/Header"](stamp=m["builtin_interfaces/msg/Time"](sec=sec, nanosec=nsec),
                                    frame_id=frame_id)


def _ros_pose(matrix: np.ndarray) -> Any:
    m = _m()
    M = np.asarray(matrix, dtype=float)
    qx, qy, qz, qw = quaternion_from_matrix(M[:3, :3])
    return m["geometry_msgs/msg/Pose"](
        position=m["geometry_msgs/msg/Point"](x=float(M[0, 3]), y=float(M[1, 3]), z=float(M[2, 3])),
        orientation=m["geometry_msgs/msg/Quaternion"](x=qx, y=qy, z=qz, w=qw))


def pose_matrix(position: Any, q: Any) -> np.ndarray:
    """4×4 of a ROS position (x, y, z) and orientation quaternion (x, y, z, w)."""
    M = np.eye(4)
    M[:3, :3] = matrix_from_quaternion(q.x, q.y, q.z, q.w)
    M[:3, 3] = (position.x, position.y, position.z)
    return M


def _vector3(x: float = 0.0, y: float = 0.0, z: float = 0.0) -> Any:
    return _m()["geometry_msgs/msg/Vector3"](x=float(x), y=float(y), z=float(z))


def _twist_msg(linear_x: float, angular_z: float) -> Any:
    return _m()["geometry_msgs/msg/Twist"](linear=_vector3(linear_x), angular=_vector3(0, 0, angular_z))


# --- encoders: value → ROS message -------------------------------------------------

def encode_image(image: np.ndarray, stamp_ns: int, frame_id: str) -> Any:
    enc = image_encoding(image)
    dtype, _ = _IMAGE_ENCODINGS[enc]
    a = np.ascontiguousarray(image, dtype=dtype)
    h, w = a.shape[:2]
    return _m()[T.IMAGE](header=_header(stamp_ns, frame_id), height=h, width=w, encoding=enc,
                         is_bigendian=0, step=a.strides[0], data=a.reshape(-1).view(np.uint8))


def encode_camera_info(cam: PinholeCamera, stamp_ns: int, frame_id: str) -> Any:
    m = _m()
    K = np.array([cam.fx, 0, cam.cx, 0, cam.fy, cam.cy, 0, 0, 1], dtype=np.float64)
    P = np.array([cam.fx, 0, cam.cx, 0, 0, cam.fy, cam.cy, 0, 0, 0, 1, 0], dtype=np.float64)
    roi = m["sensor_msgs/msg/RegionOfInterest"](x_offset=0, y_offset=0, height=0, width=0,
                                                do_rectify=False)
    return m[T.CAMERA_INFO](header=_header(stamp_ns, frame_id), height=cam.height, width=cam.width,
                            distortion_model="plumb_bob", d=np.zeros(5), k=K,
                            r=np.eye(3).reshape(-1), p=P, binning_x=0, binning_y=0, roi=roi)


def encode_tf(transforms: list[Transform], stamp_ns: int, frame_id: str) -> Any:
    m = _m()
    out = []
    for tr in transforms:
        M = np.asarray(tr.matrix, dtype=float)
        qx, qy, qz, qw = quaternion_from_matrix(M[:3, :3])
        out.append(m["geometry_msgs/msg/TransformStamped"](
            header=_header(stamp_ns, tr.parent), child_frame_id=tr.child,
            transform=m["geometry_msgs/msg/Transform"](
                translation=_vector3(*M[:3, 3]),
                rotation=m["geometry_msgs/msg/Quaternion"](x=qx, y=qy, z=qz, w=qw))))
    return m[T.TF](transforms=out)


def encode_twist(tw: Twist, stamp_ns: int, frame_id: str) -> Any:
    return _twist_msg(tw.linear_x, tw.angular_z)


def encode_odometry(od: Odometry, stamp_ns: int, frame_id: str) -> Any:
    m = _m()
    cov = np.zeros(36)
    return m[T.ODOMETRY](
        header=_header(stamp_ns, od.frame_id), child_frame_id=od.child_frame_id,
        pose=m["geometry_msgs/msg/PoseWithCovariance"](pose=_ros_pose(od.matrix), covariance=cov),
        twist=m["geometry_msgs/msg/TwistWithCovariance"](
            twist=_twist_msg(od.linear_x, od.angular_z), covariance=cov.copy()))


def encode_grid(grid: OccupancyGrid, stamp_ns: int, frame_id: str) -> Any:
    m = _m()
    h, w = grid.data.shape
    ox, oy = grid.origin
    origin = _ros_pose(np.array([[1, 0, 0, ox], [0, 1, 0, oy], [0, 0, 1, 0], [0, 0, 0, 1]], float))
    sec, nsec = divmod(int(stamp_ns), 1_000_000_000)
    info = m["nav_msgs/msg/MapMetaData"](
        map_load_time=m["builtin_interfaces/msg/Time"](sec=sec, nanosec=nsec),
        resolution=float(grid.resolution), width=w, height=h, origin=origin)
    data = np.ascontiguousarray(grid.data, dtype=np.int8).reshape(-1)
    return m[T.OCCUPANCY_GRID](header=_header(stamp_ns, frame_id), info=info, data=data)


def encode_pose(pose: Pose, stamp_ns: int, frame_id: str) -> Any:
    return _m()[T.POSE_STAMPED](header=_header(stamp_ns, pose.frame_id), pose=_ros_pose(pose.matrix))


def encode_path(path: Path, stamp_ns: int, frame_id: str) -> Any:
    m = _m()
    pts = np.asarray(path.points, dtype=float).reshape(-1, 2)
    poses = []
    for x, y in pts:
        M = np.eye(4)
        M[0, 3], M[1, 3] = x, y
        poses.append(m[T.POSE_STAMPED](header=_header(stamp_ns, path.frame_id), pose=_ros_pose(M)))
    return m[T.PATH](header=_header(stamp_ns, path.frame_id), poses=poses)


def encode_markers(markers: list[Marker], stamp_ns: int, frame_id: str) -> Any:
    m = _m()
    out = []
    for mk in markers:
        pts = np.asarray(mk.points, dtype=float).reshape(-1, 3)
        r, g, b, a = (float(c) for c in mk.color)
        out.append(m["visualization_msgs/msg/Marker"](
            header=_header(stamp_ns, mk.frame_id), ns=mk.ns, id=int(mk.id), type=int(mk.type),
            action=0, pose=_ros_pose(np.eye(4)), scale=_vector3(mk.scale, mk.scale, mk.scale),
            color=m["std_msgs/msg/ColorRGBA"](r=r, g=g, b=b, a=a),
            lifetime=m["builtin_interfaces/msg/Duration"](sec=0, nanosec=0), frame_locked=False,
            points=[m["geometry_msgs/msg/Point"](x=p[0], y=p[1], z=p[2]) for p in pts.tolist()],
            colors=[], texture_resource="",
            texture=m["sensor_msgs/msg/CompressedImage"](header=_header(0, ""), format="",
                                                         data=np.zeros(0, np.uint8)),
            uv_coordinates=[], text=mk.text, mesh_resource="",
            mesh_file=m["visualization_msgs/msg/MeshFile"](filename="", data=np.zeros(0, np.uint8)),
            mesh_use_embedded_materials=False))
    return m[T.MARKER_ARRAY](markers=out)


def encode_status(st: SlamStatus, stamp_ns: int, frame_id: str) -> Any:
    return _m()[T.SLAM_STATUS](header=_header(stamp_ns, frame_id), state=int(st.state),
                               fitness=float(st.fitness), inlier_rmse=float(st.inlier_rmse),
                               n_keyframes=int(st.n_keyframes),
                               n_loop_closures=int(st.n_loop_closures), n_losses=int(st.n_losses))


# --- decoders: ROS message → value -------------------------------------------------

def decode_image(msg: Any) -> np.ndarray:
    return image_array(msg.encoding, msg.is_bigendian, msg.height, msg.width, msg.step,
                       np.asarray(msg.data, dtype=np.uint8))


def image_array(encoding: str, is_bigendian: int, height: int, width: int, step: int,
                raw: np.ndarray) -> np.ndarray:
    """The pixels of a sensor_msgs/Image's fields as a native-endian (H, W[, C]) array."""
    if encoding not in _IMAGE_ENCODINGS:
        raise LogError(f"unsupported image encoding {encoding!r}")
    dtype, ch = _IMAGE_ENCODINGS[encoding]
    if is_bigendian:
        dtype = dtype.newbyteorder(">")
    rows = raw[: height * step].reshape(height, step)[:, : width * ch * dtype.itemsize]
    a = np.ascontiguousarray(rows).view(dtype).astype(dtype.newbyteorder("="), copy=False)
    return a.reshape((height, width, ch) if ch > 1 else (height, width))


def decode_camera_info(msg: Any) -> PinholeCamera:
    k = msg.k
    return PinholeCamera(int(msg.width), int(msg.height), float(k[0]), float(k[4]), float(k[2]), float(k[5]))


def decode_tf(msg: Any) -> list[Transform]:
    return [Transform(t.header.frame_id, t.child_frame_id,
                      pose_matrix(t.transform.translation, t.transform.rotation)) for t in msg.transforms]


def decode_twist(msg: Any) -> Twist:
    return Twist(float(msg.linear.x), float(msg.angular.z))


def decode_odometry(msg: Any) -> Odometry:
    p = msg.pose.pose
    return Odometry(pose_matrix(p.position, p.orientation), msg.header.frame_id, msg.child_frame_id,
                    float(msg.twist.twist.linear.x), float(msg.twist.twist.angular.z))


def decode_grid(msg: Any) -> OccupancyGrid:
    info = msg.info
    data = np.asarray(msg.data, dtype=np.int8).reshape(info.height, info.width).copy()
    # resolution is float32 on the wire; its shortest decimal gives back 0.05, not 0.0500000007
    return OccupancyGrid(data, float(str(np.float32(info.resolution))),
                         (float(info.origin.position.x), float(info.origin.position.y)))


def decode_pose(msg: Any) -> Pose:
    return Pose(pose_matrix(msg.pose.position, msg.pose.orientation), msg.header.frame_id)


def decode_path(msg: Any) -> Path:
    pts = np.array([[p.pose.position.x, p.pose.position.y] for p in msg.poses], dtype=float)
    return Path(pts.reshape(-1, 2), msg.header.frame_id)


def decode_markers(msg: Any) -> list[Marker]:
    out = []
    for mk in msg.markers:
        pts = np.array([[p.x, p.y, p.z] for p in mk.points], dtype=float).reshape(-1, 3)
        c = mk.color
        out.append(Marker(mk.ns, int(mk.id), pts, int(mk.type), float(mk.scale.x),
                          (float(c.r), float(c.g), float(c.b), float(c.a)), mk.text, mk.header.frame_id))
    return out


def decode_status(msg: Any) -> SlamStatus:
    return SlamStatus(int(msg.state), float(msg.fitness), float(msg.inlier_rmse),
                      int(msg.n_keyframes), int(msg.n_loop_closures), int(msg.n_losses))


@dataclass(frozen=True)
class Codec:
    """How one message type maps to a plain value."""

    msgtype: str
    encode: Callable[[Any, int, str], Any]
    decode: Callable[[Any], Any]
    value_types: tuple[type, ...] = field(default=())


CODECS: dict[str, Codec] = {c.msgtype: c for c in [
    Codec(T.IMAGE, encode_image, decode_image, (np.ndarray,)),
    Codec(T.CAMERA_INFO, encode_camera_info, decode_camera_info, (PinholeCamera,)),
    Codec(T.TF, encode_tf, decode_tf),
    Codec(T.TWIST, encode_twist, decode_twist, (Twist,)),
    Codec(T.ODOMETRY, encode_odometry, decode_odometry, (Odometry,)),
    Codec(T.OCCUPANCY_GRID, encode_grid, decode_grid, (OccupancyGrid,)),
    Codec(T.POSE_STAMPED, encode_pose, decode_pose, (Pose,)),
    Codec(T.PATH, encode_path, decode_path, (Path,)),
    Codec(T.MARKER_ARRAY, encode_markers, decode_markers),
    Codec(T.SLAM_STATUS, encode_status, decode_status, (SlamStatus,)),
]}


def msgtype_of(value: Any) -> str:
    """The message type a value is stored as (a ROS message object keeps its own).

    Raises:
        LogError: no codec stores this kind of value.
    """
    if hasattr(value, "__msgtype__"):
        return value.__msgtype__
    if isinstance(value, list) and value:
        if all(isinstance(v, Transform) for v in value):
            return T.TF
        if all(isinstance(v, Marker) for v in value):
            return T.MARKER_ARRAY
    for codec in CODECS.values():
        if codec.value_types and isinstance(value, codec.value_types):
            return codec.msgtype
    raise LogError(f"no message type stores a value of type {type(value).__name__}")


def to_ros(value: Any, msgtype: str, stamp_ns: int, frame_id: str) -> Any:
    """The ROS message of a value (a ROS message object passes through unchanged)."""
    if hasattr(value, "__msgtype__"):
        if value.__msgtype__ != msgtype:
            raise LogError(f"a {value.__msgtype__} message cannot go on a {msgtype} channel")
        return value
    codec = CODECS.get(msgtype)
    if codec is None:
        raise LogError(f"no codec for {msgtype}: write a ROS message object instead")
    return codec.encode(value, stamp_ns, frame_id)


def from_ros(msg: Any, msgtype: str) -> Any:
    """The plain value of a ROS message; a type without a codec stays a ROS message object."""
    codec = CODECS.get(msgtype)
    return msg if codec is None else codec.decode(msg)
