"""A user's data is sacred: no command writes over, into or around its own inputs; --force
replaces only what this project wrote; labels say what ran; eval counts what the logs support.

Every command runs in this process (``main(argv)``) on copies of one real recorded session.
"""

from __future__ import annotations

import hashlib
import json
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pyarrow.parquet as pq
import pytest

from recorder.cli import main as record
from replay.cli import main as replay


def _tree(root: Path) -> dict[str, str]:
    """Every file under ``root`` (hidden ones too) → its sha256."""
    out = {}
    for p in sorted(root.rglob("*")):
        if p.is_file():
            out[str(p.relative_to(root))] = hashlib.sha256(p.read_bytes()).hexdigest()
    return out


def _one_error(capsys, *needles: str) -> str:
    err = capsys.readouterr().err
    lines = [ln for ln in err.splitlines() if ": error: " in ln]
    assert len(lines) == 1, err
    for n in needles:
        assert n in lines[0], lines[0]
    return lines[0]


@pytest.fixture(scope="module")
def dataset(recorded_log, tmp_path_factory) -> Path:
    """A depth dataset made from the recorded session (the input of train-depth)."""
    d = tmp_path_factory.mktemp("ds")
    assert replay(["dataset", str(recorded_log), "-o", str(d / "data"), "--stride", "4"]) == 0
    return d / "data"


@pytest.fixture(scope="module")
def checkpoint(dataset, tmp_path_factory) -> Path:
    """A tiny trained checkpoint (the --init input of train-depth)."""
    d = tmp_path_factory.mktemp("ck")
    assert replay(["train-depth", str(dataset), "-o", str(d / "net.pt"), "--epochs", "1", "--max-pairs", "4",
                   "--width-mult", "0.25", "--size", "32x32"]) == 0
    return d / "net.pt"


def _cases(log: Path, folder: Path, dataset: Path, checkpoint: Path) -> list[tuple[str, list[str]]]:
    """(what, argv) for every writing command whose output is, or holds, one of its inputs."""
    cfg = folder / "config.toml"
    cfg.write_text('[recorder]\nduration = 1.0\n')
    return [
        ("session -o its --config",
         ["record", "session", "--scene", "bench31/03", "--config", str(cfg), "-o", str(cfg)]),
        ("slam -o its log", ["replay", "slam", str(log), "-o", str(log)]),
        ("slam -o a link to its log", ["replay", "slam", str(log), "-o", str(folder / "link.mcap")]),
        ("recover -o its log", ["replay", "recover", str(log), "-o", str(log)]),
        ("export ros1 -o its log", ["replay", "export", str(log), "--to", "ros1", "-o", str(log)]),
        ("export ros2 -o its folder", ["replay", "export", str(log), "--to", "ros2", "-o", str(folder)]),
        ("eval DIR -o DIR", ["replay", "eval", str(folder), "-o", str(folder)]),
        ("eval LOG -o LOG", ["replay", "eval", str(log), "-o", str(log)]),
        ("eval -o the folder above", ["replay", "eval", str(log), "-o", str(folder.parent)]),
        ("dataset DIR -o DIR", ["replay", "dataset", str(folder), "-o", str(folder)]),
        ("train-depth -o its data", ["replay", "train-depth", str(dataset), "-o", str(dataset)]),
        ("train-depth -o the folder above its data", ["replay", "train-depth", str(dataset), "-o",
                                                       str(dataset.parent)]),
        ("train-depth -o its --init", ["replay", "train-depth", str(dataset), "--init", str(checkpoint), "-o",
                                       str(checkpoint)]),
    ]


@pytest.mark.parametrize("force", [False, True], ids=["plain", "force"])
def test_no_command_writes_over_into_or_around_its_input(recorded_log, dataset, checkpoint, tmp_path, capsys, force):
    folder = tmp_path / "runs"
    folder.mkdir()
    log = folder / "s.mcap"
    shutil.copy(recorded_log, log)
    (folder / "notes.txt").write_text("my notes\n")
    (folder / "link.mcap").symlink_to(log)
    cases = _cases(log, folder, dataset, checkpoint)
    inputs = {p: _tree(p) for p in (tmp_path, dataset.parent, checkpoint.parent)}
    for what, argv in cases:
        main = record if argv[0] == "record" else replay
        rc = main(argv[1:] + (["--force"] if force else []))
        assert rc == 2, what
        _one_error(capsys)
        for p, before in inputs.items():
            assert _tree(p) == before, f"{what}: an input changed"


