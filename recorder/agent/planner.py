"""Theta* (any-angle) and A* on the post-processed exploration map.

Both search cell centres of a :class:`PlanningMap`: occupied cells grown by the
robot radius are blocked, unknown cells are traversable at ``unknown_cost`` times
the length (so frontier centroids, which lie in unknown space, are reachable).
Line of sight is checked cell by cell along the segment's supercover, with early
exit; a segment through a cell corner must have both side cells free, so no
segment ever touches a blocked cell.

The search heuristic is the exact 8-connected grid distance to the goal, a
Dijkstra field computed once per (map, goal) by SciPy (C speed) and reused by
every 5 Hz replan.  It never overestimates the grid path, so A* stays optimal
and Theta* is never longer than A* (each Theta* relaxation is at most the grid
step it replaces, by the triangle inequality); and it focuses the Python search
on the corridor of the best route, which is what makes pure-Python Theta* fast.
A goal that the field cannot reach is "no path" without any search.
"""

from __future__ import annotations

import heapq
import math
from dataclasses import dataclass, field

import numpy as np
from scipy.sparse import csr_matrix
from scipy.sparse.csgraph import dijkstra

from recorder.agent.config import PlannerConfig
from recorder.agent.mapproc import inflate
from replay.grid import OCCUPIED, UNKNOWN, OccupancyGrid

_SQ2 = math.sqrt(2.0)
_UNKNOWN_SLACK = 1.01  # accept a straight segment through unknown up to 1 % dearer


@dataclass
class Plan:
    """A planner's answer: a path, or the reason there is none (a value, never an exception)."""

    ok: bool
    points: list[tuple[float, float]] = field(default_factory=list)  # world (x, y), start → goal
    length: float = math.inf      # geometric length (m)
    cost: float = math.inf        # length weighted by the unknown-cell cost (m)
    reason: str = ""              # why there is no path ("" when ok)
    expansions: int = 0

    @staticmethod
    def none(reason: str, expansions: int = 0) -> "Plan":
        return Plan(False, [], math.inf, math.inf, reason, expansions)


def grid_graph(free: np.ndarray, cost: np.ndarray, cell: float, corner_cutting: bool = False) -> csr_matrix:
    """The 8-connected graph of a grid's ``free`` cells, for scipy's Dijkstra: an edge between
    neighbours weighs its length (``cell`` metres, × √2 diagonally) times the mean of the two
    cells' ``cost``.  Without ``corner_cutting`` a diagonal needs both orthogonal cells free too."""
    H, W = free.shape
    rows, cols, wts = [], [], []
    idx = np.arange(H * W).reshape(H, W)
    for dr, dc in ((0, 1), (1, 0), (1, 1), (1, -1)):
        r0, r1 = slice(0, H - dr), slice(dr, H)
        c0, c1 = (slice(0, W - dc), slice(dc, W)) if dc >= 0 else (slice(1, W), slice(0, W - 1))
        ok = free[r0, c0] & free[r1, c1]
        step = 1.0
        if dr and dc:
            step = _SQ2
            if not corner_cutting:
                ok &= free[r0, c1] & free[r1, c0]
        a, b = idx[r0, c0][ok], idx[r1, c1][ok]
        wgt = step * 0.5 * (cost[r0, c0][ok] + cost[r1, c1][ok]) * cell
        rows += [a, b]
        cols += [b, a]
        wts += [wgt, wgt]
    n = H * W
    return csr_matrix((np.concatenate(wts), (np.concatenate(rows), np.concatenate(cols))), shape=(n, n))


