"""Discrete-action path follower with the paper's look-around and tracking-loss recovery.

Turns are open loop in time (turn_rate × elapsed): during a tracking loss the SLAM
heading is frozen, and the look-around must not depend on it either.
"""

from __future__ import annotations

import math

from recorder.agent.actions import Action
from recorder.agent.config import FollowerConfig
from replay.geometry import wrap_angle

_EPS = 1e-6


class PathFollower:
    """Turns toward the next path point, or goes forward when facing it (paper, "Path Follower").

    Modes: ``look_around`` (turn 360° left at the start), ``follow``, ``recovery``
    (while SLAM is lost: 180° left, forward ``recovery_forward`` s, 180° left, again…).

    Args:
        cfg: follower configuration.
        turn_rate: the robot's turning speed (rad/s).
    """

    def __init__(self, cfg: FollowerConfig | None = None, turn_rate: float = math.radians(30.0)):
        self.cfg = cfg or FollowerConfig()
        self.turn_rate = float(turn_rate)
        self.mode = "look_around" if self.cfg.look_around else "follow"
        self.arrived = False            # the last follow step found the path's end reached
        self._look_until: float | None = None
        self._look_left = 2.0 * math.pi / self.turn_rate
        self._phase = 0
        self._phase_start = 0.0
        self._resume = self.mode

    def _phases(self) -> tuple[tuple[Action, float], ...]:
        half = math.pi / self.turn_rate
        return ((Action.LEFT, half), (Action.FORWARD, self.cfg.recovery_forward), (Action.LEFT, half))

    def step(self, t: float, pose: tuple[float, float, float], tracking_ok: bool,
             path: list[tuple[float, float]] | None) -> Action:
        """The action for the control interval starting at ``t``.

        Args:
            t: time (s).
            pose: SLAM pose (x, y, yaw).
            tracking_ok: SLAM tracking state.
            path: world points from the robot to the goal; None or empty → stay.
        """
        if not tracking_ok:
            return self._recover(t)
        if self.mode == "recovery":
            self.mode = self._resume
            if self.mode == "look_around":
                self._look_until = t + self._look_left
        if self.mode == "look_around":
            if self._look_until is None:
                self._look_until = t + self._look_left
            if t < self._look_until - _EPS:
                return Action.LEFT
            self.mode = "follow"
        return self._follow(pose, path)

    def _recover(self, t: float) -> Action:
        phases = self._phases()
        if self.mode != "recovery":
            if self.mode == "look_around" and self._look_until is not None:
                self._look_left = max(self._look_until - t, 0.0)
            self._resume = self.mode
            self.mode = "recovery"
            self._phase, self._phase_start = 0, t
        while t - self._phase_start >= phases[self._phase][1] - _EPS:
            self._phase_start += phases[self._phase][1]
            self._phase = (self._phase + 1) % len(phases)
            if phases[self._phase][1] <= _EPS and all(d <= _EPS for _, d in phases):
                break
        return phases[self._phase][0]

    def _follow(self, pose, path) -> Action:
        self.arrived = False
        if not path:
            return Action.STAY
        x, y, yaw = pose
        tol = self.cfg.waypoint_tolerance
        target = None
        for p in path[1:]:
            if math.hypot(p[0] - x, p[1] - y) > tol:
                target = p
                break
        if target is None:
            self.arrived = True
            return Action.STAY
        err = wrap_angle(math.atan2(target[1] - y, target[0] - x) - yaw)
        if abs(err) < math.radians(self.cfg.heading_tolerance_deg):
            return Action.FORWARD
        return Action.LEFT if err > 0 else Action.RIGHT
