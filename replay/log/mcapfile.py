"""What both ways of reading a log share: the file check, a bounded file object, and
the errors a damaged file makes mcap's parsers raise."""

from __future__ import annotations

import os
import struct
from pathlib import Path
from typing import IO, Any, BinaryIO, Iterable, NamedTuple, cast

import zstandard
from mcap.exceptions import McapError
from mcap.records import Channel

from replay.log import types as T
from replay.log.chunks import ChunkError
from replay.log.errors import LogError, NotMcapError, ProfileError

MAGIC = b"\x89MCAP0\r\n"
# What a damaged file makes the mcap parsers (and ours) raise.
PARSE_ERRORS = (McapError, ChunkError, ValueError, struct.error, zstandard.ZstdError, IndexError, KeyError,
                UnicodeDecodeError, RuntimeError, OverflowError)


class TopicInfo(NamedTuple):
    """A topic of a log: its message type and how many messages it holds."""

    msgtype: str
    count: int   # type: ignore[assignment]  # the public field name shadows tuple.count, as it always has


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


def check_encodings(path: Path, channels: Iterable[Channel]) -> None:
    """Raises ProfileError for a channel whose messages are not CDR."""
    for ch in channels:
        if ch.message_encoding != T.MESSAGE_ENCODING:
            raise ProfileError(f"{path}: topic {ch.topic} has message encoding "
                               f"{ch.message_encoding!r}, expected 'cdr'")


class BoundedFile:
    """A file whose ``read(n)`` never asks for more than the bytes left in it.

    mcap reads a length field and then ``read(length)``; a damaged length (2**40)
    would make the buffered reader allocate that much before finding the file
    short. Clamped, the read comes back short and mcap says EndOfFile.
    """

    def __init__(self, f: BinaryIO) -> None:
        self._f = f
        self.size = os.fstat(f.fileno()).st_size

    def read(self, n: int | None = -1) -> bytes:
        if n is None or n < 0:
            return self._f.read()
        return self._f.read(max(0, min(n, self.size - self._f.tell())))

    def seek(self, offset: int, whence: int = 0) -> int:
        # a damaged index offset (2**63) fails here as a parse error, not as EINVAL
        if whence == 0 and not 0 <= offset <= self.size:
            raise ValueError(f"offset {offset} is outside the file ({self.size} bytes)")
        return self._f.seek(offset, whence)

    def __getattr__(self, name: str) -> Any:
        return getattr(self._f, name)

    def io(self) -> IO[bytes]:
        """This file as the binary stream mcap's readers take (it reads, seeks and tells as one)."""
        return cast(IO[bytes], self)
