"""ROS 1 bags and ROS 2 bags (a directory, or one ``.mcap`` / ``.db3`` file), read with rosbags.

Topics are named with options or found: a topic is found when it is the one obvious
candidate (one colour image topic, one depth image topic, the camera info beside the
colour images), and the import says what it picked.  Images keep the stamp of their
header; the bag's receive time only orders them.
"""

from __future__ import annotations

import posixpath
import re
from pathlib import Path
from typing import Any, Iterator

import numpy as np

from replay.camera import PinholeCamera
from replay.importing.core import Event, ImportError_, Source
from replay.importing.images import color_image, depth_image
from replay.log.messages import pose_matrix

IMAGE_TYPES = ("sensor_msgs/msg/Image", "sensor_msgs/msg/CompressedImage")
INFO_TYPE = "sensor_msgs/msg/CameraInfo"
POSE_TYPES = ("geometry_msgs/msg/PoseStamped", "geometry_msgs/msg/TransformStamped", "nav_msgs/msg/Odometry")
TF_TYPE = "tf2_msgs/msg/TFMessage"
_GT_NAME = re.compile(r"ground_?truth|groundtruth|mocap|vicon|optitrack|/gt(/|$)", re.I)


def _stamp(header) -> int:
    return int(header.stamp.sec) * 1_000_000_000 + int(header.stamp.nanosec)


def _frame(name: str) -> str:
    return str(name).lstrip("/")


def _pose_of(msg, msgtype: str) -> np.ndarray:
    if msgtype.endswith("PoseStamped"):
        return pose_matrix(msg.pose.position, msg.pose.orientation)
    if msgtype.endswith("TransformStamped"):
        return pose_matrix(msg.transform.translation, msg.transform.rotation)
    return pose_matrix(msg.pose.pose.position, msg.pose.pose.orientation)


def _camera(msg) -> tuple[PinholeCamera, list[float]]:
    k = getattr(msg, "k", None)
    if k is None:
        k = msg.K
    d = getattr(msg, "d", None)
    if d is None:
        d = msg.D
    return (PinholeCamera(int(msg.width), int(msg.height), float(k[0]), float(k[4]), float(k[2]), float(k[5])),
            [float(x) for x in d])


def _strip_transport(topic: str) -> str:
    for suffix in ("/compressedDepth", "/compressed"):
        if topic.endswith(suffix):
            return topic[: -len(suffix)]
    return topic


def _one(kind: str, option: str, cands: list[str], all_images: list[str]) -> tuple[str, str]:
    if len(cands) == 1:
        return cands[0], f"{kind}: {cands[0]} (the only candidate; --{option} chooses another)"
    if not cands:
        raise ImportError_(f"no {kind} image topic found; image topics: {', '.join(all_images)}; "
                           f"name one with --{option}")
    raise ImportError_(f"several {kind} image topics: {', '.join(cands)}; choose one with --{option}")


def open_bag(path: str | Path, *, rgb: str | None = None, depth: str | None = None,
             camera_info: str | None = None, gt: str | None = None,
             camera: tuple[float, float, float, float] | None = None) -> Source:
    """Open a bag and choose its topics (see the module).

    Args:
        rgb, depth, camera_info: topics; None: found.
        gt: the true pose: a PoseStamped, TransformStamped or Odometry topic, or ``tf:CHILD``
            (the transform to frame CHILD on /tf); None: a topic named like a ground truth
            if there is exactly one, else none.
        camera: fx, fy, cx, cy where the bag has no camera info.

    Raises:
        ImportError_: an unreadable bag, a topic that is not there, no or several candidates.
    """
    from rosbags.highlevel import AnyReader
    from rosbags.typesys import Stores, get_typestore

    p = Path(path)
    if not p.exists():
        raise ImportError_(f"{p}: no such bag")
    if p.is_dir() and not (p / "metadata.yaml").exists():
        raise ImportError_(f"{p}: a folder that is not a ROS 2 bag (no metadata.yaml); a TUM RGB-D folder "
                           f"has rgb.txt and depth.txt")
    fmt = "ros1-bag" if p.suffix == ".bag" else "ros2-bag"
    try:
        reader = AnyReader([p], default_typestore=get_typestore(Stores.ROS2_HUMBLE))
        reader.open()
    except Exception as err:  # rosbags' reader errors and the storage's own
        raise ImportError_(f"{p}: cannot read the bag: {err}") from err
    try:
        return _choose(reader, p, fmt, rgb, depth, camera_info, gt, camera)
    except BaseException:
        reader.close()
        raise


