"""Training and fine-tuning (``train-depth``) and evaluation (``eval-depth``) of the depth network.

Deterministic on the CPU: the seed fixes the initial weights, the shuffling
and the flips, and the thread count is pinned (float sums, hence weights,
differ between 1 and 2 threads). On CUDA, cuDNN is put in deterministic mode.
"""

from __future__ import annotations

import math
import os
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch

from replay.depth.checkpoint import load_checkpoint, provenance, save_checkpoint
from replay.depth.config import ModelConfig, TrainConfig
from replay.depth.data import PairDataset
from replay.depth.dataset import fingerprint, read_info
from replay.depth.errors import DepthError
from replay.depth.infer import DepthSource, pick_device, pinned_threads
from replay.depth.losses import LOSSES, valid_mask
from replay.depth.metrics import DepthMetrics, valid_pixels
from replay.depth.model import FastDepth, build_model


@dataclass
class TrainResult:
    """What a training run produced."""

    checkpoint: Path
    loss_plot: Path | None
    metrics: dict[str, float]
    history: dict[str, list[float]]
    seconds: float
    samples: int
    train_pairs: int
    val_pairs: int
    extra: dict[str, Any] = field(default_factory=dict)

    def describe(self) -> str:
        m = self.metrics
        val = (f"; val AbsRel {m['abs_rel']:.3f} RMSE {m['rmse']:.3f} m δ1 {m['delta1']:.3f}"
               if m and not math.isnan(m.get("abs_rel", math.nan)) else "")
        return (f"{self.checkpoint}: {self.train_pairs} train pairs, {len(self.history['epoch_loss'])} epochs, "
                f"{self.samples / max(self.seconds, 1e-9):.1f} samples/s, final loss "
                f"{self.history['epoch_loss'][-1]:.4f}{val}")


def _data_provenance(root: str | os.PathLike[str], info: dict[str, Any]) -> dict[str, Any]:
    sp = info["splits"]
    return {"path": str(root), "fingerprint": fingerprint(root), "stride": info.get("stride", 1),
            "pairs": {k: sp[k]["pairs"] for k in sp}, "scenes": {k: sp[k]["scenes"] for k in sp}}


def train_step(model: FastDepth, opt: torch.optim.Optimizer, rgb: torch.Tensor, depth: torch.Tensor,
               loss_name: str = "berhu", channels_last: bool = False) -> float:
    """One optimisation step on one batch (uint8 RGB, metric depth on the model's device); its loss."""
    x = model.normalise(rgb)
    if channels_last:
        x = x.contiguous(memory_format=torch.channels_last)
    pred = model(x)
    loss = LOSSES[loss_name](pred, depth)
    opt.zero_grad(set_to_none=True)
    loss.backward()
    opt.step()
    return float(loss.detach())


def weights_hash(model: torch.nn.Module) -> str:
    """SHA-256 over every parameter and buffer, in state-dict order (the determinism check)."""
    import hashlib
    h = hashlib.sha256()
    for k, v in model.state_dict().items():
        h.update(k.encode())
        h.update(v.detach().cpu().contiguous().numpy().tobytes())
    return h.hexdigest()


def check_max_pairs(max_pairs: int | None, what: str = "max_pairs") -> None:
    """Raises DepthError unless ``max_pairs`` is None (every pair) or at least 1."""
    if max_pairs is not None and (isinstance(max_pairs, bool) or not isinstance(max_pairs, int) or max_pairs < 1):
        raise DepthError(f"{what} must be at least 1 (or left out for every pair), got {max_pairs!r}")


def _check_evaluable(ds: PairDataset, data: str | os.PathLike[str], min_depth: float, max_depth: float,
                     what: str) -> None:
    """Refuse a split whose metrics would be NaN: no pairs, or no ground-truth pixel in range."""
    if len(ds) == 0:
        raise DepthError(f"{data}: {what}: no pairs to evaluate")
    if valid_pixels(ds.depth, min_depth, max_depth) == 0:
        raise DepthError(f"{data}: {what}: none of its {len(ds)} pairs has a ground-truth depth pixel in "
                         f"[{min_depth:g}, {max_depth:g}] m, so no metric can be computed")


