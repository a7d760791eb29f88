"""Export of a log to ROS bags through rosbags: ROS 1 ``.bag`` or a ROS 2 bag directory."""

from replay.export.rosbag import export_log

__all__ = ["export_log"]
