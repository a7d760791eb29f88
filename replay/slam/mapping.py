"""Occupancy grid: a 2D scan per keyframe from depth, fused into a global grid at keyframe poses.

A keyframe's scan lives in its own base_link frame: obstacle points (depth points in the
robot's height band), floor points, and ray ends (per bearing, the nearest obstacle or
else the farthest floor point).  The global grid keeps hit and free counts per cell;
a keyframe is added at its pose and, when the pose graph moves it, subtracted at the
old pose and added at the new one, so the map follows the optimised poses.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from replay.camera import PinholeCamera
from replay.geometry import base_to_camera_optical, delta_between
from replay.grid import FREE, OCCUPIED, UNKNOWN, OccupancyGrid

_BEARING_BIN = math.radians(0.5)
# a ray clears its samples every _RAY_STEP cells from the robot, up to _RAY_END_MARGIN cells
# short of its end (the end cell itself is the obstacle): GlobalGrid.add, and the samples
# ScanBuilder's stop tests
_RAY_STEP = 0.5
_RAY_END_MARGIN = 0.75


@dataclass
class Scan:
    """A keyframe's 2D evidence in its base_link frame (float32 (N, 2) arrays of x, y)."""

    hits: np.ndarray
    floor: np.ndarray
    ray_ends: np.ndarray


class ScanBuilder:
    """Turns a depth image into a :class:`Scan` (vectorised; a few hundred µs at 160×120)."""

    @classmethod
    def from_config(cls, c, camera: PinholeCamera, mount_height: float) -> "ScanBuilder":
        """The scan builder of a :class:`~replay.slam.config.SlamConfig`'s Grid/* parameters."""
        return cls(camera, mount_height, c.grid_cell_size, c.grid_range_min, c.grid_range_max,
                   c.grid_min_obstacle_height, c.grid_max_obstacle_height, c.grid_decimation,
                   c.grid_ray_tracing, c.grid_depth_edge_step, c.grid_ray_stop)

    def __init__(self, camera: PinholeCamera, mount_height: float, cell: float, range_min: float,
                 range_max: float, min_height: float, max_height: float, decimation: int,
                 ray_tracing: bool, edge_step: float = 0.0, ray_stop: bool = False):
        d = int(decimation)
        vs, us = np.mgrid[0:camera.height:d, 0:camera.width:d]
        self.sel = (slice(0, camera.height, d), slice(0, camera.width, d))
        # unit rays in base_link: optical (x right, y down, z fwd) -> base (x fwd, y left, z up)
        xo = (us - camera.cx) / camera.fx
        yo = (vs - camera.cy) / camera.fy
        T = base_to_camera_optical(mount_height)
        R = T[:3, :3]
        self.ray = np.stack([xo, yo, np.ones_like(xo)], axis=-1) @ R.T  # per unit z-depth
        self.h = mount_height
        self.cell = cell
        self.range_min, self.range_max = range_min, range_max
        self.min_h, self.max_h = min_height, max_height
        self.ray_tracing = ray_tracing
        self.edge_step = float(edge_step)
        self.ray_stop = bool(ray_stop)

    def build(self, depth: np.ndarray) -> Scan:
        z = depth[self.sel]
        valid = (z > 0) & (z >= self.range_min) & (z <= self.range_max)
        if self.edge_step > 0:
            valid &= ~depth_edges(z, self.edge_step)
        p = self.ray[valid] * z[valid][:, None]
        height = p[:, 2] + self.h
        obst = (height >= self.min_h) & (height <= self.max_h)
        ground = height < self.min_h
        hits = _unique_cells(p[obst, :2], self.cell)
        floor = _unique_cells(p[ground, :2], self.cell)
        ray_ends = np.zeros((0, 2), np.float32)
        if self.ray_tracing and (len(hits) or len(floor)):
            pts = np.concatenate([hits, floor])
            is_hit = np.r_[np.ones(len(hits), bool), np.zeros(len(floor), bool)]
            rng = np.hypot(pts[:, 0], pts[:, 1])
            b = np.floor(np.arctan2(pts[:, 1], pts[:, 0]) / _BEARING_BIN).astype(np.int64)
            # per bearing: the nearest obstacle if any, else the farthest floor point
            key = np.where(is_hit, rng, 1e3 - rng)
            order = np.lexsort((key, b))
            first = np.r_[True, b[order][1:] != b[order][:-1]]
            ray_ends = pts[order[first]]
            if self.ray_stop and len(hits):
                ray_ends = self._stop_at_hits(ray_ends, hits)
        return Scan(hits, floor, ray_ends.astype(np.float32))

    def _stop_at_hits(self, ends: np.ndarray, hits: np.ndarray) -> np.ndarray:
        """Each ray end moved back to the first of the scan's own obstacle cells its 2D ray crosses.

        A bearing's ray end (its nearest obstacle, else its farthest floor point) can lie beyond
        an obstacle whose cells fell in the neighbouring bearing bins: obstacle points are cell
        centres, 5 cm apart, and from 4 m on the decimated pixels' bearings are further apart
        than the 0.5° bins.  Traced in bench31/08's scripted loop: from 5 m away the south wall
        was seen over a sofa 0.85 m high (below the camera at 1.25 m), and the rays to the wall
        cleared 165 of the sofa's cells, none with depth to 4 m.  The samples tested are those
        :meth:`GlobalGrid.add` clears (every half cell, in the scan's own frame), so a ray now
        stops just before the obstacle cell it reaches, or the one-cell gap between two.
        """
        step = self.cell * _RAY_STEP
        length = np.hypot(ends[:, 0], ends[:, 1]).astype(np.float64)
        f = np.arange(int(np.ceil(length.max() / step)) + 1) * step
        unit = ends / np.maximum(length, 1e-9)[:, None]
        c = np.floor(unit[:, None, :] * f[None, :, None] / self.cell).astype(np.int64)
        h = np.floor(hits / self.cell).astype(np.int64)
        lo = np.minimum(c.reshape(-1, 2).min(axis=0), h.min(axis=0)) - 1
        hi = np.maximum(c.reshape(-1, 2).max(axis=0), h.max(axis=0)) + 1
        hit = np.zeros(hi - lo + 1, bool)
        hit[h[:, 0] - lo[0], h[:, 1] - lo[1]] = True
        # a cell between two obstacle cells (across, along or diagonally) is the surface too: at
        # 5 m the decimated pixels fall two cells apart, and a ray went through the gap
        gap = np.zeros_like(hit)
        for (a0, a1), (b0, b1) in (((0, 1), (2, 1)), ((1, 0), (1, 2)), ((0, 0), (2, 2)), ((0, 2), (2, 0))):
            gap[1:-1, 1:-1] |= hit[a0:a0 + gap.shape[0] - 2, a1:a1 + gap.shape[1] - 2] & \
                hit[b0:b0 + gap.shape[0] - 2, b1:b1 + gap.shape[1] - 2]
        blocked = (hit | gap)[c[..., 0] - lo[0], c[..., 1] - lo[1]]
        blocked &= f[None, :] < (length[:, None] - self.cell * _RAY_END_MARGIN)
        stop = blocked.any(axis=1)
        if not stop.any():
            return ends
        first = np.argmax(blocked, axis=1)
        out = ends.astype(np.float64)
        # the new end clears the samples before the blocked one, and not that one
        out[stop] = unit[stop] * (f[first[stop]] + (_RAY_END_MARGIN - _RAY_STEP / 2) * self.cell)[:, None]
        return out


