"""LogReader: typed, streaming reads of a session log, complete or not.

A complete file (one with a summary) is read through its chunk index, one chunk
in memory at a time. A file without a summary (a recording that was killed) is
read by a linear scan: every complete chunk is yielded, the torn tail is
skipped, and an :class:`IncompleteLogWarning` says so.
"""

from __future__ import annotations

import io
import os
import struct
import warnings
import zlib
from dataclasses import dataclass, field
from pathlib import Path
from types import TracebackType
from typing import Any, BinaryIO, Iterable, Iterator, Literal, NamedTuple

import zstandard
from mcap.exceptions import EndOfFile, McapError
from mcap.reader import SeekingReader
from mcap.records import Attachment, Channel, Chunk, ChunkIndex, Footer, Header, Message, Metadata, Schema
from mcap.stream_reader import StreamReader, breakup_chunk

from replay.camera import PinholeCamera
from replay.log import types as T
from replay.log.errors import (CorruptLogError, IncompleteLogWarning, LogError, MissingTopicsError,
                               NotMcapError, ProfileError)
from replay.log.fastcdr import value_from_cdr
from replay.log.topics import CAMERA_INFO_TOPIC

MAGIC = b"\x89MCAP0\r\n"
_FOOTER_RECORD = 1 + 8 + 20
# What a damaged file makes the mcap parsers raise.
_PARSE_ERRORS = (McapError, ValueError, struct.error, zstandard.ZstdError, IndexError, KeyError,
                 UnicodeDecodeError, RuntimeError, OverflowError)

Decode = Literal["value", "ros", "raw"]


class TopicInfo(NamedTuple):
    """A topic of a log: its message type and how many messages it holds."""

    msgtype: str
    count: int


class LogMessage(NamedTuple):
    """One message: its topic, log time (ns), type, and value (plain, ROS object or CDR bytes)."""

    topic: str
    log_time_ns: int
    msgtype: str
    value: Any


@dataclass
class ScanReport:
    """What a linear scan of a whole file found."""

    topics: dict[str, TopicInfo] = field(default_factory=dict)
    start_ns: int | None = None
    end_ns: int | None = None
    chunks: int = 0
    truncated_at: int | None = None   # byte offset of the first incomplete record
    bytes_lost: int = 0               # bytes after it
    skipped_chunks: list[int] = field(default_factory=list)  # offsets of corrupt chunks skipped


