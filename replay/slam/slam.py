"""The SLAM system: one ``Slam.step`` per RGB-D frame.

Map frame: the robot's base_link at the first frame (on the floor), so the first
pose is the identity.  Estimates are constrained to SE(2): odometry's 6-DoF result
is projected to (x, y, yaw) because the robot drives on a floor and the camera
height is known; the out-of-plane remainder serves as a failure signal.

The parts, each in its own module and reading its own group of parameters:

- tracking (replay/slam/tracking.py, ``Odom/*``): the frame's pose from the reference
  keyframe, with the fallbacks before a loss;
- relocalisation (replay/slam/relocalisation.py, ``RGBD/LocalRadius``, ``RGBD/Reloc*``):
  a lost frame found again;
- loop closure (replay/slam/loops.py, ``RGBD/Proximity*``, ``RGBD/Loop*``,
  ``RGBD/OptimizeMaxError``) on the pose graph (replay/slam/graph.py);
- memory (replay/slam/memory.py, ``Vis/*``, ``Kp/*``): the keyframes, the graph over
  them and their appearance;
- mapping (replay/slam/mapping.py, ``Grid/*``): the occupancy grid at the keyframes' poses.

This module is the state machine between them: tracking, lost, relocalised, and the
map update at ``Rtabmap/DetectionRate``, whose loop detection runs beside the next frame's
tracking (``Rtabmap/DetectionThread``, replay/slam/threads.py).
"""

from __future__ import annotations

import math
from concurrent.futures import Future
from dataclasses import dataclass
from enum import Enum
from typing import Callable

import cv2
import numpy as np

