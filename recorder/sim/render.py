"""Pictures of a scene for people: the top-down ground-truth map and camera frames.

:func:`scene_map_figure` and :func:`frame_figure` build matplotlib figures (titles, axes in
metres, legends, colour bars); save them with :func:`replay.metrics.plots.save_figure`
(deterministic PNG bytes). The raw-array helpers below them stay for quick looks.
"""

from __future__ import annotations

import math
from pathlib import Path

import cv2
import matplotlib
import numpy as np
from matplotlib.artist import Artist
from matplotlib.figure import Figure
from matplotlib.patches import Patch, Rectangle
from mpl_toolkits.axes_grid1.anchored_artists import AnchoredSizeBar

from recorder.sim.scene import SceneSpec
from replay.grid import FREE, OCCUPIED, OccupancyGrid
from replay.metrics.plots import GRID_COLOURS, grid_rgb, draw_start_pose, plain_text, save_figure

__all__ = ["scene_map_figure", "frame_figure", "save_figure", "grid_to_image", "scene_map_image",
           "depth_to_image", "write_png"]

FURNITURE_COLOUR = (170 / 255, 110 / 255, 60 / 255)
LOW_OBSTACLE_COLOUR = (220 / 255, 40 / 255, 40 / 255)
DEPTH_CMAP = "turbo_r"  # near red, far blue
MAX_DEPTH_M = 6.0


@plain_text
def scene_map_figure(spec: SceneSpec, grid: OccupancyGrid) -> Figure:
    """The ground-truth map of ``spec`` as a figure: free / occupied / unknown cells, the
    furniture and low obstacles over them, each room's name and area, the start pose, axes
    in metres, a 1 m scale bar and a legend of every class drawn."""
    ext = (grid.origin[0], grid.origin[0] + grid.data.shape[1] * grid.resolution,
           grid.origin[1], grid.origin[1] + grid.data.shape[0] * grid.resolution)
    # the figure follows the map's shape: the legend beside a squarish map, below a long one
    w_m, h_m = ext[1] - ext[0], ext[3] - ext[2]
    wide = h_m / w_m < 0.6
    s = min((9.0 if wide else 6.5) / w_m, 5.5 / h_m)
    size = (w_m * s + 0.8, h_m * s + 1.7) if wide else (w_m * s + 3.6, max(h_m * s + 1.0, 2.6))
    fig = Figure(figsize=size, layout="constrained")
    ax = fig.subplots()
    ax.imshow(grid_rgb(grid.data), origin="lower", extent=ext, interpolation="nearest")
    for boxes, colour in ((spec.furniture, FURNITURE_COLOUR), (spec.low_obstacles, LOW_OBSTACLE_COLOUR)):
        for b in boxes:
            x0, y0, x1, y1 = b.bounds
            ax.add_patch(Rectangle((x0, y0), x1 - x0, y1 - y0, facecolor=colour, edgecolor="none", zorder=2))
    for r in spec.rooms:
        ax.text((r.x0 + r.x1) / 2, (r.y0 + r.y1) / 2, f"{r.name}\n{r.area:.0f} m²", ha="center", va="center",
                fontsize=8, color="0.35", zorder=3)
    x, y, yaw = spec.start
    start = draw_start_pose(ax, x, y, yaw, length=0.6)
    ax.set_xlim(ext[0], ext[1])
    ax.set_ylim(ext[2], ext[3])
    ax.set_aspect("equal")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.add_artist(AnchoredSizeBar(ax.transData, 1.0, "1 m", "lower right", pad=0.3, borderpad=0.3, sep=3,
                                  size_vertical=0.04, color="black", frameon=True, fontproperties={"size": 8}))
    names = {"free": "free (reachable floor)", "occupied": "occupied (walls, obstacle edges)",
             "unknown": "unknown (unreachable, outside)"}
    handles: list[Artist] = [Patch(facecolor=c, edgecolor="0.3", lw=0.6, label=names[k])
                             for k, c in GRID_COLOURS.items()]
    if spec.furniture:
        handles.append(Patch(facecolor=FURNITURE_COLOUR, label=f"furniture ({len(spec.furniture)})"))
    if spec.low_obstacles:
        handles.append(Patch(facecolor=LOW_OBSTACLE_COLOUR,
                             label=f"low obstacle, below the camera ({len(spec.low_obstacles)})"))
    handles.append(start)
    if wide:
        fig.legend(handles=handles, loc="outside lower center", ncols=3, fontsize=8, frameon=False)
    else:
        fig.legend(handles=handles, loc="outside right upper", fontsize=8, frameon=False)
    def n(k: int, what: str) -> str:
        return f"{k} {what}" + ("" if k == 1 else "s")
    ax.set_title(f"{spec.id}: ground-truth map, {spec.area_m2:g} m², {n(len(spec.rooms), 'room')}, "
                 f"{n(len(spec.doorways), 'doorway')}")
    return fig


