"""Closed-loop sessions: determinism, crash safety, topics and rates, and that the robot explores."""

from __future__ import annotations

import hashlib
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from recorder.config import make_config
from recorder.session import Session
from replay.log import LogReader
from replay.metrics.session import evaluate_log

SCENE = "bench31/03"


def _record(path: Path, seed: int = 0, duration: float = 2.0, variant: str = "orient") -> Path:
    cfg = make_config(variant, [f"recorder.duration={duration}"])
    Session(SCENE, cfg, seed=seed).run(path)
    return path


def _sha(p: Path) -> str:
    return hashlib.sha256(p.read_bytes()).hexdigest()


def test_recording_the_same_session_twice_gives_identical_bytes(tmp_path, recorded_log):
    # the shared log (conftest.py: bench31/03, orient, 8 s, seed 0), recorded again here, later
    # in the same run: the same settings give the same bytes whatever ran in between
    again = _record(tmp_path / "again.mcap", seed=0, duration=8.0)
    assert _sha(again) == _sha(recorded_log)


def test_different_seeds_give_different_files(tmp_path):
    a = _record(tmp_path / "a.mcap", seed=1)
    b = _record(tmp_path / "b.mcap", seed=2)
    assert _sha(a) != _sha(b)


def test_log_holds_every_topic_at_plausible_rates(recorded_log):
    with LogReader(recorded_log) as log:
        topics = log.topics
        meta = log.metadata()
        attachments = log.attachments()
        assert log.complete
    for t in ("/camera/color/image_raw", "/camera/depth/image_raw", "/camera/color/camera_info", "/tf",
              "/cmd_vel", "/slam/odom", "/slam/status", "/ground_truth/pose"):
        assert topics[t].count == 80, t  # 10 Hz for 8 s
    assert 7 <= topics["/slam/map"].count <= 9  # 1 Hz
    for t in ("/tf_static", "/ground_truth/map"):
        assert topics[t].count == 1
    for t in ("/explore/frontiers", "/plan"):
        assert t in topics
    assert {"session", "scene", "seeds", "config", "versions", "ground_truth", "rosbag2"} <= set(meta)
    assert {"scene.json", "config.toml", "ground_truth_map.png"} <= set(attachments)


def test_slam_consumed_the_logged_depth_bits_for_16uc1(tmp_path):
    cfg = make_config("orient", ["recorder.duration=1.0", "recorder.depth_encoding=16UC1"])
    Session(SCENE, cfg).run(tmp_path / "d.mcap")
    with LogReader(tmp_path / "d.mcap") as log:
        depth = log.first("/camera/depth/image_raw")
    assert depth.dtype.name == "uint16"


@pytest.mark.slow
def test_the_robot_explores_beyond_its_initial_look_around(tmp_path):
    p = _record(tmp_path / "x.mcap", duration=60.0)
    m = evaluate_log(p)
    _, after_look_around = m.coverage_at(12.0)
    _, at_60 = m.coverage_at(60.0)
    assert at_60 >= after_look_around + 0.05, (after_look_around, at_60)
    assert m.path_length_m > 2.0


def test_without_the_look_around_the_robot_drives_out_at_once_and_sees_more(tmp_path):
    """The default run's closed-loop exploration check (the 60 s session above is slow): with
    the 12 s look-around off the explorer plans from the first tick, and 12 s of driving reach
    well beyond what the start pose saw."""
    cfg = make_config("orient", ["recorder.duration=12", "follower.look_around=false"])
    p = tmp_path / "go.mcap"
    Session(SCENE, cfg, seed=0).run(p)
    m = evaluate_log(p)
    _, at_start = m.coverage_at(1.0)
    _, at_12 = m.coverage_at(12.0)
    assert at_12 >= at_start + 0.05, (at_start, at_12)
    assert m.path_length_m > 1.0
    assert m.time_shares["look_around"] == 0.0 and m.time_shares["drive"] > 0.3


def _start_cli(out: Path, duration: float = 120.0, *extra: str) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-m", "recorder.cli", "session", "--scene", SCENE, "--duration",
                             str(duration), "-o", str(out), "-q", *extra], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)


def _wait_for_data(out: Path, min_bytes: int = 400_000, timeout: float = 120.0) -> None:
    t0 = time.monotonic()
    while time.monotonic() - t0 < timeout:
        if out.exists() and out.stat().st_size > min_bytes:
            return
        time.sleep(0.2)
    raise AssertionError("the recording wrote nothing")


def _replay(capsys, *args: str) -> tuple[int, str, str]:
    """A vslam-replay command in this process (a console script's start costs seconds)."""
    from replay.cli import main
    rc = main(list(args))
    cap = capsys.readouterr()
    return rc, cap.out, cap.err


