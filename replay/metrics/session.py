"""Per-session metrics from a log alone: coverage over time, finish time, losses, path length."""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from replay.grid import OccupancyGrid
from replay.log import LogReader
from replay.log.schema import ResultRecord, SessionRecord
from replay.recorded import flat_config
from replay.metrics.coverage import CHECKPOINTS_S, FINISHED_AT, coverage_abs, size_class
from replay.log.topics import (CMD_VEL_TOPIC, GT_MAP_TOPIC, GT_POSE_TOPIC, MODE_TOPIC, SLAM_MAP_TOPIC,
                               SLAM_ODOM_TOPIC, SLAM_STATUS_TOPIC, TF_STATIC_TOPIC)

REQUIRED = (SLAM_MAP_TOPIC, SLAM_STATUS_TOPIC)
# without these (an imported recording), what needs the true map is left empty: relative
# coverage, map agreement and the small/large split; the rest is reported
GROUND_TRUTH = (GT_MAP_TOPIC, TF_STATIC_TOPIC)


@dataclass
class SessionMetrics:
    """What one session achieved, computed from its log."""

    path: str
    scene: str
    variant: str
    mode: str
    seed: int
    label: str
    area_m2: float
    size: str
    duration_s: float
    gt_known_m2: float
    planned_s: float = math.nan       # the session length asked for (it may end earlier, done)
    times_s: list[float] = field(default_factory=list)
    coverage_abs_m2: list[float] = field(default_factory=list)
    coverage_rel: list[float] = field(default_factory=list)
    losses: int = 0
    path_length_m: float = 0.0
    bumps: int | None = None          # collisions; None when the log has no /cmd_vel
    localisation: str = "slam"        # "oracle": the agent ran on the true pose (an ablation)
    end_reason: str | None = None     # why the session ended (result metadata); None if not recorded
    time_shares: dict[str, float] | None = None   # share of control ticks per activity (TIME_SHARES)
    # a session that reported done: frontiers of the minimum size left in its final map that the
    # robot could reach (replay.metrics.frontiers), not blacklisted / blacklisted as walled off
    reachable_left: int | None = None
    walled_off_reachable: int | None = None
    # how the log ended: complete (it has its summary: not torn), interrupted
    # (Ctrl-C), done (exploration reported done) and the simulated time it covers
    complete: bool = True
    interrupted: bool = False
    done: bool = False
    ended_s: float = math.nan
    # the whole recorded configuration, flattened (``section.key`` → value): what makes two
    # sessions the same experiment (replay.metrics.report.name_groups)
    config: dict = field(default_factory=dict)
    # the keys set away from the variant's preset, named in the label (session.changes); None
    # where the log does not say
    changes: tuple[str, ...] | None = None
    # the code that made the log (versions' vslam-explore.revision), and for a derived log the
    # code that recorded its source; None where the log does not say
    revision: str | None = None
    source_revision: str | None = None
    final_map: OccupancyGrid | None = None
    ground_truth: OccupancyGrid | None = None
    T_world_map: np.ndarray | None = None
    trajectory: np.ndarray | None = None
    slam_trajectory: np.ndarray | None = None   # /slam/odom positions, map frame (the maps' path)

    @property
    def finish_time_s(self) -> float | None:
        """First time relative coverage reached 95 %, or None."""
        for t, c in zip(self.times_s, self.coverage_rel):
            if c >= FINISHED_AT:
                return t
        return None

    @property
    def finished(self) -> bool | None:
        """Reached 95 %; None without a true map (an imported recording): not known."""
        if self.gt_known_m2 != self.gt_known_m2:
            return None
        return self.finish_time_s is not None

    @property
    def incomplete(self) -> str | None:
        """Why this log is not a whole session (``truncated``, ``interrupted``), or None."""
        if not self.complete:
            return "truncated"
        if self.interrupted:
            return "interrupted"
        return None

    def covers(self, t_s: float) -> bool:
        """Whether the session says anything about time ``t_s``: it ran that long, or it ended
        earlier because exploration was done (then its final map stands for the rest)."""
        return self.done or not (t_s > self.ended_s + 1e-6)

    def coverage_at(self, t_s: float) -> tuple[float, float] | None:
        """(C_abs m², C_rel) of the last map published at or before ``t_s``; the final map's
        after a session that ended done; None after a session cut earlier (by its length, an
        interruption or a torn file), which says nothing about that time."""
        if not self.covers(t_s):
            return None
        a = r = 0.0
        for t, ca, cr in zip(self.times_s, self.coverage_abs_m2, self.coverage_rel):
            if t > t_s + 1e-9:
                break
            a, r = ca, cr
        return a, r

    def checkpoints(self) -> dict[int, tuple[float, float] | None]:
        return {cp: self.coverage_at(cp) for cp in CHECKPOINTS_S}