from replay.camera import PinholeCamera
from replay.geometry import matrix_to_se2, planar_delta
from replay.grid import OccupancyGrid
from replay.slam.config import SlamConfig
from replay.slam.errors import SlamError
from replay.slam.frames import validate_frame
from replay.slam.graph import LOOP_SIGMA, ODOM_SIGMA, RESET_SIGMA, Edge, PoseGraph
from replay.slam.loops import LoopCloser
from replay.slam.mapping import KeyframeMap, ScanBuilder
from replay.slam.memory import Keyframe, Memory
from replay.slam.odometry import Odometry, Registration, make_rgbd, pin_threads
from replay.slam.relocalisation import Relocaliser
from replay.slam.threads import Worker
from replay.slam.tracking import Tracker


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
                             c.odom_depth_huber, c.odom_planar_fallback)
        self.scans = ScanBuilder.from_config(c, camera, mount_height)
        self.memory = Memory(c, camera, self.odom)
        self.tracker = Tracker(c, camera, self.memory)
        self.relocaliser = Relocaliser(c, self.memory, self.tracker)
        self.loops = LoopCloser(c, self.memory)
        self.grid = KeyframeMap(c.grid_cell_size, c.grid_occupied_ratio)
        self._lost_frames = 0
        self._state = Tracking.OK
        self._t_ns = 0
        self._lost_since_ns = 0
        self.n_losses = 0
        self._relocalised_ns: int | None = None
        self._segment = 0                    # tracking restarts so far
        self._next_grid_ns: int | None = None
        self._loop_checked = 0
        self._period_ns = int(round(1e9 / c.detection_rate))
        # Rtabmap/DetectionThread: the loop detection under way, joined by _join_detection
        self._detection: Future[bool] | None = None
        self._detector = Worker("vslam-loops")

    # -- public --------------------------------------------------------------------------------
    @property
    def pose(self) -> np.ndarray:
        """The current estimate of base_link in the map frame (4×4; after the loop detection under
        way, Rtabmap/DetectionThread)."""
        self._join_detection()
        return self.tracker.pose.copy()

    @property
    def keyframes(self) -> list[Keyframe]:
        self._join_detection()
        return self.memory.keyframes

    @property
    def graph(self) -> PoseGraph:
        self._join_detection()
        return self.memory.graph

    @property
    def n_loop_closures(self) -> int:
        self._join_detection()
        return self.loops.n_loop_closures

    def keyframe_poses(self) -> list[np.ndarray]:
        """Every keyframe's pose in the map (4×4 base_link), as the pose graph has it now (after
        the loop detection under way, Rtabmap/DetectionThread)."""
        self._join_detection()
        return [p.copy() for p in self.memory.graph.poses]

    def map(self) -> OccupancyGrid | None:
        """The occupancy grid of all keyframes at their optimised poses (after the loop detection
        under way, Rtabmap/DetectionThread; :attr:`SlamOutput.grid` is the map before it)."""
        self._join_detection()
        return self._map()

    def _map(self) -> OccupancyGrid | None:
        self.grid.update([kf.scan for kf in self.memory.keyframes], self.memory.graph.poses)
        return self.grid.to_grid()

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
        prev_t_ns, self._t_ns = self._t_ns, int(t_ns)
        tracker = self.tracker
        tracker.begin(self._t_ns - prev_t_ns)
        cur = make_rgbd(rgb, depth)
        c = self.cfg
        gray = cv2.cvtColor(rgb, cv2.COLOR_RGB2GRAY) \
            if c.odom_feature_fallback or c.odom_feature_check or c.odom_guess_corners else None
        depth_ok = bool(np.count_nonzero(depth) >= self.cfg.odom_min_depth_ratio * depth.size)
        fitness, rmse, is_kf = 0.0, 0.0, False
        if not self.memory.keyframes:
            if depth_ok:
                self._add_keyframe(t_ns, cur, rgb, depth, np.eye(4), None)
                fitness, is_kf = 1.0, True
                self._state = Tracking.OK
            else:
                self._enter_lost()
        elif self._state != Tracking.LOST:
            # the tracking registrations read the reference keyframe's images alone, none of the
            # graph a loop detection under way may move
            reg = tracker.track(cur, depth, depth_ok, gray)
            fitness, rmse = reg.fitness, reg.inlier_rmse
            if tracker.plausible(reg, tracker.guess()):
                reg = tracker.check_features(cur, gray, reg, rgb, depth)
                fitness, rmse = reg.fitness, reg.inlier_rmse
                self._join_detection()
                tracker.accept(reg)
                is_kf = self._maybe_keyframe(t_ns, cur, rgb, depth, reg)
                self._state = Tracking.OK
            else:
                self._join_detection()
                local = tracker.track_local(cur) if depth_ok else None
                if local is None and depth_ok:   # the new keyframe needs this frame's depth
                    local = tracker.track_features(gray)
                planar = None
                if local is None and depth_ok and self.cfg.odom_planar_fallback > 0.0:
                    planar = tracker.track_planar(cur)
                if planar is not None:
                    fitness, rmse = planar.fitness, planar.inlier_rmse
                    tracker.accept(planar)
                    is_kf = self._maybe_keyframe(t_ns, cur, rgb, depth, planar)
                    self._state = Tracking.OK
                elif local is None:
                    self._enter_lost()
                else:
                    kid, reg = local
                    fitness, rmse = reg.fitness, reg.inlier_rmse
                    tracker.ref = kid        # track on against it: the frame's pose in it is reg.T
                    tracker.accept(reg)
                    # track on from this very view, tied to the keyframe it registered against
                    self._add_keyframe(t_ns, cur, rgb, depth, tracker.pose.copy(),
                                       Edge(kid, -1, reg.T, *ODOM_SIGMA, False))
                    is_kf = True
                    self._state = Tracking.OK
        else:
            self._join_detection()
            self._lost_frames += 1
            lost_s = (self._t_ns - self._lost_since_ns) * 1e-9
            reloc = self.relocaliser.relocalise(cur, rgb, depth, self._lost_frames, lost_s) if depth_ok else None
            if reloc is not None:
                fitness, rmse = reloc.fitness, reloc.inlier_rmse
                self._state = Tracking.RELOCALISED
                self._lost_frames = 0
                self._relocalised_ns = self._t_ns
                # track on from this very view: the keyframe it matched may be far off, and
                # tracking against it again would flap between lost and relocalised
                self._add_keyframe(t_ns, cur, rgb, depth, tracker.pose.copy(),
                                   Edge(tracker.ref, -1, reloc.T, *LOOP_SIGMA, False, relocalisation=True))
                is_kf = True
            elif depth_ok and 0 < self.cfg.odom_reset_countdown <= self._lost_frames:
                self._reset(t_ns, cur, rgb, depth)
                fitness, is_kf = 1.0, True
        tracker.end(gray, depth, cur, self._state != Tracking.LOST)
        # every branch above joined the loop detection under way before it used the graph
        grid, detect = None, False
        if self._next_grid_ns is None:
            self._next_grid_ns = int(t_ns)
        if t_ns >= self._next_grid_ns:
            # Rtabmap/DetectionRate: loop detection on the newest keyframe, and the map update
            detect = len(self.memory) > self._loop_checked
            self._loop_checked = len(self.memory)
            if detect and not c.detection_thread:
                if self.loops.detect():
                    tracker.follow_graph()
            grid = self._map()
            while self._next_grid_ns <= t_ns:
                self._next_grid_ns += self._period_ns
        n_loops = self.loops.n_loop_closures   # before a detection on the thread may add to it
        if detect and c.detection_thread:
            self._detection = self._detector.submit(self.loops.detect)
        pose = tracker.pose
        return SlamOutput(
            t_ns=int(t_ns), pose=pose.copy(), pose2d=matrix_to_se2(pose), tracking=self._state,
            fitness=float(fitness), inlier_rmse=float(rmse), n_keyframes=len(self.memory),
            n_loop_closures=n_loops, n_losses=self.n_losses, is_keyframe=is_kf, grid=grid)

    # -- Rtabmap/DetectionThread -----------------------------------------------------------------
    def _join_detection(self) -> None:
        """Wait for the loop detection under way, if any; where it closed a loop, the pose follows
        its reference keyframe in the optimised graph.  Called at a fixed point of a frame's
        work, whatever the threads' timing, so that the estimates are those of one thread."""
        if self._detection is None:
            return
        detection, self._detection = self._detection, None
        if detection.result():
            self.tracker.follow_graph()

    def __del__(self) -> None:
        detector = getattr(self, "_detector", None)
        if detector is not None:
            detector.close()

    # -- the tracking state --------------------------------------------------------------------------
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
        self.tracker.stop()

    def _maybe_keyframe(self, t_ns: int, cur, rgb, depth, reg: Registration) -> bool:
        c = self.cfg
        dt, dr = planar_delta(reg.T)
        if not (reg.fitness < c.odom_keyframe_thr or dt > c.odom_keyframe_translation
                or dr > math.radians(c.odom_keyframe_rotation)):
            return False
        self._add_keyframe(t_ns, cur, rgb, depth, self.tracker.pose,
                           Edge(self.tracker.ref, -1, reg.T, *ODOM_SIGMA, False))
        return True

    def _add_keyframe(self, t_ns: int, cur, rgb, depth, pose: np.ndarray, edge: Edge | None) -> None:
        c = self.cfg
        method, fallback, lam, u = self.tracker.methods(depth, 2)
        free_dir = None
        if c.odom_degenerate_motion_prior and lam < c.odom_min_planar_constraint and u != (0.0, 0.0):
            free_dir = u
        kf = Keyframe(len(self.memory), int(t_ns), cur, rgb, depth, self.scans.build(depth),
                      self.tracker.path_m, method, fallback, free_dir, segment=self._segment)
        self.memory.add(kf, pose, edge)
        self.tracker.anchor(kf.id, pose)

    def _reset(self, t_ns: int, cur, rgb, depth) -> None:
        """Odom/ResetCountdown: restart tracking at the last good pose, weakly tied to the graph."""
        tracker = self.tracker
        T = np.linalg.inv(self.memory.pose(tracker.ref)) @ tracker.pose
        self._segment += 1
        self._add_keyframe(t_ns, cur, rgb, depth, tracker.pose,
                           Edge(tracker.ref, -1, T, *RESET_SIGMA, False, reset=True))
        self._state = Tracking.OK
        self._lost_frames = 0
