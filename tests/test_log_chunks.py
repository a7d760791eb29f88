"""The chunk parser the reader uses on complete logs, against mcap's own chunk reader."""

from __future__ import annotations

import struct
from pathlib import Path

import pytest
from mcap.data_stream import ReadDataStream
from mcap.reader import make_reader
from mcap.records import Chunk, Message
from mcap.stream_reader import breakup_chunk
from mcap.writer import Writer as McapWriter

from log_samples import write_sample
from replay.log import LogReader
from replay.log.chunks import ChunkError, CrcError, chunk_messages, read_chunk


def _chunks(path: Path) -> list[tuple[bytes, Chunk]]:
    """Every chunk record of a file: its raw bytes and mcap's parse of it."""
    with open(path, "rb") as f:
        reader = make_reader(f)
        out = []
        for ci in reader.get_summary().chunk_indexes:
            raw = read_chunk(f, ci.chunk_start_offset, ci.chunk_length)
            f.seek(ci.chunk_start_offset + 9)
            out.append((raw, Chunk.read(ReadDataStream(f))))
        return out


def _mcap(chunk: Chunk, ids=None, lo=None, hi=None) -> list[tuple[int, int, bytes]]:
    msgs = [(m.log_time, m.channel_id, bytes(m.data)) for m in breakup_chunk(chunk) if isinstance(m, Message)
            and (ids is None or m.channel_id in ids) and (lo is None or m.log_time >= lo)
            and (hi is None or m.log_time < hi)]
    return sorted(msgs, key=lambda m: m[0])


@pytest.mark.parametrize("compression", ["zstd", "lz4", "none"])
def test_a_chunk_parses_to_the_messages_mcap_reads_for_every_filter(tmp_path, compression):
    path = tmp_path / f"{compression}.mcap"
    write_sample(path, frames=30, compression=compression)
    chunks = _chunks(path)
    assert len(chunks) >= 3
    for raw, chunk in chunks:
        ids = {m.channel_id for m in breakup_chunk(chunk) if isinstance(m, Message)}
        some = set(sorted(ids)[:2])
        mid = (chunk.message_start_time + chunk.message_end_time) // 2
        for sel, lo, hi in [(None, None, None), (some, None, None), (None, mid, None), (some, None, mid),
                            (None, mid, mid)]:
            assert chunk_messages(raw, channel_ids=sel, start_ns=lo, end_ns=hi) == _mcap(chunk, sel, lo, hi)


def test_a_lz4_log_reads_the_same_messages_as_its_zstd_twin(tmp_path):
    write_sample(tmp_path / "z.mcap", frames=25, compression="zstd")
    write_sample(tmp_path / "l.mcap", frames=25, compression="lz4")

    def read(p):
        with LogReader(p) as log:
            return [(m.topic, m.log_time_ns, bytes(m.value)) for m in log.messages(decode="raw")]
    assert read(tmp_path / "l.mcap") == read(tmp_path / "z.mcap")


def test_messages_out_of_order_within_a_chunk_come_out_sorted_stably(tmp_path):
    path = tmp_path / "other.mcap"
    with open(path, "wb") as f:
        w = McapWriter(f, chunk_size=1 << 20)
        w.start(profile="ros2", library="another tool")
        sid = w.register_schema("std_msgs/msg/String", "ros2msg", b"string data")
        cid = w.register_channel("/chatter", "cdr", sid)
        for k, t in enumerate([30, 10, 20, 10]):
            w.add_message(cid, log_time=t, data=bytes([k]), publish_time=t)
        w.finish()
    ((raw, _),) = _chunks(path)
    assert [(t, d) for t, _, d in chunk_messages(raw)] == [(10, b"\x01"), (10, b"\x03"), (20, b"\x02"), (30, b"\x00")]


def test_a_damaged_chunk_is_an_error_never_wrong_messages(tmp_path):
    path = tmp_path / "s.mcap"
    write_sample(path, frames=10, compression="none")
    raw, chunk = _chunks(path)[0]
    n = len(raw)
    payload = n - 40   # inside the last message's data, in the uncompressed records
    flipped = raw[:payload] + bytes([raw[payload] ^ 0xFF]) + raw[payload + 1:]
    with pytest.raises(CrcError):
        chunk_messages(flipped)
    # without the CRC check the damage is data, and the parse still holds together
    assert len(chunk_messages(flipped, validate_crc=False)) == len(chunk_messages(raw))
    with pytest.raises(ChunkError, match="says"):
        chunk_messages(raw[:-5])                        # cut short
    with pytest.raises(ChunkError, match="not a chunk"):
        chunk_messages(b"\x05" + raw[1:])               # another record's opcode
    # the header's uncompressed size (after the opcode, length, start and end times) off by one
    bigger = raw[:9 + 16] + struct.pack("<Q", chunk.uncompressed_size + 1) + raw[9 + 24:]
    with pytest.raises(ChunkError, match="decompresses to"):
        chunk_messages(bigger)


def test_a_compressed_chunk_that_does_not_decompress_is_an_error(tmp_path):
    for compression in ("zstd", "lz4"):
        path = tmp_path / f"{compression}.mcap"
        write_sample(path, frames=10, compression=compression)
        raw, _ = _chunks(path)[0]
        mid = len(raw) // 2
        broken = raw[:mid] + bytes(64) + raw[mid + 64:]
        with pytest.raises(ChunkError):
            chunk_messages(broken)
