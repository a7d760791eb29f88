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
