"""Sweeps: naming, resuming, retries, atomic logs, and the Ray backend running the same jobs."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

from recorder.sweep import Job, is_complete, make_jobs, run_job, run_sweep

SCENES = ["bench31/01", "bench31/03"]


def test_job_names_encode_scene_variant_mode_repeat_and_seed():
    jobs = make_jobs(SCENES, ["base", "orient"], 2, duration=3, seed0=10)
    assert len(jobs) == 8
    assert jobs[0].name == "bench31-01_base_rgbd_r0_s10.mcap"
    assert jobs[-1].name == "bench31-03_orient_rgbd_r1_s11.mcap"
    assert len({j.name for j in jobs}) == 8


def test_a_sweep_writes_a_manifest_and_one_complete_log_per_job_then_resumes(tmp_path):
    jobs = make_jobs(SCENES, ["orient"], 1, duration=2)
    res = run_sweep(jobs, tmp_path, workers=2, progress=False)
    assert res.count("done") == 2
    manifest = json.loads((tmp_path / "manifest.json").read_text())
    assert [j["name"] for j in manifest["jobs"]] == [j.name for j in jobs]
    assert all(is_complete(tmp_path / j.name) for j in jobs)
    # a torn log (a crash mid-write) is redone; a complete one is skipped
    torn = tmp_path / jobs[1].name
    data = torn.read_bytes()
    torn.write_bytes(data[: len(data) // 2])
    res = run_sweep(jobs, tmp_path, workers=1, progress=False)
    assert [r.status for r in res.results] == ["skipped", "done"]
    assert is_complete(torn)
    assert not list(tmp_path.glob(".*partial*"))


def test_a_hanging_job_is_retried_a_bounded_number_of_times_and_the_sweep_goes_on(tmp_path):
    ok = Job("bench31/01", "orient", "rgbd", 0, 0, 1.0)
    hang = Job("bench31/03", "orient", "rgbd", 0, 0, 600.0)
    r = run_job(hang, str(tmp_path), retries=1, timeout_s=2.0)
    assert r.status == "failed" and r.attempts == 2 and "timed out" in r.error
    assert not (tmp_path / hang.name).exists() and not list(tmp_path.glob(".*partial*"))
    assert run_job(ok, str(tmp_path), retries=1).status == "done"


def test_a_job_run_by_other_code_than_the_sweep_started_with_keeps_no_log(tmp_path, monkeypatch):
    """Each session is a fresh process that imports the checkout as it is then: a commit or an
    edit during a sweep would record the rest of it with other code under the same labels."""
    from replay.log.metadata import code_revision
    now = code_revision()
    if now is None:
        pytest.skip("not run from a git checkout: logs name no revision")
    job = Job("bench31/01", "orient", "rgbd", 0, 0, 1.0)
    started = "0" * 40      # the revision a sweep started at, before the checkout moved on
    r = run_job(job, str(tmp_path), retries=0, revision=started)
    assert r.status == "failed" and r.attempts == 0 and "changed under the sweep" in r.error
    assert started in r.error and now in r.error
    # a session that started before the change and recorded the new code is not kept either
    monkeypatch.setattr("replay.log.metadata.code_revision", lambda: started)
    r = run_job(job, str(tmp_path), retries=0, revision=started)
    assert r.status == "failed" and r.attempts == 1 and f"this session ran at {now}" in r.error
    assert not (tmp_path / job.name).exists() and not list(tmp_path.glob(".*partial*"))
    # at the same revision the job is done as always
    monkeypatch.undo()
    assert run_job(job, str(tmp_path), retries=0, revision=now).status == "done"


def test_sweep_cli_summarises_and_rejects_bad_input(tmp_path, capsys):
    from recorder.cli import main
    cli = [sys.executable, "-m", "recorder.cli", "sweep", "-q"]
    r = subprocess.run(cli + ["--suite", "bench31", "--scenes", "01", "--variants", "orient", "--duration", "1",
                              "-o", str(tmp_path / "s")], capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    assert "1 job: 1 done, 0 skipped, 0 failed" in r.stdout
    # the refusals, through the same entry point in this process (a console script's start costs seconds)
    for bad, needle in ((["--suite", "nosuch"], "unknown suite"), (["--suite", "bench31", "--variants", "x"],
                                                                  "unknown variant"),
                        (["--suite", "bench31", "--repeats", "0"], "at least 1")):
        try:
            rc = main(["sweep", "-q", *bad, "-o", str(tmp_path / "t")])
        except SystemExit as e:   # argparse's usage errors
            rc = e.code
        err = capsys.readouterr().err
        assert rc == 2 and needle in err and len(err.strip().splitlines()) == 1, err
        assert not (tmp_path / "t").exists()


@pytest.mark.slow
def test_the_ray_backend_runs_the_same_jobs(tmp_path):
    pytest.importorskip("ray")
    import os
    os.environ["RAY_USAGE_STATS_ENABLED"] = "0"
    jobs = make_jobs(["bench31/01"], ["base", "orient"], 1, duration=1)
    res = run_sweep(jobs, tmp_path, workers=2, backend="ray", progress=False)
    assert res.count("done") == 2
    local = tmp_path / "local"
    run_sweep(jobs, local, workers=1, progress=False)
    for j in jobs:  # the same job function gives the same bytes on either backend
        assert (tmp_path / j.name).read_bytes() == (local / j.name).read_bytes()


def test_a_sweep_does_not_resume_over_logs_of_another_configuration(tmp_path):
    # a log under a job's name, recorded with another configuration (as by the code before a key
    # was added): eval would report it as another experiment, so the sweep says so up front
    from recorder.sweep import SweepError
    other = make_jobs(SCENES[:1], ["orient"], 1, duration=2, overrides=["planner.clearance=0.08"])
    assert run_sweep(other, tmp_path / "other", progress=False).count("done") == 1
    jobs = make_jobs(SCENES[:1], ["orient"], 1, duration=2)
    (tmp_path / "sweep").mkdir()
    (tmp_path / "other" / other[0].name).rename(tmp_path / "sweep" / jobs[0].name)
    log = tmp_path / "sweep" / jobs[0].name
    before = log.read_bytes()
    with pytest.raises(SweepError, match=r"1 of its complete logs .* \(planner.clearance differs\)"):
        run_sweep(jobs, tmp_path / "sweep", progress=False)
    assert log.read_bytes() == before and not (tmp_path / "sweep" / "manifest.json").exists()
    res = run_sweep(jobs, tmp_path / "sweep", progress=False, allow_mixed=True)
    assert [r.status for r in res.results] == ["skipped"] and log.read_bytes() == before
    # logs of this very configuration resume as before
    assert [r.status for r in run_sweep(other, tmp_path / "other2", progress=False).results] == ["done"]
    assert [r.status for r in run_sweep(other, tmp_path / "other2", progress=False).results] == ["skipped"]


def test_an_output_folder_of_an_incompatible_sweep_is_refused(tmp_path):
    from recorder.sweep import SweepError, write_manifest
    jobs = make_jobs(SCENES, ["orient"], 1, duration=2)
    write_manifest(tmp_path, jobs, "bench31")
    with pytest.raises(SweepError, match="other settings"):
        write_manifest(tmp_path, make_jobs(SCENES, ["orient"], 1, duration=3), "bench31")
    with pytest.raises(SweepError, match="other settings"):
        write_manifest(tmp_path, make_jobs(SCENES, ["orient"], 1, duration=2, overrides=["camera.width=320"]),
                       "bench31")
    with pytest.raises(SweepError, match="suite 'bench31'"):
        write_manifest(tmp_path, jobs, "train")
    # the same settings extend the sweep: more variants join the manifest
    merged = write_manifest(tmp_path, make_jobs(SCENES, ["base"], 1, duration=2), "bench31")
    assert len(merged) == 4


@pytest.mark.slow
def test_a_job_killed_mid_run_is_redone_and_finished_logs_are_untouched(tmp_path):
    import os
    import signal
    import time
    jobs = make_jobs(SCENES, ["orient"], 1, duration=2)
    run_sweep(jobs[:1], tmp_path, progress=False)
    done_log = tmp_path / jobs[0].name
    before = (done_log.stat().st_mtime_ns, done_log.read_bytes())
    # a sweep killed while its second job is recording
    proc = subprocess.Popen([sys.executable, "-m", "recorder.cli", "sweep", "--scenes", ",".join(SCENES),
                             "--variants", "orient", "--duration", "2", "-q", "-o", str(tmp_path)],
                            start_new_session=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    partial = tmp_path / f".{jobs[1].name}.partial"
    t0 = time.monotonic()
    while not partial.exists() and time.monotonic() - t0 < 60:
        time.sleep(0.05)
    os.killpg(proc.pid, signal.SIGKILL)
    proc.wait()
    assert not (tmp_path / jobs[1].name).exists()
    res = run_sweep(jobs, tmp_path, progress=False)
    assert [r.status for r in res.results] == ["skipped", "done"]
    assert (done_log.stat().st_mtime_ns, done_log.read_bytes()) == before
    assert is_complete(tmp_path / jobs[1].name)
