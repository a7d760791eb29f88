"""Place memory: an inverted index of the keyframes' ORB descriptors.

Finding a loop or a relocalisation by appearance means asking which of all the keyframes
looks like this view.  Matching the view's ORB descriptors against every keyframe's costs in
proportion to the keyframes (a few hundred in a 240 s session); RTAB-Map answers the question
from an inverted index of visual words, where each word votes for the keyframes it occurs in.

This index needs no trained vocabulary: it is multi-index hashing (Norouzi, Punjani and Fleet,
"Fast search in Hamming space with multi-index hashing", CVPR 2012).  A 256-bit ORB descriptor
is cut into 16 chunks of 16 bits, and each chunk value is a word: two descriptors within
Hamming distance 15 share at least one chunk exactly (pigeonhole), and the close matches that
loop closure relies on mostly do (docs/slam.md has the measured share).  A query descriptor
votes, chunk by chunk, for every keyframe holding the same value, weighted by the value's
inverse document frequency (a value common to many keyframes says little), and the keyframes
with the most votes are the shortlist that ORB matching, PnP and dense registration verify.
Deterministic: votes are summed in keyframe order.
"""

from __future__ import annotations

import numpy as np

CHUNKS = 16             # 16-bit chunks of a 32-byte ORB descriptor
WORDS = CHUNKS << 16    # chunk index << 16 | chunk value


class PlaceIndex:
    """Keyframe ids by the 16-bit chunks of their ORB descriptors."""

    def __init__(self) -> None:
        # one posting per (word, keyframe), word = chunk index << 16 | chunk value, sorted by
        # word and then by keyframe (keyframes come in increasing order); a word's postings
        # start at _start[word] and number _df[word]
        self._kids = np.zeros(0, np.int32)
        self._df = np.zeros(WORDS, np.int32)
        self._start = np.zeros(WORDS, np.int32)
        self._norm: list[float] = []  # per keyframe: sqrt of its number of words
        self.size = 0                 # keyframes added

    def add(self, kid: int, descriptors: np.ndarray) -> None:
        """Add keyframe ``kid`` (ids added in increasing order) with its (N, 32) uint8 descriptors."""
        if kid < self.size:
            raise ValueError(f"keyframe {kid} added after keyframe {self.size - 1}")
        words = np.unique(_words(descriptors))
        self._norm.extend([1.0] * (kid - self.size) + [max(1.0, float(np.sqrt(len(words))))])
        self.size = kid + 1
        if len(words) == 0:
            return
        # after every posting of the same word: a word's postings stay in keyframe order
        self._kids = np.insert(self._kids, self._start[words] + self._df[words], np.int32(kid))
        self._df[words] += 1
        np.cumsum(self._df[:-1], dtype=np.int32, out=self._start[1:])

    def scores(self, descriptors: np.ndarray) -> np.ndarray:
        """Votes per keyframe id (length :attr:`size`) for a view with these descriptors: each
        descriptor's chunk votes for every keyframe holding it, by log((N + 1) / df), and a
        keyframe's votes are divided by the square root of its number of words (tf-idf's
        normalisation: a keyframe of many features would otherwise win every vote)."""
        if len(descriptors) == 0 or self.size == 0:
            return np.zeros(self.size)
        q = _words(descriptors).ravel()
        df = self._df[q]
        keep = df > 0
        lo, df = self._start[q[keep]], df[keep]
        if len(df) == 0:
            return np.zeros(self.size)
        weight = np.log((self.size + 1.0) / df)
        # the postings lo[i] .. lo[i] + df[i] - 1 of every hit, each with its word's weight
        ends = np.cumsum(df)
        postings = np.repeat(lo - ends + df, df) + np.arange(int(ends[-1]))
        votes = np.bincount(self._kids[postings], weights=np.repeat(weight, df), minlength=self.size)
        return votes / np.asarray(self._norm)

    def shortlist(self, descriptors: np.ndarray, allowed: list[int], n: int) -> list[int]:
        """The ``n`` ids of ``allowed`` with the most votes, most first (ties: older first);
        keyframes with no vote are left out."""
        s = self.scores(descriptors)
        ranked = sorted((-float(s[k]), k) for k in allowed if k < self.size and s[k] > 0)
        return [k for _, k in ranked[:n]]


def _words(descriptors: np.ndarray) -> np.ndarray:
    """(N, 16) words of (N, 32) uint8 descriptors: chunk index << 16 | the chunk's value."""
    d = np.ascontiguousarray(descriptors, dtype=np.uint8)
    if d.ndim != 2 or d.shape[1] != 2 * CHUNKS:
        raise ValueError(f"ORB descriptors must be (N, {2 * CHUNKS}) uint8, got {d.shape}")
    return d.view("<u2").astype(np.int32) | (np.arange(CHUNKS, dtype=np.int32) << 16)
