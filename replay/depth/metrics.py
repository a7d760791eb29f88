"""Depth metrics (Eigen et al. 2014) over valid pixels: AbsRel, SqRel, RMSE, RMSElog, δ thresholds.

Every metric is a mean over all valid pixels of a whole split (not a mean of
per-image means), so one number does not depend on how frames are batched.
"""

from __future__ import annotations

import math

import numpy as np
import torch

NAMES = ("abs_rel", "sq_rel", "rmse", "rmse_log", "delta1", "delta2", "delta3")


def evaluated(target: torch.Tensor, min_depth: float, max_depth: float) -> torch.Tensor:
    """The ground-truth pixels the metrics use: finite and in [min_depth, max_depth]."""
    return torch.isfinite(target) & (target >= min_depth) & (target <= max_depth)


def valid_pixels(target: torch.Tensor | np.ndarray, min_depth: float = 0.05, max_depth: float = 10.0) -> int:
    """How many ground-truth pixels the metrics would use (0: they would all be NaN)."""
    t = torch.from_numpy(target) if isinstance(target, np.ndarray) else target
    return int(evaluated(t, min_depth, max_depth).sum())


class DepthMetrics:
    """Running sums of the depth metrics; ``update`` per batch, ``result`` at the end.

    Args:
        min_depth, max_depth: ground truth outside this range is not evaluated;
            predictions are clamped into it.
    """

    def __init__(self, min_depth: float = 0.05, max_depth: float = 10.0):
        self.min_depth, self.max_depth = min_depth, max_depth
        self.sums = {k: 0.0 for k in ("abs_rel", "sq_rel", "se", "se_log", "d1", "d2", "d3")}
        self.pixels = 0

    @torch.no_grad()
    def update(self, pred: torch.Tensor, target: torch.Tensor) -> None:
        """Add a batch: ``pred`` and ``target`` of the same shape, metres; target 0 = missing."""
        mask = evaluated(target, self.min_depth, self.max_depth)
        t = target[mask].double()
        p = pred[mask].double().clamp(self.min_depth, self.max_depth)
        if t.numel() == 0:
            return
        ratio = torch.maximum(p / t, t / p)
        s = self.sums
        s["abs_rel"] += float(((p - t).abs() / t).sum())
        s["sq_rel"] += float(((p - t) ** 2 / t).sum())
        s["se"] += float(((p - t) ** 2).sum())
        s["se_log"] += float(((p.log() - t.log()) ** 2).sum())
        s["d1"] += float((ratio < 1.25).sum())
        s["d2"] += float((ratio < 1.25 ** 2).sum())
        s["d3"] += float((ratio < 1.25 ** 3).sum())
        self.pixels += t.numel()

    def result(self) -> dict[str, float]:
        """The metrics (NaN where no pixel was valid) and ``pixels``."""
        n = self.pixels
        if n == 0:
            return {**{k: math.nan for k in NAMES}, "pixels": 0}
        s = self.sums
        return {"abs_rel": s["abs_rel"] / n, "sq_rel": s["sq_rel"] / n, "rmse": math.sqrt(s["se"] / n),
                "rmse_log": math.sqrt(s["se_log"] / n), "delta1": s["d1"] / n, "delta2": s["d2"] / n,
                "delta3": s["d3"] / n, "pixels": n}


def depth_metrics(pred: torch.Tensor, target: torch.Tensor, min_depth: float = 0.05,
                  max_depth: float = 10.0) -> dict[str, float]:
    """The metrics of one prediction against its ground truth."""
    m = DepthMetrics(min_depth, max_depth)
    m.update(pred, target)
    return m.result()
