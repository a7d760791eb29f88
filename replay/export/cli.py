"""``vslam-replay export``: a log as a ROS 1 bag, a ROS 2 bag or a TUM RGB-D folder."""

from __future__ import annotations

import argparse


def register(sub: argparse._SubParsersAction) -> None:
    """Add the export subcommand."""
    p = sub.add_parser("export", help="convert a log to a ROS 1 bag, a ROS 2 bag directory or a TUM RGB-D folder")
    p.add_argument("log", metavar="LOG", help="an MCAP session log")
    p.add_argument("--to", required=True, choices=("ros1", "ros2", "tum"),
                   help="output format: ros1, ros2 or tum (TUM RGB-D dataset layout)")
    p.add_argument("-o", "--output", required=True, metavar="OUT",
                   help="a .bag file (ros1), a bag directory (ros2) or a dataset folder (tum)")
    p.add_argument("--storage", choices=("sqlite3", "mcap"), default="sqlite3",
                   help="ROS 2 storage plugin (default sqlite3)")
    p.add_argument("--compress", action="store_true", help="lz4 chunks (ros1), zstd file (ros2)")
    p.add_argument("--force", action="store_true",
                   help="replace OUT if it is a bag or TUM folder this project exported")
    p.add_argument("--json", action="store_true",
                   help="also print what was written (messages per topic; tum: frames and poses) as one JSON object")
    p.set_defaults(func=cmd_export)


def cmd_export(args: argparse.Namespace) -> int:
    import json

    if args.to == "tum":
        from replay.errors import VslamError
        from replay.export.tum import export_tum, summary_line

        if args.compress:
            raise VslamError("--compress is for ros1 and ros2 bags; a TUM folder's PNGs are lossless")
        s = export_tum(args.log, args.output, force=args.force)
        print(summary_line(s))
        if args.json:
            print(json.dumps(s, sort_keys=True))
        return 0

    from replay.export.rosbag import export_log

    counts = export_log(args.log, args.output, to=args.to, storage=args.storage,
                        force=args.force, compress=args.compress)
    print(f"{args.output}: {sum(counts.values())} messages on {len(counts)} topics ({args.to})")
    if args.json:
        print(json.dumps({"output": str(args.output), "format": args.to, "messages": sum(counts.values()),
                          "topics": counts}, sort_keys=True))
    return 0
