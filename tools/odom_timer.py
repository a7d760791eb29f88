"""Benchmark helper: time the tracking odometry call inside real SLAM steps."""

from __future__ import annotations

import time


class OdomTimer:
    """Times the first odometry registration of each ``Slam.step`` (the tracking call).

    Installing it wraps ``Odometry.register`` and ``Slam.step`` for this process;
    ``total`` accumulates seconds and ``calls`` counts timed registrations.
    """

    def __init__(self):
        import replay.slam.odometry as od
        import replay.slam.slam as sl
        self.total = 0.0
        self.calls = 0
        self._first = True
        orig_register = od.Odometry.register
        orig_step = sl.Slam.step
        timer = self

        def register(self_, *a, **k):
            if not timer._first:
                return orig_register(self_, *a, **k)
            timer._first = False
            t0 = time.perf_counter()
            try:
                return orig_register(self_, *a, **k)
            finally:
                timer.total += time.perf_counter() - t0
                timer.calls += 1

        def step(self_, *a, **k):
            timer._first = True
            return orig_step(self_, *a, **k)

        od.Odometry.register = register
        sl.Slam.step = step
