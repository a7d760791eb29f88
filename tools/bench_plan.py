"""Benchmark the planner and the frontier search on random 250 m² maps.

Theta* is compared with 8-connected A* and with the exact any-angle shortest path
(a visibility graph over the convex corners of the blocked cells, searched with
SciPy's Dijkstra).  All three see the same blocked mask (occupied cells grown by
the robot radius).  Office-like maps are rooms split by walls with doorways and
furniture; cluttered maps are open floors full of boxes.

Usage:
    python tools/bench_plan.py [--maps 60] [--queries 3] [--resolution 0.1] [--no-exact] [--json]
"""

from __future__ import annotations

import argparse
import math

import numpy as np
from scipy.sparse import csr_matrix
from scipy.sparse.csgraph import dijkstra

from benchkit import add_json_flag, print_json, timed
from recorder.agent.config import PlannerConfig
from recorder.agent.frontiers import find_frontiers
from recorder.agent.planner import AStar, PlanningMap, ThetaStar
from replay.grid import FREE, OCCUPIED, UNKNOWN, OccupancyGrid

SIDE = 15.8  # m: 15.8² ≈ 250 m²
WALL = 0.1   # m: wall thickness


# -- maps ------------------------------------------------------------------------
def _box(data, res, x0, y0, x1, y1, val=OCCUPIED):
    h, w = data.shape
    c0, c1 = max(int(x0 / res), 0), min(int(math.ceil(x1 / res)), w)
    r0, r1 = max(int(y0 / res), 0), min(int(math.ceil(y1 / res)), h)
    data[r0:r1, c0:c1] = val


def _walled_floor(res: float) -> np.ndarray:
    """A free SIDE × SIDE floor inside walls WALL thick, as grid data."""
    n = int(round(SIDE / res))
    data = np.full((n, n), FREE, np.int8)
    for b in ((0, 0, SIDE, WALL), (0, SIDE - WALL, SIDE, SIDE), (0, 0, WALL, SIDE), (SIDE - WALL, 0, SIDE, SIDE)):
        _box(data, res, *b)
    return data


def office_map(rng: np.random.Generator, res: float) -> OccupancyGrid:
    """Rooms from recursive wall splits, 0.9 m doorways, a few pieces of furniture."""
    data = _walled_floor(res)
    t = WALL
    rooms = []

    def split(x0, y0, x1, y1, depth):
        w, h = x1 - x0, y1 - y0
        if depth == 0 or max(w, h) < 4.0:
            rooms.append((x0, y0, x1, y1))
            return
        if w >= h:
            x = rng.uniform(x0 + 0.4 * w, x0 + 0.6 * w)
            d = rng.uniform(y0 + 0.3, y1 - 1.2)
            _box(data, res, x, y0, x + t, d)
            _box(data, res, x, d + 0.9, x + t, y1)
            split(x0, y0, x, y1, depth - 1)
            split(x + t, y0, x1, y1, depth - 1)
        else:
            y = rng.uniform(y0 + 0.4 * h, y0 + 0.6 * h)
            d = rng.uniform(x0 + 0.3, x1 - 1.2)
            _box(data, res, x0, y, d, y + t)
            _box(data, res, d + 0.9, y, x1, y + t)
            split(x0, y0, x1, y, depth - 1)
            split(x0, y + t, x1, y1, depth - 1)

    split(t, t, SIDE - t, SIDE - t, 3)
    for x0, y0, x1, y1 in rooms:
        for _ in range(rng.integers(0, 3)):  # furniture against a wall
            fw, fh = rng.uniform(0.4, 1.2), rng.uniform(0.4, 0.8)
            if x1 - x0 < fw + 1.2 or y1 - y0 < fh + 1.2:
                continue
            fx = rng.uniform(x0 + 0.6, x1 - fw - 0.6)
            fy = y0 if rng.random() < 0.5 else y1 - fh
            _box(data, res, fx, fy, fx + fw, fy + fh)
    return OccupancyGrid(data, res, (0.0, 0.0))


def cluttered_map(rng: np.random.Generator, res: float) -> OccupancyGrid:
    """One open floor with 25–45 boxes of 0.2–1.2 m."""
    data = _walled_floor(res)
    for _ in range(rng.integers(25, 46)):
        w, h = rng.uniform(0.2, 1.2, size=2)
        x, y = rng.uniform(0.5, SIDE - 0.5 - w), rng.uniform(0.5, SIDE - 0.5 - h)
        _box(data, res, x, y, x + w, y + h)
    return OccupancyGrid(data, res, (0.0, 0.0))


