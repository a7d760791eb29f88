"""Relocalisation: a lost frame found again in memory.

Dense registration against the keyframes near the last good pose (``RGBD/LocalRadius``),
cycling through them over successive lost frames, and every few lost frames by appearance
among all keyframes (ORB + PnP, then dense registration).  A relocalisation must be one the
robot could have made in the time lost (``RGBD/RelocMaxSpeed``, ``RGBD/RelocMaxTurnRate``);
one the time lost does not bound must be confirmed by appearance
(``RGBD/RelocAppearanceTurn``).
"""

from __future__ import annotations

import math
from typing import Callable

import numpy as np

from replay.geometry import delta_between, se2_to_matrix
from replay.slam import features as feat
from replay.slam.config import SlamConfig
from replay.slam.memory import Memory
from replay.slam.odometry import Registration
from replay.slam.photometric import photometric_agreement
from replay.slam.tracking import Tracker

# every n-th lost frame also tries appearance (ORB + PnP) against all keyframes
_APPEARANCE_EVERY = 3
class Relocaliser:
    """Finds a lost frame in :class:`Memory` and puts the :class:`Tracker` there."""

    def __init__(self, config: SlamConfig, memory: Memory, tracker: Tracker):
        self.cfg = config
        self.memory = memory
        self.tracker = tracker

    def relocalise(self, cur, rgb, depth, lost_frames: int, lost_s: float) -> Registration | None:
        """Register the ``lost_frames``-th lost frame, lost for ``lost_s`` seconds, against keyframes
        near the last good pose, then by appearance; on success the tracker is placed in the
        keyframe it matched (``tracker.ref``) and the registration is returned."""
        c = self.cfg
        mem = self.memory
        last = self.tracker.pose
        query: list[feat.Features] = []   # this frame's ORB features, extracted once when needed

        def features() -> feat.Features:
            if not query:
                query.append(mem.extract(rgb, depth))
            return query[0]

        view = (rgb, depth)
        tried: set[int] = set()
        near = []
        for kf in mem.keyframes:
            dt, dr = delta_between(mem.pose(kf.id), last)
            if dt <= c.reloc_radius:
                d = np.linalg.inv(mem.pose(kf.id)) @ last
                # the robot may have turned while lost: beyond 30° hope for the keyframe's own heading
                guess = d if dr <= math.radians(30.0) else se2_to_matrix(d[0, 3], d[1, 3], 0.0)
                near.append((dt + 0.5 * dr, kf.id, guess))
        near.sort(key=lambda r: (r[0], r[1]))
        if near:
            # cycle through the near keyframes over successive lost frames, nearest first
            n = min(c.reloc_max_candidates, len(near))
            start = ((lost_frames - 1) * n) % len(near)
            for i in range(n):
                _, kid, guess = near[(start + i) % len(near)]
                tried.add(kid)
                reg = mem.verify(cur, mem[kid], guess)
                if reg is not None and self._relocalised(kid, reg, features, lost_s, view) is not None:
                    return reg
        if lost_frames % _APPEARANCE_EVERY:
            return None
        if len(features().descriptors) < c.vis_min_inliers:
            return None
        ranked = mem.ranked(features(), [kf.id for kf in mem.keyframes if kf.id not in tried])
        for _, kid in ranked[:c.reloc_max_candidates]:
            pnp_guess, _ = mem.pnp_guess(features(), mem[kid])
            if pnp_guess is None:
                continue
            reg = mem.verify(cur, mem[kid], pnp_guess)
            if reg is not None and self._relocalised(kid, reg, features, lost_s, view, pnp_guess) is not None:
                return reg
        return None

    def _relocalised(self, kid: int, reg: Registration, features: Callable[[], feat.Features],
                     lost_s: float, view: tuple[np.ndarray, np.ndarray],
                     pnp: np.ndarray | None = None) -> Registration | None:
        # the robot cannot have gone far while lost: a symmetric corridor seen the other way
        # round registers well too
        c = self.cfg
        pose = self.memory.pose(kid) @ reg.T
        jump, turn = delta_between(self.tracker.pose, pose)
        allowed_turn = 10.0 + c.reloc_max_turn_rate * lost_s
        if jump > 0.05 + c.reloc_max_speed * lost_s or turn > math.radians(allowed_turn):
            return None
        if c.reloc_appearance_turn < 180.0 and allowed_turn > c.reloc_appearance_turn:
            # lost long enough to have turned any way: the geometry alone cannot tell a corridor
            # from itself turned round, the images can (ORB + PnP must give the same pose)
            if pnp is None:
                pnp, _ = self.memory.pnp_guess(features(), self.memory[kid])
            if pnp is None:
                if c.reloc_photometric <= 0.0:
                    return None
                kf = self.memory[kid]
                ncc, n = photometric_agreement(view[0], view[1], kf.rgb, kf.depth, self.tracker.camera,
                                               self.memory.odom.T_bc, reg.T)
                if ncc < c.reloc_photometric or n < 500:
                    return None
            else:
                dt, dr = delta_between(pnp, reg.T)
                if dt > 0.3 or dr > math.radians(10.0):
                    return None
        self.tracker.place(kid, reg.T)
        return reg
