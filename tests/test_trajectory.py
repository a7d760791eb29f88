"""Trajectory error from a log, against evo, the standard evaluator, on the same logs."""

from __future__ import annotations

import re
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from replay.metrics.trajectory import trajectory_error


def _evo_ape_rmse(log: Path) -> float:
    exe = Path(sys.executable).with_name("evo_ape")
    r = subprocess.run([str(exe), "mcap", str(log), "/ground_truth/pose", "/slam/odom", "--align_origin"],
                       capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    return float(re.search(r"^\s*rmse\s+([0-9.eE+-]+)\s*$", r.stdout, re.M).group(1))


@pytest.fixture(scope="module")
def replayed_log(recorded_log, tmp_path_factory) -> Path:
    """The recorded session's SLAM re-run at a coarser grid and fewer iterations: another trajectory."""
    from replay.slam.replay import replay_slam
    out = tmp_path_factory.mktemp("traj") / "coarse.slam.mcap"
    replay_slam(recorded_log, out, overrides=["Odom/Iterations=[4, 2, 1]", "Odom/FallbackIterations=[2, 1]"])
    return out


@pytest.mark.skipif(shutil.which("evo_ape") is None and not Path(sys.executable).with_name("evo_ape").exists(),
                    reason="evo (the test extra) is not installed")
@pytest.mark.parametrize("which", ["recorded", "replayed"])
def test_our_ate_equals_evo_ape_aligned_at_the_origin(recorded_log, replayed_log, which):
    log = recorded_log if which == "recorded" else replayed_log
    ours = trajectory_error(log)
    assert ours.poses > 50
    assert abs(ours.ate_rmse_m - _evo_ape_rmse(log)) < 1e-3


def test_a_log_without_the_start_pose_is_a_clear_error(tmp_path):
    from log_samples import write_sample
    from replay.log.errors import LogError
    p = tmp_path / "s.mcap"
    write_sample(p, frames=5)
    with pytest.raises(LogError):
        trajectory_error(p)
