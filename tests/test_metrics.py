"""Exploration metrics on hand-built logs and series, and reports over two variants."""

from __future__ import annotations

import json

import numpy as np
import pytest

from replay.grid import OccupancyGrid
from replay.log import LogWriter, SlamStatus, Transform
from replay.metrics.report import summarize, write_report
from replay.metrics.session import SessionMetrics, evaluate_log

RES = 0.05


def _grid(known: int, shape=(40, 50), occupied: int = 0) -> OccupancyGrid:
    data = np.full(shape, -1, np.int8)
    flat = data.reshape(-1)
    flat[:known] = 0
    flat[:occupied] = 100
    return OccupancyGrid(data, RES, (0.0, 0.0))


def _hand_log(path, counts_at: dict[float, int], gt_known: int = 1000, variant: str = "orient", seed: int = 0,
              scene: str = "bench31/03", area: float = 32.0, losses_at: dict[float, int] | None = None,
              result: dict | None = None, localisation: str = "slam"):
    losses_at = losses_at or {}
    with LogWriter(path) as log:
        if result is not None:
            log.add_metadata("result", result)
        log.add_metadata("session", {"scene": scene, "variant": variant, "mode": "rgbd", "seed": str(seed),
                                     "localisation": localisation})
        log.add_metadata("scene", {"spec": json.dumps({"id": scene, "area_m2": area})})
        log.write("/tf_static", [Transform("world", "map", np.eye(4))], 0)
        log.write("/ground_truth/map", _grid(gt_known, occupied=100), 0, frame_id="world")
        losses = 0
        for t in sorted(set(counts_at) | set(losses_at)):
            ns = int(round(t * 1e9))
            losses = losses_at.get(t, losses)
            log.write("/slam/status", SlamStatus(state=1, n_losses=losses), ns)
            if t in counts_at:
                log.write("/slam/map", _grid(counts_at[t]), ns)
    return path


def test_coverage_on_a_hand_built_log_equals_the_count_by_hand(tmp_path):
    p = _hand_log(tmp_path / "h.mcap", {15.0: 200, 30.0: 500, 60.0: 960}, gt_known=1000,
                  result={"done": "true", "duration_s": "60.0", "end_reason": "explored"})
    m = evaluate_log(p)
    assert m.gt_known_m2 == pytest.approx(1000 * RES * RES)
    assert m.coverage_at(15) == (pytest.approx(200 * RES * RES), pytest.approx(0.2))
    assert m.coverage_at(45) == (pytest.approx(500 * RES * RES), pytest.approx(0.5))
    assert m.coverage_at(240) == (pytest.approx(960 * RES * RES), pytest.approx(0.96))
    assert m.coverage_at(10) == (0.0, 0.0)


@pytest.mark.parametrize("result", [{"done": "false", "duration_s": "60.0", "end_reason": "duration"},
                                    {"done": "false", "interrupted": "true", "duration_s": "60.0",
                                     "end_reason": "interrupted"},
                                    None])
def test_coverage_after_a_session_cut_short_is_empty_not_carried_forward(tmp_path, result):
    """Only a session that ended done stands for the time after its end; one cut by its
    length, by Ctrl-C, or a log without a result record says nothing about it."""
    p = _hand_log(tmp_path / "cut.mcap", {15.0: 200, 30.0: 500, 60.0: 960}, result=result)
    out = tmp_path / "rep"
    out.mkdir()
    summary, _ = write_report([evaluate_log(p)], out, map_images=False, include_incomplete=True)
    import pyarrow.parquet as pq
    row = pq.read_table(out / "sessions.parquet").to_pylist()[0]
    assert row["coverage_rel_60"] == pytest.approx(0.96)
    assert row["coverage_rel_75"] is None and row["coverage_rel_240"] is None
    assert row["coverage_rel_end"] == pytest.approx(0.96)
    assert summary["orient"]["coverage_rel_small"]["240"] is None
    assert summary["orient"]["coverage_rel_small"]["60"] == pytest.approx(0.96)


