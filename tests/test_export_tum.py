"""``vslam-replay export --to tum``: a log as a TUM RGB-D folder, checked against the log and evo."""

from __future__ import annotations

import json
import re
import shutil
import subprocess
import sys
from pathlib import Path

import cv2
import numpy as np
import pytest

from replay.cli import main
from replay.export.tum import MAX_DEPTH_M, export_tum, stamp
from replay.log import LogReader
from replay.metrics.trajectory import trajectory_error

COLOR, DEPTH = "/camera/color/image_raw", "/camera/depth/image_raw"
EVO_APE = Path(sys.executable).with_name("evo_ape")
needs_evo = pytest.mark.skipif(shutil.which("evo_ape") is None and not EVO_APE.exists(),
                               reason="evo (the test extra) is not installed")


@pytest.fixture(scope="module")
def tum(recorded_log, tmp_path_factory):
    """The recorded session exported once through the command, with its --json summary."""
    out = tmp_path_factory.mktemp("tum") / "session"
    r = subprocess.run([sys.executable, "-m", "replay.cli", "export", str(recorded_log), "--to", "tum",
                        "-o", str(out), "--json"], capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    lines = r.stdout.strip().splitlines()
    assert len(lines) == 2 and lines[0].startswith(f"{out}: ")
    return out, json.loads(lines[1]), lines[0]


def _entries(path: Path) -> list[str]:
    return [ln for ln in path.read_text().splitlines() if ln and not ln.startswith("#")]


def _files(root: Path) -> dict[str, bytes]:
    return {str(p.relative_to(root)): p.read_bytes() for p in sorted(root.rglob("*")) if p.is_file()}


# -- (a) files and counts, images bit-exact, depth to TUM's scale ---------------------------------

def test_files_and_counts_match_the_log(recorded_log, tum):
    out, s, line = tum
    with LogReader(recorded_log, warn=False) as log:
        topics = {t: i.count for t, i in log.topics.items()}
        times = {t: [m.log_time_ns for m in log.messages(t, decode="raw")]
                 for t in (COLOR, DEPTH, "/ground_truth/pose", "/slam/odom")}
    assert topics[COLOR] == 80 and s["frames"] == topics[COLOR] and s["depth_frames"] == topics[DEPTH]
    assert s["trajectories"] == {"groundtruth.txt": topics["/ground_truth/pose"], "slam.txt": topics["/slam/odom"]}
    assert s["pose_frame"] == "camera_color_optical_frame" and s["slam_frame"] == "world"
    assert s["fps"] == 10 and s["depth_clipped_px"] == 0
    assert f"{s['frames']} rgb and {s['depth_frames']} depth frames" in line
    assert f"groundtruth.txt {s['trajectories']['groundtruth.txt']} poses" in line
    assert f"slam.txt {s['trajectories']['slam.txt']} poses" in line

    assert (out / "rgb.txt").read_text().splitlines()[0] == "# color images"
    assert (out / "depth.txt").read_text().splitlines()[0] == "# depth maps"
    rgb = [ln.split() for ln in _entries(out / "rgb.txt")]
    depth = [ln.split() for ln in _entries(out / "depth.txt")]
    assert rgb == [[stamp(t), f"rgb/{stamp(t)}.png"] for t in times[COLOR]]
    assert depth == [[stamp(t), f"depth/{stamp(t)}.png"] for t in times[DEPTH]]
    assert sorted(p.name for p in (out / "rgb").iterdir()) == sorted(f"{stamp(t)}.png" for t in times[COLOR])
    both = sorted(set(times[COLOR]) & set(times[DEPTH]))
    assoc = [ln.split() for ln in (out / "associations.txt").read_text().splitlines()]
    assert assoc == [[stamp(t), f"rgb/{stamp(t)}.png", stamp(t), f"depth/{stamp(t)}.png"] for t in both]
    assert s["associated"] == len(both) == 80
    for fname, topic in (("groundtruth.txt", "/ground_truth/pose"), ("slam.txt", "/slam/odom")):
        rows = [ln.split() for ln in _entries(out / fname)]
        assert [r[0] for r in rows] == [stamp(t) for t in times[topic]]
        assert all(len(r) == 8 and all(len(v.split(".")[1]) == 9 for v in r) for r in rows)
    assert stamp(1_305_031_102_175_304_000) == "1305031102.175304000" and stamp(5) == "0.000000005"


def test_images_are_bit_exact_and_depth_is_metres_times_5000(recorded_log, tum):
    out, _, _ = tum
    n = 0
    with LogReader(recorded_log, warn=False) as log:
        for m in log.messages([COLOR, DEPTH]):
            if m.topic == COLOR:
                png = cv2.imread(str(out / "rgb" / f"{stamp(m.log_time_ns)}.png"), cv2.IMREAD_UNCHANGED)
                assert png.dtype == np.uint8 and png.shape == m.value.shape
                assert np.array_equal(png[:, :, ::-1], m.value)   # the file holds RGB; OpenCV reads BGR
            else:
                png = cv2.imread(str(out / "depth" / f"{stamp(m.log_time_ns)}.png"), cv2.IMREAD_UNCHANGED)
                d = np.asarray(m.value, np.float64)
                assert png.dtype == np.uint16 and png.shape == d.shape
                none = ~np.isfinite(d) | (d <= 0)
                assert (png[none] == 0).all()
                assert (png[~none] > 0).all()
                err = np.abs(png[~none] / 5000.0 - np.minimum(d[~none], MAX_DEPTH_M))
                assert err.max() <= 0.0002
                n += 1
    assert n == 80


def test_poses_are_the_camera_optical_frame_and_slam_is_in_world(recorded_log, tum):
    out, _, _ = tum
    from replay.geometry import matrix_from_quaternion
    with LogReader(recorded_log, warn=False) as log:
        static = log.first("/tf_static")
        T_bc = next(tf.matrix for tf in static if tf.parent == "base_link")
        T_wm = next(tf.matrix for tf in static if tf.parent == "world" and tf.child == "map")
        gt = {m.log_time_ns: m.value.matrix for m in log.messages("/ground_truth/pose")}
        odom = {m.log_time_ns: m.value.matrix for m in log.messages("/slam/odom")}
    for fname, want in (("groundtruth.txt", {t: G @ T_bc for t, G in gt.items()}),
                        ("slam.txt", {t: T_wm @ E @ T_bc for t, E in odom.items()})):
        for r in _entries(out / fname):
            t_s, *v = r.split()
            W = want[int(t_s.replace(".", ""))]
            assert np.allclose([float(x) for x in v[:3]], W[:3, 3], atol=1e-8)
            R = np.asarray(matrix_from_quaternion(*map(float, v[3:])))[:3, :3]
            assert np.allclose(R, W[:3, :3], atol=1e-8)
            assert abs(float(v[2]) - 1.25) < 1e-9      # the camera's height above the floor


# -- (b) evo on the exported files measures our ATE ------------------------------------------------

def _evo_ape_rmse(folder: Path, *extra: str) -> float:
    r = subprocess.run([str(EVO_APE), "tum", "groundtruth.txt", "slam.txt", *extra], cwd=folder,
                       capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    return float(re.search(r"^\s*rmse\s+([0-9.eE+-]+)\s*$", r.stdout, re.M).group(1))


@needs_evo
@pytest.mark.parametrize("extra", [(), ("--align_origin",)], ids=["plain", "align_origin"])
def test_evo_ape_on_the_tum_files_equals_our_ate(recorded_log, tum, extra):
    out, _, _ = tum
    ours = trajectory_error(recorded_log)
    assert ours.poses == 80
    assert abs(_evo_ape_rmse(out, *extra) - ours.ate_rmse_m) < 1e-3


# -- (c) camera.yaml is an ORB-SLAM3 settings file cv2.FileStorage reads ---------------------------

def test_camera_yaml_reads_back_through_opencv(recorded_log, tum):
    out, _, _ = tum
    assert (out / "camera.yaml").read_text().startswith("%YAML:1.0\n")
    with LogReader(recorded_log, warn=False) as log:
        cam = log.camera()
        T_bc = next(tf.matrix for tf in log.first("/tf_static") if tf.parent == "base_link")
    fs = cv2.FileStorage(str(out / "camera.yaml"), cv2.FILE_STORAGE_READ)
    assert fs.isOpened()
    try:
        for key, want in (("Camera1.fx", cam.fx), ("Camera1.fy", cam.fy), ("Camera1.cx", cam.cx),
                          ("Camera1.cy", cam.cy), ("RGBD.DepthMapFactor", 5000.0)):
            assert fs.getNode(key).isReal() and fs.getNode(key).real() == want, key
        # ORB-SLAM3 reads these as integers, and refuses a real
        for key, want in (("Camera.width", cam.width), ("Camera.height", cam.height), ("Camera.fps", 10),
                          ("Camera.RGB", 1), ("ORBextractor.nFeatures", 1000), ("ORBextractor.nLevels", 8),
                          ("ORBextractor.iniThFAST", 20), ("ORBextractor.minThFAST", 7)):
            assert fs.getNode(key).isInt() and int(fs.getNode(key).real()) == want, key
        for key in ("Camera1.k1", "Camera1.k2", "Camera1.p1", "Camera1.p2"):
            assert fs.getNode(key).real() == 0.0
        assert fs.getNode("File.version").string() == "1.0" and fs.getNode("Camera.type").string() == "PinHole"
        assert fs.getNode("ORBextractor.scaleFactor").real() == 1.2
        assert fs.getNode("Stereo.b").isReal() and fs.getNode("Stereo.ThDepth").isReal()
        node = fs.getNode("vslam.T_base_camera")
        T = np.array([node.at(i).real() for i in range(node.size())]).reshape(4, 4)
        assert np.array_equal(T, T_bc)
        assert fs.getNode("vslam.mount_height").real() == 1.25
        assert fs.getNode("vslam.pose_frame").string() == "camera_color_optical_frame"
    finally:
        fs.release()


# -- (d) deterministic output; --force replaces an export -----------------------------------------

def test_exporting_twice_gives_identical_bytes(recorded_log, tum, tmp_path):
    out, s, _ = tum
    again = tmp_path / "again"
    assert export_tum(recorded_log, again)["frames"] == s["frames"]
    first = _files(out)
    assert len(first) == 80 + 80 + 7 and first == _files(again)
    assert main(["export", str(recorded_log), "--to", "tum", "-o", str(again), "--force"]) == 0
    assert _files(again) == first


# -- (e) the output safety rules of every command ---------------------------------------------------

def test_an_existing_folder_is_refused_and_left_as_it_was(recorded_log, tmp_path, capsys):
    mine = tmp_path / "mine"
    mine.mkdir()
    (mine / "notes.txt").write_text("keep me\n")
    before = _files(mine)
    for force in ([], ["--force"]):
        assert main(["export", str(recorded_log), "--to", "tum", "-o", str(mine), *force]) == 2
        err = capsys.readouterr().err
        assert "Traceback" not in err and err.count("vslam-replay: error: ") == 1
        assert ("exists; use --force" in err) if not force else ("that this project did not write" in err)
        assert _files(mine) == before and sorted(p.name for p in tmp_path.iterdir()) == ["mine"]
    # nor a bag of this project: --force replaces only a TUM folder
    bag = tmp_path / "s.bag"
    assert main(["export", str(recorded_log), "--to", "ros1", "-o", str(bag)]) == 0
    capsys.readouterr()
    assert main(["export", str(recorded_log), "--to", "tum", "-o", str(bag), "--force"]) == 2
    assert "in the way" in capsys.readouterr().err


def test_a_log_without_a_base_to_camera_transform_gives_base_poses_and_says_so(tmp_path, capsys):
    from depth_samples import walk_log
    log = walk_log(tmp_path / "walk.mcap", frames=3, depth_16=True)
    out = tmp_path / "tum"
    assert main(["export", str(log), "--to", "tum", "-o", str(out), "--json"]) == 0
    line, js = capsys.readouterr().out.strip().splitlines()
    s = json.loads(js)
    assert s["pose_frame"] == "base_link" and "poses are of base_link" in line
    assert s["trajectories"] == {"groundtruth.txt": 3} and s["frames"] == 3 and s["associated"] == 3
    with LogReader(log, warn=False) as r:
        for m in r.messages([DEPTH, "/ground_truth/pose"]):
            if m.topic == DEPTH:  # 16UC1 millimetres: × 5, exact
                png = cv2.imread(str(out / "depth" / f"{stamp(m.log_time_ns)}.png"), cv2.IMREAD_UNCHANGED)
                assert np.array_equal(png.astype(np.int64), np.minimum(m.value.astype(np.int64) * 5, 65535))
            else:
                row = next(ln for ln in _entries(out / "groundtruth.txt") if ln.startswith(stamp(m.log_time_ns)))
                assert np.allclose([float(v) for v in row.split()[1:4]], m.value.matrix[:3, 3], atol=1e-8)


def test_depth_beyond_the_png_range_is_clipped_and_counted():
    from replay.export.tum import depth_to_png_values
    d = np.array([[0.0, np.nan, np.inf, -1.0], [1.0, 13.107, 13.2, 100.0]], np.float32)
    v, clipped = depth_to_png_values(d)
    assert v.dtype == np.uint16 and clipped == 2
    assert v.tolist() == [[0, 0, 0, 0], [5000, 65535, 65535, 65535]]
    mm = np.array([[0, 1000, 13107, 13108, 65535]], np.uint16)
    v, clipped = depth_to_png_values(mm)
    assert v.tolist() == [[0, 5000, 65535, 65535, 65535]] and clipped == 2


# -- a log with no readable message: one error line, exit 2, nothing written -----------------------

@pytest.mark.parametrize("to,name", [("ros1", "out.bag"), ("tum", "out")])
def test_export_of_a_log_without_a_readable_message_is_an_error(recorded_log, tmp_path, capsys, to, name):
    short = tmp_path / "short.mcap"
    short.write_bytes(recorded_log.read_bytes()[:300])
    out = tmp_path / name
    assert main(["export", str(short), "--to", to, "-o", str(out)]) == 2
    err = capsys.readouterr().err
    errors = [ln for ln in err.splitlines() if ln.startswith("vslam-replay: error: ")]
    assert "Traceback" not in err and len(errors) == 1, err
    assert str(short) in errors[0] and "has none" in errors[0]
    # every other line is the warning the other commands give on an unfinished log
    assert all("no summary (unfinished recording?)" in ln for ln in err.splitlines() if ln not in errors)
    assert not out.exists() and sorted(p.name for p in tmp_path.iterdir()) == ["short.mcap"]
