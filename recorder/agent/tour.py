"""The frontier tour: how far the rest of the frontiers lie from each one.

explore_lite ranks frontiers one at a time (distance, size); in a large flat that leaves short
frontiers behind that cost a long way back later.  Tour-based exploration planners (Kulich,
Faigl and Přeučil 2011, "On distance utility in the exploration task"; Zhou et al. 2021, FUEL)
rank a frontier by the shortest tour that starts with it and visits the others.  Here that is
an extra cost term: ``explore.tour_scale`` × the length of the shortest open tour from the
frontier through every other ranked frontier, the distances measured on a coarse copy of the
planning map (8-connected, unknown cells at the planner's unknown cost); exact up to eight
frontiers (Held-Karp), beyond that nearest neighbour improved by 2-opt.  Nothing here reads a
clock or draws a random number; ties keep the frontiers' order.
"""

from __future__ import annotations

import math

import numpy as np
from scipy.sparse.csgraph import dijkstra

from recorder.agent.planner import PlanningMap, grid_graph

class CoarseMap:
    """A coarse copy of a :class:`PlanningMap` for distances between frontiers.

    A coarse cell is passable when any of its fine cells is (so a doorway the body fits
    through stays open), and costs the planner's unknown cost when every passable fine cell
    in it is unknown.  Distances are thereby a little short of the planner's, the same for
    every frontier.

    Args:
        pm: the planning map (its inflated obstacles are what blocks).
        cell: the coarse cell size (m); at least the planning map's.
    """

    def __init__(self, pm: PlanningMap, cell: float):
        k = max(1, int(round(cell / pm.resolution)))
        self.k = k
        self.step = k * pm.resolution
        H, W = pm.H, pm.W
        h, w = -(-H // k), -(-W // k)
        free = np.zeros((h * k, w * k), bool)
        free[:H, :W] = ~pm.blocked
        known = np.zeros((h * k, w * k), bool)
        known[:H, :W] = ~pm.blocked & ~pm.unknown
        self.free: np.ndarray = np.asarray(free.reshape(h, k, w, k).any(axis=(1, 3)))
        known_c = np.asarray(known.reshape(h, k, w, k).any(axis=(1, 3)))
        self.cost = np.where(known_c, 1.0, pm.unknown_cost)
        self.h, self.w = h, w
        self._pm = pm
        self._graph = grid_graph(self.free, self.cost, self.step, corner_cutting=True)

    def cell_of(self, xy: tuple[float, float], search: float = 1.0) -> int | None:
        """The coarse cell of a world point, or the nearest passable one within ``search`` (m)
        (ties: lowest index); None when there is none or the point is off the map."""
        fine = self._pm.index_of(*xy)
        if fine is None:
            return None
        r, c = divmod(fine, self._pm.W)
        r, c = r // self.k, c // self.k
        if self.free[r, c]:
            return r * self.w + c
        n = int(math.ceil(search / self.step))
        ra, rb, ca, cb = max(r - n, 0), min(r + n + 1, self.h), max(c - n, 0), min(c + n + 1, self.w)
        rr, cc = np.nonzero(self.free[ra:rb, ca:cb])
        if rr.size == 0:
            return None
        d2 = (rr + ra - r) ** 2 + (cc + ca - c) ** 2
        j = int(np.argmin(d2))
        if d2[j] > n * n:
            return None
        return int((rr[j] + ra) * self.w + cc[j] + ca)

    def distances(self, points: list[tuple[float, float]]) -> np.ndarray:
        """(N, N) grid distances (m) between the points; ``inf`` where no coarse path joins two
        (or a point has no passable cell near it)."""
        cells = [self.cell_of(p) for p in points]
        n = len(points)
        out = np.full((n, n), np.inf)
        have = [(i, c) for i, c in enumerate(cells) if c is not None]
        if not have:
            return out
        src = np.array([c for _, c in have], dtype=np.int64)
        d = np.atleast_2d(dijkstra(self._graph, directed=False, indices=src))
        for a, (i, _) in enumerate(have):
            for j, cj in have:
                out[i, j] = d[a, cj]
        np.fill_diagonal(out, 0.0)
        return out


_EXACT_MAX = 8  # up to this many points the tours are exact (Held-Karp), beyond it heuristic


def _exact_tours(dist: np.ndarray) -> np.ndarray:
    """Every point's shortest open tour through all the others (Held-Karp over subsets: the
    shortest path covering a subset and ending at a point; a path is as long either way, so
    the one ending at ``s`` is the one starting there)."""
    n = dist.shape[0]
    full = (1 << n) - 1
    dp = np.full((1 << n, n), np.inf)
    for j in range(n):
        dp[1 << j, j] = 0.0
    for mask in range(1, full):
        row = dp[mask]
        if not np.isfinite(row).any():
            continue
        # extend the best path ending at j in mask by the edge j -> k
        via = (row[:, None] + dist).min(axis=0)
        for k in range(n):
            if not mask >> k & 1:
                m2 = mask | 1 << k
                if via[k] < dp[m2, k]:
                    dp[m2, k] = via[k]
    return dp[full]


def _heuristic_tour(dist: np.ndarray, start: int) -> float:
    """Nearest neighbour from ``start``, then 2-opt on the open path (the start stays first)."""
    n = dist.shape[0]
    todo = [j for j in range(n) if j != start]
    path = [start]
    while todo:
        last = path[-1]
        nxt = min(todo, key=lambda j: (dist[last, j], j))
        path.append(nxt)
        todo.remove(nxt)
    m = len(path)
    improved = True
    while improved:
        improved = False
        for a in range(0, m - 2):
            for b in range(a + 2, m):
                # reverse path[a+1 .. b]: edges (a, a+1), (b, b+1) become (a, b), (a+1, b+1)
                p, q, r = path[a], path[a + 1], path[b]
                old = dist[p, q] + (dist[r, path[b + 1]] if b + 1 < m else 0.0)
                new = dist[p, r] + (dist[q, path[b + 1]] if b + 1 < m else 0.0)
                if new < old - 1e-9:
                    path[a + 1:b + 1] = path[a + 1:b + 1][::-1]
                    improved = True
    return float(sum(dist[path[i], path[i + 1]] for i in range(m - 1)))


def open_tours(dist: np.ndarray) -> list[float]:
    """For each point, the length of a short open tour that starts there and visits every
    point reachable from it: exact up to eight points, else nearest neighbour and 2-opt.

    Points a point cannot reach (``inf``) are left out of its tour: they cannot be driven to
    from there either (the distances are symmetric, so the points fall into groups that reach
    each other).
    """
    n = dist.shape[0]
    out = [0.0] * n
    seen: set[int] = set()
    for s in range(n):
        if s in seen:
            continue
        group = [j for j in range(n) if math.isfinite(dist[s, j])]
        seen.update(group)
        sub = dist[np.ix_(group, group)]
        if len(group) <= _EXACT_MAX:
            lengths = [float(v) for v in _exact_tours(sub)]
        else:
            lengths = [_heuristic_tour(sub, i) for i in range(len(group))]
        for j, t in zip(group, lengths):
            out[j] = t
    return out


def tour_lengths(pm: PlanningMap, points: list[tuple[float, float]], cell: float) -> list[float]:
    """For each point, :func:`open_tours`' tour from it through the others (m), on a coarse
    copy of ``pm`` with cells of ``cell`` metres."""
    if len(points) < 2:
        return [0.0] * len(points)
    return open_tours(CoarseMap(pm, cell).distances(points))