# -- exact any-angle shortest path -------------------------------------------------
def _seg_clear(B: np.ndarray, P: np.ndarray, Q: np.ndarray, step: float) -> np.ndarray:
    """For segments P→Q (cell units, corner-origin), True where none enters the interior of a blocked cell.

    ``B`` is the blocked mask padded by one blocked cell (index +1).  Samples every
    ``step`` cells; a sample on a cell edge or corner is inside the obstacle only if
    every cell touching it is blocked, so paths may touch obstacles (the continuous
    shortest path does) but not pass between two cells that share an edge.
    """
    L = np.maximum(np.abs(Q - P).max(axis=1), 1e-9)
    n = np.ceil(L / step).astype(int) + 1
    m = int(n.max())
    t = np.linspace(0.0, 1.0, m)[None, :]
    ok = np.ones(len(P), bool)
    x = P[:, 0:1] + t * (Q[:, 0:1] - P[:, 0:1])
    y = P[:, 1:2] + t * (Q[:, 1:2] - P[:, 1:2])
    fx, fy = np.floor(x), np.floor(y)
    onx, ony = np.isclose(x, fx, atol=1e-9), np.isclose(y, fy, atol=1e-9)
    ix, iy = fx.astype(int) + 1, fy.astype(int) + 1
    ix = np.clip(ix, 1, B.shape[1] - 1)
    iy = np.clip(iy, 1, B.shape[0] - 1)
    b = B[iy, ix] & (~onx | B[iy, ix - 1]) & (~ony | B[iy - 1, ix]) & (~(onx & ony) | B[iy - 1, ix - 1])
    ok &= ~b.any(axis=1)
    return ok


def exact_length(blocked: np.ndarray, res: float, s_cell, g_cell) -> float:
    """Shortest any-angle length (m) between two cell centres around the blocked cells."""
    H, W = blocked.shape
    B = np.ones((H + 2, W + 2), bool)
    B[1:-1, 1:-1] = blocked
    # convex corners: lattice points with exactly one blocked cell among the four around them
    quad = B[:-1, :-1].astype(int) + B[:-1, 1:] + B[1:, :-1] + B[1:, 1:]
    cy, cx = np.nonzero(quad == 1)
    corners = np.stack([cx, cy], axis=1).astype(float)  # lattice point (x=col, y=row), cell units
    pts = np.vstack([[s_cell[1] + 0.5, s_cell[0] + 0.5], [g_cell[1] + 0.5, g_cell[0] + 0.5], corners])
    n = len(pts)
    ii, jj = np.triu_indices(n, 1)
    P, Q = pts[ii], pts[jj]
    keep = np.ones(len(ii), bool)
    for lo in range(0, len(ii), 20000):  # cheap 1-cell pass rejects most pairs, fine pass confirms
        sl = slice(lo, lo + 20000)
        keep[sl] = _seg_clear(B, P[sl], Q[sl], 1.0)
    cand = np.nonzero(keep)[0]
    for lo in range(0, len(cand), 4000):
        sl = cand[lo:lo + 4000]
        keep[sl] = _seg_clear(B, P[sl], Q[sl], 0.125)
    a, b = ii[keep], jj[keep]
    w = np.hypot(*(pts[a] - pts[b]).T)
    g = csr_matrix((np.concatenate([w, w]), (np.concatenate([a, b]), np.concatenate([b, a]))), shape=(n, n))
    d = dijkstra(g, directed=True, indices=0)
    return float(d[1]) * res


# -- benchmark ----------------------------------------------------------------------
def _queries(pm: PlanningMap, rng, k: int):
    free = np.argwhere(~pm.blocked[1:-1, 1:-1])
    out = []
    for _ in range(200):
        if len(out) == k:
            break
        a, b = free[rng.integers(len(free), size=2)]
        sa, sb = pm.grid.cell_to_world(*a), pm.grid.cell_to_world(*b)
        if math.dist(sa, sb) < 5.0:
            continue
        gi = pm.index_of(*sb)
        if pm.field(gi)[pm.index_of(*sa)] == math.inf:
            continue
        out.append((sa, sb, tuple(a), tuple(b)))
    return out


