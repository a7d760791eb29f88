"""Pictures people would rather see than read: maps side by side, coverage over time.

Every ``*_figure`` function builds and returns a :class:`matplotlib.figure.Figure` (not
registered with pyplot, so nothing leaks between calls); ``plot_*`` saves it as PNG with
:func:`save_figure`, whose bytes depend only on the inputs (fixed dpi, no software or date
chunk).
"""

from __future__ import annotations

import functools
import math
from pathlib import Path
from typing import Sequence

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np
from matplotlib.figure import Figure
from matplotlib.lines import Line2D
from matplotlib.patches import Patch

from replay.grid import FREE, OCCUPIED, OccupancyGrid
from replay.metrics.align import resample_to
from replay.metrics.coverage import CHECKPOINTS_S

# deterministic PNG bytes: no software/version chunk (Agg writes no date)
_PNG_META = {"Software": None}
DPI = 100

# occupancy classes as drawn in every map figure
GRID_COLOURS = {"free": (1.0, 1.0, 1.0), "occupied": (0.0, 0.0, 0.0), "unknown": (0.6, 0.6, 0.6)}
SLAM_PATH_COLOUR = "tab:blue"
TRUE_PATH_COLOUR = "tab:red"
START_COLOUR = "tab:green"


def plain_text(build):
    """Build a figure with mathtext off: titles and labels come from data (scene ids, variant
    labels, configuration overrides), and a ``$`` in one must be drawn, not parsed."""
    @functools.wraps(build)
    def wrapper(*args, **kwargs):
        with matplotlib.rc_context({"text.parse_math": False}):
            return build(*args, **kwargs)
    return wrapper


def save_figure(fig: Figure, path: Path, dpi: int = DPI) -> None:
    """Write ``fig`` as PNG atomically (temporary name, then rename), nothing clipped, the
    same bytes for the same figure."""
    path = Path(path)
    tmp = path.with_name(path.name + ".part.png")
    fig.savefig(tmp, dpi=dpi, metadata=_PNG_META, bbox_inches="tight", pad_inches=0.1)
    plt.close(fig)
    tmp.replace(path)


def grid_rgb(data: np.ndarray) -> np.ndarray:
    """RGB floats of an occupancy grid's cells in :data:`GRID_COLOURS`."""
    img = np.empty(data.shape + (3,))
    img[:] = GRID_COLOURS["unknown"]
    img[data == FREE] = GRID_COLOURS["free"]
    img[data == OCCUPIED] = GRID_COLOURS["occupied"]
    return img


def grid_legend_handles() -> list[Patch]:
    """Legend patches of the three occupancy classes (free, occupied, unknown)."""
    return [Patch(facecolor=c, edgecolor="0.3", lw=0.6, label=name) for name, c in GRID_COLOURS.items()]


