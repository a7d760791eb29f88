"""``vslam-replay import``: bags and TUM folders in, logs that every replay command reads out."""

from __future__ import annotations

import json
import random
from pathlib import Path

import cv2
import numpy as np
import pytest

from bag_samples import (BagWriter, camera_of, compressed_depth_inverse, compressed_depth_png, depth_mm,
                         frames_of)
from replay.cli import main
from replay.log import LogReader

RGB, DEPTH, GT = "/camera/color/image_raw", "/camera/depth/image_raw", "/ground_truth/pose"


def _read(log: Path) -> dict[int, dict[str, object]]:
    out: dict[int, dict[str, object]] = {}
    with LogReader(log) as r:
        for m in r.messages([RGB, DEPTH, GT]):
            out.setdefault(m.log_time_ns, {})[m.topic] = m.value
    return out


def _import(capsys, *args: str) -> tuple[int, str, str]:
    code = main(["import", *map(str, args), "-q"])
    cap = capsys.readouterr()
    return code, cap.out, cap.err


# --- round trips through the formats other tools write ------------------------------

@pytest.mark.parametrize("to,storage", [("ros1", None), ("ros2", "sqlite3"), ("ros2", "mcap")])
def test_a_log_exported_to_a_bag_imports_back_to_the_same_frames(recorded_log, tmp_path, capsys, to, storage):
    bag = tmp_path / ("s.bag" if to == "ros1" else "s_bag")
    args = ["export", str(recorded_log), "--to", to, "-o", str(bag)] + (["--storage", storage] if storage else [])
    assert main(args) == 0
    out = tmp_path / "back.mcap"
    code, text, err = _import(capsys, bag, "-o", out)
    assert code == 0, err
    assert "picked colour: /camera/color/image_raw" in text
    a, b = _read(recorded_log), _read(out)
    assert sorted(a) == sorted(b) and len(a) > 50
    for t in a:
        assert np.array_equal(a[t][RGB], b[t][RGB])
        assert b[t][DEPTH].dtype == a[t][DEPTH].dtype
        assert np.array_equal(a[t][DEPTH], b[t][DEPTH], equal_nan=True)
        assert np.abs(a[t][GT].matrix - b[t][GT].matrix).max() < 1e-9
    with LogReader(out) as r:
        meta = r.metadata()
        assert r.camera() == camera_of(recorded_log)
        assert [tf.child for tf in r.first("/tf_static")] == ["camera_color_optical_frame", "map"]
    assert meta["source"]["format"] == ("ros1-bag" if to == "ros1" else "ros2-bag")
    assert meta["source"]["unpaired_rgb"] == "0" and meta["source"]["frames"] == str(len(a))


def test_a_log_exported_to_tum_imports_back_within_the_png_depth_scale(recorded_log, tmp_path, capsys):
    folder = tmp_path / "tum"
    assert main(["export", str(recorded_log), "--to", "tum", "-o", str(folder)]) == 0
    out = tmp_path / "back.mcap"
    code, _, err = _import(capsys, folder, "-o", out)
    assert code == 0, err
    a, b = _read(recorded_log), _read(out)
    assert sorted(a) == sorted(b)
    for t in a:
        assert np.array_equal(a[t][RGB], b[t][RGB])
        da = np.nan_to_num(a[t][DEPTH], nan=0.0)
        da = np.where(da * 5000 > 65535, 0, da)   # beyond the PNG's range: no depth in TUM
        assert np.abs(da - b[t][DEPTH]).max() <= 0.0001 + 1e-6   # half of TUM's 0.2 mm step
        assert np.abs(a[t][GT].matrix - b[t][GT].matrix).max() < 1e-6
    with LogReader(out) as r:
        cam, ref = r.camera(), camera_of(recorded_log)
        assert (cam.width, cam.height) == (ref.width, ref.height)
        assert np.allclose([cam.fx, cam.fy, cam.cx, cam.cy], [ref.fx, ref.fy, ref.cx, ref.cy], atol=1e-6)
        static = {tf.child: tf.matrix for tf in r.first("/tf_static")}
    with LogReader(recorded_log) as r:
        ref_static = {tf.child: tf.matrix for tf in r.first("/tf_static")}
    for child in ("camera_color_optical_frame", "map"):
        assert np.abs(static[child] - ref_static[child]).max() < 1e-6


