"""vslam-replay info / recover / export: outputs, and one error line with exit 2 on bad input."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from log_samples import write_sample
from replay.cli import main
from test_log_writer_reader import corrupt_a_chunk


@pytest.fixture(scope="module")
def logs(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    d = tmp_path_factory.mktemp("logs")
    good = d / "good.mcap"
    write_sample(good, frames=30)
    data = good.read_bytes()
    (d / "cut.mcap").write_bytes(data[: int(len(data) * 0.6)])
    (d / "empty.mcap").write_bytes(b"")
    (d / "text.mcap").write_text("definitely not a log\n")
    (d / "folder").mkdir()
    corrupt_a_chunk(good, d / "corrupt.mcap")
    return {"good": good, "cut": d / "cut.mcap", "empty": d / "empty.mcap", "text": d / "text.mcap",
            "folder": d / "folder", "missing": d / "missing.mcap", "corrupt": d / "corrupt.mcap"}


def test_info_json_reports_completeness_duration_and_topics(logs, capsys) -> None:
    assert main(["info", str(logs["good"]), "--json"]) == 0
    info = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert info["complete"] is True and info["duration_s"] == pytest.approx(2.9)
    assert info["topics"]["/camera/color/image_raw"] == {"type": "sensor_msgs/msg/Image", "count": 30,
                                                         "rate_hz": pytest.approx(10.0)}
    assert info["metadata"]["seeds"]["scene"] == "7"


def test_info_on_unfinished_log_warns_in_one_line_and_says_incomplete(logs, capsys) -> None:
    assert main(["info", str(logs["cut"]), "--json"]) == 0
    out, err = capsys.readouterr()
    assert json.loads(out)["complete"] is False
    assert err.count("\n") == 1 and "warning" in err and "linear scan" in err


def test_info_text_names_every_topic(logs, capsys) -> None:
    assert main(["info", str(logs["good"])]) == 0
    out = capsys.readouterr().out
    assert "complete" in out and "/slam/status" in out and "vslam_explore_msgs/msg/SlamStatus" in out


BAD = ["missing", "folder", "empty", "text", "corrupt"]


def _commands(log: Path, out: Path) -> list[list[str]]:
    return [["info", str(log)], ["recover", str(log), "-o", str(out)],
            ["export", str(log), "--to", "ros1", "-o", str(out.with_suffix(".bag"))],
            ["export", str(log), "--to", "ros2", "-o", str(out.with_suffix(".d"))]]


@pytest.mark.parametrize("bad", BAD)
def test_bad_input_gives_one_error_line_and_exit_2(logs, bad, tmp_path, capsys) -> None:
    for argv in _commands(logs[bad], tmp_path / "out.mcap"):
        assert main(argv) == 2, argv
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and err.startswith("vslam-replay: error: "), (argv, err)
        assert "Traceback" not in err
    assert list(tmp_path.iterdir()) == []  # nothing half-written under any output name


def test_existing_output_is_not_overwritten_without_force(logs, tmp_path, capsys) -> None:
    for argv in _commands(logs["good"], tmp_path / "out.mcap")[1:]:
        target = Path(argv[argv.index("-o") + 1])
        target.write_text("precious")
        assert main(argv) == 2
        assert "--force" in capsys.readouterr().err
        assert target.read_text() == "precious"
        # --force replaces only what this project wrote: not a user's file in the way ...
        assert main(argv + ["--force"]) == 2
        assert "in the way" in capsys.readouterr().err
        assert target.read_text() == "precious"
        # ... but its own earlier output
        target.unlink()
        assert main(argv) == 0
        first = target.stat().st_mtime_ns
        assert main(argv + ["--force"]) == 0
        assert target.exists() and target.stat().st_mtime_ns >= first
        capsys.readouterr()


def test_recover_says_what_was_lost(logs, tmp_path, capsys) -> None:
    assert main(["recover", str(logs["cut"]), "-o", str(tmp_path / "r.mcap")]) == 0
    assert "lost the unfinished tail" in capsys.readouterr().out
    assert main(["info", str(tmp_path / "r.mcap"), "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["complete"] is True


def test_recover_can_skip_a_corrupt_chunk(logs, tmp_path, capsys) -> None:
    assert main(["recover", str(logs["corrupt"]), "-o", str(tmp_path / "r.mcap"), "--skip-corrupt"]) == 0
    assert "corrupt chunk" in capsys.readouterr().out


def test_console_script_debug_flag_shows_the_traceback(logs) -> None:
    cmd = [sys.executable, "-c", "import sys; from replay.cli import main; sys.exit(main())"]
    plain = subprocess.run(cmd + ["info", str(logs["text"])], capture_output=True, text=True)
    debug = subprocess.run(cmd + ["info", str(logs["text"]), "--debug"], capture_output=True, text=True)
    assert plain.returncode == 2 and plain.stderr.count("\n") == 1
    assert debug.returncode == 2 and "Traceback" in debug.stderr