class PlanningMap:
    """The planner's view of one exploration map: blocked cells, costs, distance fields.

    Built once per map update; distance fields are cached per root cell.  Internally
    the grid is padded with one blocked cell on every side so the search needs no
    bounds checks.

    Args:
        grid: the (post-processed) exploration map.
        robot_radius: obstacles are grown by this (m).
        unknown_cost: cost multiplier of unknown cells (>= 1).
    """

    def __init__(self, grid: OccupancyGrid, robot_radius: float = 0.2, unknown_cost: float = 2.0):
        self.grid = grid
        self.resolution = float(grid.resolution)
        self.unknown_cost = float(unknown_cost)
        h, w = grid.shape
        self.H, self.W = h + 2, w + 2
        self.empty = h == 0 or w == 0 or not np.any(grid.data >= 0)
        lethal = np.ones((self.H, self.W), bool)
        unknown = np.zeros((self.H, self.W), bool)
        if h and w:
            lethal[1:-1, 1:-1] = grid.data == OCCUPIED
            unknown[1:-1, 1:-1] = grid.data == UNKNOWN
        self.inflation_cells = robot_radius / self.resolution
        blocked = inflate(lethal, self.inflation_cells)
        blocked[0, :] = blocked[-1, :] = blocked[:, 0] = blocked[:, -1] = True
        self.lethal = lethal
        self.blocked = blocked
        self.unknown = unknown & ~blocked
        self.cost = np.where(self.unknown, self.unknown_cost, 1.0)
        # Flat byte strings: Python indexes them ~10x faster than numpy arrays.
        self.blk = blocked.ravel().astype(np.uint8).tobytes()
        self.unk = self.unknown.ravel().astype(np.uint8).tobytes()
        self._graph: csr_matrix | None = None
        self._fields: dict[tuple[int, float], list[float]] = {}

    # -- coordinates ---------------------------------------------------------------
    def index_of(self, x: float, y: float) -> int | None:
        """Padded flat index of the cell holding (x, y), or None outside the map."""
        r, c = self.grid.world_to_cell(x, y)
        if not (0 <= r < self.H - 2 and 0 <= c < self.W - 2):
            return None
        return (r + 1) * self.W + (c + 1)

    def world_of(self, idx: int) -> tuple[float, float]:
        r, c = divmod(idx, self.W)
        return self.grid.cell_to_world(r - 1, c - 1)

    # -- distance fields -----------------------------------------------------------
    def _build_graph(self) -> csr_matrix:
        return grid_graph(~self.blocked, self.cost, self.resolution)

    def field(self, root: int, weight: float = 1.0) -> list[float]:
        """``weight`` × grid (8-connected, unknown-weighted) cost from ``root`` to every cell.

        Unreachable cells are ``inf``.  Cached per (root, weight) for this map.
        """
        key = (root, weight)
        f = self._fields.get(key)
        if f is None:
            if self._graph is None:
                self._graph = self._build_graph()
            # scipy-stubs take only arrays for indices; scipy's docs allow an int (a 1-D result)
            d = dijkstra(self._graph, directed=True, indices=root)  # type: ignore[call-overload]
            f = (d * weight if weight != 1.0 else d).tolist()
            if len(self._fields) > 8:
                self._fields.clear()
            self._fields[key] = f
        return f

    def forget_field(self, root: int, weight: float = 1.0) -> None:
        """Drop the cached :meth:`field` of (``root``, ``weight``): the next call computes it anew.

        The planner never needs this; it lets a benchmark time the field itself
        (tools/bench_plan.py).
        """
        self._fields.pop((root, weight), None)

    # -- endpoints -----------------------------------------------------------------
    def nearest_unblocked(self, idx: int, radius_cells: float) -> int | None:
        """The unblocked cell nearest to ``idx`` within ``radius_cells`` (ties: lowest index)."""
        if not self.blk[idx]:
            return idx
        r0, c0 = divmod(idx, self.W)
        n = int(math.ceil(radius_cells))
        ra, rb, ca, cb = max(r0 - n, 1), min(r0 + n + 1, self.H - 1), max(c0 - n, 1), min(c0 + n + 1, self.W - 1)
        win = ~self.blocked[ra:rb, ca:cb]
        if not win.any():
            return None
        rr, cc = np.nonzero(win)
        d2 = (rr + ra - r0) ** 2 + (cc + ca - c0) ** 2
        k = int(np.argmin(np.where(d2 <= radius_cells ** 2, d2, np.iinfo(d2.dtype).max)))
        if d2[k] > radius_cells ** 2:
            return None
        return int((rr[k] + ra) * self.W + cc[k] + ca)


