"""``vslam-record``: scenes, sessions and sweeps.

User errors end with one line on stderr and exit code 2; ``--debug`` shows the traceback.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
from pathlib import Path

from recorder import __version__
from recorder.config import VARIANTS, RecorderConfig
from replay.config import choices_of
from replay.errors import Parser as _Parser
from replay.errors import VslamError, plural, run_main


def _cmd_scenes_list(args: argparse.Namespace) -> int:
    from recorder.sim.suites import load_suite
    refs = load_suite(args.suite)
    rows = [{"id": r.id, "seed": r.seed, "area_m2": r.area_m2, "size": r.size} for r in refs]
    if args.json:
        print(json.dumps(rows))
    else:
        print(f"{'id':<14} {'seed':>6} {'area_m2':>8}  size")
        for r in rows:
            print(f"{r['id']:<14} {r['seed']:>6} {r['area_m2']:>8.1f}  {r['size']}")
        n_small = sum(r["size"] == "small" for r in rows)
        print(f"{len(rows)} scenes: {n_small} small, {len(rows) - n_small} large (split at 60 m²)")
    return 0


def _cmd_scenes_show(args: argparse.Namespace) -> int:
    from recorder.config import make_config
    from recorder.sim.suites import load_scene

    from replay.log.output import atomic_output, check_output

    if args.frames < 0:
        raise VslamError(f"--frames must be 0 or more, got {args.frames}")
    final = Path(args.output)
    if not final.parent.exists():
        final.parent.mkdir(parents=True, exist_ok=True)
    check_output(final, args.force, kind="scene-views")
    cfg = make_config(None, args.set)
    spec = load_scene(args.scene)
    with atomic_output(final, args.force, kind="scene-views", written_by="vslam-record scenes show") as out:
        out.mkdir()
        written, grid = _scene_views(spec, cfg, out, args.frames)
    print(f"{spec.id}: {spec.area_m2:g} m², {len(spec.rooms)} rooms, {len(spec.doorways)} doorways, "
          f"{len(spec.furniture)} furniture, {len(spec.low_obstacles)} low obstacles; "
          f"ground-truth known area {grid.known_area_m2():.1f} m²")
    print(f"wrote {', '.join(written)} to {final}")
    return 0


def _scene_views(spec, cfg, out: Path, n_frames: int):
    """The scene's map, its spec and ``n_frames`` camera views (the start, then room centres)."""
    from recorder.sim.gtmap import ground_truth_map
    from recorder.sim.render import frame_figure, save_figure, scene_map_figure
    from recorder.sim.world import world_from_config

    grid = ground_truth_map(spec, robot_radius=cfg.robot.radius, max_height=cfg.robot.body_height,
                            camera_height=cfg.camera.mount_height)
    save_figure(scene_map_figure(spec, grid), out / "map.png")
    (out / "scene.json").write_text(spec.to_json())
    written = ["map.png", "scene.json"]
    with world_from_config(spec, cfg) as world:
        x, y, yaw = spec.start
        frames = [("start", x, y, yaw)][:n_frames]
        # one view from the middle of each room, looking at its longer extent
        for r in spec.rooms[: max(0, n_frames - 1)]:
            cx, cy = (r.x0 + r.x1) / 2, (r.y0 + r.y1) / 2
            frames.append((r.name, cx, cy, 0.0 if (r.x1 - r.x0) >= (r.y1 - r.y0) else math.pi / 2))
        for i, (name, fx, fy, fyaw) in enumerate(frames):
            if not world.set_pose(fx, fy, fyaw):
                continue
            rgb, depth = world.render()
            fname = f"frame_{i:02d}_{name}.png"
            title = (f"{spec.id}, view {name}: x {fx:.2f} m, y {fy:.2f} m, "
                     f"heading {math.degrees(fyaw) % 360:.0f}°")
            save_figure(frame_figure(rgb, depth, title=title), out / fname)
            written.append(fname)
    return written, grid


