"""Procedural surface textures: wood, tiles, carpet, wallpaper, plaster, plain, fabric.

Each texture is one tile of ``scale_m`` metres, repeated over a surface by its UVs
(so long walls do not stretch one image into streaks).  Sizes are powers of two.
"""

from __future__ import annotations

import cv2
import numpy as np

from recorder.sim.scene import Material

SIZE = 256


def _noise(rng: np.random.Generator, size: int, cells: int) -> np.ndarray:
    """Smooth value noise in [0, 1], periodic so that tiles join without seams."""
    g = rng.random((cells, cells)).astype(np.float32)
    g = np.tile(g, (3, 3))
    big = cv2.resize(g, (size * 3, size * 3), interpolation=cv2.INTER_CUBIC)
    return np.clip(big[size:2 * size, size:2 * size], 0.0, 1.0)


def _mix(c1, c2, t: np.ndarray) -> np.ndarray:
    c1 = np.asarray(c1, np.float32)
    c2 = np.asarray(c2, np.float32)
    return c1[None, None, :] * (1.0 - t[..., None]) + c2[None, None, :] * t[..., None]


def make_texture(m: Material) -> np.ndarray:
    """RGB uint8 image (SIZE×SIZE×3) of one tile of a material."""
    rng = np.random.default_rng(m.seed)
    n = SIZE
    yy, xx = np.mgrid[0:n, 0:n].astype(np.float32)
    if m.kind == "wood":
        planks = 6
        idx = (yy * planks / n).astype(int)
        shade = rng.random(planks)[idx]
        offset = rng.random(planks)[idx] * n
        grain = 0.5 + 0.5 * np.sin((xx + offset) * 0.08 + _noise(rng, n, 8) * 6.0)
        t = 0.55 * shade + 0.3 * grain + 0.15 * _noise(rng, n, 32)
        img = _mix(m.color, m.color2, t)
        img[(yy % (n / planks)) < 2] *= 0.55
        seam = ((xx + offset) % n) < 2
        img[seam] *= 0.6
    elif m.kind == "tiles":
        k = 4
        cell = (yy // (n / k)) * k + (xx // (n / k))
        jitter = rng.random(k * k)[cell.astype(int)]
        t = 0.35 * jitter + 0.25 * _noise(rng, n, 32)
        img = _mix(m.color, m.color2, t)
        grout = ((xx % (n / k)) < 3) | ((yy % (n / k)) < 3)
        img[grout] = np.asarray(m.color2, np.float32) * 0.6
    elif m.kind == "carpet":
        t = 0.6 * _noise(rng, n, 16) + 0.4 * rng.random((n, n)).astype(np.float32)
        img = _mix(m.color, m.color2, t)
    elif m.kind == "wallpaper":
        motif = int(rng.integers(3))
        k = 4
        u = (xx % (n / k)) / (n / k) - 0.5
        v = (yy % (n / k)) / (n / k) - 0.5
        if motif == 0:
            t = (np.hypot(u, v) < 0.22).astype(np.float32)
        elif motif == 1:
            t = ((np.abs(u) + np.abs(v)) < 0.3).astype(np.float32)
        else:
            t = (np.abs(np.sin(xx * np.pi * 2 * k / n)) > 0.7).astype(np.float32) * 0.8
        t = np.clip(0.75 * t + 0.25 * _noise(rng, n, 32), 0, 1)
        img = _mix(m.color, m.color2, t)
    elif m.kind == "plaster":
        t = 0.5 * _noise(rng, n, 16) + 0.5 * _noise(rng, n, 64)
        img = _mix(m.color, m.color2, t)
    elif m.kind == "fabric":
        weave = 0.5 + 0.5 * np.sin(xx * 0.9) * np.sin(yy * 0.9)
        t = 0.4 * weave + 0.6 * _noise(rng, n, 24)
        img = _mix(m.color, m.color2, t)
    elif m.kind == "box":
        t = 0.7 * _noise(rng, n, 12) + 0.3 * rng.random((n, n)).astype(np.float32)
        img = _mix(m.color, m.color2, t)
        img[(np.abs(xx - n / 2) < 6)] *= 0.7  # packing tape
    else:  # plain: the textureless surfaces of real flats
        img = _mix(m.color, m.color2, np.zeros((n, n), np.float32))
    return np.clip(img, 0, 255).astype(np.uint8)
