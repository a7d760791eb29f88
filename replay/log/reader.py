"""LogReader: typed, streaming reads of a session log, complete or not.

A complete file (one with a summary) is read through its chunk index, one chunk
in memory at a time (:class:`~replay.log.indexed.IndexedLog`). A file without a
summary (a recording that was killed) is read by a linear scan
(:class:`~replay.log.scanned.ScannedLog`): every complete chunk is yielded, the
torn tail is skipped, and an :class:`IncompleteLogWarning` says so.
"""

from __future__ import annotations

import os
import warnings
from types import TracebackType
from typing import Any, Iterable, Iterator, Literal, NamedTuple

from mcap.records import Attachment, Channel, Header
from mcap.stream_reader import StreamReader

from replay.camera import PinholeCamera
from replay.log import types as T
from replay.log.errors import CorruptLogError, IncompleteLogWarning, MissingTopicsError, ProfileError
from replay.log.fastcdr import value_from_cdr
from replay.log.indexed import IndexedLog
from replay.log.mcapfile import MAGIC, PARSE_ERRORS, BoundedFile, TopicInfo, check_file
from replay.log.scanned import ScannedLog, ScanReport
from replay.log.topics import CAMERA_INFO_TOPIC

__all__ = ["MAGIC", "Decode", "LogMessage", "LogReader", "ScanReport", "TopicInfo", "check_file"]

Decode = Literal["value", "ros", "raw"]


class LogMessage(NamedTuple):
    """One message: its topic, log time (ns), type, and value (plain, ROS object or CDR bytes)."""

    topic: str
    log_time_ns: int
    msgtype: str
    value: Any


