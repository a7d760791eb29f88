"""The messages of one MCAP chunk, parsed straight from its bytes.

An MCAP chunk record (opcode 0x06) is laid out as (MCAP spec, "Chunk")::

    opcode u8 | record length u64
    message_start_time u64 | message_end_time u64 | uncompressed_size u64 | uncompressed_crc u32
    compression: string (u32 length + UTF-8)
    records: bytes (u64 length + data, compressed as named)

and each record inside it as ``opcode u8 | length u64 | body``; a Message body
(opcode 0x05) is ``channel_id u16 | sequence u32 | log_time u64 | publish_time u64 | data``.

:func:`chunk_messages` returns what :func:`mcap.stream_reader.breakup_chunk` would, for
Message records only, as plain tuples and without building a record object per
message: reading a session's images is dominated by that per-message cost otherwise.
"""

from __future__ import annotations

import struct
import zlib
from typing import IO, Collection

import zstandard

CHUNK_OPCODE = 0x06
MESSAGE_OPCODE = 0x05
RECORD_PREFIX = struct.Struct("<BQ")                     # opcode, record length
_CHUNK_FIXED = struct.Struct("<QQQII")                   # start, end, uncompressed size, crc, compression length
_U64 = struct.Struct("<Q")
_MESSAGE_HEAD = struct.Struct("<HIQQ")                   # channel id, sequence, log time, publish time
COMPRESSIONS = ("", "zstd", "lz4")


class ChunkError(ValueError):
    """The bytes are not a whole, valid chunk (a bad length, CRC or compression)."""


class CrcError(ChunkError):
    """The chunk's records fail their CRC."""


def decompress(data: bytes, compression: str, size: int) -> bytes:
    """A chunk's records, uncompressed.

    Raises:
        ChunkError: an unknown compression, or data that does not decompress to ``size`` bytes.
    """
    try:
        if compression == "zstd":
            out = zstandard.decompress(data, size)
        elif compression == "lz4":
            import lz4.frame   # mcap's own dependency, for its lz4 chunks
            out = lz4.frame.decompress(data)
        elif compression == "":
            out = data
        else:
            raise ChunkError(f"unknown chunk compression {compression!r}")
    except (zstandard.ZstdError, RuntimeError) as err:
        raise ChunkError(f"the chunk does not decompress: {err}") from err
    if len(out) != size:
        raise ChunkError(f"the chunk decompresses to {len(out)} bytes, its header says {size}")
    return out


def chunk_messages(raw: bytes, *, channel_ids: Collection[int] | None = None, start_ns: int | None = None,
                   end_ns: int | None = None, validate_crc: bool = True) -> list[tuple[int, int, bytes]]:
    """(log time, channel id, data) of the Message records of one whole chunk record.

    Args:
        raw: the chunk record, opcode and length included.
        channel_ids: keep only these channels (None: all).
        start_ns: first log time kept. end_ns: first log time not kept.
        validate_crc: check the records' CRC (a CRC of 0 means none was written).

    Returns:
        The messages in the order the chunk holds them, sorted stably by log time where
        that order is not already log-time order (as mcap's reader yields them).

    Raises:
        CrcError: the CRC does not match. ChunkError: anything else malformed.
    """
    if len(raw) < RECORD_PREFIX.size + _CHUNK_FIXED.size or raw[0] != CHUNK_OPCODE:
        raise ChunkError("not a chunk record")
    (length,) = _U64.unpack_from(raw, 1)
    if RECORD_PREFIX.size + length != len(raw):
        raise ChunkError(f"the chunk record says {length} bytes, {len(raw) - RECORD_PREFIX.size} are there")
    _, _, usize, crc, clen = _CHUNK_FIXED.unpack_from(raw, RECORD_PREFIX.size)
    off = RECORD_PREFIX.size + _CHUNK_FIXED.size
    try:
        compression = raw[off:off + clen].decode()
    except UnicodeDecodeError as err:
        raise ChunkError("the chunk's compression name is not UTF-8") from err
    off += clen
    if off + _U64.size > len(raw):
        raise ChunkError("truncated chunk")
    (dlen,) = _U64.unpack_from(raw, off)
    data = raw[off + _U64.size:off + _U64.size + dlen]
    if len(data) != dlen:
        raise ChunkError("truncated chunk")
    data = decompress(data, compression, usize)
    if validate_crc and crc != 0 and zlib.crc32(data) != crc:
        raise CrcError("CRC failure in a chunk")
    lo = -1 if start_ns is None else start_ns
    hi = 1 << 64 if end_ns is None else end_ns
    ids = None if channel_ids is None else frozenset(channel_ids)
    unpack_head, unpack_u64 = _MESSAGE_HEAD.unpack_from, _U64.unpack_from
    head, prefix = _MESSAGE_HEAD.size, RECORD_PREFIX.size
    out: list[tuple[int, int, bytes]] = []
    pos, n, ordered, last = 0, len(data), True, -1
    try:
        while pos < n:
            op = data[pos]
            (ln,) = unpack_u64(data, pos + 1)
            body, pos = pos + prefix, pos + prefix + ln
            if pos > n:
                raise ChunkError("truncated record in a chunk")
            if op != MESSAGE_OPCODE:      # schemas and channels: the summary has them too
                continue
            cid, _, t, _ = unpack_head(data, body)
            if (ids is not None and cid not in ids) or not lo <= t < hi:
                continue
            ordered = ordered and t >= last
            last = t
            out.append((t, cid, data[body + head:pos]))
    except struct.error as err:
        raise ChunkError("truncated record in a chunk") from err
    if not ordered:
        out.sort(key=lambda m: m[0])
    return out


def read_chunk(f: IO[bytes], offset: int, length: int) -> bytes:
    """The chunk record at ``offset`` (its index's ``chunk_start_offset`` and ``chunk_length``).

    Raises:
        ChunkError: the file holds no whole record there.
    """
    f.seek(offset)
    raw = f.read(length)
    if len(raw) != length:
        raise ChunkError("the chunk index points past the end of the file")
    return raw
