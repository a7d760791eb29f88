"""Procedural apartments: rooms, corridors, doorways, furniture and low obstacles.

Layouts follow two plans.  Below 60 m² the flat is a binary space partition of
one rectangle, each split wall holding a doorway (so every room is reachable by
induction over the split tree).  From 60 m² a corridor runs along the long axis
with a row of rooms on each side, every room opening onto it.  Everything is
drawn from ``numpy.random.default_rng(seed)``, so a seed and an area name a scene.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from recorder.sim.scene import Box, Doorway, Material, Room, SceneError, SceneSpec

MIN_AREA, MAX_AREA = 25.0, 300.0
WALL_T = 0.1           # interior wall thickness
OUTER_T = 0.2          # exterior wall thickness
WALL_H = 2.6
DOOR_H = 2.05
ROOM_MIN, ROOM_MAX = 6.0, 30.0
MIN_SIDE = 2.2

FURNITURE = {
    # name: (depth, width, height, material kind)
    "bed": (2.0, 1.5, 0.55, "fabric"),
    "wardrobe": (0.6, 1.4, 2.0, "wood"),
    "sofa": (0.9, 2.0, 0.85, "fabric"),
    "table": (0.8, 1.2, 0.75, "wood"),
    "shelf": (0.35, 1.0, 1.8, "wood"),
    "cabinet": (0.5, 0.9, 0.9, "wood"),
    "desk": (0.7, 1.3, 0.76, "wood"),
}

PALETTE = {
    "wood": [((150, 105, 60), (110, 70, 40)), ((190, 150, 100), (150, 110, 70)), ((120, 80, 50), (80, 50, 30))],
    "tiles": [((210, 210, 200), (150, 150, 140)), ((180, 190, 200), (120, 130, 140)),
              ((200, 180, 160), (140, 120, 100))],
    "carpet": [((120, 90, 80), (90, 60, 50)), ((90, 100, 120), (60, 70, 90)), ((150, 140, 110), (110, 100, 80))],
    "wallpaper": [((220, 210, 180), (160, 140, 110)), ((190, 205, 215), (120, 140, 160)),
                  ((215, 190, 190), (160, 120, 120)),
                  ((200, 215, 190), (130, 150, 120))],
    "plaster": [((225, 220, 210), (200, 195, 185)), ((210, 215, 220), (185, 190, 195))],
    "plain": [((235, 235, 230), (235, 235, 230)), ((200, 210, 200), (200, 210, 200))],
    "fabric": [((90, 110, 140), (60, 80, 110)), ((140, 60, 60), (100, 40, 40)), ((100, 120, 90), (70, 90, 60)),
               ((160, 150, 130), (120, 110, 95))],
    "box": [((170, 130, 80), (120, 85, 45))],
}
SCALES = {"wood": 1.2, "tiles": 0.6, "carpet": 1.0, "wallpaper": 0.7, "plaster": 1.5, "plain": 2.0,
          "fabric": 0.6, "box": 0.4}


@dataclass
class _Rect:
    x0: float
    y0: float
    x1: float
    y1: float
    doors: list[tuple[float, float]] = field(default_factory=list)  # door centres on the boundary

    @property
    def w(self) -> float:
        return self.x1 - self.x0

    @property
    def h(self) -> float:
        return self.y1 - self.y0

    @property
    def area(self) -> float:
        return self.w * self.h


class _Builder:
    def __init__(self, seed: int, area: float):
        self.rng = np.random.default_rng(seed)
        self.area = area
        self.rooms: list[Room] = []
        self.doors: list[Doorway] = []
        self.boxes: list[Box] = []
        self.materials: dict[str, Material] = {}
        # wall segments before doors are cut: (axis, fixed, lo, hi, thickness, material)
        self.walls: list[list] = []
        self.bounds: tuple[float, float]  # (width, height), metres: set once the layout is drawn

    # -- materials ---------------------------------------------------------------------------
    def material(self, kind: str) -> str:
        colors = PALETTE[kind]
        c1, c2 = colors[int(self.rng.integers(len(colors)))]
        name = f"{kind}{len([m for m in self.materials if m.startswith(kind)])}"
        self.materials[name] = Material(kind=kind, color=c1, color2=c2,
                                        scale_m=SCALES[kind], seed=int(self.rng.integers(1 << 30)))
        return name

    # -- walls and doors ---------------------------------------------------------------------
    def wall(self, axis: str, fixed: float, lo: float, hi: float, t: float, material: str) -> None:
        self.walls.append([axis, fixed, lo, hi, t, material, []])

    def door(self, axis: str, fixed: float, pos: float, width: float) -> None:
        for w in self.walls:
            if w[0] == axis and abs(w[1] - fixed) < 1e-6 and w[2] - 1e-6 <= pos <= w[3] + 1e-6:
                w[6].append((pos, width))
                x, y = (pos, fixed) if axis == "x" else (fixed, pos)
                self.doors.append(Doorway(x=round(x, 4), y=round(y, 4), width=round(width, 4), axis=axis))
                return
        raise AssertionError("door on no wall")

    def emit_walls(self) -> None:
        for axis, fixed, lo, hi, t, mat, doors in self.walls:
            cuts = sorted(doors)
            start = lo - (t / 2 if t == OUTER_T else 0.0)
            end = hi + (t / 2 if t == OUTER_T else 0.0)
            segs = []
            cur = start
            for pos, width in cuts:
                a, b = pos - width / 2, pos + width / 2
                if a > cur:
                    segs.append((cur, a))
                self._box_along(axis, fixed, a, b, t, DOOR_H, WALL_H - DOOR_H, mat, "lintel")
                cur = b
            if end > cur:
                segs.append((cur, end))
            for a, b in segs:
                self._box_along(axis, fixed, a, b, t, 0.0, WALL_H, mat, "wall")

    def _box_along(self, axis, fixed, a, b, t, z0, sz, mat, kind) -> None:
        if b - a < 1e-3:
            return
        if axis == "x":
            self.boxes.append(Box(cx=(a + b) / 2, cy=fixed, sx=b - a, sy=t, z0=z0, sz=sz, material=mat, kind=kind))
        else:
            self.boxes.append(Box(cx=fixed, cy=(a + b) / 2, sx=t, sy=b - a, z0=z0, sz=sz, material=mat, kind=kind))

    def door_width(self) -> float:
        return round(float(self.rng.uniform(0.8, 1.0)), 3)


def _split_positions(lo: float, hi: float, other_len: float, perpendicular_doors: list[float],
                     door_w: float) -> tuple[float, float]:
    """Admissible range of a split coordinate so both children keep rooms' minimum sizes."""
    min_len = max(MIN_SIDE, ROOM_MIN / max(other_len, 1e-6))
    return lo + min_len, hi - min_len


