"""Oracle localisation: the true pose in place of SLAM's estimate, the grid built as SLAM builds it.

The standard ablation of exploration papers (Active Neural SLAM reports its results
with and without ground-truth pose): it separates what the exploration agent does
from what SLAM does to it.  :class:`OracleSlam` has :class:`~replay.slam.slam.Slam`'s
outputs and grid pipeline (the same scans from depth, the same keyframe distances,
the same fusion and map rate); only the pose comes from outside.

The pose is the ground truth *as logged* (``/ground_truth/pose`` in frame ``world``,
``/tf_static`` ``world → map``), so that a replay, which has nothing but the log,
feeds the same bits the recording fed (:func:`as_logged`).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from replay.camera import PinholeCamera
from replay.geometry import delta_between, matrix_to_se2, se2_to_matrix
from replay.grid import OccupancyGrid
from replay.log import types as T
from replay.log.fastcdr import fast_cdr, value_from_cdr
from replay.log.messages import Pose, Transform, to_ros
from replay.slam.config import SlamConfig
from replay.slam.errors import SlamError
from replay.slam.frames import validate_frame
from replay.slam.mapping import GlobalGrid, ScanBuilder
from replay.slam.slam import SlamOutput, Tracking


def as_logged(value: Any, msgtype: str, frame_id: str) -> Any:
    """``value`` as a log reader decodes it after the writer encoded it (quaternion round trip
    included): what a replay of the log will see."""
    data = fast_cdr(value, msgtype, 0, frame_id)
    if data is None:
        data = bytes(T.typestore().serialize_cdr(to_ros(value, msgtype, 0, frame_id), msgtype))
    return value_from_cdr(data, msgtype)


def logged_pose_matrix(x: float, y: float, yaw: float) -> np.ndarray:
    """The 4×4 pose a ``/ground_truth/pose`` message of (x, y, yaw) decodes to."""
    return as_logged(Pose(matrix=se2_to_matrix(x, y, yaw), frame_id="world"), T.POSE_STAMPED, "world").matrix


def logged_transform_matrix(parent: str, child: str, matrix: np.ndarray) -> np.ndarray:
    """The 4×4 matrix a ``/tf_static`` transform decodes to."""
    return as_logged([Transform(parent, child, matrix)], T.TF, "")[0].matrix


class OracleSlam:
    """SLAM's mapping on the true pose: no odometry, no losses, no loop closures.

    Args:
        config: the SLAM parameters (the grid's, the keyframe distances, the map rate).
        camera: intrinsics of the frames.
        mount_height: camera height above the floor (m).
        T_world_map: the map frame in the ground truth's frame (the known start pose, as
            logged in ``/tf_static``).
    """

    def __init__(self, config: SlamConfig, camera: PinholeCamera, mount_height: float,
                 T_world_map: np.ndarray):
        if camera.width < 16 or camera.height < 16:
            raise SlamError(f"camera {camera.width}x{camera.height} is too small for SLAM")
        c = config
        self.cfg = config
        self.camera = camera
        self.scans = ScanBuilder.from_config(c, camera, mount_height)
        self.grid = GlobalGrid(c.grid_cell_size, c.grid_occupied_ratio)
        self._T_map_world = np.linalg.inv(np.asarray(T_world_map, dtype=float))
        self._last_kf: np.ndarray | None = None
        self.n_keyframes = 0
        self._next_grid_ns: int | None = None
        self._period_ns = int(round(1e9 / c.detection_rate))

    def map(self) -> OccupancyGrid | None:
        return self.grid.to_grid()

    def step(self, rgb: np.ndarray, depth: np.ndarray | None, t_ns: int, T_world_base: np.ndarray) -> SlamOutput:
        """One frame with its true pose (base_link in ``world``, as logged).

        Raises:
            SlamError: images of the wrong shape or dtype, a bad timestamp or pose.
        """
        if isinstance(t_ns, bool) or not isinstance(t_ns, (int, np.integer)) or t_ns < 0:
            raise SlamError(f"t_ns must be a non-negative integer (simulated time in ns), got {t_ns!r}")
        M = np.asarray(T_world_base, dtype=float)
        if M.shape != (4, 4) or not np.all(np.isfinite(M)):
            raise SlamError("the oracle pose must be a finite 4x4 matrix")
        rgb, depth = validate_frame(rgb, depth, self.camera, None)
        pose = se2_to_matrix(*matrix_to_se2(self._T_map_world @ M))
        depth_ok = np.count_nonzero(depth) >= self.cfg.odom_min_depth_ratio * depth.size
        is_kf = False
        if depth_ok:
            c = self.cfg
            if self._last_kf is None:
                is_kf = True
            else:
                dt, dr = delta_between(self._last_kf, pose)
                is_kf = dt > c.odom_keyframe_translation or dr > math.radians(c.odom_keyframe_rotation)
            if is_kf:
                self.grid.add(self.scans.build(depth), pose)
                self._last_kf = pose
                self.n_keyframes += 1
        grid = None
        if self._next_grid_ns is None:
            self._next_grid_ns = int(t_ns)
        if t_ns >= self._next_grid_ns:
            grid = self.map()
            while self._next_grid_ns <= t_ns:
                self._next_grid_ns += self._period_ns
        return SlamOutput(t_ns=int(t_ns), pose=pose, pose2d=matrix_to_se2(pose), tracking=Tracking.ORACLE,
                          fitness=1.0, inlier_rmse=0.0, n_keyframes=self.n_keyframes, n_loop_closures=0,
                          n_losses=0, is_keyframe=is_kf, grid=grid)
