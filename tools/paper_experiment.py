"""The paper's experiment: the RGB-D ablation, the monocular runs, evaluation, docs/results.md.

Usage:
    python tools/paper_experiment.py [--scenes 01,05,...|all] [--variants base,bump,expand,orient]
        [--repeats 1] [--seed 0] [--duration 240] [-j 2] [-o runs/paper]
        [--add-reports docs/results/ablation_REV_s0,...]
        [--mono-ckpt out/depth/finetuned.pt --mono-scenes 03,08,13,18,23,28]
        [--depth-results out/depth/results.json] [--docs docs] [--skip-runs]

1. ``vslam-record sweep`` of bench31 × variants × repeats in RGB-D mode (resumable).
2. With --mono-ckpt: the ``orient`` variant in monocular mode (SLAM on the network's depth)
   on the held-out scenes, beside the same scenes in RGB-D.
3. ``vslam-replay eval`` over both; with --add-reports, ``vslam-replay merge`` of that report
   with earlier ones (repeats recorded on other days or machines, oracle runs), so that one
   page reports every repeat without keeping their logs.
   With --skip-runs and no logs under OUT/rgbd, the merge of the --add-reports alone.
4. ``docs/results.md`` and its small PNGs, every number computed from the report files
   (the paper's own figures are quoted from its Table 1 and text); its one hand-written part,
   the discussion of why, is tools/results_discussion.md, included as it stands.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
from pathlib import Path

from replay.metrics.report import PAPER_NAMES, PAPER_TABLE

# the paper's relative coverage at 240 s (section "Results with RGB-D input"): base → orient
DEFAULT_OUTPUT = "runs/paper"
DEFAULT_DEPTH_RESULTS, DEFAULT_DEPTH_DATA = "out/depth/results.json", "out/depth/data_heldout"
PAPER_MONO = (44, 77)  # the paper's monocular vs RGB-D relative coverage at 240 s, %
PAPER_COVERAGE_240 = {"small": {"base": 0.94, "bump": 0.97}, "large": {"base": 0.78, "bump": 0.80,
                                                                       "expand": 0.84, "orient": 0.84}}
DISCUSSION = Path(__file__).with_name("results_discussion.md")  # the hand-written discussion (no numbers)


def _run(argv: list[str]) -> None:
    print("$", " ".join(argv), flush=True)
    rc = subprocess.run(argv).returncode
    if rc not in (0, 1):  # 1: some sweep jobs failed (reported), the rest is usable
        raise SystemExit(f"command failed with exit code {rc}")


def _scene_ids(spec: str) -> str:
    if spec == "all":
        return ",".join(f"{i:02d}" for i in range(1, 32))
    return spec


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenes", default="all", help="bench31 members (01,05,...) or all")
    ap.add_argument("--variants", default="base,bump,expand,orient")
    ap.add_argument("--repeats", type=int, default=1)
    ap.add_argument("--seed", type=int, default=0, help="seed of repeat 0 (repeat r uses seed + r)")
    ap.add_argument("--add-reports", default="",
                    help="eval reports of earlier runs (other seeds, oracle runs) to merge with this one")
    ap.add_argument("--duration", type=float, default=240.0)
    ap.add_argument("-j", "--jobs", type=int, default=2)
    ap.add_argument("-o", "--output", default=DEFAULT_OUTPUT)
    ap.add_argument("--mono-ckpt", default=None, help="fine-tuned depth network for the monocular runs")
    ap.add_argument("--mono-scenes", default="03,08,13,18,23,28", help="held-out bench31 members")
    ap.add_argument("--depth-results", default=DEFAULT_DEPTH_RESULTS,
                    help="tools/depth_protocol.py results to quote (depth metrics)")
    ap.add_argument("--depth-data", default=DEFAULT_DEPTH_DATA,
                    help="held-out image-depth pairs to evaluate the monocular network on")
    ap.add_argument("--docs", default="docs")
    ap.add_argument("--skip-runs", action="store_true",
                    help="record nothing: evaluate OUT's logs and write the page; with no logs in OUT/rgbd, "
                         "make it from the --add-reports alone")
    args = ap.parse_args()
    out = Path(args.output)
    bin_dir = Path(sys.executable).parent
    record, replay = str(bin_dir / "vslam-record"), str(bin_dir / "vslam-replay")
    common = ["--duration", repr(args.duration), "-j", str(args.jobs), "-q"]
    if not args.skip_runs:
        _run([record, "sweep", "--suite", "bench31", "--scenes", _scene_ids(args.scenes), "--variants",
              args.variants, "--repeats", str(args.repeats), "--seed", str(args.seed), "-o", str(out / "rgbd"),
              *common])
        if args.mono_ckpt:
            _run([record, "sweep", "--suite", "bench31", "--scenes", args.mono_scenes, "--variants", "orient",
                  "--repeats", str(args.repeats), "--mode", "mono", "--depth-model", args.mono_ckpt,
                  "-o", str(out / "mono"), *common])
            _run([record, "sweep", "--suite", "bench31", "--scenes", args.mono_scenes, "--variants", "orient",
                  "--repeats", str(args.repeats), "-o", str(out / "rgbd"), *common])
    added = [r for r in args.add_reports.split(",") if r]
    ours: list[str] = []   # this run's own report, merged with the added ones
    if args.skip_runs and not (out / "rgbd").is_dir():
        # no logs of this run: the page is made from the earlier reports alone (their logs not kept)
        if not added:
            raise SystemExit(f"paper_experiment: --skip-runs: {out / 'rgbd'} holds no logs and no --add-reports "
                             "names a report to make the page from")
        missing = [r for r in added if not (Path(r) / "sessions.parquet").is_file()]
        if missing:
            raise SystemExit(f"paper_experiment: {missing[0]}: no report there (no sessions.parquet)")
        out.mkdir(parents=True, exist_ok=True)
    else:
        logs = [str(out / "rgbd")] + ([str(out / "mono")] if (out / "mono").is_dir() else [])
        _run([replay, "eval", *logs, "-o", str(out / "report"), "--force", "-j", str(args.jobs)])
        if args.mono_ckpt and Path(args.depth_data).is_dir():
            res = subprocess.run([replay, "eval-depth", args.depth_data, args.mono_ckpt, "--json"],
                                 capture_output=True, text=True)
            if res.returncode == 0:
                (out / "report" / "depth_eval.json").write_text(res.stdout.strip().splitlines()[-1] + "\n")
        ours = [str(out / "report")]
    report = out / "report"
    if added:
        report = out / "report_merged"
        _run([replay, "merge", *ours, *added, "-o", str(report), "--force"])
    write_results(report, Path(args.docs), args, Path(args.depth_results))
    return 0


def _pct(v) -> str:
    return "–" if v is None else f"{100 * v:.1f} %"


def write_results(report: Path, docs: Path, args, depth_results: Path) -> None:
    """docs/results.md from the report's files; figures copied to docs/results/."""
    import pyarrow.parquet as pq

    from replay.metrics.plots import plot_coverage, plot_coverage_gains
    from replay.metrics.report import summarize

    from replay.log.metadata import code_revision
    written_at = code_revision()   # before this page's own figures change the checkout
    summary = json.loads((report / "summary.json").read_text())
    rows = pq.read_table(report / "sessions.parquet").to_pylist()
    # the ablation compares variants on the scenes every variant ran (the monocular reference
    # sessions add RGB-D orient runs on other scenes)
    rgbd_rows = [r for r in rows if r["mode"] == "rgbd" and r["label"] == r["variant"]]
    variants = {r["variant"] for r in rgbd_rows}
    common = {sc for sc in {r["scene"] for r in rgbd_rows}
              if {r["variant"] for r in rgbd_rows if r["scene"] == sc} == variants}
    ablation_rows = [r for r in rgbd_rows if r["scene"] in common]
    rgbd = summarize(ablation_rows)
    mono = {k: v for k, v in summary.items() if k.endswith("/mono")}
    figs = docs / "results"
    figs.mkdir(parents=True, exist_ok=True)
    for size in ("small", "large"):
        series = {k: ([0] + [int(c) for c, v in e[f"coverage_rel_{size}"].items() if v is not None],
                      [0.0] + [v for v in e[f"coverage_rel_{size}"].values() if v is not None])
                  for k, e in rgbd.items()}
        series = {k: v for k, v in series.items() if len(v[0]) > 1}
        if series:
            plot_coverage(series, figs / f"coverage_{size}.png",
                          title=f"{size} scenes ({'<' if size == 'small' else '≥'} 60 m²), RGB-D ablation")
            plot_coverage_gains(rgbd, size, figs / f"coverage_gains_{size}.png")
    scenes = sorted(common)
    n_small = len({r["scene"] for r in ablation_rows if r["size"] == "small"})
    repeats = max((e["n_repeats"] for e in rgbd.values()), default=0)
    from replay.metrics.report import revisions
    revs = revisions(rows)
    slam_revs = revisions(ablation_rows)
    L = ["# Results", "",
         "Generated by `tools/paper_experiment.py` from `vslam-replay eval` output; no number here is typed",
         "by hand except the paper's, which are quoted from its Table 1 and text.", "",
         "Code: the sessions were recorded at " + (", ".join(f"`{r}`" for r in revs) if revs else
                                                  "a revision their logs do not record")
         + (f" (the SLAM ablation's at {', '.join(f'`{r}`' for r in slam_revs)})"
            if slam_revs and slam_revs != revs else "")
         + f"; this page was written at `{written_at or 'an installed package, not a checkout'}`.", "",
         "## Scale", "",
         f"RGB-D ablation: {len(scenes)} bench31 scenes ({n_small} small, {len(scenes) - n_small} large) × "
         f"{len(rgbd)} variants × {repeats} repeat(s), sessions of up to {args.duration:.0f} s "
         f"(a session ends early when nothing is left to explore), 160×120 camera. The paper: 31 scenes × 4 "
         "variants × 5 repeats, 240 s. Command:", "",
         f"    python tools/paper_experiment.py {'--skip-runs ' if args.skip_runs else ''}--scenes {args.scenes} "
         f"--repeats {args.repeats} "
         + (f"--seed {args.seed} " if args.seed else "")
         + f"--duration {args.duration:g} -j {args.jobs}"
         + (f" --add-reports {args.add_reports}" if args.add_reports else "")
         + (f" --mono-ckpt {args.mono_ckpt}" if args.mono_ckpt else "")
         + (f" --depth-results {args.depth_results}" if args.depth_results != DEFAULT_DEPTH_RESULTS else "")
         + (f" --depth-data {args.depth_data}" if args.depth_data != DEFAULT_DEPTH_DATA else "")
         + (f" -o {args.output}" if args.output != DEFAULT_OUTPUT else ""),
         "", "## Table 1: ours beside the paper's", "",
         "| Variant | Tracking losses (ours) | (paper) | Finished scenes (ours) | (paper) | "
         "Avg. finish time, s (ours) | (paper) |", "|---|---:|---:|---:|---:|---:|---:|"]
    for v, e in rgbd.items():
        p = PAPER_TABLE.get(v, ("–", "–", "–"))
        L.append(f"| {PAPER_NAMES.get(v, v)} | {e['losses']:.1f} | {p[0]} | {e['finished']:.2f} of {e['n_scenes']} | "
                 f"{p[1]} of 31 | {e['finish_time_s']:.0f} | {p[2]} |")
    L += ["", "Our losses and finished scenes are totals over our scene set, so compare their direction "
          "across variants with the paper's rather than their size.", "",
          "## Relative coverage at 240 s", "",
          "| Variant | small (ours) | small (paper) | large (ours) | large (paper) | map IoU (ours) |",
          "|---|---:|---:|---:|---:|---:|"]
    for v, e in rgbd.items():
        ps = PAPER_COVERAGE_240["small"].get(v)
        pl = PAPER_COVERAGE_240["large"].get(v)
        L.append(f"| {PAPER_NAMES.get(v, v)} | {_pct(e['coverage_rel_small']['240'])} | {_pct(ps)} | "
                 f"{_pct(e['coverage_rel_large']['240'])} | {_pct(pl)} | "
                 f"{'–' if e['map_iou'] is None else format(e['map_iou'], '.3f')} |")
    L += ["", "The paper gives small-scene coverage at 240 s only for the base version and with the bump "
          "detector (the later enhancements did not change it), and large-scene coverage for all four.", "",
          "![relative coverage, small scenes](results/coverage_small.png)",
          "![relative coverage, large scenes](results/coverage_large.png)", "",
          "The paper's Fig. 5 and 6 layout (absolute coverage, gain over base, relative coverage, gain):", "",
          "![gains, small scenes](results/coverage_gains_small.png)",
          "![gains, large scenes](results/coverage_gains_large.png)", "",
          "## Which effects reproduce", ""]
    L += _effects(ablation_rows)
    L += ["", "## Oracle localisation", ""] + _oracle(rows, rgbd, slam_revs)
    L += ["", DISCUSSION.read_text(encoding="utf-8").rstrip("\n")]
    L += ["", "## Monocular mode", ""]
    if mono:
        for k, e in mono.items():
            v = k.split("/")[0]
            ref_rows = [r for r in rows if r["mode"] == "rgbd" and r["variant"] == v and
                        r["scene"] in {x["scene"] for x in rows if x["mode"] == "mono"}]
            mono_rows = [r for r in rows if r["mode"] == "mono" and r["variant"] == v]
            import numpy as np
            c_mono = float(np.mean([r["coverage_rel_240"] for r in mono_rows]))
            c_rgbd = float(np.mean([r["coverage_rel_240"] for r in ref_rows])) if ref_rows else None
            a_mono = float(np.mean([r["coverage_aligned"] for r in mono_rows if r["coverage_aligned"] is not None]))
            a_rgbd = (float(np.mean([r["coverage_aligned"] for r in ref_rows if r["coverage_aligned"] is not None]))
                      if ref_rows else None)
            L += [f"Variant {v} on {e['n_scenes']} held-out scenes, SLAM on the fine-tuned network's depth:", "",
                  "| | monocular | RGB-D, same scenes |", "|---|---:|---:|",
                  f"| relative coverage at 240 s | {_pct(c_mono)} | {_pct(c_rgbd)} |",
                  f"| aligned coverage (cells that agree with the ground truth) | {_pct(a_mono)} | {_pct(a_rgbd)} |",
                  f"| tracking losses (total) | {e['losses']:.1f} | "
                  f"{sum(r['losses'] for r in ref_rows) / max(1, len({r['seed'] for r in ref_rows})):.1f} |", ""]
            if c_rgbd:
                aligned = f"; aligned coverage: {a_mono / a_rgbd:.2f}" if a_rgbd else ""
                L += [f"Monocular over RGB-D relative coverage: {c_mono / c_rgbd:.2f} (the paper: "
                      f"{PAPER_MONO[0]} % / {PAPER_MONO[1]} % = {PAPER_MONO[0] / PAPER_MONO[1]:.2f}){aligned}.", ""]
            # a session ends before its planned length only when the explorer reports nothing left
            early = [r for r in mono_rows if r["duration_s"] < r["planned_s"] - 0.5]
            if early:
                L += [f"{len(early)} of {len(mono_rows)} monocular sessions ended with exploration reported done, "
                      f"after "
                      f"{min(r['duration_s'] for r in early):.0f}–{max(r['duration_s'] for r in early):.0f} s "
                      f"with {min(r['path_length_m'] for r in early):.1f}–"
                      f"{max(r['path_length_m'] for r in early):.1f} m "
                      f"driven; of the RGB-D sessions on the same scenes, "
                      f"{sum(r['duration_s'] < r['planned_s'] - 0.5 for r in ref_rows)} of {len(ref_rows)}.", ""]
    else:
        L.append("Not run in this report (no --mono-ckpt).")
    if depth_results.exists():
        d = json.loads(depth_results.read_text())
        L += ["", "Depth network (tools/depth_protocol.py), on the held-out scenes' pairs:", "",
              "| network | AbsRel | RMSE (m) | δ<1.25 | δ<1.25² | δ<1.25³ |", "|---|---:|---:|---:|---:|---:|"]
        for name in ("pretrained", "finetuned"):
            m = d.get(name, {}).get("heldout")
            if m:
                L.append(f"| {name} | {m['abs_rel']:.3f} | {m['rmse']:.3f} | {m['delta1']:.3f} | "
                         f"{m['delta2']:.3f} | {m['delta3']:.3f} |")
    dj = report / "depth_eval.json"
    if dj.exists():
        d = json.loads(dj.read_text())
        m = d["metrics"]
        L += ["", f"The network the monocular sessions used ({Path(d['checkpoint']).name}), on "
              f"{d['pairs']} held-out pairs of {', '.join(d['scenes'])}:", "",
              "| AbsRel | SqRel | RMSE (m) | RMSElog | δ<1.25 | δ<1.25² | δ<1.25³ |",
              "|---:|---:|---:|---:|---:|---:|---:|",
              f"| {m['abs_rel']:.3f} | {m['sq_rel']:.3f} | {m['rmse']:.3f} | {m['rmse_log']:.3f} | {m['delta1']:.3f} | "
              f"{m['delta2']:.3f} | {m['delta3']:.3f} |"]
    L += ["", "## Sessions", "", f"All {len(rows)} sessions, one row each, are in `sessions.parquet` of the "
          f"report folder ({report}); {_maps_where(report)}. Bumps are collisions: "
          "runs of control ticks whose forward step a contact stopped, from the logged commands and true "
          "poses (pushing against a wall for a minute is one).", "",
          "| scene | m² | variant | mode | seed | C_rel 240 s | aligned | finish (s) | losses | bumps | path (m) |",
          "|---|---:|---|---|---:|---:|---:|---:|---:|---:|---:|"]
    for r in sorted(rows, key=lambda r: (r["mode"], r["scene"], r["label"], r["seed"])):
        fin = "–" if r["finish_time_s"] is None else f"{r['finish_time_s']:.0f}"
        bumps = "–" if r.get("bumps") is None else str(r["bumps"])
        L.append(f"| {r['scene']} | {r['area_m2']:.0f} | {r['label']} | {r['mode']} | {r['seed']} | "
                 f"{_pct(r['coverage_rel_240'])} | "
                 f"{_pct(r['coverage_aligned'])} | {fin} | {r['losses']} | {bumps} | {r['path_length_m']:.1f} |")
    (docs / "results.md").write_text("\n".join(x for x in L if x is not None) + "\n")
    print(f"wrote {docs / 'results.md'}")


