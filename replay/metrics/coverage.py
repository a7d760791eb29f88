"""Coverage as the paper defines it (section "Experimental setup").

``C_abs`` is the area of SLAM-map cells that are known (value >= 0); ``C_rel`` is
that over the area of known ground-truth cells.  A scene counts as finished once
``C_rel`` reaches 95 %.
"""

from __future__ import annotations

import numpy as np

from replay.grid import OccupancyGrid

CHECKPOINTS_S = (15, 30, 45, 60, 75, 90, 120, 150, 180, 210, 240)
FINISHED_AT = 0.95
# the paper's split of its scenes (section "Results"): small below 60 m², large from there;
# the one definition, which the scene suites (recorder.sim.suites) and the reports use
SMALL_LARGE_SPLIT_M2 = 60.0
# the exploration variants in the paper's order, each adding one enhancement to the one before
VARIANTS = ("base", "bump", "expand", "orient")


def size_class(area_m2: float) -> str:
    """``small`` or ``large`` by the paper's split; ``""`` for an unknown area."""
    if area_m2 != area_m2:
        return ""
    return "small" if area_m2 < SMALL_LARGE_SPLIT_M2 else "large"


def coverage_abs(grid: OccupancyGrid) -> float:
    """m² of known (free or occupied) cells of a SLAM map."""
    return float(np.count_nonzero(grid.data >= 0)) * grid.resolution ** 2


def coverage_rel(grid: OccupancyGrid, ground_truth: OccupancyGrid) -> float:
    """Known SLAM-map area over known ground-truth area."""
    gt = ground_truth.known_area_m2()
    return coverage_abs(grid) / gt if gt > 0 else 0.0