# --- bags as camera drivers write them ----------------------------------------------

def _write_driver_bag(path: Path, kind: str, frames, cam, *, color: str, depth: str, gt: str = "pose",
                      depth_period_ns: int | None = None, jitter_ns: int = 0, seed: int = 0) -> None:
    rng = random.Random(seed)
    with BagWriter(path, kind) as w:
        for t, rgb, d, M in frames:
            tc = t + (rng.randint(-jitter_ns, jitter_ns) if jitter_ns else 0)
            if color == "bgr8":
                w.image("/camera/color/image_raw", tc, rgb[:, :, ::-1], "bgr8")
            else:
                ok, jpg = cv2.imencode(".jpg", rgb[:, :, ::-1], [cv2.IMWRITE_JPEG_QUALITY, 95])
                w.compressed("/camera/color/image_raw/compressed", tc, jpg.tobytes(), "rgb8; jpeg compressed bgr8")
            w.camera_info("/camera/color/camera_info", tc, cam)
            if depth_period_ns is None:
                td_list = [t + (rng.randint(-jitter_ns, jitter_ns) if jitter_ns else 0)]
            else:
                td_list = []
            for td in td_list:
                if depth == "16UC1":
                    w.image("/camera/aligned_depth_to_color/image_raw", td, depth_mm(d), "16UC1")
                elif depth == "compressedDepth":
                    w.compressed("/camera/aligned_depth_to_color/image_raw/compressedDepth", td,
                                 compressed_depth_png(depth_mm(d)), "16UC1; compressedDepth png")
                else:
                    w.compressed("/camera/aligned_depth_to_color/image_raw/compressedDepth", td,
                                 compressed_depth_inverse(d), "32FC1; compressedDepth png")
            if gt == "pose":
                w.pose("/mocap/pose", t, M)
            elif gt == "tf":
                w.tf("/tf", t, [(M, "odom_gt", "robot")])


def test_a_driver_bag_with_bgr8_and_16uc1_imports_with_topics_found(recorded_log, tmp_path, capsys):
    frames, cam = frames_of(recorded_log, 30), camera_of(recorded_log)
    bag = tmp_path / "driver.bag"
    _write_driver_bag(bag, "ros1", frames, cam, color="bgr8", depth="16UC1")
    out = tmp_path / "d.mcap"
    code, text, err = _import(capsys, bag, "-o", out, "--json")
    assert code == 0, err
    assert "picked depth: /camera/aligned_depth_to_color/image_raw" in text
    assert "picked ground truth: /mocap/pose" in text
    res = json.loads(text.strip().splitlines()[-1])
    assert res["frames"] == 30 and res["gt_poses"] == 30
    got = _read(out)
    for (t, rgb, d, M), t2 in zip(frames, sorted(got)):
        assert t2 == t - frames[0][0]   # shifted to start at 0
        assert np.array_equal(got[t2][RGB], rgb)
        assert got[t2][DEPTH].dtype == np.uint16 and np.array_equal(got[t2][DEPTH], depth_mm(d))
        assert np.abs(got[t2][GT].matrix - M).max() < 1e-9