def _bsp(b: _Builder, r: _Rect, wall_mat: str, depth: int = 0) -> list[_Rect]:
    rng = b.rng
    area = r.area
    if area <= ROOM_MAX and (area < 2 * ROOM_MIN + 2 or (depth > 0 and rng.random() < 0.45) or depth > 6):
        return [r]
    vertical = r.w >= r.h  # split along the longer axis: the wall runs along y
    lo_, hi_ = (r.x0, r.x1) if vertical else (r.y0, r.y1)
    other = r.h if vertical else r.w
    lo, hi = _split_positions(lo_, hi_, other, [], 0.0)
    if lo >= hi:
        return [r]
    dw = b.door_width()
    for _ in range(30):
        s = float(rng.uniform(lo, hi))
        s = round(s * 20) / 20  # on the 5 cm lattice, so ground-truth cells align
        # the split line must not land on a door in the boundary walls it meets
        blocked = any(abs((dx if vertical else dy) - s) < 0.9 for dx, dy in r.doors
                      if (abs(dy - r.y0) < 1e-6 or abs(dy - r.y1) < 1e-6) == vertical
                      or (abs(dx - r.x0) < 1e-6 or abs(dx - r.x1) < 1e-6) == (not vertical))
        if not blocked and lo <= s <= hi:
            break
    else:
        return [r]
    o_lo, o_hi = (r.y0, r.y1) if vertical else (r.x0, r.x1)
    margin = 0.3 + dw / 2
    pos = round(float(rng.uniform(o_lo + margin, o_hi - margin)) * 20) / 20
    if vertical:
        b.wall("y", s, r.y0, r.y1, WALL_T, wall_mat)
        b.door("y", s, pos, dw)
        a = _Rect(r.x0, r.y0, s, r.y1, [d for d in r.doors if d[0] <= s] + [(s, pos)])
        c = _Rect(s, r.y0, r.x1, r.y1, [d for d in r.doors if d[0] >= s] + [(s, pos)])
    else:
        b.wall("x", s, r.x0, r.x1, WALL_T, wall_mat)
        b.door("x", s, pos, dw)
        a = _Rect(r.x0, r.y0, r.x1, s, [d for d in r.doors if d[1] <= s] + [(pos, s)])
        c = _Rect(r.x0, s, r.x1, r.y1, [d for d in r.doors if d[1] >= s] + [(pos, s)])
    return _bsp(b, a, wall_mat, depth + 1) + _bsp(b, c, wall_mat, depth + 1)


