"""vslam-explore recorder: the live closed loop that produces session logs."""

from replay import __version__  # one version for the project: replay/__init__.py

__all__ = ["__version__"]
