"""A complete log, read through its summary: topics and times from the statistics, and
messages chunk by chunk through the chunk index, one chunk in memory at a time."""

from __future__ import annotations

import struct
import zlib
from pathlib import Path
from typing import Iterator

from mcap.reader import SeekingReader
from mcap.records import Attachment, Channel, ChunkIndex
from mcap.summary import Summary

from replay.log.chunks import CrcError, chunk_messages, read_chunk
from replay.log.errors import CorruptLogError
from replay.log.mcapfile import MAGIC, PARSE_ERRORS, BoundedFile, TopicInfo, check_encodings

FOOTER_OPCODE = 0x02
_FOOTER = struct.Struct("<BQQQI")   # opcode, length, summary_start, summary_offset_start, summary_crc


def _chunks_in_log_time_order(summary: Summary) -> list[ChunkIndex] | None:
    """The chunks in file order, where file order is log-time order; else None.

    That holds when each chunk's messages start no earlier than the previous chunk's end:
    the recorder writes so, since a chunk closes only where log time advances.
    """
    chunks = sorted(summary.chunk_indexes, key=lambda c: c.chunk_start_offset)
    for a, b in zip(chunks, chunks[1:]):
        if b.message_start_time < a.message_end_time:
            return None
    return chunks


class IndexedLog:
    """The summary and chunk index of a complete log, and what they let it read."""

    def __init__(self, f: BoundedFile, path: Path, reader: SeekingReader, summary: Summary,
                 validate_crcs: bool) -> None:
        self._f, self.path, self._reader, self.summary = f, path, reader, summary
        self.validate_crcs = validate_crcs
        self.schema_names = {sid: s.name for sid, s in summary.schemas.items()}
        check_encodings(path, summary.channels.values())

    @classmethod
    def open(cls, f: BoundedFile, path: Path, validate_crcs: bool) -> IndexedLog | None:
        """The file's summary, or None where it has none (no footer, or a footer without one).

        Raises:
            CorruptLogError: the summary does not parse, or fails its CRC.
        """
        size = f.size
        if size < len(MAGIC) * 2 + _FOOTER.size:
            return None
        f.seek(size - len(MAGIC))
        if f.read(len(MAGIC)) != MAGIC:
            return None
        f.seek(size - len(MAGIC) - _FOOTER.size)
        op, _, summary_start, _, summary_crc = _FOOTER.unpack(f.read(_FOOTER.size))
        if op != FOOTER_OPCODE:
            return None
        try:
            f.seek(0)
            reader = SeekingReader(f.io(), validate_crcs=validate_crcs)
            summary = reader.get_summary()
        except PARSE_ERRORS as err:
            raise CorruptLogError(f"{path}: the summary section is corrupt") from err
        if summary is None:
            return None
        if validate_crcs and summary_crc:
            f.seek(summary_start)
            body = f.read(size - len(MAGIC) - summary_start - 4)
            if zlib.crc32(body) != summary_crc:
                raise CorruptLogError(f"{path}: CRC failure in the summary section")
        return cls(f, path, reader, summary, validate_crcs)

    def topics(self) -> dict[str, TopicInfo]:
        """Topic → (message type, message count)."""
        s = self.summary
        counts = s.statistics.channel_message_counts if s.statistics else {}
        return {ch.topic: TopicInfo(self.schema_names.get(ch.schema_id, ""), counts.get(cid, 0))
                for cid, ch in s.channels.items()}

    def times(self) -> tuple[int, int] | None:
        """(first, last) message log time, where the statistics give them."""
        st = self.summary.statistics
        return (st.message_start_time, st.message_end_time) if st else None

    def metadata(self) -> dict[str, dict[str, str]]:
        out: dict[str, dict[str, str]] = {}
        try:
            for rec in self._reader.iter_metadata():
                out[rec.name] = dict(rec.metadata)
        except PARSE_ERRORS as err:
            raise CorruptLogError(f"{self.path}: a metadata record is corrupt") from err
        return out

    def attachments(self) -> dict[str, Attachment]:
        out: dict[str, Attachment] = {}
        try:
            for rec in self._reader.iter_attachments():
                out[rec.name] = rec
        except PARSE_ERRORS as err:
            raise CorruptLogError(f"{self.path}: an attachment is corrupt") from err
        return out

    def messages(self, wanted: set[str] | None, start_ns: int | None,
                 end_ns: int | None) -> Iterator[tuple[Channel, int, bytes]]:
        """(channel, log time, data) of the wanted messages, in log-time order.

        Where file order is log-time order (every log this project writes), the chunks
        are parsed one after another straight from their bytes (:mod:`replay.log.chunks`):
        the messages :class:`mcap.reader.SeekingReader` yields, without its per-message
        heap. Chunks that overlap in time (other writers) go through mcap's reader.

        Raises:
            CorruptLogError: a chunk fails its CRC or does not parse.
        """
        chunks = _chunks_in_log_time_order(self.summary)
        if chunks is None:
            yield from self._merged(wanted, start_ns, end_ns)
            return
        channels = self.summary.channels
        ids = None if wanted is None else {cid for cid, ch in channels.items() if ch.topic in wanted}
        for ci in chunks:
            if (start_ns is not None and ci.message_end_time < start_ns) \
                    or (end_ns is not None and ci.message_start_time >= end_ns) \
                    or (ids is not None and ci.message_index_offsets and ids.isdisjoint(ci.message_index_offsets)):
                continue
            try:
                out = chunk_messages(read_chunk(self._f.io(), ci.chunk_start_offset, ci.chunk_length), channel_ids=ids,
                                     start_ns=start_ns, end_ns=end_ns, validate_crc=self.validate_crcs)
            except CrcError as err:
                raise CorruptLogError(f"{self.path}: CRC failure while reading messages") from err
            except PARSE_ERRORS as err:
                raise CorruptLogError(f"{self.path}: corrupt chunk while reading messages") from err
            for t, cid, payload in out:
                yield channels[cid], t, payload

    def _merged(self, wanted: set[str] | None, start_ns: int | None,
                end_ns: int | None) -> Iterator[tuple[Channel, int, bytes]]:
        self._f.seek(0)
        it = self._reader.iter_messages(topics=wanted, starting_at=start_ns, ending_before=end_ns)
        while True:
            try:
                _, ch, msg = next(it)
            except StopIteration:
                return
            except PARSE_ERRORS as err:
                what = "CRC failure" if "crc" in str(err).lower() else "corrupt chunk"
                raise CorruptLogError(f"{self.path}: {what} while reading messages") from err
            yield ch, msg.log_time, msg.data