def _snap(v: float) -> float:
    return round(v * 20) / 20


def _layout_small(b: _Builder) -> tuple[float, float, list[_Rect], list[_Rect]]:
    ratio = float(b.rng.uniform(1.0, 1.6))
    h = math.sqrt(b.area / ratio)
    w = b.area / h
    rooms = _bsp(b, _Rect(0.0, 0.0, w, h), b.material("plaster"))
    return w, h, rooms, []


def _layout_corridor(b: _Builder) -> tuple[float, float, list[_Rect], list[_Rect]]:
    rng = b.rng
    cw = _snap(float(rng.uniform(1.2, 1.6)))
    depth = float(rng.uniform(3.4, 5.4))
    h = 2 * depth + cw
    w = b.area / h
    if w < h:  # keep the corridor along the long axis
        h = math.sqrt(b.area * 1.2)
        w = b.area / h
        depth = (h - cw) / 2
    y_c0, y_c1 = _snap(depth), _snap(depth) + cw
    corridor_mat = b.material(str(rng.choice(["plaster", "wallpaper"])))
    b.wall("x", y_c0, 0.0, w, WALL_T, corridor_mat)
    b.wall("x", y_c1, 0.0, w, WALL_T, corridor_mat)
    rooms: list[_Rect] = []
    for (ya, yb), door_y in (((0.0, y_c0), y_c0), ((y_c1, h), y_c1)):
        d = yb - ya
        min_w = max(MIN_SIDE, ROOM_MIN / d)
        max_w = min(ROOM_MAX / d, 6.0)
        xs = [0.0]
        while w - xs[-1] > max_w:
            rest = w - xs[-1]
            step = float(rng.uniform(min_w, max_w))
            if rest - step < min_w:
                step = rest / 2
            xs.append(_snap(xs[-1] + step))
        xs.append(w)
        wall_mat = b.material("plaster")
        for x0, x1 in zip(xs[:-1], xs[1:]):
            if x0 > 0:
                b.wall("y", x0, ya, yb, WALL_T, wall_mat)
            dw = b.door_width()
            margin = 0.35 + dw / 2
            pos = _snap(float(rng.uniform(x0 + margin, x1 - margin)))
            b.door("x", door_y, pos, dw)
            rooms.append(_Rect(x0, ya, x1, yb, [(pos, door_y)]))
        # a few rooms also open onto their neighbour, as real flats do
        for _i, x in enumerate(xs[1:-1]):
            if rng.random() < 0.3:
                dw = b.door_width()
                margin = 0.35 + dw / 2
                lo, hi = ya + margin, yb - margin
                if lo < hi:
                    b.door("y", x, _snap(float(rng.uniform(lo, hi))), dw)
    return w, h, rooms, [_Rect(0.0, y_c0, w, y_c1)]


def _clear_of_doors(b: _Builder, x0: float, y0: float, x1: float, y1: float, clearance: float) -> bool:
    for d in b.doors:
        dx = max(x0 - d.x, 0.0, d.x - x1)
        dy = max(y0 - d.y, 0.0, d.y - y1)
        if math.hypot(dx, dy) < clearance + d.width / 2:
            return False
    return True


def _overlaps(boxes: list[Box], x0, y0, x1, y1, gap: float) -> bool:
    for o in boxes:
        a0, b0, a1, b1 = o.bounds
        if x0 < a1 + gap and a0 - gap < x1 and y0 < b1 + gap and b0 - gap < y1:
            return True
    return False


