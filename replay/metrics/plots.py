"""Pictures people would rather see than read: maps side by side, coverage over time."""

from __future__ import annotations

from pathlib import Path
from typing import Sequence

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from replay.grid import OccupancyGrid  # noqa: E402
from replay.metrics.align import resample_to  # noqa: E402
from replay.metrics.coverage import CHECKPOINTS_S  # noqa: E402

# deterministic PNG bytes: no software/version chunk
_PNG_META = {"Software": None}


def _grid_rgb(data: np.ndarray) -> np.ndarray:
    img = np.full(data.shape + (3,), 0.6)
    img[data == 0] = 1.0
    img[data == 100] = 0.0
    return img


def _save(fig, path: Path) -> None:
    path = Path(path)
    tmp = path.with_name(path.name + ".part.png")
    fig.savefig(tmp, dpi=110, metadata=_PNG_META)
    plt.close(fig)
    tmp.replace(path)


def plot_maps(slam: OccupancyGrid, gt: OccupancyGrid, T_world_map: np.ndarray, path: Path,
              trajectory: np.ndarray | None = None, title: str = "") -> None:
    """The SLAM map (aligned by the start pose) beside the ground-truth map, as PNG."""
    aligned = resample_to(slam, T_world_map, gt)
    fig, axes = plt.subplots(1, 2, figsize=(11, 5.2))
    ext = [gt.origin[0], gt.origin[0] + gt.data.shape[1] * gt.resolution,
           gt.origin[1], gt.origin[1] + gt.data.shape[0] * gt.resolution]
    for ax, data, name in ((axes[0], aligned, "SLAM map"), (axes[1], gt.data, "ground truth")):
        ax.imshow(_grid_rgb(data), origin="lower", extent=ext, interpolation="nearest")
        ax.set_title(name)
        ax.set_xlabel("x (m)")
        ax.set_ylabel("y (m)")
    if trajectory is not None and len(trajectory):
        axes[1].plot(trajectory[:, 0], trajectory[:, 1], "-", color="tab:red", lw=1, label="true path")
        axes[1].legend(loc="upper right", fontsize=8)
    if title:
        fig.suptitle(title)
    fig.tight_layout()
    _save(fig, path)


def plot_coverage(series: dict[str, tuple[Sequence[float], Sequence[float]]], path: Path,
                  title: str = "", ylabel: str = "relative coverage (%)") -> None:
    """Coverage over time, one line per label, with the paper's checkpoints marked."""
    fig, ax = plt.subplots(figsize=(7, 4.2))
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
    fig.tight_layout()
    _save(fig, path)


def plot_coverage_gains(summary: dict, size: str, path: Path, baseline: str = "base") -> None:
    """The paper's Fig. 5/6 for one scene size: absolute coverage, absolute gain over the
    baseline, relative coverage and relative gain, at the checkpoints."""
    fig, axes = plt.subplots(2, 2, figsize=(11, 7.5), sharex=True)
    base = summary.get(baseline)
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
            if base is not None and label != baseline:
                bpts = {int(k): v for k, v in base[key].items() if v is not None}
                g = [(cp, scale * (v - bpts[cp])) for cp, v in pts if cp in bpts]
                if g:
                    gain_ax.plot([x[0] for x in g], [x[1] for x in g], marker=".", label=label, color=color)
        ax.set_ylabel(ylabel)
        gain_ax.set_ylabel(("absolute gain (m²)" if key.startswith("coverage_abs") else "relative gain (points)")
                           + f" over {baseline}")
        gain_ax.axhline(0.0, color="0.5", lw=0.8)
    for ax in axes.ravel():
        for cp in CHECKPOINTS_S:
            ax.axvline(cp, color="0.92", lw=0.8, zorder=0)
        if ax.get_legend_handles_labels()[0]:
            ax.legend(loc="best", fontsize=7)
    for ax in axes[1]:
        ax.set_xlabel("time (s)")
    fig.suptitle(f"{size} scenes ({'<' if size == 'small' else '≥'} 60 m²)")
    fig.tight_layout()
    _save(fig, path)