def check_file(path: str | os.PathLike[str]) -> Path:
    """The path of an existing, non-empty MCAP file.

    Raises:
        LogError: missing or a directory. NotMcapError: empty or not MCAP.
    """
    p = Path(path)
    if not p.exists():
        raise LogError(f"{p}: no such file")
    if p.is_dir():
        raise LogError(f"{p}: is a directory, not a log file")
    try:
        with open(p, "rb") as f:
            head = f.read(len(MAGIC))
    except OSError as err:
        raise LogError(f"{p}: cannot read: {err.strerror}") from err
    if not head:
        raise NotMcapError(f"{p}: empty file, not an MCAP log")
    if head != MAGIC:
        raise NotMcapError(f"{p}: not an MCAP file (bad magic bytes)")
    return p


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
        self._f: BinaryIO = _Bounded(open(self.path, "rb"))
        self._scan: ScanReport | None = None
        try:
            self.header = self._read_header()
            if self.header.profile != T.PROFILE:
                raise ProfileError(f"{self.path}: MCAP profile is {self.header.profile!r}, "
                                   f"expected {T.PROFILE!r} (ROS 2 messages)")
            self._summary = self._read_summary()
            if self._summary is None and warn:
                warnings.warn(f"{self.path}: no summary (unfinished recording?); "
                              "reading by linear scan", IncompleteLogWarning, stacklevel=2)
            if self._summary is not None:  # an unfinished file is checked as it is scanned
                self._check_encodings(self._summary.channels.values())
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
            rec = next(StreamReader(self._f, record_size_limit=1 << 20).records)
        except (StopIteration, *_PARSE_ERRORS) as err:
            raise CorruptLogError(f"{self.path}: the MCAP header does not parse") from err
        if not isinstance(rec, Header):
            raise CorruptLogError(f"{self.path}: the file does not start with an MCAP header")
        return rec

    def _read_summary(self) -> Any:
        """The summary section, or None where the file has none (or no footer)."""
        size = self.path.stat().st_size
        if size < len(MAGIC) * 2 + _FOOTER_RECORD:
            return None
        self._f.seek(size - len(MAGIC))
        if self._f.read(len(MAGIC)) != MAGIC:
            return None
        self._f.seek(size - len(MAGIC) - _FOOTER_RECORD)
        tail = self._f.read(_FOOTER_RECORD)
        if tail[0] != 0x02:
            return None
        try:
            self._f.seek(0)
            summary = SeekingReader(self._f, validate_crcs=self.validate_crcs).get_summary()
        except _PARSE_ERRORS as err:
            raise CorruptLogError(f"{self.path}: the summary section is corrupt") from err
        if summary is None:
            return None
        footer = Footer.read(_Stream(tail[9:]))
        if self.validate_crcs and footer.summary_crc:
            self._f.seek(footer.summary_start)
            body = self._f.read(size - len(MAGIC) - footer.summary_start - 4)
            if zlib.crc32(body) != footer.summary_crc:
                raise CorruptLogError(f"{self.path}: CRC failure in the summary section")
        return summary

    def _check_encodings(self, channels: Iterable[Channel]) -> None:
        for ch in channels:
            if ch.message_encoding != T.MESSAGE_ENCODING:
                raise ProfileError(f"{self.path}: topic {ch.topic} has message encoding "
                                   f"{ch.message_encoding!r}, expected 'cdr'")

    @property
    def complete(self) -> bool:
        """True when the file has a summary (it was closed properly)."""
        return self._summary is not None

    # --- linear scan -----------------------------------------------------------------

    def records(self, report: ScanReport | None = None, *, skip_corrupt: bool = False,
                 decompress: bool = True) -> Iterator[Any]:
        """Every Schema, Channel, Message, Metadata and Attachment record, in file order.

        A torn tail ends the iteration (recorded in ``report``); a corrupt chunk
        raises CorruptLogError, or is skipped when ``skip_corrupt``.
        """
        self._f.seek(0)
        stream = StreamReader(self._f, emit_chunks=True, record_size_limit=1 << 32)
        records = stream.records
        while True:
            offset = self._f.tell()
            try:
                rec = next(records)
            except StopIteration:
                return
            except EndOfFile:
                if report is not None:
                    report.truncated_at = offset
                    report.bytes_lost = self.path.stat().st_size - offset
                return
            except _PARSE_ERRORS as err:
                if self._runs_past_end(offset):   # the record is cut by the end of the file: a torn tail
                    if report is not None:
                        report.truncated_at = offset
                        report.bytes_lost = self.path.stat().st_size - offset
                    return
                raise CorruptLogError(f"{self.path}: corrupt record at byte {offset}") from err
            if isinstance(rec, Chunk):
                if report is not None:
                    report.chunks += 1
                if not decompress:
                    yield rec
                    continue
                try:
                    inner = breakup_chunk(rec, validate_crc=self.validate_crcs)
                except _PARSE_ERRORS as err:
                    if skip_corrupt:
                        if report is not None:
                            report.skipped_chunks.append(offset)
                        continue
                    what = "CRC failure" if "crc" in str(err).lower() else "cannot decompress"
                    raise CorruptLogError(f"{self.path}: {what} in the chunk at byte {offset}") from err
                yield from inner
            elif isinstance(rec, (Schema, Channel, Message, Metadata, Attachment)):
                yield rec

    def _runs_past_end(self, offset: int) -> bool:
        """Whether the record at ``offset`` says it is longer than what the file has left
        (mcap's parser raises a struct error, not EndOfFile, for some of those cuts)."""
        size = self.path.stat().st_size
        self._f.seek(offset)
        head = self._f.read(9)
        if len(head) < 9:
            return True
        return offset + 9 + int.from_bytes(head[1:9], "little") > size

    def scan(self, *, skip_corrupt: bool = False) -> ScanReport:
        """Read the whole file once, checking every chunk; what it holds and where it ends.

        Raises:
            CorruptLogError: a chunk fails its CRC or does not decompress (unless skip_corrupt).
        """
        report = ScanReport()
        channels: dict[int, Channel] = {}
        schemas: dict[int, Schema] = {}
        counts: dict[int, int] = {}
        for rec in self.records(report, skip_corrupt=skip_corrupt):
            if isinstance(rec, Message):
                counts[rec.channel_id] = counts.get(rec.channel_id, 0) + 1
                if report.start_ns is None or rec.log_time < report.start_ns:
                    report.start_ns = rec.log_time
                if report.end_ns is None or rec.log_time > report.end_ns:
                    report.end_ns = rec.log_time
            elif isinstance(rec, Channel):
                self._check_encodings([rec])
                channels[rec.id] = rec
            elif isinstance(rec, Schema):
                schemas[rec.id] = rec
        for cid, ch in channels.items():
            schema = schemas.get(ch.schema_id)
            report.topics[ch.topic] = TopicInfo(schema.name if schema else "", counts.get(cid, 0))
        return report

    def _ensure_scan(self) -> ScanReport:
        if self._scan is None:
            self._scan = self.scan()
        return self._scan

    # --- what the log holds ----------------------------------------------------------

    @property
    def topics(self) -> dict[str, TopicInfo]:
        """Topic → (message type, message count)."""
        if self._summary is None:
            return dict(self._ensure_scan().topics)
        s = self._summary
        counts = s.statistics.channel_message_counts if s.statistics else {}
        out = {}
        for cid, ch in s.channels.items():
            schema = s.schemas.get(ch.schema_id)
            out[ch.topic] = TopicInfo(schema.name if schema else "", counts.get(cid, 0))
        return out

    @property
    def start_ns(self) -> int:
        """Log time of the first message (0 for an empty log)."""
        if self._summary is not None and self._summary.statistics:
            return self._summary.statistics.message_start_time
        return self._ensure_scan().start_ns or 0

    @property
    def end_ns(self) -> int:
        """Log time of the last message (0 for an empty log)."""
        if self._summary is not None and self._summary.statistics:
            return self._summary.statistics.message_end_time
        return self._ensure_scan().end_ns or 0

    @property
    def duration_s(self) -> float:
        """Seconds between the first and the last message."""
        return (self.end_ns - self.start_ns) / 1e9

    def metadata(self) -> dict[str, dict[str, str]]:
        """Metadata records by name (the last record of a name wins)."""
        out: dict[str, dict[str, str]] = {}
        try:
            if self._summary is not None:
                self._f.seek(0)
                for rec in SeekingReader(self._f).iter_metadata():
                    out[rec.name] = dict(rec.metadata)
                return out
        except _PARSE_ERRORS as err:
            raise CorruptLogError(f"{self.path}: a metadata record is corrupt") from err
        for rec in self.records(decompress=False):
            if isinstance(rec, Metadata):
                out[rec.name] = dict(rec.metadata)
        return out

    def attachments(self) -> dict[str, Attachment]:
        """Attachments by name (``.media_type``, ``.data``)."""
        out: dict[str, Attachment] = {}
        try:
            if self._summary is not None:
                self._f.seek(0)
                for rec in SeekingReader(self._f, validate_crcs=self.validate_crcs).iter_attachments():
                    out[rec.name] = rec
                return out
        except _PARSE_ERRORS as err:
            raise CorruptLogError(f"{self.path}: an attachment is corrupt") from err
        for rec in self.records(decompress=False):
            if isinstance(rec, Attachment):
                out[rec.name] = rec
        return out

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

        if self._summary is not None:
            types.update({sid: s.name for sid, s in self._summary.schemas.items()})
            chunks = self._sequential_chunks(wanted, start_ns, end_ns)
            if chunks is not None:
                for ch, log_time, data in self._chunk_messages(chunks, wanted, start_ns, end_ns):
                    yield convert(ch, log_time, data)
                return
            self._f.seek(0)
            reader = SeekingReader(self._f, validate_crcs=self.validate_crcs)
            reader._summary = self._summary
            it = reader.iter_messages(topics=wanted, starting_at=start_ns, ending_before=end_ns)
            while True:
                try:
                    _, ch, msg = next(it)
                except StopIteration:
                    return
                except _PARSE_ERRORS as err:
                    what = "CRC failure" if "crc" in str(err).lower() else "corrupt chunk"
                    raise CorruptLogError(f"{self.path}: {what} while reading messages") from err
                yield convert(ch, msg.log_time, msg.data)
        channels: dict[int, Channel] = {}
        for rec in self.records():
            if isinstance(rec, Message):
                ch = channels.get(rec.channel_id)
                if ch is None or (wanted is not None and ch.topic not in wanted):
                    continue
                if (start_ns is not None and rec.log_time < start_ns) or \
                        (end_ns is not None and rec.log_time >= end_ns):
                    continue
                yield convert(ch, rec.log_time, rec.data)
            elif isinstance(rec, Channel):
                self._check_encodings([rec])
                channels[rec.id] = rec
            elif isinstance(rec, Schema):
                types[rec.id] = rec.name

    def _sequential_chunks(self, wanted: set[str] | None, start_ns: int | None,
                           end_ns: int | None) -> list[ChunkIndex] | None:
        """The chunks to read, in file order, when file order is log-time order; else None.

        That holds when each chunk's messages start no earlier than the previous chunk's
        end (the recorder writes so: a chunk closes only where log time advances) and
        the compression is zstd or none.  Then the chunks are read one after another
        with the records parsed straight from the bytes, which is what
        :class:`mcap.reader.SeekingReader` yields, without its per-message heap.  Any
        other file (chunks that overlap in time, lz4) goes through the mcap reader.
        """
        s = self._summary
        chunks = sorted(s.chunk_indexes, key=lambda c: c.chunk_start_offset)
        for a, b in zip(chunks, chunks[1:]):
            if b.message_start_time < a.message_end_time:
                return None
        if any(c.compression not in ("zstd", "") for c in chunks):
            return None
        ids = None if wanted is None else {cid for cid, ch in s.channels.items() if ch.topic in wanted}
        return [c for c in chunks
                if not (start_ns is not None and c.message_end_time < start_ns)
                and not (end_ns is not None and c.message_start_time >= end_ns)
                and (ids is None or not c.message_index_offsets or not ids.isdisjoint(c.message_index_offsets))]

    def _chunk_messages(self, chunks: list[ChunkIndex], wanted: set[str] | None, start_ns: int | None,
                        end_ns: int | None) -> Iterator[tuple[Channel, int, bytes]]:
        """(channel, log time, data) of the wanted messages of ``chunks``, in log-time order
        (a chunk whose own records are out of order is sorted, stably, as mcap does)."""
        channels = self._summary.channels
        lo = -1 if start_ns is None else start_ns
        hi = 1 << 64 if end_ns is None else end_ns
        unpack_msg = struct.Struct("<HIQQ").unpack_from
        unpack_u64 = struct.Struct("<Q").unpack_from
        for ci in chunks:
            try:
                self._f.seek(ci.chunk_start_offset)
                raw = self._f.read(ci.chunk_length)
                if len(raw) != ci.chunk_length or raw[0] != 0x06:
                    raise ValueError("chunk index points at no chunk")
                _, _, usize, crc, clen = struct.unpack_from("<QQQII", raw, 9)
                off = 41 + clen
                compression = raw[41:off].decode()
                (dlen,) = unpack_u64(raw, off)
                data = raw[off + 8:off + 8 + dlen]
                if len(data) != dlen:
                    raise ValueError("truncated chunk")
                if compression == "zstd":
                    data = zstandard.decompress(data, usize)
                if self.validate_crcs and crc != 0 and zlib.crc32(data) != crc:
                    raise CorruptLogError(f"{self.path}: CRC failure while reading messages")
                out: list[tuple[int, int, bytes]] = []
                pos, n, ordered, last = 0, len(data), True, -1
                while pos < n:
                    op = data[pos]
                    (ln,) = unpack_u64(data, pos + 1)
                    body, pos = pos + 9, pos + 9 + ln
                    if pos > n:
                        raise ValueError("truncated record in chunk")
                    if op != 0x05:          # schemas and channels are in the summary too
                        continue
                    cid, _, t, _ = unpack_msg(data, body)
                    ch = channels[cid]
                    if (wanted is not None and ch.topic not in wanted) or not lo <= t < hi:
                        continue
                    ordered = ordered and t >= last
                    last = t
                    out.append((t, cid, data[body + 22:pos]))
            except CorruptLogError:
                raise
            except _PARSE_ERRORS as err:
                raise CorruptLogError(f"{self.path}: corrupt chunk while reading messages") from err
            if not ordered:
                out.sort(key=lambda m: m[0])
            for t, cid, payload in out:
                yield channels[cid], t, payload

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


