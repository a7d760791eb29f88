"""Exploration-map post-processing: bump stamps, the paper's ``expand``, robot-radius inflation.

All functions are pure: they take an :class:`OccupancyGrid` and return a new one
(or arrays), never modifying their input.
"""

from __future__ import annotations

from typing import Iterable

import cv2
import numpy as np

from replay.grid import FREE, OCCUPIED, UNKNOWN, OccupancyGrid


def stamp_occupied(grid: OccupancyGrid, points: Iterable[tuple[float, float]]) -> OccupancyGrid:
    """Copy of ``grid`` with the cells holding the world ``points`` set occupied.

    Points outside the grid are ignored (the SLAM grid may not have grown there yet).
    """
    out = grid.copy()
    h, w = out.shape
    for x, y in points:
        r, c = out.world_to_cell(x, y)
        if 0 <= r < h and 0 <= c < w:
            out.data[r, c] = OCCUPIED
    return out


def remove_specks(grid: OccupancyGrid, max_cells: int) -> OccupancyGrid:
    """Copy of ``grid`` with every 8-connected group of occupied cells of at most ``max_cells``
    cells set free: the few cells a wall end or a frame drawn a few centimetres off leaves in a
    doorway.  Nothing in the generated flats is that small (furniture and low obstacles are at
    least 0.2 m across, 16 cells of 0.05 m)."""
    out = grid.copy()
    if max_cells <= 0:
        return out
    occ = (grid.data == OCCUPIED).astype(np.uint8)
    n, labels, stats, _ = cv2.connectedComponentsWithStats(occ, connectivity=8)
    small = np.zeros(n, bool)
    small[1:] = stats[1:, cv2.CC_STAT_AREA] <= max_cells
    out.data[small[labels]] = FREE
    return out


def clear_trail(grid: OccupancyGrid, points: Iterable[tuple[float, float]], radius: float) -> OccupancyGrid:
    """Copy of ``grid`` with the occupied cells whose centre lies within ``radius`` of the
    centre of a cell holding one of the world ``points`` set free: where the robot's body has
    been was free.  Points outside the grid are ignored."""
    out = grid.copy()
    h, w = out.shape
    mark = np.zeros((h, w), np.uint8)
    for x, y in points:
        r, c = out.world_to_cell(x, y)
        if 0 <= r < h and 0 <= c < w:
            mark[r, c] = 1
    if not mark.any():
        return out
    near = inflate(mark, radius / out.resolution)
    out.data[near & (out.data == OCCUPIED)] = FREE
    return out


def max_pool(grid: OccupancyGrid, factor: int = 2) -> OccupancyGrid:
    """Downsample by ``factor`` keeping the "largest" cell, order unknown < free < occupied.

    The nav_msgs values (-1, 0, 100) already sort in that order, so this is a plain
    max over each block.  Odd edges are padded with unknown.  The origin is kept.
    """
    h, w = grid.shape
    hp, wp = -(-h // factor) * factor, -(-w // factor) * factor
    pad = np.full((hp, wp), UNKNOWN, dtype=np.int8)
    pad[:h, :w] = grid.data
    pooled = pad.reshape(hp // factor, factor, wp // factor, factor).max(axis=(1, 3))
    return OccupancyGrid(pooled.astype(np.int8), grid.resolution * factor, grid.origin)


def grow_obstacles(grid: OccupancyGrid, cells: int = 1) -> OccupancyGrid:
    """Mark every cell within ``cells`` (8-neighbourhood, Chebyshev) of an obstacle occupied."""
    if cells <= 0:
        return grid.copy()
    occ = (grid.data == OCCUPIED).astype(np.uint8)
    k = np.ones((2 * cells + 1, 2 * cells + 1), np.uint8)
    grown = cv2.dilate(occ, k, borderType=cv2.BORDER_CONSTANT, borderValue=0).astype(bool)
    data = grid.data.copy()
    data[grown] = OCCUPIED
    return OccupancyGrid(data, grid.resolution, grid.origin)


def expand(grid: OccupancyGrid) -> OccupancyGrid:
    """The paper's ``expand`` post-processing: max-pool 0.05 → 0.1 m, then grow obstacles by one cell."""
    return grow_obstacles(max_pool(grid, 2), 1)


def disk_kernel(radius_cells: float) -> np.ndarray:
    """Boolean disk of cells whose centres lie within ``radius_cells`` of the centre cell's."""
    n = int(np.floor(radius_cells))
    yy, xx = np.mgrid[-n:n + 1, -n:n + 1]
    return (xx * xx + yy * yy) <= radius_cells * radius_cells + 1e-9


def inflate(occupied: np.ndarray, radius_cells: float) -> np.ndarray:
    """Cells whose centre is within ``radius_cells`` of an occupied cell's centre (incl. itself)."""
    occ = occupied.astype(np.uint8)
    if radius_cells < 1.0:
        return occ.astype(bool)
    k = disk_kernel(radius_cells).astype(np.uint8)
    return cv2.dilate(occ, k, borderType=cv2.BORDER_CONSTANT, borderValue=0).astype(bool)


def clear_disk(grid: OccupancyGrid, x: float, y: float, radius: float,
               unknown: bool = False) -> OccupancyGrid:
    """Copy of ``grid`` with occupied cells within ``radius`` of (x, y) set free (and the
    unknown ones too, with ``unknown``).

    The robot's own footprint cannot be an obstacle, and it is where the robot stands; SLAM
    noise sometimes puts an obstacle there, and the floor under the camera is never seen.
    """
    out = grid.copy()
    h, w = out.shape
    r0, c0 = out.world_to_cell(x, y)
    n = int(np.ceil(radius / out.resolution)) + 1
    rs, cs = np.mgrid[max(r0 - n, 0):min(r0 + n + 1, h), max(c0 - n, 0):min(c0 + n + 1, w)]
    if rs.size == 0:
        return out
    cx = out.origin[0] + (cs + 0.5) * out.resolution
    cy = out.origin[1] + (rs + 0.5) * out.resolution
    inside = (cx - x) ** 2 + (cy - y) ** 2 <= radius * radius
    sel = out.data[rs, cs]
    clear = (sel == OCCUPIED) | (sel == UNKNOWN) if unknown else sel == OCCUPIED
    sel[inside & clear] = FREE
    out.data[rs, cs] = sel
    return out
