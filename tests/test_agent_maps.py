"""Map post-processing and frontier search on hand-made maps."""

from __future__ import annotations

import math

import numpy as np
import pytest

from recorder.agent.config import ExploreConfig
from recorder.agent.frontiers import find_frontiers, frontier_cells, frontier_cost, unknown_area, with_unknown_area
from recorder.agent.mapproc import expand, grow_obstacles, inflate, max_pool, stamp_occupied
from replay.grid import FREE, OCCUPIED, UNKNOWN, OccupancyGrid

U, F, X = UNKNOWN, FREE, OCCUPIED


def grid(rows, res=0.1) -> OccupancyGrid:
    return OccupancyGrid(np.array(rows, dtype=np.int8), res, (0.0, 0.0))


def test_max_pool_keeps_the_largest_in_order_unknown_free_occupied():
    g = grid([[U, U, U, F, X, U],
              [U, U, F, F, F, F]], res=0.05)
    p = max_pool(g)
    assert p.resolution == pytest.approx(0.1)
    assert p.data.tolist() == [[U, F, X]]


def test_max_pool_pads_odd_edges_with_unknown():
    p = max_pool(grid([[F, F, F]], res=0.05))
    assert p.data.tolist() == [[F, F]]


def test_grow_obstacles_marks_all_eight_neighbours_occupied_including_unknown():
    d = np.full((5, 5), F, np.int8)
    d[0, 0] = U
    d[2, 2] = X
    g = grow_obstacles(grid(d))
    assert (g.data[1:4, 1:4] == X).all()
    assert (g.data == X).sum() == 9
    assert g.data[0, 0] == U


def test_expand_is_max_pool_then_grow_by_one_cell():
    d = np.full((8, 8), F, np.int8)
    d[3, 3] = X  # one 5 cm obstacle → one 10 cm cell at (1,1) → 3×3 block
    e = expand(grid(d, res=0.05))
    assert e.shape == (4, 4) and e.resolution == pytest.approx(0.1)
    assert (e.data[0:3, 0:3] == X).all() and (e.data == X).sum() == 9


def test_inflation_covers_cells_within_the_radius():
    occ = np.zeros((9, 9), bool)
    occ[4, 4] = True
    inf = inflate(occ, 2.0)
    assert inf[4, 2] and inf[4, 6] and inf[2, 4] and inf[5, 5]
    assert not inf[2, 2]  # diagonal distance 2.83 > 2
    assert inf.sum() == 13


def test_stamp_sets_the_cell_holding_a_point_occupied_and_ignores_outside():
    g = stamp_occupied(grid(np.zeros((4, 4), np.int8)), [(0.25, 0.15), (9.0, 9.0)])
    assert g.data[1, 2] == X and (g.data == X).sum() == 1


def _room_with_gaps():
    """6×10 free room (rows 1..6, cols 1..10) with two unknown openings in its walls."""
    d = np.full((8, 14), U, np.int8)
    d[0, 0:12] = X
    d[7, 0:12] = X
    d[:, 0] = X
    d[:, 11] = X
    d[1:7, 1:11] = F
    d[0, 3:6] = U        # opening of 3 cells in the bottom wall (row 0)
    d[2:7, 11] = U       # opening of 5 cells in the right wall (col 11)
    return grid(d)


def test_frontier_cells_groups_sizes_and_centroids():
    g = _room_with_gaps()
    cells = frontier_cells(g)
    assert cells[0, 3:6].all() and cells[2:7, 11].all()
    assert cells.sum() == 8
    fs = find_frontiers(g, (0.55, 0.35), 0.0)
    assert len(fs) == 2
    bottom, right = fs  # stable order: first cell row-major
    assert bottom.n_cells == 3 and bottom.size == pytest.approx(0.3)
    assert bottom.centroid == pytest.approx((0.45, 0.05))
    assert right.n_cells == 5 and right.size == pytest.approx(0.5)
    assert right.centroid == pytest.approx((1.15, 0.45))


def test_min_frontier_size_drops_short_frontiers():
    fs = find_frontiers(_room_with_gaps(), (0.55, 0.35), 0.4)
    assert [f.n_cells for f in fs] == [5]


def test_frontiers_behind_walls_are_not_reachable():
    d = np.full((5, 9), F, np.int8)
    d[:, 4] = X
    d[2, 8] = U          # a frontier only in the right half
    d[2, 0] = U          # and one in the left half
    fs = find_frontiers(grid(d), (0.15, 0.25))
    assert len(fs) == 1 and fs[0].centroid == pytest.approx((0.05, 0.25))


def test_empty_or_unknown_map_is_nothing_to_explore():
    assert find_frontiers(grid(np.full((5, 5), U, np.int8)), (0.2, 0.2)) == []
    assert find_frontiers(OccupancyGrid(np.zeros((0, 0), np.int8), 0.1, (0, 0)), (0, 0)) == []
    assert find_frontiers(grid(np.zeros((5, 5), np.int8)), (0.2, 0.2)) == []  # fully known


