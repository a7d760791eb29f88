"""A full disk: /dev/full and a tiny tmpfs (mounting it needs root; skipped where that fails).
Every command ends with one clear line, leaves no partial output, and a session's partial log is
readable up to what reached the disk."""

from __future__ import annotations

import importlib.util
import json
import stat
import subprocess
from pathlib import Path

import pytest

from rel_helpers import RECORD, REPLAY, assert_user_error, run_cli, run_inproc
from replay.cli import main

HAS_DEPTH = importlib.util.find_spec("replay.depth.cli") is not None


def _mount_tiny(mnt: Path, size: str) -> None:
    mnt.mkdir()
    r = subprocess.run(["mount", "-t", "tmpfs", "-o", f"size={size}", "tmpfs", str(mnt)], capture_output=True)
    if r.returncode != 0:
        pytest.skip("cannot mount a tiny tmpfs here (needs root)")


@pytest.fixture
def tiny(tmp_path: Path):
    mnt = tmp_path / "tiny"
    _mount_tiny(mnt, "32k")
    yield mnt
    _umount(mnt)


def _umount(mnt: Path) -> None:
    import gc
    gc.collect()   # a failed writer's file may still be open in this process
    if subprocess.run(["umount", str(mnt)], capture_output=True).returncode != 0:
        subprocess.run(["umount", "-l", str(mnt)], capture_output=True)


REPLAY_WRITES = {
    "recover": lambda log, out: ["recover", log, "-o", out],
    "export-ros1": lambda log, out: ["export", log, "--to", "ros1", "-o", out],
    "export-ros2": lambda log, out: ["export", log, "--to", "ros2", "-o", out],
    "slam": lambda log, out: ["slam", log, "-o", out],
    "eval": lambda log, out: ["eval", log, "-o", out],
}
if HAS_DEPTH:
    REPLAY_WRITES["dataset"] = lambda log, out: ["dataset", log, "-o", out]


@pytest.mark.parametrize("command", list(REPLAY_WRITES))
def test_a_replay_command_on_a_full_disk_says_so_and_leaves_nothing(command, recorded_log, tiny, capsys) -> None:
    o = run_inproc(main, REPLAY_WRITES[command](str(recorded_log), str(tiny / "out")), capsys)
    assert_user_error(o)
    # the OS's words, or sqlite's ("database or disk is full") for a ROS 2 bag
    assert "no space left on device" in o.errors[0].lower() or "disk is full" in o.errors[0]
    assert list(tiny.iterdir()) == []


@pytest.mark.parametrize("command", list(REPLAY_WRITES))
@pytest.mark.parametrize("node", ["/dev/full", "/dev/null", "fifo"])
def test_a_device_or_fifo_output_is_refused_and_left_alone(command, node, recorded_log, tmp_path, capsys) -> None:
    if node == "fifo":
        node = str(tmp_path / "fifo")
        import os
        os.mkfifo(node)
    before = Path(node).lstat()
    o = run_inproc(main, REPLAY_WRITES[command](str(recorded_log), node) + ["--force"], capsys)
    assert_user_error(o, node)
    after = Path(node).lstat()
    assert (after.st_mode, after.st_ino, after.st_rdev) == (before.st_mode, before.st_ino, before.st_rdev)
    assert not stat.S_ISREG(after.st_mode)


@pytest.mark.slow
def test_a_session_writing_to_dev_full_ends_with_one_line() -> None:
    # recorded beside the output and moved into place: a device is refused before anything runs
    o = run_cli(RECORD, ["session", "--scene", "bench31/03", "--duration", "3", "-o", "/dev/full", "--force", "-q"])
    assert_user_error(o, "not a regular file")
    assert stat.S_ISCHR(Path("/dev/full").stat().st_mode)


@pytest.mark.slow
def test_a_session_on_a_tiny_filesystem_leaves_a_readable_recoverable_log(tmp_path: Path) -> None:
    mnt = tmp_path / "tiny"
    _mount_tiny(mnt, "400k")
    try:
        out = mnt / "x.mcap"
        o = run_cli(RECORD, ["session", "--scene", "bench31/03", "--duration", "20", "-o", str(out), "-q"])
        assert_user_error(o, "No space left on device")
        from recorder.session import partial_path
        out = partial_path(out)      # the unfinished recording, beside the output
        i = run_cli(REPLAY, ["info", str(out), "--json"])
        assert i.rc == 0 and any("no summary" in w for w in i.warnings), i.err
        info = json.loads(i.out.strip().splitlines()[-1])
        assert info["topics"]["/camera/color/image_raw"]["count"] > 0
        r = run_cli(REPLAY, ["recover", str(out), "-o", str(tmp_path / "fixed.mcap")])
        assert r.rc == 0, r.err
        fixed = json.loads(run_cli(REPLAY, ["info", str(tmp_path / "fixed.mcap"), "--json"]).out)
        assert fixed["complete"] and fixed["messages"] == info["messages"]
    finally:
        _umount(mnt)
