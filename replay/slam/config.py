"""SLAM parameters, named after RTAB-Map's where one exists.

The TOML keys (and ``--set`` keys) are RTAB-Map's, e.g. ``slam.Grid/CellSize``.
"""

from __future__ import annotations

from dataclasses import dataclass

from replay.config import param


@dataclass
class SlamConfig:
    """Parameters of the RGB-D SLAM stand-in (see docs/parameters.md)."""

    odom_strategy: str = param("point_to_plane", "Open3D RGB-D odometry method",
                               key="Odom/Strategy",
                               choices=("point_to_plane", "intensity", "hybrid"))
    odom_keyframe_thr: float = param(0.3, "new keyframe when odometry fitness falls below this",
                                     key="Odom/KeyFrameThr", range=(0.0, 1.0))
    grid_cell_size: float = param(0.05, "occupancy grid cell size (m)", key="Grid/CellSize",
                                  range=(0.01, 1.0))
    grid_range_max: float = param(4.0, "max depth used for the grid (m)", key="Grid/RangeMax",
                                  range=(0.1, 50.0))
    grid_range_min: float = param(0.1, "min depth used for the grid (m)", key="Grid/RangeMin",
                                  range=(0.0, 10.0))
    grid_max_obstacle_height: float = param(1.4, "points above this height (m) are not obstacles",
                                            key="Grid/MaxObstacleHeight", range=(0.0, 10.0))
    grid_min_obstacle_height: float = param(0.05, "points below this height (m) are floor",
                                            key="Grid/MinGroundHeight", range=(-1.0, 10.0))
    grid_ray_tracing: bool = param(True, "clear free space along rays", key="Grid/RayTracing")
    vis_min_inliers: int = param(20, "min PnP inliers to accept a relocalisation or loop",
                                 key="Vis/MinInliers", range=(3, 10000))
    proximity_by_space: bool = param(True, "look for loop closures near the current pose",
                                     key="RGBD/ProximityBySpace")
    optimize_max_error: float = param(3.0, "reject loop closures whose graph error exceeds this",
                                      key="RGBD/OptimizeMaxError", range=(0.0, None))
    detection_rate: float = param(1.0, "map update and loop detection rate (Hz)",
                                  key="Rtabmap/DetectionRate", range=(0.01, 100.0))
