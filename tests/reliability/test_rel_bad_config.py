"""Bad configuration on the command line (--set, --config): one error line that names the key,
exit 2, and no log written."""

from __future__ import annotations

from pathlib import Path

import pytest

from rel_helpers import assert_user_error, leftovers, run_inproc
from recorder.cli import main as record_main
from replay.cli import main as replay_main

SESSION_CASES = [
    # (override, what the error line must name)
    ("recorder.durtion=5", ("recorder.durtion", "duration")),         # unknown key, nearest neighbour
    ("recordr.duration=5", ("recordr", "recorder")),                  # unknown section
    ("slam.Grid/CellSiz=0.1", ("Grid/CellSiz", "Grid/CellSize")),     # unknown SLAM key
    ("recorder.duration=abc", ("recorder.duration", "number")),       # wrong type
    ("explore.bump=maybe", ("explore.bump", "true or false")),
    ("slam.Vis/MinInliers=2.5", ("Vis/MinInliers", "integer")),
    ("slam.Grid/CellSize=[1, 2]", ("slam.Grid/CellSize",)),
    ("recorder.duration=-1", ("recorder.duration", "range")),         # out of range
    ("recorder.chunk_seconds=0", ("recorder.chunk_seconds", "range")),
    ("slam.Grid/CellSize=5", ("Grid/CellSize", "range")),
    ("recorder.mode=stereo", ("recorder.mode", "rgbd")),              # not one of the choices
    ("recorder.duration=nan", ("recorder.duration", "finite")),       # NaN and infinities
    ("slam.Grid/CellSize=nan", ("slam.Grid/CellSize", "finite")),
    ("slam.Grid/RangeMax=inf", ("slam.Grid/RangeMax", "finite")),
    ("sim.control_rate=1e400", ("sim.control_rate", "finite")),
    ("recorder.duration", ("recorder.duration", "key=value")),        # malformed
]

SLAM_CASES = [
    ("Grid/CellSizee=0.1", ("Grid/CellSizee", "Grid/CellSize")),
    ("slam.Odom/KeyFrameThrr=0.5", ("Odom/KeyFrameThrr", "Odom/KeyFrameThr")),
    ("recorder.duration=5", ("recorder.duration", "slam")),          # not a SLAM parameter
    ("Grid/CellSize=abc", ("Grid/CellSize", "number")),
    ("Odom/KeyFrameThr=true", ("Odom/KeyFrameThr", "number")),
    ("Vis/MinInliers=2.5", ("Vis/MinInliers", "integer")),
    ("Grid/CellSize=-1", ("Grid/CellSize", "range")),
    ("Grid/CellSize=nan", ("Grid/CellSize", "finite")),
    ("slam.Grid/RangeMax=nan", ("Grid/RangeMax", "finite")),
    ("Grid/CellSize=-inf", ("Grid/CellSize", "finite")),
    ("Grid/CellSize", ("Grid/CellSize", "key=value")),
]


@pytest.mark.parametrize("override,needles", SESSION_CASES, ids=[c[0] for c in SESSION_CASES])
def test_a_bad_session_override_names_its_key(override, needles, tmp_path: Path, capsys) -> None:
    o = run_inproc(record_main, ["session", "--scene", "bench31/03", "--set", override,
                                 "-o", str(tmp_path / "x.mcap")], capsys)
    assert_user_error(o, *needles)
    assert leftovers(tmp_path, "x.mcap") == []


@pytest.mark.parametrize("text,needles", [
    ('[recorder]\nduration = "long"\n', ("recorder.duration", "number")),
    ("[recorder]\ndurattion = 5\n", ("recorder.durattion", "duration")),
    ("[slam]\n\"Grid/CellSize\" = nan\n", ("Grid/CellSize", "finite")),
    ("[recorder\nduration=", ("cfg.toml", "TOML")),
], ids=["wrong-type", "unknown-key", "nan", "not-toml"])
def test_a_bad_config_file_names_its_key(text, needles, tmp_path: Path, capsys) -> None:
    cfg = tmp_path / "cfg.toml"
    cfg.write_text(text)
    o = run_inproc(record_main, ["session", "--scene", "bench31/03", "--config", str(cfg),
                                 "-o", str(tmp_path / "x.mcap")], capsys)
    assert_user_error(o, *needles)
    assert leftovers(tmp_path, "x.mcap") == []


@pytest.mark.parametrize("override,needles", SLAM_CASES, ids=[c[0] for c in SLAM_CASES])
def test_a_bad_slam_override_names_its_key(override, needles, recorded_log: Path, tmp_path: Path,
                                           capsys) -> None:
    o = run_inproc(replay_main, ["slam", str(recorded_log), "--set", override,
                                 "-o", str(tmp_path / "d.mcap")], capsys)
    assert_user_error(o, *needles)
    assert leftovers(tmp_path, "d.mcap") == []


@pytest.mark.parametrize("args,needles", [
    (["--duration", "nan"], ("--duration",)),
    (["--duration", "-3"], ("--duration",)),
    (["--seed", "-1"], ("seed",)),
    (["--variant", "fancy"], ("fancy",)),
    (["--scene", "bench31/99"], ("bench31/99",)),
])
def test_bad_session_flags_name_themselves(args, needles, tmp_path: Path, capsys) -> None:
    argv = ["session", "--scene", "bench31/03", "-o", str(tmp_path / "x.mcap")]
    o = run_inproc(record_main, argv + args, capsys)
    assert_user_error(o, *needles)
    assert leftovers(tmp_path, "x.mcap") == []
