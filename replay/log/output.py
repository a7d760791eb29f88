"""Safe command outputs, one set of rules for every command that writes.

1. An output is never an input, never contains an input, and is never a link to one
   (real paths and inodes are compared).  Such a call is refused before anything is read.
2. An existing output is replaced only with ``--force``, and only when this project wrote
   it: a folder with the marker file :data:`MARKER` that says which command made it, or a
   file of the kind the command writes (a log of this project's format, a checkpoint, a
   ROS 1 bag).  Anything else is refused, and the message names what is in the way.
3. Every output is written under a temporary name beside the target and moved into place
   when complete, so a failed or killed command leaves the old output as it was.
"""

from __future__ import annotations

import json
import os
import shutil
import tempfile
import zipfile
from contextlib import contextmanager
from pathlib import Path
from typing import Iterable, Iterator

from replay.log.errors import LogError

# a folder this project wrote holds this file: {"kind": ..., "written_by": ...}
MARKER = ".vslam-explore.json"

# kind → (folder or file, what it is called in messages)
KINDS = {
    "log": ("file", "a session log"),
    "derived-log": ("file", "a derived log (vslam-replay slam)"),
    "checkpoint": ("file", "a depth-network checkpoint"),
    "ros1-bag": ("file", "a ROS 1 bag"),
    "report": ("folder", "an eval report"),
    "dataset": ("folder", "a depth dataset"),
    "ros2-bag": ("folder", "a ROS 2 bag"),
    "tum-folder": ("folder", "a TUM RGB-D folder (vslam-replay export --to tum)"),
    "scene-views": ("folder", "a scenes-show folder"),
}


def _real(p: Path) -> Path:
    return Path(os.path.realpath(p))


def input_overlap(out: Path, inputs: Iterable[str | os.PathLike[str]]) -> str | None:
    """Why ``out`` may not be written given these inputs, or None.

    An output equal to an input (also through a link or a second hard link), or a folder
    that holds an input, is refused.
    """
    ro = _real(out)
    for item in inputs:
        i = Path(item)
        ri = _real(i)
        same = ro == ri
        if not same and ro.exists() and ri.exists():
            try:
                same = os.path.samefile(ro, ri)
            except OSError:
                same = False
        if same:
            return f"{out} is the input {i}: give another output"
        if ro in ri.parents:
            return f"{out} holds the input {i}: give another output"
    return None


def _describe(p: Path, what: str) -> str:
    if p.is_dir():
        names = sorted(q.name for q in p.iterdir())
        if not names:
            return "an empty folder without the marker file of this project"
        shown = ", ".join(names[:4]) + (", …" if len(names) > 4 else "")
        return f"a folder of {len(names)} entr{'y' if len(names) == 1 else 'ies'} ({shown}) " \
               "that this project did not write"
    size = p.stat().st_size
    return f"a file of {size} bytes that is not {what}"


def _is_log(p: Path, derived: bool) -> bool:
    from replay.log.writer import LIBRARY
    try:
        from replay.log.reader import LogReader
        with LogReader(p, warn=False) as r:
            if r.header.library != LIBRARY:
                return False
            return (not derived) or "replay" in r.metadata()
    except Exception:  # noqa: BLE001  anything unreadable is not ours
        return False


def _is_checkpoint(p: Path) -> bool:
    # torch.save writes a zip archive of NAME/data.pkl, NAME/data/0, ...
    try:
        with zipfile.ZipFile(p) as z:
            return any(n.endswith("/data.pkl") for n in z.namelist())
    except (OSError, zipfile.BadZipFile):
        return False


def _is_ros1_bag(p: Path) -> bool:
    try:
        with open(p, "rb") as f:
            return f.read(13) == b"#ROSBAG V2.0\n"
    except OSError:
        return False


def written_by_us(p: Path, kind: str) -> bool:
    """Whether ``p`` is an output of this project of ``kind`` (so ``--force`` may replace it)."""
    shape, _ = KINDS[kind]
    if shape == "folder":
        if not p.is_dir():
            return False
        try:
            marker = json.loads((p / MARKER).read_text())
        except (OSError, ValueError):
            return False
        return isinstance(marker, dict) and marker.get("kind") == kind
    if not p.is_file():
        return False
    if kind in ("log", "derived-log"):
        return _is_log(p, derived=kind == "derived-log")
    if kind == "checkpoint":
        return _is_checkpoint(p)
    if kind == "ros1-bag":
        return _is_ros1_bag(p)
    return False


def check_output(path: str | os.PathLike[str], force: bool, *, kind: str,
                 inputs: Iterable[str | os.PathLike[str]] = ()) -> Path:
    """The output path, if it may be written (the rules of this module).

    Args:
        path: the output.
        force: the user's ``--force``.
        kind: what the command writes (a key of :data:`KINDS`).
        inputs: every file and folder the command reads.

    Raises:
        LogError: the output is or holds an input; it exists without ``force``; it exists
            and this project did not write it (or wrote another kind); it is a device or
            FIFO; its folder does not exist.
    """
    if kind not in KINDS:
        raise ValueError(f"unknown output kind {kind!r}")
    p = Path(path)
    why = input_overlap(p, inputs)
    if why:
        raise LogError(why)
    if p.is_symlink():
        raise LogError(f"{p} is a symbolic link; give the output's own name")
    if p.exists() and not (p.is_file() or p.is_dir()):
        # a device, FIFO or socket (/dev/null, /dev/full): the output is moved into place,
        # which would replace the node itself
        raise LogError(f"{p} is not a regular file or folder; give a file name to write to")
    if p.exists():
        if not force:
            raise LogError(f"{p} exists; use --force to replace it")
        if not written_by_us(p, kind):
            what = KINDS[kind][1]
            raise LogError(f"{p} is in the way: --force replaces only {what} this project wrote, and it is "
                           + _describe(p, what))
    if not p.parent.is_dir():
        raise LogError(f"{p.parent}: no such directory")
    return p


def mark_folder(folder: Path, kind: str, written_by: str) -> None:
    """Write the marker that lets ``--force`` replace this folder later."""
    (folder / MARKER).write_text(json.dumps({"kind": kind, "written_by": written_by}, sort_keys=True) + "\n")


@contextmanager
def atomic_output(path: str | os.PathLike[str], force: bool = False, *, kind: str,
                  inputs: Iterable[str | os.PathLike[str]] = (), written_by: str = "vslam-explore") -> Iterator[Path]:
    """Yield a temporary path (same name, in a hidden folder beside the target);
    on success move it to ``path``, on failure remove it.

    For a folder kind the caller creates the folder at the yielded path; the marker is
    added before it is moved into place.  The temporary folder keeps the target's name,
    so tools that name inner files after their folder (rosbag2) produce the right names.

    Raises:
        LogError: :func:`check_output` refuses the target.
    """
    inputs = list(inputs)
    target = check_output(path, force, kind=kind, inputs=inputs)
    tmpdir = Path(tempfile.mkdtemp(prefix=f".{target.name}.", suffix=".partial", dir=target.parent))
    tmp = tmpdir / target.name
    try:
        yield tmp
        if KINDS[kind][0] == "folder" and tmp.is_dir():
            mark_folder(tmp, kind, written_by)
        # checked again: the target may have appeared (or changed) while the output was made
        check_output(target, force, kind=kind, inputs=inputs)
        if target.is_dir():
            # moved aside into the temporary folder (removed below) rather than deleted first
            os.replace(target, tmpdir / ".replaced")
        os.replace(tmp, target)
    finally:
        shutil.rmtree(tmpdir, ignore_errors=True)
