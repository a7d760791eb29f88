"""RGB-D visual SLAM: odometry, keyframes, tracking loss, relocalisation, loops, grid."""

from replay.slam.config import SlamConfig
from replay.slam.errors import SlamError
from replay.slam.slam import Slam, SlamOutput, Tracking

__all__ = ["Slam", "SlamConfig", "SlamError", "SlamOutput", "Tracking"]
