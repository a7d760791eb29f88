"""The pair dataset: logs → Parquet shards + info.json → torch tensors, split by scene."""

from __future__ import annotations

import json

import numpy as np
import pyarrow.parquet as pq
import pytest

from depth_samples import walk_log
from replay.cli import main
from replay.depth import DepthError, PairDataset, write_dataset
from replay.depth.dataset import assign_splits, read_info
from replay.log import LogReader

SCENES = ["bench31/03", "bench31/04", "bench31/05", "train/01"]


@pytest.fixture(scope="module")
def logs(tmp_path_factory):
    d = tmp_path_factory.mktemp("logs")
    return [walk_log(d / f"walk{i}.mcap", s, frames=10, seed=i, depth_16=(i == 1)) for i, s in enumerate(SCENES)]


def test_dataset_round_trip_keeps_every_pair_bit_exact(logs, tmp_path):
    out = tmp_path / "ds"
    s = write_dataset(logs, out, val_frac=0, test_frac=0)
    assert s.pairs == 40
    info = read_info(out)
    assert info["features"]["rgb"]["shape"] == [48, 64, 3] and info["features"]["depth"]["dtype"] == "float32"
    assert info["splits"]["train"]["pairs"] == 40 and info["split_by"] == "scene"
    assert 0 < info["stats"]["depth"]["valid_fraction"] <= 1 and len(info["stats"]["rgb"]["mean"]) == 3
    table = pq.read_table([out / p for p in info["splits"]["train"]["shards"]][0])
    rows = {(r["session"], r["t_ns"]): r for r in table.to_pylist()}
    for i, log in enumerate(logs):
        with LogReader(log) as r:
            cam = r.camera()
            msgs = list(r.messages(["/camera/color/image_raw", "/camera/depth/image_raw", "/ground_truth/pose"]))
        session = f"{SCENES[i]}/walk/rgbd/{i}"
        for m in msgs:
            row = rows[(session, m.log_time_ns)]
            assert row["scene"] == SCENES[i]
            assert row["K"] == [cam.fx, cam.fy, cam.cx, cam.cy]
            if m.topic == "/camera/color/image_raw":
                assert np.frombuffer(row["rgb"], np.uint8).reshape(48, 64, 3).tobytes() == m.value.tobytes()
            elif m.topic == "/camera/depth/image_raw":
                want = m.value.astype(np.float32) / 1000 if m.value.dtype == np.uint16 else m.value
                np.testing.assert_array_equal(np.frombuffer(row["depth"], np.float32).reshape(48, 64), want)
            else:
                np.testing.assert_array_equal(np.array(row["pose"]).reshape(4, 4), m.value.matrix)
    ds = PairDataset(out, "train", size=None)
    rgb, depth = ds[0]
    assert tuple(rgb.shape) == (3, 48, 64) and tuple(depth.shape) == (1, 48, 64) and len(ds) == 40
    ds = PairDataset(out, "train", size=(64, 96))
    assert tuple(ds[3][0].shape) == (3, 64, 96)


def test_stride_keeps_every_kth_frame(logs, tmp_path):
    s = write_dataset(logs[:1], tmp_path / "ds", stride=3)
    assert s.pairs == 4  # frames 0, 3, 6, 9
    frames = pq.read_table(tmp_path / "ds" / "data" / "train-00000.parquet", columns=["frame"])["frame"]
    assert frames.to_pylist() == [0, 3, 6, 9]


def test_split_by_scene_has_no_leakage(logs, tmp_path):
    write_dataset(logs, tmp_path / "ds", val_frac=0.25, test_frac=0.25, group_rows=4, shard_rows=8)
    info = read_info(tmp_path / "ds")
    seen = {}
    for split, meta in info["splits"].items():
        ds = PairDataset(tmp_path / "ds", split, size=None)
        assert len(ds) == meta["pairs"]
        assert set(ds.scenes) == set(meta["scenes"])
        for sc in ds.scenes:
            assert seen.setdefault(sc, split) == split
        for shard in meta["shards"]:
            assert shard.startswith(f"data/{split}-")
    assert sorted(seen) == sorted(SCENES) and len(set(seen.values())) == 3
    assert len(info["splits"]["train"]["shards"]) == 3  # 20 pairs, 8 a shard


def test_split_assignment_is_stable_when_scenes_are_added():
    few = assign_splits([f"s{i}" for i in range(10)], 0.2, 0.2)
    assert sum(v == "test" for v in few.values()) == 2 and sum(v == "train" for v in few.values()) == 6
    assert assign_splits(list(reversed(list(few))), 0.2, 0.2) == few
    explicit = assign_splits(["a", "b", "c"], test_scenes=["c"])
    assert explicit == {"a": "train", "b": "train", "c": "test"}
    with pytest.raises(DepthError, match="both val and test"):
        assign_splits(["a"], val_scenes=["a"], test_scenes=["a"])


def test_dataset_command_refuses_existing_output_without_force(logs, tmp_path, capsys):
    out = tmp_path / "ds"
    assert main(["dataset", str(logs[0]), "-o", str(out)]) == 0
    assert main(["dataset", str(logs[0]), "-o", str(out)]) == 2
    assert "exists; use --force" in capsys.readouterr().err
    assert main(["dataset", str(logs[0]), str(logs[2]), "-o", str(out), "--force", "--test-frac", "0"]) == 0
    assert json.loads((out / "info.json").read_text())["pairs"] == 20


def test_log_without_depth_is_refused_naming_the_topic(tmp_path, capsys):
    log = walk_log(tmp_path / "rgb_only.mcap", frames=2, with_depth=False)
    assert main(["dataset", str(log), "-o", str(tmp_path / "ds")]) == 2
    err = capsys.readouterr().err
    assert "rgb_only.mcap" in err and "/camera/depth/image_raw" in err and err.count("\n") == 1
    assert not (tmp_path / "ds").exists()


def test_empty_inputs_give_a_clear_error(tmp_path):
    with pytest.raises(DepthError, match="no .mcap logs"):
        write_dataset([tmp_path], tmp_path / "ds")
    with pytest.raises(DepthError, match="not a depth dataset"):
        PairDataset(tmp_path, "train")
    with pytest.raises(DepthError, match="unknown split"):
        PairDataset(tmp_path, "holdout")