def _cmd_session(args: argparse.Namespace) -> int:
    import signal

    from recorder.config import make_config
    from recorder.session import Session

    overrides = list(args.set)
    if args.duration is not None:
        if not math.isfinite(args.duration) or args.duration <= 0:
            raise VslamError(f"--duration must be a positive number of seconds, got {args.duration:g}")
        overrides.append(f"recorder.duration={args.duration!r}")
    if args.mode is not None:  # an explicit --mode wins; else --set / --config / the default
        overrides.append(f"recorder.mode={args.mode}")
    from recorder.session import SessionError, partial_path
    from replay.log.output import check_output

    out = Path(args.output)
    inputs = [p for p in (args.config, args.depth_model) if p is not None]
    if out.is_dir() and not out.is_symlink():
        raise VslamError(f"output {out} is a folder, not a log file")
    if not out.parent.exists():
        out.parent.mkdir(parents=True, exist_ok=True)
    check_output(out, args.force, kind="log", inputs=inputs)  # before any input is read
    cfg = make_config(args.variant, overrides, toml_path=args.config)
    # recorded under a hidden name beside the output, moved into place when complete: a failed
    # or killed run leaves the old log whole and its own recording in the .partial file
    tmp = partial_path(out)
    if tmp.exists() and not args.force:
        raise VslamError(f"{tmp} holds an unfinished recording: recover it (vslam-replay recover {tmp} "
                         "-o LOG) or pass --force to replace it")
    if tmp.exists():
        check_output(tmp, True, kind="log", inputs=inputs)
    depth_source = None
    if cfg.recorder.mode == "mono":
        if args.depth_model is None:
            raise VslamError("--mode mono needs --depth-model CKPT")
        from replay.depth import load_depth_source  # the depth network's inference entry point
        depth_source = load_depth_source(args.depth_model)
    session = Session(args.scene, cfg, seed=args.seed, depth_source=depth_source)
    interrupted = {"flag": False}

    def on_sigint(signum, frame):  # finish the file cleanly on Ctrl-C
        interrupted["flag"] = True

    previous = signal.signal(signal.SIGINT, on_sigint)
    try:
        result = session.run(tmp, progress=not args.quiet, stop=lambda: interrupted["flag"])
    except SessionError as err:
        kept = f"; what was recorded is in {tmp} (vslam-replay recover reads it)" if tmp.is_file() else ""
        raise SessionError(f"{err}{kept}") from err
    finally:
        signal.signal(signal.SIGINT, previous)
    check_output(out, args.force, kind="log", inputs=inputs)  # again: it may have appeared meanwhile
    os.replace(tmp, out)
    result.path = out
    print(result.summary())
    print(f"log: {out}")
    if args.json:
        print(json.dumps({"log": str(out), "scene": result.scene, "variant": result.variant, "seed": result.seed,
                          "duration_s": result.duration_s, "coverage_rel": round(result.coverage_rel, 6),
                          "losses": result.losses, "done": result.done, "end_reason": result.end_reason,
                          "interrupted": result.interrupted}, sort_keys=True))
    return 130 if result.interrupted else 0


def _cmd_config_show(args: argparse.Namespace) -> int:
    """The resolved configuration tree a session would record, without recording."""
    from recorder.config import config_to_toml, make_config
    overrides = list(args.set)
    if args.mode is not None:
        overrides.append(f"recorder.mode={args.mode}")
    sys.stdout.write(config_to_toml(make_config(args.variant, overrides, toml_path=args.config)))
    return 0