def evaluate_log(path: str | Path, *, keep_maps: bool = True) -> SessionMetrics:
    """Compute a session's metrics from its log.

    Raises:
        LogError: the log cannot be read or lacks what evaluation needs.
    """
    with LogReader(path, required_topics=REQUIRED) as log:
        meta = log.metadata()
        sess = SessionRecord.read(meta)
        # how the session ended; a derived log carries its source's (slam.replay: source_result)
        result = ResultRecord.read(meta, source=True) or ResultRecord()
        scene = json.loads(meta["scene"]["spec"]) if "scene" in meta else {}
        if "source" in meta and "id" not in scene:   # an imported recording: named after its source
            scene = {"id": meta["source"].get("name", "?")}
        area = float(scene.get("area_m2", math.nan))
        gt = log.first(GT_MAP_TOPIC) if GT_MAP_TOPIC in log.topics else None
        T = None
        for tf in (log.first(TF_STATIC_TOPIC) if TF_STATIC_TOPIC in log.topics else []):
            if tf.parent == "world" and tf.child == "map":
                T = tf.matrix
        gt_known = gt.known_area_m2() if gt is not None else math.nan
        variant = sess.variant if sess else ("imported" if "source" in meta else "?")
        loc = sess.localisation if sess else "slam"
        label = variant
        if "replay" in meta:  # a derived log: name what was changed
            changes = json.loads(meta["replay"].get("overrides", "[]"))
            if meta["replay"].get("depth", "sensor") != "sensor":
                changes.append("depth=" + meta["replay"]["depth"])
            rloc = meta["replay"].get("localisation", loc)
            if rloc != loc:
                changes.append("localisation=" + rloc)
            loc = rloc
            label = f"{variant} [replay{': ' + ', '.join(changes) if changes else ''}]"
        if loc == "oracle":
            label += " [oracle]"
        if sess and sess.changes:   # recorded with keys set away from the variant's preset: say so
            label += f" [set: {', '.join(sess.changes)}]"
        m = SessionMetrics(path=str(path), scene=sess.scene if sess else scene.get("id", "?"),
                           variant=variant, mode=sess.mode if sess else "rgbd", label=label,
                           seed=sess.seed if sess else 0, area_m2=area,
                           size=size_class(area),
                           duration_s=log.duration_s,
                           planned_s=sess.duration_s if sess else math.nan,
                           gt_known_m2=gt_known, ground_truth=gt if keep_maps else None, T_world_map=T,
                           localisation=loc, end_reason=result.end_reason,
                           changes=sess.changes if sess else None)
        m.complete = bool(log.complete)
        m.interrupted = result.interrupted
        m.done = result.done
        m.ended_s = result.duration_s if result.duration_s == result.duration_s else log.duration_s
        m.config = flat_config(meta.get("config", {}).get("toml"))
        from replay.log.metadata import REVISION
        m.revision = meta.get("versions", {}).get(REVISION)
        m.source_revision = meta.get("source_versions", {}).get(REVISION)
        if "replay" in meta:  # the depth a replay consumed is part of what ran
            m.config["replay.depth"] = meta["replay"].get("depth", "sensor")
        last_map = None
        traj = []
        slam_traj = []
        times, cmds = [], {}
        has_cmd = CMD_VEL_TOPIC in log.topics
        modes: list[tuple[int, str]] = []
        turning: dict[int, bool] = {}
        last_pose = None
        for msg in log.messages([SLAM_MAP_TOPIC, SLAM_STATUS_TOPIC, GT_POSE_TOPIC, CMD_VEL_TOPIC, MODE_TOPIC,
                                 SLAM_ODOM_TOPIC]):
            t = msg.log_time_ns / 1e9
            if msg.topic == SLAM_MAP_TOPIC:
                ca = coverage_abs(msg.value)
                m.times_s.append(t)
                m.coverage_abs_m2.append(ca)
                m.coverage_rel.append(ca / gt_known if gt_known > 0 else 0.0 if gt is not None else math.nan)
                last_map = msg.value
            elif msg.topic == SLAM_STATUS_TOPIC:
                m.losses = int(msg.value.n_losses)
            elif msg.topic == CMD_VEL_TOPIC:
                cmds[msg.log_time_ns] = msg.value.linear_x
                turning[msg.log_time_ns] = msg.value.angular_z != 0.0
            elif msg.topic == MODE_TOPIC:
                modes.append((msg.log_time_ns, str(msg.value.data)))
            elif msg.topic == SLAM_ODOM_TOPIC:
                last_pose = msg.value.matrix
                slam_traj.append(last_pose[:2, 3])
            else:
                traj.append(msg.value.matrix[:2, 3])
                times.append(msg.log_time_ns)
        if slam_traj and keep_maps:
            m.slam_trajectory = np.asarray(slam_traj)
        if traj:
            arr = np.asarray(traj)
            m.path_length_m = float(np.sum(np.linalg.norm(np.diff(arr, axis=0), axis=1)))
            m.trajectory = arr
            if has_cmd:
                t_arr = np.asarray(times, dtype=np.int64)
                fwd = np.array([cmds.get(t, 0.0) for t in times])
                m.bumps = count_bumps(t_arr, arr, fwd)
                if modes:
                    m.time_shares = time_shares(t_arr, arr, fwd, np.array([turning.get(t, False) for t in times]),
                                                modes)
        if m.done and last_map is not None and last_pose is not None:
            _check_done(m, meta, last_map, (float(last_pose[0, 3]), float(last_pose[1, 3])))
        if keep_maps:
            m.final_map = last_map
        return m




