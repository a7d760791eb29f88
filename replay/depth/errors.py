"""Errors of the depth package."""

from __future__ import annotations

from replay.errors import VslamError


class DepthError(VslamError):
    """A depth dataset, checkpoint or model input is unusable; the message names the problem."""
