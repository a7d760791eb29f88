"""Checking and normalising the images one SLAM step consumes."""

from __future__ import annotations

from typing import Callable

import numpy as np

from replay.camera import PinholeCamera
from replay.slam.errors import SlamError


def validate_frame(rgb: np.ndarray, depth: np.ndarray | None, camera: PinholeCamera,
                   depth_source: Callable[[np.ndarray], np.ndarray] | None = None
                   ) -> tuple[np.ndarray, np.ndarray]:
    """The frame as SLAM uses it: contiguous uint8 RGB and float32 metres, 0 where missing.

    Args:
        rgb: uint8 (H, W, 3) of the camera's size.
        depth: float32/float64 metres or uint16 millimetres (H, W); ignored with a depth source.
        camera: the intrinsics the images must match.
        depth_source: optional callable ``rgb -> depth`` used in place of ``depth``.

    Returns:
        (rgb, depth) with NaN, non-finite, zero and negative depth set to 0 (missing).

    Raises:
        SlamError: a wrong shape or dtype, or a failing depth source.
    """
    h, w = camera.height, camera.width
    if not isinstance(rgb, np.ndarray) or rgb.dtype != np.uint8 or rgb.shape != (h, w, 3):
        raise SlamError(f"rgb must be a uint8 array of shape ({h}, {w}, 3), got "
                        f"{getattr(rgb, 'dtype', type(rgb).__name__)} {getattr(rgb, 'shape', '')}")
    if depth_source is not None:
        try:
            depth = depth_source(rgb)
        except Exception as err:  # the depth source is user code: one message that names it
            raise SlamError(f"depth source failed: {err}") from err
    if not isinstance(depth, np.ndarray) or depth.shape != (h, w):
        raise SlamError(f"depth must be an array of shape ({h}, {w}), got "
                        f"{getattr(depth, 'shape', type(depth).__name__)}")
    if depth.dtype == np.uint16:
        # millimetres: always finite and >= 0, 0 already means missing
        return np.ascontiguousarray(rgb), np.multiply(depth, np.float32(1e-3), dtype=np.float32)
    if depth.dtype not in (np.float32, np.float64):
        raise SlamError(f"depth must be float32/float64 metres or uint16 millimetres, got {depth.dtype}")
    d = depth.astype(np.float32, copy=False)
    # NaN fails both tests, so this keeps exactly the finite positive values
    d = np.where((d > 0) & (d < np.inf), d, np.float32(0.0)).astype(np.float32, copy=False)
    return np.ascontiguousarray(rgb), d
