"""Direct photometric odometry on the floor plane (3 DoF: x, y, yaw).

Open3D's intensity odometry solves for 6 DoF. On the network's depth, which is off by a
few per cent and not consistent from frame to frame, the photometric error of forward
motion is nearly flat along pitch and height, and the 6-DoF solution slides there: the
in-plane part then jumps by tens of centimetres in a frame and tracking is lost. A robot
on a floor with a fixed camera height has three degrees of freedom, and solving for just
those removes the directions the depth cannot pin down.

The method is the classic direct alignment (Kerl et al., "Robust odometry estimation for
RGB-D cameras", ICRA 2013) restricted to SE(2): the reference frame's pixels with depth are
lifted to 3D, moved by the planar motion, projected into the current image, and the
intensity differences are minimised by Gauss-Newton with Huber weights, coarse to fine
over an image pyramid.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np

from replay.camera import PinholeCamera


@dataclass
class PlanarResult:
    x: float
    y: float
    yaw: float
    fitness: float      # share of the reference pixels used that land in the image as inliers
    inlier_rmse: float  # RMS intensity residual (0-1) of the inliers
    solved: bool


def gray(rgb01: np.ndarray) -> np.ndarray:
    """Luma (0-1, float32) of a float RGB image in [0, 1]."""
    return np.ascontiguousarray(rgb01[..., 0] * 0.299 + rgb01[..., 1] * 0.587 + rgb01[..., 2] * 0.114,
                                dtype=np.float32)


class Pyramid:
    """An image (and, for a reference, its depth) at each level, halved per level."""

    def __init__(self, image: np.ndarray, depth: np.ndarray | None, levels: int):
        self.images = [image]
        self.depths = [depth] if depth is not None else None
        for _ in range(1, levels):
            self.images.append(cv2.pyrDown(self.images[-1]))
            if self.depths is not None:
                d = self.depths[-1]
                self.depths.append(np.ascontiguousarray(d[::2, ::2]))  # no blending across edges
        self.grads = [(cv2.Sobel(im, cv2.CV_32F, 1, 0, ksize=3, scale=0.125),
                       cv2.Sobel(im, cv2.CV_32F, 0, 1, ksize=3, scale=0.125)) for im in self.images]


def _bilinear(img: np.ndarray, u: np.ndarray, v: np.ndarray) -> np.ndarray:
    h, w = img.shape
    u0 = np.floor(u).astype(np.int64)
    v0 = np.floor(v).astype(np.int64)
    a = (u - u0).astype(np.float32)
    b = (v - v0).astype(np.float32)
    u0 = np.clip(u0, 0, w - 2)
    v0 = np.clip(v0, 0, h - 2)
    i00 = img[v0, u0]
    i01 = img[v0, u0 + 1]
    i10 = img[v0 + 1, u0]
    i11 = img[v0 + 1, u0 + 1]
    return (i00 * (1 - a) + i01 * a) * (1 - b) + (i10 * (1 - a) + i11 * a) * b


def align_planar(source: Pyramid, target: Pyramid, camera: PinholeCamera,
                 guess: tuple[float, float, float], depth_max: float, iterations: list[int],
                 huber: float = 0.05, min_gradient: float = 0.01) -> PlanarResult:
    """The planar pose (x, y, yaw) of the source base_link in the target base_link.

    The camera sits above base_link's origin with a level optical axis
    (:func:`~replay.geometry.base_to_camera_optical`), so its height does not enter.

    Args:
        source, target: pyramids of the current and the reference frame (the target's with depth).
        camera: intrinsics at level 0.
        guess: the starting pose.
        depth_max: reference pixels deeper than this are not used.
        iterations: Gauss-Newton iterations per level, finest first (Open3D's methods read the
            same list coarsest first).
        huber: Huber threshold of the intensity residual (0-1).
        min_gradient: reference pixels with a smaller intensity gradient carry no information.
    """
    if target.depths is None:
        raise ValueError("align_planar: the target pyramid has no depth")
    x, y, th = (float(g) for g in guess)
    levels = len(iterations)
    fitness, rmse, solved = 0.0, 0.0, False
    for lvl in reversed(range(levels)):
        s = 2.0 ** lvl
        fx, fy, cx, cy = camera.fx / s, camera.fy / s, (camera.cx + 0.5) / s - 0.5, (camera.cy + 0.5) / s - 0.5
        ref, dref = target.images[lvl], target.depths[lvl]
        gx_r, gy_r = target.grads[lvl]
        cur = source.images[lvl]
        gx, gy = source.grads[lvl]
        h, w = cur.shape
        vs, us = np.nonzero((dref > 0) & (dref <= depth_max) & (np.hypot(gx_r, gy_r) >= min_gradient))
        if len(vs) < 30:
            continue
        z = dref[vs, us].astype(np.float64)
        # target base_link coordinates: x forward, y left; the optical y (down) of a point
        # does not change under planar motion, so its image row scales with 1 / forward
        X = z
        Y = -(us - cx) / fx * z
        Zh = (vs - cy) / fy * z
        iref = ref[vs, us]
        for _ in range(int(iterations[lvl])):
            c, sn = math.cos(th), math.sin(th)
            dX, dY = X - x, Y - y
            qx = c * dX + sn * dY
            qy = -sn * dX + c * dY
            front = qx > 0.05
            qx_s = np.where(front, qx, 1.0)
            u = cx - fx * qy / qx_s
            v = cy + fy * Zh / qx_s
            inside = front & (u >= 0) & (u <= w - 1.001) & (v >= 0) & (v <= h - 1.001)
            if int(inside.sum()) < 30:
                solved = False
                break
            ui, vi = u[inside], v[inside]
            qxi, qyi, Zi = qx_s[inside], qy[inside], Zh[inside]
            r = _bilinear(cur, ui, vi) - iref[inside]
            gu = _bilinear(gx, ui, vi)
            gv = _bilinear(gy, ui, vi)
            # d(qx, qy)/d(x, y, th)
            dqx = np.stack([-c * np.ones_like(qxi), -sn * np.ones_like(qxi), qyi], 1)
            dqy = np.stack([sn * np.ones_like(qxi), -c * np.ones_like(qxi), -qxi], 1)
            inv = 1.0 / qxi
            du = -fx * (dqy * qxi[:, None] - qyi[:, None] * dqx) * (inv * inv)[:, None]
            dv = -fy * Zi[:, None] * dqx * (inv * inv)[:, None]
            J = gu[:, None] * du + gv[:, None] * dv
            a = np.abs(r)
            wgt = np.where(a <= huber, 1.0, huber / np.maximum(a, 1e-12))
            H = (J * wgt[:, None]).T @ J
            g = (J * wgt[:, None]).T @ r
            try:
                delta = -np.linalg.solve(H + 1e-9 * np.eye(3), g)
            except np.linalg.LinAlgError:
                solved = False
                break
            x, y, th = x + float(delta[0]), y + float(delta[1]), th + float(delta[2])
            inl = a <= 3.0 * huber
            fitness = float(inl.sum()) / len(vs)
            rmse = float(np.sqrt(np.mean(r[inl] ** 2))) if inl.any() else 0.0
            solved = True
            if abs(delta[0]) + abs(delta[1]) < 1e-5 and abs(delta[2]) < 1e-6:
                break
    return PlanarResult(x, y, math.atan2(math.sin(th), math.cos(th)), fitness, rmse, solved)
