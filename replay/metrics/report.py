"""Aggregate session metrics into the paper's table and figures.

Definitions (the paper's section "Experimental setup"; README "The paper's experiment"):
    losses         tracking-loss events of one run over the whole suite, averaged over repeats
    finished       scenes that reached 95 % relative coverage in one run, averaged over repeats
    finish_time_s  mean over sessions of the time to 95 %; an unfinished session counts
                   with the session length it was given (it did not finish within it), even
                   if it stopped earlier because nothing reachable was left to explore
    coverage_rel_small / _large   mean relative coverage at each checkpoint, scenes under /
                   over 60 m²
"""

from __future__ import annotations

import json
import math
import os
from collections import defaultdict
from pathlib import Path
from typing import Iterable, Sequence

import numpy as np

from replay.errors import mean_count, plural
from replay.metrics.align import agreement, resample_to
from replay.metrics.coverage import CHECKPOINTS_S, VARIANTS
from replay.metrics.session import TIME_SHARES, SessionMetrics
from replay.recorded import NOT_EXPERIMENT

VARIANT_ORDER = VARIANTS   # the paper's order (replay.metrics.coverage)
PAPER_NAMES = {"base": "Base version (explore_lite)", "bump": "Bump detection",
               "expand": "Obstacle expanding", "orient": "Orientation coef"}
# the paper's Table 1 (31 scenes, 5 repeats, RGB-D): losses, finished scenes, finish time
PAPER_TABLE = {"base": (14.2, 21.6, 213.0), "bump": (13.8, 21.75, 205.0),
               "expand": (10.0, 23.4, 165.0), "orient": (10.4, 23.2, 157.0)}


def session_row(m: SessionMetrics, name: str | None = None) -> dict:
    """One flat row of ``sessions.parquet``; ``name`` is the log's path as the report names it
    (unique among the report's logs; the file name by default)."""
    row = {"path": name or os.path.basename(m.path), "scene": m.scene, "variant": m.variant, "label": m.label,
           "group": m.label, "incomplete": m.incomplete,
           "mode": m.mode,
           "seed": m.seed, "area_m2": m.area_m2, "size": m.size, "duration_s": round(m.duration_s, 6),
           "planned_s": m.planned_s if m.planned_s == m.planned_s else round(m.duration_s, 6),
           "gt_known_m2": None if m.gt_known_m2 != m.gt_known_m2 else round(m.gt_known_m2, 6),
           "finished": m.finished,
           "finish_time_s": m.finish_time_s, "losses": m.losses, "path_length_m": round(m.path_length_m, 6),
           "bumps": m.bumps,
           "localisation": m.localisation, "end_reason": m.end_reason,
           "reachable_left": m.reachable_left, "walled_off_reachable": m.walled_off_reachable,
           "revision": m.revision, "source_revision": m.source_revision}
    for k in TIME_SHARES:
        row[f"time_{k}"] = None if m.time_shares is None else m.time_shares[k]
    # a checkpoint after the session was cut (by its length, Ctrl-C, a torn file) is left empty:
    # only a session that ended done carries its final coverage forward
    for cp, ar in m.checkpoints().items():
        row[f"coverage_abs_{cp}"] = None if ar is None else round(ar[0], 6)
        row[f"coverage_rel_{cp}"] = None if ar is None or ar[1] != ar[1] else round(ar[1], 6)
    # no true map (an imported recording): no relative coverage, rather than a made-up one
    row["coverage_rel_end"] = (None if m.gt_known_m2 != m.gt_known_m2 else
                               round(m.coverage_rel[-1], 6) if m.coverage_rel else 0.0)
    if m.final_map is not None and m.ground_truth is not None and m.T_world_map is not None:
        ag = agreement(resample_to(m.final_map, m.T_world_map, m.ground_truth), m.ground_truth)
        row["coverage_aligned"] = round(ag["coverage_aligned"], 6)
        row["map_iou"] = round(ag["map_iou"], 6)
    else:
        row["coverage_aligned"] = None
        row["map_iou"] = None
    return row


def _pct1(x: float | None) -> str:
    """A share as ``61.6 %``; empty (–) where the logs do not support one."""
    return "–" if x is None else f"{100 * x:.1f} %"


