"""Multi-scale RGB-D odometry with the image pyramids built in numpy: bit-identical in every run.

Open3D's ``rgbd_odometry_multi_scale`` builds its pyramids with Intel IPP (grey conversion,
Gaussian blur, Sobel, bilateral filter) in buffers it allocates itself, and IPP's vector code
gives results that depend on where in memory an image lies: two copies of one frame, 16 bytes
apart, blur to different last bits.  The heap's layout depends on everything the process did
before, so a recording and its replay (or two recordings) registered the same frames to
different poses.  Here every image the solver reads is computed by numpy, element by element in
a fixed order, and only Open3D's per-pixel kernels (vertex and normal maps) and its
Gauss-Newton steps (``compute_odometry_result_*``) run in Open3D.

The pyramid follows Open3D's (``RGBDOdometryMultiScale*``, 0.19-0.20): depth clipped to
(0, depth_max) with NaN elsewhere; depth halved by the ICPCUDA rule (5×5 weights 0.375 / 0.25 /
0.0625 over the neighbours within twice the outlier distance of the centre); intensity
``0.299 R + 0.587 G + 0.114 B``, blurred by a 5×5 Gaussian (σ = 1, edge pixels repeated) and
halved by keeping even pixels; 3×3 Sobel gradients; for point-to-plane, target normals from a
5×5 bilateral filter (value σ 5, distance σ 10) of the depth.  Each step matches Open3D's own to
float rounding, except the bilateral filter, where IPP's differs in detail.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import open3d as o3d
import open3d.core as o3c

from replay.slam.planar import gray  # 0.299 R + 0.587 G + 0.114 B in float32, Open3D's (IPP's) weights

_od = o3d.t.pipelines.odometry
_G5 = np.exp(-np.arange(-2, 3, dtype=np.float64) ** 2 / 2.0)
_G5 = (_G5 / _G5.sum()).astype(np.float32)
_PYR_W = np.array([0.0625, 0.25, 0.375, 0.25, 0.0625], np.float32)
_PYR_W25 = np.outer(_PYR_W, _PYR_W).reshape(-1).astype(np.float32)


def blur5(img: np.ndarray) -> np.ndarray:
    """5×5 Gaussian (σ = 1), separable, edge pixels repeated (Open3D's ``filter_gaussian(5, 1)``)."""
    p = np.pad(img, 2, mode="edge")
    k = _G5
    r = k[0] * p[:, :-4] + k[1] * p[:, 1:-3] + k[2] * p[:, 2:-2] + k[3] * p[:, 3:-1] + k[4] * p[:, 4:]
    return k[0] * r[:-4] + k[1] * r[1:-3] + k[2] * r[2:-2] + k[3] * r[3:-1] + k[4] * r[4:]


def pyrdown(img: np.ndarray) -> np.ndarray:
    """Blurred, then every other pixel (Open3D's ``pyrdown``)."""
    h, w = img.shape[0] // 2, img.shape[1] // 2
    return np.ascontiguousarray(blur5(img)[0:2 * h:2, 0:2 * w:2])


def sobel(img: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """3×3 Sobel x and y derivatives, unscaled, edge pixels repeated (Open3D's ``filter_sobel(3)``);
    NaN (missing depth) spreads to the pixels it touches."""
    p = np.pad(img, 1, mode="edge")
    dx = (p[:-2, 2:] - p[:-2, :-2]) + 2 * (p[1:-1, 2:] - p[1:-1, :-2]) + (p[2:, 2:] - p[2:, :-2])
    dy = (p[2:, :-2] - p[:-2, :-2]) + 2 * (p[2:, 1:-1] - p[:-2, 1:-1]) + (p[2:, 2:] - p[:-2, 2:])
    return dx.astype(np.float32), dy.astype(np.float32)


def pyrdown_depth(depth: np.ndarray, depth_diff: float) -> np.ndarray:
    """Depth halved: at each even pixel with depth, the weighted mean of its 5×5 neighbours
    within ``depth_diff`` of it (weights 0.0625, 0.25, 0.375, 0.25, 0.0625 per axis); NaN where
    the centre has none (Open3D's ``PyrDownDepth``)."""
    h, w = depth.shape[0] // 2, depth.shape[1] // 2
    p = np.pad(depth, 2, mode="constant", constant_values=np.nan)
    # the 25 neighbours of every output pixel, one plane each; sums run plane by plane, in order
    nb = np.stack([p[dy:dy + 2 * h:2, dx:dx + 2 * w:2] for dy in range(5) for dx in range(5)])
    centre = nb[12]
    with np.errstate(invalid="ignore"):
        ok = np.abs(nb - centre) < np.float32(depth_diff)     # False where either is NaN
        wgt = np.where(ok, _PYR_W25[:, None, None], np.float32(0))
        out = np.add.reduce(np.where(ok, nb, np.float32(0)) * wgt, axis=0) / np.add.reduce(wgt, axis=0)
    out[np.isnan(centre)] = np.nan
    return out.astype(np.float32)


def bilateral5(depth: np.ndarray, value_sigma: float = 5.0, dist_sigma: float = 10.0) -> np.ndarray:
    """5×5 bilateral filter of a depth image (edge pixels repeated; NaN spreads)."""
    h, w = depth.shape
    p = np.pad(depth, 2, mode="edge")
    total = np.zeros((h, w), np.float32)
    weight = np.zeros((h, w), np.float32)
    for dy in range(-2, 3):
        for dx in range(-2, 3):
            q = p[2 + dy:2 + dy + h, 2 + dx:2 + dx + w]
            d = q - depth
            wgt = (np.exp(-(d * d) / np.float32(2 * value_sigma ** 2))
                   * np.float32(math.exp(-(dx * dx + dy * dy) / (2 * dist_sigma ** 2)))).astype(np.float32)
            total += wgt * q
            weight += wgt
    with np.errstate(invalid="ignore"):
        return (total / weight).astype(np.float32)


def _vertex_map(depth: np.ndarray, K: o3c.Tensor) -> o3c.Tensor:
    # o3c.Tensor(array) copies: the vertex map kernel is per pixel, wherever the copy lies.
    # (Open3D's stubs make o3c.Tensor's dtype and device required: they default to the array's.)
    return o3d.t.geometry.Image(o3c.Tensor(  # type: ignore[call-overload]
        np.ascontiguousarray(depth[..., None], dtype=np.float32))).create_vertex_map(K, math.nan).as_tensor()


@dataclass
class Level:
    """One pyramid level of one frame: what any odometry method reads of it."""

    depth: np.ndarray                       # (h, w) float32, NaN where missing or beyond range
    intensity: np.ndarray                   # (h, w) float32
    K: o3c.Tensor                           # 3×3 float64 intrinsics of this level
    _cache: dict | None = None

    def get(self, name: str):
        """Tensors for the solver, made on first use: depth, intensity, vertex, normal,
        depth_dx, depth_dy, intensity_dx, intensity_dy."""
        if self._cache is None:
            self._cache = {}
        c = self._cache
        if name not in c:
            if name == "depth":
                self._put("depth", self.depth)
            elif name == "intensity":
                self._put("intensity", self.intensity)
            elif name == "vertex":
                c[name] = _vertex_map(self.depth, self.K)
            elif name == "normal":
                smooth = _vertex_map(bilateral5(self.depth), self.K)
                c[name] = o3d.t.geometry.Image(smooth).create_normal_map(math.nan).as_tensor()
            elif name in ("depth_dx", "depth_dy"):
                gx, gy = sobel(self.depth)
                self._put("depth_dx", gx)
                self._put("depth_dy", gy)
            elif name in ("intensity_dx", "intensity_dy"):
                gx, gy = sobel(self.intensity)
                self._put("intensity_dx", gx)
                self._put("intensity_dy", gy)
            else:
                raise KeyError(name)
        return c[name]

    def _put(self, name: str, image: np.ndarray) -> None:
        # the tensor shares the array's memory: the array is kept beside it
        arr = np.ascontiguousarray(image, dtype=np.float32)[..., None]
        assert self._cache is not None  # made by get
        self._cache[name + "/array"] = arr
        self._cache[name] = o3c.Tensor.from_numpy(arr)


class FramePyramid:
    """A frame's levels (``levels[0]`` the finest), built once and reused for every registration against it."""

    def __init__(self, color01: np.ndarray, depth: np.ndarray, K: np.ndarray, depth_max: float,
                 levels: int, depth_diff: float):
        d = np.asarray(depth, np.float32)
        with np.errstate(invalid="ignore"):
            d = np.where((d > 0) & (d < np.float32(depth_max)), d, np.float32(np.nan)).astype(np.float32)
        inten = gray(np.asarray(color01, np.float32))
        Kc = np.asarray(K, np.float64).copy()
        self.levels: list[Level] = []
        for i in range(levels):
            self.levels.append(Level(d, inten, o3c.Tensor(Kc.copy())))  # type: ignore[call-overload]  # see _vertex_map
            if i != levels - 1:
                d = pyrdown_depth(d, 2 * depth_diff)
                inten = pyrdown(inten)
                Kc = Kc / 2
                Kc[2, 2] = 1.0


def _relative(prev: float, new: float) -> float:
    if prev == 0:
        return math.inf if new != prev else math.nan
    return abs(prev - new) / prev


def multi_scale(source: FramePyramid, target: FramePyramid, init: np.ndarray, criteria: list,
                method: str, depth_outlier: float, depth_huber: float, intensity_huber: float):
    """Coarse-to-fine Gauss-Newton, Open3D's loop: at each level up to ``max_iteration`` steps,
    stopping early when fitness and inlier RMSE both change by less than the criterion's
    relative thresholds.

    Args:
        criteria: Open3D ``OdometryConvergenceCriteria``, one per level, coarsest first (Open3D's
            order); the pyramid has at least as many levels.
        method: ``point_to_plane``, ``intensity`` or ``hybrid``.

    Returns:
        (4×4 source-to-target transform in the camera frame, fitness, inlier RMSE).

    Raises:
        RuntimeError: Open3D's "Singular 6x6 linear system" (too little structure or texture).
    """
    n = len(criteria)
    T = o3c.Tensor(np.asarray(init, np.float64))  # type: ignore[call-overload]  # see _vertex_map
    fitness, rmse = 1.0, 0.0
    for k, crit in enumerate(criteria):     # as in Open3D: the first criterion is the coarsest level's
        s, t = source.levels[n - 1 - k], target.levels[n - 1 - k]
        for _ in range(int(crit.max_iteration)):
            if method == "point_to_plane":
                d = _od.compute_odometry_result_point_to_plane(
                    s.get("vertex"), t.get("vertex"), t.get("normal"), s.K, T, depth_outlier, depth_huber)
            elif method == "intensity":
                d = _od.compute_odometry_result_intensity(
                    s.get("depth"), t.get("depth"), s.get("intensity"), t.get("intensity"),
                    t.get("intensity_dx"), t.get("intensity_dy"), s.get("vertex"), s.K, T,
                    depth_outlier, intensity_huber)
            elif method == "hybrid":
                d = _od.compute_odometry_result_hybrid(
                    s.get("depth"), t.get("depth"), s.get("intensity"), t.get("intensity"),
                    t.get("depth_dx"), t.get("depth_dy"), t.get("intensity_dx"), t.get("intensity_dy"),
                    s.get("vertex"), s.K, T, depth_outlier, depth_huber, intensity_huber)
            else:
                raise ValueError(f"unknown odometry method {method!r}")
            T = d.transformation.matmul(T)
            if (_relative(fitness, d.fitness) < crit.relative_fitness
                    and _relative(rmse, d.inlier_rmse) < crit.relative_rmse):
                break
            fitness, rmse = float(d.fitness), float(d.inlier_rmse)
    return T.numpy(), fitness, rmse
