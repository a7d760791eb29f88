"""Safe command outputs: never overwrite without --force, never leave a half-written file."""

from __future__ import annotations

import os
import shutil
import tempfile
from contextlib import contextmanager
from pathlib import Path
from typing import Iterator

from replay.log.errors import LogError


def check_output(path: str | os.PathLike[str], force: bool) -> Path:
    """The output path, if it may be written.

    Raises:
        LogError: it exists and ``force`` is not set, it is a device or FIFO, or its
            folder does not exist.
    """
    p = Path(path)
    if p.exists() and not (p.is_file() or p.is_dir()):
        # a device, FIFO or socket (/dev/null, /dev/full): the output is moved into place,
        # which would replace the node itself
        raise LogError(f"{p} is not a regular file or folder; give a file name to write to")
    if p.exists() and not force:
        raise LogError(f"{p} exists; use --force to overwrite it")
    if not p.parent.is_dir():
        raise LogError(f"{p.parent}: no such directory")
    return p


@contextmanager
def atomic_output(path: str | os.PathLike[str], force: bool = False) -> Iterator[Path]:
    """Yield a temporary path (same name, in a hidden folder beside the target);
    on success move it to ``path``, on failure remove it.

    The temporary folder keeps the target's name, so tools that name inner
    files after their folder (rosbag2) produce the right names.

    Raises:
        LogError: the target exists without ``force``.
    """
    target = check_output(path, force)
    tmpdir = Path(tempfile.mkdtemp(prefix=f".{target.name}.", suffix=".partial", dir=target.parent))
    tmp = tmpdir / target.name
    try:
        yield tmp
        if target.exists() or target.is_symlink():
            if target.is_dir() and not target.is_symlink():
                shutil.rmtree(target)
            else:
                target.unlink()
        os.replace(tmp, target)
    finally:
        shutil.rmtree(tmpdir, ignore_errors=True)