# each enhancement must not lower these against the variant before it beyond the interval
# (finish time: not raise it); losses are judged from base to orient, below
_EFFECT_NAMES = {"coverage_rel_large_240": ("large-flat relative coverage at 240 s", 100.0, " %", True),
                 "finished": ("finished scenes", 1.0, "", True),
                 "finish_time_s": ("average finish time", 1.0, " s", False)}


def _effect_words(e: dict, k: str) -> tuple[str, bool | None]:
    """(``+1.2 % [-0.5, +3.0]``, whether the step does not go the wrong way beyond its 95 %
    interval; None where the logs give no interval)."""
    name, scale, unit, up = _EFFECT_NAMES[k]
    d, ci = e[k]["diff"], e[k]["ci95"]
    if d is None or ci is None:
        return "–", None
    text = f"{scale * d:+.2f}{unit} [{scale * ci[0]:+.2f}, {scale * ci[1]:+.2f}]"
    return text, (ci[1] >= 0) if up else (ci[0] <= 0)


def _maps_where(report: Path) -> str:
    """Where the per-session map images are: a merged report keeps none, the eval of this run's
    logs beside it does."""
    if (report / "maps").is_dir():
        return "per-session map images are in its `maps/`"
    if (report.parent / "report" / "maps").is_dir():
        return (f"per-session map images of this run's sessions are in `{report.parent / 'report' / 'maps'}/` "
                "(a merged report keeps none; those of the reports merged in are not in git)")
    return "no per-session map images were written"


