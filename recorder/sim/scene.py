"""The scene spec: a whole apartment as plain data, with a JSON round trip."""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass, field

from replay.errors import VslamError

SCENE_FORMAT = 1


class SceneError(VslamError):
    """An impossible or unknown scene."""


@dataclass
class Box:
    """An axis-aligned box: centre (cx, cy), footprint (sx, sy), from z0 up by sz (metres)."""

    cx: float
    cy: float
    sx: float
    sy: float
    z0: float
    sz: float
    material: str
    kind: str = "wall"  # wall | lintel | furniture | low_obstacle | floor | ceiling

    @property
    def bounds(self) -> tuple[float, float, float, float]:
        """(xmin, ymin, xmax, ymax) of the footprint."""
        return (self.cx - self.sx / 2, self.cy - self.sy / 2, self.cx + self.sx / 2, self.cy + self.sy / 2)


@dataclass
class Room:
    """A rectangular room (interior, between wall centre lines)."""

    name: str
    x0: float
    y0: float
    x1: float
    y1: float

    @property
    def area(self) -> float:
        return (self.x1 - self.x0) * (self.y1 - self.y0)


@dataclass
class Doorway:
    """A gap in a wall: centre (x, y), width, and the axis the wall runs along ('x' or 'y')."""

    x: float
    y: float
    width: float
    axis: str


@dataclass
class Material:
    """A procedural surface: ``kind`` picks the generator, ``scale_m`` its tile size."""

    kind: str          # wood | tiles | carpet | wallpaper | plaster | plain | fabric
    color: tuple[int, int, int]
    color2: tuple[int, int, int]
    scale_m: float
    seed: int


@dataclass
class SceneSpec:
    """Everything needed to build a scene: geometry, materials, start pose."""

    id: str
    seed: int
    area_m2: float
    bounds: tuple[float, float, float, float]   # interior (xmin, ymin, xmax, ymax)
    wall_height: float
    rooms: list[Room] = field(default_factory=list)
    doorways: list[Doorway] = field(default_factory=list)
    boxes: list[Box] = field(default_factory=list)
    materials: dict[str, Material] = field(default_factory=dict)
    start: tuple[float, float, float] = (0.0, 0.0, 0.0)  # x, y, yaw

    def obstacles(self, max_height: float | None = None) -> list[Box]:
        """Boxes a robot can hit: everything but floor and ceiling, below ``max_height``."""
        out = [b for b in self.boxes if b.kind not in ("floor", "ceiling")]
        if max_height is not None:
            out = [b for b in out if b.z0 < max_height]
        return out

    @property
    def low_obstacles(self) -> list[Box]:
        return [b for b in self.boxes if b.kind == "low_obstacle"]

    @property
    def furniture(self) -> list[Box]:
        return [b for b in self.boxes if b.kind == "furniture"]

    def to_json(self) -> str:
        """Deterministic JSON text of the spec."""
        d = asdict(self)
        d["format"] = SCENE_FORMAT
        return json.dumps(d, sort_keys=True, indent=1)

    @classmethod
    def from_json(cls, text: str) -> "SceneSpec":
        """Parse :meth:`to_json` output.

        Raises:
            SceneError: not a scene spec.
        """
        try:
            d = json.loads(text)
            if d.pop("format", None) != SCENE_FORMAT:
                raise SceneError("not a vslam-explore scene spec (missing or unknown format)")
            return cls(
                id=d["id"], seed=int(d["seed"]), area_m2=float(d["area_m2"]),
                bounds=tuple(d["bounds"]), wall_height=float(d["wall_height"]),
                rooms=[Room(**r) for r in d["rooms"]],
                doorways=[Doorway(**x) for x in d["doorways"]],
                boxes=[Box(**b) for b in d["boxes"]],
                materials={k: Material(kind=m["kind"], color=tuple(m["color"]), color2=tuple(m["color2"]),
                                       scale_m=m["scale_m"], seed=m["seed"]) for k, m in d["materials"].items()},
                start=tuple(d["start"]),
            )
        except (KeyError, TypeError, ValueError) as err:
            if isinstance(err, SceneError):
                raise
            raise SceneError(f"malformed scene spec: {err}") from err
