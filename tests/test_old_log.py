"""A log written by an older version still reads: tests/data/log_8e260b6.mcap.

Recorded at commit 8e260b6, before the oracle mode, end reasons, /explore/mode and the
revision record existed (``vslam-record session --scene bench31/01 --duration 3 --set
camera.width=64 --set camera.height=48``). Every field added since reads with its
default, and a number the log cannot support is left empty, not made up.
"""

from __future__ import annotations

import shutil
import subprocess
import sys
from pathlib import Path

import pyarrow.parquet as pq
import pytest

from replay.log import LogReader
from replay.log.schema import ResultRecord, SessionRecord
from replay.recorded import RecordedConfig

OLD = Path(__file__).parent / "data" / "log_8e260b6.mcap"


@pytest.fixture()
def old_log(tmp_path: Path) -> Path:
    p = tmp_path / "old.mcap"
    shutil.copyfile(OLD, p)
    return p


def _replay(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "replay.cli", *args], capture_output=True, text=True, timeout=300)


def test_its_records_read_with_the_defaults_of_what_came_later(old_log):
    with LogReader(old_log) as log:
        meta = log.metadata()
        assert log.complete and log.topics["/camera/color/image_raw"].count == 30
    sess, res = SessionRecord.read(meta), ResultRecord.read(meta)
    assert (sess.scene, sess.variant, sess.localisation, sess.mode) == ("bench31/01", "orient", "slam", "rgbd")
    assert res.end_reason is None and res.blacklist == [] and res.ticks == 30
    assert meta["versions"]["vslam-explore"] == "0.1.0" and "vslam-explore.revision" not in meta["versions"]
    cfg = RecordedConfig.from_metadata(meta)
    assert (cfg.camera.width, cfg.camera.height) == (64, 48) and cfg.recorded("camera.mount_height")
    assert not cfg.recorded("recorder.localisation") and cfg.recorder.localisation == "slam"


def test_eval_leaves_empty_what_the_old_log_does_not_record(old_log, tmp_path):
    r = _replay("eval", str(old_log), "-o", str(tmp_path / "ev"))
    assert r.returncode == 0, r.stderr
    row = pq.read_table(tmp_path / "ev" / "sessions.parquet").to_pylist()[0]
    assert row["scene"] == "bench31/01" and row["localisation"] == "slam" and row["losses"] == 0
    assert 0 < row["coverage_rel_end"] < 1 and 0 < row["map_iou"] <= 1
    # no /explore/mode, no end reason, no revision: empty, not filled in
    assert row["time_drive"] is None and row["end_reason"] is None and row["revision"] is None


def test_slam_and_dataset_run_on_it(old_log, tmp_path):
    out = tmp_path / "re.mcap"
    r = _replay("slam", str(old_log), "-o", str(out))
    assert r.returncode == 0, r.stderr
    with LogReader(out) as log:
        assert log.topics["/slam/odom"].count == 30
        assert log.metadata()["source_versions"]["vslam-explore"] == "0.1.0"
    r = _replay("dataset", str(old_log), "-o", str(tmp_path / "ds"), "-q")
    assert r.returncode == 0 and "30 pairs" in r.stdout, r.stderr