def train_depth(data: str | os.PathLike[str], out: str | os.PathLike[str], *,
                init: str | os.PathLike[str] | None = None,
                cfg: TrainConfig | None = None, model_cfg: ModelConfig | None = None, force: bool = False,
                progress: bool = True, plot: bool = True, max_pairs: int | None = None) -> TrainResult:
    """Pretrain (or, with ``init``, fine-tune) the network on a dataset's train split.

    Args:
        data: the dataset folder; its val split (if any) is evaluated after each epoch.
        out: the checkpoint to write; the loss curve goes beside it (``NAME.loss.png``).
        init: a checkpoint to fine-tune from (its model config is kept).
        cfg: the run; default :class:`TrainConfig`.
        model_cfg: the network for pretraining; default ModelConfig with the data's RGB stats.
        force: overwrite ``out``.
        progress: tqdm bars.
        max_pairs: use at most this many pairs per split.

    Raises:
        DepthError: an empty train split, a val split without valid depth, ``max_pairs`` < 1,
            a bad dataset or init checkpoint.
        LogError: ``out`` exists without ``force``, or is one of the inputs.
    """
    from replay.log.output import check_output

    cfg = cfg or TrainConfig()
    check_max_pairs(max_pairs)
    inputs = [data] + ([init] if init is not None else [])
    out = check_output(out, force, kind="checkpoint", inputs=inputs)
    info = read_info(data)
    if info["splits"]["train"]["pairs"] == 0:
        nonempty = [k for k, v in info["splits"].items() if v["pairs"]]
        raise DepthError(f"{data}: the train split is empty (pairs only in {', '.join(nonempty) or 'no split'}); "
                         "rebuild the dataset with fewer val/test scenes")
    device = pick_device(cfg.device)
    init_prov = None
    with pinned_threads(cfg.threads):
        torch.manual_seed(cfg.seed)
        if device.type == "cuda":
            torch.backends.cudnn.benchmark = False
            torch.backends.cudnn.deterministic = True
        if init is not None:
            model, parent = load_checkpoint(init)
            init_prov = provenance(init, parent)
            if model_cfg is not None and model_cfg.to_dict() != model.cfg.to_dict():
                raise DepthError("fine-tuning keeps the init checkpoint's model config; do not pass another")
        else:
            if model_cfg is None:
                stats = info["splits"]["train"].get("stats", {}).get("rgb", {})
                model_cfg = ModelConfig(rgb_mean=stats.get("mean", [0.5] * 3), rgb_std=stats.get("std", [0.25] * 3))
            model = build_model(model_cfg)
        mc = model.cfg
        size = (mc.height, mc.width)
        train_ds = PairDataset(data, "train", size, max_pairs)
        if len(train_ds) == 0:
            raise DepthError(f"{data}: the train split holds no pairs to train on")
        if not bool(valid_mask(torch.from_numpy(train_ds.depth)).any()):
            raise DepthError(f"{data}: no train pair has a depth measurement (every pixel 0 or not finite), "
                             "nothing to train on")
        val_ds = PairDataset(data, "val", size, max_pairs) if info["splits"]["val"]["pairs"] else None
        if val_ds is not None:
            # checked before training, not after the first epoch: the validation must give numbers
            _check_evaluable(val_ds, data, mc.min_depth, mc.max_depth, "the val split")
        model = model.to(device)
        channels_last = cfg.channels_last and device.type == "cpu"
        if channels_last:
            # torch's overloads of Module.to omit memory_format, which Module.to takes (its docs)
            model = model.to(memory_format=torch.channels_last)  # type: ignore[call-overload]
        opt = torch.optim.AdamW(model.parameters(), lr=cfg.lr, weight_decay=cfg.weight_decay)
        steps_per_epoch = math.ceil(len(train_ds) / cfg.batch_size)
        total = steps_per_epoch * cfg.epochs
        sched = torch.optim.lr_scheduler.LambdaLR(
            opt, lambda s: 0.1 + 0.9 * 0.5 * (1 + math.cos(math.pi * min(s, total) / total)))
        gen = torch.Generator().manual_seed(cfg.seed)
        history: dict[str, list[float]] = {"step_loss": [], "epoch_loss": [], "val_loss": []}
        metrics: dict[str, float] = {}
        bar = None
        if progress:
            from tqdm import tqdm
            bar = tqdm(total=total, unit="step", desc="init" if init is None else "fine-tune", disable=None)
        t0 = time.perf_counter()
        samples = 0
        for epoch in range(cfg.epochs):
            model.train()
            losses = []
            for rgb, depth in train_ds.batches(cfg.batch_size, shuffle=True, generator=gen, flip=cfg.flip):
                loss = train_step(model, opt, rgb.to(device), depth.to(device), cfg.loss, channels_last)
                sched.step()
                losses.append(loss)
                samples += rgb.shape[0]
                if bar is not None:
                    bar.update(1)
                    bar.set_postfix(epoch=epoch + 1, loss=f"{loss:.4f}")
            history["step_loss"] += losses
            history["epoch_loss"].append(float(np.mean(losses)))
            if val_ds is not None:
                vl, metrics = _evaluate_dataset(model, val_ds, device, cfg.batch_size, cfg.loss, channels_last)
                history["val_loss"].append(vl)
                if bar is not None:
                    bar.set_postfix(epoch=epoch + 1, loss=f"{history['epoch_loss'][-1]:.4f}", val=f"{vl:.4f}",
                                    absrel=f"{metrics['abs_rel']:.3f}")
        seconds = time.perf_counter() - t0
        if bar is not None:
            bar.close()
        # torch's overloads of Module.to omit memory_format (as above)
        model = model.to("cpu").to(memory_format=torch.contiguous_format)  # type: ignore[call-overload]
        train_d = cfg.to_dict()
        # no wall-clock value in the checkpoint: the same data and seed give the same file
        train_d.update({"device": device.type, "samples": samples,
                        "weights_sha256": weights_hash(model)})
        save_checkpoint(out, model, data=_data_provenance(data, info), train=train_d,
                        metrics={"train": {"loss": history["epoch_loss"][-1], "pairs": len(train_ds)},
                                 **({"val": metrics} if metrics else {})},
                        history=history, init=init_prov, force=True, inputs=inputs)
    png = None
    if plot:
        png = out.with_suffix(".loss.png")
        plot_losses(history, png, title=f"{out.name} ({'fine-tune' if init else 'pretrain'})")
    return TrainResult(out, png, metrics, history, seconds, samples, len(train_ds),
                       len(val_ds) if val_ds is not None else 0, {"weights_sha256": train_d["weights_sha256"]})