def _cmd_sweep(args: argparse.Namespace) -> int:
    import signal

    from recorder.config import make_config
    from recorder.sim.suites import load_suite, resolve_scene
    from recorder.sweep import make_jobs, run_sweep

    if args.suite:
        refs = load_suite(args.suite)
        if args.scenes:
            wanted = {s.strip() for s in args.scenes.split(",")}
            refs = [r for r in refs if r.id in wanted or r.id.split("/")[1] in wanted]
            if not refs:
                raise VslamError(f"--scenes {args.scenes!r} selects no scene of suite {args.suite}")
        scenes = [r.id for r in refs]
    elif args.scenes:
        scenes = [resolve_scene(s.strip()).id for s in args.scenes.split(",")]
    else:
        raise VslamError("give --suite SUITE or --scenes ID,ID,...")
    if args.duration <= 0 or not math.isfinite(args.duration):
        raise VslamError(f"--duration must be a positive number of seconds, got {args.duration:g}")
    if args.jobs < 1:
        raise VslamError(f"-j must be at least 1, got {args.jobs}")
    variants = [v.strip() for v in args.variants.split(",") if v.strip()]
    if not variants:
        raise VslamError(f"--variants {args.variants!r} names no variant: valid variants: {', '.join(VARIANTS)}")
    if any(o.partition("=")[0].strip() == "recorder.variant" for o in args.set):
        raise VslamError("a sweep's variants are chosen by --variants, not --set recorder.variant")
    for v in variants:  # validate the overrides once, before any job starts
        make_config(v, list(args.set))
    jobs = make_jobs(scenes, variants, args.repeats, mode=args.mode, duration=args.duration,
                     seed0=args.seed, overrides=args.set, depth_model=args.depth_model)
    out = Path(args.output)
    if out.exists() and not out.is_dir():
        raise VslamError(f"output {out} exists and is not a folder")
    # Ctrl-C (SIGINT) stops the sweep even where it was started with SIGINT ignored, as a
    # script's background job or nohup starts it: Python then leaves it ignored, and a sweep
    # that cannot be stopped but by SIGKILL loses its running sessions
    previous = signal.signal(signal.SIGINT, signal.default_int_handler)
    try:
        res = run_sweep(jobs, out, workers=args.jobs, backend=args.backend, address=args.address,
                        retries=args.retries, progress=not args.quiet, suite=args.suite,
                        allow_mixed=args.allow_mixed)
    finally:
        if previous is not None:
            signal.signal(signal.SIGINT, previous)
    for r in res.results:
        if r.status == "failed":
            print(f"failed: {r.name} after {r.attempts} attempt(s): {r.error}", file=sys.stderr)
    line = (f"sweep {out}: {plural(len(jobs), 'job')}: {res.count('done')} done, {res.count('skipped')} skipped, "
            f"{res.count('failed')} failed")
    left = len(jobs) - res.count("done") - res.count("skipped") - res.count("failed")
    print(f"{line}, {left} not run (interrupted: the same command resumes the sweep)" if res.interrupted else line)
    if args.json:
        from dataclasses import asdict
        print(json.dumps({"sweep": str(out), "jobs": len(jobs), "interrupted": res.interrupted,
                          "results": [asdict(r) for r in res.results]}, sort_keys=True))
    if res.interrupted:
        return 130
    return 1 if res.count("failed") else 0


