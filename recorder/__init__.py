"""vslam-explore recorder: the live closed loop that produces session logs."""

__version__ = "0.1.0"
