"""Dense RGB-D registration with Open3D's tensor odometry, constrained to the floor plane.

Everything here works in base_link terms: a registration takes the motion guess of
the current base_link in the reference one and returns the estimate, projected to
SE(2) (the camera height is known and the robot drives on a floor), plus the
out-of-plane part of the raw 6-DoF estimate as a plausibility measure.
"""

from __future__ import annotations

import math
import threading
from dataclasses import dataclass

import numpy as np
import open3d as o3d
import open3d.core as o3c

from replay.camera import PinholeCamera
from replay.geometry import base_to_camera_optical, matrix_to_se2, se2_to_matrix, shifted_along

_od = o3d.t.pipelines.odometry
# Open3D's dense methods, solved by replay.slam.pyramids.multi_scale on numpy-built pyramids
METHODS = ("point_to_plane", "intensity", "hybrid")
PLANAR = "planar_intensity"  # replay/slam/planar.py: direct photometric alignment in SE(2)
PLANAR_ICP = "planar_point_to_plane"  # replay/slam/planar_icp.py: point-to-plane in SE(2), with a prior


def pin_threads() -> None:
    """One CPU thread for Open3D and OpenCV: reductions then sum in a fixed order (bit-identical
    runs; the image pyramids the solver reads are numpy's, replay.slam.pyramids)."""
    import cv2

    o3d.utility.set_max_threads(1)
    o3d.utility.set_verbosity_level(o3d.utility.VerbosityLevel.Error)
    cv2.setNumThreads(1)


def make_rgbd(rgb: np.ndarray, depth: np.ndarray) -> o3d.t.geometry.RGBDImage:
    """Open3D tensor RGB-D image: colour float32 in [0, 1], depth float32 metres (0 = missing)."""
    # one pass (the same float32 products as astype then multiply, at a fifth of the time);
    # Open3D's stubs make o3c.Tensor's dtype and device required: they default to the array's
    color = o3d.t.geometry.Image(o3c.Tensor(  # type: ignore[call-overload]
        np.multiply(rgb, np.float32(1.0 / 255.0), dtype=np.float32)))
    return o3d.t.geometry.RGBDImage(color, o3d.t.geometry.Image(o3c.Tensor(depth)))  # type: ignore[call-overload]


@dataclass
class Registration:
    """One dense registration of a frame (source) against a reference (target)."""

    T: np.ndarray            # 4×4 planar pose of the source base_link in the target base_link
    fitness: float           # inlier fraction reported by Open3D
    inlier_rmse: float
    out_of_plane: float      # max of |z| (m), |roll|, |pitch| (rad) of the raw 6-DoF estimate
    solved: bool             # False when Open3D gave up (singular system)


