"""Pictures of a scene for people: the top-down ground-truth map and camera frames."""

from __future__ import annotations

import math
from pathlib import Path

import cv2
import numpy as np

from recorder.sim.scene import SceneSpec
from replay.grid import OccupancyGrid


def grid_to_image(grid: OccupancyGrid, scale: int = 4) -> np.ndarray:
    """BGR picture of an occupancy grid, north up: free white, occupied black, unknown grey."""
    img = np.full(grid.data.shape + (3,), 150, np.uint8)
    img[grid.data == 0] = 255
    img[grid.data == 100] = 0
    img = np.flipud(img)
    return cv2.resize(img, None, fx=scale, fy=scale, interpolation=cv2.INTER_NEAREST)


def scene_map_image(spec: SceneSpec, grid: OccupancyGrid, scale: int = 4) -> np.ndarray:
    """The ground-truth map with furniture, low obstacles and the start pose drawn on it."""
    img = grid_to_image(grid, scale)
    h = img.shape[0]

    def px(x: float, y: float) -> tuple[int, int]:
        c = (x - grid.origin[0]) / grid.resolution * scale
        r = (y - grid.origin[1]) / grid.resolution * scale
        return int(round(c)), int(round(h - r))

    for b in spec.furniture:
        x0, y0, x1, y1 = b.bounds
        cv2.rectangle(img, px(x0, y1), px(x1, y0), (60, 110, 170), -1)
    for b in spec.low_obstacles:
        x0, y0, x1, y1 = b.bounds
        cv2.rectangle(img, px(x0, y1), px(x1, y0), (40, 40, 220), -1)
    for r in spec.rooms:
        cx, cy = px((r.x0 + r.x1) / 2, (r.y0 + r.y1) / 2)
        cv2.putText(img, f"{r.area:.0f}m2", (cx - 18, cy), cv2.FONT_HERSHEY_SIMPLEX, 0.35, (120, 120, 120), 1,
                    cv2.LINE_AA)
    x, y, yaw = spec.start
    p0 = px(x, y)
    p1 = px(x + 0.6 * math.cos(yaw), y + 0.6 * math.sin(yaw))
    cv2.circle(img, p0, int(0.2 / grid.resolution * scale), (0, 160, 0), 2)
    cv2.arrowedLine(img, p0, p1, (0, 160, 0), 2, tipLength=0.3)
    return img


def depth_to_image(depth: np.ndarray, max_depth: float = 6.0) -> np.ndarray:
    """BGR false-colour picture of a metric depth image (missing depth black)."""
    d = np.clip(depth / max_depth, 0, 1)
    img = cv2.applyColorMap((255 * (1 - d)).astype(np.uint8), cv2.COLORMAP_TURBO)
    img[depth <= 0] = 0
    return img


def write_png(path: Path, bgr: np.ndarray) -> None:
    """Write a PNG atomically (temporary name, then rename)."""
    path = Path(path)
    tmp = path.with_name(path.name + ".part.png")
    if not cv2.imwrite(str(tmp), bgr):
        raise OSError(f"cannot write {path}")
    tmp.replace(path)
