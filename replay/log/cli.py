"""``vslam-replay info`` and ``vslam-replay recover``."""

from __future__ import annotations

import argparse
import json
import os
import sys
from pathlib import Path
from typing import Any


def register(sub: argparse._SubParsersAction) -> None:
    """Add the info and recover subcommands."""
    p = sub.add_parser("info", help="what a log holds: topics, counts, rates, metadata, completeness")
    p.add_argument("log", metavar="LOG", help="an MCAP session log, or a folder of them (one line each)")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.add_argument("--config", action="store_true", help="print the log's recorded configuration (TOML)")
    p.add_argument("--attachment", metavar="NAME", help="write the attachment NAME (see the list) to -o FILE")
    p.add_argument("-o", "--output", metavar="FILE", help="where --attachment goes (a new file)")
    p.add_argument("--no-verify", action="store_true",
                   help="trust a complete file's summary instead of checking every chunk")
    p.set_defaults(func=cmd_info)

    p = sub.add_parser("recover", help="write a complete, indexed log from an unfinished one")
    p.add_argument("log", metavar="LOG", help="an MCAP session log")
    p.add_argument("-o", "--output", required=True, metavar="OUT", help="the recovered log")
    p.add_argument("--force", action="store_true", help="overwrite OUT if it exists")
    p.add_argument("--skip-corrupt", action="store_true",
                   help="leave out chunks that fail their CRC instead of stopping")
    p.add_argument("--json", action="store_true", help="also print what was recovered as one JSON object")
    p.set_defaults(func=cmd_recover)


def log_info(path: str, verify: bool = True) -> dict[str, Any]:
    """The facts ``info`` shows, as a JSON-ready dict.

    Keys: path, complete, duration_s, start_s, end_s, messages, topics
    {topic: {type, count, rate_hz}}, metadata {name: {key: value}}, attachments
    {name: {media_type, bytes}}, library; with verify, chunks and truncated_bytes.

    Raises:
        LogError: unreadable, not MCAP, wrong profile, corrupt chunk.
    """
    from replay.log.reader import LogReader

    with LogReader(path) as r:
        report = r.scan() if (verify or not r.complete) else None
        topics = report.topics if report is not None else r.topics
        if report is not None and report.start_ns is not None:
            start, end = report.start_ns, report.end_ns or 0
        else:
            start, end = r.start_ns, r.end_ns
        dur = (end - start) / 1e9
        info: dict[str, Any] = {
            "path": str(r.path), "complete": r.complete, "duration_s": dur,
            "start_s": start / 1e9, "end_s": end / 1e9,
            "messages": sum(t.count for t in topics.values()),
            "topics": {name: {"type": t.msgtype, "count": t.count,
                              "rate_hz": (t.count - 1) / dur if dur > 0 and t.count > 1 else 0.0}
                       for name, t in sorted(topics.items())},
            "metadata": r.metadata(),
            "attachments": {a.name: {"media_type": a.media_type, "bytes": len(a.data)}
                            for a in r.attachments().values()},
            "library": r.header.library,
        }
        if report is not None:
            info["chunks"] = report.chunks
            info["truncated_bytes"] = report.bytes_lost
    return info


def _short(v: str, width: int = 60) -> str:
    v = _printable(v.replace("\n", " "))
    return v if len(v) <= width else v[: width - 1] + "…"


def _printable(v: str, width: int = 200) -> str:
    """A name from the file as text that cannot move the cursor (control characters escaped)."""
    v = "".join(c if c.isprintable() else repr(c)[1:-1] for c in v)
    return v if len(v) <= width else v[: width - 1] + "…"