def _check_done(m: SessionMetrics, meta: dict, grid: OccupancyGrid, robot: tuple[float, float]) -> None:
    """Fill ``reachable_left`` / ``walled_off_reachable`` of a session that reported done."""
    from replay.metrics.frontiers import reachable_frontiers
    try:
        radius = float(m.config["planner.robot_radius"])
        min_size = float(m.config["explore.min_frontier_size"])
        excl_r = float(m.config.get("explore.blacklist_radius", 0.25))
    except (KeyError, ValueError, TypeError):
        return
    result = ResultRecord.read(meta)
    if result is None:
        return
    black = result.blacklist
    # one flood fill: leave out what was blacklisted for another reason, then tell the walled-off
    # entries (reachable anyway: a planner or centroid fault) from the rest (left reachable)
    others = [(b[0], b[1]) for b in black if b[2] != "walled_off"]
    walled = [(b[0], b[1]) for b in black if b[2] == "walled_off"]
    found = reachable_frontiers(grid, robot, radius, min_size, others, excl_r)
    hit = [any(abs(x - w[0]) < excl_r and abs(y - w[1]) < excl_r for w in walled) for x, y, _ in found]
    m.walled_off_reachable = sum(hit)
    m.reachable_left = len(found) - m.walled_off_reachable


TIME_SHARES = ("drive", "turn", "look_around", "recovery", "refresh", "push", "stay")


def time_shares(t_ns: np.ndarray, xy: np.ndarray, forward: np.ndarray, turning: np.ndarray,
                modes: list[tuple[int, str]]) -> dict[str, float]:
    """Share of the control ticks spent on each activity (they sum to 1):

    ``look_around`` (the start's 360°), ``recovery`` (the tracking-loss manoeuvre),
    ``refresh`` (the explorer's 360° when no frontier was reachable) by the follower's mode on
    ``/explore/mode``; otherwise ``push`` (forward commanded, the true position blocked:
    :func:`blocked_ticks`), ``drive`` (forward, moving), ``turn`` (turning in place toward
    the path) and ``stay``.
    """
    n = len(t_ns)
    counts = dict.fromkeys(TIME_SHARES, 0)
    if n == 0:
        return {k: 0.0 for k in TIME_SHARES}
    blocked = np.r_[blocked_ticks(t_ns, xy, forward), False] if n > 1 else np.zeros(1, bool)
    mode_t = np.array([t for t, _ in modes], dtype=np.int64)
    idx = np.searchsorted(mode_t, t_ns, side="right") - 1
    for k in range(n):
        mode = modes[idx[k]][1] if idx[k] >= 0 else "follow"
        if mode in ("look_around", "recovery", "refresh"):
            counts[mode] += 1
        elif forward[k] > 0:
            counts["push" if blocked[k] else "drive"] += 1
        elif turning[k]:
            counts["turn"] += 1
        else:
            counts["stay"] += 1
    return {k: round(v / n, 6) for k, v in counts.items()}


def blocked_ticks(t_ns: np.ndarray, xy: np.ndarray, forward: np.ndarray, blocked_below: float = 0.9) -> np.ndarray:
    """Which control ticks had their forward motion blocked (one flag per interval).

    Tick ``k`` commands ``forward[k]`` m/s for the interval up to tick ``k + 1``; it was
    blocked when the true position then advanced less than ``blocked_below`` of the
    commanded distance (the simulator stops a forward step at the first contact).

    Args:
        t_ns: tick times (ns), increasing. xy: true positions (m) at those times, (N, 2).
        forward: commanded forward speed at each tick (m/s).
    """
    if len(t_ns) < 2:
        return np.zeros(0, bool)
    step = forward[:-1] * np.diff(t_ns) * 1e-9
    moved = np.linalg.norm(np.diff(xy, axis=0), axis=1)
    return (step > 0) & (moved < blocked_below * step)


def count_bumps(t_ns: np.ndarray, xy: np.ndarray, forward: np.ndarray) -> int:
    """Collisions in a session: runs of blocked ticks (:func:`blocked_ticks`); pushing
    against a wall for a minute is one bump."""
    b = blocked_ticks(t_ns, xy, forward)
    if b.size == 0:
        return 0
    return int(np.count_nonzero(b[1:] & ~b[:-1]) + int(b[0]))
