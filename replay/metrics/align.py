"""Put a SLAM map on the ground-truth lattice, aligned by the known start pose."""

from __future__ import annotations

import numpy as np

from replay.grid import UNKNOWN, OccupancyGrid


def resample_to(grid: OccupancyGrid, T_target_grid: np.ndarray, target: OccupancyGrid) -> np.ndarray:
    """Sample ``grid`` at the cell centres of ``target`` (nearest neighbour).

    Args:
        grid: the map to move (e.g. the SLAM map, in the SLAM ``map`` frame).
        T_target_grid: 4×4 (or 3×3 planar) transform of ``grid``'s frame in ``target``'s
            frame (``world → map``: the start pose).
        target: the grid whose lattice to sample on (e.g. the ground truth).

    Returns:
        int8 array of ``target``'s shape; cells outside ``grid`` are unknown.
    """
    T = np.asarray(T_target_grid, dtype=float)
    if T.shape == (4, 4):
        R, t = T[:2, :2], T[:2, 3]
    else:
        R, t = T[:2, :2], T[:2, 2]
    h, w = target.data.shape
    xs = target.origin[0] + (np.arange(w) + 0.5) * target.resolution
    ys = target.origin[1] + (np.arange(h) + 0.5) * target.resolution
    X, Y = np.meshgrid(xs, ys)
    # p_grid = R^T (p_target - t)
    dx, dy = X - t[0], Y - t[1]
    gx = R[0, 0] * dx + R[1, 0] * dy
    gy = R[0, 1] * dx + R[1, 1] * dy
    col = np.floor((gx - grid.origin[0]) / grid.resolution).astype(np.int64)
    row = np.floor((gy - grid.origin[1]) / grid.resolution).astype(np.int64)
    gh, gw = grid.data.shape
    ok = (row >= 0) & (row < gh) & (col >= 0) & (col < gw)
    out = np.full((h, w), UNKNOWN, dtype=np.int8)
    out[ok] = grid.data[row[ok], col[ok]]
    return out


def agreement(aligned: np.ndarray, gt: OccupancyGrid, tolerance_cells: int = 1) -> dict[str, float]:
    """Drift-aware comparison of an aligned SLAM map with the ground truth.

    A known SLAM cell agrees when its label matches the ground truth within
    ``tolerance_cells`` (an occupied cell agrees if a ground-truth obstacle lies that
    close; a free cell agrees if ground truth has free space that close), so one cell
    of discretisation does not count as drift.

    Returns:
        ``coverage_aligned``: agreeing cells over ground-truth known cells;
        ``map_iou``: agreeing cells over cells known in either map.
    """
    from scipy import ndimage

    g = gt.data
    k = np.ones((2 * tolerance_cells + 1,) * 2, dtype=bool)
    gt_free_near = ndimage.binary_dilation(g == 0, structure=k)
    gt_occ_near = ndimage.binary_dilation(g == 100, structure=k)
    agree = ((aligned == 0) & gt_free_near & (g >= 0)) | ((aligned == 100) & gt_occ_near)
    gt_known = np.count_nonzero(g >= 0)
    union = np.count_nonzero((g >= 0) | (aligned >= 0))
    n_agree = int(np.count_nonzero(agree))
    return {"coverage_aligned": n_agree / gt_known if gt_known else 0.0,
            "map_iou": n_agree / union if union else 0.0}