def test_bumps_are_runs_of_blocked_forward_ticks_counted_by_hand(tmp_path):
    from replay.log import Pose, Twist
    from replay.geometry import se2_to_matrix
    # ticks 0.1 s apart at 0.25 m/s: 2.5 cm a tick when free
    cmd = [0.25, 0.25, 0.25, 0.25, 0.0, 0.25, 0.25, 0.25, 0.25, 0.25, 0.0]
    adv = [0.025, 0.0, 0.01, 0.025, 0.0, 0.0, 0.0, 0.025, 0.0, 0.025]   # advance over each interval
    p = _hand_log(tmp_path / "b.mcap", {0.0: 10})
    with LogWriter(tmp_path / "c.mcap") as log:   # the same session with the drive recorded
        log.add_metadata("session", {"scene": "bench31/03", "variant": "bump", "mode": "rgbd", "seed": "0"})
        log.add_metadata("scene", {"spec": json.dumps({"id": "bench31/03", "area_m2": 32.0})})
        log.write("/tf_static", [Transform("world", "map", np.eye(4))], 0)
        log.write("/ground_truth/map", _grid(1000, occupied=100), 0, frame_id="world")
        x = 0.0
        for k, v in enumerate(cmd):
            ns = k * 100_000_000
            log.write("/cmd_vel", Twist(v, 0.0), ns)
            log.write("/slam/status", SlamStatus(state=1), ns)
            if k == 0:
                log.write("/slam/map", _grid(10), ns)
            log.write("/ground_truth/pose", Pose(se2_to_matrix(x, 0.0, 0.0), "world"), ns)
            x += adv[k] if k < len(adv) else 0.0
    # blocked: ticks 1, 2 (one bump), 5, 6 (another), 8 (a third); tick 4 commanded nothing
    assert evaluate_log(tmp_path / "c.mcap").bumps == 3
    assert evaluate_log(p).bumps is None          # no /cmd_vel: not known, not zero


def test_blocked_ticks_from_a_drive_into_a_wall_match_the_simulators_count():
    # the simulator counts the forward steps a contact stopped; the metric sees only the
    # commanded speed and the true poses
    from recorder.agent.actions import Action
    from recorder.sim import World, generate_apartment
    from replay.camera import PinholeCamera
    from replay.metrics.session import blocked_ticks

    spec = generate_apartment(1, 40.0)
    with World(spec, PinholeCamera.from_hfov(32, 24, 90.0)) as w:
        acts = [Action.FORWARD] * 60 + [Action.LEFT] * 6 + [Action.FORWARD] * 30
        t, xy, fwd = [], [], []
        for k, a in enumerate(acts + [Action.STAY]):
            t.append(k * 100_000_000)
            xy.append(w.pose[:2])
            fwd.append(0.25 if a == Action.FORWARD else 0.0)
            if k < len(acts):
                w.step(a)
        assert w.bumps > 0
        assert int(blocked_ticks(np.array(t), np.array(xy), np.array(fwd)).sum()) == w.bumps


def test_finished_and_finish_time_on_a_constructed_series():
    m = SessionMetrics(path="x", scene="s", variant="base", mode="rgbd", seed=0, label="base", area_m2=40,
                       size="small", duration_s=240, gt_known_m2=10.0, times_s=[1.0, 2.0, 3.0, 4.0],
                       coverage_abs_m2=[5, 9.4, 9.5, 9.9], coverage_rel=[0.5, 0.94, 0.95, 0.99])
    assert m.finished and m.finish_time_s == 3.0
    m.coverage_rel = [0.5, 0.94, 0.949]
    m.times_s = m.times_s[:3]
    assert not m.finished and m.finish_time_s is None


