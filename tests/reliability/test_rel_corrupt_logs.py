"""Every vslam-replay command on damaged and foreign logs: one error line and exit 2, no traceback,
no hang, nothing left under the output name; a torn log that still holds data is read up to
the damage, with a warning."""

from __future__ import annotations

import importlib.util
import json
from pathlib import Path

import pytest

from rel_helpers import REPLAY, assert_user_error, leftovers, run_cli, run_inproc
from rel_damage import chunks, make
from replay.cli import main

HAS_DEPTH = importlib.util.find_spec("replay.depth.cli") is not None

# command name → argv for a log and an output name (None: the command writes nothing)
COMMANDS: dict[str, tuple] = {
    "info": (lambda log, out: ["info", log], None),
    "info-json": (lambda log, out: ["info", log, "--json"], None),
    "recover": (lambda log, out: ["recover", log, "-o", out], "recovered.mcap"),
    "export-ros1": (lambda log, out: ["export", log, "--to", "ros1", "-o", out], "bag.bag"),
    "export-ros2": (lambda log, out: ["export", log, "--to", "ros2", "-o", out], "bag2"),
    "slam": (lambda log, out: ["slam", log, "--set", "Grid/CellSize=0.1", "-o", out], "derived.mcap"),
    "slam-check": (lambda log, out: ["slam", log, "--check"], None),
    "eval": (lambda log, out: ["eval", log, "-o", out], "report"),
}
if HAS_DEPTH:
    COMMANDS.update({
        "dataset": (lambda log, out: ["dataset", log, "-o", out], "pairs"),
        "train-depth": (lambda log, out: ["train-depth", log, "-o", out, "--epochs", "1"], "net.pt"),
        "eval-depth": (lambda log, out: ["eval-depth", log, log], None),
    })

# damages that leave nothing a command can use
FATAL = ("flipped", "wrong_magic", "empty", "directory", "png", "other_profile")
# the commands that read a torn log up to the damage (with a warning)
READ_TORN = ("info", "info-json", "recover", "eval")
# commands whose input is a log (train-depth / eval-depth take a dataset folder and a checkpoint)
LOG_INPUT = tuple(c for c in COMMANDS if c not in ("train-depth", "eval-depth"))


def _run(command: str, log: Path, folder: Path, capsys, subprocess: bool):
    argv, out_name = COMMANDS[command]
    out = str(folder / out_name) if out_name else None
    args = argv(str(log), out)
    o = run_cli(REPLAY, args) if subprocess else run_inproc(main, args, capsys)
    return o, out_name


def _check_fatal(o, folder: Path, out_name: str | None) -> None:
    assert_user_error(o)
    if out_name:
        assert leftovers(folder, out_name) == []


