"""Shared fixtures: small real scenes and a quiet, single-threaded environment."""

from __future__ import annotations

import os

os.environ.setdefault("OMP_NUM_THREADS", "1")

import pytest


@pytest.fixture(scope="session")
def small_scene():
    from recorder.sim.suites import load_scene
    return load_scene("bench31/03")


@pytest.fixture(scope="session")
def large_scene():
    from recorder.sim.suites import load_scene
    return load_scene("bench31/29")


@pytest.fixture(scope="session")
def recorded_log(tmp_path_factory):
    """A real 8 s closed-loop session (bench31/03, orient, seed 0), recorded once per test run.

    The one real log of the suite: the replay, export, import, figure and safety tests read it,
    and the reliability suite derives its damaged copies from it.  Tests read or copy it and
    never change it."""
    from recorder.config import make_config
    from recorder.session import Session
    path = tmp_path_factory.mktemp("logs") / "bench31_03_orient_s0.mcap"
    Session("bench31/03", make_config("orient", ["recorder.duration=8"]), seed=0).run(path)
    return path