@plain_text
def frame_figure(rgb: np.ndarray, depth: np.ndarray, title: str = "", max_depth: float = MAX_DEPTH_M) -> Figure:
    """A camera frame: the RGB image (H×W×3, RGB order) beside its metric depth in false
    colour (missing depth black) with a colour bar in metres."""
    fig = Figure(figsize=(7.6, 2.9), layout="constrained")
    ax_rgb, ax_d = fig.subplots(1, 2)
    ax_rgb.imshow(rgb, interpolation="nearest")
    ax_rgb.set_title("RGB", fontsize=10)
    d = np.ma.masked_less_equal(np.asarray(depth, dtype=float), 0.0)
    cmap = matplotlib.colormaps[DEPTH_CMAP].with_extremes(bad="black")
    im = ax_d.imshow(d, cmap=cmap, vmin=0.0, vmax=max_depth, interpolation="nearest")
    ax_d.set_title("depth", fontsize=10)
    for ax in (ax_rgb, ax_d):
        ax.set_xticks([])
        ax.set_yticks([])
    cb = fig.colorbar(im, ax=ax_d, extend="max" if np.any(d > max_depth) else "neither", shrink=0.95)
    cb.set_label("depth (m); black: missing", fontsize=8)
    cb.ax.tick_params(labelsize=8)
    if title:
        fig.suptitle(title, fontsize=10)
    return fig


def grid_to_image(grid: OccupancyGrid, scale: int = 4) -> np.ndarray:
    """BGR picture of an occupancy grid, north up: free white, occupied black, unknown grey."""
    img = np.full(grid.data.shape + (3,), 150, np.uint8)
    img[grid.data == FREE] = 255
    img[grid.data == OCCUPIED] = 0
    img = np.flipud(img)
    return cv2.resize(img, None, fx=scale, fy=scale, interpolation=cv2.INTER_NEAREST)


def scene_map_image(spec: SceneSpec, grid: OccupancyGrid, scale: int = 4) -> np.ndarray:
    """BGR array of the ground-truth map with furniture, low obstacles and the start pose
    (no axes or legend; :func:`scene_map_figure` is the picture for people)."""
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


def depth_to_image(depth: np.ndarray, max_depth: float = MAX_DEPTH_M) -> np.ndarray:
    """BGR false-colour array of a metric depth image (missing depth black)."""
    d = np.clip(depth / max_depth, 0, 1)
    img = cv2.applyColorMap((255 * (1 - d)).astype(np.uint8), cv2.COLORMAP_TURBO)
    img[depth <= 0] = 0
    return img


def write_png(path: Path, bgr: np.ndarray) -> None:
    """Write a BGR array as PNG atomically (temporary name, then rename)."""
    path = Path(path)
    tmp = path.with_name(path.name + ".part.png")
    if not cv2.imwrite(str(tmp), bgr):
        raise OSError(f"cannot write {path}")
    tmp.replace(path)
