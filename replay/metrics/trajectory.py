"""Trajectory error of a log: SLAM's pose against the true pose, aligned by the known start pose.

The SLAM ``map`` frame is the start pose (``world → map`` on ``/tf_static``), so moving every
``/slam/odom`` pose by that one transform puts it in the ground truth's ``world`` frame; no
fitting is done, so an early heading error counts along the whole trajectory, as a user of the
map sees it.  This is evo's ``--align_origin`` when SLAM starts at its origin, as it does.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from replay.log import LogReader
from replay.log.topics import GT_POSE_TOPIC, SLAM_ODOM_TOPIC, TF_STATIC_TOPIC


@dataclass
class TrajectoryError:
    """Errors over the ``/slam/odom`` poses that have a ``/ground_truth/pose`` at the same time."""

    poses: int
    ate_rmse_m: float            # RMSE of the planar position error
    ate_max_m: float
    yaw_err_deg_rmse: float
    yaw_err_deg_max: float


def _yaw(T: np.ndarray) -> float:
    return math.atan2(T[1, 0], T[0, 0])


def trajectory_error(path: str | Path) -> TrajectoryError:
    """The error of a log's ``/slam/odom`` against its ``/ground_truth/pose``.

    Raises:
        LogError: the log cannot be read or lacks the topics (``/tf_static`` with
            ``world → map``, ``/slam/odom``, ``/ground_truth/pose``).
    """
    from replay.log.errors import LogError

    with LogReader(path, required_topics=(TF_STATIC_TOPIC, SLAM_ODOM_TOPIC, GT_POSE_TOPIC), warn=False) as log:
        T_wm = next((tf.matrix for tf in log.first(TF_STATIC_TOPIC) if tf.parent == "world" and tf.child == "map"),
                    None)
        if T_wm is None:
            raise LogError(f"{path}: /tf_static has no world → map transform (the start pose)")
        est: dict[int, np.ndarray] = {}
        gt: dict[int, np.ndarray] = {}
        for m in log.messages([SLAM_ODOM_TOPIC, GT_POSE_TOPIC]):
            (est if m.topic == SLAM_ODOM_TOPIC else gt)[m.log_time_ns] = m.value.matrix
    times = sorted(set(est) & set(gt))
    if not times:
        raise LogError(f"{path}: no /slam/odom pose has a /ground_truth/pose at the same time")
    d, dyaw = [], []
    for t in times:
        E = T_wm @ est[t]
        G = gt[t]
        d.append(math.hypot(E[0, 3] - G[0, 3], E[1, 3] - G[1, 3]))
        e = _yaw(E) - _yaw(G)
        dyaw.append(abs(math.degrees(math.atan2(math.sin(e), math.cos(e)))))
    d_arr, y_arr = np.asarray(d), np.asarray(dyaw)
    return TrajectoryError(poses=len(times), ate_rmse_m=float(np.sqrt(np.mean(d_arr ** 2))),
                           ate_max_m=float(d_arr.max()), yaw_err_deg_rmse=float(np.sqrt(np.mean(y_arr ** 2))),
                           yaw_err_deg_max=float(y_arr.max()))
