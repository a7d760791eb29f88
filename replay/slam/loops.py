"""Loop closure: a new keyframe seen again in an older one, and the pose graph optimised.

Candidates come near the new keyframe's estimate (``RGBD/ProximityBySpace``, within a drift
budget) and by appearance among all older keyframes (``RGBD/LoopByAppearance``: the place
index's shortlist, ORB + PnP, then dense registration both ways).  An appearance loop is
closed only when successive detections agree on the map correction
(``RGBD/LoopConsistency``), and a loop is added only if the optimised graph holds every
measured edge (``RGBD/OptimizeMaxError``); loops that agree may switch off a wrong
relocalisation edge (``RGBD/LoopSwitchesRelocalisation``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from replay.geometry import delta_between, matrix_to_se2, offset_along, planar_delta, se2_to_matrix, turned
from replay.slam.config import SlamConfig
from replay.slam.graph import LOOP_SIGMA, RESET_SIGMA, Edge
from replay.slam.memory import Keyframe, Memory
from replay.slam.odometry import Registration, moved_along


@dataclass(eq=False)
class _LoopHypothesis:
    """A verified appearance loop not yet closed (RGBD/LoopConsistency): keyframe ``new`` seen
    again in keyframe ``old``, which moves the map near ``new`` by ``correction``."""

    round: int                            # the loop detection that found it
    new: int
    old: int
    reg: Registration
    correction: np.ndarray                # map-frame transform: loop pose of ``new`` @ inv(estimate)


class LoopCloser:
    """Loop detection on the newest keyframe and the pose graph's optimisation."""

    def __init__(self, config: SlamConfig, memory: Memory):
        self.cfg = config
        self.memory = memory
        self.n_loop_closures = 0
        self.n_switched = 0                  # relocalisation edges switched off by loops
        self._round = 0                      # loop detections so far
        self._hypotheses: list[_LoopHypothesis] = []

    def detect(self) -> bool:
        """Find a loop for the newest keyframe: among older keyframes near it
        (RGBD/ProximityBySpace), then by appearance among all of them (RGBD/LoopByAppearance);
        close a consistent one.  True when the graph's poses moved."""
        c = self.cfg
        if not c.loop_closure:
            return False
        mem = self.memory
        self._round += 1
        new = mem.keyframes[-1]
        P = mem.graph.poses
        # old enough not to be the chain's own neighbours; across a restart every keyframe
        # qualifies, the latest before the loss first of all (the place the robot lost track)
        old = [kf for kf in mem.keyframes[:new.id]
               if kf.id <= new.id - c.proximity_min_age or kf.segment < new.segment]
        if c.proximity_by_space:
            best = None
            for kf in old:
                dt, dr = delta_between(P[kf.id], P[new.id])
                if dt <= c.proximity_max_distance and dr <= math.radians(c.proximity_angle):
                    score = dt + 0.5 * dr
                    if best is None or score < best[0]:
                        best = (score, kf.id)
            if best is not None:
                kid = best[1]
                guess = np.linalg.inv(P[kid]) @ P[new.id]
                reg = mem.verify(new.rgbd, mem[kid], guess)
                if reg is not None:
                    # the estimate drifted this little since the candidate: a loop within that budget
                    travelled = new.path_m - mem[kid].path_m
                    ct, cr = delta_between(guess, reg.T)
                    if ct <= 0.05 + c.loop_max_correction * travelled and \
                            cr <= math.radians(5.0) + 0.02 * travelled and self._close(new, kid, reg):
                        return True
        if not c.loop_by_appearance or not old:
            return False
        # by appearance: wherever the estimate says the keyframes are, which is what repairs a
        # map whose heading broke (a wrong relocalisation, a reset, a turn odometry missed)
        query = mem.features(new)
        if len(query.descriptors) < c.vis_min_inliers:
            return False
        # the proximity candidate too: from its PnP pose, without the drift budget
        ranked = mem.ranked(query, [kf.id for kf in old])
        for _, kid in ranked[:c.reloc_max_candidates]:
            pnp, _ = mem.pnp_guess(query, mem[kid])
            if pnp is None:
                continue
            reg = mem.verify(new.rgbd, mem[kid], pnp)
            if reg is None:
                continue
            dt, dr = delta_between(pnp, reg.T)   # the images and the geometry must agree
            if dt > 0.3 or dr > math.radians(10.0):
                continue
            confirmed = self._confirmed(new, kid, reg)   # the views' own registration, both ways
            if c.loop_degenerate_budget:
                reg = self._within_budget(new, kid, reg)
            if self._consistent(new, kid, reg, confirmed):
                return True
        return False

    def _within_budget(self, new: Keyframe, kid: int, reg: Registration) -> Registration:
        """RGBD/LoopDegenerateBudget: the appearance loop ``kid`` → ``new``, with its position along
        the direction the old keyframe's view leaves unconstrained (or the new one's, turned into
        the old one's frame) the estimate's, where the loop would move it farther than the drift
        budget of a proximity loop.

        bench31/31 (orient, closed loop, seed 0, 76532cb), 198-199 s: looking west down the
        corridor from 16.3 m, keyframes 257 and 258 matched keyframes 14 and 13 of the start's
        look-around, 5.7 m farther down the same corridor, facing the same way: PnP and hybrid
        both put them 0.2 m apart (the truth 5.7 m; the heading, 9 deg, right); the two loops
        agreed with each other, the graph held them spread over 190 s of odometry, and the map
        jumped 5.5 m.  Along the corridor neither the walls nor its repeating texture tell the
        views apart; across it, and in heading, the loop was right (the estimate 11 deg off).
        Not across a restart (Odom/ResetCountdown), where the estimate's offset measured nothing."""
        old = self.memory[kid]
        if old.segment != new.segment:   # across a restart the estimate measured nothing
            return reg
        if old.free_dir is not None:
            u = old.free_dir
        elif new.free_dir is not None:
            u = turned(reg.T[:2, :2], new.free_dir)
        else:
            return reg
        guess = np.linalg.inv(self.memory.graph.poses[kid]) @ self.memory.graph.poses[new.id]
        d = offset_along(reg.T, guess, u)
        if abs(d) <= 0.05 + self.cfg.loop_max_correction * (new.path_m - old.path_m):
            return reg
        return moved_along(reg, u, d)

    def _consistent(self, new: Keyframe, kid: int, reg: Registration, confirmed: bool) -> bool:
        """RGBD/LoopConsistency: close the appearance loop ``kid`` → ``new`` with the recent ones
        whose map corrections agree with it, once there are enough of them; else keep it pending.
        A similar-looking place elsewhere matches one view; the place itself goes on matching,
        each view moving the map the same way.  A loop the reverse registration did not
        ``confirmed`` is refused (RGBD/LoopConsistencyReverse ``each``), or only joins pending
        ones and is never the first (``first``).  True when closed."""
        c = self.cfg
        if not confirmed and c.loop_consistency_reverse == "each":
            return False
        P = self.memory.graph.poses
        hyp = _LoopHypothesis(self._round, new.id, kid, reg, P[kid] @ reg.T @ np.linalg.inv(P[new.id]))
        recent = [h for h in self._hypotheses if self._round - h.round <= c.loop_consistency]
        agree = []
        for h in recent:
            if h.round == hyp.round:          # another candidate for the same view confirms nothing
                continue
            dt, dr = delta_between(h.correction @ P[new.id], hyp.correction @ P[new.id])
            if dt <= c.loop_consistency_translation and dr <= math.radians(c.loop_consistency_rotation):
                agree.append(h)
        if not confirmed and not agree:
            return False
        if len({h.round for h in agree}) + 1 < c.loop_consistency:
            self._hypotheses = recent + [hyp]
            return False
        if self.add_loops([(h.old, h.new, h.reg) for h in agree] + [(kid, new.id, reg)],
                          switch=c.loop_consistency >= 2):
            self._hypotheses = []
            return True
        self._hypotheses = [h for h in recent if h not in agree]
        return False

    def _confirmed(self, new: Keyframe, kid: int, reg: Registration) -> bool:
        """The reverse registration (``kid``'s view against ``new``'s) gives the inverse transform."""
        back = self.memory.verify(self.memory[kid].rgbd, new, np.linalg.inv(reg.T))
        if back is None:
            return False
        dt, dr = planar_delta(reg.T @ back.T)
        return dt <= 0.02 and dr <= math.radians(0.5)

    def _close(self, new: Keyframe, kid: int, reg: Registration) -> bool:
        """Add the loop ``kid`` → ``new`` if the reverse registration confirms it and the optimised
        graph holds every measured edge within RGBD/OptimizeMaxError; True when added."""
        return self._confirmed(new, kid, reg) and self.add_loops([(kid, new.id, reg)])

    def add_loops(self, loops: list[tuple[int, int, Registration]], switch: bool = False) -> bool:
        """Add loop edges (old, new, registration) and optimise, unless the optimised graph holds
        some measured edge beyond RGBD/OptimizeMaxError (then none is added); True when added,
        and the graph's poses are the optimised ones.

        ``switch`` (loops confirmed by RGBD/LoopConsistency, with
        RGBD/LoopSwitchesRelocalisation): when the graph cannot hold them, a relocalisation
        between the loops' ends may be the wrong edge (a corridor matched the other way round
        after a long loss): the newest one whose switching off lets the graph hold every other
        measured edge is made a restart edge, which measures nothing, and the loops are added."""
        c = self.cfg
        graph = self.memory.graph
        for old, new, reg in loops:
            graph.add_edge(Edge(old, new, reg.T, *LOOP_SIGMA, True))
        poses = graph.optimise()
        if not self._holds(poses) and switch and c.loop_switches_relocalisation:
            first, last = min(o for o, _, _ in loops), max(n for _, n, _ in loops)
            suspects = [e for e in graph.edges if e.relocalisation and not e.reset and first < e.j <= last]
            before = graph.poses
            o, n, r = loops[-1]
            for e in reversed(suspects[-3:]):
                e.reset, sigmas = True, (e.sigma_t, e.sigma_yaw)
                e.sigma_t, e.sigma_yaw = RESET_SIGMA
                # the optimiser starts from the chain after the edge moved as the loop says: from
                # a segment turned round, Levenberg–Marquardt does not find its way back
                C = before[o] @ r.T @ np.linalg.inv(before[n])
                graph.poses = [p if k < e.j else se2_to_matrix(*matrix_to_se2(C @ p))
                               for k, p in enumerate(before)]
                poses = graph.optimise()
                graph.poses = before
                if self._holds(poses):
                    self.n_switched += 1
                    break
                e.reset = False
                e.sigma_t, e.sigma_yaw = sigmas
        if not self._holds(poses):
            del graph.edges[-len(loops):]
            return False
        graph.poses = [p.copy() for p in poses]
        self.n_loop_closures += len(loops)
        return True

    def _holds(self, poses: list[np.ndarray]) -> bool:
        """RGBD/OptimizeMaxError: every measured edge within that many standard deviations."""
        c = self.cfg
        graph = self.memory.graph
        # a reset edge measures nothing (tracking restarted where it was lost): it may bend freely
        worst = max((graph.edge_error(e, poses) for e in graph.edges if not e.reset), default=0.0)
        return not (c.optimize_max_error > 0 and worst > c.optimize_max_error)