class _Bounded:
    """A file whose ``read(n)`` never asks for more than the bytes left in it.

    mcap reads a length field and then ``read(length)``; a damaged length (2**40)
    would make the buffered reader allocate that much before finding the file
    short. Clamped, the read comes back short and mcap says EndOfFile.
    """

    def __init__(self, f: BinaryIO) -> None:
        self._f = f
        self._size = os.fstat(f.fileno()).st_size

    def read(self, n: int | None = -1) -> bytes:
        if n is None or n < 0:
            return self._f.read()
        return self._f.read(max(0, min(n, self._size - self._f.tell())))

    def seek(self, offset: int, whence: int = 0) -> int:
        # a damaged index offset (2**63) fails here as a parse error, not as EINVAL
        if whence == 0 and not 0 <= offset <= self._size:
            raise ValueError(f"offset {offset} is outside the file ({self._size} bytes)")
        return self._f.seek(offset, whence)

    def __getattr__(self, name: str) -> Any:
        return getattr(self._f, name)


class _Stream:
    """The least of mcap's ReadDataStream that ``Footer.read`` needs, over bytes."""

    def __init__(self, data: bytes) -> None:
        self._b = io.BytesIO(data)

    def read4(self) -> int:
        return struct.unpack("<I", self._b.read(4))[0]

    def read8(self) -> int:
        return struct.unpack("<Q", self._b.read(8))[0]
