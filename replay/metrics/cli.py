"""``vslam-replay eval``: exploration metrics of logs, the paper's table and figures."""

from __future__ import annotations

import argparse

from replay.errors import VslamError, mean_count, plural


def register(sub: argparse._SubParsersAction) -> None:
    """Add the eval subcommand."""
    p = sub.add_parser("eval", help="coverage, finish time and tracking losses of logs; Table 1 and plots")
    p.add_argument("logs", nargs="+", metavar="LOG_OR_DIR", help="session logs, or folders searched for *.mcap")
    p.add_argument("-o", "--output", required=True, metavar="REPORT", help="report folder to create")
    p.add_argument("--force", action="store_true", help="replace REPORT if it exists")
    p.add_argument("-j", "--jobs", type=int, default=1, help="evaluate this many logs in parallel")
    p.add_argument("--compare", action="store_true",
                   help="also a side-by-side table per scene (e.g. a recording and its SLAM re-runs)")
    p.add_argument("--no-maps", action="store_true", help="skip the per-session map images")
    p.add_argument("-q", "--quiet", action="store_true", help="no progress bar")
    p.add_argument("--json", action="store_true", help="also print the summary as one JSON object (last line)")
    p.add_argument("--include-incomplete", action="store_true",
                   help="count truncated and interrupted logs in the averages (they are always listed, flagged)")
    p.set_defaults(func=cmd_eval)
    m = sub.add_parser("merge", help="one report over the sessions of several eval reports (repeats recorded apart)")
    m.add_argument("reports", nargs="+", metavar="REPORT", help="report folders written by vslam-replay eval")
    m.add_argument("-o", "--output", required=True, metavar="REPORT", help="report folder to create")
    m.add_argument("--force", action="store_true", help="replace REPORT if it exists")
    m.add_argument("--include-incomplete", action="store_true",
                   help="count truncated and interrupted logs in the averages (they are always listed, flagged)")
    m.add_argument("--json", action="store_true", help="also print the summary as one JSON object (last line)")
    m.set_defaults(func=cmd_merge)


def _evaluate(path: str):
    from replay.metrics.session import evaluate_log
    return evaluate_log(path)


def _print_summary(summary: dict) -> None:
    for key, e in summary.items():
        # the mean finish time counts an unfinished session with its length: not a time when none finished
        if e["finished"] is None:  # no true map in these logs (imported recordings)
            print(f"{key}: {plural(e['n_sessions'], 'session')}, losses {e['losses']:.1f}; no /ground_truth/map: "
                  f"relative coverage, finished scenes and finish time are left empty (absolute coverage, "
                  f"path length and losses are in the report)")
            continue
        fin = (f"mean finish time {e['finish_time_s']:.0f} s (unfinished sessions count with their length)"
               if e["finished"] > 0 else "none reached 95 %")
        print(f"{key}: {plural(e['n_sessions'], 'session')}, losses {e['losses']:.1f}, finished "
              f"{mean_count(e['finished'])} of {plural(e['n_scenes'], 'scene')}, {fin}")


def cmd_merge(args: argparse.Namespace) -> int:
    """Merge reports: each input is read whole before anything is written, and none is changed."""
    import sys

    from replay.log.files import relative_names
    from replay.log.output import atomic_output, check_output
    from replay.metrics.report import read_report_rows, revisions, write_merged_report

    check_output(args.output, args.force, kind="report", inputs=list(args.reports))
    names = relative_names([r.rstrip("/") or r for r in args.reports])
    if len(set(names)) != len(names):
        dup = next(n for n in names if names.count(n) > 1)
        raise VslamError(f"report {dup} is named twice")
    tables = [(n, read_report_rows(r)) for n, r in zip(names, args.reports)]
    try:
        with atomic_output(args.output, args.force, kind="report", inputs=list(args.reports),
                           written_by="vslam-replay merge") as tmp:
            tmp.mkdir()
            summary, warnings, n = write_merged_report(tables, tmp, include_incomplete=args.include_incomplete)
    except OSError as err:  # a full disk
        raise VslamError(f"cannot write {args.output}: {err.strerror or err}") from err
    for w in warnings:
        print(f"vslam-replay merge: warning: {w}", file=sys.stderr)
    _print_summary(summary)
    print(f"report: {args.output}/report.md (with sessions.parquet, summary.json, table.md, figures)")
    if args.json:
        import json
        rows = [r for _, t in tables for r in t]
        print(json.dumps({"report": str(args.output), "sessions": n, "warnings": warnings, "summary": summary,
                          "revisions": revisions(rows)}, sort_keys=True))
    return 0


def cmd_eval(args: argparse.Namespace) -> int:
    import sys

    from tqdm import tqdm

    from replay.log.files import distinct_logs, find_logs, relative_names
    from replay.log.output import atomic_output, check_output
    from replay.metrics.report import write_report

    if args.jobs < 1:
        raise VslamError(f"-j must be at least 1, got {args.jobs}")
    logs = find_logs(args.logs)
    # the report may not be, or hold, a log or folder it reads: refused before anything is read
    check_output(args.output, args.force, kind="report", inputs=list(args.logs) + logs)
    logs, dropped = distinct_logs(logs)
    for p, first in dropped:
        print(f"vslam-replay eval: warning: {p} has the same contents as {first}: counted once", file=sys.stderr)
    if args.jobs == 1:
        metrics = [_evaluate(str(p)) for p in tqdm(logs, desc="eval", unit="log", disable=True if args.quiet else None)]
    else:
        from concurrent.futures import ProcessPoolExecutor
        with ProcessPoolExecutor(max_workers=args.jobs) as pool:
            metrics = list(tqdm(pool.map(_evaluate, map(str, logs)), total=len(logs), desc="eval", unit="log",
                                disable=True if args.quiet else None))
    try:
        with atomic_output(args.output, args.force, kind="report", inputs=list(args.logs) + logs,
                           written_by="vslam-replay eval") as tmp:
            tmp.mkdir()
            summary, warnings = write_report(metrics, tmp, compare=args.compare, map_images=not args.no_maps,
                                             names=relative_names(logs), include_incomplete=args.include_incomplete)
    except OSError as err:  # a full disk
        raise VslamError(f"cannot write {args.output}: {err.strerror or err}") from err
    for w in warnings:
        print(f"vslam-replay eval: warning: {w}", file=sys.stderr)
    _print_summary(summary)
    print(f"report: {args.output}/report.md (with sessions.parquet, summary.json, table.md, figures, maps)")
    if args.json:
        import json
        from replay.metrics.report import revisions
        revs = revisions([{"revision": m.revision, "source_revision": m.source_revision} for m in metrics])
        print(json.dumps({"report": str(args.output), "sessions": len(metrics), "duplicates": len(dropped),
                          "warnings": warnings, "summary": summary, "revisions": revs}, sort_keys=True))
    return 0
