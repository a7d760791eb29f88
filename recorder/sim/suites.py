"""Scene suites (package data in ``recorder/sim/suite_data/*.json``) and scene ids.

A scene id is ``SUITE/NN`` (member NN of a suite, from 01) or ``apartment:SEED:AREA``
(any generated scene).  A suite is data: a list of seeds and areas.
"""

from __future__ import annotations

import json
import os
import re
from dataclasses import dataclass
from pathlib import Path

from recorder.sim.generator import MAX_AREA, MIN_AREA, generate_apartment
from recorder.sim.scene import SceneError, SceneSpec
from replay.metrics.coverage import size_class

DEFAULT_SCENE = "bench31/03"


def suites_dir() -> Path:
    """Folder holding suite files: ``$VSLAM_SUITES``, or the package's own ``suite_data``
    (shipped in the wheel as package data, so an installed package finds its suites)."""
    env = os.environ.get("VSLAM_SUITES")
    if env:
        return Path(env)
    return Path(__file__).resolve().parent / "suite_data"


@dataclass(frozen=True)
class SceneRef:
    """One member of a suite."""

    id: str
    seed: int
    area_m2: float

    @property
    def size(self) -> str:
        """``small`` or ``large``, split at 60 m² as in the paper."""
        return size_class(self.area_m2)


def available_suites() -> list[str]:
    return sorted(p.stem for p in suites_dir().glob("*.json"))


def load_suite(name: str) -> list[SceneRef]:
    """The scenes of a suite.

    Raises:
        SceneError: unknown suite or malformed suite file.
    """
    path = suites_dir() / f"{name}.json"
    if not re.fullmatch(r"[A-Za-z0-9_.-]+", name) or not path.is_file():
        raise SceneError(f"unknown suite {name!r}: available suites: {', '.join(available_suites()) or 'none'}")
    try:
        data = json.loads(path.read_text())
        return [SceneRef(id=f"{name}/{i + 1:02d}", seed=int(s["seed"]), area_m2=float(s["area_m2"]))
                for i, s in enumerate(data["scenes"])]
    except (ValueError, KeyError, TypeError) as err:
        raise SceneError(f"suite file {path} is malformed: {err}") from err


def resolve_scene(scene_id: str) -> SceneRef:
    """Parse a scene id into a seed and area.

    Raises:
        SceneError: malformed id, unknown suite or member, impossible seed or area.
    """
    m = re.fullmatch(r"apartment:(-?\d+):([-+0-9.eE]+|nan|inf)", scene_id)
    if m:
        seed, area = int(m.group(1)), float(m.group(2))
        if seed < 0:
            raise SceneError(f"scene {scene_id!r}: seed must be a non-negative integer")
        if not (MIN_AREA <= area <= MAX_AREA):
            raise SceneError(f"scene {scene_id!r}: area {area:g} m² is impossible "
                             f"(apartments span {MIN_AREA:g} to {MAX_AREA:g} m²)")
        return SceneRef(id=scene_id, seed=seed, area_m2=area)
    m = re.fullmatch(r"([A-Za-z0-9_.-]+)/(\d+)", scene_id)
    if m:
        members = load_suite(m.group(1))
        idx = int(m.group(2))
        if not 1 <= idx <= len(members):
            raise SceneError(f"scene {scene_id!r}: suite {m.group(1)} has members 01 to {len(members):02d}")
        return members[idx - 1]
    raise SceneError(f"unknown scene id {scene_id!r}: use SUITE/NN (e.g. bench31/03) or apartment:SEED:AREA")


def load_scene(scene_id: str) -> SceneSpec:
    """Generate the scene a scene id names."""
    ref = resolve_scene(scene_id)
    return generate_apartment(ref.seed, ref.area_m2, scene_id=ref.id)
