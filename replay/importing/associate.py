"""Streaming RGB–depth association: the TUM ``associate.py`` rule without holding a recording.

``associate.py`` takes every (rgb, depth) pair closer than ``max_difference`` in time,
sorted by that difference, and keeps a pair when neither image is used yet.  Pairs can only
compete within a run of stamps whose neighbours are closer than ``max_dt``, so a run that
is over (its last stamp is ``max_dt`` before the next one, and both streams have moved on)
is matched on its own with the same result as matching the whole recording at once.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any


@dataclass
class Associator:
    max_dt_ns: int
    max_pending: int = 1024          # a run this long is cut at its widest gap (huge max_dt)
    rgb: list[tuple[int, Any]] = field(default_factory=list)
    depth: list[tuple[int, Any]] = field(default_factory=list)
    last: dict[str, int] = field(default_factory=dict)
    unpaired_rgb: int = 0
    unpaired_depth: int = 0
    forced_cuts: int = 0

    def push(self, kind: str, stamp_ns: int, item: Any) -> list[tuple[int, Any, int, Any]]:
        """Add an image (``kind`` "rgb" or "depth"); returns the pairs now final, in time order."""
        (self.rgb if kind == "rgb" else self.depth).append((stamp_ns, item))
        self.last[kind] = max(stamp_ns, self.last.get(kind, stamp_ns))
        if len(self.last) < 2:
            return self._maybe_force()
        watermark = min(self.last.values())  # neither stream sends an earlier stamp any more
        return self._release(watermark - 2 * self.max_dt_ns)

    def finish(self) -> list[tuple[int, Any, int, Any]]:
        """Every pair left; what is not paired is counted."""
        return self._match(len(self.rgb), len(self.depth))

    def _maybe_force(self) -> list:
        if len(self.rgb) + len(self.depth) <= self.max_pending:
            return []
        # only one stream so far: nothing can pair with what is this old
        kind_items = self.rgb or self.depth
        n = len(kind_items) // 2
        if self.rgb:
            self.unpaired_rgb += n
        else:
            self.unpaired_depth += n
        del kind_items[:n]
        return []

    def _release(self, limit_ns: int) -> list:
        stamps = sorted([s for s, _ in self.rgb] + [s for s, _ in self.depth])
        cut = None  # the largest stamp < limit after which the next stamp is >= max_dt away
        for i, s in enumerate(stamps):
            if s >= limit_ns:
                break
            nxt = stamps[i + 1] if i + 1 < len(stamps) else None
            if nxt is None or nxt - s >= self.max_dt_ns:
                cut = s
        if cut is None and len(stamps) > self.max_pending:
            gaps = [(stamps[i + 1] - stamps[i], i) for i in range(len(stamps) // 2)]
            cut = stamps[max(gaps)[1]]
            self.forced_cuts += 1
        if cut is None:
            return []
        nr = sum(1 for s, _ in self.rgb if s <= cut)
        nd = sum(1 for s, _ in self.depth if s <= cut)
        return self._match(nr, nd)

    def _match(self, nr: int, nd: int) -> list:
        self.rgb.sort(key=lambda x: x[0])
        self.depth.sort(key=lambda x: x[0])
        rs, ds = self.rgb[:nr], self.depth[:nd]
        del self.rgb[:nr], self.depth[:nd]
        cand = []
        j0 = 0
        for i, (a, _) in enumerate(rs):
            while j0 < len(ds) and ds[j0][0] <= a - self.max_dt_ns:
                j0 += 1
            j = j0
            while j < len(ds) and ds[j][0] < a + self.max_dt_ns:
                cand.append((abs(a - ds[j][0]), a, ds[j][0], i, j))
                j += 1
        cand.sort()
        used_r, used_d, pairs = set(), set(), []
        for _, _, _, i, j in cand:
            if i not in used_r and j not in used_d:
                used_r.add(i)
                used_d.add(j)
                pairs.append((rs[i][0], rs[i][1], ds[j][0], ds[j][1]))
        self.unpaired_rgb += len(rs) - len(used_r)
        self.unpaired_depth += len(ds) - len(used_d)
        pairs.sort(key=lambda p: (p[0], p[2]))
        return pairs