def _furnish(b: _Builder, room: _Rect, placed: list[Box]) -> None:
    rng = b.rng
    n = int(rng.integers(0, 4)) if room.area >= 8 else int(rng.integers(0, 2))
    used = 0.0
    names = sorted(FURNITURE)
    for _ in range(n):
        name = names[int(rng.integers(len(names)))]
        depth, width, height, kind = FURNITURE[name]
        for _try in range(12):
            side = int(rng.integers(4))  # 0: south wall, 1: north, 2: west, 3: east
            half = WALL_T / 2 + 0.02
            if side in (0, 1):
                sx, sy = width, depth
                if room.w - 2 * half < sx:
                    continue
                cx = float(rng.uniform(room.x0 + half + sx / 2, room.x1 - half - sx / 2))
                cy = room.y0 + half + sy / 2 if side == 0 else room.y1 - half - sy / 2
            else:
                sx, sy = depth, width
                if room.h - 2 * half < sy:
                    continue
                cy = float(rng.uniform(room.y0 + half + sy / 2, room.y1 - half - sy / 2))
                cx = room.x0 + half + sx / 2 if side == 2 else room.x1 - half - sx / 2
            x0, y0, x1, y1 = cx - sx / 2, cy - sy / 2, cx + sx / 2, cy + sy / 2
            if used + sx * sy > 0.3 * room.area:
                continue
            if not _clear_of_doors(b, x0, y0, x1, y1, 0.9) or _overlaps(placed, x0, y0, x1, y1, 0.7):
                continue
            box = Box(cx=round(cx, 4), cy=round(cy, 4), sx=sx, sy=sy, z0=0.0, sz=height,
                      material=b.material(kind), kind="furniture")
            placed.append(box)
            used += sx * sy
            break


def _low_obstacles(b: _Builder, rooms: list[_Rect], placed: list[Box]) -> list[Box]:
    rng = b.rng
    out: list[Box] = []
    n = int(rng.integers(0, 4))
    mat = b.material("box")
    for _ in range(n):
        for _try in range(20):
            room = rooms[int(rng.integers(len(rooms)))]
            s = float(rng.uniform(0.2, 0.4))
            hgt = round(float(rng.uniform(0.1, 0.3)), 3)
            if room.w < s + 1.4 or room.h < s + 1.4:
                continue
            cx = float(rng.uniform(room.x0 + 0.7 + s / 2, room.x1 - 0.7 - s / 2))
            cy = float(rng.uniform(room.y0 + 0.7 + s / 2, room.y1 - 0.7 - s / 2))
            x0, y0, x1, y1 = cx - s / 2, cy - s / 2, cx + s / 2, cy + s / 2
            if not _clear_of_doors(b, x0, y0, x1, y1, 1.0) or _overlaps(placed + out, x0, y0, x1, y1, 0.6):
                continue
            out.append(Box(cx=round(cx, 4), cy=round(cy, 4), sx=round(s, 4), sy=round(s, 4), z0=0.0, sz=hgt,
                           material=mat, kind="low_obstacle"))
            break
    return out