@pytest.mark.parametrize("depth", ["compressedDepth", "compressedDepth32"])
def test_jpeg_colour_and_compressed_depth_decode(recorded_log, tmp_path, capsys, depth):
    frames, cam = frames_of(recorded_log, 12), camera_of(recorded_log)
    bag = tmp_path / "c_bag"
    _write_driver_bag(bag, "ros2-sqlite3", frames, cam, color="jpeg", depth=depth, gt="none")
    out = tmp_path / "c.mcap"
    code, text, err = _import(capsys, bag, "-o", out, "--camera-info", "/camera/color/camera_info")
    assert code == 0, err
    assert "no true pose" in text
    got = _read(out)
    assert len(got) == 12
    for (_, rgb, d, _), t2 in zip(frames, sorted(got)):
        assert np.abs(got[t2][RGB].astype(int) - rgb).mean() < 3   # JPEG at quality 95
        mine = got[t2][DEPTH]
        if depth == "compressedDepth":   # lossless PNG of the millimetres
            assert mine.dtype == np.uint16 and np.array_equal(mine, depth_mm(d))
        else:                            # 16-bit inverse depth: an error below d²/A, A = 100·101
            ref = np.nan_to_num(d, nan=0.0)
            valid = (ref > 0) & (ref < 10)
            assert mine.dtype == np.float32 and np.all(np.isnan(mine[~valid]))
            assert np.all(np.abs(mine[valid] - ref[valid]) <= ref[valid] ** 2 / 10100 * 1.01 + 1e-5)


def _associate_reference(a: list[int], b: list[int], max_dt: int) -> list[tuple[int, int]]:
    """TUM's associate.py, as published: every close pair sorted by difference, greedily."""
    potential = sorted((abs(x - y), x, y) for x in a for y in b if abs(x - y) < max_dt)
    first, second, matches = set(a), set(b), []
    for _, x, y in potential:
        if x in first and y in second:
            first.remove(x)
            second.remove(y)
            matches.append((x, y))
    return sorted(matches)


def test_rates_and_jitter_pair_as_tums_associate_does(recorded_log, tmp_path, capsys):
    """Colour at 10 Hz, depth at 15 Hz, both with ±8 ms jitter: the streaming pairing gives
    exactly associate.py's pairs over the whole recording, and counts the rest."""
    frames, cam = frames_of(recorded_log, 40), camera_of(recorded_log)
    rng = random.Random(3)
    t0 = 1_700_000_000_000_000_000
    rgb_t = sorted(t0 + i * 100_000_000 + rng.randint(-8_000_000, 8_000_000) for i in range(40))
    dep_t = sorted(t0 + i * 66_666_667 + rng.randint(-8_000_000, 8_000_000) for i in range(60))
    bag = tmp_path / "rates.mcap"   # a ROS 2 bag as one MCAP file
    with BagWriter(tmp_path / "rates_bag", "ros2-mcap") as w:
        events = [(t, "rgb", i) for i, t in enumerate(rgb_t)] + [(t, "depth", i) for i, t in enumerate(dep_t)]
        for t, kind, i in sorted(events):
            f = frames[i % len(frames)]
            if kind == "rgb":
                w.image("/cam/rgb/image", t, f[1], "rgb8")
                w.camera_info("/cam/rgb/camera_info", t, cam)
            else:
                w.image("/cam/depth/image", t, f[2], "32FC1")
    mcap_file = next((tmp_path / "rates_bag").glob("*.mcap"))
    mcap_file.rename(bag)
    out = tmp_path / "r.mcap"
    code, text, err = _import(capsys, bag, "-o", out, "--json", "--max-dt", "0.02")
    assert code == 0, err
    res = json.loads(text.strip().splitlines()[-1])
    ref = _associate_reference(rgb_t, dep_t, 20_000_000)
    assert res["frames"] == len(ref)
    assert res["unpaired_rgb"] == 40 - len(ref) and res["unpaired_depth"] == 60 - len(ref)
    got = _read(out)
    assert sorted(got) == [x - ref[0][0] for x, _ in ref]
    for (_, y), t in zip(ref, sorted(got)):  # the depth paired is the reference's
        assert np.array_equal(got[t][DEPTH], frames[dep_t.index(y) % len(frames)][2], equal_nan=True)


def test_a_tf_only_ground_truth_is_read_from_its_child_frame(recorded_log, tmp_path, capsys):
    frames, cam = frames_of(recorded_log, 20), camera_of(recorded_log)
    bag = tmp_path / "tf.bag"
    _write_driver_bag(bag, "ros1", frames, cam, color="bgr8", depth="16UC1", gt="tf")
    out = tmp_path / "tf.mcap"
    code, text, err = _import(capsys, bag, "-o", out, "--gt", "tf:robot")
    assert code == 0, err
    got = _read(out)
    for (_, _, _, M), t2 in zip(frames, sorted(got)):
        assert np.abs(got[t2][GT].matrix - M).max() < 1e-9
    with LogReader(out) as r:
        assert r.metadata()["source"]["ground_truth"] == "/tf child robot"
        m = next(r.messages([GT]))
        assert m.value.frame_id == "odom_gt"


