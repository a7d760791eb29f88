"""The log format: one MCAP file per session, ROS 2 messages (profile ros2, cdr, ros2msg).

Public API: :class:`LogWriter`, :class:`LogReader`, the typed values of
:mod:`replay.log.messages`, the topic table :data:`TOPICS`, session metadata
helpers and the error types.
"""

from replay.log.errors import (CorruptLogError, IncompleteLogWarning, LogError, MissingTopicsError,
                               NotMcapError, ProfileError)
from replay.log.messages import Marker, Odometry, Path, Pose, SlamStatus, Transform, Twist
from replay.log.metadata import package_versions, write_session
from replay.log.reader import LogMessage, LogReader, ScanReport, TopicInfo
from replay.log.types import TOPICS, TopicSpec, typestore
from replay.log.writer import LogWriter

__all__ = [
    "CorruptLogError", "IncompleteLogWarning", "LogError", "MissingTopicsError", "NotMcapError",
    "ProfileError", "Marker", "Odometry", "Path", "Pose", "SlamStatus", "Transform", "Twist",
    "package_versions", "write_session", "LogMessage", "LogReader", "ScanReport", "TopicInfo",
    "TOPICS", "TopicSpec", "typestore", "LogWriter",
]
