"""explore_lite frontier search and cost (paper, section "Exploration: base version").

A frontier cell is an unknown cell with a free 4-neighbour.  Frontier cells are
grouped 8-connected; a group counts when one of its cells borders the free space
reachable (4-connected BFS, as explore_lite) from the robot's cell.  The search is
vectorised with ``scipy.ndimage.label`` instead of a Python BFS; it finds exactly
the groups explore_lite's BFS would.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np
from scipy import ndimage

from replay.geometry import wrap_angle
from replay.grid import FREE, UNKNOWN, OccupancyGrid

from recorder.agent.config import ExploreConfig
from recorder.agent.follower import steering_point

_FOUR = ndimage.generate_binary_structure(2, 1)
_EIGHT = ndimage.generate_binary_structure(2, 2)


@dataclass(frozen=True)
class Frontier:
    """One group of frontier cells.

    Attributes:
        centroid: mean of the cells' centres (world x, y); the goal explore_lite sends.
        size: length of the frontier in metres (cells × resolution).
        cells: (N, 2) int array of (row, col) in the grid it was found on.
        nearest: the frontier cell centre closest to the robot (world x, y).
        min_distance: straight distance from the robot to ``nearest`` (m).
        unknown_area: the unknown area behind it (m², :func:`unknown_area`), when measured.
    """

    centroid: tuple[float, float]
    size: float
    cells: np.ndarray
    nearest: tuple[float, float]
    min_distance: float
    unknown_area: float | None = None

    @property
    def n_cells(self) -> int:
        return int(len(self.cells))


def _start_cell(free: np.ndarray, r: int, c: int) -> tuple[int, int] | None:
    """The robot's cell if free, else the nearest free cell (explore_lite's ``nearestCell``)."""
    h, w = free.shape
    if 0 <= r < h and 0 <= c < w and free[r, c]:
        return r, c
    rr, cc = np.nonzero(free)
    if rr.size == 0:
        return None
    k = int(np.argmin((rr - r) ** 2 + (cc - c) ** 2))  # ties: first in row-major order
    return int(rr[k]), int(cc[k])


def frontier_cells(grid: OccupancyGrid) -> np.ndarray:
    """Boolean mask of frontier cells: unknown with at least one free 4-neighbour."""
    free = grid.data == FREE
    near_free = ndimage.binary_dilation(free, _FOUR)
    return (grid.data == UNKNOWN) & near_free


def find_frontiers(grid: OccupancyGrid, robot: tuple[float, float],
                   min_frontier_size: float = 0.0) -> list[Frontier]:
    """Frontiers reachable from the robot, in a stable order (by first cell, row-major).

    Args:
        grid: the exploration map.
        robot: robot position (world x, y).
        min_frontier_size: groups shorter than this (m) are dropped.

    Returns:
        The frontiers; an empty list means "nothing to explore" (also for an empty map).
    """
    data = grid.data
    if data.size == 0:
        return []
    free = data == FREE
    r, c = grid.world_to_cell(*robot)
    start = _start_cell(free, r, c)
    if start is None:
        return []
    comp, _ = ndimage.label(free, _FOUR)
    reach = comp == comp[start]
    cand = frontier_cells(grid)
    touch = cand & ndimage.binary_dilation(reach, _FOUR)
    lab, n = ndimage.label(cand, _EIGHT)
    if n == 0:
        return []
    keep = np.zeros(n + 1, bool)
    keep[np.unique(lab[touch])] = True
    keep[0] = False
    res = grid.resolution
    out: list[Frontier] = []
    rows, cols = np.nonzero(keep[lab])
    labels = lab[rows, cols]
    order = np.argsort(labels, kind="stable")
    rows, cols, labels = rows[order], cols[order], labels[order]
    bounds = np.flatnonzero(np.diff(labels)) + 1
    xs = grid.origin[0] + (cols + 0.5) * res
    ys = grid.origin[1] + (rows + 0.5) * res
    d2 = (xs - robot[0]) ** 2 + (ys - robot[1]) ** 2
    for sl in np.split(np.arange(len(rows)), bounds):
        if sl.size == 0 or sl.size * res < min_frontier_size - 1e-9:
            continue
        k = sl[int(np.argmin(d2[sl]))]
        out.append(Frontier(centroid=(float(xs[sl].mean()), float(ys[sl].mean())),
                            size=float(sl.size * res),
                            cells=np.stack([rows[sl], cols[sl]], axis=1),
                            nearest=(float(xs[k]), float(ys[k])),
                            min_distance=float(math.sqrt(d2[k]))))
    return out


def unknown_area(grid: OccupancyGrid, cells: np.ndarray, radius: float) -> float:
    """The unknown area (m²) within ``radius`` of a frontier's cells that is connected to them
    through unknown cells (4-connected): what the frontier opens onto.  A gap into a room opens
    onto the room, a pocket behind furniture onto a few cells bounded by what is already known,
    and both can be the same length.  Beyond the grid's edge counts as unknown."""
    res = grid.resolution
    k = int(math.ceil(radius / res))
    r0, c0 = cells.min(axis=0) - k
    r1, c1 = cells.max(axis=0) + k + 1
    win = np.ones((r1 - r0, c1 - c0), bool)
    h, w = grid.data.shape
    a, b, c, d = max(r0, 0), min(r1, h), max(c0, 0), min(c1, w)
    if a < b and c < d:
        win[a - r0:b - r0, c - c0:d - c0] = grid.data[a:b, c:d] == UNKNOWN
    seed = np.zeros_like(win)
    seed[cells[:, 0] - r0, cells[:, 1] - c0] = True
    near = ndimage.distance_transform_edt(~seed) <= k
    lab, _ = ndimage.label(win & near, _FOUR)
    keep = np.unique(lab[seed])
    keep = keep[keep > 0]
    return float(np.count_nonzero(np.isin(lab, keep)) * res * res)


