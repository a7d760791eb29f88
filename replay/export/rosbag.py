"""Write a log's messages into a ROS 1 bag or a ROS 2 bag (sqlite3 or mcap storage).

ROS 2 keeps the CDR bytes as they are. ROS 1 converts each message to its
Noetic type the way ``rosbags-convert`` does (``std_msgs/Header`` gains
``seq``; Humble-only fields are dropped), so standard ROS 1 tools know every
type by its usual md5sum.
"""

from __future__ import annotations

import contextlib
import io
import os
from functools import lru_cache
from typing import Callable, Literal

from rosbags.convert.converter import generate_message_converter
from rosbags.interfaces import Connection
from rosbags.rosbag1 import Writer as Writer1
from rosbags.rosbag2 import StoragePlugin, Writer as Writer2
from rosbags.rosbag2.enums import CompressionFormat, CompressionMode
from rosbags.typesys import Stores, get_types_from_msg, get_typestore
from rosbags.typesys.store import Typestore

from replay.log import types as T
from replay.log.errors import LogError, MissingTopicsError
from replay.log.output import atomic_output, check_output
from replay.log.reader import LogReader


@lru_cache(maxsize=1)
def ros1_typestore() -> Typestore:
    """ROS 1 Noetic types plus this project's messages."""
    store = get_typestore(Stores.ROS1_NOETIC)
    store.register(get_types_from_msg(T.SLAM_STATUS_MSG, T.SLAM_STATUS))
    return store


def _ensure_ros1_type(msgtype: str) -> None:
    """Give the ROS 1 store a type Noetic's store lacks (tf2_msgs, ...), copied from ROS 2
    with the ROS 1 Header, as ``rosbags-convert`` does."""
    store = ros1_typestore()
    if msgtype in store.fielddefs:
        return
    typs = get_types_from_msg(T.typestore().generate_msgdef(msgtype, ros_version=1)[0], msgtype)
    typs.pop("std_msgs/msg/Header", None)
    store.register({k: v for k, v in typs.items() if k not in store.fielddefs})


def _ros1_converter(msgtype: str, cache: dict[str, object]) -> Callable[[bytes], memoryview]:
    # rosbags prints a line per migrated type; a command's output is ours to write.
    with contextlib.redirect_stdout(io.StringIO()):
        return generate_message_converter(T.typestore(), ros1_typestore(), msgtype, msgtype, cache,
                                          src_is2=True, dst_is2=False)


def export_log(log: str | os.PathLike[str], out: str | os.PathLike[str], *,
               to: Literal["ros1", "ros2"], storage: Literal["sqlite3", "mcap"] = "sqlite3",
               force: bool = False, compress: bool = False) -> dict[str, int]:
    """Export every message of ``log`` to a bag at ``out``.

    Args:
        log: the MCAP log (an unfinished one is read by linear scan).
        out: a ``.bag`` file (ros1) or a bag directory (ros2).
        to: "ros1" or "ros2".
        storage: ros2 storage plugin.
        force: replace an existing output.
        compress: lz4 chunks (ros1) or zstd files (ros2).

    Returns:
        Messages written per topic.

    Raises:
        LogError: unreadable log, existing output without ``force``, or a write failure.
        MissingTopicsError: the log holds no readable message.
    """
    if to not in ("ros1", "ros2"):
        raise LogError(f"unknown bag format {to!r}: valid are ros1, ros2")
    counts: dict[str, int] = {}
    kind = "ros1-bag" if to == "ros1" else "ros2-bag"
    check_output(out, force, kind=kind, inputs=[log])  # refused before the log is read
    with LogReader(log) as reader, atomic_output(out, force, kind=kind, inputs=[log],
                                                 written_by="vslam-replay export") as tmp:
        topics = reader.topics
        if not any(info.count for info in topics.values()):
            # a header and a torn first chunk: refused as slam, eval and dataset refuse it (the
            # temporary output goes with the error)
            raise MissingTopicsError(f"{log}: no message to export; has {', '.join(sorted(topics)) or 'none'}")
        try:
            if to == "ros2":
                plugin = StoragePlugin.MCAP if storage == "mcap" else StoragePlugin.SQLITE3
                writer2 = Writer2(tmp, version=8, storage_plugin=plugin)
                if compress:
                    writer2.set_compression(CompressionMode.FILE, CompressionFormat.ZSTD)
                writer: Writer1 | Writer2 = writer2
            else:
                writer = Writer1(tmp)
                if compress:
                    writer.set_compression(Writer1.CompressionFormat.LZ4)
            with writer:
                conns: dict[str, Connection] = {}
                convs: dict[str, Callable[[bytes], memoryview]] = {}
                cache: dict[str, object] = {}
                for topic, info in topics.items():
                    spec = T.TOPICS.get(topic)
                    latched = bool(spec and spec.latched)
                    if isinstance(writer, Writer2):
                        conns[topic] = writer.add_connection(topic, info.msgtype, typestore=T.typestore())
                    else:
                        _ensure_ros1_type(info.msgtype)
                        conns[topic] = writer.add_connection(topic, info.msgtype, typestore=ros1_typestore(),
                                                             latching=int(latched))
                        convs[topic] = _ros1_converter(info.msgtype, cache)
                    counts[topic] = 0
                for m in reader.messages(decode="raw"):
                    data = convs[m.topic](m.value) if convs else m.value
                    writer.write(conns[m.topic], m.log_time_ns, data)
                    counts[m.topic] += 1
        except LogError:
            raise
        except Exception as err:  # rosbags' WriterError and serde errors
            raise LogError(f"cannot export {log} to {to}: {err}") from err
    return counts
