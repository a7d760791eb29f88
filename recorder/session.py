"""One closed-loop session: sim → SLAM → explore → plan → follow, recorded into one MCAP log.

The loop runs on simulated time only (tick k is at k / control_rate seconds).  Each
tick the simulator renders, SLAM steps on exactly the bits that are then written to
the log, the agent decides from the SLAM map, pose and status alone, and the
simulator executes the action.  The simulator's truth goes to ``/ground_truth/*``
and is never an input to SLAM or the agent.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

import numpy as np

from recorder.agent.actions import Action
from recorder.config import Config, config_to_toml, preset_changes
from recorder.sim.gtmap import ground_truth_map
from recorder.sim.scene import SceneSpec
from recorder.sim.suites import load_scene
from recorder.sim.world import World, world_from_config
from replay.errors import VslamError
from replay.geometry import base_to_camera_optical, se2_to_matrix
from replay.log.schema import GroundTruthRecord, ResultRecord, SessionRecord
from replay.metrics.coverage import coverage_rel
from replay.log.topics import (CAMERA_INFO_TOPIC, CMD_VEL_TOPIC, DEPTH_TOPIC, FRONTIERS_TOPIC, GOAL_TOPIC,
                               GT_MAP_TOPIC, GT_POSE_TOPIC, MODE_TOPIC, PLAN_TOPIC, PREDICTED_DEPTH_TOPIC, RGB_TOPIC,
                               TF_STATIC_TOPIC)

NS = 1_000_000_000


def partial_path(out: str | Path) -> Path:
    """Where ``vslam-record session`` records before the log is complete: a hidden
    ``.NAME.partial`` beside the output (folder searches skip it; ``recover`` reads it)."""
    out = Path(out)
    return out.parent / f".{out.name}.partial"


class SessionError(VslamError):
    """A session cannot start or cannot go on (bad scene, unwritable output, full disk)."""


@dataclass
class SessionResult:
    """What a session did; ``timings`` are wall-clock seconds per stage (never logged)."""

    path: Path | None
    scene: str
    variant: str
    seed: int
    duration_s: float
    coverage_rel: float
    losses: int
    done: bool
    interrupted: bool
    ticks: int
    bumps: int
    end_reason: str = "duration"
    timings: dict[str, float] = field(default_factory=dict)

    def summary(self) -> str:
        """The one-line summary ``vslam-record session`` prints."""
        state = f"done ({self.end_reason})" if self.done else ("interrupted" if self.interrupted else "not done")
        return (f"{self.scene} {self.variant} seed {self.seed}: {self.duration_s:.1f} s, "
                f"relative coverage {100 * self.coverage_rel:.1f} %, tracking losses {self.losses}, "
                f"exploration {state}")


def jittered_start(world: World, spec: SceneSpec, cfg: Config, seed: int) -> tuple[float, float, float]:
    """The start pose for a repeat: the scene's start moved by a seeded jitter.

    Seed 0 is the scene's own start pose; other seeds move it by up to
    ``sim.start_jitter`` metres and ``sim.start_yaw_jitter_deg`` degrees.
    """
    x, y, yaw = spec.start
    if seed == 0:
        return x, y, yaw
    rng = np.random.default_rng([seed, 0x5EED])
    for _ in range(50):
        dx, dy = rng.uniform(-1, 1, size=2) * cfg.sim.start_jitter
        dyaw = math.radians(float(rng.uniform(-1, 1)) * cfg.sim.start_yaw_jitter_deg)
        if not world.collides(x + dx, y + dy):
            return x + float(dx), y + float(dy), math.atan2(math.sin(yaw + dyaw), math.cos(yaw + dyaw))
    return x, y, yaw


def _twist_of(action: Action, cfg: Config):
    from replay.log.messages import Twist
    if action == Action.FORWARD:
        return Twist(linear_x=cfg.robot.forward_speed, angular_z=0.0)
    if action in (Action.LEFT, Action.RIGHT):
        w = math.radians(cfg.robot.turn_speed_deg)
        return Twist(linear_x=0.0, angular_z=w if action == Action.LEFT else -w)
    return Twist()


def _string(text: str):
    from replay.log import types as T
    return T.typestore().types[T.STRING](data=text)


class Session:
    """One closed-loop session.

    Args:
        scene: a scene id (``bench31/03``, ``apartment:7:80``) or a spec.
        cfg: the resolved configuration (variant, mode and duration in ``cfg.recorder``).
        seed: drives what varies between repeats (start jitter, depth noise).
        depth_source: for ``mono`` mode, a callable RGB → depth (the depth network).
    """

    def __init__(self, scene: str | SceneSpec, cfg: Config, seed: int = 0,
                 depth_source: Callable[[np.ndarray], np.ndarray] | None = None):
        if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
            raise SessionError(f"seed must be a non-negative integer, got {seed!r}")
        self.spec = load_scene(scene) if isinstance(scene, str) else scene
        self.cfg = cfg
        self.seed = seed
        if cfg.recorder.mode == "mono" and depth_source is None:
            raise SessionError("mono mode needs a depth network: pass --depth-model CKPT")
        self.depth_source = depth_source
        self.gt = ground_truth_map(self.spec, robot_radius=cfg.robot.radius, max_height=cfg.robot.body_height,
                                   camera_height=cfg.camera.mount_height)

    def run(self, out_path: str | Path | None, *, progress: bool = False,
            stop: Callable[[], bool] = lambda: False, write_log: bool = True) -> SessionResult:
        """Run the loop until the duration, exploration done, or ``stop()``.

        Args:
            out_path: the log to write (``None`` with ``write_log=False`` to record nothing).
            progress: show a tqdm bar in simulated seconds.
            stop: polled every tick; True ends the session cleanly (SIGINT).
            write_log: False runs the same loop without logging (the overhead benchmark).

        Raises:
            SessionError: the log cannot be written (e.g. a full disk); what was
                written before stays readable.
        """
        from recorder.agent.explorer import Explorer
        from replay.slam import Slam
        from replay.slam.oracle import OracleSlam, logged_pose_matrix, logged_transform_matrix

        cfg = self.cfg
        rec = cfg.recorder
        world = world_from_config(self.spec, cfg, seed=self.seed)
        timings = {"render": 0.0, "slam": 0.0, "agent": 0.0, "log": 0.0, "sim": 0.0}
        writer = None
        log_path: Path | None = None
        try:
            start = jittered_start(world, self.spec, cfg, self.seed)
            world.set_pose(*start)
            # in mono mode the session runs the network itself, so that the predicted depth
            # SLAM consumes is the depth that is logged (and replays bit for bit)
            slam: Slam | OracleSlam
            if rec.localisation == "oracle":
                # the ablation: the true pose as the log holds it (so a replay feeds the same
                # bits), the grid built by SLAM's mapping from depth
                T_world_map = logged_transform_matrix("world", "map", se2_to_matrix(*start))
                slam = OracleSlam(cfg.slam, world.camera, cfg.camera.mount_height, T_world_map)
            else:
                slam = Slam(cfg.slam, world.camera, mount_height=cfg.camera.mount_height)
            agent = Explorer(cfg.explore, cfg.planner, cfg.follower,
                             turn_rate=math.radians(cfg.robot.turn_speed_deg))
            logged = {"frontiers": None, "plan": None, "mode": None}
            if write_log:
                assert out_path is not None, "a log needs its path (out_path=None is for write_log=False)"
                log_path = Path(out_path)
                writer = self._open_log(log_path, world, start)
            dt_ns = int(round(NS / cfg.sim.control_rate))
            n_ticks = int(math.floor(rec.duration * cfg.sim.control_rate + 1e-9))
            bar = None
            if progress:
                from tqdm import tqdm
                bar = tqdm(total=rec.duration, unit="s", desc=self.spec.id, leave=False, disable=None,
                           bar_format="{desc}: {percentage:3.0f}%|{bar}| {n:.0f}/{total:.0f} sim s "
                                      "[{elapsed}<{remaining}]")
            grid = None
            done = interrupted = False
            losses = 0
            tick = 0
            for tick in range(n_ticks):
                if stop():
                    interrupted = True
                    break
                t_ns = tick * dt_ns
                # wall-clock stage timings go to SessionResult.timings for benchmarks only,
                # never into the log
                t0 = time.perf_counter()
                rgb, depth = world.render()
                depth = self._as_logged_depth(depth)
                predicted = None
                if self.depth_source is not None:
                    predicted = np.ascontiguousarray(self.depth_source(rgb), dtype=np.float32)
                t1 = time.perf_counter()
                if isinstance(slam, OracleSlam):
                    out = slam.step(rgb, depth if predicted is None else predicted, t_ns,
                                    logged_pose_matrix(*world.pose))
                else:
                    out = slam.step(rgb, depth if predicted is None else predicted, t_ns)
                t2 = time.perf_counter()
                if out.grid is not None:
                    grid = out.grid
                action = agent.step(grid, out.pose2d, not out.lost, t_ns / NS)
                t3 = time.perf_counter()
                if writer is not None:
                    self._log_tick(writer, t_ns, rgb, depth, predicted, out, action, agent, logged, world)
                t4 = time.perf_counter()
                world.step(action)
                t5 = time.perf_counter()
                timings["render"] += t1 - t0
                timings["slam"] += t2 - t1
                timings["agent"] += t3 - t2
                timings["log"] += t4 - t3
                timings["sim"] += t5 - t4
                losses = out.n_losses
                if bar is not None and tick % 10 == 9:
                    bar.update(1.0)
                # done: once the look-around is over, no frontier is left (explore_lite), or
                # every one left was blacklisted after a recovery
                if grid is not None and agent.mode == "follow" and not out.lost and agent.finished:
                    done = True
                    break
            ticks = tick + 1 if n_ticks and not interrupted else tick
            if done:
                assert agent.end_reason is not None, "the agent finished without a reason"
                end_reason = agent.end_reason
            else:
                end_reason = "interrupted" if interrupted else "duration"
            if bar is not None:
                bar.close()
            cov = coverage_rel(grid, self.gt) if grid is not None else 0.0
            result = SessionResult(path=log_path, scene=self.spec.id,
                                   variant=rec.variant, seed=self.seed, duration_s=ticks * dt_ns / NS,
                                   coverage_rel=cov, losses=losses, done=done, interrupted=interrupted,
                                   ticks=ticks, bumps=world.bumps, end_reason=end_reason, timings=timings)
            if writer is not None:
                record = ResultRecord(
                    duration_s=result.duration_s, coverage_rel=round(cov, 6), losses=losses, done=done,
                    interrupted=interrupted, ticks=ticks, end_reason=end_reason, recoveries=agent.recoveries,
                    blacklist=[[round(x, 6), round(y, 6), why] for (x, y), why
                               in zip(agent.blacklist, agent.blacklist_why)])
                self._guard(writer.add_metadata, ResultRecord.NAME, record.to_record())
                self._guard(writer.close)
            return result
        except BaseException:
            if writer is not None:
                try:  # keep what was recorded as a complete file where the disk allows
                    writer.close()
                except Exception:  # noqa: BLE001  (any failure: the file is closed torn, not lost)
                    writer.abort()
            raise
        finally:
            world.close()

    # -- logging --------------------------------------------------------------------------------
    def _as_logged_depth(self, depth: np.ndarray) -> np.ndarray:
        """Depth exactly as it will be stored: SLAM must consume the logged bits."""
        if self.cfg.recorder.depth_encoding == "16UC1":
            return np.round(np.clip(depth, 0, 65.535) * 1000.0).astype(np.uint16)
        return depth

    def _guard(self, fn, *args, **kwargs):
        try:
            return fn(*args, **kwargs)
        except OSError as err:
            raise SessionError(f"cannot write the log: {err.strerror or err}") from err

    def _open_log(self, out_path: Path, world: World, start):
        from replay.log import LogWriter
        from replay.log.messages import Transform
        from replay.log.metadata import grid_png, package_versions

        cfg = self.cfg
        path = Path(out_path)
        try:
            writer = LogWriter(path, chunk_seconds=cfg.recorder.chunk_seconds, compression=cfg.recorder.compression)
        except VslamError as err:
            raise SessionError(str(err)) from err
        self._guard(writer.add_metadata, SessionRecord.NAME, SessionRecord(
            scene=self.spec.id, variant=cfg.recorder.variant, mode=cfg.recorder.mode,
            localisation=cfg.recorder.localisation, seed=self.seed, duration_s=cfg.recorder.duration,
            control_rate_hz=cfg.sim.control_rate, changes=tuple(preset_changes(cfg))).to_record())
        self._guard(writer.add_metadata, "scene", {"spec": self.spec.to_json()})
        self._guard(writer.add_metadata, "seeds", {"session": str(self.seed), "scene": str(self.spec.seed)})
        self._guard(writer.add_metadata, "config", {"toml": config_to_toml(cfg)})
        self._guard(writer.add_metadata, "versions", package_versions())
        self._guard(writer.add_metadata, GroundTruthRecord.NAME, GroundTruthRecord(
            frame="world", start_pose=list(start), known_area_m2=round(self.gt.known_area_m2(), 6),
            resolution=self.gt.resolution).to_record())
        self._guard(writer.add_attachment, "scene.json", "application/json", self.spec.to_json().encode(), 0)
        self._guard(writer.add_attachment, "config.toml", "application/toml", config_to_toml(cfg).encode(), 0)
        self._guard(writer.add_attachment, "ground_truth_map.png", "image/png", grid_png(self.gt), 0)
        static = [Transform("base_link", "camera_color_optical_frame",
                            base_to_camera_optical(cfg.camera.mount_height)),
                  # the known start pose: how evaluation aligns the SLAM map to the ground truth
                  Transform("world", "map", se2_to_matrix(*start))]
        self._guard(writer.write, TF_STATIC_TOPIC, static, 0)
        self._guard(writer.write, GT_MAP_TOPIC, self.gt, 0, frame_id="world")
        return writer

    def _log_tick(self, writer, t_ns, rgb, depth, predicted, out, action, agent, logged: dict,
                  world: World) -> None:
        from replay.log.messages import Marker, Path as PathMsg, Pose
        from replay.slam.messages import slam_messages
        cfg = self.cfg
        w = writer.write
        try:
            w(RGB_TOPIC, rgb, t_ns)
            w(DEPTH_TOPIC, depth, t_ns)
            if predicted is not None:
                w(PREDICTED_DEPTH_TOPIC, predicted, t_ns)
            w(CAMERA_INFO_TOPIC, world.camera, t_ns)
            w(CMD_VEL_TOPIC, _twist_of(action, cfg), t_ns)
            for topic, value in slam_messages(out):
                w(topic, value, t_ns)
            # frontiers and goal at the re-evaluation rate (1 Hz), the plan at the replanning rate (5 Hz)
            if agent.frontiers is not logged["frontiers"] and agent.frontier_map is not None:
                logged["frontiers"] = agent.frontiers
                res, org = agent.frontier_map.resolution, agent.frontier_map.origin
                markers = []
                for i, sf in enumerate(agent.frontiers):
                    cells = np.asarray(sf.frontier.cells, dtype=float).reshape(-1, 2)
                    pts = np.stack([org[0] + (cells[:, 1] + 0.5) * res, org[1] + (cells[:, 0] + 0.5) * res,
                                    np.zeros(len(cells))], axis=1)
                    markers.append(Marker(ns="frontiers", id=i, points=pts, scale=res, color=(0.0, 0.4, 1.0, 1.0),
                                          text="" if sf.cost is None else f"{sf.cost:.2f}"))
                w(FRONTIERS_TOPIC, markers, t_ns)
                if agent.goal is not None:
                    w(GOAL_TOPIC, Pose(matrix=se2_to_matrix(agent.goal[0], agent.goal[1], 0.0)), t_ns)
            if agent.mode != logged["mode"]:
                logged["mode"] = agent.mode
                w(MODE_TOPIC, _string(agent.mode), t_ns)
            if agent.plan is not logged["plan"]:
                logged["plan"] = agent.plan
                pts = np.asarray(agent.path if agent.path else [], dtype=float).reshape(-1, 2)
                w(PLAN_TOPIC, PathMsg(points=pts), t_ns)
            w(GT_POSE_TOPIC, Pose(matrix=se2_to_matrix(*world.pose), frame_id="world"), t_ns,
              frame_id="world")
        except OSError as err:
            raise SessionError(f"cannot write the log: {err.strerror or err}") from err
