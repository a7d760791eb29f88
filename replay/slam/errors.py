"""Errors of the SLAM layer."""

from __future__ import annotations

from replay.errors import VslamError


class SlamError(VslamError, ValueError):
    """Bad input to SLAM: an image of the wrong shape or dtype, or a bad depth source."""