def test_summary_counts_losses_finished_and_finish_time_per_run():
    def row(scene, variant, seed, finished, t, losses, size="small"):
        r = {"scene": scene, "variant": variant, "label": variant, "mode": "rgbd", "seed": seed, "size": size,
             "finished": finished, "finish_time_s": t if finished else None, "duration_s": 240.0,
             "losses": losses, "map_iou": None, "coverage_aligned": None}
        for cp in (15, 30, 45, 60, 75, 90, 120, 150, 180, 210, 240):
            r[f"coverage_rel_{cp}"] = 0.5
            r[f"coverage_abs_{cp}"] = 10.0
        return r
    rows = [row("a", "base", 0, True, 100, 2), row("b", "base", 0, False, None, 3),
            row("a", "base", 1, True, 120, 1), row("b", "base", 1, True, 200, 0)]
    s = summarize(rows)["base"]
    assert s["losses"] == pytest.approx((5 + 1) / 2)      # per run over the scene set, mean over repeats
    assert s["finished"] == pytest.approx((1 + 2) / 2)
    assert s["finish_time_s"] == pytest.approx((100 + 240 + 120 + 200) / 4)
    assert s["n_scenes"] == 2 and s["n_repeats"] == 2
    # a scene run more often than another (seed 0 on every scene, more seeds on some): each
    # scene's mean over its own repeats, summed; not divided by the largest repeat count
    rows += [row("a", "base", 2, False, None, 4), row("c", "base", 0, True, 50, 1)]
    s = summarize(rows)["base"]
    assert s["finished"] == pytest.approx(2 / 3 + 1 / 2 + 1)
    assert s["losses"] == pytest.approx((2 + 1 + 4) / 3 + (3 + 0) / 2 + 1)
    assert s["n_scenes"] == 3


def test_a_report_is_produced_for_logs_of_two_variants(tmp_path):
    logs = [_hand_log(tmp_path / f"{v}{s}.mcap", {15.0: 300 + 100 * i, 90.0: 900 + 60 * i}, variant=v, seed=s,
                      losses_at={50.0: 2 - i})
            for i, v in enumerate(("base", "orient")) for s in (0, 1)]
    out = tmp_path / "report"
    out.mkdir()
    summary, warnings = write_report([evaluate_log(p) for p in logs], out, compare=True)
    assert warnings == []
    assert list(summary) == ["base", "orient"]
    assert summary["base"]["finished"] == 0.0 and summary["orient"]["finished"] == 1.0
    assert summary["orient"]["finish_time_s"] == pytest.approx(90.0)
    assert summary["base"]["losses"] == 2.0 and summary["orient"]["losses"] == 1.0
    for name in ("sessions.parquet", "summary.json", "table.md", "report.md", "compare.md",
                 "coverage_small.png", "coverage_gains_small.png"):
        assert (out / name).stat().st_size > 0, name
    text = (out / "report.md").read_text()
    assert "| Base version (explore_lite) | 2.0 | 0 of 1 |" in text
    assert "| Orientation coef | 1.0 | 1 of 1 | 90 |" in text


def _tree_bytes(root) -> dict:
    return {p.relative_to(root).as_posix(): p.read_bytes() for p in sorted(root.rglob("*")) if p.is_file()}


@pytest.fixture
def split_reports(tmp_path):
    """Hand-built logs of two variants on two scenes, seeds 0–2; reports of all of them at once,
    of seed 0 alone and of seeds 1–2 (repeats recorded apart, on other machines or days)."""
    from replay.cli import main

    logs = {}
    for i, v in enumerate(("base", "orient")):
        for sc, area in (("bench31/03", 32.0), ("bench31/20", 90.0)):
            for s in (0, 1, 2):
                d = tmp_path / f"logs_s{s}"
                d.mkdir(exist_ok=True)
                logs[(v, sc, s)] = _hand_log(d / f"{v}_{sc[-2:]}_s{s}.mcap",
                                             {15.0: 300 + 100 * i + 20 * s, 90.0: 880 + 40 * i + 15 * s},
                                             variant=v, seed=s, scene=sc, area=area, losses_at={50.0: s + 1 - i})
    reports = {}
    for name, folders in (("all", ["logs_s0", "logs_s1", "logs_s2"]), ("s0", ["logs_s0"]),
                          ("s12", ["logs_s1", "logs_s2"])):
        reports[name] = tmp_path / f"report_{name}"
        assert main(["eval", *(str(tmp_path / f) for f in folders), "-o", str(reports[name]), "--no-maps",
                     "-q"]) == 0
    return tmp_path, reports


