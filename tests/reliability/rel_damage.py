"""Damaged copies of a good log, one function per kind of damage, seeded."""

from __future__ import annotations

import random
import struct
from pathlib import Path

MAGIC = b"\x89MCAP0\r\n"
OP_CHUNK, OP_FOOTER = 0x06, 0x02


def chunks(data: bytes) -> list[tuple[int, int, int]]:
    """(offset, length, records offset) of every chunk record, by a walk over the data section."""
    out, pos = [], len(MAGIC)
    while pos + 9 <= len(data):
        op, n = data[pos], struct.unpack_from("<Q", data, pos + 1)[0]
        if op == OP_FOOTER:
            break
        if op == OP_CHUNK:
            comp_len = struct.unpack_from("<I", data, pos + 9 + 28)[0]
            records = pos + 9 + 32 + comp_len + 8
            out.append((pos, 9 + n, records))
        pos += 9 + n
    return out


def truncated(data: bytes, rng: random.Random) -> bytes:
    """Cut at a random offset anywhere in the file."""
    return data[: rng.randrange(1, len(data))]


def truncated_after_data(data: bytes, rng: random.Random) -> bytes:
    """Cut at a random offset past the first complete chunk (the log still holds data)."""
    first = chunks(data)[0]
    return data[: rng.randrange(first[0] + first[1] + 1, len(data) - 1)]


def flipped(data: bytes, rng: random.Random, n: int = 8) -> bytes:
    """Flip ``n`` random bits inside the compressed records of one random chunk."""
    b = bytearray(data)
    off, length, rec = rng.choice(chunks(data))
    for _ in range(n):
        i = rng.randrange(rec, off + length)
        b[i] ^= 1 << rng.randrange(8)
    return bytes(b)


def zero_footer(data: bytes, rng: random.Random) -> bytes:
    """The footer record and the closing magic zeroed."""
    n = 9 + 20 + len(MAGIC)
    return data[:-n] + bytes(n)


def wrong_magic(data: bytes, rng: random.Random) -> bytes:
    return b"\x89MCAX0\r\n" + data[len(MAGIC):]


def empty(data: bytes, rng: random.Random) -> bytes:
    return b""


def png(data: bytes, rng: random.Random) -> bytes:
    """A real PNG image (the log's own ground-truth map) renamed .mcap."""
    return _png_bytes()


def _png_bytes() -> bytes:
    import numpy as np

    from replay.grid import OccupancyGrid
    from replay.log.metadata import grid_png
    return grid_png(OccupancyGrid(np.zeros((16, 16), np.int8), 0.05, (0.0, 0.0)))


def other_topics(data: bytes, rng: random.Random) -> bytes:
    """A valid ros2/cdr MCAP written by someone else: /chatter strings only."""
    import io

    from mcap.writer import Writer

    from replay.log import types as T
    store = T.typestore()
    String = store.types["std_msgs/msg/String"]
    buf = io.BytesIO()
    w = Writer(buf)
    w.start(profile="ros2", library="someone-else")
    sid = w.register_schema("std_msgs/msg/String", "ros2msg", b"string data")
    cid = w.register_channel("/chatter", "cdr", sid)
    for i in range(20):
        msg = bytes(store.serialize_cdr(String(data=f"hello {i}"), "std_msgs/msg/String"))
        w.add_message(cid, log_time=i * 10**8, data=msg, publish_time=i * 10**8)
    w.finish()
    return buf.getvalue()


def other_profile(data: bytes, rng: random.Random) -> bytes:
    """A valid MCAP of profile ros1 (ROS 1 messages)."""
    import io

    from mcap.writer import Writer
    buf = io.BytesIO()
    w = Writer(buf)
    w.start(profile="ros1", library="someone-else")
    sid = w.register_schema("std_msgs/String", "ros1msg", b"string data")
    cid = w.register_channel("/chatter", "ros1", sid)
    for i in range(20):
        w.add_message(cid, log_time=i * 10**8, data=b"\x05\x00\x00\x00hello", publish_time=i * 10**8)
    w.finish()
    return buf.getvalue()


DAMAGES = {f.__name__: f for f in (truncated_after_data, flipped, zero_footer, wrong_magic, empty,
                                    png, other_topics, other_profile)}


def make(kind: str, good: Path, folder: Path, seed: int = 0) -> Path:
    """Write the damaged copy ``folder/KIND-SEED.mcap`` (``directory``: a folder of that name)."""
    p = folder / f"{kind}-{seed}.mcap"
    if kind == "directory":
        p.mkdir(exist_ok=True)
        return p
    fn = DAMAGES.get(kind) or {"truncated": truncated}[kind]
    p.write_bytes(fn(good.read_bytes(), random.Random(seed)))
    return p
