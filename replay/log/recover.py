"""Recovery: a complete, indexed log from an unfinished one, and what was lost."""

from __future__ import annotations

import os
import struct
from contextlib import contextmanager
from dataclasses import dataclass
from typing import Iterator

from mcap.records import Attachment, Channel, Message, Metadata, Schema

from replay.log import types as T
from replay.log.errors import LogError
from replay.log.output import atomic_output, check_output
from replay.log.reader import LogReader
from replay.log.writer import LogWriter


@dataclass
class RecoveryReport:
    """What :func:`recover` kept and what it could not."""

    was_complete: bool
    messages: int
    start_ns: int
    end_ns: int
    bytes_lost: int             # the torn tail of the input
    lost_from_ns: int | None    # log-time span of the torn chunk, where its header survived
    lost_to_ns: int | None
    skipped_chunks: int         # corrupt chunks left out (only with skip_corrupt)

    def describe(self) -> str:
        """One or two lines for a person."""
        kept = (f"kept {self.messages} messages, {self.start_ns / 1e9:.3f}–{self.end_ns / 1e9:.3f} s")
        if self.was_complete and not self.skipped_chunks:
            return f"{kept}; the input was complete, nothing lost"
        lost = []
        if self.bytes_lost:
            span = ""
            if self.lost_from_ns is not None and self.lost_to_ns is not None:
                span = f" (messages from {self.lost_from_ns / 1e9:.3f} to {self.lost_to_ns / 1e9:.3f} s)"
            lost.append(f"the unfinished tail, {self.bytes_lost} bytes{span}")
        elif not self.was_complete:
            lost.append("only the summary (every chunk was complete)")
        if self.skipped_chunks:
            lost.append(f"{self.skipped_chunks} corrupt chunk(s)")
        return f"{kept}; lost {' and '.join(lost)}"


def _torn_chunk_span(path: str | os.PathLike[str], offset: int) -> tuple[int, int] | None:
    """(start, end) log times from the header of the record torn at ``offset``, if a chunk."""
    with open(path, "rb") as f:
        f.seek(offset)
        head = f.read(1 + 8 + 16)
    if len(head) < 25 or head[0] != 0x06:  # opcode CHUNK
        return None
    return struct.unpack_from("<QQ", head, 9)


@contextmanager
def _writing(out: str | os.PathLike[str]) -> Iterator[None]:
    """A failed write (a full disk) as a LogError that names the output."""
    try:
        yield
    except OSError as err:
        raise LogError(f"cannot write {out}: {err.strerror or err}") from err


def recover(path: str | os.PathLike[str], out: str | os.PathLike[str], *, force: bool = False,
            skip_corrupt: bool = False) -> RecoveryReport:
    """Copy every complete record of ``path`` into a new, complete log at ``out``.

    Messages keep their bytes, channels and times; metadata and attachments are
    copied; a fresh summary and rosbag2 record are written.

    Raises:
        LogError: unreadable input, an existing output without ``force``,
            or a corrupt chunk (unless ``skip_corrupt``).
    """
    check_output(out, force, kind="log", inputs=[path])  # refused before the input is read
    with LogReader(path, warn=False) as reader:
        complete = reader.complete
        from replay.log.reader import ScanReport
        report = ScanReport()
        n, start, end = 0, None, 0
        with atomic_output(out, force, kind="log", inputs=[path]) as tmp, _writing(out):
            with LogWriter(tmp) as w:
                schemas: dict[int, Schema] = {}
                topics: dict[int, str] = {}
                for rec in reader.records(report, skip_corrupt=skip_corrupt):
                    if isinstance(rec, Message):
                        topic = topics.get(rec.channel_id)
                        if topic is None:
                            continue
                        w.write_raw(topic, rec.data, rec.log_time)
                        n += 1
                        start = rec.log_time if start is None else start
                        end = rec.log_time
                    elif isinstance(rec, Schema):
                        schemas[rec.id] = rec
                    elif isinstance(rec, Channel):
                        s = schemas.get(rec.schema_id)
                        msgtype = s.name if s else ""
                        w.register(rec.topic, msgtype,
                                   schema=(s.encoding, s.data) if s else (T.SCHEMA_ENCODING, b""),
                                   channel_metadata=rec.metadata)
                        topics[rec.id] = rec.topic
                    elif isinstance(rec, Metadata) and rec.name != "rosbag2":
                        w.add_metadata(rec.name, rec.metadata)
                    elif isinstance(rec, Attachment):
                        w.add_attachment(rec.name, rec.media_type, rec.data, rec.log_time)
    span = _torn_chunk_span(path, report.truncated_at) if report.truncated_at is not None else None
    return RecoveryReport(complete, n, start or 0, end, report.bytes_lost,
                          span[0] if span else None, span[1] if span else None,
                          len(report.skipped_chunks))