def _frontier_map(grid: OccupancyGrid, rng) -> OccupancyGrid:
    """The map as half-explored: unknown outside a random disc around a free start."""
    g = grid.copy()
    h, w = g.shape
    yy, xx = np.mgrid[0:h, 0:w]
    cy, cx = rng.uniform(0.3, 0.7, size=2) * (h, w)
    rad = rng.uniform(0.25, 0.45) * h
    g.data[(yy - cy) ** 2 + (xx - cx) ** 2 > rad ** 2] = UNKNOWN
    return g


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--maps", type=int, default=60, help="number of maps (half office, half cluttered)")
    ap.add_argument("--queries", type=int, default=2, help="start/goal pairs per map")
    ap.add_argument("--resolution", type=float, default=0.1,
                    help="map cell size (m); 0.1 is the expand/orient planning grid, 0.05 the raw SLAM grid")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--no-exact", action="store_true", help="skip the visibility-graph reference")
    add_json_flag(ap)
    a = ap.parse_args(argv)
    rng = np.random.default_rng(a.seed)
    cfg = PlannerConfig()
    theta, astar = ThetaStar(cfg), AStar(cfg)
    rows = {"office": [], "cluttered": []}
    t_plan, t_astar, t_prep, t_field, t_front, t_exact = [], [], [], [], [], []
    for i in range(a.maps):
        kind = "office" if i % 2 == 0 else "cluttered"
        grid = (office_map if kind == "office" else cluttered_map)(rng, a.resolution)
        pm, dt = timed(PlanningMap, grid, cfg.robot_radius, cfg.unknown_cost)
        t_prep.append(dt)
        for sa, sb, ca, cb in _queries(pm, rng, a.queries):
            gi = pm.index_of(*sb)
            pm.forget_field(gi, theta.heuristic_weight)
            t_field.append(timed(pm.field, gi, theta.heuristic_weight)[1])
            pt, dt = timed(theta.plan, pm, sa, sb)
            t_plan.append(dt)
            pa, dt = timed(astar.plan, pm, sa, sb)
            t_astar.append(dt)
            ex = math.nan
            if not a.no_exact:
                ex, dt = timed(exact_length, pm.blocked[1:-1, 1:-1], a.resolution, ca, cb)
                t_exact.append(dt)
            rows[kind].append((pt.length, pa.length, ex))
        fg = _frontier_map(grid, rng)
        free = np.argwhere(fg.data == FREE)
        robot = fg.cell_to_world(*free[len(free) // 2])
        t_front.append(timed(find_frontiers, fg, robot, 0.25)[1])

    def ratios(rs, j):
        v = np.array([r[0] / r[j] for r in rs if r[j] > 0 and math.isfinite(r[j])])
        return v

    print(f"{a.maps} maps ({a.maps // 2 + a.maps % 2} office, {a.maps // 2} cluttered), "
          f"{SIDE:.1f} m side, {a.resolution} m cells, robot radius {cfg.robot_radius} m")
    print(f"{'maps':<10} {'plans':>5} {'theta/A* mean':>14} {'max':>6} {'theta/exact mean':>17} {'max':>6}")
    allr = []
    for kind, rs in list(rows.items()) + [("all", rows["office"] + rows["cluttered"])]:
        ra, re = ratios(rs, 1), ratios(rs, 2)
        allr = (ra, re)
        print(f"{kind:<10} {len(rs):>5} {ra.mean():>14.4f} {ra.max():>6.3f} "
              f"{(re.mean() if re.size else math.nan):>17.4f} {(re.max() if re.size else math.nan):>6.3f}")
    ms = lambda v: 1000.0 * float(np.mean(v)) if v else math.nan  # noqa: E731
    p95 = lambda v: 1000.0 * float(np.percentile(v, 95)) if v else math.nan  # noqa: E731
    print(f"theta* plan      {ms(t_plan):7.2f} ms mean  {p95(t_plan):7.2f} ms p95   (map's field cached)")
    print(f"distance field   {ms(t_field):7.2f} ms mean  {p95(t_field):7.2f} ms p95   (once per map × goal)")
    print(f"planning map     {ms(t_prep):7.2f} ms mean                    (once per map update)")
    print(f"theta* + field   {ms(t_plan) + ms(t_field):7.2f} ms mean                    (a plan to a new goal)")
    print(f"a* plan          {ms(t_astar):7.2f} ms mean")
    print(f"frontier search  {ms(t_front):7.2f} ms mean  {p95(t_front):7.2f} ms p95")
    if t_exact:
        print(f"exact (vis graph){ms(t_exact):7.1f} ms mean")
    if a.json:
        ra, re = allr
        print_json({
            "theta_over_exact": round(float(re.mean()), 4) if re.size else None,
            "theta_over_exact_max": round(float(re.max()), 4) if re.size else None,
            "theta_over_astar": round(float(ra.mean()), 4),
            "theta_over_astar_max": round(float(ra.max()), 4),
            "plan_ms": round(ms(t_plan), 2),
            "plan_with_field_ms": round(ms(t_plan) + ms(t_field), 2),
            "map_prep_ms": round(ms(t_prep), 2),
            "frontier_ms": round(ms(t_front), 2),
            "maps": a.maps, "plans": len(t_plan), "resolution": a.resolution,
        })
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
