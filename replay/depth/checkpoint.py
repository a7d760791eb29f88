"""Checkpoints: weights plus the model config, the data trained on, and the metrics reached.

A checkpoint holds plain values only (tensors, dicts, lists, strings, numbers),
so it loads with ``torch.load(..., weights_only=True)``: a file that needs
unpickling arbitrary objects is refused, never executed.
"""

from __future__ import annotations

import os
import pickle
import warnings
from pathlib import Path
from typing import Any

import torch

from replay.depth.config import ModelConfig
from replay.depth.errors import DepthError
from replay.depth.model import FastDepth, build_model

FORMAT = "vslam-depth-checkpoint"
FORMAT_VERSION = 1


def save_checkpoint(path: str | os.PathLike[str], model: FastDepth, *, data: dict[str, Any],
                    train: dict[str, Any], metrics: dict[str, Any], history: dict[str, Any],
                    init: dict[str, Any] | None = None, force: bool = False) -> Path:
    """Write a checkpoint atomically (temp file, then rename).

    Args:
        data: provenance of the training data (path, fingerprint, scenes, pairs).
        train: the TrainConfig as a dict.
        metrics: validation metrics at the end of training.
        history: loss per step and per epoch.
        init: the provenance of the checkpoint fine-tuned from (None for pretraining).

    Raises:
        LogError: the file exists without ``force``.
    """
    from replay import __version__
    from replay.log.output import atomic_output

    state = {k: v.detach().to("cpu").contiguous() for k, v in model.state_dict().items()}
    ckpt = {"format": FORMAT, "version": FORMAT_VERSION, "model": model.cfg.to_dict(), "state_dict": state,
            "data": data, "train": train, "metrics": metrics, "history": history, "init": init,
            "versions": {"vslam-explore": __version__, "torch": str(torch.__version__)}}
    with atomic_output(path, force) as tmp:
        torch.save(ckpt, tmp)
    return Path(path)


def read_checkpoint(path: str | os.PathLike[str]) -> dict[str, Any]:
    """The checkpoint's contents (weights on the CPU), checked for format.

    Raises:
        DepthError: missing, not a checkpoint, holds pickled objects, another format.
    """
    p = Path(path)
    if not p.is_file():
        raise DepthError(f"{p}: no such checkpoint")
    try:
        with warnings.catch_warnings():
            # torch's note on a legacy (non-zip) file's pickle protocol: the refusal below says it all
            warnings.filterwarnings("ignore", message="Detected pickle protocol", category=UserWarning)
            ckpt = torch.load(p, map_location="cpu", weights_only=True)
    except pickle.UnpicklingError as err:
        if "Unsupported global" not in str(err):
            raise DepthError(f"{p}: not a torch checkpoint (it does not unpickle)") from err
        raise DepthError(f"{p}: refused: the file holds pickled objects beyond tensors and plain values "
                         f"(torch.load weights_only=True); only load checkpoints written by train-depth") from err
    except (RuntimeError, EOFError, OSError, ValueError) as err:
        raise DepthError(f"{p}: not a torch checkpoint ({str(err).splitlines()[0] if str(err) else type(err).__name__})") from err
    if not isinstance(ckpt, dict) or ckpt.get("format") != FORMAT:
        raise DepthError(f"{p}: not a depth-network checkpoint (no {FORMAT!r} format tag)")
    if ckpt.get("version") != FORMAT_VERSION:
        raise DepthError(f"{p}: checkpoint format v{ckpt.get('version')} is not v{FORMAT_VERSION}")
    return ckpt


def load_checkpoint(path: str | os.PathLike[str]) -> tuple[FastDepth, dict[str, Any]]:
    """The network (on the CPU, in eval mode) and the checkpoint's contents.

    Raises:
        DepthError: as :func:`read_checkpoint`, or a checkpoint of another architecture.
    """
    ckpt = read_checkpoint(path)
    try:
        cfg = ModelConfig.from_dict(dict(ckpt["model"]))
    except DepthError as err:
        raise DepthError(f"{path}: {err}") from err
    model = build_model(cfg)
    try:
        model.load_state_dict(ckpt["state_dict"], strict=True)
    except (RuntimeError, KeyError) as err:
        raise DepthError(f"{path}: the weights do not fit a {cfg.arch} network of this config "
                         f"(another architecture?): {str(err).splitlines()[0]}") from err
    model.eval()
    return model, ckpt


def provenance(path: str | os.PathLike[str], ckpt: dict[str, Any]) -> dict[str, Any]:
    """What a fine-tuned checkpoint records of its parent: path, data, metrics, its own parent."""
    return {"path": str(path), "data": ckpt.get("data"), "metrics": ckpt.get("metrics"), "init": ckpt.get("init")}
