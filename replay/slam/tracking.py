"""Tracking: the pose of each frame from the reference keyframe's view.

Frame-to-keyframe dense registration (replay/slam/odometry.py) from a constant-velocity
guess, judged by fitness, RMSE and motion (:meth:`Tracker.plausible`), with the fallback
methods, then the nearby keyframes (``Odom/LocalKeyframes``) and frame-to-frame feature
odometry (``Odom/FeatureFallback``, replay/slam/flow.py) before a loss.  Reads the
``Odom/*`` parameters; docs/slam.md explains them.
"""

from __future__ import annotations

import math
from typing import Callable

import numpy as np

from replay.camera import PinholeCamera
from replay.geometry import (delta_between, matrix_to_se2, offset_along, planar_delta, se2_to_matrix, shifted_along,
                             turned)
from replay.slam.config import SlamConfig
from replay.slam.flow import feature_motion
from replay.slam.memory import Memory
from replay.slam.odometry import PLANAR_ICP, Registration, constraint_along, moved_along, weakest_direction
from replay.slam.photometric import photometric_agreement

_STRATEGIES = ("hybrid", "point_to_plane", "intensity")  # the odometry methods (Odom/Strategy)


def off_arc(step: np.ndarray) -> float:
    """How far (m) a planar frame-to-frame step is off sideways from the arc a differential drive
    makes with its forward part and turn (Odom/Holonomic false)."""
    x, y, yaw = matrix_to_se2(step)
    return abs(y - x * math.tan(0.5 * yaw))


def on_arc(step: np.ndarray) -> np.ndarray:
    """A planar frame-to-frame step with its sideways part replaced by the arc's (y = x tan(yaw / 2))."""
    x, _, yaw = matrix_to_se2(step)
    return se2_to_matrix(x, x * math.tan(0.5 * yaw), yaw)


