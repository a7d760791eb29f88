"""Did a session that reported "done" leave anything it could have reached?

An independent check of the explorer's "done", from the final map alone: frontiers
(unknown cells with a free 4-neighbour, grouped 8-connected, at least the minimum
size) that are connected to the robot through free space wider than the robot: a
flood fill over the free cells farther than the robot's radius from every obstacle.
It uses no planner and no code of the agent, so a planner fault cannot hide itself.
"""

from __future__ import annotations

import math
from typing import Sequence

import cv2
import numpy as np
from scipy import ndimage

from replay.grid import FREE, OCCUPIED, UNKNOWN, OccupancyGrid

_FOUR = ndimage.generate_binary_structure(2, 1)
_EIGHT = ndimage.generate_binary_structure(2, 2)


def reachable_frontiers(grid: OccupancyGrid, robot: tuple[float, float], robot_radius: float,
                        min_size: float, exclude: Sequence[tuple[float, float]] = (),
                        exclude_radius: float = 0.25) -> list[tuple[float, float, float]]:
    """Frontiers of at least ``min_size`` metres that the robot could drive to.

    Args:
        grid: the final exploration map (the SLAM map).
        robot: the robot's position in it (x, y).
        robot_radius: the body's radius (m).
        min_size: the explorer's minimum frontier size (m; cells × resolution).
        exclude: frontier centroids to leave out (the explorer's blacklist), matched within
            ``exclude_radius`` in x and y (the explorer's rule).

    Returns:
        (centroid x, centroid y, size m) of each reachable frontier, in row-major order.
    """
    data = grid.data
    if data.size == 0:
        return []
    res = grid.resolution
    free = data == FREE
    occ = (data == OCCUPIED).astype(np.uint8)
    r_cells = robot_radius / res
    n = int(math.floor(r_cells))
    yy, xx = np.mgrid[-n:n + 1, -n:n + 1]
    disk = ((xx * xx + yy * yy) <= r_cells * r_cells + 1e-9).astype(np.uint8)
    near_obstacle = cv2.dilate(occ, disk, borderType=cv2.BORDER_CONSTANT, borderValue=0).astype(bool)
    passable = free & ~near_obstacle
    # the robot's cell, or (standing within its radius of a wall) the nearest passable cell
    # within one radius and a half, as a planner leaves an inflated margin
    r0, c0 = grid.world_to_cell(*robot)
    rr, cc = np.nonzero(passable)
    if rr.size == 0:
        return []
    d2 = (rr - r0) ** 2 + (cc - c0) ** 2
    k = int(np.argmin(d2))
    if d2[k] > (r_cells + 1.5) ** 2:
        return []
    comp, _ = ndimage.label(passable, _FOUR)
    reach = comp == comp[rr[k], cc[k]]
    cand = (data == UNKNOWN) & ndimage.binary_dilation(free, _FOUR)
    lab, count = ndimage.label(cand, _EIGHT)
    touched = np.unique(lab[cand & ndimage.binary_dilation(reach, _EIGHT)])
    out = []
    for i in touched[touched > 0]:
        rows, cols = np.nonzero(lab == i)
        size = rows.size * res
        if size < min_size - 1e-9:
            continue
        cx = grid.origin[0] + (cols.mean() + 0.5) * res
        cy = grid.origin[1] + (rows.mean() + 0.5) * res
        if any(abs(cx - b[0]) < exclude_radius and abs(cy - b[1]) < exclude_radius for b in exclude):
            continue
        out.append((float(cx), float(cy), float(size)))
    return out
