"""``vslam-replay``: the replay tools, one subcommand per module.

A subcommand lives in its own module with ``register(subparsers)`` that adds a
parser and sets ``func`` (``args -> int``) with ``set_defaults``. To add one,
append the module to :data:`COMMAND_MODULES`. Keep a command module's
top-level imports light: every invocation imports all of them, so heavy
libraries (torch, open3d) belong inside the command's function.
"""

from __future__ import annotations

import argparse
import importlib
import sys
import warnings

from replay import __version__
from replay.errors import Parser, run_main

PROG = "vslam-replay"

COMMAND_MODULES: tuple[str, ...] = (
    "replay.log.cli",       # info, recover
    "replay.export.cli",    # export
    "replay.importing.cli", # import
    "replay.metrics.cli",   # eval
    "replay.slam.cli",      # slam
    "replay.depth.cli",     # dataset, train-depth, eval-depth
)


def build_parser() -> argparse.ArgumentParser:
    """The argument parser with every registered subcommand."""
    parser = Parser(prog=PROG, description="Replay, inspect and convert session logs.")
    parser.add_argument("--version", action="version", version=f"%(prog)s {__version__}")
    parser.add_argument("--debug", action="store_true", help="show tracebacks of errors")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", required=True, parser_class=Parser)
    for name in COMMAND_MODULES:
        importlib.import_module(name).register(sub)
    return parser


def _one_line_warnings() -> None:
    """Warnings (an unfinished log, ...) as one line on stderr, no source line."""
    def show(message, category, filename, lineno, file=None, line=None):
        print(f"{PROG}: warning: {message}", file=sys.stderr)
    warnings.showwarning = show


def _body(argv: list[str]) -> int:
    args = build_parser().parse_args(argv)
    return int(args.func(args) or 0)


def main(argv: list[str] | None = None) -> int:
    """Entry point of ``vslam-replay``; returns the exit status."""
    # every call shows its own warnings: a fresh filter forgets what an earlier call in
    # this process showed (the same unfinished log, opened again)
    with warnings.catch_warnings():
        warnings.simplefilter("default")
        _one_line_warnings()
        return run_main(_body, argv, PROG)


if __name__ == "__main__":
    sys.exit(main())