def depth_edges(z: np.ndarray, step: float) -> np.ndarray:
    """Pixels whose depth differs from a 4-neighbour's by more than ``step`` times their own.

    A network blurs a depth edge into a ramp, and a sensor's edge pixels mix the two sides
    ("flying pixels"): either way the points lie in the free space between the surfaces.
    Missing pixels (0) neither count as neighbours nor are marked.
    """
    z = np.asarray(z, np.float32)
    out = np.zeros(z.shape, bool)
    for axis in (0, 1):
        a = z[:-1] if axis == 0 else z[:, :-1]
        b = z[1:] if axis == 0 else z[:, 1:]
        d = np.abs(a - b)
        both = (a > 0) & (b > 0)
        ea = both & (d > step * a)
        eb = both & (d > step * b)
        if axis == 0:
            out[:-1] |= ea
            out[1:] |= eb
        else:
            out[:, :-1] |= ea
            out[:, 1:] |= eb
    return out


def _unique_cells(xy: np.ndarray, cell: float) -> np.ndarray:
    """One representative point (the cell centre) per occupied local cell, sorted."""
    if len(xy) == 0:
        return np.zeros((0, 2), np.float32)
    c = np.floor(xy / cell).astype(np.int64)
    lo = c.min(axis=0)
    span = int(c[:, 1].max() - lo[1]) + 1
    # one int64 key per cell, ordered like the (x, y) rows: np.unique(axis=0) without its lexsort
    key = np.unique((c[:, 0] - lo[0]) * span + (c[:, 1] - lo[1]))
    c = np.stack([key // span + lo[0], key % span + lo[1]], axis=1)
    return ((c + 0.5) * cell).astype(np.float32)


class GlobalGrid:
    """Hit/free counts over a growing window of cells; emits an :class:`OccupancyGrid`."""

    def __init__(self, cell: float, occupied_ratio: float, margin_cells: int = 40):
        self.cell = cell
        self.ratio = occupied_ratio
        self.margin = margin_cells
        self.hits = np.zeros((0, 0), np.int32)
        self.free = np.zeros((0, 0), np.int32)
        self.r0 = self.c0 = 0   # global cell index of array element (0, 0)

    def _ensure(self, rows: np.ndarray, cols: np.ndarray) -> None:
        if rows.size == 0:
            return
        lo_r, hi_r, lo_c, hi_c = int(rows.min()), int(rows.max()), int(cols.min()), int(cols.max())
        H, W = self.hits.shape
        if H and lo_r >= self.r0 and hi_r < self.r0 + H and lo_c >= self.c0 and hi_c < self.c0 + W:
            return
        if H == 0:
            nr0, nc0 = lo_r - self.margin, lo_c - self.margin
            nr1, nc1 = hi_r + self.margin + 1, hi_c + self.margin + 1
        else:
            nr0 = min(self.r0, lo_r - self.margin) if lo_r < self.r0 else self.r0
            nc0 = min(self.c0, lo_c - self.margin) if lo_c < self.c0 else self.c0
            nr1 = max(self.r0 + H, hi_r + self.margin + 1) if hi_r >= self.r0 + H else self.r0 + H
            nc1 = max(self.c0 + W, hi_c + self.margin + 1) if hi_c >= self.c0 + W else self.c0 + W
        for name in ("hits", "free"):
            old = getattr(self, name)
            new = np.zeros((nr1 - nr0, nc1 - nc0), np.int32)
            if H:
                new[self.r0 - nr0:self.r0 - nr0 + H, self.c0 - nc0:self.c0 - nc0 + W] = old
            setattr(self, name, new)
        self.r0, self.c0 = nr0, nc0

    def _cells(self, xy: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        c = np.floor(xy / self.cell).astype(np.int64)
        return c[:, 1], c[:, 0]

    def add(self, scan: Scan, pose: np.ndarray, weight: int = 1) -> None:
        """Fuse a scan taken at ``pose`` (4×4 base_link in map); ``weight=-1`` removes it again."""
        R = pose[:2, :2]
        t = pose[:2, 3]
        hits = scan.hits @ R.T + t
        free_pts = [scan.floor @ R.T + t]
        if len(scan.ray_ends):
            ends = scan.ray_ends.astype(np.float64) @ R.T + t
            step = self.cell * _RAY_STEP
            length = np.hypot(*(ends - t).T)
            n = int(np.ceil(length.max() / step)) if len(length) else 0
            if n > 0:
                # samples strictly before each end: the end cell itself is the obstacle
                f = np.arange(n) * step
                frac = f[None, :] / np.maximum(length[:, None], 1e-9)
                keep = f[None, :] < (length[:, None] - self.cell * _RAY_END_MARGIN)
                samp = t + frac[..., None] * (ends - t)[:, None, :]
                free_pts.append(samp[keep])
        hr, hc = self._cells(hits)
        fp = np.concatenate(free_pts) if free_pts else np.zeros((0, 2))
        fr, fc = self._cells(fp)
        self._ensure(np.r_[hr, fr], np.r_[hc, fc])
        W = self.hits.shape[1]
        np.add.at(self.hits.reshape(-1), (hr - self.r0) * W + (hc - self.c0), weight)
        # a cell counts once per scan, however many rays cross it
        seen = np.zeros(self.free.size, bool)
        seen[(fr - self.r0) * W + (fc - self.c0)] = True
        self.free.reshape(-1)[seen] += weight

    def to_grid(self) -> OccupancyGrid | None:
        """The fused map (-1 / 0 / 100) over the window of cells seen so far."""
        if self.hits.size == 0:
            return None
        data = np.full(self.hits.shape, UNKNOWN, np.int8)
        data[self.free > 0] = FREE
        data[(self.hits > 0) & (self.hits >= self.ratio * self.free)] = OCCUPIED
        return OccupancyGrid(data=data, resolution=self.cell,
                             origin=(self.c0 * self.cell, self.r0 * self.cell))


class KeyframeMap:
    """The grid of every keyframe's scan at its current pose in the pose graph.

    :meth:`update` adds the scans of new keyframes and moves those the graph shifted by more
    than half a cell or 0.3°: subtracted at the old pose, added at the new one.
    """

    def __init__(self, cell: float, occupied_ratio: float):
        self.cell = cell
        self.grid = GlobalGrid(cell, occupied_ratio)
        self._placed: list[np.ndarray] = []   # the pose each keyframe's scan is fused at

    def update(self, scans: list[Scan], poses: list[np.ndarray]) -> None:
        """Bring the grid to keyframe ``k``'s scan ``scans[k]`` at ``poses[k]``, for every k."""
        for k, (scan, new) in enumerate(zip(scans, poses)):
            if k >= len(self._placed):
                self.grid.add(scan, new)
                self._placed.append(new)
                continue
            old = self._placed[k]
            dt, dr = delta_between(old, new)
            if dt > 0.5 * self.cell or dr > math.radians(0.3):
                self.grid.add(scan, old, -1)
                self.grid.add(scan, new, +1)
                self._placed[k] = new

    def to_grid(self) -> OccupancyGrid | None:
        return self.grid.to_grid()
