"""The SLAM front end and back end: one ``Slam.step`` per RGB-D frame.

Map frame: the robot's base_link at the first frame (on the floor), so the first
pose is the identity.  Estimates are constrained to SE(2): odometry's 6-DoF result
is projected to (x, y, yaw) because the robot drives on a floor and the camera
height is known; the out-of-plane remainder serves as a failure signal.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from enum import Enum
from typing import TYPE_CHECKING, Callable

import cv2
import numpy as np

from replay.camera import PinholeCamera
from replay.geometry import matrix_to_se2, se2_to_matrix
from replay.grid import OccupancyGrid
from replay.slam import features as feat
from replay.slam.config import SlamConfig
from replay.slam.errors import SlamError
from replay.slam.frames import validate_frame
from replay.slam.graph import Edge, PoseGraph
from replay.slam.mapping import GlobalGrid, Scan, ScanBuilder
from replay.slam.flow import feature_motion
from replay.slam.places import PlaceIndex
from replay.slam.odometry import Odometry, Registration, make_rgbd, pin_threads, weakest_direction

if TYPE_CHECKING:
    import open3d as o3d

# standard deviations of graph edges (m, rad): odometry per keyframe step, loops, resets
_ODOM_SIGMA = (0.02, math.radians(1.0))
_LOOP_SIGMA = (0.03, math.radians(1.5))
_RESET_SIGMA = (1.0, math.radians(30.0))
# every n-th lost frame also tries appearance (ORB + PnP) against all keyframes
_APPEARANCE_EVERY = 3
_STRATEGIES = ("hybrid", "point_to_plane", "intensity")  # the odometry methods (Odom/Strategy)


class Tracking(str, Enum):
    """Tracking state of one frame."""

    OK = "ok"
    LOST = "lost"
    RELOCALISED = "relocalised"
    ORACLE = "oracle"              # the pose is the ground truth (oracle-localisation ablation)


@dataclass
class SlamOutput:
    """What one SLAM step estimated.

    ``pose`` is base_link in the SLAM map frame (4×4); while lost it holds the last
    good pose.  ``grid`` is set only on the steps at ``Rtabmap/DetectionRate``.
    """

    t_ns: int
    pose: np.ndarray
    pose2d: tuple[float, float, float]
    tracking: Tracking
    fitness: float
    inlier_rmse: float
    n_keyframes: int
    n_loop_closures: int
    n_losses: int
    is_keyframe: bool
    grid: OccupancyGrid | None = None

    @property
    def lost(self) -> bool:
        return self.tracking == Tracking.LOST


@dataclass
class _Keyframe:
    id: int
    t_ns: int
    rgbd: o3d.t.geometry.RGBDImage
    rgb: np.ndarray
    depth: np.ndarray
    scan: Scan
    path_m: float                         # distance travelled when it was taken
    method: str                           # odometry method for frames tracked against it
    fallback: str
    free_dir: tuple[float, float] | None = None   # motion its view cannot constrain (degenerate)
    features: feat.Features | None = field(default=None, repr=False)
    segment: int = 0                      # tracking restarts (Odom/ResetCountdown) before it


@dataclass(eq=False)
class _LoopHypothesis:
    """A verified appearance loop not yet closed (RGBD/LoopConsistency): keyframe ``new`` seen
    again in keyframe ``old``, which moves the map near ``new`` by ``correction``."""

    round: int                            # the loop detection that found it
    new: int
    old: int
    reg: Registration
    correction: np.ndarray                # map-frame transform: loop pose of ``new`` @ inv(estimate)


def _planar_delta(T: np.ndarray) -> tuple[float, float]:
    """(translation m, |rotation| rad) of a planar transform."""
    x, y, yaw = matrix_to_se2(T)
    return math.hypot(x, y), abs(yaw)


def _delta_between(A: np.ndarray, B: np.ndarray) -> tuple[float, float]:
    """``_planar_delta(inv(A) @ B)`` for planar transforms, in closed form.

    The tests a step makes on motions (plausibility, keyframe distances, loop and
    relocalisation gates) call this a few dozen times a frame; a 4×4 LU inverse
    each time cost more than the rest of the test.
    """
    ca, sa, cb, sb = float(A[0, 0]), float(A[1, 0]), float(B[0, 0]), float(B[1, 0])
    ex, ey = float(B[0, 3] - A[0, 3]), float(B[1, 3] - A[1, 3])
    return (math.hypot(ca * ex + sa * ey, ca * ey - sa * ex),
            abs(math.atan2(ca * sb - sa * cb, ca * cb + sa * sb)))


def _off_arc(step: np.ndarray) -> float:
    """How far (m) a planar frame-to-frame step is off sideways from the arc a differential drive
    makes with its forward part and turn (Odom/Holonomic false)."""
    x, y, yaw = matrix_to_se2(step)
    return abs(y - x * math.tan(0.5 * yaw))


class Slam:
    """RGB-D visual SLAM (a Python stand-in for RTAB-Map).

    Args:
        config: parameters (RTAB-Map names).
        camera: intrinsics of the images passed to :meth:`step`.
        mount_height: camera height above the floor (m).
        depth_source: optional callable ``rgb -> depth`` (metres, H×W) used in place of
            sensor depth, e.g. a depth network.

    Raises:
        SlamError: a camera of impossible size.
    """

    def __init__(self, config: SlamConfig, camera: PinholeCamera, mount_height: float | None = None,
                 depth_source: Callable[[np.ndarray], np.ndarray] | None = None):
        if camera.width < 16 or camera.height < 16:
            raise SlamError(f"camera {camera.width}x{camera.height} is too small for SLAM")
        if depth_source is not None and not callable(depth_source):
            raise SlamError("depth_source must be a callable rgb -> depth")
        for key, its in (("Odom/Iterations", config.odom_iterations),
                         ("Odom/FallbackIterations", config.odom_fallback_iterations)):
            if not its or any(n < 1 for n in its):
                raise SlamError(f"{key} must list at least one positive iteration count per level, got {its}")
        pin_threads()
        self.cfg = config
        self.camera = camera
        if mount_height is None:   # the camera section's default (imported here: replay.recorded imports SLAM)
            from replay.recorded import CameraConfig
            mount_height = CameraConfig.mount_height
        self.mount_height = float(mount_height)
        self.depth_source = depth_source
        c = config
        self.odom = Odometry(camera, mount_height, c.odom_strategy, c.odom_depth_max, c.odom_iterations,
                             c.odom_planar, c.odom_fallback_iterations, c.odom_depth_outlier,
                             c.odom_depth_huber)
        self.scans = ScanBuilder.from_config(c, camera, mount_height)
        self.grid = GlobalGrid(c.grid_cell_size, c.grid_occupied_ratio)
        self.graph = PoseGraph()
        self.keyframes: list[_Keyframe] = []
        self._orb = cv2.ORB.create(nfeatures=c.vis_max_features, edgeThreshold=15, patchSize=15,
                                   fastThreshold=7)
        self._matcher = cv2.BFMatcher(cv2.NORM_HAMMING, crossCheck=True)
        self._ref = -1                       # keyframe the current frame is tracked against
        self._T_ref_cur = np.eye(4)          # current base_link in the reference keyframe
        self._velocity = np.eye(4)           # last frame-to-frame motion (constant-velocity guess)
        self._pose = np.eye(4)
        self._last_fitness = 1.0             # fitness of the last tracked frame
        self._path_m = 0.0
        self._lost_frames = 0
        self._state = Tracking.OK
        self._t_ns = self._prev_t_ns = 0
        self._lost_since_ns = 0
        self.n_losses = 0
        self._relocalised_ns: int | None = None
        self.n_loop_closures = 0
        self.n_switched = 0                  # relocalisation edges switched off by loops
        self.n_feature_steps = 0             # frames tracked by Odom/FeatureFallback
        self._prev_gray: np.ndarray | None = None   # the previous frame (Odom/FeatureFallback)
        self._prev_depth: np.ndarray | None = None
        self._segment = 0                    # tracking restarts so far
        self._next_grid_ns: int | None = None
        self._loop_checked = 0
        self._loop_round = 0                 # loop detections so far
        self._loop_hypotheses: list[_LoopHypothesis] = []
        self._places = PlaceIndex()          # the keyframes' ORB descriptors (Kp/IndexShortlist)
        self._grid_poses: list[np.ndarray] = []
        self._period_ns = int(round(1e9 / c.detection_rate))
        # the per-frame degeneracy check samples about 40 x 30 normals whatever the image size
        self._coarse_step = max(2, camera.width // 40)

    # -- public --------------------------------------------------------------------------------
    @property
    def pose(self) -> np.ndarray:
        """The current estimate of base_link in the map frame (4×4)."""
        return self._pose.copy()

    def map(self) -> OccupancyGrid | None:
        """The occupancy grid of all keyframes at their optimised poses (as emitted in :attr:`SlamOutput.grid`)."""
        self._update_grid()
        return self.grid.to_grid()

    def _update_grid(self) -> None:
        """Bring the fused grid to the current keyframe poses: add new scans, move shifted ones."""
        for kf in self.keyframes:
            new = self.graph.poses[kf.id]
            if kf.id >= len(self._grid_poses):
                self.grid.add(kf.scan, new)
                self._grid_poses.append(new)
                continue
            old = self._grid_poses[kf.id]
            dt, dr = _delta_between(old, new)
            if dt > 0.5 * self.cfg.grid_cell_size or dr > math.radians(0.3):
                self.grid.add(kf.scan, old, -1)
                self.grid.add(kf.scan, new, +1)
                self._grid_poses[kf.id] = new

    def step(self, rgb: np.ndarray, depth: np.ndarray | None, t_ns: int) -> SlamOutput:
        """Process one RGB-D frame.

        Args:
            rgb: uint8 (H, W, 3) image matching the camera.
            depth: float32/float64 metres or uint16 millimetres (H, W); 0, NaN and
                non-finite pixels are missing.  Ignored (may be None) with a depth source.
            t_ns: simulated time of the frame (ns), non-decreasing.

        Returns:
            The estimate for this frame.

        Raises:
            SlamError: images of the wrong shape or dtype, a bad timestamp, or a failing
                depth source.
        """
        if isinstance(t_ns, bool) or not isinstance(t_ns, (int, np.integer)) or t_ns < 0:
            raise SlamError(f"t_ns must be a non-negative integer (simulated time in ns), got {t_ns!r}")
        rgb, depth = validate_frame(rgb, depth, self.camera, self.depth_source)
        self._prev_t_ns, self._t_ns = self._t_ns, int(t_ns)
        cur = make_rgbd(rgb, depth)
        gray = cv2.cvtColor(rgb, cv2.COLOR_RGB2GRAY) if self.cfg.odom_feature_fallback else None
        depth_ok = bool(np.count_nonzero(depth) >= self.cfg.odom_min_depth_ratio * depth.size)
        fitness, rmse, is_kf = 0.0, 0.0, False
        if not self.keyframes:
            if depth_ok:
                self._add_keyframe(t_ns, cur, rgb, depth, np.eye(4), None)
                fitness, is_kf = 1.0, True
                self._state = Tracking.OK
            else:
                self._enter_lost()
        elif self._state != Tracking.LOST:
            reg = self._track(cur, depth, depth_ok)
            fitness, rmse = reg.fitness, reg.inlier_rmse
            if self._plausible(reg, self._guess()):
                self._accept(reg)
                is_kf = self._maybe_keyframe(t_ns, cur, rgb, depth, reg)
                self._state = Tracking.OK
            else:
                local = self._track_local(cur) if depth_ok else None
                if local is None and depth_ok:   # the new keyframe needs this frame's depth
                    local = self._track_features(gray)
                if local is None:
                    self._enter_lost()
                else:
                    kid, reg = local
                    fitness, rmse = reg.fitness, reg.inlier_rmse
                    self._ref = kid          # track on against it: the frame's pose in it is reg.T
                    self._accept(reg)
                    # track on from this very view, tied to the keyframe it registered against
                    self._add_keyframe(t_ns, cur, rgb, depth, self._pose.copy(),
                                       Edge(kid, -1, reg.T, *_ODOM_SIGMA, False))
                    is_kf = True
                    self._state = Tracking.OK
        else:
            self._lost_frames += 1
            reloc = self._relocalise(cur, rgb, depth) if depth_ok else None
            if reloc is not None:
                fitness, rmse = reloc.fitness, reloc.inlier_rmse
                self._state = Tracking.RELOCALISED
                self._lost_frames = 0
                self._relocalised_ns = self._t_ns
                # track on from this very view: the keyframe it matched may be far off, and
                # tracking against it again would flap between lost and relocalised
                self._add_keyframe(t_ns, cur, rgb, depth, self._pose.copy(),
                                   Edge(self._ref, -1, reloc.T, *_LOOP_SIGMA, False, relocalisation=True))
                is_kf = True
            elif depth_ok and 0 < self.cfg.odom_reset_countdown <= self._lost_frames:
                self._reset(t_ns, cur, rgb, depth)
                fitness, is_kf = 1.0, True
        self._prev_gray, self._prev_depth = gray, depth
        grid = None
        if self._next_grid_ns is None:
            self._next_grid_ns = int(t_ns)
        if t_ns >= self._next_grid_ns:
            # Rtabmap/DetectionRate: loop detection on the newest keyframe, then the map update
            if len(self.keyframes) > self._loop_checked:
                self._loop_checked = len(self.keyframes)
                self._detect_loop()
            grid = self.map()
            while self._next_grid_ns <= t_ns:
                self._next_grid_ns += self._period_ns
        return SlamOutput(
            t_ns=int(t_ns), pose=self._pose.copy(), pose2d=matrix_to_se2(self._pose), tracking=self._state,
            fitness=float(fitness), inlier_rmse=float(rmse), n_keyframes=len(self.keyframes),
            n_loop_closures=self.n_loop_closures, n_losses=self.n_losses, is_keyframe=is_kf, grid=grid)

    # -- tracking --------------------------------------------------------------------------------
    def _guess(self) -> np.ndarray:
        return self._T_ref_cur @ self._velocity

    def _methods(self, depth: np.ndarray, step: int) -> tuple[str, str, float, tuple[float, float]]:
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

    def _track(self, cur, depth: np.ndarray, depth_ok: bool) -> Registration:
        guess = self._guess()
        if not depth_ok:
            return Registration(guess, 0.0, 0.0, 0.0, False)
        kf = self.keyframes[self._ref]
        method, fallback = kf.method, kf.fallback
        if method == "point_to_plane" and fallback != "none":
            # the keyframe was well constrained, but the view may have turned degenerate since
            # (driving into a corridor), where even standing still fits and the estimate stalls:
            # then the degenerate strategy leads, and point-to-plane, which still gets turns
            # right there, is its fallback
            if self._methods(depth, self._coarse_step)[0] != method:
                method, fallback = self.cfg.odom_degenerate_strategy, method
        tried: list[Registration] = []

        def register(init: np.ndarray, meth: str) -> Registration:
            tried.append(self.odom.register(cur, kf.rgbd, init, meth))
            return tried[-1]

        reg = self._track_methods(register, guess, method, fallback)
        if kf.free_dir is not None and tried[0].solved and not self._plausible(reg, guess):
            # Odom/DegenerateMotionPrior: the keyframe's surfaces leave one direction of planar
            # motion unobserved (a plain wall ahead) and the estimate slid along it: there the
            # first estimate keeps the motion guess, the rest (the turn, the distance to the
            # wall) is measured
            reg = tried[0]
            ux, uy = kf.free_dir
            T = reg.T.copy()
            d = (T[0, 3] - guess[0, 3]) * ux + (T[1, 3] - guess[1, 3]) * uy
            T[0, 3] -= d * ux
            T[1, 3] -= d * uy
            reg = Registration(T, reg.fitness, reg.inlier_rmse, reg.out_of_plane, reg.solved)
        return reg

    def _track_methods(self, register, guess: np.ndarray, method: str, fallback: str) -> Registration:
        """The tracking registration: the method from the guess, from standing still, the fallback."""
        reg = register(guess, method)
        moving = not np.array_equal(self._velocity, np.eye(4))
        ok = self._plausible(reg, guess)
        if moving and (not ok or reg.fitness < self._last_fitness - self.cfg.odom_guess_fitness_drop):
            # the motion changed (a turn began, ended or reversed) and the constant-velocity
            # guess led astray, which shows as a sudden fall in fitness: start again from
            # standing still, and keep the better fit
            still = register(self._T_ref_cur, method)
            if self._plausible(still, guess) and \
                    (not ok or still.fitness > reg.fitness + 0.5 * self.cfg.odom_guess_fitness_drop):
                reg = still
        if fallback in ("none", method) or self._plausible(reg, guess, tight=True):
            return reg
        alt = register(guess, fallback)
        if self._plausible(alt, guess, tight=True):
            return alt
        if not self._plausible(reg, guess):
            if self._plausible(alt, guess):
                return alt
            # both failed: the remaining strategy is the last resort before a loss.  Near a
            # plain wall seen at a slant, point-to-plane slides along it and intensity finds
            # too little texture, while hybrid holds; declaring a loss there instead makes the
            # recovery turn and the path follower undo each other frame after frame
            last = next(m for m in _STRATEGIES if m not in (method, fallback))
            for init in (guess, self._T_ref_cur) if moving else (guess,):
                res = register(init, last)
                if self._plausible(res, guess):
                    return res
            return alt
        if self._plausible(alt, guess):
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
        devs = [_delta_between(prior, reg.T) for prior in (guess, self._T_ref_cur)]
        return min(devs, key=lambda d: d[0] / scale_t + d[1] / scale_r)

    def _plausible(self, reg: Registration, guess: np.ndarray, tight: bool = False) -> bool:
        """Open3D reports success even when it failed: judge fitness, RMSE and motion ourselves."""
        c = self.cfg
        if not reg.solved or reg.fitness < c.odom_min_fitness:
            return False
        if reg.inlier_rmse > c.odom_max_rmse or reg.out_of_plane > c.odom_max_out_of_plane:
            return False
        # the robot's own limits: a velocity built from a few bad estimates must not carry on
        if not self._within_limits(*_delta_between(self._T_ref_cur, reg.T)):
            return False
        if not c.odom_holonomic and _off_arc(np.linalg.inv(self._T_ref_cur) @ reg.T) > c.odom_lateral_tolerance:
            return False
        dt, dr = self._deviation(reg, guess)
        if tight:
            return dt <= c.odom_fallback_translation and dr <= math.radians(c.odom_fallback_rotation)
        return dt <= c.odom_max_translation and dr <= math.radians(c.odom_max_rotation)

    def _within_limits(self, step_t: float, step_r: float) -> bool:
        """A frame-to-frame step (m, rad) the robot can make: Odom/MaxSpeed (+ 2 cm) and
        Odom/MaxTurnRate (+ 2°) over the time since the previous frame."""
        c = self.cfg
        period = max(self._t_ns - self._prev_t_ns, 0) * 1e-9
        return step_t <= 0.02 + c.odom_max_speed * period and \
            step_r <= math.radians(2.0 + c.odom_max_turn_rate * period)

    def _track_local(self, cur) -> tuple[int, Registration] | None:
        """Odom/LocalKeyframes: the frame registered against another keyframe near the predicted
        pose, as the reference would have been (RTAB-Map's odometry tracks against a local map of
        keyframes, not one): (keyframe id, registration), or None."""
        c = self.cfg
        if c.odom_local_keyframes <= 0:
            return None
        predicted = self.graph.poses[self._ref] @ self._guess()
        near = []
        for kf in self.keyframes:
            if kf.id == self._ref:
                continue
            dt, dr = _delta_between(self.graph.poses[kf.id], predicted)
            if dt <= c.reloc_radius and dr <= math.radians(c.proximity_angle):
                near.append((dt + 0.5 * dr, kf.id))
        near.sort()
        for _, kid in near[:c.odom_local_keyframes]:
            guess = np.linalg.inv(self.graph.poses[kid]) @ predicted
            reg = self._verify(cur, self.keyframes[kid], guess)
            if reg is None:
                continue
            dt, dr = _delta_between(predicted, self.graph.poses[kid] @ reg.T)
            if dt <= c.odom_max_translation and dr <= math.radians(c.odom_max_rotation):
                return kid, reg
        return None

    def _track_features(self, gray: np.ndarray | None) -> tuple[int, Registration] | None:
        """Odom/FeatureFallback: the motion since the previous frame from tracked corners
        (replay/slam/flow.py), within Odom/MaxTranslation and Odom/MaxRotation of the prediction
        and the robot's limits: (reference keyframe, the frame's pose in it), or None."""
        c = self.cfg
        if gray is None or self._prev_gray is None or self._prev_depth is None:
            return None
        guess = self._guess()
        step, n = feature_motion(self._prev_gray, self._prev_depth, gray, self.camera, self.odom.T_bc,
                                 np.linalg.inv(self._T_ref_cur) @ guess, c.vis_max_features, c.vis_min_inliers,
                                 c.vis_pnp_reprojection_error,
                                 holonomic=c.odom_holonomic and not c.odom_feature_arc)
        if step is None:
            return None
        T = self._T_ref_cur @ step
        reg = Registration(T, 0.0, 0.0, 0.0, True)
        dt, dr = self._deviation(reg, guess)
        if dt > c.odom_max_translation or dr > math.radians(c.odom_max_rotation) or \
                not self._within_limits(*_planar_delta(step)):
            return None
        self.n_feature_steps += 1
        return self._ref, reg

    def _accept(self, reg: Registration) -> None:
        prev = self._pose
        self._T_ref_cur = reg.T
        self._pose = self.graph.poses[self._ref] @ reg.T
        self._velocity = np.linalg.inv(prev) @ self._pose
        self._last_fitness = reg.fitness
        self._path_m += _planar_delta(self._velocity)[0]

    def _enter_lost(self) -> None:
        if self._state != Tracking.LOST:
            # a loss right after a relocalisation is the same loss event going on
            relapse = (self._relocalised_ns is not None and
                       self._t_ns - self._relocalised_ns <= self.cfg.odom_loss_merge * 1e9)
            if not relapse:
                self.n_losses += 1
                self._lost_since_ns = self._t_ns
        self._state = Tracking.LOST
        self._lost_frames = 0
        self._velocity = np.eye(4)

    def _maybe_keyframe(self, t_ns: int, cur, rgb, depth, reg: Registration) -> bool:
        c = self.cfg
        dt, dr = _planar_delta(reg.T)
        if not (reg.fitness < c.odom_keyframe_thr or dt > c.odom_keyframe_translation
                or dr > math.radians(c.odom_keyframe_rotation)):
            return False
        self._add_keyframe(t_ns, cur, rgb, depth, self._pose, Edge(self._ref, -1, reg.T, *_ODOM_SIGMA, False))
        return True

    def _add_keyframe(self, t_ns: int, cur, rgb, depth, pose: np.ndarray, edge: Edge | None) -> None:
        c = self.cfg
        method, fallback, lam, u = self._methods(depth, 2)
        free_dir = None
        if c.odom_degenerate_motion_prior and lam < c.odom_min_planar_constraint and u != (0.0, 0.0):
            free_dir = u
        kf = _Keyframe(len(self.keyframes), int(t_ns), cur, rgb, depth, self.scans.build(depth), self._path_m,
                       method, fallback, free_dir, segment=self._segment)
        self.keyframes.append(kf)
        if c.index_shortlist > 0:
            self._places.add(kf.id, self._features(kf).descriptors)
        self.graph.add_node(pose)
        if edge is not None:
            edge.j = kf.id
            self.graph.add_edge(edge)
        self._ref = kf.id
        self._T_ref_cur = np.eye(4)
        self._pose = pose.copy()
        self._last_fitness = 1.0             # the keyframe registers perfectly on itself

    def _reset(self, t_ns: int, cur, rgb, depth) -> None:
        """Odom/ResetCountdown: restart tracking at the last good pose, weakly tied to the graph."""
        T = np.linalg.inv(self.graph.poses[self._ref]) @ self._pose
        self._segment += 1
        self._add_keyframe(t_ns, cur, rgb, depth, self._pose,
                           Edge(self._ref, -1, T, *_RESET_SIGMA, False, reset=True))
        self._state = Tracking.OK
        self._lost_frames = 0

    # -- relocalisation ----------------------------------------------------------------------------
    def _features(self, kf: _Keyframe) -> feat.Features:
        if kf.features is None:
            kf.features = feat.extract(self._orb, kf.rgb, kf.depth, self.camera)
        return kf.features

    def _ranked(self, query: feat.Features, allowed: list[int]) -> list[tuple[int, int]]:
        """(-matches, id) of the keyframes in ``allowed`` with at least Vis/MinInliers ORB
        matches to ``query``, most first: among the Kp/IndexShortlist keyframes the place index
        votes for (replay/slam/places.py), or among all of them when that is 0."""
        c = self.cfg
        if c.index_shortlist > 0:
            allowed = self._places.shortlist(query.descriptors, allowed, c.index_shortlist)
        ranked = []
        for kid in allowed:
            n = len(feat.match(self._matcher, query, self._features(self.keyframes[kid])))
            if n >= c.vis_min_inliers:
                ranked.append((-n, kid))
        ranked.sort()
        return ranked

    def _pnp_guess(self, query: feat.Features, kf: _Keyframe) -> tuple[np.ndarray | None, int]:
        """Planar pose of the query frame in keyframe ``kf``'s base_link by ORB + PnP."""
        pairs = feat.match(self._matcher, query, self._features(kf))
        if len(pairs) < self.cfg.vis_min_inliers:
            return None, len(pairs)
        T_opt, n = feat.solve_pnp(query, self._features(kf), pairs, self.camera, self.cfg.vis_pnp_reprojection_error)
        if T_opt is None or n < self.cfg.vis_min_inliers:
            return None, n
        T = self.odom.T_bc @ T_opt @ self.odom.T_cb
        return se2_to_matrix(*matrix_to_se2(T)), n

    def _verify(self, cur, kf: _Keyframe, guess: np.ndarray) -> Registration | None:
        c = self.cfg
        reg = self.odom.register(cur, kf.rgbd, guess, kf.method)
        if not reg.solved or reg.fitness < c.reloc_min_fitness or reg.inlier_rmse > c.odom_max_rmse \
                or reg.out_of_plane > c.odom_max_out_of_plane:
            return None
        return reg

    def _relocalise(self, cur, rgb, depth) -> Registration | None:
        """Register the lost frame against keyframes near the last good pose, then by appearance."""
        c = self.cfg
        last = self._pose
        query: list[feat.Features] = []   # this frame's ORB features, extracted once when needed

        def features() -> feat.Features:
            if not query:
                query.append(feat.extract(self._orb, rgb, depth, self.camera))
            return query[0]

        tried: set[int] = set()
        near = []
        for kf in self.keyframes:
            dt, dr = _delta_between(self.graph.poses[kf.id], last)
            if dt <= c.reloc_radius:
                d = np.linalg.inv(self.graph.poses[kf.id]) @ last
                # the robot may have turned while lost: beyond 30° hope for the keyframe's own heading
                guess = d if dr <= math.radians(30.0) else se2_to_matrix(d[0, 3], d[1, 3], 0.0)
                near.append((dt + 0.5 * dr, kf.id, guess))
        near.sort(key=lambda r: (r[0], r[1]))
        if near:
            # cycle through the near keyframes over successive lost frames, nearest first
            n = min(c.reloc_max_candidates, len(near))
            start = ((self._lost_frames - 1) * n) % len(near)
            for i in range(n):
                _, kid, guess = near[(start + i) % len(near)]
                tried.add(kid)
                reg = self._verify(cur, self.keyframes[kid], guess)
                if reg is not None and self._relocalised(kid, reg, features) is not None:
                    return reg
        if self._lost_frames % _APPEARANCE_EVERY:
            return None
        if len(features().descriptors) < c.vis_min_inliers:
            return None
        ranked = self._ranked(features(), [kf.id for kf in self.keyframes if kf.id not in tried])
        for _, kid in ranked[:c.reloc_max_candidates]:
            pnp_guess, _ = self._pnp_guess(features(), self.keyframes[kid])
            if pnp_guess is None:
                continue
            reg = self._verify(cur, self.keyframes[kid], pnp_guess)
            if reg is not None and self._relocalised(kid, reg, features, pnp_guess) is not None:
                return reg
        return None

    def _relocalised(self, kid: int, reg: Registration, features: Callable[[], feat.Features],
                     pnp: np.ndarray | None = None) -> Registration | None:
        # the robot cannot have gone far while lost: a symmetric corridor seen the other way
        # round registers well too
        pose = self.graph.poses[kid] @ reg.T
        jump, turn = _delta_between(self._pose, pose)
        lost_s = (self._t_ns - self._lost_since_ns) * 1e-9
        allowed_turn = 10.0 + self.cfg.reloc_max_turn_rate * lost_s
        if jump > 0.05 + self.cfg.reloc_max_speed * lost_s or turn > math.radians(allowed_turn):
            return None
        if self.cfg.reloc_appearance_turn < 180.0 and allowed_turn > self.cfg.reloc_appearance_turn:
            # lost long enough to have turned any way: the geometry alone cannot tell a corridor
            # from itself turned round, the images can (ORB + PnP must give the same pose)
            if pnp is None:
                pnp, _ = self._pnp_guess(features(), self.keyframes[kid])
            if pnp is None:
                return None
            dt, dr = _delta_between(pnp, reg.T)
            if dt > 0.3 or dr > math.radians(10.0):
                return None
        self._ref = kid
        self._T_ref_cur = reg.T
        self._pose = self.graph.poses[kid] @ reg.T
        self._velocity = np.eye(4)
        return reg

    # -- loop closure ------------------------------------------------------------------------------
    def _detect_loop(self) -> None:
        """Find a loop for the new keyframe: among older keyframes near it (RGBD/ProximityBySpace),
        then by appearance among all of them (RGBD/LoopByAppearance); accept a consistent one."""
        c = self.cfg
        if not c.loop_closure:
            return
        self._loop_round += 1
        new = self.keyframes[-1]
        P = self.graph.poses
        # old enough not to be the chain's own neighbours; across a restart every keyframe
        # qualifies, the latest before the loss first of all (the place the robot lost track)
        old = [kf for kf in self.keyframes[:new.id]
               if kf.id <= new.id - c.proximity_min_age or kf.segment < new.segment]
        if c.proximity_by_space:
            best = None
            for kf in old:
                dt, dr = _delta_between(P[kf.id], P[new.id])
                if dt <= c.proximity_max_distance and dr <= math.radians(c.proximity_angle):
                    score = dt + 0.5 * dr
                    if best is None or score < best[0]:
                        best = (score, kf.id)
            if best is not None:
                kid = best[1]
                guess = np.linalg.inv(P[kid]) @ P[new.id]
                reg = self._verify(new.rgbd, self.keyframes[kid], guess)
                if reg is not None:
                    # the estimate drifted this little since the candidate: a loop within that budget
                    travelled = new.path_m - self.keyframes[kid].path_m
                    ct, cr = _delta_between(guess, reg.T)
                    if ct <= 0.05 + c.loop_max_correction * travelled and \
                            cr <= math.radians(5.0) + 0.02 * travelled and self._close_loop(new, kid, reg):
                        return
        if not c.loop_by_appearance or not old:
            return
        # by appearance: wherever the estimate says the keyframes are, which is what repairs a
        # map whose heading broke (a wrong relocalisation, a reset, a turn odometry missed)
        query = self._features(new)
        if len(query.descriptors) < c.vis_min_inliers:
            return
        # the proximity candidate too: from its PnP pose, without the drift budget
        ranked = self._ranked(query, [kf.id for kf in old])
        for _, kid in ranked[:c.reloc_max_candidates]:
            pnp, _ = self._pnp_guess(query, self.keyframes[kid])
            if pnp is None:
                continue
            reg = self._verify(new.rgbd, self.keyframes[kid], pnp)
            if reg is None:
                continue
            dt, dr = _delta_between(pnp, reg.T)   # the images and the geometry must agree
            if dt <= 0.3 and dr <= math.radians(10.0) and self._confirmed(new, kid, reg) and \
                    self._consistent(new, kid, reg):
                return

    def _consistent(self, new: _Keyframe, kid: int, reg: Registration) -> bool:
        """RGBD/LoopConsistency: close the appearance loop ``kid`` → ``new`` with the recent ones
        whose map corrections agree with it, once there are enough of them; else keep it pending.
        A similar-looking place elsewhere matches one view; the place itself goes on matching,
        each view moving the map the same way.  True when closed."""
        c = self.cfg
        P = self.graph.poses
        hyp = _LoopHypothesis(self._loop_round, new.id, kid, reg,
                              P[kid] @ reg.T @ np.linalg.inv(P[new.id]))
        recent = [h for h in self._loop_hypotheses if self._loop_round - h.round <= c.loop_consistency]
        agree = []
        for h in recent:
            if h.round == hyp.round:          # another candidate for the same view confirms nothing
                continue
            dt, dr = _delta_between(h.correction @ P[new.id], hyp.correction @ P[new.id])
            if dt <= c.loop_consistency_translation and dr <= math.radians(c.loop_consistency_rotation):
                agree.append(h)
        if len({h.round for h in agree}) + 1 < c.loop_consistency:
            self._loop_hypotheses = recent + [hyp]
            return False
        if self._add_loops([(h.old, h.new, h.reg) for h in agree] + [(kid, new.id, reg)],
                           switch=c.loop_consistency >= 2):
            self._loop_hypotheses = []
            return True
        self._loop_hypotheses = [h for h in recent if h not in agree]
        return False

    def _confirmed(self, new: _Keyframe, kid: int, reg: Registration) -> bool:
        """The reverse registration (``kid``'s view against ``new``'s) gives the inverse transform."""
        back = self._verify(self.keyframes[kid].rgbd, new, np.linalg.inv(reg.T))
        if back is None:
            return False
        dt, dr = _planar_delta(reg.T @ back.T)
        return dt <= 0.02 and dr <= math.radians(0.5)

    def _close_loop(self, new: _Keyframe, kid: int, reg: Registration) -> bool:
        """Add the loop ``kid`` → ``new`` if the reverse registration confirms it and the optimised
        graph holds every measured edge within RGBD/OptimizeMaxError; True when added."""
        return self._confirmed(new, kid, reg) and self._add_loops([(kid, new.id, reg)])

    def _add_loops(self, loops: list[tuple[int, int, Registration]], switch: bool = False) -> bool:
        """Add loop edges (old, new, registration) and optimise, unless the optimised graph holds
        some measured edge beyond RGBD/OptimizeMaxError (then none is added); True when added.

        ``switch`` (loops confirmed by RGBD/LoopConsistency, with
        RGBD/LoopSwitchesRelocalisation): when the graph cannot hold them, a relocalisation
        between the loops' ends may be the wrong edge (a corridor matched the other way round
        after a long loss): the newest one whose switching off lets the graph hold every other
        measured edge is made a restart edge, which measures nothing, and the loops are added."""
        c = self.cfg
        for old, new, reg in loops:
            self.graph.add_edge(Edge(old, new, reg.T, *_LOOP_SIGMA, True))
        poses = self.graph.optimise()
        if not self._holds(poses) and switch and c.loop_switches_relocalisation:
            first, last = min(o for o, _, _ in loops), max(n for _, n, _ in loops)
            suspects = [e for e in self.graph.edges if e.relocalisation and not e.reset and first < e.j <= last]
            before = self.graph.poses
            o, n, r = loops[-1]
            for e in reversed(suspects[-3:]):
                e.reset, sigmas = True, (e.sigma_t, e.sigma_yaw)
                e.sigma_t, e.sigma_yaw = _RESET_SIGMA
                # the optimiser starts from the chain after the edge moved as the loop says: from
                # a segment turned round, Levenberg–Marquardt does not find its way back
                C = before[o] @ r.T @ np.linalg.inv(before[n])
                self.graph.poses = [p if k < e.j else se2_to_matrix(*matrix_to_se2(C @ p))
                                    for k, p in enumerate(before)]
                poses = self.graph.optimise()
                self.graph.poses = before
                if self._holds(poses):
                    self.n_switched += 1
                    break
                e.reset = False
                e.sigma_t, e.sigma_yaw = sigmas
        if not self._holds(poses):
            del self.graph.edges[-len(loops):]
            return False
        self._apply(poses)
        self.n_loop_closures += len(loops)
        return True

    def _holds(self, poses: list[np.ndarray]) -> bool:
        """RGBD/OptimizeMaxError: every measured edge within that many standard deviations."""
        c = self.cfg
        # a reset edge measures nothing (tracking restarted where it was lost): it may bend freely
        worst = max((self.graph.edge_error(e, poses) for e in self.graph.edges if not e.reset), default=0.0)
        return not (c.optimize_max_error > 0 and worst > c.optimize_max_error)

    def _apply(self, poses: list[np.ndarray]) -> None:
        """Move keyframes to optimised poses; the grid follows at the next map update."""
        self.graph.poses = [p.copy() for p in poses]
        self._pose = self.graph.poses[self._ref] @ self._T_ref_cur
