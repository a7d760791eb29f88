"""Every output says which code made it: the git revision in logs, derived logs, checkpoints
and reports, and a report warns when its logs come from different code."""

from __future__ import annotations

import subprocess
from pathlib import Path

import pytest

from replay.log import LogReader
from replay.log.metadata import REVISION, code_revision

ROOT = Path(__file__).resolve().parents[1]


def _git_head() -> str | None:
    try:
        r = subprocess.run(["git", "-C", str(ROOT), "rev-parse", "HEAD"], capture_output=True, text=True)
    except OSError:
        return None
    return r.stdout.strip() if r.returncode == 0 else None


pytestmark = pytest.mark.skipif(_git_head() is None, reason="not run from a git checkout")


def test_the_revision_is_the_checkouts_head_with_a_dirty_flag():
    rev = code_revision()
    assert rev.split("-")[0] == _git_head()
    dirty = subprocess.run(["git", "-C", str(ROOT), "status", "--porcelain", "--untracked-files=no"],
                           capture_output=True, text=True).stdout.strip()
    assert rev.endswith("-dirty") == bool(dirty)


def test_a_recorded_log_and_its_slam_rerun_each_record_their_code(recorded_log, tmp_path):
    from replay.slam.replay import replay_slam
    with LogReader(recorded_log) as r:
        assert r.metadata()["versions"][REVISION] == code_revision()
    out = tmp_path / "d.slam.mcap"
    replay_slam(recorded_log, out, overrides=["Odom/Iterations=[4, 2, 1]"])
    with LogReader(out) as r:
        meta = r.metadata()
    assert meta["versions"][REVISION] == code_revision()          # the replay's code
    assert meta["source_versions"][REVISION] == code_revision()   # the recording's


def test_a_report_names_its_logs_revisions_and_warns_when_they_differ(recorded_log, tmp_path, capsys):
    from replay.cli import main
    from replay.metrics.report import revision_warnings
    assert main(["eval", str(recorded_log), "-o", str(tmp_path / "rep"), "-q", "--no-maps"]) == 0
    text = (tmp_path / "rep" / "report.md").read_text()
    assert f"`{code_revision()}`" in text
    assert "code revisions" not in capsys.readouterr().err   # one revision, this code's: no warning
    rows = [{"revision": "a" * 40}, {"revision": "b" * 40}, {"revision": None}]
    w = revision_warnings(rows)
    assert any("2 code revisions" in x for x in w)
    assert any("this eval runs at" in x for x in w)
    assert any("1 log does not record" in x for x in w)


def test_a_dataset_records_its_own_code_and_each_source_logs(recorded_log, tmp_path):
    import json
    import shutil

    from replay.depth.dataset import write_dataset
    old = tmp_path / "old.mcap"   # a log from before revisions were recorded
    shutil.copyfile(ROOT / "tests" / "data" / "log_8e260b6.mcap", old)
    write_dataset([recorded_log, old], tmp_path / "ds")
    info = json.loads((tmp_path / "ds" / "info.json").read_text())
    assert info["versions"][REVISION] == code_revision()
    assert {Path(s["log"]).name: s["revision"] for s in info["sessions"]} == {
        recorded_log.name: code_revision(), "old.mcap": None}
