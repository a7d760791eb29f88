"""Benchmark helper: time the tracking odometry call inside real SLAM steps."""

from __future__ import annotations

import time
from types import TracebackType
from typing import Any


class OdomTimer:
    """Times each ``Slam.step`` and, within it, its first ``Odometry.register`` (the tracking call).

    Making one wraps ``Odometry.register`` and ``Slam.step`` for this process, until
    :meth:`close` or the end of a ``with`` block. Over the steps that made a registration:
    ``odom_s`` sums the tracking calls' seconds, ``registrations_s`` all their registrations'
    (fallback method, relocalisation, loop checks), ``step_s`` the whole steps', and
    ``frames`` counts those steps. A registration outside a step counts nowhere.
    """

    def __init__(self) -> None:
        from replay.slam.odometry import Odometry
        from replay.slam.slam import Slam
        self.odom_s = self.registrations_s = self.step_s = 0.0
        self.frames = 0
        register, step = Odometry.register, Slam.step
        self.originals = (register, step)  # put back by close()
        calls: list[float] = []

        def timed_register(odometry: Odometry, *a: Any, **kw: Any) -> Any:
            t = time.perf_counter()
            try:
                return register(odometry, *a, **kw)
            finally:
                calls.append(time.perf_counter() - t)

        def timed_step(slam: Slam, *a: Any, **kw: Any) -> Any:
            calls.clear()
            t = time.perf_counter()
            out = step(slam, *a, **kw)
            dt = time.perf_counter() - t
            if calls:
                self.step_s += dt
                self.odom_s += calls[0]
                self.registrations_s += sum(calls)
                self.frames += 1
            return out

        Odometry.register, Slam.step = timed_register, timed_step

    def close(self) -> None:
        """Put the original methods back."""
        from replay.slam.odometry import Odometry
        from replay.slam.slam import Slam
        Odometry.register, Slam.step = self.originals

    def __enter__(self) -> OdomTimer:
        return self

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        self.close()
