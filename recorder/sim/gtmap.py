"""The ground-truth occupancy map of a scene (0.05 m cells).

Free: floor the robot's body can reach from the start pose (the cells swept by a
disc of the robot's radius whose centre stays in the reachable configuration
space).  Occupied: obstacle cells bordering free space, and the whole footprint of
an obstacle lower than the camera that borders free space (a camera looks down on
a bed or a box and maps all of it, as the SLAM map does).  Everything else unknown.
"""

from __future__ import annotations

import numpy as np
from scipy import ndimage

from recorder.sim.scene import SceneError, SceneSpec
from recorder.config import RobotConfig
from replay.grid import FREE, OCCUPIED, UNKNOWN, OccupancyGrid
from replay.recorded import CameraConfig


def rasterize_obstacles(spec: SceneSpec, resolution: float, max_height: float, margin: float = 0.5):
    """Boolean obstacle mask over the scene bounds plus a margin, and its origin."""
    x0, y0, x1, y1 = spec.bounds
    ox, oy = x0 - margin, y0 - margin
    w = int(np.ceil((x1 - x0 + 2 * margin) / resolution))
    h = int(np.ceil((y1 - y0 + 2 * margin) / resolution))
    occ = np.zeros((h, w), dtype=bool)
    xs = ox + (np.arange(w) + 0.5) * resolution
    ys = oy + (np.arange(h) + 0.5) * resolution
    for b in spec.obstacles(max_height=max_height):
        bx0, by0, bx1, by1 = b.bounds
        # a cell is an obstacle if the box covers any part of it
        c0 = int(np.searchsorted(xs + resolution / 2, bx0, side="right"))
        c1 = int(np.searchsorted(xs - resolution / 2, bx1, side="left"))
        r0 = int(np.searchsorted(ys + resolution / 2, by0, side="right"))
        r1 = int(np.searchsorted(ys - resolution / 2, by1, side="left"))
        occ[r0:r1, c0:c1] = True
    inside = np.zeros_like(occ)
    c0 = int(np.floor((x0 - ox) / resolution))
    c1 = int(np.ceil((x1 - ox) / resolution))
    r0 = int(np.floor((y0 - oy) / resolution))
    r1 = int(np.ceil((y1 - oy) / resolution))
    inside[r0:r1, c0:c1] = True
    return occ, inside, (ox, oy)


def ground_truth_map(spec: SceneSpec, resolution: float = 0.05, robot_radius: float = RobotConfig.radius,
                     max_height: float = RobotConfig.body_height,
                     camera_height: float = CameraConfig.mount_height) -> OccupancyGrid:
    """The scene's ground-truth occupancy grid in the scene frame.

    Raises:
        SceneError: the start pose is inside an obstacle.
    """
    occ, inside, origin = rasterize_obstacles(spec, resolution, max_height)
    floor = inside & ~occ
    clearance = ndimage.distance_transform_edt(~occ) * resolution
    centres = floor & (clearance > robot_radius)
    sr = int((spec.start[1] - origin[1]) / resolution)
    sc = int((spec.start[0] - origin[0]) / resolution)
    if not centres[sr, sc]:
        raise SceneError(f"scene {spec.id}: start pose {spec.start[:2]} is not reachable by the robot")
    labels, _ = ndimage.label(centres)
    reach = labels == labels[sr, sc]
    swept = ndimage.distance_transform_edt(~reach) * resolution <= robot_radius + 1e-9
    free = swept & floor
    near_free = ndimage.binary_dilation(free, structure=np.ones((3, 3), bool))
    occupied = occ & near_free
    low = [b for b in spec.obstacles(max_height=max_height) if b.kind in ("furniture", "low_obstacle")
           and b.z0 + b.sz < camera_height]
    if low:
        sub = SceneSpec(id=spec.id, seed=spec.seed, area_m2=spec.area_m2, bounds=spec.bounds,
                        wall_height=spec.wall_height, boxes=low)
        low_occ, _, _ = rasterize_obstacles(sub, resolution, max_height)
        labels, n = ndimage.label(low_occ)
        seen = np.unique(labels[low_occ & near_free])
        occupied |= np.isin(labels, seen[seen > 0])
    data = np.full(occ.shape, UNKNOWN, dtype=np.int8)
    data[free] = FREE
    data[occupied] = OCCUPIED
    return OccupancyGrid(data=data, resolution=resolution, origin=origin)


def reachable_rooms(spec: SceneSpec, grid: OccupancyGrid) -> list[str]:
    """Names of the rooms whose interior holds at least one free ground-truth cell."""
    out = []
    for r in spec.rooms:
        r0, c0 = grid.world_to_cell(r.x0 + 0.1, r.y0 + 0.1)
        r1, c1 = grid.world_to_cell(r.x1 - 0.1, r.y1 - 0.1)
        if np.any(grid.data[r0:r1 + 1, c0:c1 + 1] == FREE):
            out.append(r.name)
    return out
