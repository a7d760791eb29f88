"""The message types of a log: a ROS 2 Humble typestore plus this project's own messages.

Every message is CDR-encoded through this typestore, and every channel's schema
is the ``ros2msg`` text ``generate_msgdef(..., ros_version=2)`` gives, so that
rosbags, mcap's ros2 decoder, Foxglove and ``ros2 bag play`` all read a log.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

from rosbags.typesys import Stores, get_types_from_msg, get_typestore
from rosbags.typesys.store import Typestore

from replay.log.topics import (CAMERA_INFO_TOPIC, CMD_VEL_TOPIC, DEPTH_TOPIC, FRONTIERS_TOPIC, GOAL_TOPIC,
                               GT_MAP_TOPIC, GT_POSE_TOPIC, MODE_TOPIC, PLAN_TOPIC, PREDICTED_DEPTH_TOPIC,
                               RGB_TOPIC, SLAM_MAP_TOPIC, SLAM_ODOM_TOPIC, SLAM_STATUS_TOPIC, TF_STATIC_TOPIC,
                               TF_TOPIC)

SLAM_STATUS = "vslam_explore_msgs/msg/SlamStatus"

# Tracking states follow the SLAM's life cycle: not yet initialised, tracking,
# lost (a tracking loss in the paper's metric), relocalised against a keyframe; ORACLE:
# the pose is the ground truth (the oracle-localisation ablation), not an estimate.
SLAM_STATUS_MSG = """\
uint8 INITIALIZING=0
uint8 TRACKING=1
uint8 LOST=2
uint8 RELOCALIZED=3
uint8 ORACLE=4
std_msgs/Header header
uint8 state
float64 fitness
float64 inlier_rmse
uint32 n_keyframes
uint32 n_loop_closures
uint32 n_losses
"""

PROFILE = "ros2"
MESSAGE_ENCODING = "cdr"
SCHEMA_ENCODING = "ros2msg"


@lru_cache(maxsize=1)
def typestore() -> Typestore:
    """The shared ROS 2 Humble typestore with ``SlamStatus`` registered."""
    store = get_typestore(Stores.ROS2_HUMBLE)
    store.register(get_types_from_msg(SLAM_STATUS_MSG, SLAM_STATUS))
    return store


@lru_cache(maxsize=None)
def schema_text(msgtype: str) -> str:
    """The ``ros2msg`` schema text of a message type (with its dependencies)."""
    return typestore().generate_msgdef(msgtype, ros_version=2)[0]


@dataclass(frozen=True)
class TopicSpec:
    """A topic of the log: its message type, default frame and whether it is latched."""

    msgtype: str
    frame_id: str = ""
    latched: bool = False   # transient-local QoS: a late subscriber still gets it


IMAGE = "sensor_msgs/msg/Image"
CAMERA_INFO = "sensor_msgs/msg/CameraInfo"
TF = "tf2_msgs/msg/TFMessage"
TWIST = "geometry_msgs/msg/Twist"
ODOMETRY = "nav_msgs/msg/Odometry"
OCCUPANCY_GRID = "nav_msgs/msg/OccupancyGrid"
POSE_STAMPED = "geometry_msgs/msg/PoseStamped"
PATH = "nav_msgs/msg/Path"
MARKER_ARRAY = "visualization_msgs/msg/MarkerArray"
STRING = "std_msgs/msg/String"

CAMERA_FRAME = "camera_color_optical_frame"

# The topic table: the log's schema (docs/design.md, "The log contract").
TOPICS: dict[str, TopicSpec] = {
    RGB_TOPIC: TopicSpec(IMAGE, CAMERA_FRAME),
    DEPTH_TOPIC: TopicSpec(IMAGE, CAMERA_FRAME),
    # monocular mode: the depth network's prediction from the RGB image, as SLAM consumed it
    PREDICTED_DEPTH_TOPIC: TopicSpec(IMAGE, CAMERA_FRAME),
    CAMERA_INFO_TOPIC: TopicSpec(CAMERA_INFO, CAMERA_FRAME),
    TF_TOPIC: TopicSpec(TF),
    TF_STATIC_TOPIC: TopicSpec(TF, latched=True),
    CMD_VEL_TOPIC: TopicSpec(TWIST),
    SLAM_ODOM_TOPIC: TopicSpec(ODOMETRY, "map"),
    SLAM_MAP_TOPIC: TopicSpec(OCCUPANCY_GRID, "map", latched=True),
    SLAM_STATUS_TOPIC: TopicSpec(SLAM_STATUS, "map"),
    FRONTIERS_TOPIC: TopicSpec(MARKER_ARRAY, "map"),
    GOAL_TOPIC: TopicSpec(POSE_STAMPED, "map"),
    # the follower's mode when it changes: look_around, follow, recovery (SLAM lost), refresh
    MODE_TOPIC: TopicSpec(STRING),
    PLAN_TOPIC: TopicSpec(PATH, "map"),
    # the ground truth lives in the simulator's frame; /tf_static's world → map is the start pose
    GT_POSE_TOPIC: TopicSpec(POSE_STAMPED, "world"),
    GT_MAP_TOPIC: TopicSpec(OCCUPANCY_GRID, "world", latched=True),
}

# The offered_qos_profiles channel metadata rosbag2 writes (Humble's YAML form):
# reliable, keep-last; latched topics are transient-local so `ros2 bag play`
# republishes them the way a map server would.
_QOS = """\
- history: 3
  depth: 0
  reliability: 1
  durability: {durability}
  deadline:
    sec: 2147483647
    nsec: 4294967295
  lifespan:
    sec: 2147483647
    nsec: 4294967295
  liveliness: 1
  liveliness_lease_duration:
    sec: 2147483647
    nsec: 4294967295
  avoid_ros_namespace_conventions: false"""


def qos_profiles(latched: bool) -> str:
    """rosbag2's ``offered_qos_profiles`` YAML for a volatile or a latched topic."""
    return _QOS.format(durability=1 if latched else 2)
