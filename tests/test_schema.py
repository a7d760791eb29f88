"""The metadata records as typed dataclasses: what the recorder writes reads back typed, and
a record of an older log that lacks a field reads with that field's default."""

from __future__ import annotations

import json
import math

from replay.log import LogReader, LogWriter
from replay.log.messages import Twist
from replay.log.schema import GroundTruthRecord, ResultRecord, SessionRecord


def test_a_recorded_sessions_records_read_back_typed(recorded_log):
    with LogReader(recorded_log) as r:
        meta = r.metadata()
        raw_start = json.loads(meta["ground_truth"]["start_pose"])
    sess, res, gt = SessionRecord.read(meta), ResultRecord.read(meta), GroundTruthRecord.read(meta)
    assert (sess.scene, sess.variant, sess.mode, sess.localisation, sess.seed) == \
        ("bench31/03", "orient", "rgbd", "slam", 0)
    assert sess.duration_s == 8.0 and sess.control_rate_hz == 10.0
    assert res.duration_s == 8.0 and res.ticks == 80 and res.done is False and res.end_reason == "duration"
    assert gt.frame == "world" and gt.start_pose == raw_start and gt.known_area_m2 > 0


def test_records_round_trip_through_a_log_and_old_ones_get_defaults(tmp_path):
    p = tmp_path / "m.mcap"
    rec = ResultRecord(duration_s=12.5, coverage_rel=0.5, losses=2, done=True, interrupted=False, ticks=125,
                       end_reason="explored", recoveries=1, blacklist=[[1.0, 2.0, "no_progress"]])
    with LogWriter(p) as w:
        w.add_metadata(ResultRecord.NAME, rec.to_record())
        w.add_metadata(SessionRecord.NAME, {"scene": "bench31/05", "variant": "base", "seed": "3"})  # an old one
        w.write("/cmd_vel", Twist(0.1, 0.0), 0)
    with LogReader(p) as r:
        meta = r.metadata()
    assert ResultRecord.read(meta) == rec
    old = SessionRecord.read(meta)
    assert (old.scene, old.variant, old.seed, old.mode, old.localisation) == ("bench31/05", "base", 3, "rgbd", "slam")
    assert math.isnan(old.duration_s) and GroundTruthRecord.read(meta) is None
