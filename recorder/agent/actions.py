"""The robot's discrete actions (what the follower commands and the simulator executes)."""

from __future__ import annotations

from enum import IntEnum


class Action(IntEnum):
    """One control step's command; LEFT turns counter-clockwise (positive yaw)."""

    FORWARD = 0
    LEFT = 1
    RIGHT = 2
    STAY = 3