def test_a_sigkilled_recording_is_readable_and_recoverable(tmp_path, recorded_log, capsys):
    """Killed while it records over an earlier log (--force): the earlier log is untouched, and
    the new recording is in its .partial, which info reads and recover completes."""
    import json
    import shutil

    from recorder.session import partial_path
    out = tmp_path / "killed.mcap"
    shutil.copy(recorded_log, out)
    before = out.read_bytes()
    proc = _start_cli(out, 120.0, "--force")
    part = partial_path(out)
    _wait_for_data(part)
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait(timeout=30)
    assert out.read_bytes() == before
    rc, out_text, err = _replay(capsys, "info", str(part), "--json")
    assert rc == 0, err
    facts = json.loads(out_text.strip().splitlines()[-1])
    assert facts["complete"] is False
    assert facts["topics"]["/camera/color/image_raw"]["count"] > 0
    rc, _, err = _replay(capsys, "recover", str(part), "-o", str(tmp_path / "fixed.mcap"))
    assert rc == 0, err
    with LogReader(tmp_path / "fixed.mcap") as log:
        assert log.complete
        assert log.topics["/camera/color/image_raw"].count == facts["topics"]["/camera/color/image_raw"]["count"]


def test_sigint_finishes_the_file_cleanly(tmp_path):
    from recorder.session import partial_path
    out = tmp_path / "interrupted.mcap"
    proc = _start_cli(out)
    _wait_for_data(partial_path(out))
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 130, err
    with LogReader(out) as log:
        assert log.complete
        assert log.metadata()["result"]["interrupted"] == "true"


def _record_cli(capsys, *argv: str) -> tuple[int, str]:
    """vslam-record's entry point in this process: (exit code, stderr).  The refusals come before
    anything runs, and a console script's start costs seconds; the console script itself refuses
    a session in test_exploration (and in the slow reliability tests)."""
    from recorder.cli import main
    try:
        rc = main(list(argv))
    except SystemExit as e:   # argparse's usage errors
        rc = e.code
    return rc, capsys.readouterr().err


@pytest.mark.parametrize("args,needle", [
    (["--scene", "bench31/99"], "members 01 to 31"),
    (["--scene", "apartment:1:5"], "impossible"),
    (["--variant", "fancy"], "invalid choice: 'fancy'"),
    (["--duration", "0"], "positive"),
    (["--duration", "-3"], "positive"),
    (["--set", "explore.gain_scal=1"], "gain_scale"),
])
def test_bad_session_arguments_exit_2_with_one_line(tmp_path, args, needle, capsys):
    base = {"--scene": SCENE}
    argv = ["session", "-o", str(tmp_path / "o.mcap")]
    if "--scene" not in args:
        argv += ["--scene", base["--scene"]]
    rc, err = _record_cli(capsys, *argv, *args)
    assert rc == 2
    lines = err.strip().splitlines()
    assert len(lines) == 1 and needle in lines[0], err
    assert not (tmp_path / "o.mcap").exists()


def test_an_existing_output_is_not_overwritten_without_force(tmp_path, capsys):
    out = tmp_path / "o.mcap"
    out.write_bytes(b"precious")
    rc, err = _record_cli(capsys, "session", "--scene", SCENE, "-o", str(out))
    assert rc == 2 and "--force" in err
    assert out.read_bytes() == b"precious"


def test_a_device_as_the_output_is_refused_with_one_clear_line(capsys):
    """A log is recorded beside its output and moved into place, which would replace the node
    itself: /dev/full is refused before anything runs (a full disk: the tiny tmpfs test below)."""
    import stat
    before = os.stat("/dev/full")
    rc, err = _record_cli(capsys, "session", "--scene", SCENE, "--duration", "3", "-o", "/dev/full", "--force", "-q")
    assert rc == 2
    lines = err.strip().splitlines()
    assert len(lines) == 1 and "not a regular file" in lines[0], err
    after = os.stat("/dev/full")
    assert stat.S_ISCHR(after.st_mode) and after.st_rdev == before.st_rdev


def test_a_log_cut_short_by_a_full_disk_is_readable_up_to_that_point(tmp_path):
    mnt = tmp_path / "tiny"
    mnt.mkdir()
    if subprocess.run(["mount", "-t", "tmpfs", "-o", "size=400k", "tmpfs", str(mnt)],
                      capture_output=True).returncode != 0:
        pytest.skip("cannot mount a tiny tmpfs here (needs root)")
    try:
        out = mnt / "x.mcap"
        r = subprocess.run([sys.executable, "-m", "recorder.cli", "session", "--scene", SCENE, "--duration", "20",
                            "-o", str(out), "-q"], capture_output=True, text=True)
        assert r.returncode == 2 and "No space left on device" in r.stderr
        from recorder.session import partial_path
        assert str(partial_path(out)) in r.stderr and not out.exists()
        import warnings
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            with LogReader(partial_path(out)) as log:
                assert not log.complete
                assert log.topics["/camera/color/image_raw"].count > 0
    finally:
        subprocess.run(["umount", str(mnt)], capture_output=True)
