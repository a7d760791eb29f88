"""The depth network: model, losses, metrics, training, checkpoints, evaluation."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from depth_samples import walk_log, one_thread  # noqa: F401  (autouse fixture)
from replay.cli import main
from replay.depth import (DepthError, ModelConfig, PairDataset, TrainConfig, build_model, depth_metrics,
                          evaluate_depth, load_checkpoint, load_depth_source, train_depth, write_dataset)
from replay.depth.losses import berhu, logl1, silog
from replay.depth.train import train_step, weights_hash

TINY = ModelConfig(height=64, width=64, width_mult=0.25)


@pytest.fixture(scope="module")
def data(tmp_path_factory):
    d = tmp_path_factory.mktemp("depthdata")
    logs = [walk_log(d / f"w{i}.mcap", s, frames=8, seed=i)
            for i, s in enumerate(["bench31/03", "bench31/04", "bench31/05"])]
    write_dataset(logs, d / "ds", val_scenes=["bench31/04"], test_scenes=["bench31/05"])
    return d / "ds"


@pytest.fixture(scope="module")
def ckpt(data, tmp_path_factory):
    out = tmp_path_factory.mktemp("ckpt") / "pre.pt"
    train_depth(data, out, cfg=TrainConfig(epochs=1, batch_size=4), model_cfg=TINY, progress=False)
    return out


def test_model_maps_rgb_to_positive_depth_at_its_input_size():
    for h, w in [(64, 64), (128, 160)]:
        model = build_model(ModelConfig(height=h, width=w, width_mult=0.25)).eval()
        out = model.predict(torch.randint(0, 256, (2, 3, h, w), dtype=torch.uint8))
        assert out.shape == (2, 1, h, w) and bool((out > 0).all())


def test_model_refuses_an_input_size_it_cannot_take():
    with pytest.raises(DepthError, match="multiple of 32"):
        ModelConfig(height=120, width=160)


def test_losses_and_metrics_ignore_missing_pixels():
    t = torch.tensor([[2.0, 0.0], [4.0, 1.0]])
    p = torch.tensor([[2.0, 99.0], [4.0, 1.0]])
    # silog's floor is the ε under its root, 10·√1e-8 = 1e-3, which float32 rounds either way
    assert float(berhu(p, t)) == 0.0 and float(silog(p, t)) < 1.01e-3 and float(logl1(p, t)) == 0.0
    # logl1 is the mean |log ratio| over the valid pixels: twice too far and half as far weigh alike
    q = torch.tensor([[4.0, 99.0], [2.0, 1.0]])
    assert float(logl1(q, t)) == pytest.approx(2 * np.log(2.0) / 3)
    m = depth_metrics(p, t)
    assert m["abs_rel"] == 0.0 and m["delta1"] == 1.0 and m["pixels"] == 3
    m = depth_metrics(t * 1.1, t)
    assert m["abs_rel"] == pytest.approx(0.1) and m["delta1"] == 1.0
    assert m["rmse"] == pytest.approx(np.sqrt(np.mean(np.array([0.2, 0.4, 0.1]) ** 2)))


def test_one_training_step_lowers_the_loss_on_a_fixed_batch(data):
    torch.manual_seed(0)
    model = build_model(TINY)
    rgb, depth = PairDataset(data, "train", (64, 64)).batch(np.arange(8))
    opt = torch.optim.Adam(model.parameters(), lr=1e-3)
    before = train_step(model, opt, rgb, depth)
    for _ in range(2):
        after = train_step(model, opt, rgb, depth)
    assert after < before


def test_same_data_and_seed_give_the_same_weights(data, tmp_path):
    cfg = TrainConfig(epochs=1, batch_size=4, seed=3)
    a = train_depth(data, tmp_path / "a.pt", cfg=cfg, model_cfg=TINY, progress=False, plot=False)
    b = train_depth(data, tmp_path / "b.pt", cfg=cfg, model_cfg=TINY, progress=False, plot=False)
    c = train_depth(data, tmp_path / "c.pt", cfg=TrainConfig(epochs=1, batch_size=4, seed=4), model_cfg=TINY,
                    progress=False, plot=False)
    assert a.extra["weights_sha256"] == b.extra["weights_sha256"] != c.extra["weights_sha256"]
    assert weights_hash(load_checkpoint(a.checkpoint)[0]) == a.extra["weights_sha256"]


def test_checkpoint_records_config_data_and_metrics_and_fine_tuning_lineage(data, ckpt, tmp_path, capsys):
    model, ck = load_checkpoint(ckpt)
    assert model.cfg == TINY.__class__(**{**TINY.to_dict(), "rgb_mean": ck["model"]["rgb_mean"],
                                          "rgb_std": ck["model"]["rgb_std"]})
    assert ck["data"]["scenes"]["train"] == ["bench31/03"] and ck["data"]["pairs"]["train"] == 8
    assert set(ck["metrics"]["val"]) >= {"abs_rel", "sq_rel", "rmse", "rmse_log", "delta1", "delta2", "delta3"}
    assert ck["init"] is None and (ckpt.parent / "pre.loss.png").stat().st_size > 1000
    fine = tmp_path / "fine.pt"
    assert main(["train-depth", str(data), "--init", str(ckpt), "-o", str(fine), "--epochs", "1",
                 "--batch-size", "4"]) == 0
    _, ck2 = load_checkpoint(fine)
    assert ck2["init"]["path"] == str(ckpt) and ck2["init"]["data"]["fingerprint"] == ck["data"]["fingerprint"]
    assert main(["train-depth", str(data), "--init", str(ckpt), "-o", str(fine)]) == 2
    assert "exists; use --force" in capsys.readouterr().err


def test_eval_depth_reports_every_metric_on_the_held_out_scenes(data, ckpt, capsys):
    r = evaluate_depth(data, ckpt)
    assert r["scenes"] == ["bench31/05"] and r["pairs"] == 8 and r["metrics"]["pixels"] > 0
    assert main(["eval-depth", str(data), str(ckpt), "--json"]) == 0
    import json
    out = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert out["metrics"]["abs_rel"] == pytest.approx(r["metrics"]["abs_rel"])


def test_weights_only_refuses_a_pickled_object(tmp_path):
    class Payload:
        def __reduce__(self):
            return (print, ("unpickled!",))
    bad = tmp_path / "evil.pt"
    torch.save({"format": "vslam-depth-checkpoint", "version": 1, "x": Payload()}, bad)
    with pytest.raises(DepthError, match="refused.*weights_only"):
        load_checkpoint(bad)
    junk = tmp_path / "junk.pt"
    junk.write_bytes(b"not a checkpoint at all")
    with pytest.raises(DepthError, match="not a torch checkpoint"):
        load_depth_source(junk)
    torch.save({"weights": torch.zeros(2)}, tmp_path / "plain.pt")
    with pytest.raises(DepthError, match="not a depth-network checkpoint"):
        load_depth_source(tmp_path / "plain.pt")


def test_coordinate_channels_are_appended_to_the_image():
    model = build_model(TINY)
    assert model.encoder[0][0].in_channels == 5
    x = model.coordinates(torch.zeros(2, 3, 64, 96))
    assert x.shape == (2, 5, 64, 96)
    assert torch.equal(x[:, 3, 0], torch.linspace(-1, 1, 96).expand(2, 96))  # column
    assert torch.equal(x[:, 4, :, 0], torch.linspace(-1, 1, 64).expand(2, 64))  # row
    assert build_model(ModelConfig(height=64, width=64, width_mult=0.25, coords=False)).encoder[0][0].in_channels == 3


def test_checkpoint_stored_before_coordinate_channels_loads_as_a_network_without_them(data, tmp_path):
    old_cfg = ModelConfig(height=64, width=64, width_mult=0.25, coords=False)
    out = tmp_path / "old.pt"
    train_depth(data, out, cfg=TrainConfig(epochs=1, batch_size=4), model_cfg=old_cfg, progress=False, plot=False)
    ck = torch.load(out, weights_only=True)
    del ck["model"]["coords"]  # as written by the package before the field existed
    torch.save(ck, tmp_path / "older.pt")
    model, _ = load_checkpoint(tmp_path / "older.pt")
    assert model.cfg.coords is False and model.encoder[0][0].in_channels == 3
    with pytest.raises(DepthError, match="coords"):
        ModelConfig(coords="yes")


def test_checkpoint_of_another_architecture_is_refused(ckpt, tmp_path):
    ck = torch.load(ckpt, weights_only=True)
    ck["model"]["arch"] = "resnet-upproj"
    torch.save(ck, tmp_path / "other.pt")
    with pytest.raises(DepthError, match="architecture 'resnet-upproj'"):
        load_checkpoint(tmp_path / "other.pt")
    ck = torch.load(ckpt, weights_only=True)
    ck["model"]["width_mult"] = 0.5
    torch.save(ck, tmp_path / "wider.pt")
    with pytest.raises(DepthError, match="do not fit"):
        load_checkpoint(tmp_path / "wider.pt")


def test_training_on_an_empty_train_split_names_the_problem(data, tmp_path, capsys):
    empty = tmp_path / "only_test"
    logs = sorted(data.parent.glob("w*.mcap"))
    write_dataset(logs[:1], empty, val_frac=0, test_frac=1)
    assert main(["train-depth", str(empty), "-o", str(tmp_path / "x.pt")]) == 2
    assert "train split is empty" in capsys.readouterr().err
    with pytest.raises(DepthError, match="val split is empty"):
        evaluate_depth(empty, tmp_path / "x.pt", split="val")


def test_set_reaches_the_training_config_and_the_flags_win_over_it(data, ckpt, tmp_path, capsys):
    out = tmp_path / "set.pt"
    assert main(["train-depth", str(data), "--init", str(ckpt), "-o", str(out), "-q", "--epochs", "1",
                 "--set", "depth.batch_size=5", "--set", "depth.weight_decay=0", "--set", "depth.epochs=3"]) == 0
    _, ck = load_checkpoint(out)
    assert ck["train"]["batch_size"] == 5 and ck["train"]["weight_decay"] == 0.0
    assert ck["train"]["epochs"] == 1                       # --epochs is the shorthand, and it wins
    capsys.readouterr()
    assert main(["train-depth", str(data), "-o", str(tmp_path / "bad.pt"), "--set", "depth.lrr=1"]) == 2
    assert "did you mean lr" in capsys.readouterr().err
    assert not (tmp_path / "bad.pt").exists()