def test_merged_reports_of_repeats_recorded_apart_equal_one_eval_of_all_their_logs(split_reports, capsys):
    from replay.cli import main

    tmp_path, r = split_reports
    before = {k: _tree_bytes(v) for k, v in r.items()}
    out = tmp_path / "merged"
    assert main(["merge", str(r["s0"]), str(r["s12"]), "-o", str(out)]) == 0
    for name in ("summary.json", "effects.json", "table.md"):
        assert (out / name).read_bytes() == (r["all"] / name).read_bytes(), name
    import pyarrow.parquet as pq
    merged = pq.read_table(out / "sessions.parquet").to_pylist()
    whole = pq.read_table(r["all"] / "sessions.parquet").to_pylist()
    assert len(merged) == len(whole) == 12
    assert [dict(m, path=None) for m in merged] == [dict(w, path=None) for w in whole]
    assert {m["path"].split("/")[0] for m in merged} == {"report_s0", "report_s12"}
    assert "report_s0" in (out / "report.md").read_text()
    # the same session in two reports with the same results (one log evaluated twice) counts once
    capsys.readouterr()
    out2 = tmp_path / "merged2"
    assert main(["merge", str(r["all"]), str(r["s0"]), "-o", str(out2)]) == 0
    assert "counted once" in capsys.readouterr().err
    assert (out2 / "summary.json").read_bytes() == (r["all"] / "summary.json").read_bytes()
    assert {k: _tree_bytes(v) for k, v in r.items()} == before   # no input changed


def test_merge_refuses_one_session_with_two_results_and_bad_reports_in_one_line(split_reports, capsys):
    from replay.cli import main

    tmp_path, r = split_reports
    other = tmp_path / "logs_other"
    other.mkdir()
    _hand_log(other / "base_03_s0.mcap", {15.0: 100, 90.0: 400}, variant="base", seed=0, scene="bench31/03")
    assert main(["eval", str(other), "-o", str(tmp_path / "report_other"), "--no-maps", "-q"]) == 0
    torn = tmp_path / "report_torn"
    torn.mkdir()
    (torn / "sessions.parquet").write_bytes((r["s0"] / "sessions.parquet").read_bytes()[:200])
    capsys.readouterr()
    for bad, says in ((tmp_path / "report_other", "with different losses, coverage_abs_15"), (torn, "cannot read"),
                      (tmp_path / "logs_s1", "no sessions.parquet"), (tmp_path / "nothing", "no such report")):
        out = tmp_path / "merged"
        assert main(["merge", str(r["s0"]), str(bad), "-o", str(out)]) == 2, bad
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and says in err[0], err
        assert not out.exists()
    # an existing report is replaced only with --force, and an input never
    assert main(["merge", str(r["s0"]), str(r["s12"]), "-o", str(r["all"])]) == 2
    assert main(["merge", str(r["s0"]), str(r["s12"]), "-o", str(r["s0"]), "--force"]) == 2
    assert (r["s0"] / "sessions.parquet").read_bytes()[:4] == b"PAR1"