def _choose(reader, p: Path, fmt: str, rgb, depth, camera_info, gt, camera) -> Source:
    types: dict[str, str] = {}
    conns: dict[str, list] = {}
    for c in reader.connections:
        types.setdefault(c.topic, c.msgtype)
        conns.setdefault(c.topic, []).append(c)
    images = sorted(t for t, m in types.items() if m in IMAGE_TYPES)
    if not images:
        raise ImportError_(f"{p}: no image topic (sensor_msgs/Image or CompressedImage); its topics: "
                           f"{', '.join(f'{t} ({types[t]})' for t in sorted(types)) or 'none'}")
    picked: list[str] = []

    def named(topic: str, option: str, allowed: tuple[str, ...], what: str) -> str:
        if topic not in types:
            listing = images if allowed == IMAGE_TYPES else sorted(t for t, m in types.items() if m in allowed)
            raise ImportError_(f"{p}: no topic {topic} (--{option}); its {what} topics: "
                               f"{', '.join(listing) or 'none'}")
        if types[topic] not in allowed:
            raise ImportError_(f"{p}: --{option} {topic} is a {types[topic]}, not a {' or '.join(allowed)}")
        return topic

    def dedupe(cands: list[str]) -> list[str]:
        # a raw stream and its image_transport copies are one stream: the raw one is read
        return [t for t in cands if _strip_transport(t) == t or _strip_transport(t) not in cands]

    if rgb is None:
        cands = dedupe([t for t in images if "depth" not in t.lower() and not re.search(r"infra|/ir(/|$)", t.lower())])
        rgb, why = _one("colour", "rgb", cands, images)
        picked.append(why)
    else:
        rgb = named(rgb, "rgb", IMAGE_TYPES, "image")
    if depth is None:
        cands = dedupe([t for t in images if "depth" in t.lower()])
        if len(cands) > 1:  # a depth stream registered to the colour camera is the one SLAM needs
            reg = [t for t in cands if re.search(r"aligned|registered", t.lower())]
            cands = reg if len(reg) == 1 else cands
        depth, why = _one("depth", "depth", cands, images)
        picked.append(why)
    else:
        depth = named(depth, "depth", IMAGE_TYPES, "image")
    infos = sorted(t for t, m in types.items() if m == INFO_TYPE)
    if camera_info is None and camera is None:
        beside = posixpath.join(posixpath.dirname(_strip_transport(rgb)), "camera_info")
        if beside in infos:
            camera_info = beside
        elif len(infos) == 1:
            camera_info = infos[0]
        elif not infos:
            raise ImportError_(f"{p}: no sensor_msgs/CameraInfo topic: give the intrinsics with --camera fx,fy,cx,cy")
        else:
            raise ImportError_(f"{p}: several camera info topics ({', '.join(infos)}) and none beside {rgb}: "
                               f"choose one with --camera-info")
        picked.append(f"camera info: {camera_info}")
    elif camera_info is not None:
        camera_info = named(camera_info, "camera-info", (INFO_TYPE,), "camera info")
    gt_topic, gt_child = None, None
    if gt is not None and gt.startswith("tf:"):
        gt_child = _frame(gt[3:])
        if not gt_child:
            raise ImportError_("--gt tf:CHILD needs the child frame's name")
        if "/tf" not in types:
            raise ImportError_(f"{p}: --gt {gt}: the bag has no /tf topic")
        gt_topic = "/tf"
    elif gt is not None:
        gt_topic = named(gt, "gt", POSE_TYPES, "pose")
    else:
        cands = sorted(t for t, m in types.items() if m in POSE_TYPES and _GT_NAME.search(t))
        if len(cands) == 1:
            gt_topic = cands[0]
            picked.append(f"ground truth: {gt_topic} (named like one; --gt chooses another)")

    # the camera: the first camera info message (or --camera, sized by the first colour image)
    notes: list[str] = []
    first_rgb = _first(reader, conns[rgb])
    rgb_frame = _frame(first_rgb[0].header.frame_id) or "camera_color_optical_frame"
    if camera_info is not None:
        msg, _ = _first(reader, conns[camera_info])
        cam, dist = _camera(msg)
        if any(abs(x) > 1e-9 for x in dist):
            notes.append(f"{camera_info} has distortion {', '.join(f'{x:g}' for x in dist[:5])}; the images are "
                         f"used as they are (rectified images give better SLAM)")
    else:
        img = color_image(first_rgb[0], first_rgb[1], rgb)
        fx, fy, cx, cy = camera
        cam = PinholeCamera(img.shape[1], img.shape[0], fx, fy, cx, cy)
    _check_first_depth(reader, conns[depth], types[depth], depth)

    wanted = [c for t in [rgb, depth] for c in conns[t]]
    if gt_topic is not None:
        wanted += conns[gt_topic]
    if "/tf_static" in types and types["/tf_static"] == TF_TYPE:
        wanted += conns["/tf_static"]
    roles = {id(c): "rgb" for c in conns[rgb]} | {id(c): "depth" for c in conns[depth]}
    gt_desc = None
    if gt_topic is not None:
        gt_desc = f"/tf child {gt_child}" if gt_child else f"{gt_topic} ({types[gt_topic].split('/')[-1]})"
    def events() -> Iterator[Event]:
        for c, _t, raw in reader.messages(connections=wanted):
            topic = c.topic
            role = roles.get(id(c))
            msg = reader.deserialize(raw, c.msgtype)
            if role == "rgb":
                yield Event("rgb", _stamp(msg.header), lambda m=msg, ty=c.msgtype: color_image(m, ty, rgb))
            elif role == "depth":
                yield Event("depth", _stamp(msg.header), lambda m=msg, ty=c.msgtype: depth_image(m, ty, depth))
            elif topic == "/tf_static" and topic != gt_topic:
                from replay.log.messages import Transform
                yield Event("static", 0, [Transform(_frame(tr.header.frame_id), _frame(tr.child_frame_id),
                                                    pose_matrix(tr.transform.translation, tr.transform.rotation))
                                          for tr in msg.transforms])
            elif gt_child is not None:
                for tr in msg.transforms:
                    if _frame(tr.child_frame_id) == gt_child:
                        src.gt_frame = _frame(tr.header.frame_id) or "world"
                        yield Event("gt", _stamp(tr.header),
                                    pose_matrix(tr.transform.translation, tr.transform.rotation))
            else:
                src.gt_frame = _frame(msg.header.frame_id) or "world"
                yield Event("gt", _stamp(msg.header), _pose_of(msg, c.msgtype))

    src = Source(format=fmt, path=p, camera=cam, events=events,
                 topics={k: v for k, v in {"rgb": rgb, "depth": depth, "camera_info": camera_info,
                                           "gt": gt if gt_child else gt_topic}.items() if v},
                 picked=picked, gt_desc=gt_desc, notes=notes, close=reader.close, camera_frame=rgb_frame)
    return src


def _first(reader, conns) -> tuple[Any, str]:
    for c, _t, raw in reader.messages(connections=conns):
        return reader.deserialize(raw, c.msgtype), c.msgtype
    raise ImportError_(f"{conns[0].topic}: the topic has no message")


def _check_first_depth(reader, conns, msgtype: str, topic: str) -> None:
    """An unknown depth encoding is an error before anything is written."""
    msg, ty = _first(reader, conns)
    depth_image(msg, ty, topic)
