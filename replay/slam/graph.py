"""The keyframe pose graph: odometry and loop edges, optimised by Open3D's global_optimization.

Nodes are keyframe poses (4×4 base_link in map, planar).  Information matrices are
diagonal in Open3D's (rx, ry, rz, tx, ty, tz) order from per-edge standard deviations;
roll, pitch and height are held stiff so the optimum stays on the floor plane.
``RGBD/OptimizeMaxError`` is checked as in RTAB-Map: after optimising, each edge's
error over its standard deviation; a new loop that pushes any edge past it is undone.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import open3d as o3d

from replay.geometry import matrix_to_se2, se2_to_matrix, wrap_angle

_reg = o3d.pipelines.registration
PLANE_SIGMA = 1e-3
# standard deviations of SLAM's edges (m, rad): odometry per keyframe step, loops, resets
ODOM_SIGMA = (0.02, math.radians(1.0))
LOOP_SIGMA = (0.03, math.radians(1.5))
RESET_SIGMA = (1.0, math.radians(30.0))


def information(sigma_t: float, sigma_yaw: float) -> np.ndarray:
    """6×6 information for an edge with the given planar standard deviations (m, rad)."""
    s = np.array([PLANE_SIGMA, PLANE_SIGMA, sigma_yaw, sigma_t, sigma_t, PLANE_SIGMA])
    return np.diag(1.0 / s ** 2)


@dataclass
class Edge:
    """T: pose of node ``j`` in node ``i`` (so pose_j = pose_i @ T)."""

    i: int
    j: int
    T: np.ndarray
    sigma_t: float
    sigma_yaw: float
    loop: bool
    reset: bool = False   # tracking restarted where it was lost (Odom/ResetCountdown): no measurement
    relocalisation: bool = False   # tracking resumed after a loss (switchable by loops)


class PoseGraph:
    """Keyframe poses and the constraints between them."""

    def __init__(self):
        self.poses: list[np.ndarray] = []
        self.edges: list[Edge] = []

    def add_node(self, pose: np.ndarray) -> int:
        self.poses.append(pose.copy())
        return len(self.poses) - 1

    def add_edge(self, edge: Edge) -> None:
        self.edges.append(edge)

    def edge_error(self, e: Edge, poses: list[np.ndarray] | None = None) -> float:
        """Largest planar error of an edge in standard deviations."""
        P = self.poses if poses is None else poses
        d = np.linalg.inv(e.T) @ np.linalg.inv(P[e.i]) @ P[e.j]
        x, y, yaw = matrix_to_se2(d)
        return max(math.hypot(x, y) / e.sigma_t, abs(wrap_angle(yaw)) / e.sigma_yaw)

    def optimise(self, iterations: int = 50) -> list[np.ndarray]:
        """Optimised poses (node 0 fixed), projected back to SE(2); the graph is not changed."""
        pg = _reg.PoseGraph()
        for p in self.poses:
            pg.nodes.append(_reg.PoseGraphNode(p))
        for e in self.edges:
            # Open3D's edge maps the source node's frame into the target's: source = j, target = i
            pg.edges.append(_reg.PoseGraphEdge(e.j, e.i, e.T, information(e.sigma_t, e.sigma_yaw),
                                               uncertain=False))
        crit = _reg.GlobalOptimizationConvergenceCriteria()
        crit.max_iteration = iterations
        opt = _reg.GlobalOptimizationOption(max_correspondence_distance=0.05, edge_prune_threshold=0.0,
                                            preference_loop_closure=1.0, reference_node=0)
        _reg.global_optimization(pg, _reg.GlobalOptimizationLevenbergMarquardt(), crit, opt)
        return [se2_to_matrix(*matrix_to_se2(np.asarray(n.pose))) for n in pg.nodes]