@torch.no_grad()
def _evaluate_dataset(model: FastDepth, ds: PairDataset, device: torch.device, batch_size: int, loss_name: str,
                      channels_last: bool) -> tuple[float, dict[str, float]]:
    """Mean loss and metrics at the network's resolution (the validation during training)."""
    model.eval()
    m = DepthMetrics(model.cfg.min_depth, model.cfg.max_depth)
    total, n = 0.0, 0
    for rgb, depth in ds.batches(batch_size):
        x = model.normalise(rgb.to(device))
        if channels_last:
            x = x.contiguous(memory_format=torch.channels_last)
        pred = model(x)
        depth = depth.to(device)
        total += float(LOSSES[loss_name](pred, depth)) * rgb.shape[0]
        n += rgb.shape[0]
        m.update(pred, depth)
    model.train()
    return total / max(n, 1), m.result()


def evaluate_depth(data: str | os.PathLike[str], ckpt: str | os.PathLike[str], *, split: str = "test",
                   batch_size: int = 16, device: str = "auto", threads: int | None = 1,
                   max_pairs: int | None = None, progress: bool = False) -> dict[str, Any]:
    """Depth metrics of a checkpoint on a split, at the camera's resolution: exactly the
    depth the monocular SLAM would get (:class:`~replay.depth.infer.DepthSource`).

    Returns:
        {split, pairs, scenes, checkpoint, data, metrics: {abs_rel, …, pixels}}.

    Raises:
        DepthError: an empty split (or ``max_pairs`` < 1), a split without a valid ground-truth
            pixel, a bad batch size or thread count, a bad dataset or checkpoint.
    """
    check_max_pairs(max_pairs)
    if isinstance(batch_size, bool) or not isinstance(batch_size, int) or batch_size < 1:
        raise DepthError(f"batch size must be at least 1, got {batch_size!r}")
    if threads is not None and (isinstance(threads, bool) or not isinstance(threads, int) or threads < 1):
        raise DepthError(f"threads must be at least 1, got {threads!r}")
    info = read_info(data)
    if split not in info["splits"]:
        raise DepthError(f"unknown split {split!r}: valid splits are {', '.join(info['splits'])}")
    if info["splits"][split]["pairs"] == 0:
        nonempty = [k for k, v in info["splits"].items() if v["pairs"]]
        raise DepthError(f"{data}: the {split} split is empty (pairs in {', '.join(nonempty)}); "
                         f"pass --split or rebuild with test scenes")
    with pinned_threads(threads):
        model, ck = load_checkpoint(ckpt)
        src = DepthSource(model, pick_device(device), str(ckpt), threads)
        ds = PairDataset(data, split, None, max_pairs)
        _check_evaluable(ds, data, model.cfg.min_depth, model.cfg.max_depth, f"the {split} split")
        m = DepthMetrics(model.cfg.min_depth, model.cfg.max_depth)
        bar = None
        if progress:
            from tqdm import tqdm
            bar = tqdm(total=len(ds), unit="pair", desc=f"eval {split}", disable=None)
        for s in range(0, len(ds), batch_size):
            rgb = ds.rgb[s: s + batch_size].transpose(0, 2, 3, 1)
            pred = np.stack(src.predict_many(list(rgb)))
            m.update(torch.from_numpy(pred), torch.from_numpy(ds.depth[s: s + batch_size, 0]))
            if bar is not None:
                bar.update(len(rgb))
        if bar is not None:
            bar.close()
    if m.pixels == 0:  # _check_evaluable saw the same pixels: never NaN metrics
        raise DepthError(f"{data}: the {split} split has no valid ground-truth pixel to evaluate")
    scenes = (ck.get("data") or {}).get("scenes")
    return {"split": split, "pairs": len(ds), "scenes": info["splits"][split]["scenes"], "checkpoint": str(ckpt),
            "data": str(data), "trained_on": scenes.get("train") if isinstance(scenes, dict) else None,
            "metrics": m.result()}


def plot_losses(history: dict[str, list[float]], path: str | os.PathLike[str], title: str = "") -> Path:
    """The loss curve: every step (faint), the epoch means, the validation loss."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    steps = history["step_loss"]
    n_ep = max(len(history["epoch_loss"]), 1)
    per = len(steps) / n_ep
    fig, ax = plt.subplots(figsize=(6, 3.6), dpi=110)
    ax.plot(np.arange(1, len(steps) + 1), steps, color="0.75", lw=0.8, label="step")
    ep_x = [per * (i + 1) for i in range(len(history["epoch_loss"]))]
    ax.plot(ep_x, history["epoch_loss"], "o-", color="C0", label="train (epoch mean)")
    if history.get("val_loss"):
        ax.plot(ep_x[: len(history["val_loss"])], history["val_loss"], "s-", color="C1", label="val")
    ax.set_xlabel("step")
    ax.set_ylabel("loss")
    ax.set_title(title)
    ax.grid(alpha=0.3)
    ax.legend()
    fig.tight_layout()
    tmp = Path(str(path) + ".tmp.png")
    fig.savefig(tmp)
    plt.close(fig)
    os.replace(tmp, path)
    return Path(path)
