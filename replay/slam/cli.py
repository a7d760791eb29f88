"""``vslam-replay slam``: re-run SLAM on recorded logs with other parameters, or check fidelity."""

from __future__ import annotations

import argparse
from pathlib import Path

from replay.errors import VslamError
from replay.log.topics import TF_STATIC_TOPIC


def register(sub: argparse._SubParsersAction) -> None:
    """Add the slam subcommand."""
    p = sub.add_parser("slam", help="re-run SLAM on logs (other parameters, network depth, fidelity check)")
    p.add_argument("logs", nargs="+", metavar="LOG", help="recorded session logs")
    p.add_argument("-o", "--output", metavar="DERIVED",
                   help="derived log (one LOG) or folder (several); not needed with --check")
    p.add_argument("--set", action="append", default=[], metavar="PARAM=VALUE",
                   help="SLAM parameter override, RTAB-Map names (Grid/CellSize=0.1), or camera.mount_height=H "
                        "(a log that does not say how high its camera is: else estimated from depth)")
    p.add_argument("--depth", default="recorded", metavar="recorded|sensor|net:CKPT",
                   help="depth SLAM consumes: as recorded (a monocular log's predicted depth, else the "
                        "sensor's), the sensor depth, or a depth network's prediction")
    p.add_argument("--check", action="store_true",
                   help="replay with the recorded parameters and verify /slam/* is bit-identical")
    p.add_argument("--localisation", default="recorded", choices=("recorded", "slam", "oracle"),
                   help="the pose the grid is built on: as recorded, SLAM's estimate from the images, or "
                        "the logged true pose (oracle ablation, needs /ground_truth/pose)")
    p.add_argument("--force", action="store_true", help="overwrite existing outputs")
    p.add_argument("-j", "--jobs", type=int, default=1, help="replay this many logs in parallel")
    p.add_argument("-q", "--quiet", action="store_true", help="no progress bar")
    p.add_argument("--json", action="store_true", help="also print one JSON list, a result per log (last line)")
    p.set_defaults(func=cmd_slam)


def _depth(spec: str):
    if spec in ("recorded", "sensor"):
        return None, "sensor"
    if spec.startswith("net:"):
        from replay.depth import load_depth_source
        return load_depth_source(spec[4:]), spec
    raise VslamError(f"--depth must be 'recorded', 'sensor' or 'net:CKPT', got {spec!r}")


def _job(item: tuple):
    from replay.log.output import atomic_output
    from replay.slam.replay import replay_slam

    src, out, overrides, depth_spec, check, force, progress, loc, inputs = item
    depth_source, label = _depth(depth_spec)
    localisation = None if loc == "recorded" else loc
    if out is None:
        return replay_slam(src, None, overrides=overrides, depth_source=depth_source, depth_label=label,
                           check=check, progress=progress, sensor_depth=depth_spec == "sensor",
                           localisation=localisation)
    try:
        with atomic_output(out, force, kind="derived-log", inputs=inputs) as tmp:
            res = replay_slam(src, tmp, overrides=overrides, depth_source=depth_source, depth_label=label,
                              check=check, progress=progress, sensor_depth=depth_spec == "sensor",
                           localisation=localisation)
            if check and res.divergence is not None:
                raise VslamError(f"fidelity check failed for {src}: first divergence: {res.divergence}")
    except OSError as err:  # a full disk
        raise VslamError(f"cannot write {out}: {err.strerror or err}") from err
    res.output = out
    return res


def cmd_slam(args: argparse.Namespace) -> int:
    if args.check and args.set:
        raise VslamError("--check replays with the recorded parameters: drop --set")
    if args.jobs < 1:
        raise VslamError(f"-j must be at least 1, got {args.jobs}")
    for src in args.logs:
        if not Path(src).is_file():
            raise VslamError(f"{src}: no such log file")
    from replay.log.files import relative_names
    from replay.log.output import check_output, input_overlap

    inputs = list(args.logs) + ([args.depth[4:]] if args.depth.startswith("net:") else [])
    outs: list[str | None]
    if args.output is None:
        if not args.check:
            raise VslamError("give -o DERIVED (or --check to verify without writing)")
        outs = [None] * len(args.logs)
    elif len(args.logs) == 1 and not Path(args.output).is_dir():
        outs = [args.output]
    else:
        folder = Path(args.output)
        if folder.exists() and not folder.is_dir():
            raise VslamError(f"{folder} is a file: with several logs, -o names a folder")
        why = input_overlap(folder, inputs)
        if why:
            raise VslamError(why)
        # named after each log's path below the folder that holds them all, so that two
        # s.mcap in different folders do not collide
        outs = [str(folder / Path(rel).with_suffix(".slam.mcap")) for rel in relative_names(args.logs)]
        if len(set(outs)) < len(outs):
            raise VslamError("a log is named twice: give each log once")
    for o in outs:  # every output checked before any log is read
        if o is not None:
            Path(o).parent.mkdir(parents=True, exist_ok=True)
            check_output(o, args.force, kind="derived-log", inputs=inputs)
    items = [(s, o, list(args.set), args.depth, args.check, args.force, len(args.logs) == 1 and not args.quiet,
              args.localisation, inputs) for s, o in zip(args.logs, outs)]
    if args.jobs == 1 or len(items) == 1:
        results = [_job(it) for it in items]
    else:
        from concurrent.futures import ProcessPoolExecutor
        with ProcessPoolExecutor(max_workers=args.jobs) as pool:
            results = list(pool.map(_job, items))
    failed = []
    for r in results:
        line = (f"{r.source}: {r.frames} frames, {r.keyframes} keyframes, {r.loop_closures} loop closures, "
                f"{r.losses} tracking losses")
        if r.mount_height_from not in (TF_STATIC_TOPIC, "the recorded configuration"):
            line += f"; camera height {r.mount_height:g} m from {r.mount_height_from}"
        if args.check:
            if r.divergence is None:
                line += f"; fidelity check passed ({r.compared} /slam/* messages bit-identical)"
            else:
                failed.append(r)
                line += f"; fidelity check FAILED: first divergence: {r.divergence}"
        if r.output:
            line += f" → {r.output}"
        print(line)
    if args.json:
        import json
        print(json.dumps([{"source": r.source, "output": r.output, "frames": r.frames, "keyframes": r.keyframes,
                           "loop_closures": r.loop_closures, "losses": r.losses,
                           "mount_height": r.mount_height, "mount_height_from": r.mount_height_from,
                           "check": None if not args.check else (r.divergence is None),
                           "divergence": None if r.divergence is None else str(r.divergence)}
                          for r in results], sort_keys=True))
    if failed:
        r = failed[0]
        raise VslamError(f"fidelity check failed for {len(failed)} of {len(results)} logs; {r.source}: "
                         f"first divergence: {r.divergence}")
    return 0
