"""A torch Dataset over a dataset folder's shards: one split, resized to the network's input.

Training code never parses files: ``PairDataset(root, "train", (128, 160))[i]``
is ``(rgb uint8 (3, H, W), depth float32 (1, H, W))``. The split's pairs are
decoded once into memory (about 143 kB a pair at 128×160), so that feeding the
network costs an index, not a decode; :meth:`PairDataset.batches` yields whole
shuffled batches without a per-sample Python loop.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Iterator

import cv2
import numpy as np
import torch

from replay.depth.dataset import SPLITS, read_info
from replay.depth.errors import DepthError


def resize_rgb(rgb: np.ndarray, height: int, width: int) -> np.ndarray:
    """RGB to the network's input size (area filter down, bilinear up)."""
    if rgb.shape[:2] == (height, width):
        return rgb
    shrink = rgb.shape[0] > height or rgb.shape[1] > width
    return cv2.resize(rgb, (width, height), interpolation=cv2.INTER_AREA if shrink else cv2.INTER_LINEAR)


def resize_depth(depth: np.ndarray, height: int, width: int) -> np.ndarray:
    """Depth to a size by nearest neighbour: no blending across edges or with missing (0) pixels."""
    if depth.shape[:2] == (height, width):
        return depth
    return cv2.resize(depth, (width, height), interpolation=cv2.INTER_NEAREST)


class PairDataset(torch.utils.data.Dataset):
    """The pairs of one split of a dataset folder.

    Args:
        root: the dataset folder (``vslam-replay dataset``'s output).
        split: train, val or test.
        size: (height, width) to resize to; None keeps the images' size (all must share it).
        max_pairs: keep the first ``max_pairs`` pairs only (quick experiments).

    Raises:
        DepthError: not a dataset, unknown split, ``max_pairs`` < 1, a missing or corrupt shard.
    """

    def __init__(self, root: str | os.PathLike[str], split: str = "train",
                 size: tuple[int, int] | None = (128, 160), max_pairs: int | None = None):
        import pyarrow.parquet as pq

        if split not in SPLITS:
            raise DepthError(f"unknown split {split!r}: valid splits are {', '.join(SPLITS)}")
        if max_pairs is not None and (isinstance(max_pairs, bool) or not isinstance(max_pairs, int) or max_pairs < 1):
            raise DepthError(f"max_pairs must be at least 1 (or None for every pair), got {max_pairs!r}")
        self.root = Path(root)
        self.info = read_info(root)
        self.split = split
        meta = self.info["splits"][split]
        n = meta["pairs"] if max_pairs is None else min(meta["pairs"], max_pairs)
        self.scenes: list[str] = []
        self.sessions: list[str] = []
        rgb_list: list[np.ndarray] = []
        depth_list: list[np.ndarray] = []
        for shard in meta["shards"]:
            if len(rgb_list) >= n:
                break
            path = self.root / shard
            try:
                f = pq.ParquetFile(path)
                for batch in f.iter_batches(batch_size=64, columns=["rgb", "depth", "height", "width",
                                                                    "scene", "session"]):
                    cols = batch.to_pydict()
                    for rgb_b, d_b, h, w, sc, se in zip(cols["rgb"], cols["depth"], cols["height"],
                                                        cols["width"], cols["scene"], cols["session"]):
                        if len(rgb_list) >= n:
                            break
                        rgb = np.frombuffer(rgb_b, np.uint8).reshape(h, w, 3)
                        depth = np.frombuffer(d_b, np.float32).reshape(h, w)
                        if size is not None:
                            rgb, depth = resize_rgb(rgb, *size), resize_depth(depth, *size)
                        elif rgb_list and rgb.shape != rgb_list[0].shape:
                            raise DepthError(f"{root}: images of several sizes; pass a size to resize them")
                        rgb_list.append(rgb)
                        depth_list.append(depth)
                        self.scenes.append(sc)
                        self.sessions.append(se)
            except (OSError, ValueError) as err:
                raise DepthError(f"{path}: cannot read the shard: {err}") from err
        if rgb_list:
            self.rgb = np.ascontiguousarray(np.stack(rgb_list).transpose(0, 3, 1, 2))   # N, 3, H, W
            self.depth = np.ascontiguousarray(np.stack(depth_list)[:, None])             # N, 1, H, W
        else:
            h, w = size if size is not None else (0, 0)
            self.rgb = np.zeros((0, 3, h, w), np.uint8)
            self.depth = np.zeros((0, 1, h, w), np.float32)

    def __len__(self) -> int:
        return self.rgb.shape[0]

    def __getitem__(self, i: int) -> tuple[torch.Tensor, torch.Tensor]:
        return torch.from_numpy(self.rgb[i]), torch.from_numpy(self.depth[i])

    @property
    def size(self) -> tuple[int, int]:
        return int(self.rgb.shape[2]), int(self.rgb.shape[3])

    def batch(self, index: torch.Tensor | np.ndarray) -> tuple[torch.Tensor, torch.Tensor]:
        """Pairs at ``index`` as batched tensors (uint8 (B, 3, H, W), float32 (B, 1, H, W))."""
        idx = np.asarray(index)
        return torch.from_numpy(self.rgb[idx]), torch.from_numpy(self.depth[idx])

    def batches(self, batch_size: int, *, shuffle: bool = False, generator: torch.Generator | None = None,
                flip: bool = False, drop_last: bool = False) -> Iterator[tuple[torch.Tensor, torch.Tensor]]:
        """One epoch of batches; shuffling and flips drawn from ``generator`` (reproducible)."""
        n = len(self)
        order = torch.randperm(n, generator=generator) if shuffle else torch.arange(n)
        stop = n - n % batch_size if drop_last else n
        for s in range(0, stop, batch_size):
            idx = order[s: s + batch_size].numpy()
            rgb, depth = self.batch(np.sort(idx) if not shuffle else idx)
            if flip:
                f = torch.rand(len(idx), generator=generator) < 0.5
                if bool(f.any()):
                    rgb, depth = rgb.clone(), depth.clone()
                    rgb[f] = rgb[f].flip(-1)
                    depth[f] = depth[f].flip(-1)
            yield rgb, depth
