"""Per-session metrics from a log alone: coverage over time, finish time, losses, path length."""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from replay.grid import OccupancyGrid
from replay.log import LogReader
from replay.metrics.coverage import CHECKPOINTS_S, FINISHED_AT, coverage_abs

REQUIRED = ("/slam/map", "/slam/status", "/ground_truth/map", "/tf_static")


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
    final_map: OccupancyGrid | None = None
    ground_truth: OccupancyGrid | None = None
    T_world_map: np.ndarray | None = None
    trajectory: np.ndarray | None = None

    @property
    def finish_time_s(self) -> float | None:
        """First time relative coverage reached 95 %, or None."""
        for t, c in zip(self.times_s, self.coverage_rel):
            if c >= FINISHED_AT:
                return t
        return None

    @property
    def finished(self) -> bool:
        return self.finish_time_s is not None

    def coverage_at(self, t_s: float) -> tuple[float, float]:
        """(C_abs m², C_rel) of the last map published at or before ``t_s``; the final map's
        after the session ended."""
        a = r = 0.0
        for t, ca, cr in zip(self.times_s, self.coverage_abs_m2, self.coverage_rel):
            if t > t_s + 1e-9:
                break
            a, r = ca, cr
        return a, r

    def checkpoints(self) -> dict[int, tuple[float, float]]:
        return {cp: self.coverage_at(cp) for cp in CHECKPOINTS_S}


def evaluate_log(path: str | Path, *, keep_maps: bool = True) -> SessionMetrics:
    """Compute a session's metrics from its log.

    Raises:
        LogError: the log cannot be read or lacks what evaluation needs.
    """
    with LogReader(path, required_topics=REQUIRED) as log:
        meta = log.metadata()
        sess = meta.get("session", {})
        scene = json.loads(meta["scene"]["spec"]) if "scene" in meta else {}
        area = float(scene.get("area_m2", math.nan))
        gt = log.first("/ground_truth/map")
        T = None
        for tf in log.first("/tf_static"):
            if tf.parent == "world" and tf.child == "map":
                T = tf.matrix
        gt_known = gt.known_area_m2()
        variant = sess.get("variant", "?")
        label = variant
        if "replay" in meta:  # a derived log: name what was changed
            changes = json.loads(meta["replay"].get("overrides", "[]"))
            if meta["replay"].get("depth", "sensor") != "sensor":
                changes.append("depth=" + meta["replay"]["depth"])
            label = f"{variant} [replay{': ' + ', '.join(changes) if changes else ''}]"
        m = SessionMetrics(path=str(path), scene=sess.get("scene", scene.get("id", "?")),
                           variant=variant, mode=sess.get("mode", "rgbd"), label=label,
                           seed=int(sess.get("seed", 0)), area_m2=area,
                           size="small" if area < 60 else "large", duration_s=log.duration_s,
                           planned_s=float(sess.get("duration_s", "nan")),
                           gt_known_m2=gt_known, ground_truth=gt if keep_maps else None, T_world_map=T)
        last_map = None
        traj = []
        for msg in log.messages(["/slam/map", "/slam/status", "/ground_truth/pose"]):
            t = msg.log_time_ns / 1e9
            if msg.topic == "/slam/map":
                ca = coverage_abs(msg.value)
                m.times_s.append(t)
                m.coverage_abs_m2.append(ca)
                m.coverage_rel.append(ca / gt_known if gt_known > 0 else 0.0)
                last_map = msg.value
            elif msg.topic == "/slam/status":
                m.losses = int(msg.value.n_losses)
            else:
                traj.append(msg.value.matrix[:2, 3])
        if traj:
            arr = np.asarray(traj)
            m.path_length_m = float(np.sum(np.linalg.norm(np.diff(arr, axis=0), axis=1)))
            m.trajectory = arr
        if keep_maps:
            m.final_map = last_map
        return m
