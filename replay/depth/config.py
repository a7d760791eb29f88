"""The depth network's and the training loop's configuration (plain dataclasses).

Both are stored whole in every checkpoint as dicts of plain values, so a
checkpoint loads with ``torch.load(..., weights_only=True)``.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field, fields
from typing import Any

from replay.config import param
from replay.depth.errors import DepthError

ARCH = "fastdepth"
ARCH_VERSION = 1
# MobileNet halves the image five times: the input must divide by 2**5.
STRIDE = 32
# the training losses of replay.depth.losses.LOSSES, by name
LOSS_NAMES = ("berhu", "logl1", "silog")


@dataclass
class ModelConfig:
    """A FastDepth-like FCNN (Wofk et al. 2019): MobileNet encoder, NNConv5 decoder, additive skips.

    Attributes:
        height, width: network input size (pixels); multiples of 32.
        width_mult: MobileNet width multiplier (1.0 = FastDepth's channels).
        min_depth, max_depth: predictions are clamped to this range (m).
        rgb_mean, rgb_std: input normalisation, per channel on [0, 1] (from the dataset's stats).
        coords: two more input channels holding each pixel's normalised image coordinates
            (CoordConv, Liu et al. 2018; the input half of CAM-Convs, Facil et al. 2019). A
            fully-convolutional net cannot otherwise tell where in the image a pixel is, and
            with the camera at a fixed height and pitch the image row is what fixes the
            floor's depth. Checkpoints written before this field existed load with False.
    """

    arch: str = ARCH
    version: int = ARCH_VERSION
    height: int = 128
    width: int = 160
    width_mult: float = 1.0
    min_depth: float = 0.05
    max_depth: float = 10.0
    rgb_mean: list[float] = field(default_factory=lambda: [0.5, 0.5, 0.5])
    rgb_std: list[float] = field(default_factory=lambda: [0.25, 0.25, 0.25])
    coords: bool = True

    def __post_init__(self) -> None:
        self.validate()

    def validate(self) -> None:
        """Raises DepthError naming the bad field."""
        if self.arch != ARCH or self.version != ARCH_VERSION:
            raise DepthError(f"model architecture {self.arch!r} v{self.version} is not this package's "
                             f"{ARCH!r} v{ARCH_VERSION}")
        for name in ("height", "width"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int) or v < STRIDE or v % STRIDE:
                raise DepthError(f"model input {name} {v!r} is not a positive multiple of {STRIDE} "
                                 f"(the encoder halves the image 5 times)")
        if not 0.0 < self.width_mult <= 4.0:
            raise DepthError(f"model width_mult {self.width_mult!r} must be in (0, 4]")
        if not 0.0 < self.min_depth < self.max_depth:
            raise DepthError(f"model depth range [{self.min_depth}, {self.max_depth}] is empty")
        if not isinstance(self.coords, bool):
            raise DepthError(f"model coords {self.coords!r} must be true or false")
        for name in ("rgb_mean", "rgb_std"):
            v = getattr(self, name)
            numbers = isinstance(v, (list, tuple)) and all(
                isinstance(x, (int, float)) and not isinstance(x, bool) and math.isfinite(x) for x in v)
            if not numbers or len(v) != 3:
                raise DepthError(f"model {name} {v!r} must be 3 finite numbers")
        if min(self.rgb_std) <= 0:
            raise DepthError("model rgb_mean / rgb_std need 3 values, std > 0")

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> "ModelConfig":
        """Raises DepthError on unknown keys or bad values."""
        # a config stored before `coords` existed describes a network without the channels
        return _from_dict(cls, {"coords": False, **d}, "model")


@dataclass
class TrainConfig:
    """The training (or fine-tuning) run: the ``depth.*`` keys of ``train-depth --set``.

    Attributes:
        epochs, batch_size, lr, weight_decay: Adam(W) with a cosine schedule to lr/10.
        loss: ``berhu`` (Laina et al. 2016), ``silog`` (scale-invariant, Eigen et al. 2014) or
            ``logl1`` (L1 on log depth: the relative error AbsRel and δ measure).
        seed: weights' init, shuffling and augmentation.
        threads: CPU threads (pinned: weights differ between thread counts).
        device: ``auto`` (CUDA when present), ``cpu`` or ``cuda``.
        channels_last: NHWC memory format (faster CPU convolutions).
        flip: random horizontal flips.
    """

    epochs: int = param(10, "passes over the train split", range=(1, None))
    batch_size: int = param(16, "pairs per step", range=(1, None))
    lr: float = param(1e-3, "peak learning rate (cosine schedule down to lr/10)", range=(1e-12, None))
    weight_decay: float = param(1e-4, "AdamW weight decay", range=(0.0, None))
    loss: str = param("berhu", "training loss (docs/depth.md)", choices=LOSS_NAMES)
    seed: int = param(0, "seed of the weights, shuffling and flips", range=(0, None))
    threads: int = param(1, "CPU threads, pinned (weights differ between thread counts)", range=(1, None))
    device: str = param("auto", "auto (CUDA when present), cpu or cuda", choices=("auto", "cpu", "cuda"))
    channels_last: bool = param(True, "NHWC memory format (faster CPU convolutions)")
    flip: bool = param(True, "random horizontal flips")

    def __post_init__(self) -> None:
        if self.loss not in LOSS_NAMES:
            raise DepthError(f"unknown loss {self.loss!r}: valid losses are {', '.join(LOSS_NAMES)}")
        if self.device not in ("auto", "cpu", "cuda"):
            raise DepthError(f"unknown device {self.device!r}: valid devices are auto, cpu, cuda")
        for name in ("epochs", "batch_size", "threads"):
            if getattr(self, name) < 1:
                raise DepthError(f"train {name} must be >= 1, got {getattr(self, name)}")
        if not self.lr > 0 or not math.isfinite(self.lr):
            raise DepthError(f"train lr must be a finite number > 0, got {self.lr}")

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


def _from_dict(cls: type, d: dict[str, Any], what: str) -> Any:
    names = {f.name for f in fields(cls)}
    unknown = sorted(set(d) - names)
    if unknown:
        raise DepthError(f"{what} config has unknown key(s) {', '.join(unknown)}; "
                         f"valid keys: {', '.join(sorted(names))}")
    try:
        return cls(**d)
    except TypeError as err:
        raise DepthError(f"{what} config is malformed: {err}") from err
