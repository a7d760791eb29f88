"""``vslam-replay eval``: exploration metrics of logs, the paper's table and figures."""

from __future__ import annotations

import argparse

from replay.errors import VslamError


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
    p.set_defaults(func=cmd_eval)


def _evaluate(path: str):
    from replay.metrics.session import evaluate_log
    return evaluate_log(path)


def cmd_eval(args: argparse.Namespace) -> int:
    from tqdm import tqdm

    from replay.log.output import atomic_output
    from replay.metrics.report import write_report

    from replay.log.files import find_logs

    logs = find_logs(args.logs)
    if args.jobs < 1:
        raise VslamError(f"-j must be at least 1, got {args.jobs}")
    if args.jobs == 1:
        metrics = [_evaluate(str(p)) for p in tqdm(logs, desc="eval", unit="log", disable=None)]
    else:
        from concurrent.futures import ProcessPoolExecutor
        with ProcessPoolExecutor(max_workers=args.jobs) as pool:
            metrics = list(tqdm(pool.map(_evaluate, map(str, logs)), total=len(logs), desc="eval", unit="log",
                                disable=None))
    try:
        with atomic_output(args.output, args.force) as tmp:
            tmp.mkdir()
            summary = write_report(metrics, tmp, compare=args.compare, map_images=not args.no_maps)
    except OSError as err:  # a full disk
        raise VslamError(f"cannot write {args.output}: {err.strerror or err}") from err
    for key, e in summary.items():
        print(f"{key}: {e['n_sessions']} sessions, losses {e['losses']:.1f}, finished {e['finished']:.2f} "
              f"of {e['n_scenes']}, finish time {e['finish_time_s']:.0f} s")
    print(f"report: {args.output}/report.md (with sessions.parquet, summary.json, table.md, figures, maps)")
    return 0
