"""Work beside the frame's own: one extra thread per kind of work, and the cores to run it on.

SLAM's estimates must not depend on the threads' timing (the determinism contract: the same log
and parameters give the same bytes).  What runs on these threads is a pure computation whose
inputs are fixed when it is handed over, and its result is taken at a fixed point of the frame's
work: the corners' second half (replay/slam/flow.py) and the loop detection of a map update
(Rtabmap/DetectionThread, replay/slam/slam.py).  The native calls they make (OpenCV, Open3D)
release the GIL; the Python between them does not, so two registrations side by side gain
little: the frame's registration against the previous one (Odom/DegenerateStepCheck), made
beside the corners' step and the tracking registration, left bench31/25's step at 27.0 ms
against 26.9 and slowed the tracking call itself from 10.5 to 12.4 ms.
"""

from __future__ import annotations

import os
from concurrent.futures import Future, ThreadPoolExecutor
from typing import Any, Callable, TypeVar

R = TypeVar("R")


def cores() -> int:
    """CPU cores this process may run on."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:   # not on Linux
        return os.cpu_count() or 1


class Worker:
    """One thread for work handed over (:meth:`submit`), made on first use; a forked child makes
    its own (the parent's thread does not exist there)."""

    def __init__(self, name: str):
        self.name = name
        self._pool: tuple[int, ThreadPoolExecutor] | None = None

    def submit(self, fn: Callable[..., R], *args: Any) -> Future[R]:
        pid = os.getpid()
        if self._pool is None or self._pool[0] != pid:
            self._pool = (pid, ThreadPoolExecutor(max_workers=1, thread_name_prefix=self.name))
        return self._pool[1].submit(fn, *args)

    def close(self) -> None:
        """Let the thread end once its work is done."""
        if self._pool is not None and self._pool[0] == os.getpid():
            self._pool[1].shutdown(wait=False)
        self._pool = None