def _effects(rows: list[dict]) -> list[str]:
    """Whether each of the paper's effects holds in our sessions: each enhancement against the
    variant before it, paired by scene, with 95 % bootstrap intervals over scenes and repeats
    (replay.metrics.report.effects); computed, not typed."""
    from replay.metrics.report import effects, effects_markdown

    eff = effects(rows)
    if not eff:
        return ["Fewer than two variants ran; no effect can be judged."]
    out = ["Each variant minus the one before it in the paper's order, paired by scene: the difference "
           "and its 95 % bootstrap interval over scenes and, within each, over repeats:", "",
           effects_markdown(eff).rstrip("\n"), ""]
    for e in eff:
        parts, held = [], []
        for k in _EFFECT_NAMES:
            text, ok = _effect_words(e, k)
            parts.append(f"{_EFFECT_NAMES[k][0]} {text}")
            held.append(ok)
        worse = [_EFFECT_NAMES[k][0] for k, h in zip(_EFFECT_NAMES, held) if h is False]
        if worse:
            verdict = f"does not hold: {', '.join(worse)} worse beyond the interval"
        elif all(h is True for h in held):
            verdict = "holds (nothing worse beyond its interval)"
        else:
            verdict = "cannot be judged (no interval)"
        out.append(f"- {PAPER_NAMES.get(e['to'], e['to'])} after {PAPER_NAMES.get(e['from'], e['from'])}: "
                   f"{'; '.join(parts)}. The paper's direction {verdict}.")
    bo = effects([r for r in rows if r["variant"] in ("base", "orient")])
    bo = [e for e in bo if e["from"] == "base" and e["to"] == "orient"]
    if bo:
        e = bo[0]
        d, ci = e["losses"]["diff"], e["losses"]["ci95"]
        p = PAPER_TABLE["orient"][0] - PAPER_TABLE["base"][0]
        if d is not None and ci is not None:
            fall = ("fall beyond the interval" if ci[1] < 0 else "fall, within the interval" if d < 0 else
                    "do not fall")
            out.append(f"- Tracking losses from base to orient: {d:+.2f} per run [{ci[0]:+.2f}, {ci[1]:+.2f}] "
                       f"(the paper: {p:+.1f}): they {fall}.")
    return out


