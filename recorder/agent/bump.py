"""The paper's bump detector: forward commanded, no forward motion in SLAM → an obstacle ahead.

It reads only the commanded actions and the SLAM pose (never the simulator), so it
finds obstacles the camera cannot see (a low box in front of a tall robot).
"""

from __future__ import annotations

import math

from recorder.agent.actions import Action


class BumpDetector:
    """Marks a point ahead of the robot when forward has made no progress for ``window`` seconds.

    Args:
        window: how long forward must have been commanded without motion (s).
        min_motion: SLAM displacement below this over the window is a bump (m).
        ahead: distance from the robot's centre to the marked point (m); just past the body.
        ttl: a mark is forgotten this long after it was made (s); ``inf`` keeps marks for the
            whole session.  A bump is weak evidence of where the obstacle is (the body may have
            caught a door frame beside the marked point), so a mark that closes a doorway
            must not close it for good; a real obstacle is simply bumped into again.
    """

    def __init__(self, window: float = 1.0, min_motion: float = 0.05, ahead: float = 0.25,
                 ttl: float = math.inf):
        self.window = float(window)
        self.min_motion = float(min_motion)
        self.ahead = float(ahead)
        self.ttl = float(ttl)
        self.marks: list[tuple[float, float]] = []   # world (x, y), oldest first
        self._made: list[float] = []                  # when each mark was made (s)
        self._anchor: tuple[float, float] | None = None   # where the robot last moved from
        self._fwd = 0.0                                   # forward time since then (s)
        self._prev: float | None = None                   # time of the previous step

    def expire(self, t: float) -> bool:
        """Forget the marks older than ``ttl`` at time ``t``; returns whether any went."""
        n = 0
        while n < len(self._made) and t - self._made[n] >= self.ttl - 1e-9:
            n += 1
        if n:
            del self.marks[:n], self._made[:n]
        return n > 0

    def forget(self) -> None:
        """Forget every mark (the explorer's recovery when they cut the robot off)."""
        self.marks.clear()
        self._made.clear()

    def reset(self) -> None:
        """Forget the motion history (marks are kept)."""
        self._anchor = None
        self._fwd = 0.0
        self._prev = None

    def step(self, t: float, commanded: Action, pose: tuple[float, float, float],
             tracking_ok: bool = True) -> tuple[float, float] | None:
        """Feed one control step.

        Forward time is summed over the forward steps since the robot last moved
        ``min_motion``, with the turns in place between them left out: a follower that
        pushes for half a second, turns a few degrees and pushes again is as stuck as one
        that pushes for a second, and the old rule (a second of forward without a break)
        never fired on it (bench31/03 orient pushed a low obstacle for 30 s).

        Args:
            t: time of ``pose`` (s).
            commanded: the action that was commanded over the interval ending at ``t``.
            pose: SLAM pose (x, y, yaw) at ``t``.
            tracking_ok: whether SLAM tracks; a frozen pose while lost is no evidence.

        Returns:
            The new mark (world x, y) when a bump is detected now, else None.
        """
        x, y, yaw = pose
        prev, self._prev = self._prev, t
        if not tracking_ok:
            self._anchor, self._fwd = None, 0.0
            return None
        if self._anchor is None or math.hypot(x - self._anchor[0], y - self._anchor[1]) >= self.min_motion:
            self._anchor, self._fwd = (x, y), 0.0
            return None
        if commanded != Action.FORWARD or prev is None:
            return None
        self._fwd += t - prev
        if self._fwd < self.window - 1e-6:
            return None
        mark = (x + self.ahead * math.cos(yaw), y + self.ahead * math.sin(yaw))
        self.marks.append(mark)
        self._made.append(t)
        self._anchor, self._fwd = (x, y), 0.0   # the next bump needs another full window
        return mark