def _se2(T: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(R 2×2, t 2) of a planar 3×3 or spatial 4×4 transform."""
    T = np.asarray(T, dtype=float)
    return T[:2, :2], (T[:2, 3] if T.shape == (4, 4) else T[:2, 2])


def draw_start_pose(ax, x: float, y: float, yaw: float, length: float = 0.5) -> Line2D:
    """A dot at the start position and an arrow along its heading; returns the legend handle."""
    ax.annotate("", xy=(x + length * math.cos(yaw), y + length * math.sin(yaw)), xytext=(x, y),
                arrowprops=dict(arrowstyle="-|>", color=START_COLOUR, lw=1.6, shrinkA=0, shrinkB=0), zorder=5)
    ax.plot([x], [y], "o", ms=6, color=START_COLOUR, mec="white", mew=0.8, zorder=6)
    return Line2D([], [], color=START_COLOUR, marker="o", mec="white", lw=1.6, label="start pose (arrow: heading)")


@plain_text
def maps_figure(slam: OccupancyGrid, gt: OccupancyGrid, T_world_map: np.ndarray,
                trajectory: np.ndarray | None = None, title: str = "",
                slam_path: np.ndarray | None = None) -> Figure:
    """The SLAM map (aligned by the start pose) beside the ground-truth map, with the paths
    and the start pose over both and one legend for all of it.

    Args:
        slam: the final SLAM map, in the SLAM ``map`` frame.
        gt: the ground-truth map, in the ``world`` frame.
        T_world_map: the ``map`` frame in ``world`` (the start pose).
        trajectory: true positions (N×2, ``world``), e.g. ``/ground_truth/pose``.
        title: the figure's title.
        slam_path: SLAM positions (N×2 or more columns, ``map`` frame), e.g. ``/slam/odom``;
            drawn moved into ``world`` by ``T_world_map``.
    """
    aligned = resample_to(slam, T_world_map, gt)
    R, t = _se2(T_world_map)
    fig = Figure(figsize=(11, 5.6), layout="constrained")
    axes = fig.subplots(1, 2, sharex=True, sharey=True)
    ext = [gt.origin[0], gt.origin[0] + gt.data.shape[1] * gt.resolution,
           gt.origin[1], gt.origin[1] + gt.data.shape[0] * gt.resolution]
    world_slam = None
    if slam_path is not None and len(slam_path):
        p = np.asarray(slam_path, dtype=float)[:, :2]
        world_slam = p @ R.T + t
    handles = grid_legend_handles()
    path_handles: list = []
    for ax, data, name in ((axes[0], aligned, "SLAM map (aligned by the start pose)"),
                           (axes[1], gt.data, "ground truth")):
        ax.imshow(grid_rgb(data), origin="lower", extent=ext, interpolation="nearest")
        ax.set_title(name)
        ax.set_xlabel("x (m)")
        ax.set_ylabel("y (m)")
        path_handles = []
        if world_slam is not None:
            path_handles += ax.plot(world_slam[:, 0], world_slam[:, 1], "-", color=SLAM_PATH_COLOUR, lw=1.4,
                                    label="SLAM path (/slam/odom)")
        if trajectory is not None and len(trajectory):
            path_handles += ax.plot(trajectory[:, 0], trajectory[:, 1], "--", color=TRUE_PATH_COLOUR, lw=1.2,
                                    label="true path")
        start = draw_start_pose(ax, float(t[0]), float(t[1]), math.atan2(R[1, 0], R[0, 0]))
    handles += path_handles + [start]
    fig.legend(handles=handles, loc="outside lower center", ncols=len(handles), fontsize=9, frameon=False)
    if title:
        fig.suptitle(title)
    return fig


def plot_maps(slam: OccupancyGrid, gt: OccupancyGrid, T_world_map: np.ndarray, path: Path,
              trajectory: np.ndarray | None = None, title: str = "",
              slam_path: np.ndarray | None = None) -> None:
    """:func:`maps_figure` as PNG."""
    save_figure(maps_figure(slam, gt, T_world_map, trajectory=trajectory, title=title, slam_path=slam_path), path)


@plain_text
def coverage_figure(series: dict[str, tuple[Sequence[float], Sequence[float]]], title: str = "",
                    ylabel: str = "relative coverage (%)") -> Figure:
    """Coverage over time, one line per label, with the paper's checkpoints marked."""
    fig = Figure(figsize=(7, 4.2), layout="constrained")
    ax = fig.subplots()
    for label in sorted(series):
        t, c = series[label]
        ax.plot(t, 100.0 * np.asarray(c), label=label)
    for cp in CHECKPOINTS_S:
        ax.axvline(cp, color="0.9", lw=0.8, zorder=0)
    ax.axhline(95.0, color="0.5", ls="--", lw=0.8, label="finished (95 %)")
    ax.set_xlabel("time (s)")
    ax.set_ylabel(ylabel)
    ax.set_ylim(0, 105)
    ax.legend(loc="lower right", fontsize=8)
    if title:
        ax.set_title(title)
    return fig


def plot_coverage(series: dict[str, tuple[Sequence[float], Sequence[float]]], path: Path,
                  title: str = "", ylabel: str = "relative coverage (%)") -> None:
    """:func:`coverage_figure` as PNG."""
    save_figure(coverage_figure(series, title=title, ylabel=ylabel), path)


def _baseline_key(summary: dict, baseline: str) -> str | None:
    """The summary entry of the baseline: the one named ``baseline``, else the only entry
    whose ``variant`` is ``baseline`` (a group named by its configuration)."""
    if baseline in summary:
        return baseline
    keys = [k for k, e in summary.items() if e.get("variant") == baseline]
    return keys[0] if len(keys) == 1 else None


def _no_gains_reason(summary: dict, size: str, baseline: str) -> str | None:
    """Why the gain panels of ``size`` stay empty, or None when there is a gain to draw."""
    def has(e: dict) -> bool:
        return any(v is not None for v in e[f"coverage_abs_{size}"].values())
    key = _baseline_key(summary, baseline)
    if key is None:
        return f"no {baseline} variant among the sessions:\ngains are relative to {baseline}"
    if not has(summary[key]):
        return f"no {baseline} session on {size} scenes:\ngains are relative to {baseline}"
    if not any(has(e) for label, e in summary.items() if label != key):
        return f"only the {baseline} variant on {size} scenes:\nno other variant to compare with it"
    return None


@plain_text
def coverage_gains_figure(summary: dict, size: str, baseline: str = "base") -> Figure:
    """The paper's Fig. 5/6 for one scene size: absolute coverage, absolute gain over the
    baseline, relative coverage and relative gain, at the checkpoints. Without a gain to draw
    (no baseline among the sessions, or nothing but the baseline), the gain panels say why."""
    fig = Figure(figsize=(11, 7.5), layout="constrained")
    axes = fig.subplots(2, 2, sharex=True)
    base_key = _baseline_key(summary, baseline)
    base = None if base_key is None else summary[base_key]
    reason = _no_gains_reason(summary, size, baseline)
    panels = ((axes[0, 0], f"coverage_abs_{size}", 1.0, "absolute coverage (m²)"),
              (axes[1, 0], f"coverage_rel_{size}", 100.0, "relative coverage (%)"))
    for ax, key, scale, ylabel in panels:
        gain_ax = axes[0, 1] if key.startswith("coverage_abs") else axes[1, 1]
        for n, (label, e) in enumerate(summary.items()):
            color = f"C{n % 10}"  # one colour per label in every panel
            pts = [(int(k), v) for k, v in e[key].items() if v is not None]
            if not pts:
                continue
            t = [0] + [p[0] for p in pts]
            c = [0.0] + [scale * p[1] for p in pts]
            ax.plot(t, c, marker=".", label=label, color=color)
            if base is not None and label != base_key:
                bpts = {int(k): v for k, v in base[key].items() if v is not None}
                g = [(cp, scale * (v - bpts[cp])) for cp, v in pts if cp in bpts]
                if g:
                    gain_ax.plot([x[0] for x in g], [x[1] for x in g], marker=".", label=label, color=color)
        ax.set_ylabel(ylabel)
        gain_ax.set_ylabel(("absolute gain (m²)" if key.startswith("coverage_abs") else "relative gain (points)")
                           + f" over {baseline}")
        if reason is None:
            gain_ax.axhline(0.0, color="0.5", lw=0.8)
        else:
            gain_ax.set_yticks([])
            gain_ax.text(0.5, 0.5, reason, transform=gain_ax.transAxes, ha="center", va="center",
                         fontsize=11, color="0.25", wrap=True)
    for ax in axes.ravel():
        for cp in CHECKPOINTS_S:
            ax.axvline(cp, color="0.92", lw=0.8, zorder=0)
        if ax.get_legend_handles_labels()[0]:
            ax.legend(loc="best", fontsize=7)
    for ax in axes[1]:
        ax.set_xlabel("time (s)")
    fig.suptitle(f"{size} scenes ({'<' if size == 'small' else '≥'} 60 m²)")
    return fig


def plot_coverage_gains(summary: dict, size: str, path: Path, baseline: str = "base") -> None:
    """:func:`coverage_gains_figure` as PNG (always written, so report.md's link holds)."""
    save_figure(coverage_gains_figure(summary, size, baseline=baseline), path)
