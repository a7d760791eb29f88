"""Photometric agreement of two RGB-D views at a relative pose (normalised cross-correlation of
their grey values where their depths agree): the judge between two estimates of one motion."""

from __future__ import annotations

import numpy as np

_GREY = np.array([0.299, 0.587, 0.114])   # ITU-R 601 luma weights of RGB


def photometric_agreement(rgb: np.ndarray, depth: np.ndarray, kf_rgb: np.ndarray, kf_depth: np.ndarray,
                          camera, T_bc: np.ndarray, T: np.ndarray, step: int = 2) -> tuple[float, int]:
    """Zero-mean normalised cross-correlation of the grey values of this view and the keyframe's,
    over this view's pixels seen by the keyframe at ``T`` (this view's base in the keyframe's),
    with consistent depth: (NCC, pixels compared); (0, n) where either side is plain."""
    d = depth[::step, ::step].astype(np.float64)
    vs, us = np.mgrid[0:depth.shape[0]:step, 0:depth.shape[1]:step]
    ok = (d > 0.1) & (d < 8.0)
    x = (us - camera.cx) / camera.fx * d
    y = (vs - camera.cy) / camera.fy * d
    P = np.stack([x[ok], y[ok], d[ok], np.ones(int(ok.sum()))])
    Q = (np.linalg.inv(T_bc) @ T @ T_bc) @ P
    z = Q[2]
    front = z > 0.1
    u2 = np.rint(camera.fx * Q[0] / np.where(front, z, 1.0) + camera.cx).astype(int)
    v2 = np.rint(camera.fy * Q[1] / np.where(front, z, 1.0) + camera.cy).astype(int)
    inside = front & (u2 >= 0) & (u2 < kf_depth.shape[1]) & (v2 >= 0) & (v2 < kf_depth.shape[0])
    u2, v2, z = u2[inside], v2[inside], z[inside]
    kd = kf_depth[v2, u2]
    seen = np.abs(kd - z) < 0.05 + 0.05 * z
    if int(seen.sum()) < 50:
        return 0.0, int(seen.sum())
    # grey values of the compared pixels only (the conversion per pixel is the same either way)
    g = rgb[::step, ::step][ok][inside][seen].astype(np.float64) @ _GREY
    h = kf_rgb[v2[seen], u2[seen]].astype(np.float64) @ _GREY
    g, h = g - g.mean(), h - h.mean()
    sg, sh = float(np.sqrt((g * g).mean())), float(np.sqrt((h * h).mean()))
    if sg < 2.0 or sh < 2.0:
        return 0.0, g.size
    return float((g * h).mean() / (sg * sh)), g.size
