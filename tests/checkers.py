"""The code checkers of the test extra (ruff, mypy), as the tests run them."""

from __future__ import annotations

import shutil
import sys
from pathlib import Path

import pytest


def checker(name: str) -> str:
    """The checker installed beside this interpreter (else one on PATH); a test fails without it."""
    exe = Path(sys.executable).with_name(name)
    found = str(exe) if exe.exists() else shutil.which(name)
    if found is None:  # the test extra installs it: a missing checker is a broken set-up, not a pass
        pytest.fail(f"{name} (the test extra) is not installed: run `make setup`")
    return found
