"""FastDepth-like FCNN (Wofk et al., ICRA 2019): MobileNet encoder, NNConv5 decoder, additive skips.

The network maps a normalised RGB batch (N, 3, H, W) to metric depth (N, 1, H, W).
H and W are multiples of 32; :class:`~replay.depth.config.ModelConfig` says which.
"""

from __future__ import annotations

import math

import torch
from torch import nn
from torch.nn import functional as F

from replay.depth.config import ModelConfig


def _ch(c: int, mult: float) -> int:
    """MobileNet's width multiplier, rounded to 8 channels (at least 8)."""
    return max(8, int(round(c * mult / 8.0)) * 8)


def conv_bn(cin: int, cout: int, stride: int) -> nn.Sequential:
    return nn.Sequential(nn.Conv2d(cin, cout, 3, stride, 1, bias=False), nn.BatchNorm2d(cout), nn.ReLU(inplace=True))


def depthwise_separable(cin: int, cout: int, stride: int, kernel: int = 3) -> nn.Sequential:
    """MobileNet's block: depthwise k×k conv, then pointwise 1×1 conv, each with BN + ReLU."""
    pad = kernel // 2
    return nn.Sequential(
        nn.Conv2d(cin, cin, kernel, stride, pad, groups=cin, bias=False), nn.BatchNorm2d(cin), nn.ReLU(inplace=True),
        nn.Conv2d(cin, cout, 1, 1, 0, bias=False), nn.BatchNorm2d(cout), nn.ReLU(inplace=True))


# MobileNet v1 (Howard et al. 2017): (out channels, stride) after the first 3×3 conv (32, stride 2)
_ENCODER = [(64, 1), (128, 2), (128, 1), (256, 2), (256, 1), (512, 2),
            (512, 1), (512, 1), (512, 1), (512, 1), (512, 1), (1024, 2), (1024, 1)]
# FastDepth's skips: encoder outputs at 1/2, 1/4, 1/8 join the decoder at the same scale
_SKIPS = (1, 3, 5)


class FastDepth(nn.Module):
    """The depth network; ``forward`` returns metric depth (m), positive, unclamped."""

    rgb_mean: torch.Tensor  # buffers (register_buffer), (1, 3, 1, 1)
    rgb_std: torch.Tensor

    def __init__(self, cfg: ModelConfig):
        super().__init__()
        self.cfg = cfg
        m = cfg.width_mult
        layers: list[nn.Module] = [conv_bn(3 + 2 * cfg.coords, _ch(32, m), 2)]
        cin = _ch(32, m)
        for cout, stride in _ENCODER:
            layers.append(depthwise_separable(cin, _ch(cout, m), stride))
            cin = _ch(cout, m)
        self.encoder = nn.ModuleList(layers)
        # NNConv5: five (5×5 depthwise-separable conv → nearest ×2) stages, 1024→512→256→128→64→32
        dec = [_ch(c, m) for c in (1024, 512, 256, 128, 64, 32)]
        self.decoder = nn.ModuleList(depthwise_separable(dec[i], dec[i + 1], 1, kernel=5) for i in range(5))
        self.head = nn.Conv2d(dec[-1], 1, 1)
        self.register_buffer("rgb_mean", torch.tensor(cfg.rgb_mean, dtype=torch.float32).view(1, 3, 1, 1))
        self.register_buffer("rgb_std", torch.tensor(cfg.rgb_std, dtype=torch.float32).view(1, 3, 1, 1))
        self._init_weights()

    def _init_weights(self) -> None:
        for mod in self.modules():
            if isinstance(mod, nn.Conv2d):
                nn.init.kaiming_normal_(mod.weight, mode="fan_out", nonlinearity="relu")
                if mod.bias is not None:
                    nn.init.zeros_(mod.bias)
            elif isinstance(mod, nn.BatchNorm2d):
                nn.init.ones_(mod.weight)
                nn.init.zeros_(mod.bias)
        # start near a typical indoor depth: softplus(b) = 2.5 m
        nn.init.normal_(self.head.weight, std=1e-3)
        assert self.head.bias is not None  # the head is made with a bias
        nn.init.constant_(self.head.bias, math.log(math.expm1(2.5)))

    def normalise(self, rgb_u8: torch.Tensor) -> torch.Tensor:
        """(N, 3, H, W) uint8 (or float in [0, 255]) → the network's input."""
        return (rgb_u8.float() / 255.0 - self.rgb_mean) / self.rgb_std

    def coordinates(self, x: torch.Tensor) -> torch.Tensor:
        """x with its pixels' image coordinates appended as 2 channels, each in [-1, 1]
        (column, row), in x's dtype, device and memory format."""
        n, _, h, w = x.shape
        ys = torch.linspace(-1.0, 1.0, h, dtype=x.dtype, device=x.device).view(1, 1, h, 1).expand(n, 1, h, w)
        xs = torch.linspace(-1.0, 1.0, w, dtype=x.dtype, device=x.device).view(1, 1, 1, w).expand(n, 1, h, w)
        out = torch.cat([x, xs, ys], dim=1)
        if x.is_contiguous(memory_format=torch.channels_last) and not x.is_contiguous():
            out = out.contiguous(memory_format=torch.channels_last)
        return out

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        if self.cfg.coords:
            x = self.coordinates(x)
        skips = []
        for i, layer in enumerate(self.encoder):
            x = layer(x)
            if i in _SKIPS:
                skips.append(x)
        for i, stage in enumerate(self.decoder):
            x = F.interpolate(stage(x), scale_factor=2.0, mode="nearest")
            if 1 <= i <= 3:
                x = x + skips[3 - i]
        return F.softplus(self.head(x))

    @torch.no_grad()
    def predict(self, rgb_u8: torch.Tensor) -> torch.Tensor:
        """Depth (N, 1, H, W) in [min_depth, max_depth] from uint8 RGB (N, 3, H, W) at the input size."""
        return self(self.normalise(rgb_u8)).clamp_(self.cfg.min_depth, self.cfg.max_depth)


def build_model(cfg: ModelConfig) -> FastDepth:
    """A freshly initialised network (seed torch first for reproducible weights)."""
    return FastDepth(cfg)