def test_force_replaces_only_what_this_project_wrote(recorded_log, tmp_path, capsys):
    log = tmp_path / "s.mcap"
    shutil.copy(recorded_log, log)
    important = tmp_path / "important"
    important.mkdir()
    (important / "thesis.tex").write_text("\\section{Results}\n")
    victim = tmp_path / "victim.mcap"
    shutil.copy(recorded_log, victim)
    recording = tmp_path / "other-recording.mcap"
    shutil.copy(recorded_log, recording)
    before = _tree(tmp_path)
    for argv, needle in [(["eval", str(log), "-o", str(important)], "thesis.tex"),
                         (["eval", str(log), "-o", str(victim)], "a file of"),
                         (["dataset", str(log), "-o", str(important)], "thesis.tex"),
                         # a recording is not a derived log: slam --force may not replace it
                         (["slam", str(log), "-o", str(recording)], "derived log")]:
        assert replay(argv + ["--force"]) == 2, argv
        _one_error(capsys, "in the way", needle)
        assert _tree(tmp_path) == before, argv
    # its own outputs it replaces
    rep = tmp_path / "report"
    assert replay(["eval", str(log), "-o", str(rep), "--no-maps"]) == 0
    assert replay(["eval", str(log), "-o", str(rep), "--no-maps"]) == 2
    assert replay(["eval", str(log), "-o", str(rep), "--no-maps", "--force"]) == 0
    derived = tmp_path / "s.slam.mcap"
    assert replay(["slam", str(log), "-o", str(derived)]) == 0
    assert replay(["slam", str(log), "-o", str(derived), "--force"]) == 0


def test_a_failed_session_leaves_the_old_log_whole(recorded_log, tmp_path, capsys):
    out = tmp_path / "s.mcap"
    shutil.copy(recorded_log, out)
    before = out.read_bytes()
    # an impossible scene fails after the output was accepted: the old log stays as it was
    assert record(["session", "--scene", "apartment:1:5", "-o", str(out), "--force", "-q"]) == 2
    _one_error(capsys, "impossible")
    assert out.read_bytes() == before
    assert [p.name for p in tmp_path.iterdir()] == ["s.mcap"]


def test_the_variant_is_one_rule_wherever_it_is_chosen(recorded_log, tmp_path, capsys):
    """--set recorder.variant=base and a log's own config.toml run with --variant base give the
    bytes of --variant base: the label and the behaviour cannot disagree."""
    from replay.log import LogReader
    common = ["session", "--scene", "bench31/03", "--duration", "2", "-q"]
    ref = tmp_path / "variant.mcap"
    assert record(common + ["--variant", "base", "-o", str(ref)]) == 0
    by_set = tmp_path / "set.mcap"
    assert record(common + ["--set", "recorder.variant=base", "-o", str(by_set)]) == 0
    assert by_set.read_bytes() == ref.read_bytes()
    # an orient log's whole configuration, run with --variant base: the command line wins
    with LogReader(recorded_log) as log:
        toml = log.attachments()["config.toml"].data
    cfg = tmp_path / "orient.toml"
    cfg.write_bytes(toml)
    assert b'variant = "orient"' in toml
    by_file = tmp_path / "file.mcap"
    assert record(common + ["--variant", "base", "--config", str(cfg), "-o", str(by_file)]) == 0
    assert by_file.read_bytes() == ref.read_bytes()
    # contradictions are refused, not resolved silently
    assert record(common + ["--variant", "base", "--set", "recorder.variant=orient", "-o",
                            str(tmp_path / "x.mcap")]) == 2
    _one_error(capsys, "disagree")
    assert record(["sweep", "--scenes", "bench31/03", "--variants", "base", "--set", "recorder.variant=orient",
                   "-o", str(tmp_path / "sw"), "-q"]) == 2
    _one_error(capsys, "--variants")
    assert not (tmp_path / "sw").exists()