def with_unknown_area(grid: OccupancyGrid, frontiers: list[Frontier], radius: float) -> list[Frontier]:
    """The frontiers with :attr:`Frontier.unknown_area` measured on ``grid``."""
    return [replace(f, unknown_area=unknown_area(grid, f.cells, radius)) for f in frontiers]


def frontier_gain(frontier: Frontier, cfg: ExploreConfig) -> float:
    """What β weighs (``explore.gain_measure``): the frontier's length (m, explore_lite's size)
    or the unknown area behind it (m²)."""
    if cfg.gain_measure == "area":
        assert frontier.unknown_area is not None, "the unknown area was not measured"
        return frontier.unknown_area
    return frontier.size


def turn_angle(pose: tuple[float, float, float], target: tuple[float, float]) -> float:
    """|angle| (rad) between the robot's heading and the direction to ``target``."""
    x, y, yaw = pose
    if math.isclose(target[0], x) and math.isclose(target[1], y):
        return 0.0
    return abs(wrap_angle(math.atan2(target[1] - y, target[0] - x) - yaw))


def frontier_cost(frontier: Frontier, pose: tuple[float, float, float], cfg: ExploreConfig,
                  path: list[tuple[float, float]] | None = None, path_length: float | None = None,
                  steer_tolerance: float = 0.0) -> float:
    """The frontier's cost; the cheapest frontier is the goal.

    ``base``:   potential_scale · |centroid − p| − gain_scale · size  (paper eq. 1).
    ``orient``: potential_scale · path length − gain_scale · size + orientation_scale · |turn|,
                the turn being between the heading and the path's first segment (paper eq. 3):
                toward the point the follower will steer to, the first path point farther than
                ``steer_tolerance`` (the follower's waypoint tolerance).  Measured to a path point
                inside the tolerance instead, the turn the cost saw and the turn the robot made
                differed by up to 50°; turning lowered another goal's cost, and two goals swapped
                every second for three minutes (bench31/22 orient).

    The size is the frontier's length, or with ``explore.gain_measure`` "area" the unknown area
    behind it (:func:`frontier_gain`).

    Args:
        frontier: the frontier.
        pose: robot (x, y, yaw).
        cfg: the explore configuration.
        path: the planned path to the centroid (needed when ``cfg.use_path_cost``).
        path_length: its length (m); computed from ``path`` when omitted.
        steer_tolerance: the follower's waypoint tolerance (m).

    Returns:
        The cost; ``inf`` when the path cost is asked for and there is no path.
    """
    x, y, _ = pose
    if cfg.use_path_cost:
        if not path:
            return math.inf
        dist = path_length if path_length is not None else sum(
            math.dist(p, q) for p, q in zip(path, path[1:]))
        first = steering_point(path, (x, y), steer_tolerance) or frontier.centroid
    else:
        dist = math.hypot(frontier.centroid[0] - x, frontier.centroid[1] - y)
        first = frontier.centroid
    cost = cfg.potential_scale * dist - cfg.gain_scale * frontier_gain(frontier, cfg)
    if cfg.orientation_scale:
        cost += cfg.orientation_scale * turn_angle(pose, first)
    return float(cost)
