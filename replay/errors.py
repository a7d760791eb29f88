"""The project's error base class and the command-line contract (errors, parser, wording)."""

from __future__ import annotations

import argparse
import sys
import traceback
from typing import Callable, NoReturn


class VslamError(Exception):
    """Base of every error a user can cause; the CLI prints it as one line."""


def run_main(fn: Callable[[list[str]], int], argv: list[str] | None, prog: str) -> int:
    """Run a CLI body: user errors (and OSError: a full disk, a permission) → one line on
    stderr and exit 2, no traceback.

    ``--debug`` anywhere on the command line shows the traceback instead.
    """
    args = list(sys.argv[1:] if argv is None else argv)
    debug = "--debug" in args
    if debug:
        args.remove("--debug")
    from replay.config import ConfigError
    try:
        return fn(args)
    except (VslamError, ConfigError) as err:
        if debug:
            traceback.print_exc()
        print(f"{prog}: error: {err}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"{prog}: interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:
        return 1
    except OSError as err:  # the machine, not the code: a full disk, a permission, an I/O error
        if debug:
            traceback.print_exc()
        where = f"{err.filename}: " if err.filename else ""
        print(f"{prog}: error: {where}{err.strerror or err}", file=sys.stderr)
        return 2


def plural(n: int, word: str) -> str:
    """``1 session``, ``2 sessions``."""
    return f"{n} {word}" + ("" if n == 1 else "s")


def mean_count(x: float) -> str:
    """A count averaged over repeats: ``3``, or ``2.33`` where the repeats differ."""
    return f"{x:.0f}" if float(x).is_integer() else f"{x:.2f}"


class HelpFormatter(argparse.ArgumentDefaultsHelpFormatter):
    """Every option's help ends with its default; a help that states its own default (an
    option whose default, None, means "all" or "none"), or a required option's, is left as
    written."""

    def _get_help_string(self, action: argparse.Action) -> str | None:
        if action.help and ("(default" in action.help or action.required):
            return action.help
        return super()._get_help_string(action)


class Parser(argparse.ArgumentParser):
    """Both tools' argument parser: a usage error is one line and exit 2, like every other
    user error (argparse's own prints the usage, then the error), and help shows defaults."""

    def __init__(self, *args, **kwargs) -> None:
        kwargs.setdefault("formatter_class", HelpFormatter)
        super().__init__(*args, **kwargs)

    def error(self, message: str) -> NoReturn:
        raise VslamError(message)
