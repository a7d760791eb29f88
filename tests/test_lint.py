"""The code keeps the lint rules in pyproject.toml ([tool.ruff.lint]): ruff, from the test extra."""

from __future__ import annotations

import subprocess
from pathlib import Path

from checkers import checker

ROOT = Path(__file__).resolve().parents[1]


def test_ruff_finds_nothing_in_the_code_tools_and_tests():
    r = subprocess.run([checker("ruff"), "check", "--no-cache", "replay", "recorder", "tools", "tests"], cwd=ROOT,
                       capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stdout + r.stderr
