"""Simulator speed: render frames/s at 160×120 and 320×240, and the wall time of one action step.

Usage: python tools/bench_sim.py [--scene bench31/29] [--frames 200] [--json]
Both resolutions are measured interleaved in one run (machines here drift 2× between runs).
"""

from __future__ import annotations

import argparse

from benchkit import add_json_flag, print_json, timed
from recorder.agent.actions import Action
from recorder.sim.suites import load_scene
from recorder.sim.world import World
from replay.camera import PinholeCamera


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scene", default="bench31/29")
    ap.add_argument("--frames", type=int, default=200)
    add_json_flag(ap)
    args = ap.parse_args()
    spec = load_scene(args.scene)
    worlds = {w: World(spec, PinholeCamera.from_hfov(w, w * 3 // 4, 90.0)) for w in (160, 320)}
    render_s = {160: 0.0, 320: 0.0}
    step_s, steps = 0.0, 0
    pattern = [Action.FORWARD] * 6 + [Action.LEFT] * 3
    for i in range(args.frames):
        a = pattern[i % len(pattern)]
        for w, world in worlds.items():
            t_step = timed(world.step, a)[1]
            render_s[w] += timed(world.render)[1]
            if w == 160:
                step_s += t_step
                steps += 1
    for world in worlds.values():
        world.close()
    out = {"render_fps_160": args.frames / render_s[160], "render_fps_320": args.frames / render_s[320],
           "step_ms": 1000.0 * step_s / steps}
    print(f"scene {args.scene}, {args.frames} frames each, interleaved")
    print(f"{'render 160x120':<18} {out['render_fps_160']:8.1f} frames/s")
    print(f"{'render 320x240':<18} {out['render_fps_320']:8.1f} frames/s "
          f"({out['render_fps_160'] / out['render_fps_320']:.2f}x slower)")
    print(f"{'action step':<18} {out['step_ms']:8.3f} ms")
    if args.json:
        print_json(out, ndigits=3)


if __name__ == "__main__":
    main()
