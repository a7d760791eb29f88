"""The log's metadata records as typed dataclasses: written through ``to_record()``, read
through ``read(meta)``.

MCAP metadata maps strings to strings; :meth:`~replay.log.writer.LogWriter.add_metadata`
stores a value that is not a string as JSON.  ``to_record()`` gives exactly the mapping the
recorder has always written (the same keys, order and values), so a log's bytes do not
change; ``read()`` parses one back, and a record of an older log that lacks a field gets
the field's default.  The topics are in :mod:`replay.log.topics` and :mod:`replay.log.types`.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from typing import Any, ClassVar, Mapping


def _float(v: Any, default: float = math.nan) -> float:
    try:
        return float(v)
    except (TypeError, ValueError):
        return default


def _int(v: Any, default: int = 0) -> int:
    try:
        return int(v)
    except (TypeError, ValueError):
        return default


def _bool(v: Any) -> bool:
    return v is True or v == "true"


@dataclass
class SessionRecord:
    """``session``: what was recorded, as the experiment names it."""

    NAME: ClassVar[str] = "session"
    scene: str = ""
    variant: str = ""
    mode: str = "rgbd"
    localisation: str = "slam"
    seed: int = 0
    duration_s: float = math.nan        # the session length asked for (it may end earlier, done)
    control_rate_hz: float = math.nan
    # configuration keys set away from the variant's preset ("key=value"); None: the log does not
    # say (written before this record had it)
    changes: tuple[str, ...] | None = None

    def to_record(self) -> dict[str, Any]:
        rec = {"scene": self.scene, "variant": self.variant, "mode": self.mode,
               "localisation": self.localisation, "seed": str(self.seed), "duration_s": self.duration_s,
               "control_rate_hz": self.control_rate_hz}
        if self.changes is not None:
            rec["changes"] = json.dumps(list(self.changes))
        return rec

    @classmethod
    def read(cls, meta: Mapping[str, Mapping[str, str]]) -> SessionRecord | None:
        """The record of a log's metadata, or None where it has none (an imported log)."""
        d = meta.get(cls.NAME)
        if d is None:
            return None
        changes = None
        if "changes" in d:
            try:
                changes = tuple(str(c) for c in json.loads(d["changes"]))
            except (ValueError, TypeError):
                pass            # unreadable: the log does not say
        return cls(scene=d.get("scene", ""), variant=d.get("variant", ""), mode=d.get("mode", "rgbd"),
                   localisation=d.get("localisation", "slam"), seed=_int(d.get("seed")),
                   duration_s=_float(d.get("duration_s")), control_rate_hz=_float(d.get("control_rate_hz")),
                   changes=changes)


@dataclass
class ResultRecord:
    """``result``: how the session ended (a derived log carries its source's as ``source_result``)."""

    NAME: ClassVar[str] = "result"
    duration_s: float = math.nan        # the simulated time it covers
    coverage_rel: float = math.nan
    losses: int = 0
    done: bool = False                  # exploration reported done
    interrupted: bool = False           # Ctrl-C
    ticks: int = 0
    end_reason: str | None = None       # duration, explored, fragmented, blacklisted, walled_off, ...
    recoveries: int = 0
    blacklist: list[list] = field(default_factory=list)   # [x, y, why] of every blacklisted goal

    def to_record(self) -> dict[str, Any]:
        return {"duration_s": self.duration_s, "coverage_rel": self.coverage_rel, "losses": self.losses,
                "done": self.done, "interrupted": self.interrupted, "ticks": self.ticks,
                "end_reason": self.end_reason, "recoveries": self.recoveries,
                "blacklist": json.dumps(self.blacklist)}

    @classmethod
    def read(cls, meta: Mapping[str, Mapping[str, str]], *, source: bool = False) -> ResultRecord | None:
        """The record (with ``source``: a derived log's ``source_result`` where it has no own)."""
        d = meta.get(cls.NAME) or (meta.get("source_result") if source else None)
        if not d:
            return None
        try:
            black = json.loads(d.get("blacklist", "[]"))
        except ValueError:
            black = []
        reason = d.get("end_reason")
        return cls(duration_s=_float(d.get("duration_s")), coverage_rel=_float(d.get("coverage_rel")),
                   losses=_int(d.get("losses")), done=_bool(d.get("done")), interrupted=_bool(d.get("interrupted")),
                   ticks=_int(d.get("ticks")), end_reason=None if reason in (None, "null") else reason,
                   recoveries=_int(d.get("recoveries")), blacklist=black if isinstance(black, list) else [])


@dataclass
class GroundTruthRecord:
    """``ground_truth``: the true map's frame, the start pose and the known area."""

    NAME: ClassVar[str] = "ground_truth"
    frame: str = "world"
    start_pose: list[float] = field(default_factory=lambda: [0.0, 0.0, 0.0])   # x, y, yaw in ``frame``
    known_area_m2: float = math.nan
    resolution: float = math.nan

    def to_record(self) -> dict[str, Any]:
        return {"frame": self.frame, "start_pose": list(self.start_pose), "known_area_m2": self.known_area_m2,
                "resolution": self.resolution}

    @classmethod
    def read(cls, meta: Mapping[str, Mapping[str, str]]) -> GroundTruthRecord | None:
        d = meta.get(cls.NAME)
        if d is None:
            return None
        try:
            pose = [float(x) for x in json.loads(d.get("start_pose", "[0, 0, 0]"))]
        except (TypeError, ValueError):
            pose = [0.0, 0.0, 0.0]
        return cls(frame=d.get("frame", "world"), start_pose=pose, known_area_m2=_float(d.get("known_area_m2")),
                   resolution=_float(d.get("resolution")))