class Odometry:
    """Frame-to-reference dense odometry for one camera.

    Args:
        camera: intrinsics of the images registered.
        mount_height: camera height above the floor (m).
        strategy: ``point_to_plane``, ``intensity`` or ``hybrid``.
        depth_max: depth (m) beyond which pixels are ignored.
        iterations: iterations per pyramid level, coarsest first (Open3D's order).
        planar: project estimates to SE(2).
        depth_outlier, depth_huber: Open3D's depth_outlier_trunc and depth_huber_delta (m).
        planar_icp_prior: weight of ``planar_point_to_plane``'s prior toward the guess
            (Odom/PlanarFallback).
    """

    def __init__(self, camera: PinholeCamera, mount_height: float, strategy: str, depth_max: float,
                 iterations: list[int], planar: bool = True,
                 fallback_iterations: list[int] | None = None, depth_outlier: float = 0.07,
                 depth_huber: float = 0.05, planar_icp_prior: float = 0.01):
        self.camera = camera
        self.T_bc = base_to_camera_optical(mount_height)
        self.T_cb = np.linalg.inv(self.T_bc)
        self.method = strategy
        # made-once values of the frames registered (their pyramids), per thread: a loop detection
        # may run beside the tracking (Rtabmap/DetectionThread), and the values fill themselves in
        # as they are read (replay.slam.pyramids.Level)
        self._local = threading.local()
        self.depth_max = float(depth_max)
        self.criteria = [_od.OdometryConvergenceCriteria(int(n)) for n in iterations]
        self.fallback_criteria = [_od.OdometryConvergenceCriteria(int(n))
                                  for n in (fallback_iterations or iterations)]
        self.depth_outlier = float(depth_outlier)
        self.depth_huber = float(depth_huber)
        self.intensity_huber = 0.1   # Open3D's default intensity_huber_delta
        self._levels = max(len(self.criteria), len(self.fallback_criteria))
        self.planar = planar
        self.planar_icp_prior = float(planar_icp_prior)   # planar_point_to_plane's prior toward the guess

    def register(self, source: o3d.t.geometry.RGBDImage, target: o3d.t.geometry.RGBDImage,
                 guess: np.ndarray, method: str | None = None) -> Registration:
        """Estimate the pose of ``source``'s base_link in ``target``'s, starting from ``guess``.

        Args:
            method: a strategy name overriding the default one (other than the default: run with the
                fallback iterations).
        """
        from replay.slam.pyramids import multi_scale

        meth = self.method if method is None else method
        crit = self.criteria if meth == self.method else self.fallback_criteria
        if meth == PLANAR:
            return self._register_planar(source, target, guess, crit)
        if meth == PLANAR_ICP:
            return self._register_planar_icp(source, target, guess, crit)
        init = self.T_cb @ guess @ self.T_bc
        try:
            T_cam, fitness, rmse = multi_scale(self._frame(source), self._frame(target), init, crit, meth,
                                               self.depth_outlier, self.depth_huber, self.intensity_huber)
        except RuntimeError:
            # "Singular 6x6 linear system": too little structure or texture to solve
            return Registration(guess.copy(), 0.0, 0.0, 0.0, False)
        T6 = self.T_bc @ T_cam @ self.T_cb
        roll = math.atan2(T6[2, 1], T6[2, 2])
        pitch = math.asin(max(-1.0, min(1.0, -T6[2, 0])))
        oop = max(abs(T6[2, 3]), abs(roll), abs(pitch))
        T = se2_to_matrix(*matrix_to_se2(T6)) if self.planar else T6
        return Registration(T, float(fitness), float(rmse), float(oop), True)

    def _frame(self, rgbd: o3d.t.geometry.RGBDImage):
        """The frame's numpy-built pyramid for Open3D's methods (replay.slam.pyramids)."""
        from replay.slam.pyramids import FramePyramid

        return _cached(self._store("frames"), rgbd, lambda: FramePyramid(
            rgbd.color.as_tensor().numpy(), rgbd.depth.as_tensor().numpy()[..., 0], self.camera.K,
            self.depth_max, self._levels, self.depth_outlier))

    def _store(self, name: str) -> dict:
        """This thread's store ``name`` of values made from frames (:func:`_cached`)."""
        store = getattr(self._local, name, None)
        if store is None:
            store = {}
            setattr(self._local, name, store)
        return store

    def _pyramid(self, rgbd: o3d.t.geometry.RGBDImage, levels: int):
        """The frame's gray and depth pyramid for planar_intensity."""
        from replay.slam.planar import Pyramid, gray

        return _cached(self._store("pyramids"), rgbd, lambda: Pyramid(
            gray(rgbd.color.as_tensor().numpy()), rgbd.depth.as_tensor().numpy()[..., 0], levels),
            fits=lambda pyr: len(pyr.images) >= levels)

    def _register_planar_icp(self, source, target, guess: np.ndarray, crit) -> Registration:
        from replay.slam.planar_icp import align_planar_icp

        T, fitness, rmse, solved = align_planar_icp(
            self._frame(source), self._frame(target), guess, self.T_bc, [int(c.max_iteration) for c in crit],
            self.depth_outlier, self.depth_huber, self.planar_icp_prior)
        if not solved:
            return Registration(guess.copy(), 0.0, 0.0, 0.0, False)
        return Registration(T, fitness, rmse, 0.0, True)

    def _register_planar(self, source, target, guess: np.ndarray, crit) -> Registration:
        from replay.slam.planar import align_planar

        levels = len(crit)
        iters = [int(c.max_iteration) for c in crit]
        res = align_planar(self._pyramid(source, levels), self._pyramid(target, levels),
                           self.camera, matrix_to_se2(guess), self.depth_max, iters)
        if not res.solved:
            return Registration(guess.copy(), 0.0, 0.0, 0.0, False)
        return Registration(se2_to_matrix(res.x, res.y, res.yaw), res.fitness, res.inlier_rmse, 0.0, True)


def _cached(store: dict, rgbd, make, fits=lambda value: True):
    """A value made from a frame, kept for the last 8 frames seen: a keyframe is registered
    against many times.  The store holds the image itself, so the id it keys on cannot be
    reused by another image while cached."""
    hit = store.get(id(rgbd))
    if hit is not None and fits(hit[1]):
        return hit[1]
    value = make()
    if len(store) >= 8:
        store.pop(next(iter(store)))
    store[id(rgbd)] = (rgbd, value)
    return value


_RAYS: dict[tuple, tuple[np.ndarray, np.ndarray]] = {}


def _rays(camera: PinholeCamera, shape: tuple[int, int], step: int) -> tuple[np.ndarray, np.ndarray]:
    """Per sampled pixel, x/z and y/z of its optical ray (cached per camera and step)."""
    key = (camera.fx, camera.fy, camera.cx, camera.cy, shape, step)
    if key not in _RAYS:
        vs, us = np.mgrid[0:shape[0]:step, 0:shape[1]:step]
        _RAYS[key] = ((us - camera.cx) / camera.fx, (vs - camera.cy) / camera.fy)
    return _RAYS[key]