class Tracker:
    """The current frame's pose: in the reference keyframe (``T_ref_cur``) and in the map (``pose``).

    While lost, ``pose`` holds the last good pose.  ``ref`` is -1 before the first keyframe.
    """

    def __init__(self, config: SlamConfig, camera: PinholeCamera, memory: Memory):
        self.cfg = config
        self.camera = camera
        self.memory = memory
        self.odom = memory.odom
        self.ref = -1                        # keyframe the current frame is tracked against
        self.T_ref_cur = np.eye(4)           # current base_link in the reference keyframe
        self.velocity = np.eye(4)            # last frame-to-frame motion (constant-velocity guess)
        self.pose = np.eye(4)
        self.path_m = 0.0                    # distance travelled by the estimate
        self.n_feature_steps = 0             # frames tracked by the corners (Odom/FeatureFallback, FeatureCheck)
        self._last_fitness = 1.0             # fitness of the last tracked frame
        self._method = config.odom_strategy  # the method that led the last tracking registration
        self._period = 0.0                   # time since the previous frame (s)
        self._prev_gray: np.ndarray | None = None   # the previous frame (Odom/FeatureFallback)
        self._prev_depth: np.ndarray | None = None
        self._prev_rgbd = None    # ... and its RGB-D image, when it was tracked (Odom/DegenerateStepCheck)
        # Odom/DegenerateStepCheck: the frame in the reference keyframe by the frame-to-frame steps
        # along its unconstrained direction (the accepted steps where the view does not constrain
        # it); None until the next keyframe once a frame could not be chained
        self._step_chain: np.ndarray | None = None
        self._step_next: np.ndarray | None = None    # the chain at this frame, once accepted
        self._step_velocity: np.ndarray | None = None  # the frame's step when it was moved to the chain
        # this frame's registration against the previous one, once made: (registration or None,)
        self._frame_ff: tuple[Registration | None] | None = None
        # the frame in the reference keyframe by the corners' steps alone (Odom/FeatureCheckDrift);
        # None once a frame had no corner step, until the next keyframe
        self._chain: np.ndarray | None = None
        self._chain_in_limits = False   # ... and each of its steps one the robot can make
        self._steps: list[tuple[float, float, float]] = []   # the last steps (x, y, yaw), for Odom/GuessSteady
        # this frame's corner step, once computed (Odom/GuessCorners computes it before the dense
        # registration, Odom/FeatureCheck reads it after): (step or None,); None until computed
        self._frame_step: tuple[np.ndarray | None] | None = None
        # the per-frame degeneracy check samples about 40 x 30 normals whatever the image size
        self._coarse_step = max(2, camera.width // 40)

    # -- the state ---------------------------------------------------------------------------------
    def guess(self) -> np.ndarray:
        """The constant-velocity prediction of the frame in the reference keyframe."""
        return self.T_ref_cur @ self.velocity

    def begin(self, period_ns: int) -> None:
        """A new frame, ``period_ns`` after the previous one."""
        self._period = max(period_ns, 0) * 1e-9
        self._frame_step = None
        self._frame_ff = None
        self._free_u: tuple[float, float] | None = None   # this frame's unconstrained direction (keyframe)

    def end(self, gray: np.ndarray | None, depth: np.ndarray, rgbd=None, tracked: bool = False) -> None:
        """The frame is done: it is the previous one for Odom/FeatureFallback, and, ``tracked``
        (its pose is ``pose``), for Odom/DegenerateStepCheck."""
        self._prev_gray, self._prev_depth = gray, depth
        self._prev_rgbd = rgbd if tracked and self.cfg.odom_degenerate_step_check > 0.0 else None

    def accept(self, reg: Registration) -> None:
        """The frame is at ``reg.T`` in the reference keyframe."""
        if self._step_chain is not None:
            self._step_chain = self._step_next if self._step_next is not None else \
                self._step_chain @ np.linalg.inv(self.T_ref_cur) @ reg.T
        self._step_next = None
        prev = self.pose
        self.T_ref_cur = reg.T
        self.pose = self.memory.pose(self.ref) @ reg.T
        self.velocity = np.linalg.inv(prev) @ self.pose
        if self._step_velocity is not None:   # moved to the chain (Odom/DegenerateStepCheck)
            self.velocity, self._step_velocity = self._step_velocity, None
        self._steps.append(matrix_to_se2(self.velocity))
        del self._steps[:-self.cfg.odom_guess_steady_frames]
        self._last_fitness = reg.fitness
        self.path_m += planar_delta(self.velocity)[0]

    def anchor(self, kid: int, pose: np.ndarray) -> None:
        """Track on from keyframe ``kid``, just taken at ``pose`` from this frame."""
        self.ref = kid
        self.T_ref_cur = np.eye(4)
        self.pose = pose.copy()
        self._last_fitness = 1.0             # the keyframe registers perfectly on itself
        self._chain = np.eye(4)
        self._chain_in_limits = True
        self._step_chain, self._step_next = np.eye(4), None

    def place(self, kid: int, T: np.ndarray) -> None:
        """Relocalised: the frame is at ``T`` in keyframe ``kid``, its motion unknown."""
        self.ref = kid
        self.T_ref_cur = T
        self.pose = self.memory.pose(kid) @ T
        self.velocity = np.eye(4)
        self._chain = None
        self._steps = []
        self._step_chain = self._step_next = None

    def stop(self) -> None:
        """Lost: the motion guess is forgotten."""
        self.velocity = np.eye(4)
        self._chain = None
        self._steps = []
        self._step_chain = self._step_next = None

    def follow_graph(self) -> None:
        """The graph moved the keyframes: the pose follows its reference."""
        self.pose = self.memory.pose(self.ref) @ self.T_ref_cur

    # -- registration ------------------------------------------------------------------------------
    def methods(self, depth: np.ndarray, step: int) -> tuple[str, str, float, tuple[float, float]]:
        """(method, fallback) for tracking against a view with this depth image, with the view's
        planar constraint and its weakest direction (:func:`weakest_direction`)."""
        c = self.cfg
        method, fallback = c.odom_strategy, c.odom_fallback_strategy
        lam, u = weakest_direction(depth, self.camera, self.odom.T_bc, c.odom_depth_max, step)
        if method == "point_to_plane" and fallback != "none" and lam < c.odom_min_planar_constraint:
            # point-to-plane would slide along the walls here, unnoticed: it may not even be the fallback
            method = c.odom_degenerate_strategy
            fallback = "hybrid" if method != "hybrid" else "intensity"
        return method, fallback, lam, u

    def track(self, cur, depth: np.ndarray, depth_ok: bool, gray: np.ndarray | None) -> Registration:
        """The frame registered against the reference keyframe (judge it with :meth:`plausible`)."""
        guess = self.guess()
        if not depth_ok:
            return Registration(guess, 0.0, 0.0, 0.0, False)
        start = self._corner_start(gray, guess)
        kf = self.memory[self.ref]
        if self.cfg.odom_degenerate_step_start and kf.free_dir is not None and \
                self.cfg.odom_degenerate_step_check > 0.0 and self._step_chain is not None:
            at = self._chain_at(cur, depth, kf.free_dir)
            if at is not None:
                start = shifted_along(start, kf.free_dir, offset_along(start, at[0], kf.free_dir))
        method, fallback = kf.method, kf.fallback
        view: tuple[str, str, float, tuple[float, float]] | None = None   # the view's own methods()
        if method == "point_to_plane" and fallback != "none":
            # the keyframe was well constrained, but the view may have turned degenerate since
            # (driving into a corridor), where even standing still fits and the estimate stalls:
            # then the degenerate strategy leads, and point-to-plane, which still gets turns
            # right there, is its fallback
            view = self.methods(depth, self._coarse_step)
            if view[0] != method:
                method, fallback = self.cfg.odom_degenerate_strategy, method
        self._method = method
        self._free_u = kf.free_dir
        if self._free_u is None and view is not None and view[0] != kf.method:
            self._free_u = self._view_free_direction(view)
        tried: list[Registration] = []

        def register(init: np.ndarray, meth: str) -> Registration:
            tried.append(self.odom.register(cur, kf.rgbd, init, meth))
            return tried[-1]

        reg = self._track_methods(register, guess, method, fallback, start)
        if self.cfg.odom_degenerate_turn_from_planes and method == self.cfg.odom_degenerate_strategy \
                and method != "point_to_plane" and reg.solved and self.plausible(reg, guess):
            reg = self._turn_from_planes(cur, depth, kf, reg, guess, view)
        if kf.free_dir is not None and tried[0].solved and not self.plausible(reg, guess):
            # Odom/DegenerateMotionPrior: the keyframe's surfaces leave one direction of planar
            # motion unobserved (a plain wall ahead) and the estimate slid along it: there the
            # first estimate keeps the motion guess, the rest (the turn, the distance to the
            # wall) is measured
            reg = tried[0]
            reg = moved_along(reg, kf.free_dir, offset_along(reg.T, guess, kf.free_dir))
        self._step_next = self._step_velocity = None
        if kf.free_dir is not None and self.cfg.odom_degenerate_step_check > 0.0 and \
                self._step_chain is not None and self.plausible(reg, guess):
            reg = self._check_degenerate_step(cur, depth, reg, guess, kf.free_dir)
        return reg

    def _turn_from_planes(self, cur, depth: np.ndarray, kf, reg: Registration, guess: np.ndarray,
                          view: tuple[str, str, float, tuple[float, float]] | None = None) -> Registration:
        """Odom/DegenerateTurnFromPlanes: ``reg`` (the degenerate strategy's estimate on a view
        that leaves one direction of planar motion unconstrained) with everything but its
        position along that direction from point-to-plane started at it.

        bench31/26 (the large-flat benchmark's log), 115-117 s: driving straight down a corridor,
        hybrid from the constant-velocity guess turned -0.2 to -0.7 deg a frame with the truth at
        0, the guess carrying each frame's error into the next; registered against the same
        keyframes, point-to-plane came within 0.1 deg of the true heading from every start tried
        (the truth, 1 deg off, standing still 12-20 cm back) and slid only along the corridor,
        which hybrid measures.

        Not where the view leaves no direction to keep (no surface normal at the per-frame
        check's coarse step): bench31/26's scripted loop (tools/bench_slam.py), 55.6-66 s, down a
        corridor whose walls were out of range at that step, the pose was point-to-plane's whole,
        and it stood still for 10 s while the robot drove 2.3 m.  (Asking more, that the view
        constrain the direction across the free one by Odom/DegenerateStepConstraint, lost most
        of the rule's gain on the large flats: bench31/22's ATE 0.056 -> 0.137 m.)

        ``view``: this frame's :meth:`methods` at the coarse step, where :meth:`track` has it."""
        u = kf.free_dir if kf.free_dir is not None else \
            self._view_free_direction(view or self.methods(depth, self._coarse_step))
        if u is None:
            return reg
        p2p = self.odom.register(cur, kf.rgbd, reg.T, "point_to_plane")
        if not p2p.solved or p2p.fitness < self.cfg.odom_min_fitness:
            return reg
        alt = moved_along(p2p, u, offset_along(p2p.T, reg.T, u))
        return alt if self.plausible(alt, guess, tight=True) else reg

    def _view_free_direction(self, view: tuple[str, str, float, tuple[float, float]]) -> tuple[float, float] | None:
        """The weakest direction of a view's :meth:`methods`, turned into the reference keyframe's
        frame, or None where the view has no surface normal in range (direction (0, 0))."""
        u = view[3]
        return None if u == (0.0, 0.0) else turned(self.T_ref_cur[:2, :2], u)

    def _constrains(self, depth: np.ndarray, free_dir: tuple[float, float]) -> bool:
        """The frame's surfaces constrain the keyframe's direction ``free_dir`` (keyframe
        coordinates) at least Odom/DegenerateStepConstraint (Odom/DegenerateStepCheck)."""
        u = turned(self.T_ref_cur[:2, :2], free_dir, inverse=True)
        # every other pixel, as the keyframe's own free direction: at the coarse step of the
        # per-frame degeneracy check a far wall at the end of a corridor leaves no normal
        return constraint_along(depth, self.camera, self.odom.T_bc, self.cfg.odom_depth_max, u,
                                2) >= self.cfg.odom_degenerate_step_constraint

    def _check_degenerate_step(self, cur, depth: np.ndarray, reg: Registration, guess: np.ndarray,
                               free_dir: tuple[float, float]) -> Registration:
        """Odom/DegenerateStepCheck: ``reg``, or ``reg`` moved along the keyframe's unconstrained
        direction ``free_dir`` to the chain of frame-to-frame steps since the keyframe, where
        the two are farther apart along it than the check's distance.

        Along that direction the keyframe's view matches itself at several offsets (a corridor
        whose walls are plain and whose doors or floor repeat): bench31/25 (oracle recording,
        seed 0, replayed), 166.5-170 s, the frame registered against its keyframe from 0.0-0.4 m
        ahead settles at 0.15 m (fitness 0.893), from 0.5-0.8 m at 0.64 m (0.883; the truth 0.65 m),
        and the estimate stood still for 2.5 s while the robot drove 0.6 m.  Against the previous
        frame, 2.5 cm away, there is one minimum: point-to-plane gave 2.1-2.5 cm a frame where
        the far wall was in range.  The chain takes such a step only where the frame's own
        surfaces constrain the direction (Odom/DegenerateStepConstraint: a wall in range at the
        end of the corridor); elsewhere point-to-plane against the previous frame stalls as
        well (bench31/31, 53-63 s, the same replay), and the chain follows the estimate.  The
        check is on the chain, not on each step: one step's noise is a few millimetres either
        way (compared step by step at 1 cm, the benchmark loops' drift doubled)."""
        if self._prev_rgbd is None:
            self._step_chain = None
            return reg
        at = self._chain_at(cur, depth, free_dir)
        if at is None:
            return reg
        chain, ff = at
        c = self.cfg
        self._step_next = chain
        d = offset_along(reg.T, chain, free_dir)
        if abs(d) <= c.odom_degenerate_step_check:
            return reg
        # not judged as a step from the previous frame: it moves the frames before it too (the
        # chain is what they were), and the motion from the previous frame is the chain's step
        self._step_velocity = ff.T
        return moved_along(reg, free_dir, d)

    def _chain_at(self, cur, depth: np.ndarray,
                  free_dir: tuple[float, float]) -> tuple[np.ndarray, Registration] | None:
        """The frame in the reference keyframe by the chain of frame-to-frame steps, and its step
        from the previous frame (point-to-plane, from the last step; made once a frame), where the
        frame's own surfaces constrain ``free_dir`` and that step is a good one."""
        if self._prev_rgbd is None or self._step_chain is None or not self._constrains(depth, free_dir):
            return None
        if self._frame_ff is None:
            ff = self.odom.register(cur, self._prev_rgbd, self.velocity, "point_to_plane")
            good = self._fits(ff) and self._within_limits(*planar_delta(ff.T))
            self._frame_ff = (ff if good else None,)
        ff = self._frame_ff[0]
        return None if ff is None else (self._step_chain @ ff.T, ff)

    def _corner_start(self, gray: np.ndarray | None, guess: np.ndarray) -> np.ndarray:
        """Odom/GuessCorners: where the dense registration starts, the frame at the corners' step
        from the previous one, or ``guess`` without such a step (or with one beyond
        Odom/MaxTranslation and Odom/MaxRotation of the prediction, or the robot's limits)."""
        if not self.cfg.odom_guess_corners:
            return guess
        step = self._step_of_frame(gray)
        reg = None if step is None else self._corner_registration(step, guess)
        return guess if reg is None else reg.T

    def _step_of_frame(self, gray: np.ndarray | None) -> np.ndarray | None:
        """The corners' step of this frame (Odom/FeatureCheckCorners, Odom/FeatureCheckInliers),
        computed once a frame."""
        if self._frame_step is None:
            c = self.cfg
            self._frame_step = (self._corner_step(gray, c.odom_feature_check_corners, c.odom_feature_check_inliers),)
        return self._frame_step[0]

    def _track_methods(self, register, guess: np.ndarray, method: str, fallback: str,
                       start: np.ndarray | None = None) -> Registration:
        """The tracking registration: the method from ``start`` (the guess, or the corners' step:
        Odom/GuessCorners), from standing still and from the last motion reversed
        (Odom/GuessReverse), the fallback."""
        start = guess if start is None else start
        from_start: dict[str, Registration] = {}   # each method registers from ``start`` once

        def at_start(meth: str) -> Registration:
            if meth not in from_start:
                from_start[meth] = register(start, meth)
            return from_start[meth]

        reg = at_start(method)
        moving = not np.array_equal(self.velocity, np.eye(4))
        ok = self.plausible(reg, guess)
        if moving and (not ok or reg.fitness < self._last_fitness - self.cfg.odom_guess_fitness_drop):
            # the motion changed (a turn began, ended or reversed) and the constant-velocity
            # guess led astray, which shows as a sudden fall in fitness: start again from
            # standing still, and keep the better fit
            starts = [self.T_ref_cur]
            rev = self.cfg.odom_guess_reverse
            if rev > 0.0 and planar_delta(self.velocity)[1] >= math.radians(rev):
                # the last motion was a turn, and it may have reversed: the guess is then twice
                # the step off, standing still once, and from both the registration can settle
                # short of the turn; the last motion reversed is the step itself (bench31/27,
                # SLAM, seed 0, 12.1 s: right after the 360° look-around, two frames estimated
                # at -0.2° each for -3°, 5.6° of heading lost for good).  Not after a step
                # forward, whose reverse no turn starts from (bench31/31, 59.6 s: a left turn
                # after driving came out 2° short from it)
                starts.append(self.T_ref_cur @ np.linalg.inv(self.velocity))
            for init in starts:
                retry = register(init, method)
                if self.plausible(retry, guess) and \
                        (not ok or retry.fitness > reg.fitness + 0.5 * self.cfg.odom_guess_fitness_drop):
                    reg, ok = retry, True
            if self.cfg.odom_guess_fitness_methods and ok and \
                    reg.fitness < self._last_fitness - self.cfg.odom_guess_fitness_drop:
                # still far less fit than the frame before: the method itself may have settled in a
                # wrong minimum (bench31/27, 97.3 s: a turn after a drive, hybrid from the guess and
                # from standing still both kept -0.3 to -0.6 deg of a +3 deg turn at fitness 0.37,
                # the frame before fitted 0.73); the other methods from where it started, the
                # fittest plausible one wins by the same margin
                for other in _STRATEGIES:
                    if other == method:
                        continue
                    alt = at_start(other)
                    if self.plausible(alt, guess, tight=True) and \
                            alt.fitness > reg.fitness + 0.5 * self.cfg.odom_guess_fitness_drop:
                        reg = alt
        if fallback in ("none", method) or self.plausible(reg, guess, tight=True):
            return reg
        alt = at_start(fallback)
        if self.plausible(alt, guess, tight=True):
            return alt
        if not self.plausible(reg, guess):
            if self.plausible(alt, guess):
                return alt
            # both failed: the remaining strategy is the last resort before a loss.  Near a
            # plain wall seen at a slant, point-to-plane slides along it and intensity finds
            # too little texture, while hybrid holds; declaring a loss there instead makes the
            # recovery turn and the path follower undo each other frame after frame
            last = next(m for m in _STRATEGIES if m not in (method, fallback))
            for init in (guess, self.T_ref_cur) if moving else (guess,):
                res = register(init, last)
                if self.plausible(res, guess):
                    return res
            return alt
        if self.plausible(alt, guess):
            # both loosely plausible: the one nearer the motion prior
            return alt if sum(self._deviation(alt, guess)) < sum(self._deviation(reg, guess)) else reg
        return reg

    def _deviation(self, reg: Registration, guess: np.ndarray) -> tuple[float, float]:
        """Distance (m, rad) of an estimate from the nearer motion prior.

        The priors are the constant-velocity guess and standing still: the velocity itself
        comes from noisy estimates, so either may be the better one.  "Nearer" weighs
        metres and radians by their limits, Odom/MaxTranslation and Odom/MaxRotation.
        """
        scale_t = max(self.cfg.odom_max_translation, 1e-9)
        scale_r = max(math.radians(self.cfg.odom_max_rotation), 1e-9)
        devs = [delta_between(prior, reg.T) for prior in (guess, self.T_ref_cur)]
        return min(devs, key=lambda d: d[0] / scale_t + d[1] / scale_r)

    def plausible(self, reg: Registration, guess: np.ndarray, tight: bool = False) -> bool:
        """Open3D reports success even when it failed: judge fitness, RMSE and motion ourselves."""
        c = self.cfg
        if not self._fits(reg):
            return False
        # the robot's own limits: a velocity built from a few bad estimates must not carry on
        if not self._within_limits(*delta_between(self.T_ref_cur, reg.T)):
            return False
        if not c.odom_holonomic and off_arc(np.linalg.inv(self.T_ref_cur) @ reg.T) > c.odom_lateral_tolerance:
            return False
        dt, dr = self._deviation(reg, guess)
        if tight:
            return dt <= c.odom_fallback_translation and dr <= math.radians(c.odom_fallback_rotation)
        return dt <= c.odom_max_translation and dr <= math.radians(c.odom_max_rotation)

    def _fits(self, reg: Registration) -> bool:
        """The registration solved, with Odom/MinFitness, Odom/MaxRmse and Odom/MaxOutOfPlane."""
        c = self.cfg
        return reg.solved and reg.fitness >= c.odom_min_fitness and reg.inlier_rmse <= c.odom_max_rmse and \
            reg.out_of_plane <= c.odom_max_out_of_plane

    def _within_limits(self, step_t: float, step_r: float) -> bool:
        """A frame-to-frame step (m, rad) the robot can make: Odom/MaxSpeed (+ 2 cm) and
        Odom/MaxTurnRate (+ 2°) over the time since the previous frame."""
        c = self.cfg
        return step_t <= 0.02 + c.odom_max_speed * self._period and \
            step_r <= math.radians(2.0 + c.odom_max_turn_rate * self._period)

    def check_features(self, cur, gray: np.ndarray | None, reg: Registration, rgb: np.ndarray,
                       depth: np.ndarray) -> Registration:
        """Odom/FeatureCheck: the plausible dense estimate ``reg``, or, where the corners tracked
        from the previous frame move differently, the dense registration from their motion, or
        their motion itself (with Odom/FeatureCheckPhotometric, only where the view ``rgb``,
        ``depth`` agrees with the keyframe's at least as well there as at the dense estimate)."""
        c = self.cfg
        if not c.odom_feature_check:
            return reg
        guess = self.guess()
        step = self._step_of_frame(gray)
        self._chain = None if step is None or self._chain is None else self._chain @ step
        self._chain_in_limits = step is not None and self._chain is not None and self._chain_in_limits and \
            self._within_limits(*planar_delta(step))
        if step is None:
            return reg

        if c.odom_degenerate_corners and self._free_u is not None:
            reg = self._degenerate_corners(reg, step, guess, self._free_u)
        limit = math.radians(c.odom_feature_check_rotation)
        if c.odom_feature_check_turn > 0.0 and planar_delta(step)[1] >= limit:
            # Odom/FeatureCheckTurn: the corners turned more than the check's own limit, which is no
            # noise of theirs; there a dense step that keeps half the turn passes a 2° check frame
            # after frame (bench31/31, SLAM, orient, seed 0, 57.5-57.8 s: the corners -2.97°,
            # -2.79°, -3.07° with 51-62 inliers, dense -1.46°, -1.10°, -3.28°: 3° lost in one
            # 9° turn, fixed in by the next keyframe)
            limit = min(limit, math.radians(c.odom_feature_check_turn))

        def agrees(r: Registration) -> bool:
            dt, dr = delta_between(np.linalg.inv(self.T_ref_cur) @ r.T, step)
            return dt <= c.odom_feature_check_translation and dr <= limit

        kf = self.memory[self.ref]
        if not agrees(reg):
            again = self.odom.register(cur, kf.rgbd, self.T_ref_cur @ step, self._method)
            if self.plausible(again, guess) and agrees(again):
                reg = again
            else:
                corners = self._corner_registration(step, guess)
                if corners is not None and c.odom_feature_check_photometric and \
                        not self._agrees_as_well(corners, reg, rgb, depth, kf):
                    # the dense registration from the corners' motion came back to its own, and the
                    # view agrees better with the keyframe there: the corners are the ones astray
                    corners = None
                if corners is not None:
                    self.n_feature_steps += 1
                    reg = corners
        reg = self._check_drift(cur, reg, guess)
        reg = self._check_stall(cur, reg, guess, step)
        return self._check_steady(cur, reg, guess)

    def _degenerate_corners(self, reg: Registration, step: np.ndarray, guess: np.ndarray,
                            u: tuple[float, float]) -> Registration:
        """Odom/DegenerateCorners: ``reg`` with its position along the unconstrained direction ``u``
        (keyframe coordinates) that of the frame at the corners' ``step`` from the previous one.

        bench31/27 (the large-flat benchmark's log), 141.6-149.5 s: driving east down a narrow
        corridor with plain walls and its far end 9.8 m off (beyond Odom/DepthMax), hybrid measured
        -3.5 to +5.0 cm for each 2.5 cm step, and +3.5 cm for each 3 deg turn in place; the
        estimate fell 1.0 m behind in 8 s, the heading within 0.1 deg.  The corners on the walls'
        faint mottling (GFTT/QualityLevel 0.001) measured those steps to 0.12 cm on average,
        0.64 cm at worst (222 frames of that corridor).

        Not where the corners' turn differs from the dense estimate's by more than
        Odom/DegenerateCornersRotation: turning in place in bench31/23 at 50.1-50.4 s, the corners
        measured -2.55 and -1.93 deg for 3 deg turns, with 3 and 15 cm of motion that was not
        there (the dense turn: 3.00 deg), and the frame taken there was lost.  Nor where the two
        steps differ by Odom/DegenerateCornersTranslation or less: the corners' forward steps come
        out short, by 0.11-0.13 cm a 2.5 cm step on average in bench31/20 and /27, and taken on
        every frame they put bench31/20's estimate 0.1 m behind along 3 m of corridor."""
        c = self.cfg
        at = self.T_ref_cur @ step
        turn = abs(delta_between(np.linalg.inv(self.T_ref_cur) @ reg.T, step)[1])
        d = offset_along(reg.T, at, u)
        if turn > math.radians(c.odom_degenerate_corners_rotation) or abs(d) <= c.odom_degenerate_corners_translation:
            return reg
        moved = moved_along(reg, u, d)
        return moved if self.plausible(moved, guess) else reg

    def _agrees_as_well(self, a: Registration, b: Registration, rgb: np.ndarray, depth: np.ndarray, kf) -> bool:
        """The view agrees with keyframe ``kf`` photometrically at least as well at ``a`` as at
        ``b`` (:func:`photometric_agreement`; either side too plain to tell: true).

        A fine repeated wallpaper lets the corners' optical flow lock one period off: bench31/28
        (the large-flat benchmark's log, oracle-driven), turning in place in a room's corner at
        160 s, the corners measured 0.8° for a 3° step, the dense registration 3.0° from any
        start; taking the corners lost 2.2° a frame on two frames."""
        na, ka = photometric_agreement(rgb, depth, kf.rgb, kf.depth, self.camera, self.odom.T_bc, a.T)
        nb, kb = photometric_agreement(rgb, depth, kf.rgb, kf.depth, self.camera, self.odom.T_bc, b.T)
        if min(ka, kb) < 500 or na == 0.0 or nb == 0.0:
            return True
        return na >= nb

    def _check_drift(self, cur, reg: Registration, guess: np.ndarray) -> Registration:
        """Odom/FeatureCheckDrift: ``reg``, or, where its heading in the reference keyframe has
        drifted from the corners' chain, the frame registered again from the chain, or ``reg``
        turned to the chain's heading."""
        limit = math.radians(self.cfg.odom_feature_check_drift)
        chain = self._chain
        if limit <= 0.0 or chain is None or delta_between(chain, reg.T)[1] <= limit:
            return reg
        # the heading is what breaks maps, and the corners' forward motion is the noisier one:
        # failing the registration, keep the dense position and take the chain's heading
        T = reg.T.copy()
        T[:3, :3] = chain[:3, :3]
        return self._from_chain(cur, reg, guess, chain, lambda r: delta_between(chain, r.T)[1] <= 0.5 * limit, T)

    def _from_chain(self, cur, reg: Registration, guess: np.ndarray, chain: np.ndarray,
                    holds: Callable[[Registration], bool], T: np.ndarray,
                    step: np.ndarray | None = None) -> Registration:
        """Odom/FeatureCheckDrift and Odom/FeatureCheckStall, where ``reg`` strayed from the
        corners' ``chain`` since the reference keyframe: the frame registered again from the
        chain, where that is plausible and ``holds``; else ``reg`` at ``T`` (its pose with the
        chain's heading or position), where that is plausible; else ``reg``.

        Not while the chain has turned more than Odom/FeatureCheckRotation since the keyframe: on
        a turn the chain of a few noisy steps is no better than the dense estimate (bench31/19,
        SLAM, seed 0: 3.4° lost at 37 s by snapping to it), and turning in place its steps carry
        centimetres of motion that was not there (bench31/23, 50.1-50.4 s: 3 and 15 cm on two 3°
        turns).  A straight drive is where a slow drift or a stall hides under the per-frame check.

        With the corners' last ``step`` (Odom/FeatureCheckStallMoves): "plausible" is against the
        chain (Odom/MaxTranslation, Odom/MaxRotation), not as one step from the previous frame,
        the motion guess takes ``step``, and only on a chain each of whose steps the robot can
        make (see :meth:`_check_stall`)."""
        if planar_delta(chain)[1] > math.radians(self.cfg.odom_feature_check_rotation):
            return reg
        if step is None:
            def ok_part(r: Registration) -> bool:
                return self.plausible(r, guess)
            ok_again = ok_part
        else:
            if not self._chain_in_limits:
                return reg
            c = self.cfg

            def ok_part(r: Registration) -> bool:   # near the chain
                dt, dr = delta_between(chain, r.T)
                return dt <= c.odom_max_translation and dr <= math.radians(c.odom_max_rotation)

            def ok_again(r: Registration) -> bool:
                return self._fits(r) and ok_part(r)
        again = self.odom.register(cur, self.memory[self.ref].rgbd, chain, self._method)
        if ok_again(again) and holds(again):
            out = again
        else:
            out = Registration(T, reg.fitness, reg.inlier_rmse, reg.out_of_plane, reg.solved)
            if not ok_part(out):
                return reg
            self.n_feature_steps += 1
        if step is not None:
            self._step_velocity = step
        return out

    def _check_steady(self, cur, reg: Registration, guess: np.ndarray) -> Registration:
        """Odom/GuessSteady: ``reg``, or, where the motion has been steady and ``reg`` leaves it,
        the frame registered from the constant-velocity ``guess``, where that holds at the guess
        and fits nearly as well.

        bench31/29 (the final code's oracle recording, seed 0, replayed), 237.5 s: twelve frames into
        a right turn in place at 3 deg a frame, facing a wall with a dot grid whose period is the
        turn's image shift (4.6 px at 160 px) beside a striped door jamb, the corners measured
        0.02 deg and 3.8 cm forward, the dense registration from there -0.11 deg and 2.5 cm
        sideways (fitness 0.807), and from the guess -3.05 deg (fitness 0.796); the next frame lost
        3.4 deg more, and the heading was 7 deg off for the rest of the session."""
        margin = self.cfg.odom_guess_steady
        hist = self._steps
        if margin <= 0.0 or len(hist) < self.cfg.odom_guess_steady_frames:
            return reg
        mean = np.mean(hist, axis=0)
        # a turn in place only: along a corridor that leaves the motion unconstrained, a drive's
        # guess would hold too after the robot stopped, frame after frame
        if any(math.hypot(h[0] - mean[0], h[1] - mean[1]) > 0.01 or abs(h[2] - mean[2]) > math.radians(0.5)
               for h in hist) or math.hypot(mean[0], mean[1]) > 0.01 or abs(mean[2]) < math.radians(1.0):
            return reg

        def holds(r: Registration) -> bool:
            dt, dr = delta_between(guess, r.T)
            return dt <= 0.01 and dr <= math.radians(1.0)

        if holds(reg):
            return reg
        alt = self.odom.register(cur, self.memory[self.ref].rgbd, guess, self._method)
        return alt if self.plausible(alt, guess, tight=True) and holds(alt) and alt.fitness >= reg.fitness - margin \
            else reg

    def _check_stall(self, cur, reg: Registration, guess: np.ndarray, step: np.ndarray) -> Registration:
        """Odom/FeatureCheckStall: ``reg``, or, where the corners' chain since the reference
        keyframe has moved farther than the check's distance and ``reg`` less than half as far
        along it, the frame registered again from the chain, or ``reg`` at the chain's position.

        bench31/31 (the large-flat benchmark's log), 182.4-183.4 s: driving straight at 2.5 cm a
        frame against keyframe 240 (taken at 182.1 s), the dense estimate stepped -3.8 cm, then
        stood still for ten frames (steps under 0.4 cm) with its fitness falling from 0.89 to
        0.60, when keyframe 241 was taken: 31 cm lost for good, most of the flat's ATE (0.247 m).
        Each frame's shortfall was under Odom/FeatureCheckTranslation's 10 cm.  Not a distance
        between the two: the corners' steps come out short, 11 % at 181-185 s on that log (their
        optical flow against the flow the true step gives; 3.5 % on corners whose depth
        neighbourhood is smooth), so over a keyframe's 0.3 m the chain falls 5 cm behind a right
        dense estimate, and checked at 5 cm that way /19 went from 0.029 to 0.126 m.

        Odom/FeatureCheckStallMoves: the correction is judged against the chain, not as one step
        from the previous frame.  bench31/23 (the final code's oracle recording, seed 0,
        replayed), 129.2-131.2 s: driving west against keyframe 163, the estimate settled 2-5 cm
        behind each frame's start while the corners' chain ran on; the check fired with the chain
        7.3 cm past the frame's guess (then 9.7 and 12 cm), more than a frame's motion, and the
        correction was refused as implausible: the error grew 0.08 -> 0.67 m.  The frames before it stalled too, so the
        gap is theirs, as with Odom/DegenerateStepCheck.  Only on a chain each of whose steps the
        robot can make (Odom/MaxSpeed, Odom/MaxTurnRate): the same log at 47.1 s, one corners'
        step of -7.7 cm while the robot drove 2.5 cm forward made the chain 8.4 cm long, and taken
        there the frame was put 0.39 m off."""
        limit = self.cfg.odom_feature_check_stall
        chain = self._chain
        if limit <= 0.0 or chain is None:
            return reg
        length = float(np.hypot(chain[0, 3], chain[1, 3]))

        def moved_on(r: Registration) -> bool:   # half the chain's way along it, or more
            return float(r.T[0, 3] * chain[0, 3] + r.T[1, 3] * chain[1, 3]) / length >= 0.5 * length

        if length <= limit or moved_on(reg):
            return reg
        T = reg.T.copy()
        T[:2, 3] = chain[:2, 3]
        return self._from_chain(cur, reg, guess, chain, moved_on, T,
                                step if self.cfg.odom_feature_check_stall_moves else None)

    def _corner_step(self, gray: np.ndarray | None, corners: int, inliers: int) -> np.ndarray | None:
        """The motion since the previous frame from corners tracked into this one
        (replay/slam/flow.py, from the constant-velocity guess), or None."""
        c = self.cfg
        if gray is None or self._prev_gray is None or self._prev_depth is None:
            return None
        step, _ = feature_motion(self._prev_gray, self._prev_depth, gray, self.camera, self.odom.T_bc,
                                 np.linalg.inv(self.T_ref_cur) @ self.guess(), corners, inliers,
                                 c.vis_pnp_reprojection_error,
                                 holonomic=c.odom_holonomic and not c.odom_feature_arc,
                                 win_size=c.vis_flow_win_size, max_level=c.vis_flow_max_level,
                                 depth_edge=c.odom_feature_depth_edge, quality_level=c.gftt_quality_level)
        return step

    def _corner_registration(self, step: np.ndarray, guess: np.ndarray) -> Registration | None:
        """The frame at the corners' ``step`` from the previous one, or None beyond
        Odom/MaxTranslation and Odom/MaxRotation of the prediction or the robot's limits."""
        c = self.cfg
        reg = Registration(self.T_ref_cur @ step, 0.0, 0.0, 0.0, True)
        dt, dr = self._deviation(reg, guess)
        if dt > c.odom_max_translation or dr > math.radians(c.odom_max_rotation) or \
                not self._within_limits(*planar_delta(step)):
            return None
        return reg

    # -- before a loss -----------------------------------------------------------------------------
    def track_planar(self, cur) -> Registration | None:
        """Odom/PlanarFallback: the frame registered against the reference keyframe in the floor
        plane (x, y, yaw) with a prior toward the motion guess, or None where that is not
        plausible either.  The last try before a loss, after the local keyframes and the
        features: one plain wall in view makes the 6-DoF systems singular (bench31/01, 4.1 s, in
        the look-around, all nine tries unsolved), yet it fixes the heading and the distance to
        the wall, and the prior holds the slide along it."""
        guess = self.guess()
        # Odom/PlanarFallbackArc: the prior holds the slide where the robot's last step would have
        # taken it along its arc; a sideways part of that step (frames placed here before) is left
        # out, or it is carried on from frame to frame
        prior = self.T_ref_cur @ on_arc(self.velocity) if self.cfg.odom_planar_fallback_arc else guess
        reg = self.odom.register(cur, self.memory[self.ref].rgbd, prior, PLANAR_ICP)
        return reg if self.plausible(reg, guess) else None

    def track_local(self, cur) -> tuple[int, Registration] | None:
        """Odom/LocalKeyframes: the frame registered against another keyframe near the predicted
        pose, as the reference would have been (RTAB-Map's odometry tracks against a local map of
        keyframes, not one): (keyframe id, registration), or None."""
        c = self.cfg
        if c.odom_local_keyframes <= 0:
            return None
        mem = self.memory
        predicted = mem.pose(self.ref) @ self.guess()
        near = []
        for kf in mem.keyframes:
            if kf.id == self.ref:
                continue
            dt, dr = delta_between(mem.pose(kf.id), predicted)
            if dt <= c.reloc_radius and dr <= math.radians(c.proximity_angle):
                near.append((dt + 0.5 * dr, kf.id))
        near.sort()
        for _, kid in near[:c.odom_local_keyframes]:
            guess = np.linalg.inv(mem.pose(kid)) @ predicted
            reg = mem.verify(cur, mem[kid], guess)
            if reg is None:
                continue
            pose = mem.pose(kid) @ reg.T
            dt, dr = delta_between(predicted, pose)
            # and a step the robot can make: facing a plain wall the registration slides along it
            # (bench31/19, oracle-driven, 111.5-111.8 s: 3.9, 2.6, 9.4 cm per frame at 2.5)
            if dt <= c.odom_max_translation and dr <= math.radians(c.odom_max_rotation) and \
                    self._within_limits(*delta_between(self.pose, pose)):
                return kid, reg
        return None

    def track_features(self, gray: np.ndarray | None) -> tuple[int, Registration] | None:
        """Odom/FeatureFallback: the motion since the previous frame from tracked corners
        (replay/slam/flow.py), within Odom/MaxTranslation and Odom/MaxRotation of the prediction
        and the robot's limits: (reference keyframe, the frame's pose in it), or None."""
        step = self._corner_step(gray, self.cfg.vis_max_features, self.cfg.vis_min_inliers)
        reg = None if step is None else self._corner_registration(step, self.guess())
        if reg is None:
            return None
        self.n_feature_steps += 1
        return self.ref, reg