@pytest.fixture(scope="module")
def damaged(recorded_log: Path, tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    d = tmp_path_factory.mktemp("damaged")
    kinds = FATAL + ("truncated_after_data", "zero_footer", "other_topics")
    return {k: make(k, recorded_log, d) for k in kinds}


@pytest.mark.parametrize("command", list(COMMANDS))
@pytest.mark.parametrize("damage", FATAL)
def test_every_command_refuses_a_damaged_or_foreign_log_with_one_line(damage, command, damaged, tmp_path,
                                                                      capsys) -> None:
    o, out_name = _run(command, damaged[damage], tmp_path, capsys, subprocess=False)
    _check_fatal(o, tmp_path, out_name)


@pytest.mark.parametrize("damage", ["truncated_after_data", "zero_footer"])
@pytest.mark.parametrize("command", list(COMMANDS))
def test_a_torn_log_is_read_up_to_the_damage_or_refused_cleanly(damage, command, damaged, recorded_log,
                                                                tmp_path, capsys) -> None:
    log = damaged[damage]
    o, out_name = _run(command, log, tmp_path, capsys, subprocess=False)
    assert "Traceback" not in o.err
    if command in READ_TORN:
        assert o.rc == 0, o.err
        assert any("no summary" in w for w in o.warnings) or "lost" in o.out, (o.out, o.err)
    if command not in LOG_INPUT:
        assert_user_error(o)
    if o.rc == 0:
        assert out_name is None or (tmp_path / out_name).exists()
        assert out_name is None or [p.name for p in leftovers(tmp_path, out_name)] == [out_name]
    else:
        _check_fatal(o, tmp_path, out_name)


def test_info_on_a_torn_log_counts_exactly_the_messages_of_its_complete_chunks(damaged, recorded_log,
                                                                              capsys) -> None:
    from replay.log import LogReader
    log = damaged["truncated_after_data"]
    size = log.stat().st_size
    whole = [c for c in chunks(recorded_log.read_bytes()) if c[0] + c[1] <= size]
    t_end = max(_chunk_end_ns(recorded_log.read_bytes(), c[0]) for c in whole)
    with LogReader(recorded_log) as r:
        expected = sum(1 for m in r.messages(decode="raw") if m.log_time_ns <= t_end)
    o = run_inproc(main, ["info", str(log), "--json"], capsys)
    info = json.loads(o.out.strip().splitlines()[-1])
    assert info["complete"] is False and info["messages"] == expected
    assert info["end_s"] == pytest.approx(t_end / 1e9) and info["truncated_bytes"] > 0


def _chunk_end_ns(data: bytes, offset: int) -> int:
    import struct
    return struct.unpack_from("<Q", data, offset + 9 + 8)[0]


@pytest.mark.parametrize("command", list(COMMANDS))
def test_a_valid_mcap_that_is_not_ours(command, damaged, tmp_path, capsys) -> None:
    """Generic tools (info, recover, export) read any ros2/cdr MCAP; the session tools
    (slam, eval, dataset) refuse it, naming the topics it lacks."""
    o, out_name = _run(command, damaged["other_topics"], tmp_path, capsys, subprocess=False)
    if command in ("info", "info-json", "recover", "export-ros1", "export-ros2"):
        assert o.rc == 0 and o.err_lines == [], o.err
    elif command in ("slam", "slam-check", "eval", "dataset"):
        _check_fatal(o, tmp_path, out_name)
        assert "missing required topic" in o.errors[0]
    else:
        _check_fatal(o, tmp_path, out_name)


@pytest.mark.parametrize("command", ["info", "recover", "slam", "eval"])
def test_console_scripts_give_one_line_on_a_corrupt_chunk(command, damaged, tmp_path) -> None:
    o, out_name = _run(command, damaged["flipped"], tmp_path, None, subprocess=True)
    _check_fatal(o, tmp_path, out_name)
    assert "corrupt" in o.errors[0] or "CRC" in o.errors[0] or "decompress" in o.errors[0]


# --- slow: the whole matrix through the console scripts, many seeds ------------------------------

@pytest.mark.slow
@pytest.mark.parametrize("seed", range(4))
@pytest.mark.parametrize("damage", ["truncated", "flipped"])
def test_seeded_damage_through_every_console_script(damage, seed, recorded_log, tmp_path) -> None:
    log = make(damage, recorded_log, tmp_path, seed)
    for command in COMMANDS:
        out_dir = tmp_path / command
        out_dir.mkdir()
        o, out_name = _run(command, log, out_dir, None, subprocess=True)
        assert "Traceback" not in o.err, (command, o.err)
        if o.rc == 0:
            assert damage == "truncated" and command in LOG_INPUT, (command, o.err)
            if command in READ_TORN:
                assert any("no summary" in w for w in o.warnings) or "lost" in o.out, (command, o.err)
        else:
            _check_fatal(o, out_dir, out_name)


@pytest.mark.slow
@pytest.mark.parametrize("damage", FATAL + ("other_topics",))
def test_fatal_damage_through_every_console_script(damage, damaged, tmp_path) -> None:
    for command in COMMANDS:
        out_dir = tmp_path / command
        out_dir.mkdir()
        o, out_name = _run(command, damaged[damage], out_dir, None, subprocess=True)
        if damage == "other_topics" and command in ("info", "info-json", "recover", "export-ros1",
                                                    "export-ros2"):
            assert o.rc == 0, o.err
        else:
            _check_fatal(o, out_dir, out_name)