def _horizontal_normals(depth: np.ndarray, camera: PinholeCamera, T_bc: np.ndarray, depth_max: float,
                        step: int) -> tuple[np.ndarray, np.ndarray, int] | None:
    """The horizontal parts (x, y in base_link) of the image's unit surface normals, floor
    included, sampled every ``step`` pixels, and their count; None with fewer than 50."""
    z = depth[::step, ::step].astype(np.float64)
    z[z > depth_max] = 0.0
    xr, yr = _rays(camera, depth.shape, step)
    X, Y = xr * z, yr * z
    # central differences along u and v; normal = du x dv (written out: np.cross is slow on small arrays)
    dux, duy, duz = X[1:-1, 2:] - X[1:-1, :-2], Y[1:-1, 2:] - Y[1:-1, :-2], z[1:-1, 2:] - z[1:-1, :-2]
    dvx, dvy, dvz = X[2:, 1:-1] - X[:-2, 1:-1], Y[2:, 1:-1] - Y[:-2, 1:-1], z[2:, 1:-1] - z[:-2, 1:-1]
    zc = z[1:-1, 1:-1]
    pos = z > 0
    ok = pos[1:-1, 1:-1] & pos[1:-1, 2:] & pos[1:-1, :-2] & pos[2:, 1:-1] & pos[:-2, 1:-1]
    # drop normals across depth discontinuities
    tol = 0.1 * zc
    ok &= (np.abs(duz) < tol) & (np.abs(dvz) < tol)
    m = int(np.count_nonzero(ok))
    if m < 50:
        return None
    n = np.stack([(duy * dvz - duz * dvy)[ok], (duz * dvx - dux * dvz)[ok], (dux * dvy - duy * dvx)[ok]], axis=1)
    # (np.linalg.norm's own sum of squares, without its wrapper: the same bits)
    n /= np.maximum(np.sqrt(np.add.reduce(n * n, axis=1, keepdims=True)), 1e-12)
    nb = n @ T_bc[:3, :3].T
    return nb[:, 0], nb[:, 1], m


def moved_along(reg: Registration, u: tuple[float, float], d: float) -> Registration:
    """``reg`` with its position moved back by ``d`` along the unit direction ``u``."""
    return Registration(shifted_along(reg.T, u, d), reg.fitness, reg.inlier_rmse, reg.out_of_plane, reg.solved)


def weakest_direction(depth: np.ndarray, camera: PinholeCamera, T_bc: np.ndarray, depth_max: float,
                      step: int = 2) -> tuple[float, tuple[float, float]]:
    """How well point-to-plane odometry is constrained in the floor plane by this depth image.

    The smallest eigenvalue of the mean of ``n_xy n_xyᵀ`` over the surface normals of
    the image (floor included, with a zero horizontal part).  Near 0 when every
    surface is parallel to one vertical plane (a wall ahead): point-to-plane then
    slides along it, and a photometric method must take over.

    Returns:
        (that eigenvalue, its unit eigenvector (x, y) in base_link: the direction of
        planar motion the surfaces constrain least, e.g. along the wall ahead).
    """
    normals = _horizontal_normals(depth, camera, T_bc, depth_max, step)
    if normals is None:
        return 0.0, (0.0, 0.0)
    nx, ny, m = normals
    # np.mean is add.reduce over the elements divided by their count
    a, b, c = float(np.add.reduce(nx * nx) / m), float(np.add.reduce(nx * ny) / m), float(np.add.reduce(ny * ny) / m)
    # smallest eigenvalue of [[a, b], [b, c]] and its eigenvector
    lam = 0.5 * (a + c) - math.sqrt(0.25 * (a - c) ** 2 + b * b)
    if abs(b) > 1e-12:
        ux, uy = b, lam - a
    else:
        ux, uy = (1.0, 0.0) if a <= c else (0.0, 1.0)
    norm = math.hypot(ux, uy)
    return lam, (ux / norm, uy / norm)


def constraint_along(depth: np.ndarray, camera: PinholeCamera, T_bc: np.ndarray, depth_max: float,
                     direction: tuple[float, float], step: int = 2) -> float:
    """How well this depth image constrains planar motion along ``direction`` (x, y in
    base_link, unit): the mean of ``(n_xy · direction)²`` over its surface normals (floor
    included), the quantity :func:`weakest_direction` minimises; 0 without normals."""
    normals = _horizontal_normals(depth, camera, T_bc, depth_max, step)
    if normals is None:
        return 0.0
    nx, ny, m = normals
    d = nx * direction[0] + ny * direction[1]
    return float(np.add.reduce(d * d) / m)
