"""The code keeps the lint rules in pyproject.toml ([tool.ruff.lint]): ruff, from the test extra."""

from __future__ import annotations

import shutil
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


def _ruff() -> str:
    exe = Path(sys.executable).with_name("ruff")
    found = str(exe) if exe.exists() else shutil.which("ruff")
    if found is None:  # the test extra installs it: a missing checker is a broken set-up, not a pass
        pytest.fail("ruff (the test extra) is not installed: run `make setup`")
    return found


def test_ruff_finds_nothing_in_the_code_tools_and_tests():
    r = subprocess.run([_ruff(), "check", "--no-cache", "replay", "recorder", "tools", "tests"], cwd=ROOT,
                       capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stdout + r.stderr