def line_of_sight(pm: PlanningMap, a: int, b: int) -> float:
    """Cost factor (>= 1) of segment a→b between cell centres, or -1.0 when it is blocked.

    Walks the segment's supercover cell by cell and stops at the first blocked cell.
    Where the segment passes exactly through a cell corner both side cells are checked.
    The factor is 1 + (unknown_cost − 1) × (fraction of unknown cells on the way).
    """
    blk, unk, W = pm.blk, pm.unk, pm.W
    r0, c0 = divmod(a, W)
    r1, c1 = divmod(b, W)
    dx, dy = abs(c1 - c0), abs(r1 - r0)
    sx = 1 if c1 > c0 else -1
    sy = W if r1 > r0 else -W
    err = dx - dy
    dx2, dy2 = 2 * dx, 2 * dy
    n = dx + dy
    idx = a
    if blk[idx]:
        return -1.0
    cnt, u = 1, unk[idx]
    while n > 0:
        if err > 0:
            idx += sx
            err -= dy2
            n -= 1
        elif err < 0:
            idx += sy
            err += dx2
            n -= 1
        else:
            if blk[idx + sx] or blk[idx + sy]:
                return -1.0
            idx += sx + sy
            err += dx2 - dy2
            n -= 2
        if blk[idx]:
            return -1.0
        cnt += 1
        u += unk[idx]
    if u == 0:
        return 1.0
    return 1.0 + (pm.unknown_cost - 1.0) * u / cnt


def _start_cell(pm: PlanningMap, start: tuple[float, float]):
    """(raw, snapped) padded index of the start, or a no-path Plan."""
    if pm.empty:
        return Plan.none("empty map")
    s = pm.index_of(*start)
    if s is None:
        return Plan.none("start outside map")
    if pm.lethal.flat[s]:
        return Plan.none("start in obstacle")
    s2 = pm.nearest_unblocked(s, pm.inflation_cells + 1.5)  # leave the inflation zone
    if s2 is None:
        return Plan.none("start in obstacle")
    return s, s2


def _goal_cell(pm: PlanningMap, goal: tuple[float, float]):
    """Padded index of the goal (snapped out of obstacles), or a no-path Plan."""
    g = pm.index_of(*goal)
    if g is None:
        return Plan.none("goal outside map")
    g2 = pm.nearest_unblocked(g, pm.inflation_cells + 1.5)
    if g2 is None:
        return Plan.none("goal in obstacle")
    return g2


def _to_plan(pm: PlanningMap, start, s_raw: int, cells: list[int], gcost: float,
             expansions: int) -> Plan:
    pts = [pm.world_of(i) for i in cells]
    pts[0] = (float(start[0]), float(start[1]))
    if s_raw != cells[0]:  # started inside the inflation: leave it through the snapped cell
        pts.insert(1, pm.world_of(cells[0]))
        gcost += math.dist(pts[0], pts[1])
    length = sum(math.dist(p, q) for p, q in zip(pts, pts[1:]))
    return Plan(True, pts, length, gcost, "", expansions)


def _cells(parent: dict, s: int, g: int) -> list[int]:
    cells = [g]
    while cells[-1] != s:
        cells.append(parent[cells[-1]])
    cells.reverse()
    return cells


_NBRS = ((0, 1, 1.0), (0, -1, 1.0), (1, 0, 1.0), (-1, 0, 1.0),
         (1, 1, _SQ2), (1, -1, _SQ2), (-1, 1, _SQ2), (-1, -1, _SQ2))