def build_parser() -> argparse.ArgumentParser:
    p = _Parser(prog="vslam-record", description="Record closed-loop exploration sessions in simulation.")
    p.add_argument("--version", action="version", version=f"%(prog)s {__version__}")
    p.add_argument("--debug", action="store_true", help="show tracebacks")
    sub = p.add_subparsers(dest="command", required=True, parser_class=_Parser)
    sc = sub.add_parser("scenes", help="list and show procedural scenes")
    scs = sc.add_subparsers(dest="scenes_command", required=True, parser_class=_Parser)
    ls = scs.add_parser("list", help="the scenes of a suite")
    ls.add_argument("suite", help="a suite of recorder/sim/suite_data/, e.g. bench31")
    ls.add_argument("--json", action="store_true", help="print a JSON list")
    ls.set_defaults(func=_cmd_scenes_list)
    sh = scs.add_parser("show", help="write the ground-truth map and camera frames of a scene as PNG")
    sh.add_argument("scene", help="SUITE/NN or apartment:SEED:AREA")
    sh.add_argument("-o", "--output", required=True, help="output folder (created; see --force)")
    sh.add_argument("--frames", type=int, default=5, help="camera views: the start, then room centres (default 5)")
    sh.add_argument("--force", action="store_true", help="replace OUT if an earlier scenes show wrote it")
    sh.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="configuration override")
    sh.set_defaults(func=_cmd_scenes_show)
    se = sub.add_parser("session", help="record one closed-loop exploration session into an MCAP log")
    se.add_argument("--scene", required=True, help="SUITE/NN or apartment:SEED:AREA")
    se.add_argument("--variant", default=None, choices=VARIANTS,
                    help="exploration variant, cumulative presets (default: recorder.variant of --set or "
                         "--config, else orient; --variant wins over --config)")
    se.add_argument("--mode", default=None, choices=choices_of(RecorderConfig, "mode"),
                    help="depth source for SLAM (default: recorder.mode, rgbd)")
    se.add_argument("--depth-model", default=None, help="depth network checkpoint (mono mode)")
    se.add_argument("--duration", type=float, default=None, help="session length, simulated seconds")
    se.add_argument("--seed", type=int, default=0, help="repeat seed (start jitter, depth noise)")
    se.add_argument("--config", default=None, help="TOML file of configuration overrides")
    se.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="configuration override")
    se.add_argument("-o", "--output", required=True, help="the log to write (.mcap)")
    se.add_argument("--force", action="store_true", help="overwrite an existing output")
    se.add_argument("-q", "--quiet", action="store_true", help="no progress bar")
    se.add_argument("--json", action="store_true", help="also print the result as one JSON object (last line)")
    se.set_defaults(func=_cmd_session)
    cf = sub.add_parser("config", help="the configuration tree")
    cfs = cf.add_subparsers(dest="config_command", required=True, parser_class=_Parser)
    cs = cfs.add_parser("show", help="print the resolved tree a session would record (a dry run), as TOML")
    cs.add_argument("--variant", default=None, choices=VARIANTS,
                    help="exploration variant (default: recorder.variant of --set or --config, else orient)")
    cs.add_argument("--mode", default=None, choices=choices_of(RecorderConfig, "mode"), help="depth source for SLAM")
    cs.add_argument("--config", default=None, help="TOML file of configuration overrides")
    cs.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                    help="configuration override (RTAB-Map names may come bare: Grid/CellSize=0.1)")
    cs.set_defaults(func=_cmd_config_show)
    sw = sub.add_parser("sweep", help="many sessions: scenes x variants x repeats, resumable, local or Ray")
    sw.add_argument("--suite", help="scene suite, e.g. bench31")
    sw.add_argument("--scenes", help="comma-separated scene ids, or member numbers of --suite (01,05)")
    rec = RecorderConfig()  # the defaults are the configuration's
    sw.add_argument("--variants", default=",".join(VARIANTS), help="comma-separated variants")
    sw.add_argument("--repeats", type=int, default=1, help="repeats per scene and variant (seeds differ)")
    sw.add_argument("--seed", type=int, default=0, help="seed of repeat 0; repeat r uses seed + r")
    sw.add_argument("--mode", default=rec.mode, choices=choices_of(RecorderConfig, "mode"),
                    help="depth source for SLAM: the sensor's, or a depth network's (mono, needs --depth-model)")
    sw.add_argument("--depth-model", default=None, help="depth network checkpoint (mono mode)")
    sw.add_argument("--duration", type=float, default=rec.duration, help="session length, simulated seconds")
    sw.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="configuration override")
    sw.add_argument("-j", "--jobs", type=int, default=1, help="sessions at once")
    sw.add_argument("--backend", default="local", choices=("local", "ray"),
                    help="local processes, or Ray tasks (the output folder shared by every node)")
    sw.add_argument("--address", default=None, help="Ray cluster address (ray backend)")
    sw.add_argument("--retries", type=int, default=2, help="retries of a crashed session")
    sw.add_argument("-o", "--output", required=True, help="sweep folder (logs and manifest.json)")
    sw.add_argument("--allow-mixed", action="store_true",
                    help="resume even where complete logs were recorded with another configuration")
    sw.add_argument("-q", "--quiet", action="store_true", help="no progress bar")
    sw.add_argument("--json", action="store_true", help="also print every job's result as one JSON object (last line)")
    sw.set_defaults(func=_cmd_sweep)
    return p


def _main(argv: list[str]) -> int:
    args = build_parser().parse_args(argv)
    return int(args.func(args) or 0)


def main(argv: list[str] | None = None) -> int:
    """Entry point of ``vslam-record``."""
    return run_main(_main, argv, "vslam-record")


if __name__ == "__main__":
    sys.exit(main())
