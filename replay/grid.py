"""2D occupancy grids with nav_msgs/OccupancyGrid semantics (-1 unknown, 0 free, 100 occupied)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

UNKNOWN = -1
FREE = 0
OCCUPIED = 100


@dataclass
class OccupancyGrid:
    """A grid in a planar frame.

    ``data[row, col]`` is the cell whose lower-left corner is
    ``origin + (col, row) * resolution``: rows run along +y and columns along +x,
    exactly as ``nav_msgs/OccupancyGrid`` lays out its row-major ``data``.
    """

    data: np.ndarray          # int8 (H, W): -1, 0 or 100
    resolution: float         # metres per cell
    origin: tuple[float, float]  # (x, y) of the corner of cell (0, 0), metres

    @property
    def shape(self) -> tuple[int, int]:
        return self.data.shape

    def world_to_cell(self, x: float, y: float) -> tuple[int, int]:
        """(row, col) of the cell holding point (x, y); may lie outside the grid."""
        col = int(np.floor((x - self.origin[0]) / self.resolution))
        row = int(np.floor((y - self.origin[1]) / self.resolution))
        return row, col

    def cell_to_world(self, row: float, col: float) -> tuple[float, float]:
        """Centre (x, y) of cell (row, col)."""
        return (self.origin[0] + (col + 0.5) * self.resolution,
                self.origin[1] + (row + 0.5) * self.resolution)

    def inside(self, row: int, col: int) -> bool:
        return 0 <= row < self.data.shape[0] and 0 <= col < self.data.shape[1]

    def known_area_m2(self) -> float:
        """Area of the cells that are free or occupied."""
        return float(np.count_nonzero(self.data >= 0)) * self.resolution ** 2

    def copy(self) -> "OccupancyGrid":
        return OccupancyGrid(self.data.copy(), self.resolution, self.origin)
