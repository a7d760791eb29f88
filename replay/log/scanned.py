"""A log without a summary (a recording that was killed), read by a linear scan: every
complete record is read in file order, and the torn tail ends the read."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Iterator

from mcap.exceptions import EndOfFile
from mcap.records import Attachment, Channel, Chunk, Message, Metadata, Schema
from mcap.stream_reader import StreamReader, breakup_chunk

from replay.log.chunks import RECORD_PREFIX
from replay.log.errors import CorruptLogError
from replay.log.mcapfile import PARSE_ERRORS, BoundedFile, TopicInfo, check_encodings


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


class ScannedLog:
    """The records of a file in the order they were written, whatever its tail."""

    def __init__(self, f: BoundedFile, path: Path, validate_crcs: bool) -> None:
        self._f, self.path, self.validate_crcs = f, path, validate_crcs
        self._scan: ScanReport | None = None

    def records(self, report: ScanReport | None = None, *, skip_corrupt: bool = False,
                decompress: bool = True) -> Iterator[Any]:
        """Every Schema, Channel, Message, Metadata and Attachment record, in file order
        (Chunk records themselves where not ``decompress``).

        A torn tail ends the iteration (recorded in ``report``); a corrupt chunk
        raises CorruptLogError, or is skipped when ``skip_corrupt``.
        """
        self._f.seek(0)
        records = StreamReader(self._f.io(), emit_chunks=True, record_size_limit=1 << 32).records
        while True:
            offset = self._f.tell()
            try:
                rec = next(records)
            except StopIteration:
                return
            except EndOfFile:
                self._torn(report, offset)
                return
            except PARSE_ERRORS as err:
                if self._runs_past_end(offset):   # the record is cut by the end of the file: a torn tail
                    self._torn(report, offset)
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
                except PARSE_ERRORS as err:
                    if skip_corrupt:
                        if report is not None:
                            report.skipped_chunks.append(offset)
                        continue
                    what = "CRC failure" if "crc" in str(err).lower() else "cannot decompress"
                    raise CorruptLogError(f"{self.path}: {what} in the chunk at byte {offset}") from err
                yield from inner
            elif isinstance(rec, (Schema, Channel, Message, Metadata, Attachment)):
                yield rec

    def _torn(self, report: ScanReport | None, offset: int) -> None:
        if report is not None:
            report.truncated_at = offset
            report.bytes_lost = self._f.size - offset

    def _runs_past_end(self, offset: int) -> bool:
        """Whether the record at ``offset`` says it is longer than what the file has left
        (mcap's parser raises a struct error, not EndOfFile, for some of those cuts)."""
        self._f.seek(offset)
        head = self._f.read(RECORD_PREFIX.size)
        if len(head) < RECORD_PREFIX.size:
            return True
        _, length = RECORD_PREFIX.unpack(head)
        return offset + RECORD_PREFIX.size + length > self._f.size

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
                check_encodings(self.path, [rec])
                channels[rec.id] = rec
            elif isinstance(rec, Schema):
                schemas[rec.id] = rec
        for cid, ch in channels.items():
            schema = schemas.get(ch.schema_id)
            report.topics[ch.topic] = TopicInfo(schema.name if schema else "", counts.get(cid, 0))
        return report

    def summary(self) -> ScanReport:
        """The scan of the whole file, made once."""
        if self._scan is None:
            self._scan = self.scan()
        return self._scan

    def metadata(self) -> dict[str, dict[str, str]]:
        return {rec.name: dict(rec.metadata) for rec in self.records(decompress=False) if isinstance(rec, Metadata)}

    def attachments(self) -> dict[str, Attachment]:
        return {rec.name: rec for rec in self.records(decompress=False) if isinstance(rec, Attachment)}

    def messages(self, wanted: set[str] | None, start_ns: int | None, end_ns: int | None,
                 schema_names: dict[int, str]) -> Iterator[tuple[Channel, int, bytes]]:
        """(channel, log time, data) of the wanted messages, in file order; ``schema_names``
        is filled in as the schemas are met."""
        channels: dict[int, Channel] = {}
        for rec in self.records():
            if isinstance(rec, Message):
                ch = channels.get(rec.channel_id)
                if ch is None or (wanted is not None and ch.topic not in wanted):
                    continue
                if (start_ns is not None and rec.log_time < start_ns) or \
                        (end_ns is not None and rec.log_time >= end_ns):
                    continue
                yield ch, rec.log_time, rec.data
            elif isinstance(rec, Channel):
                check_encodings(self.path, [rec])
                channels[rec.id] = rec
            elif isinstance(rec, Schema):
                schema_names[rec.id] = rec.name