def test_resize_scales_intrinsics_and_never_blends_depth(recorded_log, tmp_path, capsys):
    frames, cam = frames_of(recorded_log, 5), camera_of(recorded_log)
    bag = tmp_path / "big.bag"
    _write_driver_bag(bag, "ros1", frames, cam, color="bgr8", depth="16UC1", gt="none")
    out = tmp_path / "small.mcap"
    code, _, err = _import(capsys, bag, "-o", out, "--resize", "80x60")
    assert code == 0, err
    with LogReader(out) as r:
        c = r.camera()
    assert (c.width, c.height) == (80, 60)
    assert c.fx == pytest.approx(cam.fx / 2) and c.cx == pytest.approx((cam.cx + 0.5) / 2 - 0.5)
    got = _read(out)
    for (_, _, d, _), t in zip(frames, sorted(got)):
        small = got[t][DEPTH]
        assert small.shape == (60, 80)
        assert set(np.unique(small)) <= set(np.unique(depth_mm(d)))   # every value is a source pixel


# --- SLAM on an imported recording --------------------------------------------------

def test_slam_runs_on_an_imported_16uc1_bag_and_its_check_is_bit_exact(recorded_log, tmp_path, capsys):
    """No height in the bag: SLAM estimates it from the floor, says so, and the log it
    writes with --slam replays bit for bit."""
    frames, cam = frames_of(recorded_log), camera_of(recorded_log)
    bag = tmp_path / "robot.bag"
    _write_driver_bag(bag, "ros1", frames, cam, color="bgr8", depth="16UC1")
    plain = tmp_path / "plain.mcap"
    assert _import(capsys, bag, "-o", plain)[0] == 0
    code = main(["slam", str(plain), "-o", str(tmp_path / "plain.slam.mcap"), "-q", "--json"])
    text = capsys.readouterr().out
    assert code == 0
    res = json.loads(text.strip().splitlines()[-1])[0]
    assert res["frames"] == len(frames)
    assert res["mount_height_from"].startswith("depth: the floor plane")
    assert abs(res["mount_height"] - 1.25) < 0.02    # the simulated camera's height
    assert "camera height" in text
    with_slam = tmp_path / "slam.mcap"
    code, text, err = _import(capsys, bag, "-o", with_slam, "--slam")
    assert code == 0, err
    assert "SLAM: camera height" in text
    with LogReader(with_slam) as r:
        assert r.topics["/slam/odom"].count == len(frames)
    assert main(["slam", str(with_slam), "--check", "-q"]) == 0
    assert "fidelity check passed" in capsys.readouterr().out
    # eval reports what a log without a true map supports, and leaves the rest empty
    assert main(["eval", str(with_slam), "-o", str(tmp_path / "report"), "-q", "--no-maps"]) == 0
    assert "no /ground_truth/map" in capsys.readouterr().out
    import pyarrow.parquet as pq
    row = pq.read_table(tmp_path / "report" / "sessions.parquet").to_pylist()[0]
    assert row["scene"] == "robot.bag" and row["variant"] == "imported"
    assert row["finished"] is None and row["coverage_rel_end"] is None and row["coverage_rel_60"] is None
    from replay.metrics.session import evaluate_log
    assert row["path_length_m"] == pytest.approx(evaluate_log(recorded_log, keep_maps=False).path_length_m, abs=1e-6)
    # and the image-depth pairs for the depth network come out of it as from a recording
    assert main(["dataset", str(plain), "-o", str(tmp_path / "pairs"), "-q"]) == 0
    assert "warning" not in capsys.readouterr().err
    shard = next((tmp_path / "pairs").rglob("train-*.parquet"))
    cols = pq.read_table(shard, columns=["scene"]).to_pylist()
    assert len(cols) == len(frames) and {c["scene"] for c in cols} == {"robot.bag"}