def _variant_key(v: str) -> tuple[int, str]:
    return (VARIANT_ORDER.index(v) if v in VARIANT_ORDER else len(VARIANT_ORDER), v)


def _group_key(r: dict) -> str:
    g = r.get("group", r["label"])
    return g if r["mode"] == "rgbd" else f"{g}/{r['mode']}"


def summarize(rows: list[dict]) -> dict:
    """Per-experiment aggregates with the keys of ``summary.json``: one entry per group (label,
    and the configuration keys it differs in: :func:`name_groups`) and mode."""
    groups: dict[str, list[dict]] = defaultdict(list)
    for r in rows:
        groups[_group_key(r)].append(r)
    out = {}
    for key in sorted(groups, key=lambda k: _variant_key(groups[k][0]["variant"]) + (k,)):
        g = groups[key]
        by_scene: dict[str, list[dict]] = defaultdict(list)
        for r in g:
            by_scene[r["scene"]].append(r)
        # an unfinished session did not finish within the length it was given
        finish = [r["finish_time_s"] if r["finished"] else r.get("planned_s", r["duration_s"]) for r in g
                  if r["finished"] is not None]   # None: no true map to finish against
        # one run over the scene set: each scene's mean over its own repeats, summed over scenes.
        # With every scene run as often, that is the mean over repeats of each run's sum; a sweep
        # whose scenes have different repeat counts (seed 0 on all, more seeds on some) was
        # divided by the largest count before (12.33 of 31 scenes finished where 25 of 31 seed 0
        # runs and 6 of 13 for each further seed had)
        known = [[r for r in rows_ if r["finished"] is not None] for rows_ in by_scene.values()]
        known = [k for k in known if k]
        entry = {
            "variant": g[0]["variant"], "label": g[0]["label"], "group": g[0].get("group", g[0]["label"]),
            "mode": g[0]["mode"],
            "n_sessions": len(g), "n_scenes": len(by_scene), "n_repeats": len({r["seed"] for r in g}),
            "losses": float(sum(np.mean([r["losses"] for r in rows_]) for rows_ in by_scene.values())),
            "finished": float(sum(np.mean([bool(r["finished"]) for r in k]) for k in known))
            if finish else None,
            "finish_time_s": float(np.mean(finish)) if finish else None,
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


EFFECT_METRICS = ("coverage_rel_large_240", "finished", "finish_time_s", "losses")


def _effect_stats(sessions: list[dict], n_scenes: int) -> dict[str, float]:
    large = [r["coverage_rel_240"] for r in sessions if r["size"] == "large" and r["coverage_rel_240"] is not None]
    finish = [r["finish_time_s"] if r["finished"] else r.get("planned_s", r["duration_s"]) for r in sessions]
    return {"coverage_rel_large_240": float(np.mean(large)) if large else math.nan,
            "finished": float(np.mean([bool(r["finished"]) for r in sessions])) * n_scenes,
            "finish_time_s": float(np.mean(finish)),
            "losses": float(np.mean([r["losses"] for r in sessions])) * n_scenes}


def effects(rows: list[dict], n_boot: int = 1000, seed: int = 0) -> list[dict]:
    """Each variant against the one before it in the paper's order (same mode and
    localisation, recorded sessions only): the difference of large-flat relative coverage at
    240 s, finished scenes per run, finish time and losses per run, with a 95 % bootstrap
    interval over scenes and, within each scene, over its repeats (paired by scene; the
    generator is seeded, so the report is reproducible)."""
    rng = np.random.default_rng(seed)
    out = []
    groups: dict[tuple, dict[str, dict[str, list[dict]]]] = defaultdict(lambda: defaultdict(lambda: defaultdict(list)))
    for r in rows:
        if r["label"].split(" ")[0] != r["variant"] or "[replay" in r["label"]:
            continue
        named = r.get("group", r["label"])[len(r["label"]):].strip()
        groups[(r["mode"], r.get("localisation", "slam"), named)][r["variant"]][r["scene"]].append(r)
    for (mode, loc, named), by_var in sorted(groups.items()):
        present = [v for v in VARIANT_ORDER if v in by_var]
        for a, b in zip(present, present[1:]):
            scenes = sorted(set(by_var[a]) & set(by_var[b]))
            if not scenes:
                continue
            n = len(scenes)

            def diff(sel_a, sel_b, n=n):
                sa, sb = _effect_stats(sel_a, n), _effect_stats(sel_b, n)
                return {k: sb[k] - sa[k] for k in EFFECT_METRICS}

            point = diff([r for s in scenes for r in by_var[a][s]], [r for s in scenes for r in by_var[b][s]])
            boots: dict[str, list[float]] = {k: [] for k in EFFECT_METRICS}
            for _ in range(n_boot):
                pick = rng.integers(0, n, n)
                sa, sb = [], []
                for i in pick:
                    ra, rb = by_var[a][scenes[i]], by_var[b][scenes[i]]
                    sa += [ra[j] for j in rng.integers(0, len(ra), len(ra))]
                    sb += [rb[j] for j in rng.integers(0, len(rb), len(rb))]
                for k, v in diff(sa, sb).items():
                    boots[k].append(v)
            entry = {"from": a, "to": b, "mode": mode, "localisation": loc, "n_scenes": n}
            if named:
                entry["config"] = named
            for k in EFFECT_METRICS:
                vals = np.asarray([v for v in boots[k] if v == v])
                lo, hi = (np.percentile(vals, [2.5, 97.5]) if vals.size else (math.nan, math.nan))
                entry[k] = {"diff": None if point[k] != point[k] else round(point[k], 6),
                            "ci95": None if vals.size == 0 else [round(float(lo), 6), round(float(hi), 6)]}
            out.append(entry)
    return out


def effects_markdown(eff: list[dict]) -> str:
    """The effects as a table: difference [95 % interval], variant minus the one before."""
    if not eff:
        return ""
    lines = ["| step | mode | localisation | scenes | Δ C_rel large 240 s | Δ finished | Δ finish time (s) "
             "| Δ losses |",
             "|---|---|---|---:|---:|---:|---:|---:|"]

    def cell(e, k, scale=1.0, unit=""):
        d, ci = e[k]["diff"], e[k]["ci95"]
        if d is None:
            return "–"
        return f"{scale * d:+.1f}{unit} [{scale * ci[0]:+.1f}, {scale * ci[1]:+.1f}]"
    for e in eff:
        lines.append(f"| {e['from']} → {e['to']} | {e['mode']} | {e['localisation']} | {e['n_scenes']} | "
                     f"{cell(e, 'coverage_rel_large_240', 100, ' %')} | {cell(e, 'finished')} | "
                     f"{cell(e, 'finish_time_s')} | {cell(e, 'losses')} |")
    return "\n".join(lines) + "\n"


def _mean(values: Iterable) -> float | None:
    v = [x for x in values if x is not None]
    return round(float(np.mean(v)), 6) if v else None


def table_markdown(summary: dict, with_paper: bool = True) -> str:
    """The paper's Table 1: variant × tracking losses, finished scenes, average finish time."""
    lines = ["| Variant | Tracking losses | Finished scenes | Avg. finish time (s) | Sessions |",
             "|---|---:|---:|---:|---:|"]
    for e in summary.values():
        v = e["variant"]
        extra = e["group"][len(v):] if e["group"].startswith(v) else f" {e['group']}"
        name = PAPER_NAMES.get(v, v) + extra + (f" ({e['mode']})" if e["mode"] != "rgbd" else "")
        fin = "–" if e["finished"] is None else f"{mean_count(e['finished'])} of {e['n_scenes']}"
        ft = "–" if e["finish_time_s"] is None else f"{e['finish_time_s']:.0f}"
        lines.append(f"| {name} | {e['losses']:.1f} | {fin} | {ft} | {e['n_sessions']} |")
    if with_paper:
        lines += ["", "The paper (31 scenes × 5 repeats, RGB-D, 240 s):", "",
                  "| Variant | Tracking losses | Finished scenes | Avg. finish time (s) |", "|---|---:|---:|---:|"]
        for v, (lo, fi, paper_ft) in PAPER_TABLE.items():
            lines.append(f"| {PAPER_NAMES[v]} | {lo} | {fi} of 31 | {paper_ft:.0f} |")
    return "\n".join(lines) + "\n"


def compare_markdown(rows: list[dict]) -> str:
    """Side by side per scene and seed: each label's final relative coverage, map IoU and losses
    (e.g. a recording against its SLAM re-runs with other parameters)."""
    rows = [dict(r, group=r.get("group", r["label"])) for r in rows]
    variant_of = {r["group"]: r["variant"] for r in rows}
    labels = sorted(variant_of, key=lambda k: (_variant_key(variant_of[k]), k))
    by_key: dict[tuple, dict[str, list[dict]]] = defaultdict(lambda: defaultdict(list))
    for r in rows:
        by_key[(r["scene"], r["seed"], r["mode"])][r["group"]].append(r)
    head = "| scene | seed | " + " | ".join(f"{lab}: C_rel end / IoU / losses" for lab in labels) + " |"
    lines = [head, "|---|---:|" + "---:|" * len(labels)]
    for (scene, seed, _), cells in sorted(by_key.items()):
        # two sessions of one label, scene and seed (copies recorded at different revisions,
        # say) get a line each, never one in place of the other
        for i in range(max(len(v) for v in cells.values())):
            vals = []
            for lab in labels:
                group = cells.get(lab, [])
                if i >= len(group):
                    vals.append("–")
                    continue
                r = group[i]
                iou = "–" if r["map_iou"] is None else f"{r['map_iou']:.3f}"
                flag = f" ({r['path']})" if len(group) > 1 else ""
                vals.append(f"{_pct1(r['coverage_rel_end'])} / {iou} / {r['losses']}{flag}")
            lines.append(f"| {scene} | {seed} | " + " | ".join(vals) + " |")
    return "\n".join(lines) + "\n"


def report_markdown(summary: dict, rows: list[dict], figures: list[str], maps: list[str],
                    compare: bool, warnings: Sequence[str] = (), sources: Sequence[str] = ()) -> str:
    """``report.md``: the table, the figures, every session, and what the numbers mean;
    ``sources``: the reports a merged report was made of."""
    n = len(rows)
    scenes = len({r["scene"] for r in rows})
    durations = sorted({r["duration_s"] for r in rows})
    lines = ["# Exploration report", "",
             f"{plural(n, 'session')} over {plural(scenes, 'scene')}; session lengths "
             f"{durations[0]:.0f}–{durations[-1]:.0f} s.", ""]
    if sources:
        lines += [f"Merged by `vslam-replay merge` from the sessions of {plural(len(sources), 'report')}: "
                  + ", ".join(f"`{s}`" for s in sources) + "; their map images stay in those reports.", ""]
    revs = revisions(rows)
    lines += [f"Code revision{'s' if len(revs) != 1 else ''} of the logs: "
              f"{', '.join(f'`{r}`' for r in revs) if revs else 'not recorded'}.", ""]
    lines += [f"**Note:** {w}." for w in warnings] + ([""] if warnings else [])
    lines += [
             "## Table 1", "", table_markdown(summary), "",
             "Losses: tracking-loss events of one run over the whole scene set, averaged over repeats. "
             "Finished: scenes reaching 95 % relative coverage, averaged over repeats. Finish time: mean "
             "time to 95 %, an unfinished session counting with the session length it was given.", "",
             "## Coverage", ""]
    lines += [f"![{f}]({f})" for f in figures]
    lines += ["", "Relative coverage is the paper's: known SLAM-map cells over known ground-truth cells "
              "(it can pass 100 % when SLAM maps space the ground truth does not hold, e.g. with drift). "
              "`coverage_aligned` in sessions.parquet counts only cells that agree with the ground truth "
              "after aligning by the known start pose; `map_iou` is those over the cells known in either map.", "",
              "| variant | C_rel small 240 s | C_rel large 240 s | map IoU | aligned coverage |",
              "|---|---:|---:|---:|---:|"]
    last = str(CHECKPOINTS_S[-1])
    for key, e in summary.items():
        def pct(v):
            return "–" if v is None else f"{100 * v:.1f} %"
        iou = "–" if e["map_iou"] is None else f"{e['map_iou']:.3f}"
        lines.append(f"| {key} | {pct(e['coverage_rel_small'][last])} | {pct(e['coverage_rel_large'][last])} | "
                     f"{iou} | {pct(e['coverage_aligned'])} |")
    if compare:
        lines += ["", "## Side by side", "", compare_markdown(rows)]
    lines += ["", "## Sessions", "", "| log | scene | m² | label | seed | C_rel end | finish (s) | losses | "
              "path (m) | bumps | IoU |", "|---|---|---:|---|---:|---:|---:|---:|---:|---:|---:|"]
    for r in rows:
        fin = "–" if r["finish_time_s"] is None else f"{r['finish_time_s']:.0f}"
        iou = "–" if r["map_iou"] is None else f"{r['map_iou']:.3f}"
        bumps = "–" if r.get("bumps") is None else str(r["bumps"])
        flag = f" **{r['incomplete']}**" if r.get("incomplete") else ""
        area = "–" if r["area_m2"] != r["area_m2"] else f"{r['area_m2']:.0f}"
        lines.append(f"| {r['path']}{flag} | {r['scene']} | {area} | {r['group']} | {r['seed']} | "
                     f"{_pct1(r['coverage_rel_end'])} | {fin} | {r['losses']} | {r['path_length_m']:.1f} | "
                     f"{bumps} | {iou} |")
    if maps:
        lines += ["", "## Maps (SLAM map aligned by the start pose, beside the ground truth)", ""]
        lines += [f"![{m}]({m})" for m in maps]
    return "\n".join(lines) + "\n"


def _show(v) -> str:
    if isinstance(v, str):
        return v
    if isinstance(v, bool):
        return "true" if v else "false"
    return "–" if v is None else repr(v)


def name_groups(metrics: list[SessionMetrics]) -> tuple[list[str], list[str]]:
    """Name each session's experiment: its label, and, where sessions differ in other
    configuration keys, those keys' values (``orient {planner.algorithm=a_star}``).

    Two sessions are one experiment when their whole recorded configuration is the same, less
    the seed and the replay provenance (which are not configuration).  A key is named when two
    sessions of one label differ in it, or when two sessions differ in it and it is not set by
    the variant preset (``explore.*``), by hand away from the preset (``[set: …]`` in the
    label) or, for derived logs, by the replay (``slam.*``, named in the label).

    Returns:
        (one name per session, warning lines).
    """
    keys = sorted({k for m in metrics for k in m.config} - set(NOT_EXPERIMENT))
    named = []
    for k in keys:
        by_label: dict[str, set] = defaultdict(set)
        everywhere: set = set()
        for m in metrics:
            v = json.dumps(m.config.get(k), sort_keys=True)
            by_label[m.label].add(v)
            named_by_label = m.changes is not None and any(c.partition("=")[0] == k for c in m.changes)
            if not k.startswith("explore.") and not (k.startswith("slam.") and "[replay" in m.label) \
                    and not named_by_label:
                everywhere.add(v)
        if any(len(v) > 1 for v in by_label.values()) or len(everywhere) > 1:
            named.append(k)
    names = [m.label + (" {" + ", ".join(f"{k}={_show(m.config.get(k))}" for k in named) + "}" if named else "")
             for m in metrics]
    warn = []
    if named:
        warn.append(f"sessions differ in {', '.join(named)}: {len(set(names))} experiments, reported "
                    "as separate rows named by those keys")
    return names, warn


def revisions(rows: list[dict]) -> list[str]:
    """The code revisions the report's logs were made at (recorded and, for derived logs, the
    recording of their sources), sorted."""
    return sorted({r[k] for r in rows for k in ("revision", "source_revision") if r.get(k)})


def revision_warnings(rows: list[dict]) -> list[str]:
    """Warnings when the logs come from several revisions, or from another than this code's."""
    from replay.log.metadata import code_revision
    revs = revisions(rows)
    out = []
    if len(revs) > 1:
        out.append(f"the logs come from {len(revs)} code revisions ({', '.join(r[:12] for r in revs)}): "
                   f"their numbers may differ for that reason alone")
    running = code_revision()
    if running and revs and any(r != running for r in revs):
        out.append(f"the logs were made at {', '.join(r[:12] for r in revs if r != running)}; this eval runs "
                   f"at {running[:12]}")
    unknown = sum(1 for r in rows if not r.get("revision"))
    if unknown and revs:
        out.append(f"{unknown} log{'s' if unknown != 1 else ''} do{'es' if unknown == 1 else ''} not record "
                   f"the code revision")
    return out


def _write_tables(rows: list[dict], out_dir: Path, include_incomplete: bool,
                  warnings: list[str]) -> tuple[dict, list[str]]:
    """sessions.parquet, summary.json, effects.json, table.md and the coverage figures of
    ``rows``; appends to ``warnings``.  Returns (summary, figure names)."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    from replay.metrics.plots import plot_coverage, plot_coverage_gains

    pq.write_table(pa.Table.from_pylist(rows), out_dir / "sessions.parquet")
    left_out = [r for r in rows if r["incomplete"]]
    used = rows if include_incomplete else [r for r in rows if not r["incomplete"]]
    if left_out:
        warnings.append(f"{len(left_out)} incomplete log{'s' if len(left_out) != 1 else ''} ("
                        + ", ".join(f"{r['path']}: {r['incomplete']}" for r in left_out[:5])
                        + (", …" if len(left_out) > 5 else "") + ")"
                        + (": included in the averages (--include-incomplete)" if include_incomplete
                           else ": listed, left out of the averages (--include-incomplete counts them)"))
    warnings += revision_warnings(rows)
    summary = summarize(used)
    eff = effects(used)
    (out_dir / "summary.json").write_text(json.dumps(summary, indent=1, sort_keys=True) + "\n")
    (out_dir / "effects.json").write_text(json.dumps(eff, indent=1, sort_keys=True) + "\n")
    (out_dir / "table.md").write_text(table_markdown(summary) + ("\n" + effects_markdown(eff) if eff else ""))
    figures = []
    for size in ("small", "large"):
        series: dict[str, tuple[Sequence[float], Sequence[float]]] = {}
        for key, e in summary.items():
            pts = [(cp, c) for cp, c in ((int(k), v) for k, v in e[f"coverage_rel_{size}"].items()) if c is not None]
            if pts:
                series[key] = ([0] + [p[0] for p in pts], [0.0] + [p[1] for p in pts])
        if series:
            plot_coverage(series, out_dir / f"coverage_{size}.png",
                          title=f"{size} scenes ({'<' if size == 'small' else '≥'} 60 m²)")
            plot_coverage_gains(summary, size, out_dir / f"coverage_gains_{size}.png")
            figures += [f"coverage_{size}.png", f"coverage_gains_{size}.png"]
    return summary, figures


def write_report(metrics: list[SessionMetrics], out_dir: Path, *, compare: bool = False,
                 map_images: bool = True, names: list[str] | None = None,
                 include_incomplete: bool = False) -> tuple[dict, list[str]]:
    """Write sessions.parquet, summary.json, table.md, coverage figures, map images and report.md.

    Args:
        names: each log's name in the report (unique; relative to the folder that holds them
            all); the file names by default.
        include_incomplete: average truncated and interrupted logs too (they are always listed,
            flagged, in sessions.parquet and report.md).

    Returns:
        (summary, warning lines).
    """
    from replay.metrics.plots import plot_maps

    groups, warnings = name_groups(metrics)
    names = names or [os.path.basename(m.path) for m in metrics]
    unsorted = []
    for m, name, group in zip(metrics, names, groups):
        row = session_row(m, name)
        row["group"] = group
        unsorted.append((row, m))
    pairs = sorted(unsorted, key=lambda p: (p[0]["scene"], p[0]["group"], p[0]["mode"], p[0]["seed"], p[0]["path"]))
    rows = [p[0] for p in pairs]
    summary, figures = _write_tables(rows, out_dir, include_incomplete, warnings)
    maps = []
    if map_images:
        (out_dir / "maps").mkdir(exist_ok=True)
        for row, m in pairs:
            if m.final_map is None or m.ground_truth is None or m.T_world_map is None:
                continue
            name = f"maps/{Path(row['path']).with_suffix('.png').as_posix()}"
            (out_dir / name).parent.mkdir(parents=True, exist_ok=True)
            plot_maps(m.final_map, m.ground_truth, m.T_world_map, out_dir / name, trajectory=m.trajectory,
                      slam_path=m.slam_trajectory,
                      title=f"{row['scene']} ({row['area_m2']:.0f} m²), {row['label']}, seed {row['seed']}")
            maps.append(name)
    if compare:
        (out_dir / "compare.md").write_text(compare_markdown(rows))
    (out_dir / "report.md").write_text(report_markdown(summary, rows, figures, maps, compare, warnings))
    return summary, warnings


# what identifies one session of an experiment: two reports that both hold it would count it twice
SESSION_KEY = ("scene", "group", "mode", "localisation", "seed")


def read_report_rows(report: str | os.PathLike[str]) -> list[dict]:
    """The session rows of a report written by ``vslam-replay eval`` (its sessions.parquet).

    Raises:
        VslamError: not such a report, or its sessions.parquet cannot be read.
    """
    import pyarrow as pa
    import pyarrow.parquet as pq

    from replay.errors import VslamError

    p = Path(report)
    f = p / "sessions.parquet"
    if not p.is_dir():
        raise VslamError(f"{report}: no such report folder")
    if not f.is_file():
        raise VslamError(f"{report}: not a report of vslam-replay eval (no sessions.parquet)")
    try:
        rows = pq.read_table(f).to_pylist()
    except (OSError, pa.ArrowException) as err:
        raise VslamError(f"{f}: cannot read it ({err})") from err
    missing = [k for k in ("path",) + SESSION_KEY + ("label", "variant", "size", "incomplete", "losses",
                                                    "finished", "coverage_rel_240") if rows and k not in rows[0]]
    if missing:
        raise VslamError(f"{f}: not a sessions table of vslam-replay eval (no column {', '.join(missing)})")
    return rows


def merge_rows(tables: Sequence[tuple[str, list[dict]]]) -> tuple[list[dict], list[str]]:
    """The session rows of several reports as one table: (rows, warning lines).

    Each row's ``path`` is prefixed with the name of the report it came from.  A session (scene,
    experiment, mode, localisation, seed) held by two reports is counted once when the two rows
    agree in everything but the path (one log evaluated twice), and refused when they differ:
    averaging both would weigh that scene and seed double.

    Raises:
        VslamError: the reports' tables have different columns (written by different versions
            of eval), or one session is in two reports with different results.
    """
    from replay.errors import VslamError

    warnings: list[str] = []
    first_name, first = next(((n, r) for n, r in tables if r), (None, []))
    columns = set(first[0]) if first else set()
    seen: dict[tuple, tuple[str, dict]] = {}
    rows: list[dict] = []
    for name, table in tables:
        if table and set(table[0]) != columns:
            miss, extra = sorted(columns - set(table[0])), sorted(set(table[0]) - columns)
            raise VslamError(f"{name}: its sessions table has other columns than {first_name}'s ("
                             + "; ".join(x for x in (f"missing {', '.join(miss)}" if miss else "",
                                                    f"extra {', '.join(extra)}" if extra else "") if x)
                             + "): written by another version of eval; evaluate its logs again")
        own: set[tuple] = set()
        for r in table:
            key = tuple(r[k] for k in SESSION_KEY)
            if key in seen and key not in own:
                other_name, other = seen[key]
                differ = [k for k in r if k != "path" and r[k] != other[k]]
                what = f"{r['scene']} {r['group']} ({r['mode']}, {r['localisation']}) seed {r['seed']}"
                if differ:
                    raise VslamError(f"{what} is in both {other_name} and {name}, with different "
                                     f"{', '.join(differ[:3])}{', …' if len(differ) > 3 else ''}: "
                                     "merge reports of different seeds or experiments")
                warnings.append(f"{what} is in both {other_name} and {name} with the same results: counted once")
                continue
            own.add(key)
            seen.setdefault(key, (name, r))
            rows.append(dict(r, path=f"{name}/{r['path']}"))
    rows.sort(key=lambda r: (r["scene"], r["group"], r["mode"], r["seed"], r["path"]))
    return rows, warnings


def write_merged_report(tables: Sequence[tuple[str, list[dict]]], out_dir: Path, *,
                        include_incomplete: bool = False) -> tuple[dict, list[str], int]:
    """A report (sessions.parquet, summary.json, effects.json, table.md, coverage figures,
    report.md) over the sessions of several reports, as if eval had read all their logs at
    once; map images are not copied.  Returns (summary, warning lines, sessions)."""
    rows, warnings = merge_rows(tables)
    if not rows:
        from replay.errors import VslamError
        raise VslamError("the reports hold no sessions")
    summary, figures = _write_tables(rows, out_dir, include_incomplete, warnings)
    (out_dir / "report.md").write_text(report_markdown(summary, rows, figures, [], False, warnings,
                                                       sources=[n for n, _ in tables]))
    return summary, warnings, len(rows)
