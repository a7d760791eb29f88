"""The main job: record a demo session on the default scene, evaluate it, and plot it.

Usage: python tools/demo.py -o out/demo
"""

from __future__ import annotations

import argparse
import sys

from recorder.cli import main as record_main


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("-o", "--output", default="out/demo")
    args = ap.parse_args()
    from recorder.sim.suites import DEFAULT_SCENE
    return record_main(["scenes", "show", DEFAULT_SCENE, "-o", args.output])


if __name__ == "__main__":
    sys.exit(main())