def generate_apartment(seed: int, area_m2: float, scene_id: str | None = None) -> SceneSpec:
    """Generate a furnished multi-room apartment.

    Args:
        seed: any non-negative integer; the same seed and area give the same scene.
        area_m2: interior floor area, 25 to 300 m².
        scene_id: the id to record (default ``apartment:SEED:AREA``).

    Returns:
        The scene spec.

    Raises:
        SceneError: the seed or area is impossible.
    """
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
        raise SceneError(f"seed must be a non-negative integer, got {seed!r}")
    if not isinstance(area_m2, (int, float)) or not math.isfinite(area_m2) \
            or not (MIN_AREA <= area_m2 <= MAX_AREA):
        raise SceneError(f"area {area_m2!r} m² is impossible: apartments span {MIN_AREA:g} to {MAX_AREA:g} m²")
    b = _Builder(int(seed), float(area_m2))
    layout = _layout_small if area_m2 < 60 else _layout_corridor
    w, h, rooms, halls = layout(b)
    b.bounds = (w, h)
    outer = b.material("plaster")
    b.wall("x", 0.0, 0.0, w, OUTER_T, outer)
    b.wall("x", h, 0.0, w, OUTER_T, outer)
    b.wall("y", 0.0, 0.0, h, OUTER_T, outer)
    b.wall("y", w, 0.0, h, OUTER_T, outer)
    # walls come first in the box list, then floors, furniture, low obstacles
    b.emit_walls()
    # room wall surfaces: re-skin interior walls with a per-room look
    room_specs = []
    kinds_wall = ["wallpaper", "wallpaper", "plaster", "plain"]
    kinds_floor = ["wood", "wood", "tiles", "carpet"]
    for i, r in enumerate(rooms):
        room_specs.append(Room(name=f"room{i}", x0=r.x0, y0=r.y0, x1=r.x1, y1=r.y1))
        fm = b.material(kinds_floor[int(b.rng.integers(len(kinds_floor)))])
        b.boxes.append(Box(cx=(r.x0 + r.x1) / 2, cy=(r.y0 + r.y1) / 2, sx=r.w, sy=r.h, z0=-0.02, sz=0.02,
                           material=fm, kind="floor"))
        # a skin just inside each room wall, so rooms look different from each other
        wm = b.material(kinds_wall[int(b.rng.integers(len(kinds_wall)))])
        _skin_room(b, r, wm)
    for j, r in enumerate(halls):
        room_specs.append(Room(name=f"corridor{j}", x0=r.x0, y0=r.y0, x1=r.x1, y1=r.y1))
        b.boxes.append(Box(cx=(r.x0 + r.x1) / 2, cy=(r.y0 + r.y1) / 2, sx=r.w, sy=r.h, z0=-0.02, sz=0.02,
                           material=b.material("tiles"), kind="floor"))
    b.boxes.append(Box(cx=w / 2, cy=h / 2, sx=w + 2 * OUTER_T, sy=h + 2 * OUTER_T, z0=WALL_H, sz=0.05,
                       material=b.material("plain"), kind="ceiling"))
    placed: list[Box] = []
    for r in rooms:
        _furnish(b, r, placed)
    b.boxes.extend(placed)
    b.boxes.extend(_low_obstacles(b, rooms, placed))
    start_room = halls[0] if halls else max(rooms, key=lambda r: r.area)
    start = _start_pose(b, start_room, placed)
    for bx in b.boxes:
        bx.cx, bx.cy, bx.sx, bx.sy = (round(bx.cx, 4), round(bx.cy, 4), round(bx.sx, 4), round(bx.sy, 4))
    return SceneSpec(
        id=scene_id or f"apartment:{int(seed)}:{area_m2:g}", seed=int(seed), area_m2=float(area_m2),
        bounds=(0.0, 0.0, round(w, 4), round(h, 4)), wall_height=WALL_H, rooms=room_specs,
        doorways=b.doors, boxes=b.boxes, materials=b.materials, start=start)


def _skin_room(b: _Builder, r: _Rect, material: str) -> None:
    """Thin textured panels on a room's walls (doors left open), from floor to ceiling."""
    t = 0.01

    def off(line: float, outer_edges: tuple[float, float]) -> float:
        thick = OUTER_T if any(abs(line - e) < 1e-6 for e in outer_edges) else WALL_T
        return thick / 2 + t / 2

    W, H = b.bounds
    sides = []
    for axis, edge, sign, lo, hi, outer in (("x", r.y0, 1, r.x0, r.x1, (0.0, H)), ("x", r.y1, -1, r.x0, r.x1, (0.0, H)),
                                            ("y", r.x0, 1, r.y0, r.y1, (0.0, W)),
                                            ("y", r.x1, -1, r.y0, r.y1, (0.0, W))):
        sides.append((axis, edge + sign * off(edge, outer), edge, lo, hi))
    for axis, fixed, edge, lo, hi in sides:
        gaps = sorted((d.x if axis == "x" else d.y, d.width) for d in b.doors
                      if d.axis == axis and abs((d.y if axis == "x" else d.x) - edge) < 1e-3
                      and lo <= (d.x if axis == "x" else d.y) <= hi)
        cur = lo + WALL_T / 2
        end = hi - WALL_T / 2
        for pos, width in gaps:
            a = pos - width / 2
            if a > cur:
                b._box_along(axis, fixed, cur, a, t, 0.0, WALL_H, material, "skin")
            cur = max(cur, pos + width / 2)
        if end > cur:
            b._box_along(axis, fixed, cur, end, t, 0.0, WALL_H, material, "skin")


def _start_pose(b: _Builder, room: _Rect, placed: list[Box]) -> tuple[float, float, float]:
    rng = b.rng
    for _ in range(100):
        x = float(rng.uniform(room.x0 + 0.5, room.x1 - 0.5))
        y = float(rng.uniform(room.y0 + 0.5, room.y1 - 0.5))
        if not _overlaps(placed, x - 0.2, y - 0.2, x + 0.2, y + 0.2, 0.35):
            return (round(x, 3), round(y, 3), round(float(rng.uniform(-math.pi, math.pi)), 4))
    return ((room.x0 + room.x1) / 2, (room.y0 + room.y1) / 2, 0.0)