class LogReader:
    """Reads one log. A context manager; iteration streams, one chunk in memory at a time.

    Usage::

        with LogReader("session.mcap", required_topics=["/camera/color/image_raw"]) as log:
            cam = log.camera()
            for m in log.messages(["/camera/color/image_raw", "/camera/depth/image_raw"],
                                  start_ns=0, end_ns=10**10):
                m.topic, m.log_time_ns, m.value   # value: numpy (H,W,3) uint8, ...
    """

    def __init__(self, path: str | os.PathLike[str], *, required_topics: Iterable[str] = (),
                 validate_crcs: bool = True, warn: bool = True) -> None:
        """Open a log and check it.

        Args:
            path: the MCAP file.
            required_topics: topics the caller cannot do without.
            validate_crcs: check every chunk's CRC as it is read.
            warn: warn (IncompleteLogWarning) when the file has no summary.

        Raises:
            LogError: missing file or directory. NotMcapError: empty or not MCAP.
            ProfileError: not profile ros2. MissingTopicsError: a required topic is absent.
            CorruptLogError: the header or summary does not parse.
        """
        self.path = check_file(path)
        self.validate_crcs = validate_crcs
        self._f = BoundedFile(open(self.path, "rb"))
        try:
            self.header = self._read_header()
            if self.header.profile != T.PROFILE:
                raise ProfileError(f"{self.path}: MCAP profile is {self.header.profile!r}, "
                                   f"expected {T.PROFILE!r} (ROS 2 messages)")
            # a complete file's channels are checked here, an unfinished file's as it is scanned
            self._indexed = IndexedLog.open(self._f, self.path, validate_crcs)
            self._scanned = ScannedLog(self._f, self.path, validate_crcs)
            if self._indexed is None and warn:
                warnings.warn(f"{self.path}: no summary (unfinished recording?); "
                              "reading by linear scan", IncompleteLogWarning, stacklevel=2)
            missing = [t for t in required_topics if t not in self.topics]
            if missing:
                raise MissingTopicsError(f"{self.path}: missing required topic(s) "
                                         f"{', '.join(missing)}; has {', '.join(sorted(self.topics)) or 'none'}")
        except BaseException:
            self._f.close()
            raise

    # --- opening ---------------------------------------------------------------------

    def _read_header(self) -> Header:
        self._f.seek(0)
        try:
            rec = next(StreamReader(self._f.io(), record_size_limit=1 << 20).records)
        except (StopIteration, *PARSE_ERRORS) as err:
            raise CorruptLogError(f"{self.path}: the MCAP header does not parse") from err
        if not isinstance(rec, Header):
            raise CorruptLogError(f"{self.path}: the file does not start with an MCAP header")
        return rec

    @property
    def complete(self) -> bool:
        """True when the file has a summary (it was closed properly)."""
        return self._indexed is not None

    # --- linear scan -----------------------------------------------------------------

    def records(self, report: ScanReport | None = None, *, skip_corrupt: bool = False,
                decompress: bool = True) -> Iterator[Any]:
        """Every Schema, Channel, Message, Metadata and Attachment record, in file order,
        whether or not the file is complete (:meth:`ScannedLog.records`)."""
        return self._scanned.records(report, skip_corrupt=skip_corrupt, decompress=decompress)

    def scan(self, *, skip_corrupt: bool = False) -> ScanReport:
        """Read the whole file once, checking every chunk; what it holds and where it ends.

        Raises:
            CorruptLogError: a chunk fails its CRC or does not decompress (unless skip_corrupt).
        """
        return self._scanned.scan(skip_corrupt=skip_corrupt)

    # --- what the log holds ----------------------------------------------------------

    @property
    def topics(self) -> dict[str, TopicInfo]:
        """Topic → (message type, message count)."""
        if self._indexed is None:
            return dict(self._scanned.summary().topics)
        return self._indexed.topics()

    def _times(self) -> tuple[int, int]:
        times = self._indexed.times() if self._indexed is not None else None
        if times is None:
            scan = self._scanned.summary()
            times = (scan.start_ns or 0, scan.end_ns or 0)
        return times

    @property
    def start_ns(self) -> int:
        """Log time of the first message (0 for an empty log)."""
        return self._times()[0]

    @property
    def end_ns(self) -> int:
        """Log time of the last message (0 for an empty log)."""
        return self._times()[1]

    @property
    def duration_s(self) -> float:
        """Seconds between the first and the last message."""
        return (self.end_ns - self.start_ns) / 1e9

    def metadata(self) -> dict[str, dict[str, str]]:
        """Metadata records by name (the last record of a name wins)."""
        return (self._indexed or self._scanned).metadata()

    def attachments(self) -> dict[str, Attachment]:
        """Attachments by name (``.media_type``, ``.data``)."""
        return (self._indexed or self._scanned).attachments()

    # --- messages --------------------------------------------------------------------

    def messages(self, topics: str | Iterable[str] | None = None, *, start_ns: int | None = None,
                 end_ns: int | None = None, decode: Decode = "value") -> Iterator[LogMessage]:
        """Messages in log-time order, optionally of some topics within ``[start_ns, end_ns)``.

        Args:
            topics: a topic, several, or None for all.
            start_ns: first log time included.
            end_ns: first log time excluded.
            decode: "value" (plain values: numpy images, PinholeCamera, ...),
                "ros" (rosbags message objects) or "raw" (CDR bytes).

        Raises:
            CorruptLogError: a chunk fails its CRC or does not parse.
        """
        wanted = {topics} if isinstance(topics, str) else (set(topics) if topics is not None else None)
        store = T.typestore()
        types: dict[int, str] = {}

        def convert(ch: Channel, log_time: int, data: bytes) -> LogMessage:
            msgtype = types.get(ch.schema_id, "")
            if decode == "raw":
                value: Any = data
            else:
                try:
                    # in "value" a codec meets the damage too (a grid of width 0)
                    value = value_from_cdr(data, msgtype) if decode == "value" else \
                        store.deserialize_cdr(data, msgtype)
                except Exception as err:  # rosbags raises bare errors on bad bytes
                    raise CorruptLogError(f"{self.path}: a {msgtype} message on {ch.topic} at "
                                          f"{log_time} ns does not decode") from err
            return LogMessage(ch.topic, log_time, msgtype, value)

        if self._indexed is not None:
            types.update(self._indexed.schema_names)
            found: Iterator[tuple[Channel, int, bytes]] = self._indexed.messages(wanted, start_ns, end_ns)
        else:
            found = self._scanned.messages(wanted, start_ns, end_ns, types)
        for ch, log_time, data in found:
            yield convert(ch, log_time, data)

    def first(self, topic: str, decode: Decode = "value") -> Any:
        """The value of the first message on ``topic``.

        Raises:
            MissingTopicsError: the topic has no message.
        """
        for m in self.messages(topic, decode=decode):
            return m.value
        raise MissingTopicsError(f"{self.path}: no message on {topic}")

    def camera(self, topic: str = CAMERA_INFO_TOPIC) -> PinholeCamera:
        """The camera model of the log (its first CameraInfo)."""
        return self.first(topic)

    # --- closing ---------------------------------------------------------------------

    def close(self) -> None:
        """Close the file."""
        self._f.close()

    def __enter__(self) -> LogReader:
        return self

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        self.close()
