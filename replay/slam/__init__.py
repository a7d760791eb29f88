"""RGB-D visual SLAM: odometry, keyframes, tracking loss, relocalisation, loops, grid."""

from replay.slam.config import SlamConfig

__all__ = ["SlamConfig"]
