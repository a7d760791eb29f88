"""SLAM outputs as log messages: the one encoding the recorder and replay both use.

Replay reproduces a recording's ``/slam/*`` topics bit for bit only if both sides
turn a :class:`~replay.slam.slam.SlamOutput` into messages the same way; this is that way.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from replay.log.messages import Odometry, SlamStatus, Transform
from replay.log.topics import SLAM_MAP_TOPIC, SLAM_ODOM_TOPIC, SLAM_STATUS_TOPIC, TF_TOPIC

SLAM_TOPICS = (SLAM_ODOM_TOPIC, SLAM_STATUS_TOPIC, SLAM_MAP_TOPIC)
# replay.slam.Tracking → vslam_explore_msgs/SlamStatus.state
STATUS_STATE = {"ok": SlamStatus.TRACKING, "lost": SlamStatus.LOST, "relocalised": SlamStatus.RELOCALIZED,
                "oracle": SlamStatus.ORACLE}


def slam_messages(out: Any) -> list[tuple[str, Any]]:
    """The (topic, value) pairs one SLAM step publishes, in publishing order."""
    msgs: list[tuple[str, Any]] = [
        # visual odometry is the only odometry: map→odom stays identity and the SLAM
        # estimate (loop closures included) is odom→base_link
        (TF_TOPIC, [Transform("map", "odom", np.eye(4)), Transform("odom", "base_link", out.pose)]),
        (SLAM_ODOM_TOPIC, Odometry(matrix=out.pose)),
        (SLAM_STATUS_TOPIC, SlamStatus(state=int(STATUS_STATE[out.tracking.value]), fitness=float(out.fitness),
                                    inlier_rmse=float(out.inlier_rmse), n_keyframes=int(out.n_keyframes),
                                    n_loop_closures=int(out.n_loop_closures), n_losses=int(out.n_losses))),
    ]
    if out.grid is not None:
        msgs.append((SLAM_MAP_TOPIC, out.grid))
    return msgs