def _info_folder(folder: str, args: argparse.Namespace) -> int:
    from replay.log.files import find_logs, relative_names
    from replay.log.schema import SessionRecord
    logs = find_logs([folder])
    rows: list[dict[str, Any]] = []
    for p, name in zip(logs, relative_names(logs)):
        try:
            i = log_info(str(p), verify=not args.no_verify)
        except Exception as err:  # noqa: BLE001  one bad log is a line, not the end
            rows.append({"path": name, "error": str(err)})
            continue
        sess = SessionRecord.read(i["metadata"])
        rows.append({"path": name, "complete": i["complete"], "duration_s": round(i["duration_s"], 3),
                     "messages": i["messages"], "scene": sess.scene if sess else None,
                     "variant": sess.variant if sess else None, "seed": str(sess.seed) if sess else None,
                     "derived": "replay" in i["metadata"]})
    if args.json:
        print(json.dumps(rows, sort_keys=True))
        return 0
    for r in rows:
        if "error" in r:
            print(f"{_printable(r['path'])}  ERROR: {_printable(r['error'])}")
            continue
        state = "complete" if r["complete"] else "INCOMPLETE"
        what = " ".join(str(x) for x in (r["scene"], r["variant"], f"seed {r['seed']}" if r["seed"] else None)
                        if x) or "?"
        print(f"{_printable(r['path'])}  {state}  {r['duration_s']:.1f} s  {r['messages']} messages  "
              f"{_printable(what)}{'  (derived)' if r['derived'] else ''}")
    return 0


def _attachment(args: argparse.Namespace) -> int:
    from replay.errors import VslamError
    from replay.log.reader import LogReader
    if not args.output:
        raise VslamError("--attachment NAME needs -o FILE")
    out = Path(args.output)
    if out.exists() or out.is_symlink():
        raise VslamError(f"{out} exists: give a new file")
    if os.path.realpath(out) == os.path.realpath(args.log):
        raise VslamError(f"{out} is the input {args.log}: give another output")
    with LogReader(args.log, warn=False) as r:
        att = r.attachments()
        if args.attachment not in att:
            raise VslamError(f"{args.log} has no attachment {args.attachment!r}: it has "
                             f"{', '.join(sorted(att)) or 'none'}")
        data = att[args.attachment].data
    tmp = out.with_name(f".{out.name}.partial")
    tmp.write_bytes(data)
    os.replace(tmp, out)
    print(f"{out}: {len(data)} bytes ({args.attachment})")
    return 0


def cmd_info(args: argparse.Namespace) -> int:
    from replay.errors import VslamError
    if Path(args.log).is_dir():
        if args.config or args.attachment:
            raise VslamError("--config and --attachment read one log, not a folder")
        return _info_folder(args.log, args)
    if args.attachment:
        return _attachment(args)
    if args.output:
        raise VslamError("-o goes with --attachment NAME")
    if args.config:
        from replay.log.reader import LogReader
        with LogReader(args.log, warn=False) as r:
            meta = r.metadata()
        if "config" not in meta:
            raise VslamError(f"{args.log} holds no recorded configuration")
        sys.stdout.write(meta["config"]["toml"])
        return 0
    info = log_info(args.log, verify=not args.no_verify)
    if args.json:
        print(json.dumps(info, sort_keys=True))
        return 0
    state = "complete" if info["complete"] else "INCOMPLETE (no summary; run `vslam-replay recover`)"
    print(f"log:       {info['path']}  [{state}]")
    print(f"duration:  {info['duration_s']:.3f} s ({info['start_s']:.3f}–{info['end_s']:.3f} s), "
          f"{info['messages']} messages")
    if info.get("truncated_bytes"):
        print(f"torn tail: {info['truncated_bytes']} bytes")
    width = max([len(t) for t in info["topics"]] + [5])
    print("topics:")
    for name, t in info["topics"].items():
        print(f"  {_printable(name):<{width}}  {t['count']:>7}  {t['rate_hz']:>7.2f} Hz  {t['type']}")
    if info["metadata"]:
        print("metadata:")
        for name, data in info["metadata"].items():
            if name == "rosbag2":
                continue
            for k, v in data.items():
                print(f"  {_printable(name)}.{_printable(k)} = {_short(v)}")
    if info["attachments"]:
        print("attachments:")
        for name, a in info["attachments"].items():
            print(f"  {_printable(name)}  {_printable(a['media_type'])}  {a['bytes']} bytes")
    return 0


def cmd_recover(args: argparse.Namespace) -> int:
    from replay.log.recover import recover

    report = recover(args.log, args.output, force=args.force, skip_corrupt=args.skip_corrupt)
    print(f"{args.output}: {report.describe()}")
    if args.json:
        import dataclasses
        print(json.dumps(dict(dataclasses.asdict(report), output=str(args.output)), sort_keys=True))
    return 0
