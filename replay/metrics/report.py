"""Aggregate session metrics into the paper's table and figures.

Definitions (DESIGN.md "The method", paper section "Experimental setup"):
    losses         tracking-loss events of one run over the whole suite, averaged over repeats
    finished       scenes that reached 95 % relative coverage in one run, averaged over repeats
    finish_time_s  mean over sessions of the time to 95 %; an unfinished session counts
                   with its full length (it did not finish within it)
    coverage_rel_small / _large   mean relative coverage at each checkpoint, scenes under /
                   over 60 m²
"""

from __future__ import annotations

import json
import os
from collections import defaultdict
from pathlib import Path
from typing import Iterable

import numpy as np

from replay.metrics.align import agreement, resample_to
from replay.metrics.coverage import CHECKPOINTS_S
from replay.metrics.session import SessionMetrics

VARIANT_ORDER = ("base", "bump", "expand", "orient")
PAPER_NAMES = {"base": "Base version (explore_lite)", "bump": "Bump detection",
               "expand": "Obstacle expanding", "orient": "Orientation coef"}
# the paper's Table 1 (31 scenes, 5 repeats, RGB-D): losses, finished scenes, finish time
PAPER_TABLE = {"base": (14.2, 21.6, 213.0), "bump": (13.8, 21.75, 205.0),
               "expand": (10.0, 23.4, 165.0), "orient": (10.4, 23.2, 157.0)}


def session_row(m: SessionMetrics) -> dict:
    """One flat row of ``sessions.parquet``."""
    row = {"path": os.path.basename(m.path), "scene": m.scene, "variant": m.variant, "label": m.label,
           "mode": m.mode,
           "seed": m.seed, "area_m2": m.area_m2, "size": m.size, "duration_s": round(m.duration_s, 6),
           "gt_known_m2": round(m.gt_known_m2, 6), "finished": m.finished,
           "finish_time_s": m.finish_time_s, "losses": m.losses, "path_length_m": round(m.path_length_m, 6)}
    for cp, (a, r) in m.checkpoints().items():
        row[f"coverage_abs_{cp}"] = round(a, 6)
        row[f"coverage_rel_{cp}"] = round(r, 6)
    if m.final_map is not None and m.ground_truth is not None and m.T_world_map is not None:
        ag = agreement(resample_to(m.final_map, m.T_world_map, m.ground_truth), m.ground_truth)
        row["coverage_aligned"] = round(ag["coverage_aligned"], 6)
        row["map_iou"] = round(ag["map_iou"], 6)
    else:
        row["coverage_aligned"] = None
        row["map_iou"] = None
    return row


def _variant_key(v: str) -> tuple[int, str]:
    return (VARIANT_ORDER.index(v) if v in VARIANT_ORDER else len(VARIANT_ORDER), v)


def summarize(rows: list[dict]) -> dict:
    """Per-variant (and mode) aggregates with the keys of ``summary.json``."""
    groups: dict[str, list[dict]] = defaultdict(list)
    for r in rows:
        key = r["label"] if r["mode"] == "rgbd" else f"{r['label']}/{r['mode']}"
        groups[key].append(r)
    out = {}
    for key in sorted(groups, key=lambda k: _variant_key(k.split(" ")[0].split("/")[0]) + (k,)):
        g = groups[key]
        by_seed: dict[int, list[dict]] = defaultdict(list)
        for r in g:
            by_seed[r["seed"]].append(r)
        runs = list(by_seed.values())
        finish = [r["finish_time_s"] if r["finished"] else r["duration_s"] for r in g]
        entry = {
            "n_sessions": len(g), "n_scenes": len({r["scene"] for r in g}), "n_repeats": len(runs),
            "losses": float(np.mean([sum(r["losses"] for r in run) for run in runs])),
            "finished": float(np.mean([sum(bool(r["finished"]) for r in run) for run in runs])),
            "finish_time_s": float(np.mean(finish)),
            "map_iou": _mean([r["map_iou"] for r in g]),
            "coverage_aligned": _mean([r["coverage_aligned"] for r in g]),
        }
        for size in ("small", "large"):
            sub = [r for r in g if r["size"] == size]
            entry[f"coverage_rel_{size}"] = {str(cp): _mean([r[f"coverage_rel_{cp}"] for r in sub])
                                              for cp in CHECKPOINTS_S}
            entry[f"coverage_abs_{size}"] = {str(cp): _mean([r[f"coverage_abs_{cp}"] for r in sub])
                                              for cp in CHECKPOINTS_S}
            entry[f"n_{size}"] = len({r["scene"] for r in sub})
        out[key] = entry
    return out


def _mean(values: Iterable) -> float | None:
    v = [x for x in values if x is not None]
    return round(float(np.mean(v)), 6) if v else None


def table_markdown(summary: dict, with_paper: bool = True) -> str:
    """The paper's Table 1: variant × tracking losses, finished scenes, average finish time."""
    lines = ["| Variant | Tracking losses | Finished scenes | Avg. finish time (s) | Sessions |",
             "|---|---:|---:|---:|---:|"]
    for key, e in summary.items():
        base, _, mode = key.partition("/") if "[" not in key else (key, "", "")
        v, _, extra = base.partition(" ")
        name = PAPER_NAMES.get(v, v) + (f" {extra}" if extra else "") + (f" ({mode})" if mode else "")
        lines.append(f"| {name} | {e['losses']:.1f} | {e['finished']:.2f} of {e['n_scenes']} | "
                     f"{e['finish_time_s']:.0f} | {e['n_sessions']} |")
    if with_paper:
        lines += ["", "The paper (31 scenes × 5 repeats, RGB-D, 240 s):", "",
                  "| Variant | Tracking losses | Finished scenes | Avg. finish time (s) |", "|---|---:|---:|---:|"]
        for v, (lo, fi, ft) in PAPER_TABLE.items():
            lines.append(f"| {PAPER_NAMES[v]} | {lo} | {fi} of 31 | {ft:.0f} |")
    return "\n".join(lines) + "\n"


def write_report(metrics: list[SessionMetrics], out_dir: Path) -> dict:
    """Write sessions.parquet, summary.json, table.md and coverage plots into ``out_dir``."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    from replay.metrics.plots import plot_coverage

    rows = sorted((session_row(m) for m in metrics), key=lambda r: (r["scene"], r["variant"], r["mode"], r["seed"]))
    table = pa.Table.from_pylist(rows)
    pq.write_table(table, out_dir / "sessions.parquet")
    summary = summarize(rows)
    (out_dir / "summary.json").write_text(json.dumps(summary, indent=1, sort_keys=True) + "\n")
    (out_dir / "table.md").write_text(table_markdown(summary))
    for size in ("small", "large"):
        series = {}
        for key, e in summary.items():
            pts = [(cp, c) for cp, c in ((int(k), v) for k, v in e[f"coverage_rel_{size}"].items()) if c is not None]
            if pts:
                series[key] = ([0] + [p[0] for p in pts], [0.0] + [p[1] for p in pts])
        if series:
            plot_coverage(series, out_dir / f"coverage_{size}.png",
                          title=f"{size} scenes ({'<' if size == 'small' else '≥'} 60 m²)")
    return summary
