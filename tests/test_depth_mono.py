"""Monocular mode: the network as SLAM's depth source (``load_depth_source``)."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from depth_samples import walk_log
from replay.depth import DepthError, ModelConfig, TrainConfig, load_depth_source, train_depth, write_dataset
from replay.log import LogReader


@pytest.fixture(scope="module")
def setup(tmp_path_factory):
    old = torch.get_num_threads()
    torch.set_num_threads(1)
    d = tmp_path_factory.mktemp("mono")
    log = walk_log(d / "walk.mcap", "bench31/03", frames=10, seed=1, size=(80, 60))
    write_dataset([log], d / "ds", val_frac=0, test_frac=0)
    train_depth(d / "ds", d / "net.pt", cfg=TrainConfig(epochs=1, batch_size=5),
                model_cfg=ModelConfig(height=64, width=64, width_mult=0.25), progress=False, plot=False)
    yield log, d / "net.pt"
    torch.set_num_threads(old)


def test_depth_source_returns_metres_at_the_camera_size_deterministically(setup):
    _, ckpt = setup
    src = load_depth_source(ckpt, device="cpu")
    rng = np.random.default_rng(0)
    for h, w in [(60, 80), (120, 160), (64, 64)]:
        rgb = rng.integers(0, 256, (h, w, 3), dtype=np.uint8)
        d = src(rgb)
        assert d.shape == (h, w) and d.dtype == np.float32
        assert float(d.min()) >= src.cfg.min_depth and float(d.max()) <= src.cfg.max_depth
        assert src(rgb).tobytes() == d.tobytes()
    assert load_depth_source(ckpt, device="cpu")(rgb).tobytes() == d.tobytes()


def test_depth_source_refuses_what_is_not_an_rgb_image(setup):
    src = load_depth_source(setup[1], device="cpu")
    with pytest.raises(DepthError, match=r"\(H, W, 3\) uint8"):
        src(np.zeros((60, 80), np.float32))
    with pytest.raises(DepthError, match="too small"):
        src(np.zeros((4, 4, 3), np.uint8))


def test_monocular_replay_runs_slam_on_predicted_depth_end_to_end(setup):
    from replay.slam import Slam, SlamConfig

    log, ckpt = setup
    src = load_depth_source(ckpt, device="cpu")
    calls = []

    def depth_source(rgb):
        calls.append(rgb.shape)
        return src(rgb)

    with LogReader(log) as r:
        slam = Slam(SlamConfig(), r.camera(), depth_source=depth_source)
        outs = [slam.step(m.value, None, m.log_time_ns) for m in r.messages("/camera/color/image_raw")]
    assert len(outs) == 10 and calls == [(60, 80, 3)] * 10
    assert all(np.isfinite(o.pose).all() for o in outs)


def test_a_monocular_session_logs_the_predicted_depth_and_replays_bit_for_bit(setup, tmp_path):
    from recorder.config import make_config
    from recorder.session import Session
    from replay.slam.replay import replay_slam

    _, ckpt = setup
    cfg = make_config("orient", ["recorder.duration=2", "recorder.mode=mono"])
    path = tmp_path / "mono.mcap"
    Session("bench31/03", cfg, depth_source=load_depth_source(ckpt, device="cpu")).run(path)
    with LogReader(path) as r:
        assert r.topics["/camera/depth/predicted"].count == r.topics["/camera/depth/image_raw"].count == 20
        pred = r.first("/camera/depth/predicted")
        sensor = r.first("/camera/depth/image_raw")
    assert pred.dtype == np.float32 and pred.tobytes() != sensor.tobytes()
    # replay feeds SLAM the recorded prediction: no network needed, outputs identical
    res = replay_slam(path, None, check=True)
    assert res.divergence is None and res.compared >= 40
    # on the sensor depth instead, the same frames give another trajectory
    res = replay_slam(path, None, check=True, sensor_depth=True)
    assert res.divergence is not None


def test_network_depth_on_an_rgbd_log_replays_with_the_monocular_slam_defaults(setup, tmp_path):
    import tomllib

    from recorder.config import make_config
    from recorder.session import Session
    from replay.slam.config import MONO_DEFAULTS
    from replay.slam.replay import replay_slam

    _, ckpt = setup
    src = load_depth_source(ckpt, device="cpu")
    log = tmp_path / "rgbd.mcap"
    Session("bench31/03", make_config("orient", ["recorder.duration=1"])).run(log)

    def slam_section(path):
        with LogReader(path) as r:
            return tomllib.loads(r.metadata()["config"]["toml"])["slam"]

    recorded = slam_section(log)
    assert all(recorded[k] != v for k, v in MONO_DEFAULTS.items())
    replay_slam(log, tmp_path / "a.mcap", depth_source=src, depth_label="net")
    derived = slam_section(tmp_path / "a.mcap")
    assert {k: derived[k] for k in MONO_DEFAULTS} == MONO_DEFAULTS
    assert {k: v for k, v in derived.items() if k not in MONO_DEFAULTS} == \
        {k: v for k, v in recorded.items() if k not in MONO_DEFAULTS}
    # --set wins over the monocular default; sensor depth keeps the recorded section
    replay_slam(log, tmp_path / "b.mcap", depth_source=src, depth_label="net",
                overrides=["Grid/MinGroundHeight=0.1"])
    assert slam_section(tmp_path / "b.mcap")["Grid/MinGroundHeight"] == 0.1
    replay_slam(log, tmp_path / "c.mcap")
    assert slam_section(tmp_path / "c.mcap") == recorded