def test_the_results_page_reports_effects_with_intervals_and_keeps_oracle_rows_apart(split_reports):
    """tools/paper_experiment.py's page over a merged report: SLAM rows of two variants and
    oracle rows of one; the oracle sessions (all finished) never enter the ablation's table."""
    import argparse

    import paper_experiment
    from replay.cli import main

    tmp_path, r = split_reports
    d = tmp_path / "logs_oracle"
    d.mkdir()
    for sc, area in (("bench31/03", 32.0), ("bench31/20", 90.0)):
        _hand_log(d / f"oracle_{sc[-2:]}.mcap", {15.0: 990, 90.0: 1000}, variant="orient", scene=sc, area=area,
                  localisation="oracle", result={"done": "true", "duration_s": "90.0", "end_reason": "explored"})
    assert main(["eval", str(d), "-o", str(tmp_path / "report_oracle"), "--no-maps", "-q"]) == 0
    merged = tmp_path / "merged"
    assert main(["merge", str(r["s0"]), str(r["s12"]), str(tmp_path / "report_oracle"), "-o", str(merged)]) == 0
    args = argparse.Namespace(scenes="03,20", repeats=1, seed=2, duration=240.0, jobs=2, mono_ckpt=None,
                              depth_results="none", depth_data="none", output="runs/paper",
                              add_reports="r_s0,r_s12", skip_runs=False)
    paper_experiment.write_results(merged, tmp_path / "docs", args, tmp_path / "none.json")
    page = (tmp_path / "docs" / "results.md").read_text()
    summary = json.loads((r["all"] / "summary.json").read_text())
    # Table 1 is the SLAM sessions' (orient reaches 95 % in some of them), not moved by the
    # oracle rows, which all finished, 15 s in
    fin = summary["orient"]["finished"]
    assert f"| Orientation coef | {summary['orient']['losses']:.1f} | 10.4 | {fin:.2f} of 2 |" in page
    assert 0 < fin < 2
    assert "| Orientation coef, oracle pose | 2 | 1 | 100.0 % | 100.0 % | 2.00 of 2 | 15 | 0.0 |" in page
    assert f"| Orientation coef, SLAM | 6 | 3 | – | – | {fin:.2f} of 2 |" in page
    assert "base → orient" in page and "[" in page.split("base → orient")[1].splitlines()[0]
    assert "--seed 2" in page and "--add-reports r_s0,r_s12" in page
    assert "not the same code" not in page      # one revision made every log here
    # oracle sessions recorded by other code than the SLAM ablation's: the page says whose rows are whose
    import pyarrow as pa
    import pyarrow.parquet as pq
    t = pq.read_table(merged / "sessions.parquet")
    slam_rev, other = "a" * 40, "f" * 40      # hand-made logs record no revision
    revs = [other if loc == "oracle" else slam_rev for loc in t.column("localisation").to_pylist()]
    pq.write_table(t.set_column(t.schema.get_field_index("revision"), "revision", pa.array(revs)),
                   merged / "sessions.parquet")
    paper_experiment.write_results(merged, tmp_path / "docs", args, tmp_path / "none.json")
    page = (tmp_path / "docs" / "results.md").read_text()
    assert f"(the SLAM ablation's at `{slam_rev}`)" in page
    assert f"Oracle sessions recorded at `{other}`." in page
    assert f"The SLAM rows beside them are the ablation's, recorded at `{slam_rev}`: not the same code" in page


def test_the_results_page_can_be_made_from_earlier_reports_alone(split_reports, monkeypatch, capsys):
    """tools/paper_experiment.py --skip-runs with no logs of its own (theirs not kept): the page
    is the merge of the --add-reports, its command says --skip-runs; without a report to make it
    from, one error line and nothing written."""
    import paper_experiment

    tmp_path, r = split_reports
    docs = tmp_path / "docs"
    argv = ["paper_experiment.py", "--skip-runs", "--repeats", "3", "-o", str(tmp_path / "page"),
            "--add-reports", f"{r['s0']},{r['s12']}", "--docs", str(docs)]
    monkeypatch.setattr("sys.argv", argv)
    assert paper_experiment.main() == 0
    page = (docs / "results.md").read_text()
    summary = json.loads((r["all"] / "summary.json").read_text())
    fin = summary["orient"]["finished"]
    assert f"| Orientation coef | {summary['orient']['losses']:.1f} | 10.4 | {fin:.2f} of 2 |" in page
    assert "paper_experiment.py --skip-runs --scenes all --repeats 3" in page
    assert not (tmp_path / "page" / "rgbd").exists()     # nothing recorded
    before = page
    monkeypatch.setattr("sys.argv", argv[:6] + ["--docs", str(docs)])
    with pytest.raises(SystemExit) as e:
        paper_experiment.main()
    assert "holds no logs and no --add-reports" in str(e.value)
    monkeypatch.setattr("sys.argv", argv[:6] + ["--add-reports", str(tmp_path / "nothing"), "--docs", str(docs),
                                                "-o", str(tmp_path / "page2")])
    with pytest.raises(SystemExit) as e:
        paper_experiment.main()
    assert "nothing: no report there" in str(e.value) and not (tmp_path / "page2").exists()
    assert (docs / "results.md").read_text() == before
