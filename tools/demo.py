"""The main job: record a session on the default scene, evaluate it from its log, plot it.

Usage: python tools/demo.py [-o out/demo] [--duration 180] [--variant orient]

Writes into the output folder: session.mcap (the log), maps.png (the SLAM map,
aligned by the known start pose, beside the ground truth), coverage.png (relative
coverage over time), summary.txt, and report/ (``vslam-replay eval`` of the log:
report.md, Table 1, coverage figures, sessions.parquet); prints where they are.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from recorder.cli import main as record_main
from recorder.sim.suites import DEFAULT_SCENE


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("-o", "--output", default="out/demo")
    ap.add_argument("--scene", default=DEFAULT_SCENE)
    ap.add_argument("--variant", default="orient")
    ap.add_argument("--duration", type=float, default=180.0)
    args = ap.parse_args()
    out = Path(args.output)
    out.mkdir(parents=True, exist_ok=True)
    log = out / "session.mcap"
    rc = record_main(["session", "--scene", args.scene, "--variant", args.variant, "--duration",
                      str(args.duration), "-o", str(log), "--force"])
    if rc not in (0, 130):
        return rc
    from replay.metrics.plots import plot_coverage, plot_maps
    from replay.metrics.session import evaluate_log

    m = evaluate_log(log)
    title = f"{m.scene} ({m.area_m2:g} m²), variant {m.variant}, {m.duration_s:.0f} s"
    plot_maps(m.final_map, m.ground_truth, m.T_world_map, out / "maps.png", trajectory=m.trajectory, title=title,
              slam_path=m.slam_trajectory)
    plot_coverage({m.variant: (m.times_s, m.coverage_rel)}, out / "coverage.png", title=title)
    lines = [title,
             f"relative coverage at the end: {100 * (m.coverage_rel[-1] if m.coverage_rel else 0):.1f} %",
             f"finished (95 %): {'yes, at %.0f s' % m.finish_time_s if m.finished else 'no'}",
             f"tracking losses: {m.losses}", f"path length: {m.path_length_m:.1f} m",
             "coverage at checkpoints (s: m², %): " + ", ".join(
                 f"{cp}: {ar[0]:.1f}, {100 * ar[1]:.0f}" for cp, ar in m.checkpoints().items()
                 if ar is not None and cp <= m.duration_s + 1)]
    (out / "summary.txt").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))
    from replay.cli import main as replay_main
    rc = replay_main(["eval", str(log), "-o", str(out / "report"), "--force"])
    if rc != 0:
        return rc
    for name in ("session.mcap", "maps.png", "coverage.png", "summary.txt", "report/report.md"):
        print(f"wrote {out / name}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
