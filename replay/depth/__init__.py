"""The depth network from logs: image–depth pair datasets (Parquet), a FastDepth-like FCNN,
training, fine-tuning, evaluation, and the monocular mode's depth source.

Public API (torch is imported on first use, so the dataset writer stays light):
:func:`load_depth_source`, :func:`write_dataset`, :class:`PairDataset`,
:class:`ModelConfig`, :class:`TrainConfig`, :func:`train_depth`,
:func:`evaluate_depth`, :func:`load_checkpoint`, :class:`DepthMetrics`,
:func:`berhu`, :func:`silog`, :class:`DepthError`.
"""

from __future__ import annotations

import importlib
from typing import Any

from replay.depth.errors import DepthError

_EXPORTS = {
    "load_depth_source": "replay.depth.infer", "DepthSource": "replay.depth.infer",
    "write_dataset": "replay.depth.dataset", "read_info": "replay.depth.dataset",
    "PairDataset": "replay.depth.data",
    "ModelConfig": "replay.depth.config", "TrainConfig": "replay.depth.config",
    "FastDepth": "replay.depth.model", "build_model": "replay.depth.model",
    "train_depth": "replay.depth.train", "evaluate_depth": "replay.depth.train",
    "TrainResult": "replay.depth.train",
    "load_checkpoint": "replay.depth.checkpoint", "save_checkpoint": "replay.depth.checkpoint",
    "DepthMetrics": "replay.depth.metrics", "depth_metrics": "replay.depth.metrics",
    "berhu": "replay.depth.losses", "silog": "replay.depth.losses",
}

__all__ = ["DepthError", *_EXPORTS]


def __getattr__(name: str) -> Any:
    if name in _EXPORTS:
        return getattr(importlib.import_module(_EXPORTS[name]), name)
    raise AttributeError(f"module 'replay.depth' has no attribute {name!r}")
