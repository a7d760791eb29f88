"""Finding logs: the files named, with folders expanded to the logs under them."""

from __future__ import annotations

import os
from pathlib import Path
from typing import Sequence

from replay.log.errors import LogError


def find_logs(inputs: Sequence[str | os.PathLike[str]]) -> list[Path]:
    """The MCAP files named, and those found (recursively, sorted) in the folders named.

    Hidden files and folders under a named folder are skipped: they hold unfinished
    work (a sweep's ``.NAME.partial``, a command's temporary output).

    Raises:
        LogError: an input does not exist, or no log was found.
    """
    logs: list[Path] = []
    for item in inputs:
        p = Path(item)
        if p.is_dir():
            logs += sorted(q for q in p.rglob("*.mcap") if q.is_file()
                           and not any(part.startswith(".") for part in q.relative_to(p).parts))
        elif p.exists():
            logs.append(p)
        else:
            raise LogError(f"{p}: no such log or folder")
    if not logs:
        raise LogError(f"no .mcap logs in {', '.join(map(str, inputs))}")
    return logs


def relative_names(paths: Sequence[str | os.PathLike[str]]) -> list[str]:
    """Each path relative to the deepest folder that holds them all, with ``/`` separators.

    Distinct files get distinct names (``c1/s.mcap`` and ``c2/s.mcap``, not ``s.mcap`` twice),
    and a name does not depend on the folder the command was started in.
    """
    real = [Path(os.path.abspath(p)) for p in paths]   # a link keeps its own name
    if not real:
        return []
    root = Path(os.path.commonpath([str(p.parent) for p in real]))
    return [p.relative_to(root).as_posix() for p in real]


def sha256_file(path: str | os.PathLike[str]) -> str:
    """Hex sha256 of a file, read in blocks."""
    import hashlib

    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def distinct_logs(paths: Sequence[Path]) -> tuple[list[Path], list[tuple[Path, Path]]]:
    """The logs with duplicate contents left out: (kept, [(left out, the earlier copy)]).

    The same file named twice (a folder and a log in it), a hard link or a byte-identical
    copy is one session, and counts once.
    """
    seen: dict[tuple[int, str], Path] = {}
    kept: list[Path] = []
    dropped: list[tuple[Path, Path]] = []
    for p in paths:
        key = (p.stat().st_size, sha256_file(p))
        if key in seen:
            dropped.append((p, seen[key]))
        else:
            seen[key] = p
            kept.append(p)
    return kept, dropped
