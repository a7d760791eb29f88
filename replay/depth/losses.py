"""Training losses over valid pixels (target > 0): BerHu, L1 on log depth, scale-invariant log."""

from __future__ import annotations

import torch


def valid_mask(target: torch.Tensor) -> torch.Tensor:
    """Pixels with a depth measurement (0 and non-finite mean missing)."""
    return (target > 0) & torch.isfinite(target)


def berhu(pred: torch.Tensor, target: torch.Tensor, mask: torch.Tensor | None = None) -> torch.Tensor:
    """The reverse Huber loss (Laina et al. 2016): L1 below c, (x² + c²)/2c above, c = max|x|/5."""
    mask = valid_mask(target) if mask is None else mask
    diff = (pred - target)[mask].abs()
    if diff.numel() == 0:
        return pred.sum() * 0.0
    c = (0.2 * diff.max()).detach().clamp_min(1e-6)
    return torch.where(diff <= c, diff, (diff * diff + c * c) / (2 * c)).mean()


def silog(pred: torch.Tensor, target: torch.Tensor, mask: torch.Tensor | None = None,
          variance_focus: float = 0.85) -> torch.Tensor:
    """Scale-invariant log loss (Eigen et al. 2014, eq. 4; λ = variance_focus), as sqrt·10 (BTS)."""
    mask = valid_mask(target) if mask is None else mask
    d = torch.log(pred[mask].clamp_min(1e-3)) - torch.log(target[mask])
    if d.numel() == 0:
        return pred.sum() * 0.0
    return 10.0 * torch.sqrt((d * d).mean() - variance_focus * d.mean() ** 2 + 1e-8)


def logl1(pred: torch.Tensor, target: torch.Tensor, mask: torch.Tensor | None = None) -> torch.Tensor:
    """Mean |log pred − log target|: a relative error, so near and far pixels weigh alike,
    as in AbsRel and the δ thresholds (BerHu in metres lets the far pixels dominate)."""
    mask = valid_mask(target) if mask is None else mask
    d = torch.log(pred[mask].clamp_min(1e-3)) - torch.log(target[mask])
    if d.numel() == 0:
        return pred.sum() * 0.0
    return d.abs().mean()


LOSSES = {"berhu": berhu, "logl1": logl1, "silog": silog}
