"""What every benchmark in tools/ measures the same way: wall time, peak RSS, the ``--json`` line.

A benchmark prints its table, then, with ``--json``, one JSON object of its figures as
the very last line of its output (README, Benchmarks)::

    add_json_flag(ap)
    ...
    with Stopwatch() as sw:
        work()
    figures = {"work_s": sw.seconds, "peak_rss_mb": peak_rss_mb()}
    print(f"work {figures['work_s']:.2f} s")
    if args.json:
        print_json(figures, ndigits=4)

A tool imports it as ``import benchkit`` (run as ``python tools/x.py``, a script's own
folder is on ``sys.path``).
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable, Mapping, Sequence
from types import TracebackType
from typing import Any, TypeVar

T = TypeVar("T")

JSON_HELP = "also print the figures as one JSON object, the last line of the output"


class Stopwatch:
    """Wall-clock seconds (``time.perf_counter``) of a ``with`` block, or since it was made.

    ``with Stopwatch() as sw: work()`` leaves the block's seconds in ``sw.seconds``;
    before or without a ``with`` block, ``sw.seconds`` is the time since the stopwatch
    was made, read live (a whole run's total).
    """

    def __init__(self) -> None:
        self.start = time.perf_counter()
        self.stop: float | None = None

    def __enter__(self) -> Stopwatch:
        self.start, self.stop = time.perf_counter(), None
        return self

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        self.stop = time.perf_counter()

    @property
    def seconds(self) -> float:
        """Seconds from the start to the end of the block (to now while it runs)."""
        return (time.perf_counter() if self.stop is None else self.stop) - self.start


def timed(fn: Callable[..., T], *args: Any, **kwargs: Any) -> tuple[T, float]:
    """``fn(*args, **kwargs)`` and the wall-clock seconds it took."""
    with Stopwatch() as sw:
        result = fn(*args, **kwargs)
    return result, sw.seconds


def peak_rss_mb() -> float:
    """Peak resident memory of this process so far, MB (``ru_maxrss`` is KiB on Linux)."""
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


def run_measured(argv: Sequence[str]) -> tuple[str, float]:
    """Run ``argv`` to its end in a fresh process: its standard output and its peak RSS (MB).

    The peak is the kernel's own count for that process (``os.wait4``), so the command
    needs no code to report it: an installed entry point or ``python -m`` runs as it is.
    A non-zero exit raises :class:`subprocess.CalledProcessError` with the output.
    """
    argv = list(argv)
    with tempfile.TemporaryFile() as out, tempfile.TemporaryFile() as err:
        proc = subprocess.Popen(argv, stdout=out, stderr=err)
        try:
            _, status, usage = os.wait4(proc.pid, 0)
        except BaseException:
            proc.kill()
            proc.wait()
            raise
        proc.returncode = os.waitstatus_to_exitcode(status)
        out.seek(0)
        err.seek(0)
        stdout, stderr = out.read().decode(errors="replace"), err.read().decode(errors="replace")
    if proc.returncode:
        raise subprocess.CalledProcessError(proc.returncode, argv, stdout, stderr)
    return stdout, usage.ru_maxrss / 1024.0


def add_json_flag(ap: argparse.ArgumentParser, help: str = JSON_HELP) -> None:
    """The ``--json`` option every benchmark has (see :func:`print_json`)."""
    ap.add_argument("--json", action="store_true", help=help)


def print_json(figures: Mapping[str, Any], *, ndigits: int | None = None, sort_keys: bool = False) -> None:
    """Print ``figures`` as one line of JSON; a tool calls it last, so the line is its output's last.

    ``ndigits`` rounds every number (not bools) at the top level; ``sort_keys`` orders the keys.
    """
    if ndigits is not None:
        figures = {k: round(v, ndigits) if isinstance(v, (int, float)) and not isinstance(v, bool) else v
                   for k, v in figures.items()}
    print(json.dumps(figures, sort_keys=sort_keys), flush=True)


def finish(figures: Mapping[str, Any], as_json: bool, **kw: Any) -> int:
    """A tool's last step: the JSON line (:func:`print_json`, its options as ``kw``) where
    ``--json`` asked for it; the exit status 0."""
    if as_json:
        print_json(figures, **kw)
    return 0


def last_json(text: str) -> Any:
    """The JSON object on the last line of a tool's or a command's output."""
    lines = text.strip().splitlines()
    if not lines:
        raise ValueError("no output: expected a JSON line last")
    return json.loads(lines[-1])


def python_module(module: str, *args: str) -> list[str]:
    """The argv of ``python -m module args...`` in this interpreter (an installed package's CLI)."""
    return [sys.executable, "-m", module, *args]