def test_robot_in_unknown_cell_starts_from_the_nearest_free_cell():
    g = _room_with_gaps()
    assert len(find_frontiers(g, (1.35, 0.35))) == 2  # robot just outside the right opening


def _ahead_behind():
    """Robot in the middle of a corridor; equal frontiers 1 m ahead (+x) and 1 m behind."""
    d = np.full((5, 23), F, np.int8)
    d[0, :] = X
    d[4, :] = X
    d[1:4, 0] = U
    d[1:4, 22] = U
    return grid(d)


def test_base_cost_ties_equal_frontiers_and_orient_prefers_the_one_ahead():
    g = _room = _ahead_behind()
    pose = (1.15, 0.25, 0.0)  # facing +x
    fs = find_frontiers(g, pose[:2])
    assert len(fs) == 2
    left, right = sorted(fs, key=lambda f: f.centroid[0])
    base = ExploreConfig()
    assert frontier_cost(left, pose, base) == pytest.approx(frontier_cost(right, pose, base))
    orient = ExploreConfig(use_path_cost=True, orientation_scale=10.0, gain_scale=0.1,
                           min_frontier_size=0.25)
    path_r = [pose[:2], right.centroid]
    path_l = [pose[:2], left.centroid]
    c_r = frontier_cost(right, pose, orient, path_r)
    c_l = frontier_cost(left, pose, orient, path_l)
    assert c_r < c_l
    assert c_l - c_r == pytest.approx(10.0 * math.pi)


def test_base_cost_prefers_nearer_and_larger_frontiers():
    g = _room_with_gaps()
    pose = (0.55, 0.35, 0.0)
    bottom, right = find_frontiers(g, pose[:2])
    cfg = ExploreConfig()
    assert frontier_cost(bottom, pose, cfg) < frontier_cost(right, pose, cfg)  # nearer wins
    big_gain = ExploreConfig(potential_scale=0.1, gain_scale=10.0)
    assert frontier_cost(right, pose, big_gain) < frontier_cost(bottom, pose, big_gain)


def _gap_and_pocket() -> OccupancyGrid:
    """A walled room (5 cm cells) with two gaps of 0.5 m: the north one opens onto unknown space,
    the south one onto a pocket one cell deep that a wall closes (furniture seen from above)."""
    d = np.full((100, 100), U, np.int8)
    d[40:60, 40:60] = F
    d[39, 40:60] = d[60, 40:60] = X
    d[40:60, 39] = d[40:60, 60] = X
    d[39, 45:55] = U                      # north gap onto the unknown
    d[60, 45:55] = U                      # south gap...
    d[61, 44:56] = X                      # ...onto a pocket one cell deep
    d[60, 44] = d[60, 55] = X
    return OccupancyGrid(d, 0.05, (0.0, 0.0))


def test_unknown_area_tells_a_gap_into_the_unknown_from_a_pocket_of_the_same_length():
    g = _gap_and_pocket()
    fs = with_unknown_area(g, find_frontiers(g, (2.5, 2.5)), 2.0)
    gap, pocket = sorted(fs, key=lambda f: f.centroid[1])
    assert gap.size == pytest.approx(pocket.size) == pytest.approx(0.5)
    assert pocket.unknown_area == pytest.approx(10 * 0.05 ** 2)    # the pocket's own ten cells
    # everything unknown within 2 m of the gap's cells: at least the half disc beyond the wall
    assert gap.unknown_area > 0.5 * math.pi * 2.0 ** 2
    assert unknown_area(g, gap.cells, 0.5) < gap.unknown_area      # the radius bounds it


def test_area_gain_sends_the_robot_to_the_gap_not_the_nearer_pocket():
    g = _gap_and_pocket()
    pose = (2.5, 2.9, math.pi / 2)   # nearer the south pocket (y 3.0), facing it
    fs = with_unknown_area(g, find_frontiers(g, pose[:2]), 2.0)
    gap, pocket = sorted(fs, key=lambda f: f.centroid[1])
    length = ExploreConfig(gain_scale=0.3)
    area = ExploreConfig(gain_scale=0.3, gain_measure="area")
    assert frontier_cost(pocket, pose, length) < frontier_cost(gap, pose, length)
    assert frontier_cost(gap, pose, area) < frontier_cost(pocket, pose, area)


def test_unknown_area_counts_beyond_the_grid_edge_as_unknown():
    d = np.full((10, 10), F, np.int8)
    d[0, :] = U                           # a frontier along the grid's edge
    g = OccupancyGrid(d, 0.1, (0.0, 0.0))
    (f,) = find_frontiers(g, (0.5, 0.5))
    # the edge row itself plus the rows beyond it, within 0.3 m: 4 rows of 10 cells and the corners
    assert unknown_area(g, f.cells, 0.3) > 4 * 10 * 0.01
