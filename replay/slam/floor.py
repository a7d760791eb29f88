"""The camera's height above the floor, from depth alone (for recordings that do not say).

SLAM's grid lifts every depth pixel with the camera's mount height (``base_link`` is the
floor below a level camera).  A recording from another robot seldom states it, but the
floor is in view.  Every horizontal surface is a spike in the points' heights along the
true vertical, so the vertical is searched for (pitch and roll, coarse to fine), and the
floor is the lowest level that holds a share of the points (a table top may fill more of
the view, nothing lies below the floor), refined by least squares.  The height is the
camera's distance to it; the plane's tilt from level is reported, since SLAM assumes a
level camera.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Iterable

import numpy as np

from replay.camera import PinholeCamera


@dataclass(frozen=True)
class FloorEstimate:
    height_m: float          # camera centre to floor plane
    tilt_deg: float          # floor normal against the optical frame's −y axis
    frames: int              # depth images whose points were pooled
    inlier_share: float      # share of the pooled points on the floor level

    def describe(self, seen: int) -> str:
        """Where the height came from, as the commands say it (``seen``: the frames looked at)."""
        return f"depth: the floor plane in {self.frames} of the first {seen} frames, tilt {self.tilt_deg:.1f}°"


def _normals(pitch: np.ndarray, roll: np.ndarray) -> np.ndarray:
    """Unit 'up' vectors in the optical frame (−y when level) tilted by pitch and roll (rad)."""
    P, R = np.meshgrid(pitch, roll, indexing="ij")
    n = np.stack([np.sin(R) * np.cos(P), -np.cos(R) * np.cos(P), np.sin(P)], axis=-1).reshape(-1, 3)
    return n / np.linalg.norm(n, axis=1, keepdims=True)


def _sharpest(points: np.ndarray, normals: np.ndarray, tol: float) -> np.ndarray:
    """The normal along which the points' heights pile up most in one level: every
    horizontal surface (floor, table tops) is a spike only along the true vertical."""
    best, best_score = normals[0], -1
    for k in range(0, len(normals), 256):
        H = -(points @ normals[k:k + 256].T)                 # (N, K) heights
        bins = np.floor(H / tol).astype(np.int64)
        bins -= bins.min(axis=0)
        for c in range(bins.shape[1]):
            score = int(np.bincount(bins[:, c]).max())
            if score > best_score:
                best, best_score = normals[k + c], score
    return best


def estimate_floor(depths: Iterable[np.ndarray], camera: PinholeCamera, *, range_max: float = 6.0,
                   stride: int = 4, tol: float = 0.02, max_tilt_deg: float = 20.0,
                   min_share: float = 0.02, seed: int = 0) -> FloorEstimate | None:
    """The floor under the camera, from depth images (uint16 mm or float metres).

    The camera rides a level robot, so the floor is the same plane in every frame's camera
    coordinates: the frames' points are pooled, the vertical is the direction (within
    ``max_tilt_deg`` of the optical frame's −y) along which their heights pile up most, and
    the floor is the lowest level holding ``min_share`` of them (a table top may fill more
    of the view, but nothing lies below the floor), refined by least squares.  Returns None
    when no level does.  Deterministic (a fixed seed for the subsample).
    """
    rng = np.random.default_rng(seed)
    pooled, frames = [], 0
    for depth in depths:
        z = depth.astype(np.float64) / (1000.0 if depth.dtype == np.uint16 else 1.0)
        h, w = z.shape
        v0 = h // 2
        vs, us = np.mgrid[v0:h:stride, 0:w:stride]
        zz = z[v0:h:stride, 0:w:stride]
        ok = np.isfinite(zz) & (zz > 0.05) & (zz < range_max)
        if np.count_nonzero(ok) < 50:
            continue
        zz, us, vs = zz[ok], us[ok], vs[ok]
        pooled.append(np.stack([(us - camera.cx) / camera.fx * zz, (vs - camera.cy) / camera.fy * zz, zz], axis=1))
        frames += 1
    if not pooled:
        return None
    # the camera is fixed on a level robot: the floor lies in the same place in every frame's
    # camera coordinates, so the frames' points are pooled before any plane is fitted
    pts = np.concatenate(pooled)
    if len(pts) > 20000:
        pts = pts[rng.choice(len(pts), 20000, replace=False)]
    # coarse to fine over the camera's pitch and roll: 1° steps, then 0.1°
    t = math.radians(max_tilt_deg)
    coarse = np.arange(-t, t + 1e-9, math.radians(1.0))
    n = _sharpest(pts, _normals(coarse, coarse), tol)
    p0, r0 = math.asin(float(n[2])), math.atan2(float(n[0]), float(-n[1]))
    fine = np.arange(-1.0, 1.0 + 1e-9, 0.1) * math.pi / 180
    n = _sharpest(pts, _normals(p0 + fine, r0 + fine), tol / 2)
    tilt = math.degrees(math.acos(min(1.0, float(-n[1]))))
    heights_all = -(pts @ n)
    heights = heights_all[heights_all > 0.02]
    if heights.size < 50:
        return None
    bins = np.floor(heights / tol).astype(np.int64)
    lo = int(bins.min())
    counts = np.bincount(bins - lo)
    support = counts + np.concatenate([counts[1:], [0]]) + np.concatenate([[0], counts[:-1]])
    good = np.flatnonzero(support >= max(50, min_share * heights.size))
    if good.size == 0:
        return None
    level = (int(good.max()) + lo + 0.5) * tol
    floor = pts[np.abs(heights_all - level) < 1.5 * tol]
    # refined by least squares on that level's points (twice, each time on a thinner slab)
    for slab in (tol, tol / 2):
        c = floor.mean(axis=0)
        nn = np.linalg.svd(floor - c, full_matrices=False)[2][2]
        nn = nn if nn[1] < 0 else -nn
        if math.degrees(math.acos(min(1.0, float(nn @ n)))) > 3.0:
            break   # not a plane: keep the searched vertical
        n = nn
        d = -float(n @ c)
        floor = pts[np.abs(pts @ n + d) < slab]
        if len(floor) < 50:
            return None
    on = -(floor @ n)
    tilt = math.degrees(math.acos(min(1.0, float(-n[1]))))
    return FloorEstimate(float(np.median(on)), tilt, frames, float(on.size / heights.size))
