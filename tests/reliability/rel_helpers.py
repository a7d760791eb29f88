"""Helpers of the reliability suite: run a command the way a user does and check the error
contract (one error line, exit 2, no traceback) and that nothing is left under an output name."""

from __future__ import annotations

import os
import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path

BIN = Path(sys.executable).parent
REPLAY = str(BIN / "vslam-replay")
RECORD = str(BIN / "vslam-record")
TIMEOUT_S = 120   # a command that runs longer on the 8 s recorded log (conftest.py) hangs


@dataclass
class Outcome:
    rc: int
    out: str
    err: str

    @property
    def err_lines(self) -> list[str]:
        # progress bars (tqdm redraws) are not messages
        return [ln for ln in self.err.replace("\r", "\n").splitlines() if ln.strip() and "%|" not in ln]

    @property
    def errors(self) -> list[str]:
        return [ln for ln in self.err_lines if ": error: " in ln]

    @property
    def warnings(self) -> list[str]:
        return [ln for ln in self.err_lines if ": warning: " in ln]


def run_cli(exe: str, args: list[str], timeout: float = TIMEOUT_S, env: dict | None = None) -> Outcome:
    """Run a console script as a user would; a hang fails the test by its timeout."""
    e = dict(os.environ, OMP_NUM_THREADS="1", **(env or {}))
    r = subprocess.run([exe, *args], capture_output=True, text=True, timeout=timeout, env=e)
    return Outcome(r.returncode, r.stdout, r.stderr)


def run_inproc(main, args: list[str], capsys) -> Outcome:
    """Run a CLI entry point in this process (fast); any exception but SystemExit escapes."""
    try:
        rc = main(args)
    except SystemExit as err:  # argparse usage errors
        rc = err.code if isinstance(err.code, int) else 2
    cap = capsys.readouterr()
    return Outcome(rc, cap.out, cap.err)


def assert_user_error(o: Outcome, *needles: str) -> None:
    """Exit 2, exactly one error line naming every needle, nothing else on stderr, no traceback."""
    assert o.rc == 2, (o.rc, o.err)
    assert "Traceback" not in o.err, o.err
    assert len(o.errors) == 1, o.err
    assert all(ln in o.errors or ": warning: " in ln for ln in o.err_lines), o.err
    for n in needles:
        assert n.lower() in o.errors[0].lower(), (n, o.errors[0])


def leftovers(folder: Path, name: str) -> list[Path]:
    """What a command left under the requested name or its temporary (``.NAME.*.partial``)."""
    return [p for p in folder.iterdir() if p.name == name or p.name.startswith(f".{name}.")]
