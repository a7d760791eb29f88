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