def test_eval_keeps_experiments_apart_and_counts_each_log_once(recorded_log, tmp_path, capsys):
    c1, c2 = tmp_path / "c1", tmp_path / "c2"
    c1.mkdir()
    c2.mkdir()
    shutil.copy(recorded_log, c1 / "s.mcap")
    # same scene, seed and variant, but another robot and planner: another experiment
    assert record(["session", "--scene", "bench31/03", "--duration", "3", "-q", "--set", "robot.forward_speed=0.5",
                   "--set", "planner.algorithm=a_star", "-o", str(c2 / "s.mcap")]) == 0
    capsys.readouterr()
    out = tmp_path / "rep"
    # c1/s.mcap named twice (folder and file): counted once
    assert replay(["eval", str(c1), str(c1 / "s.mcap"), str(c2), "-o", str(out), "--compare"]) == 0
    err = capsys.readouterr().err
    assert "counted once" in err
    rows = pq.read_table(out / "sessions.parquet").to_pylist()
    assert sorted(r["path"] for r in rows) == ["c1/s.mcap", "c2/s.mcap"]
    group = {r["path"]: r["group"] for r in rows}
    # the keys set away from the preset are named in c2's label (and not again in braces);
    # c1, the preset, names neither
    assert group["c1/s.mcap"] != group["c2/s.mcap"]
    assert "[set: planner.algorithm=\"a_star\", robot.forward_speed=0.5]" in group["c2/s.mcap"]
    assert group["c2/s.mcap"].count("robot.forward_speed") == 1 and "robot.forward_speed" not in group["c1/s.mcap"]
    summary = json.loads((out / "summary.json").read_text())
    assert sorted(e["n_sessions"] for e in summary.values()) == [1, 1]
    # one map per log, and --compare shows both sessions of scene bench31/03, seed 0
    assert sorted(str(p.relative_to(out / "maps")) for p in (out / "maps").rglob("*.png")) == ["c1/s.png", "c2/s.png"]
    compare = (out / "compare.md").read_text()
    assert compare.count("| bench31/03 | 0 |") == 1 and compare.count(" % / ") == 2


def test_eval_flags_a_truncated_log_and_leaves_it_out_of_the_averages(recorded_log, tmp_path, capsys):
    logs = tmp_path / "logs"
    logs.mkdir()
    shutil.copy(recorded_log, logs / "whole.mcap")
    data = recorded_log.read_bytes()
    (logs / "torn.mcap").write_bytes(data[: int(len(data) * 0.7)])
    out = tmp_path / "rep"
    assert replay(["eval", str(logs), "-o", str(out), "--no-maps"]) == 0
    assert "left out of the averages" in capsys.readouterr().err
    rows = {r["path"]: r for r in pq.read_table(out / "sessions.parquet").to_pylist()}
    assert rows["torn.mcap"]["incomplete"] == "truncated" and rows["whole.mcap"]["incomplete"] is None
    assert json.loads((out / "summary.json").read_text())["orient"]["n_sessions"] == 1
    assert "torn.mcap **truncated**" in (out / "report.md").read_text()
    out2 = tmp_path / "rep2"
    assert replay(["eval", str(logs), "-o", str(out2), "--no-maps", "--include-incomplete"]) == 0
    assert json.loads((out2 / "summary.json").read_text())["orient"]["n_sessions"] == 2


def test_slam_on_two_logs_of_one_name_writes_both(recorded_log, tmp_path):
    for d in ("c1", "c3"):
        (tmp_path / d).mkdir()
        shutil.copy(recorded_log, tmp_path / d / "s.mcap")
    out = tmp_path / "out"
    assert replay(["slam", str(tmp_path / "c1" / "s.mcap"), str(tmp_path / "c3" / "s.mcap"), "-o", str(out)]) == 0
    assert sorted(str(p.relative_to(out)) for p in out.rglob("*.mcap")) == ["c1/s.slam.mcap", "c3/s.slam.mcap"]