class AStar:
    """8-connected A* without corner cutting (the reference the paper compares Theta* with).

    Args:
        cfg: planner configuration (only the map-related knobs are used here).
    """

    any_angle = False

    def __init__(self, cfg: PlannerConfig | None = None):
        self.cfg = cfg or PlannerConfig()

    heuristic_weight = 1.0

    def plan(self, pm: PlanningMap, start: tuple[float, float], goal: tuple[float, float]) -> Plan:
        """Path from ``start`` to ``goal`` (world metres), or ``Plan.ok == False`` with a reason.

        No path is a value: an empty map, a start or goal outside the map, a start in an
        occupied cell, or a goal that cannot be reached.
        """
        st = _start_cell(pm, start)
        if isinstance(st, Plan):
            return st
        g = _goal_cell(pm, goal)
        if isinstance(g, Plan):
            return g
        s_raw, s = st
        h = pm.field(g, self.heuristic_weight)
        if h[s] == math.inf:
            return Plan.none("unreachable")
        found = self._search(pm, s, g, h)
        if found is None:
            return Plan.none("unreachable")
        cells, cost, exp = found
        return _to_plan(pm, start, s_raw, cells, cost, exp)

    def plan_many(self, pm: PlanningMap, start: tuple[float, float],
                  goals: list[tuple[float, float]]) -> list[Plan]:
        """Paths from ``start`` to each goal, sharing one distance field rooted at the start.

        Each search runs from its goal back to the start (paths are symmetric), so the
        frontier cost of ``orient`` needs one Dijkstra per evaluation, not one per frontier.
        """
        st = _start_cell(pm, start)
        if isinstance(st, Plan):
            return [st for _ in goals]
        s_raw, s = st
        h = pm.field(s, self.heuristic_weight)
        out = []
        for goal in goals:
            g = _goal_cell(pm, goal)
            if isinstance(g, Plan):
                out.append(g)
                continue
            if h[g] == math.inf:
                out.append(Plan.none("unreachable"))
                continue
            found = self._search(pm, g, s, h)
            if found is None:
                out.append(Plan.none("unreachable"))
                continue
            cells, cost, exp = found
            out.append(_to_plan(pm, start, s_raw, cells[::-1], cost, exp))
        return out

    def _search(self, pm: PlanningMap, s: int, g: int, h: list[float]):
        """(cells s..g, cost, expansions), or None when ``g`` is unreachable.

        A* over the 8-connected grid; with ``any_angle`` (Theta*), a successor also tries
        its parent's parent when that is in sight (path 2 of Theta*).
        """
        W, blk, res = pm.W, pm.blk, pm.resolution
        cost = pm.cost.ravel().tolist()
        nb = [(dr * W + dc, dr * W, dc, step * res) for dr, dc, step in _NBRS]
        gs = {s: 0.0}
        parent = {s: s}
        closed = set()
        heap = [(h[s], 0.0, s)]
        exp = 0
        theta, dist = self.any_angle, math.hypot
        p = pr = pc = 0
        gp = 0.0
        while heap:
            _, ng, u = heapq.heappop(heap)
            if u in closed:
                continue
            if u == g:
                return _cells(parent, s, g), gs[u], exp
            closed.add(u)
            exp += 1
            gu, cu = gs[u], cost[u]
            if theta:
                p = parent[u]
                gp = gs[p]
                pr, pc = divmod(p, W)
            for off, orow, ocol, step in nb:
                v = u + off
                if blk[v] or v in closed:
                    continue
                if orow and ocol and (blk[u + orow] or blk[u + ocol]):
                    continue
                gv, pv = gu + step * 0.5 * (cu + cost[v]), u
                if theta:
                    f = line_of_sight(pm, p, v)
                    if f > 0.0:  # path 2 of Theta*; kept unless path 1 is cheaper (unknown cells cost more)
                        vr, vc = divmod(v, W)
                        g2 = gp + dist(vr - pr, vc - pc) * res * f
                        # Tolerances: float rounding on collinear cells, and the per-segment
                        # unknown fraction being an average, would otherwise leave a vertex per cell.
                        if g2 <= gv + 1e-9 or (f > 1.0 and g2 <= gv * _UNKNOWN_SLACK):
                            gv, pv = g2, p
                if gv < gs.get(v, math.inf):
                    gs[v] = gv
                    parent[v] = pv
                    heapq.heappush(heap, (gv + h[v], -gv, v))
        return None


class ThetaStar(AStar):
    """Theta* (Nash et al. 2007): A* whose successors inherit their parent's parent when in sight.

    Args:
        cfg: planner configuration (``heuristic_weight`` scales the grid-distance heuristic).
    """

    any_angle = True

    def __init__(self, cfg: PlannerConfig | None = None):
        super().__init__(cfg)
        self.heuristic_weight = float(self.cfg.heuristic_weight)


def make_planner(cfg: PlannerConfig) -> AStar:
    """The planner ``cfg.algorithm`` names."""
    return ThetaStar(cfg) if cfg.algorithm == "theta_star" else AStar(cfg)