def _oracle(rows: list[dict], ablation: dict, slam_revs: list[str]) -> list[str]:
    """The oracle-localisation rows (the agent on the true pose; an ablation), each beside the
    SLAM row of its variant; never averaged together.  ``slam_revs``: the revisions the SLAM
    ablation's logs were recorded at, named where they are not the oracle rows'."""
    from replay.metrics.report import summarize

    oracle = [r for r in rows if r["mode"] == "rgbd" and r.get("localisation") == "oracle"
              and r["label"] == f"{r['variant']} [oracle]"]
    if not oracle:
        return ["No oracle-localisation sessions in this report."]
    revs = sorted({r["revision"] for r in oracle if r.get("revision")})
    out = ["The agent on the logged true pose instead of SLAM's (`--set recorder.localisation=oracle`); the "
           "grid is still built from depth. These rows are never averaged with the SLAM rows. Oracle "
           "sessions recorded at " + (", ".join(f"`{r}`" for r in revs) or "an unrecorded revision") + ".", "",
           "| | sessions | repeats | C_rel small 240 s | C_rel large 240 s | finished | finish time (s) | "
           "losses | map IoU |", "|---|---:|---:|---:|---:|---:|---:|---:|---:|"]

    def line(name, e):
        fin = "–" if e["finished"] is None else f"{e['finished']:.2f} of {e['n_scenes']}"
        ft = "–" if e["finish_time_s"] is None else f"{e['finish_time_s']:.0f}"
        iou = "–" if e["map_iou"] is None else f"{e['map_iou']:.3f}"
        return (f"| {name} | {e['n_sessions']} | {e['n_repeats']} | {_pct(e['coverage_rel_small']['240'])} | "
                f"{_pct(e['coverage_rel_large']['240'])} | {fin} | {ft} | {e['losses']:.1f} | {iou} |")
    for e in summarize(oracle).values():
        out.append(line(f"{PAPER_NAMES.get(e['variant'], e['variant'])}, oracle pose", e))
        if e["variant"] in ablation:
            out.append(line(f"{PAPER_NAMES.get(e['variant'], e['variant'])}, SLAM", ablation[e["variant"]]))
    if slam_revs and slam_revs != revs:
        out += ["", "The SLAM rows beside them are the ablation's, recorded at "
                + ", ".join(f"`{r}`" for r in slam_revs) + ": not the same code, so their difference is not "
                "the oracle's alone."]
    return out


if __name__ == "__main__":
    sys.exit(main())
