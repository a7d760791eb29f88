"""Fixtures of the reliability suite: one real recorded log, from which damaged copies derive."""

from __future__ import annotations

from pathlib import Path

import pytest


@pytest.fixture(scope="session")
def reference_log(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A real 5 s closed-loop session (bench31/03, orient, seed 0), recorded once per run."""
    from recorder.config import make_config
    from recorder.session import Session
    path = tmp_path_factory.mktemp("reliability") / "bench31_03_orient_s0.mcap"
    Session("bench31/03", make_config("orient", ["recorder.duration=5"]), seed=0).run(path)
    return path
