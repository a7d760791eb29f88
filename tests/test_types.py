"""The code passes the type check in pyproject.toml ([tool.mypy]): mypy, from the test extra."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

from checkers import checker

ROOT = Path(__file__).resolve().parents[1]


def _cache_dir(request: pytest.FixtureRequest, tmp_path: Path) -> Path:
    """mypy's incremental cache beside pytest's own (.pytest_cache, ignored by git), so that a
    second run takes seconds, not half a minute; in the test's tmp folder where pytest keeps
    no cache (-p no:cacheprovider).  Never .mypy_cache in the tree."""
    cache = getattr(request.config, "cache", None)
    return cache.mkdir("mypy") if cache is not None else tmp_path / "mypy_cache"


def test_mypy_finds_nothing_in_the_code(request: pytest.FixtureRequest, tmp_path: Path):
    # against this interpreter's packages and stubs, whichever mypy runs (one found on PATH too)
    r = subprocess.run([checker("mypy"), "--python-executable", sys.executable,
                        "--cache-dir", str(_cache_dir(request, tmp_path)), "replay", "recorder"],
                       cwd=ROOT, capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stdout + r.stderr
