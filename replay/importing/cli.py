"""``vslam-replay import``: a ROS 1 / ROS 2 bag or a TUM RGB-D folder as a log of this project."""

from __future__ import annotations

import argparse
import re
from pathlib import Path

from replay.config import choices_of
from replay.errors import VslamError
from replay.recorded import RecorderConfig


def register(sub: argparse._SubParsersAction) -> None:
    """Add the import subcommand."""
    p = sub.add_parser("import", help="import a ROS 1/ROS 2 bag or a TUM RGB-D folder as a log")
    p.add_argument("source", metavar="SOURCE",
                   help="a ROS 1 .bag, a ROS 2 bag folder or .mcap/.db3 file, or a TUM RGB-D folder")
    p.add_argument("-o", "--output", required=True, metavar="LOG", help="the log to write (.mcap)")
    p.add_argument("--rgb", metavar="TOPIC", help="colour image topic (default: found when there is one)")
    p.add_argument("--depth", metavar="TOPIC", help="depth image topic, registered to the colour camera "
                                                    "(default: found when there is one)")
    p.add_argument("--camera-info", metavar="TOPIC",
                   help="camera info topic (default: the one beside the colour images)")
    p.add_argument("--gt", metavar="TOPIC|tf:CHILD",
                   help="true pose: a PoseStamped, TransformStamped or Odometry topic, or tf:CHILD for the "
                        "/tf transform to frame CHILD (default: a topic named like a ground truth, if one)")
    p.add_argument("--camera", metavar="fx,fy,cx,cy|PRESET",
                   help="intrinsics where the source has none: four numbers or a TUM preset (freiburg1, "
                        "freiburg2, freiburg3, ros-default) (default: the source's)")
    p.add_argument("--max-dt", type=float, default=0.02, metavar="S",
                   help="colour and depth closer than this (seconds) are paired, as TUM's associate.py")
    p.add_argument("--resize", metavar="WxH", help="scale every image (and the intrinsics); depth by nearest "
                                                   "neighbour (default: as recorded)")
    p.add_argument("--slam", action="store_true",
                   help="also run SLAM and log /slam/*, as a recorded session has (--check verifies it)")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                   help="with --slam: a SLAM parameter (Grid/CellSize=0.1) or camera.mount_height=H "
                        "(default: SLAM defaults; the height from the source's tf or estimated from depth)")
    p.add_argument("--compression", choices=choices_of(RecorderConfig, "compression"),
                   default=RecorderConfig().compression, help="chunk compression")
    p.add_argument("--force", action="store_true", help="replace LOG if it is a log this project wrote")
    p.add_argument("-q", "--quiet", action="store_true", help="no progress bar")
    p.add_argument("--json", action="store_true", help="also print the import's figures as one JSON object")
    p.set_defaults(func=cmd_import)


def _resize(spec: str | None) -> tuple[int, int] | None:
    if spec is None:
        return None
    m = re.fullmatch(r"(\d+)[xX](\d+)", spec)
    if not m or int(m.group(1)) < 8 or int(m.group(2)) < 8:
        raise VslamError(f"--resize {spec!r}: give WIDTHxHEIGHT, e.g. 320x240")
    return int(m.group(1)), int(m.group(2))


def open_source(path: str, args: argparse.Namespace):
    from replay.importing.bag import open_bag
    from replay.importing.tum import camera_of, open_tum

    p = Path(path)
    if p.is_dir() and ((p / "rgb.txt").exists() or (p / "depth.txt").exists()):
        for opt in ("rgb", "depth", "camera_info", "gt"):
            if getattr(args, opt):
                raise VslamError(f"--{opt.replace('_', '-')} names a bag topic; {p} is a TUM folder")
        return open_tum(p, camera=args.camera)
    cam = camera_of(args.camera) if args.camera else None
    return open_bag(p, rgb=args.rgb, depth=args.depth, camera_info=args.camera_info, gt=args.gt, camera=cam)


def cmd_import(args: argparse.Namespace) -> int:
    from replay.importing.core import import_source
    from replay.log.output import atomic_output, check_output

    if not args.max_dt > 0:
        raise VslamError(f"--max-dt must be positive, got {args.max_dt:g}")
    resize = _resize(args.resize)
    from replay.slam.replay import split_mount_height
    height, overrides = split_mount_height(args.set)
    if args.set and not args.slam:
        raise VslamError("--set applies to --slam: add --slam, or drop --set")
    if overrides:  # every SLAM parameter checked before the source is read
        from replay.slam.config import SlamConfig
        from replay.slam.replay import resolve_slam_config
        resolve_slam_config(SlamConfig(), overrides)
    if not Path(args.source).exists():
        raise VslamError(f"{args.source}: no such bag or folder")
    check_output(args.output, args.force, kind="log", inputs=[args.source])
    src = open_source(args.source, args)
    try:
        for line in src.picked:
            print(f"picked {line}")
        with atomic_output(args.output, args.force, kind="log", inputs=[args.source],
                           written_by="vslam-replay import") as tmp:
            res = import_source(src, tmp, max_dt_s=args.max_dt, resize=resize, slam=args.slam,
                                slam_overrides=overrides, mount_height=height, compression=args.compression,
                                progress=not args.quiet)
    finally:
        src.close()
    res.output = str(args.output)
    for note in res.notes:
        print(f"note: {note}")
    line = (f"{args.output}: {res.frames} frames ({res.width}x{res.height}, {res.duration_s:.1f} s) from "
            f"{res.format} {args.source}; unpaired: {res.unpaired_rgb} colour, {res.unpaired_depth} depth "
            f"(max-dt {args.max_dt * 1000:g} ms, largest pair gap {res.max_pair_dt_ms:.1f} ms)")
    if src.gt_desc:
        line += f"; true pose on {res.gt_poses} frames ({res.frames_without_gt} without)"
    else:
        line += "; no true pose"
    print(line)
    if res.slam is not None:
        print(f"SLAM: camera height {res.slam['mount_height_m']:g} m from {res.slam['mount_height_from']}")
    if args.json:
        import json
        print(json.dumps(res.to_json(), sort_keys=True))
    return 0
