"""tools/: the benchmarks' shared helper (tools/benchkit.py) and the rules every tool keeps."""

from __future__ import annotations

import ast
import json
import subprocess
import sys
from pathlib import Path

import pytest

import benchkit

TOOLS = Path(__file__).resolve().parents[1] / "tools"


def test_print_json_is_one_line_rounded_in_the_order_asked(capsys):
    benchkit.print_json({"b": 1.23456, "a": {"x": [1, 2]}, "n": 3, "ok": True, "s": "x\ny"}, ndigits=2)
    benchkit.print_json({"b": 1, "a": 2}, sort_keys=True)
    lines = capsys.readouterr().out.splitlines()
    assert len(lines) == 2
    assert json.loads(lines[0]) == {"b": 1.23, "a": {"x": [1, 2]}, "n": 3, "ok": True, "s": "x\ny"}
    assert list(json.loads(lines[0])) == ["b", "a", "n", "ok", "s"]
    assert lines[1] == '{"a": 2, "b": 1}'
    assert benchkit.last_json("a table\n" + lines[1] + "\n") == {"a": 2, "b": 1}


def test_run_measured_gives_the_childs_output_and_peak_rss():
    code = "import sys; b = bytearray(200 * 2**20); b[::4096] = b'x' * len(b[::4096]); print('done')"
    out, rss_mb = benchkit.run_measured([sys.executable, "-c", code])
    assert out == "done\n"
    assert 200 < rss_mb < 2000
    with pytest.raises(subprocess.CalledProcessError) as err:
        benchkit.run_measured([sys.executable, "-c", "import sys; sys.exit('no')"])
    assert err.value.returncode == 1 and "no" in err.value.stderr


def test_stopwatch_times_its_block_and_runs_on_without_one():
    with benchkit.Stopwatch() as sw:
        sum(range(1000))
    first = sw.seconds
    assert 0 < first == sw.seconds  # stopped at the end of the block
    total = benchkit.Stopwatch()
    assert 0 <= total.seconds <= total.seconds
    assert benchkit.timed(sum, [1, 2])[0] == 3


def _tool_sources() -> list[tuple[str, ast.Module]]:
    return [(p.name, ast.parse(p.read_text(encoding="utf-8"))) for p in sorted(TOOLS.glob("*.py"))]


def test_no_tool_edits_sys_path_or_reaches_into_private_names():
    found = []
    for name, tree in _tool_sources():
        for node in ast.walk(tree):
            if isinstance(node, ast.Attribute) and node.attr == "path" and ast.unparse(node.value) == "sys":
                found.append(f"{name}:{node.lineno}: sys.path")
            elif isinstance(node, ast.Constant) and isinstance(node.value, str) and (
                    "sys.path.insert" in node.value or "sys.path.append" in node.value):
                found.append(f"{name}:{node.lineno}: sys.path edited in a code string")
            elif isinstance(node, ast.ImportFrom) and (node.module or "").split(".")[0] in ("replay", "recorder"):
                found += [f"{name}:{node.lineno}: imports {a.name}" for a in node.names if a.name.startswith("_")]
            elif (isinstance(node, ast.Attribute) and node.attr.startswith("_") and not node.attr.startswith("__")
                  and ast.unparse(node.value) != "self"):
                found.append(f"{name}:{node.lineno}: {ast.unparse(node)}")
    assert not found, "\n".join(found)


def test_a_benchmark_prints_its_figures_as_one_json_line_last():
    r = subprocess.run([sys.executable, str(TOOLS / "bench_plan.py"), "--maps", "2", "--queries", "1", "--no-exact",
                        "--json"], capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    figures = benchkit.last_json(r.stdout)
    assert {"theta_over_astar", "plan_ms", "plan_with_field_ms", "map_prep_ms", "frontier_ms"} <= set(figures)
    assert figures["maps"] == 2


def test_a_planning_map_forgets_one_field_when_asked():
    """bench_plan times a distance field itself: PlanningMap.forget_field drops the cached one."""
    import numpy as np

    from recorder.agent.planner import PlanningMap
    from replay.grid import FREE, OccupancyGrid

    pm = PlanningMap(OccupancyGrid(np.full((20, 20), FREE, np.int8), 0.1, (0.0, 0.0)))
    root = pm.index_of(1.0, 1.0)
    f = pm.field(root, 0.98)
    assert pm.field(root, 0.98) is f
    pm.forget_field(root, 1.0)          # another weight's field: this one stays
    assert pm.field(root, 0.98) is f
    pm.forget_field(root, 0.98)
    g = pm.field(root, 0.98)
    assert g is not f and g == f


def test_the_large_flat_benchmark_records_again_a_cached_log_of_another_configuration(tmp_path, monkeypatch,
                                                                                      capsys):
    # a cached log recorded before a default changed is another experiment: its trajectory and its
    # true-pose map (the IoU's reference) are not what the benchmark's fixed recording gives now
    import shutil

    import bench_slam_large as bsl
    from recorder.sweep import make_jobs, run_sweep
    monkeypatch.setattr(bsl, "RECORDING_DURATION", 2.0)
    scene = "bench31/19"
    calls: list[list[str]] = []

    def record(argv, **kw):
        calls.append(list(argv))
        return subprocess.CompletedProcess(argv, 0, "", "")
    for name, extra in (("same", []), ("other", ["planner.clearance=0.08"])):
        jobs = make_jobs([scene], ["orient"], 1, duration=2.0, overrides=[*bsl.RECORDING_OVERRIDES, *extra])
        assert run_sweep(jobs, tmp_path / name, progress=False).count("done") == 1
    # only the benchmark's own re-recording is faked, after the real sweeps above (subprocess.run
    # is one function: patched before them, the sweep's revision check read a fake git, and the
    # test passed only when an earlier test had cached the real revision)
    monkeypatch.setattr(bsl.subprocess, "run", record)
    cache = tmp_path / "cache"
    cache.mkdir()
    cached = cache / f"bench31-19_{bsl.RECORDING_NAME}.mcap"
    shutil.copy(tmp_path / "same" / jobs[0].name, cached)
    assert bsl.cached_log(cache, scene) == (cached, []) and calls == []
    shutil.copy(tmp_path / "other" / jobs[0].name, cached)
    # --keep-logs: replayed as it is, and the result lists the keys it differs in
    assert bsl.cached_log(cache, scene, keep=True) == (cached, ["planner.clearance"]) and calls == []
    assert "replayed as it is" in capsys.readouterr().err
    assert bsl.cached_log(cache, scene) == (cached, [])
    assert len(calls) == 1 and "--force" in calls[0] and str(cached) in calls[0]
    assert "another configuration (planner.clearance)" in capsys.readouterr().err
    cached.unlink()   # a missing log is recorded, as before
    bsl.cached_log(cache, scene)
    assert len(calls) == 2


def test_a_kept_log_of_the_large_flat_benchmark_replays_today_s_slam_defaults():
    # --keep-logs replays a log recorded with other SLAM values; the SLAM under test must still be
    # this code's defaults (then --set), or one flat of the table runs another configuration
    import bench_slam_large as bsl
    from replay.config import apply_overrides
    from replay.slam.config import SlamConfig

    other = apply_overrides(SlamConfig(), ["RGBD/LoopConsistencyReverse=each", "Odom/Iterations=[5, 5]",
                                           "Odom/PlanarFallback=0"])
    keys = ["slam.RGBD/LoopConsistencyReverse", "slam.Odom/Iterations", "slam.Odom/PlanarFallback",
            "planner.clearance", "slam.No/SuchKey"]
    assert apply_overrides(other, bsl.current_slam(keys)) == SlamConfig()