@pytest.mark.parametrize("inherited", ["default", "ignored"])
def test_ctrl_c_on_a_sweep_stops_it_without_retrying(tmp_path, inherited):
    # "ignored": started as a script's background job or nohup starts it, with SIGINT ignored
    # (Python then leaves it ignored); the sweep still stops on it
    out = tmp_path / "sw"
    ignore = (lambda: signal.signal(signal.SIGINT, signal.SIG_IGN)) if inherited == "ignored" else None
    proc = subprocess.Popen([sys.executable, "-m", "recorder.cli", "sweep", "--scenes", "bench31/03,bench31/04",
                             "--variants", "orient", "--duration", "60", "-o", str(out), "-q"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, preexec_fn=ignore)
    t0 = time.monotonic()
    # a session is recording: its unfinished log is there and growing (the sweep is mid-job)
    def recording() -> bool:
        for p in out.glob(".*"):
            try:
                if p.name.endswith(".partial") and p.stat().st_size > 0:
                    return True
            except FileNotFoundError:   # renamed as we looked: the session just finished
                pass
        return False

    seen = False
    while not seen and proc.poll() is None and time.monotonic() - t0 < 120:
        seen = recording()
        time.sleep(0.1)
    assert seen and proc.poll() is None, f"no session seen recording before the sweep ended: {proc.poll()}"
    time.sleep(1.0)
    proc.send_signal(signal.SIGINT)
    t_sig = time.monotonic()
    stdout, stderr = proc.communicate(timeout=60)
    assert proc.returncode == 130, f"exit {proc.returncode}; stdout: {stdout!r}; stderr: {stderr!r}"
    # stopped at once: a retry would have recorded the 60 s session again
    assert time.monotonic() - t_sig < 15
    assert "not run (interrupted" in stdout and "failed" not in stderr
    assert sorted(p.name for p in out.iterdir()) == ["manifest.json"]


def test_smaller_command_line_mistakes_are_one_line_and_write_nothing(tmp_path, capsys):
    (tmp_path / "x.mcap").write_bytes(b"\x89MCAP0\r\n" + bytes(range(256)))
    assert record(["session", "--scene", "bench31/03", "--config", str(tmp_path / "x.mcap"), "-o",
                   str(tmp_path / "o.mcap")]) == 2
    _one_error(capsys, "not a TOML text file")
    assert record(["sweep", "--scenes", "bench31/03", "--variants", "", "-o", str(tmp_path / "sw"), "-q"]) == 2
    _one_error(capsys, "names no variant")
    views = tmp_path / "views"
    views.mkdir()
    (views / "mine.txt").write_text("keep")
    assert record(["scenes", "show", "bench31/03", "-o", str(views)]) == 2
    _one_error(capsys, "--force")
    assert record(["scenes", "show", "bench31/03", "-o", str(views), "--force"]) == 2
    _one_error(capsys, "in the way")
    assert sorted(os.listdir(views)) == ["mine.txt"]
    only_map = tmp_path / "only-map"
    assert record(["scenes", "show", "bench31/03", "-o", str(only_map), "--frames", "0"]) == 0
    assert sorted(p.name for p in only_map.iterdir() if not p.name.startswith(".")) == ["map.png", "scene.json"]
    assert record(["scenes", "show", "bench31/03", "-o", str(only_map), "--frames", "1", "--force"]) == 0
    assert sorted(p.name for p in only_map.glob("frame_*")) == ["frame_00_start.png"]


def _options(parser, path):
    import argparse
    for a in parser._actions:
        if isinstance(a, argparse._SubParsersAction):
            for name, sub in a.choices.items():
                yield from _options(sub, path + [name])
        elif not isinstance(a, (argparse._HelpAction, argparse._VersionAction)):
            yield " ".join(path), a


def test_every_option_of_both_tools_explains_itself_and_shows_its_default():
    from recorder.cli import build_parser as record_parser
    from replay.cli import build_parser as replay_parser
    missing, no_default = [], []
    for tool, build in (("vslam-record", record_parser), ("vslam-replay", replay_parser)):
        for where, a in _options(build(), [tool]):
            if not a.help:
                missing.append(f"{where} {a.option_strings or a.dest}")
            elif a.option_strings and not a.required and a.default is not None:
                # the formatter appends "(default: ...)" unless the help states it
                from replay.errors import HelpFormatter
                shown = HelpFormatter("x")._get_help_string(a)
                if "%(default)" not in shown and "(default" not in shown:
                    no_default.append(f"{where} {a.option_strings}")
    assert missing == [] and no_default == []


def test_usage_errors_are_one_line_and_version_is_printed(capsys):
    assert replay(["slam"]) == 2
    _one_error(capsys, "LOG")
    assert record(["session"]) == 2
    _one_error(capsys, "--scene")
    for main in (record, replay):
        with pytest.raises(SystemExit) as e:
            main(["--version"])
        assert e.value.code == 0
        # one version, from replay/__init__.py, the installed distribution's too (pyproject reads it)
        from importlib.metadata import version

        from replay import __version__ as project_version
        assert capsys.readouterr().out.strip().endswith(" " + project_version)
        assert version("vslam-explore") == project_version


def test_json_is_one_object_on_the_last_line_of_every_command_that_offers_it(recorded_log, dataset, tmp_path,
                                                                             capsys):
    def last_json(rc):
        assert rc == 0
        return json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert last_json(replay(["recover", str(recorded_log), "-o", str(tmp_path / "r.mcap"), "--json"]))["messages"] > 0
    assert last_json(replay(["export", str(recorded_log), "--to", "ros1", "-o", str(tmp_path / "b.bag"),
                             "--json"]))["format"] == "ros1"
    assert last_json(replay(["eval", str(recorded_log), "-o", str(tmp_path / "rep"), "--no-maps", "-q",
                             "--json"]))["sessions"] == 1
    s = last_json(record(["session", "--scene", "bench31/03", "--duration", "1", "-q", "--json", "-o",
                          str(tmp_path / "s.mcap")]))
    assert s["end_reason"] == "duration" and s["log"] == str(tmp_path / "s.mcap")
    sl = last_json(replay(["slam", str(tmp_path / "s.mcap"), "--check", "-q", "--json"]))
    assert sl[0]["check"] is True and sl[0]["frames"] == 10
    ds = last_json(replay(["dataset", str(tmp_path / "s.mcap"), "-o", str(tmp_path / "ds"), "-q", "--json"]))
    assert ds["pairs"] == 10