def test_the_floor_estimate_finds_the_simulated_camera_height(recorded_log):
    from replay.slam.floor import estimate_floor
    frames = frames_of(recorded_log, 10)
    est = estimate_floor([d for _, _, d, _ in frames], camera_of(recorded_log))
    assert est is not None and abs(est.height_m - 1.25) < 0.02 and est.tilt_deg < 2


# --- bad input: one line, exit 2, nothing left behind -------------------------------

def _fails(capsys, tmp_path, *args) -> str:
    out = tmp_path / "out.mcap"
    before = sorted(p.name for p in tmp_path.iterdir())
    code, _, err = _import(capsys, *args, "-o", out)
    assert code == 2
    assert len(err.strip().splitlines()) == 1, err
    assert sorted(p.name for p in tmp_path.iterdir()) == before   # no output, no temporary
    return err


def test_bad_bags_are_one_clear_error(recorded_log, tmp_path, capsys):
    frames, cam = frames_of(recorded_log, 6), camera_of(recorded_log)
    bags = tmp_path / "bags"
    bags.mkdir()
    with BagWriter(bags / "noimg.bag", "ros1") as w:
        w.pose("/mocap/pose", 1, frames[0][3])
    assert "no image topic" in _fails(capsys, bags, bags / "noimg.bag")
    _write_driver_bag(bags / "ok.bag", "ros1", frames, cam, color="bgr8", depth="16UC1")
    err = _fails(capsys, bags, bags / "ok.bag", "--rgb", "/camera/rgb/image_color")
    assert "no topic /camera/rgb/image_color" in err and "/camera/color/image_raw" in err
    with BagWriter(bags / "yuv.bag", "ros1") as w:
        for t, rgb, _, _ in frames:
            w.image("/camera/color/image_raw", t, rgb, "rgb8")
            w.camera_info("/camera/color/camera_info", t, cam)
            w.image("/camera/depth/image_raw", t, rgb[:, :, :2].copy(), "yuv422")
    assert "encoding 'yuv422'" in _fails(capsys, bags, bags / "yuv.bag")
    with BagWriter(bags / "sizes.bag", "ros1") as w:
        for t, rgb, d, _ in frames:
            w.image("/camera/color/image_raw", t, rgb, "rgb8")
            w.camera_info("/camera/color/camera_info", t, cam)
            w.image("/camera/depth/image_raw", t, depth_mm(d)[::2, ::2], "16UC1")
    assert "--resize" in _fails(capsys, bags, bags / "sizes.bag")
    # ... and with --resize both come to one size
    assert _import(capsys, bags / "sizes.bag", "-o", tmp_path / "sized.mcap", "--resize", "80x60")[0] == 0


def test_bad_tum_folders_are_one_clear_error(recorded_log, tmp_path, capsys):
    folder = tmp_path / "tum"
    assert main(["export", str(recorded_log), "--to", "tum", "-o", str(folder)]) == 0
    capsys.readouterr()
    work = tmp_path / "work"
    work.mkdir()
    import shutil
    missing = work / "missing"
    shutil.copytree(folder, missing)
    (missing / "depth.txt").unlink()
    assert "no depth.txt" in _fails(capsys, work, missing)
    gone = work / "gone"
    shutil.copytree(folder, gone)
    victim = sorted((gone / "rgb").iterdir())[3]
    victim.unlink()
    assert f"rgb/{victim.name} does not exist" in _fails(capsys, work, gone)
    bad = work / "bad"
    shutil.copytree(folder, bad)
    lines = (bad / "groundtruth.txt").read_text().splitlines()
    n = next(i for i, line in enumerate(lines) if not line.startswith("#")) + 3
    lines[n - 1] = lines[n - 1].rsplit(" ", 1)[0]   # seven numbers
    (bad / "groundtruth.txt").write_text("\n".join(lines) + "\n")
    assert f"groundtruth.txt line {n}:" in _fails(capsys, work, bad)
