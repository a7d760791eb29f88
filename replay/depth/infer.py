"""Inference: the monocular mode's depth source (RGB → metric depth at the camera's size)."""

from __future__ import annotations

import os
from contextlib import contextmanager
from typing import Iterator, Sequence

import cv2
import numpy as np
import torch

from replay.depth.data import resize_rgb
from replay.depth.errors import DepthError
from replay.depth.model import FastDepth


@contextmanager
def pinned_threads(n: int | None) -> Iterator[None]:
    """torch's intra-op CPU threads set to ``n`` (None: left as they are) for the block."""
    if n is None or n == torch.get_num_threads():
        yield
        return
    old = torch.get_num_threads()
    torch.set_num_threads(n)
    try:
        yield
    finally:
        torch.set_num_threads(old)


def pick_device(device: str = "auto") -> torch.device:
    """``auto``: CUDA when present, else the CPU."""
    if device == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    if device == "cuda" and not torch.cuda.is_available():
        raise DepthError("device cuda asked for, but torch sees no CUDA device")
    return torch.device(device)


class DepthSource:
    """Callable RGB (H, W, 3) uint8 → depth (H, W) float32 metres, any H, W.

    The image is resized to the network's input, predicted, and the prediction
    resized back bilinearly. Deterministic: eval mode, no randomness, and on the
    CPU a pinned thread count (bit-identical results for the same input). One
    thread also keeps torch's OpenMP pool from fighting Open3D's beside it in the
    SLAM loop: unpinned, a call took 50× longer there.

    Args:
        model: the network (eval mode is set here).
        device: where it runs.
        ckpt_path: where it came from (for messages).
        threads: CPU threads for each call (None: torch's current setting).
    """

    def __init__(self, model: FastDepth, device: torch.device | str = "cpu", ckpt_path: str = "",
                 threads: int | None = 1):
        self.threads = threads
        self.device = torch.device(device)
        self.model = model.to(self.device).eval()
        self.cfg = model.cfg
        self.ckpt_path = ckpt_path
        self.channels_last = self.device.type == "cpu"
        if self.channels_last:
            # torch's overloads of Module.to omit memory_format, which Module.to takes (its docs)
            self.model = self.model.to(memory_format=torch.channels_last)  # type: ignore[call-overload]

    def _check(self, rgb: np.ndarray) -> None:
        if not isinstance(rgb, np.ndarray) or rgb.dtype != np.uint8 or rgb.ndim != 3 or rgb.shape[2] != 3:
            what = f"{rgb.dtype} {rgb.shape}" if isinstance(rgb, np.ndarray) else type(rgb).__name__
            raise DepthError(f"depth network input must be an (H, W, 3) uint8 RGB image, got {what}")
        if rgb.shape[0] < 8 or rgb.shape[1] < 8:
            raise DepthError(f"image {rgb.shape[1]}x{rgb.shape[0]} is too small for the depth network")

    def predict_many(self, images: Sequence[np.ndarray]) -> list[np.ndarray]:
        """Depth for several images (one batch); each output has its image's size."""
        for im in images:
            self._check(im)
        h, w = self.cfg.height, self.cfg.width
        x = np.stack([resize_rgb(im, h, w) for im in images]).transpose(0, 3, 1, 2)
        t = torch.from_numpy(np.ascontiguousarray(x)).to(self.device)
        if self.channels_last:
            t = t.contiguous(memory_format=torch.channels_last)
        with pinned_threads(self.threads if self.device.type == "cpu" else None):
            pred = self.model.predict(t)[:, 0].float().cpu().numpy()
        out = []
        for im, d in zip(images, pred):
            if d.shape != im.shape[:2]:
                d = cv2.resize(d, (im.shape[1], im.shape[0]), interpolation=cv2.INTER_LINEAR)
            out.append(np.ascontiguousarray(d, dtype=np.float32))
        return out

    def __call__(self, rgb: np.ndarray) -> np.ndarray:
        """Depth (H, W) float32 metres for one RGB image (H, W, 3) uint8."""
        return self.predict_many([rgb])[0]


def load_depth_source(ckpt_path: str | os.PathLike[str], device: str = "auto",
                      threads: int | None = 1) -> DepthSource:
    """The monocular mode's depth source from a ``train-depth`` checkpoint.

    Args:
        ckpt_path: the checkpoint.
        device: ``auto`` (CUDA when present), ``cpu`` or ``cuda``.
        threads: CPU threads per call, pinned (default 1).

    Returns:
        a callable RGB (H, W, 3) uint8 → depth (H, W) float32 metres.

    Raises:
        DepthError: missing or foreign checkpoint, another architecture.
    """
    from replay.depth.checkpoint import load_checkpoint

    model, _ = load_checkpoint(ckpt_path)
    return DepthSource(model, pick_device(device), str(ckpt_path), threads)
