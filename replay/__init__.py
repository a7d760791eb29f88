"""vslam-explore replay: everything computed from a session log."""

__version__ = "0.1.0"
