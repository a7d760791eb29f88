"""Replay from logs: the fidelity check, re-runs with other parameters, and evaluation reports."""

from __future__ import annotations

import json
import re
import shutil
import subprocess
import sys

import pyarrow.parquet as pq
import pytest

from replay.log import LogReader
from replay.metrics.coverage import CHECKPOINTS_S
from replay.slam.replay import replay_slam


def _replay(*args):
    return subprocess.run([sys.executable, "-m", "replay.cli", *args], capture_output=True, text=True)


def test_replay_with_recorded_parameters_is_bit_identical(recorded_log):
    res = replay_slam(recorded_log, None, check=True)
    assert res.divergence is None
    assert res.frames == 80 and res.compared >= 160


def test_fidelity_check_names_the_first_divergence(recorded_log, tmp_path):
    # a log whose recorded configuration says one thing while its SLAM outputs came from another
    from replay.log import LogWriter
    tampered = tmp_path / "tampered.mcap"
    with LogReader(recorded_log) as src, LogWriter(tampered) as dst:
        meta = src.metadata()
        for name, rec in meta.items():
            if name == "config":
                rec = {"toml": re.sub(r'"Grid/RangeMax" = [0-9.]+', '"Grid/RangeMax" = 2.5', rec["toml"], count=1)}
                assert rec["toml"] != meta["config"]["toml"]
            if name != "rosbag2":
                dst.add_metadata(name, rec)
        for m in src.messages(decode="raw"):
            if m.topic not in dst.message_counts:
                dst.register(m.topic, m.msgtype)
            dst.write_raw(m.topic, m.value, m.log_time_ns)
    res = replay_slam(tampered, None, check=True)
    assert res.divergence is not None
    assert res.divergence.topic == "/slam/map"
    r = _replay("slam", str(tampered), "--check")
    assert r.returncode == 2 and "first divergence: /slam/map" in r.stderr


def test_replay_with_another_cell_size_writes_a_derived_log(recorded_log, tmp_path):
    out = tmp_path / "derived.mcap"
    r = _replay("slam", str(recorded_log), "--set", "Grid/CellSize=0.1", "-o", str(out))
    assert r.returncode == 0, r.stderr
    with LogReader(out) as log:
        meta = log.metadata()
        grid = None
        for m in log.messages("/slam/map"):
            grid = m.value
        assert {"/slam/odom", "/slam/status", "/slam/map", "/ground_truth/map", "/tf_static"} <= set(log.topics)
    assert grid.resolution == pytest.approx(0.1)
    import hashlib
    assert meta["replay"]["source_sha256"] == hashlib.sha256(recorded_log.read_bytes()).hexdigest()
    assert '"Grid/CellSize" = 0.1' in meta["replay"]["slam_parameters"]
    r = _replay("slam", str(recorded_log), "--set", "Grid/CellSize=0.2", "-o", str(out))
    assert r.returncode == 2 and "--force" in r.stderr


def _replay_here(capsys, *args: str) -> tuple[int, str]:
    """vslam-replay's entry point in this process, for refusals (a console script's start costs
    seconds; the console scripts themselves run above and in tests/reliability): (exit code, stderr)."""
    from replay.cli import main
    try:
        rc = main(list(args))
    except SystemExit as e:   # argparse's usage errors
        rc = e.code
    return rc, capsys.readouterr().err


def test_unknown_slam_parameter_is_named(recorded_log, tmp_path, capsys):
    rc, err = _replay_here(capsys, "slam", str(recorded_log), "--set", "Grid/CelSize=0.1",
                           "-o", str(tmp_path / "o.mcap"))
    assert rc == 2
    assert "Grid/CelSize" in err and "Grid/CellSize" in err
    assert len(err.strip().splitlines()) == 1
    assert not (tmp_path / "o.mcap").exists()


def test_eval_writes_the_report_with_the_issue_keys(recorded_log, tmp_path):
    logs = tmp_path / "logs"
    logs.mkdir()
    shutil.copy(recorded_log, logs / "a.mcap")
    r = _replay("eval", str(logs), "-o", str(tmp_path / "report"))
    assert r.returncode == 0, r.stderr
    summary = json.loads((tmp_path / "report" / "summary.json").read_text())
    e = summary["orient"]
    for key in ("losses", "finished", "n_scenes", "finish_time_s", "coverage_rel_small", "coverage_rel_large"):
        assert key in e
    assert set(e["coverage_rel_small"]) == {str(c) for c in CHECKPOINTS_S}
    table = pq.read_table(tmp_path / "report" / "sessions.parquet").to_pylist()
    assert len(table) == 1 and table[0]["scene"] == "bench31/03"
    # an 8 s session, cut by its length: it says nothing about 15 s and later (no coverage is
    # carried past its end), and its own end is there
    assert all(table[0][f"coverage_rel_{c}"] is None for c in CHECKPOINTS_S)
    assert table[0]["coverage_rel_end"] > 0.3 and table[0]["incomplete"] is None
    assert "| Orientation coef |" in (tmp_path / "report" / "table.md").read_text()
    # no checkpoint to draw: no curve is invented, and the report links no missing figure
    assert not (tmp_path / "report" / "coverage_small.png").exists()
    assert "coverage_small.png" not in (tmp_path / "report" / "report.md").read_text()


def test_eval_refuses_an_existing_report_and_bad_inputs(tmp_path, capsys):
    (tmp_path / "report").mkdir()
    rc, err = _replay_here(capsys, "eval", str(tmp_path), "-o", str(tmp_path / "report"))
    assert rc == 2 and len(err.strip().splitlines()) == 1
    (tmp_path / "bad.mcap").write_bytes(b"\x89PNG\r\n\x1a\n" + b"0" * 100)
    rc, err = _replay_here(capsys, "eval", str(tmp_path / "bad.mcap"), "-o", str(tmp_path / "r2"))
    assert rc == 2 and "Traceback" not in err
    assert not (tmp_path / "r2").exists()


def test_replay_of_a_session_with_loop_closures_is_bit_identical(tmp_path):
    """A 16 s session closes its first loops when the look-around ends (the place index, the
    loop consistency check and the pose graph all ran): the replay reproduces every SLAM
    output of the log, to the bit."""
    from recorder.config import make_config
    from recorder.session import Session

    path = tmp_path / "loops.mcap"
    Session("bench31/03", make_config("orient", ["recorder.duration=16"]), seed=0).run(path)
    last = None
    with LogReader(path) as log:
        for m in log.messages("/slam/status"):
            last = m.value
    assert last is not None and last.n_loop_closures >= 1
    res = replay_slam(path, None, check=True)
    assert res.divergence is None and res.frames == 160
