"""Toy houses v2: floor plans with variety, furniture with attributes, viewpoints and the navigation graph.

A house is generated from an integer seed, deterministically, in tens of milliseconds:

- Plan. One of three ground-floor plans: "straight" (one corridor, rooms on both sides), "L" (two
  corridors meeting at a corner) and "two corridors" (two parallel corridors joined by a cross hall,
  rooms between them and outside). Rooms are axis-aligned rectangles with doors onto a corridor; a
  living / dining / kitchen block is often open-plan (wide openings, no walls between); bedrooms and
  bathrooms repeat along the corridors. An entryway may sit at a corridor's end. Most houses have an
  upper floor: a U-shaped staircase in a stairwell slot of the ground corridor's south band rises to a
  "landing" between two upper corridors lined with bedrooms, bathrooms, an office or a study.
- Contents. Furniture by room type (catalog.py; types overlap across room types), each object with a
  colour, a material and a size; clutter; a flooring and a wall colour per room.
- Viewpoints. A grid in every room (about 2.2 m apart, jittered), one per doorway, three on each
  staircase. Edges join viewpoints of a room up to `MAX_EDGE` apart, doorways to the nearest
  viewpoints of both rooms, and viewpoints across wide openings; R2R's mean degree (~4) and edge
  lengths (~2 m) follow. Houses outside 80-150 viewpoints are redrawn from the next sub-seed.
- Regions: the room type of the viewpoint's room (a doorway: the room that is not a corridor, else
  the first room of the door); "stairs" on the staircase.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Sequence

import numpy as np

from ...errors import WorldError
from ..graph import NavGraph
from ..scene import CAMERA_HEIGHT, FLOOR_HEIGHT, Door, Room, Scene, SceneObject
from .catalog import CLUTTER, CLUTTER_SIZE, DEFAULT_FLOORINGS, FLOORINGS, FURNITURE, OBJECTS, WALL_COLOURS

__all__ = ["ViewpointInfo", "House", "generate_house", "MAX_EDGE", "MIN_VIEWPOINTS", "MAX_VIEWPOINTS",
           "CORRIDORS", "LAYOUTS"]

MAX_EDGE = 3.3
SPACING = 2.0
MIN_VIEWPOINTS, MAX_VIEWPOINTS = 80, 150
CORRIDORS = ("hallway", "landing")
LAYOUTS = ("straight", "L", "two corridors")
STAIRWELL = 2.4
_WIDTH = {"bedroom": (3.2, 4.4), "bathroom": (2.2, 3.0), "kitchen": (3.4, 4.6), "dining room": (3.2, 4.4),
          "living room": (4.2, 5.8), "family room": (3.6, 4.8), "office": (2.8, 3.6), "study": (2.8, 3.6),
          "laundry room": (2.2, 2.8), "closet": (1.6, 2.2), "entryway": (2.6, 3.4)}


@dataclass(frozen=True)
class ViewpointInfo:
    """`kind` "room", "door" or "stairs"; `room` the room it is in (a doorway: in v2 the room the door
    leads into from a corridor; stairs: the lower floor's); `rooms` every room it stands in; `door` the
    door id of a doorway or staircase viewpoint."""

    kind: str
    room: str
    rooms: tuple[str, ...]
    floor: int
    door: str | None = None


@dataclass
class House:
    """One toy house v2: geometry, navigation graph, regions, per-viewpoint info and appearance."""

    scan: str
    seed: int
    layout: str
    scene: Scene
    graph: NavGraph
    regions: dict[str, str]
    info: dict[str, ViewpointInfo]
    flooring: dict[str, str]          # room id -> floor material
    wall_colour: dict[str, str]       # room id -> wall colour

    @property
    def viewpoints(self) -> list[str]:
        return self.graph.viewpoints

    def room_of(self, viewpoint: str) -> Room:
        return self.scene.room(self.info[viewpoint].room)


# ------------------------------------------------------------------------------------------ plans
class _Plan:
    def __init__(self) -> None:
        self.rooms: list[Room] = []
        self.doors: list[Door] = []
        self.objects: list[SceneObject] = []

    def room(self, type_: str, floor: int, x0: float, y0: float, x1: float, y1: float) -> Room:
        r = Room(f"r{len(self.rooms):02d}", type_, floor, round(x0, 3), round(y0, 3), round(x1, 3), round(y1, 3))
        self.rooms.append(r)
        return r

    def door(self, a: Room, b: Room, rng: np.random.Generator, kind: str, width: float | None = None) -> Door | None:
        """A door of `kind` at a random place of the wall `a` and `b` share (None if they share none)."""
        wall = _shared_wall(a, b)
        if wall is None:
            return None
        axis, c, lo, hi = wall
        w = width if width is not None else (0.9 if kind == "door" else float(rng.uniform(1.6, 2.6)))
        w = min(w, hi - lo - 0.2)
        m = w / 2 + 0.3
        t = (lo + hi) / 2 if hi - lo <= 2 * m else float(rng.uniform(lo + m, hi - m))
        pos = (t, c) if axis == "y" else (c, t)
        d = Door(f"d{len(self.doors):02d}", (a.id, b.id), (round(pos[0], 3), round(pos[1], 3), a.floor * FLOOR_HEIGHT),
                 round(w, 3), kind)
        self.doors.append(d)
        return d


def _shared_wall(a: Room, b: Room, tol: float = 1e-6):
    """("y", y, x_lo, x_hi) or ("x", x, y_lo, y_hi): the wall two rooms of one floor share, or None."""
    if a.floor != b.floor:
        return None
    for ya, yb in ((a.y1, b.y0), (a.y0, b.y1)):
        if abs(ya - yb) < tol and min(a.x1, b.x1) - max(a.x0, b.x0) > 0.8:
            return "y", ya, max(a.x0, b.x0), min(a.x1, b.x1)
    for xa, xb in ((a.x1, b.x0), (a.x0, b.x1)):
        if abs(xa - xb) < tol and min(a.y1, b.y1) - max(a.y0, b.y0) > 0.8:
            return "x", xa, max(a.y0, b.y0), min(a.y1, b.y1)
    return None


def _rect(axis: str, a0: float, a1: float, c0: float, c1: float) -> tuple[float, float, float, float]:
    """x0, y0, x1, y1 of a slot `a0..a1` along a corridor of `axis`, `c0..c1` across it."""
    return (a0, c0, a1, c1) if axis == "x" else (c0, a0, c1, a1)


def _band(plan: _Plan, rng: np.random.Generator, floor: int, halls: Sequence[Room], axis: str,
          a0: float, a1: float, c0: float, c1: float, types: list[str]) -> list[Room | None]:
    """Rooms of `types` side by side along `a0..a1` (widths scaled to fill it), each with a door onto
    the corridor piece of `halls` it shares most wall with; "stairwell" slots stay empty (None)."""
    widths = [STAIRWELL if t == "stairwell" else float(rng.uniform(*_WIDTH[t])) for t in types]
    free = sum(w for w, t in zip(widths, types) if t != "stairwell")
    fixed = sum(widths) - free
    k = (a1 - a0 - fixed) / free if free else 1.0
    out: list[Room | None] = []
    lonely: list[Room] = []
    a = a0
    for t, w in zip(types, widths):
        w = w if t == "stairwell" else w * k
        if t == "stairwell":
            out.append(None)
        else:
            r = plan.room(t, floor, *_rect(axis, a, a + w, c0, c1))
            best = max(halls, key=lambda h: _wall_length(r, h))
            open_ = t in ("living room", "family room", "entryway") and rng.random() < 0.5
            if plan.door(r, best, rng, "opening" if open_ else "door") is None:
                lonely.append(r)
            out.append(r)
        a += w
    for r in lonely:      # no corridor wall: a door to a band neighbour instead
        i = out.index(r)
        nb = [x for x in (out[i - 1] if i else None, out[i + 1] if i + 1 < len(out) else None) if x is not None]
        if not nb or plan.door(r, nb[0], rng, "door") is None:
            raise WorldError(f"toy house v2: room {r.id} ({r.type}) has no wall to a corridor or a neighbour")
    return out


def _wall_length(a: Room, b: Room) -> float:
    w = _shared_wall(a, b)
    return 0.0 if w is None else w[3] - w[2]


def _fill(rng: np.random.Generator, length: float, pool: list[str], fillers: Sequence[str]) -> list[str]:
    """Room types from `pool` (in order), then from `fillers`, whose mean widths fill about `length`."""
    out, total = [], 0.0
    while length - total > 1.8:
        t = pool.pop(0) if pool else str(fillers[int(rng.integers(len(fillers)))])
        if sum(_WIDTH[t]) / 2 > length - total + 1.2:
            t = "closet"
        out.append(t)
        total += sum(_WIDTH[t]) / 2
    return out


def _open_plan(plan: _Plan, rng: np.random.Generator, band: list[Room | None]) -> None:
    """Wide openings between neighbouring living / dining / kitchen rooms, doors between some others."""
    social = {"living room", "dining room", "kitchen", "family room"}
    for a, b in zip(band[:-1], band[1:]):
        if a is None or b is None:
            continue
        if a.type in social and b.type in social:
            depth = min(a.y1 - a.y0, a.x1 - a.x0, b.y1 - b.y0, b.x1 - b.x0)
            plan.door(a, b, rng, "opening", width=max(1.6, depth - 0.8))
        elif {a.type, b.type} == {"bedroom", "bathroom"} and rng.random() < 0.3:
            plan.door(a, b, rng, "door")


def _program(rng: np.random.Generator, two_floors: bool) -> tuple[list[str], list[str]]:
    """Room types of the ground floor and of the upper floor (social block first)."""
    social = ["living room", "dining room", "kitchen"]
    rng.shuffle(social)
    ground = social + (["family room"] if rng.random() < 0.35 else [])
    upper: list[str] = []
    beds = ["bedroom"] * int(rng.integers(3, 5)) + ["bathroom"] * int(rng.integers(2, 4))
    extra = [t for t, p in (("office", 0.6), ("study", 0.3), ("laundry room", 0.6), ("closet", 0.5)) if rng.random() < p]
    if two_floors:
        upper = beds + [t for t in extra if t in ("office", "study", "closet")]
        ground += ["bathroom"] + [t for t in extra if t == "laundry room"] + (["office"] if rng.random() < 0.4 else [])
        rng.shuffle(upper)
    else:
        rest = beds + extra
        rng.shuffle(rest)
        ground += rest
    return ground, upper


def _ground(plan: _Plan, rng: np.random.Generator, layout: str, types: list[str], stairs: bool):
    """Corridors and rooms of the ground floor; returns (main corridor, its length, corridor depth, y of
    its south wall band, the stairwell's x range or None)."""
    wc = float(rng.uniform(1.6, 2.1))
    dn, ds = float(rng.uniform(4.4, 5.8)), float(rng.uniform(4.4, 5.8))
    fillers = ("closet", "bathroom", "office", "bedroom", "study")
    need = 1.3 * sum(sum(_WIDTH[t]) / 2 for t in types) + (STAIRWELL if stairs else 0)
    pool = list(types)
    bands: list[list[Room | None]] = []
    if layout == "straight":
        length = max(9.0, need / 2 + 1.0)
        hall = plan.room("hallway", 0, 0, 0, length, wc)
        south = _fill(rng, length - (STAIRWELL if stairs else 0), pool, fillers)
        north = _fill(rng, length, pool, fillers)
        halls = [hall]
    elif layout == "L":
        la = max(8.0, need / 4 + 2.0)
        lb = max(wc + dn + 5.0, need / 4 + wc + dn)
        hall = plan.room("hallway", 0, 0, 0, la, wc)
        hall_b = plan.room("hallway", 0, la, 0, la + wc, lb)
        plan.door(hall, hall_b, rng, "opening", width=wc - 0.2)
        south = _fill(rng, la - (STAIRWELL if stairs else 0), pool, fillers)
        north = _fill(rng, la, pool, fillers)
        east = _fill(rng, lb, pool, fillers)
        west = _fill(rng, lb - wc - dn, pool, fillers)
        bands.append(_band(plan, rng, 0, [hall_b], "y", 0, lb, la + wc, la + wc + ds, east))
        if west:
            bands.append(_band(plan, rng, 0, [hall_b], "y", wc + dn, lb, la - dn, la, west))
        halls = [hall]
        length = la
    else:
        length = max(9.0, need / 4 + 2.0)
        dm = float(rng.uniform(4.0, 5.0))
        y2 = wc + dm
        xc = float(rng.uniform(0.35, 0.65)) * length
        hall = plan.room("hallway", 0, 0, 0, length, wc)
        hall_b = plan.room("hallway", 0, 0, y2, length, y2 + wc)
        cross = plan.room("hallway", 0, xc, wc, xc + wc, y2)
        plan.door(cross, hall, rng, "opening", width=wc - 0.2)
        plan.door(cross, hall_b, rng, "opening", width=wc - 0.2)
        south = _fill(rng, length - (STAIRWELL if stairs else 0), pool, fillers)
        north = _fill(rng, length, pool, fillers)
        left, right = _fill(rng, xc, pool, fillers), _fill(rng, length - xc - wc, pool, fillers)
        if left:
            bands.append(_band(plan, rng, 0, [hall, hall_b] if rng.random() < 0.5 else [hall_b, hall], "x",
                               0, xc, wc, y2, left))
        if right:
            bands.append(_band(plan, rng, 0, [hall, hall_b] if rng.random() < 0.5 else [hall_b, hall], "x",
                               xc + wc, length, wc, y2, right))
        bands.append(_band(plan, rng, 0, [hall_b], "x", 0, length, y2 + wc, y2 + wc + dn, north))
        north = []
        halls = [hall]
    stair_x = None
    if stairs:
        pos = int(rng.integers(0, len(south) + 1))
        south.insert(pos, "stairwell")
    sb = _band(plan, rng, 0, halls, "x", 0, length, -ds, 0, south)
    bands.append(sb)
    if north:
        bands.append(_band(plan, rng, 0, halls, "x", 0, length, wc, wc + dn, north))
    if stairs:
        i = sb.index(None)
        x = 0.0 if i == 0 else next(r for r in sb[:i][::-1] if r is not None).x1
        stair_x = (x, x + STAIRWELL)
    for b in bands:
        _open_plan(plan, rng, b)
    if rng.random() < 0.6:       # an entryway at the west end of the main corridor
        e = plan.room("entryway", 0, -float(rng.uniform(2.6, 3.4)), -1.2, 0, wc + 1.2)
        plan.door(e, hall, rng, "opening" if rng.random() < 0.5 else "door", width=min(wc - 0.2, 1.4))
    return hall, length, wc, ds, stair_x


def _upper(plan: _Plan, rng: np.random.Generator, types: list[str], length: float, wc: float, ds: float,
           stair_x: tuple[float, float], lower: Room) -> None:
    """The upper floor above the main corridor: corridors either side of a landing over the stairwell,
    rooms north and south of them, and the staircase (a `Door` of kind "stairs")."""
    sx0, sx1 = stair_x
    lx0, lx1 = max(0.0, sx0 - 0.4), min(length, sx1 + 0.4)
    lx0, lx1 = (0.0 if lx0 < 1.6 else lx0), (length if length - lx1 < 1.6 else lx1)
    landing = plan.room("landing", 1, lx0, 0, lx1, wc)
    halls = [landing]
    for a, b in ((0.0, lx0), (lx1, length)):
        if b - a >= 1.6:
            h = plan.room("hallway", 1, a, 0, b, wc)
            plan.door(landing, h, rng, "opening", width=wc - 0.2)
            halls.append(h)
    dn = float(rng.uniform(4.4, 5.6))
    pool = list(types)
    fillers = ("closet", "bathroom", "bedroom")
    band = _band(plan, rng, 1, halls, "x", 0, length, wc, wc + dn, _fill(rng, length, pool, fillers))
    _open_plan(plan, rng, band)
    for a, b in ((0.0, sx0), (sx1, length)):
        if b - a >= 1.8:
            _open_plan(plan, rng, _band(plan, rng, 1, halls, "x", a, b, -ds, 0, _fill(rng, b - a, pool, fillers)))
    plan.doors.append(Door(f"d{len(plan.doors):02d}", (lower.id, landing.id),
                           (round((sx0 + sx1) / 2, 3), round(-ds / 2, 3), FLOOR_HEIGHT / 2), STAIRWELL, "stairs"))


# ---------------------------------------------------------------------------------------- contents
def _furnish(plan: _Plan, rng: np.random.Generator, room: Room, keep_clear: list[tuple[float, float]]) -> None:
    """Furniture of the room's type, with colour / material / size, then clutter; clear of viewpoints."""
    placed: list[tuple[float, float, float, float]] = []
    z0 = room.floor * FLOOR_HEIGHT
    rw, rd = room.x1 - room.x0, room.y1 - room.y0

    def put(obj: str, w: float, d: float, h: float, placement: str, must: bool) -> tuple[float, float, float, float] | None:
        for attempt in range(30):
            if placement == "center":
                fw, fd = (w, d) if rng.random() < 0.5 else (d, w)
                fw, fd = max(min(fw, rw - 0.4), 0.2), max(min(fd, rd - 0.4), 0.2)
                cx = float(rng.uniform(room.x0 + fw / 2 + 0.2, room.x1 - fw / 2 - 0.2)) if rw > fw + 0.4 else room.x0 + rw / 2
                cy = float(rng.uniform(room.y0 + fd / 2 + 0.2, room.y1 - fd / 2 - 0.2)) if rd > fd + 0.4 else room.y0 + rd / 2
            else:
                side = int(rng.integers(4))
                along = rw if side < 2 else rd
                ww = min(w, along - 0.2)
                t = (0.35 if rng.random() < 0.5 else along - 0.35) if placement == "corner" else \
                    (float(rng.uniform(ww / 2 + 0.1, along - ww / 2 - 0.1)) if along > ww + 0.2 else along / 2)
                fw, fd = (ww, d) if side < 2 else (d, ww)
                cx, cy = ((room.x0 + t, room.y0 + fd / 2 + 0.02), (room.x0 + t, room.y1 - fd / 2 - 0.02),
                          (room.x0 + fw / 2 + 0.02, room.y0 + t), (room.x1 - fw / 2 - 0.02, room.y0 + t))[side]
            fp = (cx - fw / 2, cy - fd / 2, cx + fw / 2, cy + fd / 2)
            if obj != "rug" and any(fp[0] - 0.1 < q[2] and q[0] < fp[2] + 0.1 and fp[1] - 0.1 < q[3] and q[1] < fp[3] + 0.1
                                    for q in placed):
                continue
            if not (must and attempt >= 20) and any(fp[0] - 0.4 < x < fp[2] + 0.4 and fp[1] - 0.4 < y < fp[3] + 0.4
                                                    for x, y in keep_clear):
                continue
            if obj != "rug":
                placed.append(fp)
            return cx, cy, fw, fd
        return None

    for obj, p, max_n in FURNITURE.get(room.type, []):
        n = 1 if p >= 1 else int(rng.random() < p)
        if n and max_n > 1 and rng.random() < 0.5:
            n = max_n
        w0, d0, h, placement, _sal, colours, materials = OBJECTS[obj]
        for _ in range(n):
            s = float(rng.uniform(0.75, 1.3))
            spot = put(obj, w0 * s, d0 * s, h, placement, must=p >= 1)
            if spot is None:
                continue
            cx, cy, fw, fd = spot
            zc = z0 + (1.5 if obj in ("painting", "mirror") else h / 2)
            plan.objects.append(SceneObject(f"o{len(plan.objects):03d}", obj, room.id, (round(cx, 3), round(cy, 3), round(zc, 3)),
                                            (round(fw, 3), round(fd, 3), h),
                                            colour=str(colours[int(rng.integers(len(colours)))]),
                                            material=str(materials[int(rng.integers(len(materials)))])))
    for _ in range(int(rng.poisson(1.5))):
        spot = put("clutter", CLUTTER_SIZE, CLUTTER_SIZE, CLUTTER_SIZE, "center", must=False)
        if spot is not None:
            cx, cy, _w, _d = spot
            plan.objects.append(SceneObject(f"o{len(plan.objects):03d}", str(CLUTTER[int(rng.integers(len(CLUTTER)))]),
                                            room.id, (round(cx, 3), round(cy, 3), z0 + 0.15), (0.3, 0.3, 0.3)))


# ------------------------------------------------------------------------------------- viewpoints
def _grid(lo: float, hi: float, spacing: float) -> list[float]:
    n = max(1, int(round((hi - lo) / spacing)))
    return [lo + (i + 0.5) * (hi - lo) / n for i in range(n)]


def _viewpoints(scene: Scene, rng: np.random.Generator):
    """Positions, per-viewpoint info and navigable edges of a plan."""
    rooms = {r.id: r for r in scene.rooms}
    pos: dict[str, np.ndarray] = {}
    info: dict[str, ViewpointInfo] = {}
    by_room: dict[str, list[str]] = {r.id: [] for r in scene.rooms}

    def add(p, vi: ViewpointInfo) -> str:
        vp = f"v{len(pos):03d}"
        pos[vp] = np.round(np.asarray(p, dtype=float), 3)
        info[vp] = vi
        return vp

    for r in scene.rooms:
        z = r.floor * FLOOR_HEIGHT + CAMERA_HEIGHT
        corridor = r.type in CORRIDORS
        along_x = (r.x1 - r.x0) >= (r.y1 - r.y0)
        for gx in _grid(r.x0, r.x1, 2.0 if corridor else SPACING):
            for gy in _grid(r.y0, r.y1, 2.0 if corridor else SPACING):
                jx, jy = rng.uniform(-0.15, 0.15, size=2)
                if corridor:
                    jx, jy = (jx, 0.0) if along_x else (0.0, jy)
                by_room[r.id].append(add((gx + jx, gy + jy, z), ViewpointInfo("room", r.id, (r.id,), r.floor)))
    door_vp: dict[str, str] = {}
    for d in scene.doors:
        if d.kind == "stairs":
            continue
        a, b = rooms[d.rooms[0]], rooms[d.rooms[1]]
        owner = b if a.type in CORRIDORS and b.type not in CORRIDORS else a
        x, y, z = d.position
        door_vp[d.id] = add((x, y, z + CAMERA_HEIGHT), ViewpointInfo("door", owner.id, d.rooms, owner.floor, d.id))
    for d in scene.doors:          # room viewpoints keep >= 1.1 m from doorways
        if d.id not in door_vp:
            continue
        dp = pos[door_vp[d.id]][:2]
        for rid in d.rooms:
            r = rooms[rid]
            for vp in by_room[rid]:
                off = pos[vp][:2] - dp
                dd = float(np.linalg.norm(off))
                if dd < 1.1:
                    u = off / dd if dd > 1e-6 else (r.center[:2] - dp) / max(float(np.linalg.norm(r.center[:2] - dp)), 1e-9)
                    q = dp + u * 1.1
                    m = min(0.45, (r.x1 - r.x0) / 2, (r.y1 - r.y0) / 2)
                    pos[vp][:2] = np.round([min(max(q[0], r.x0 + m), r.x1 - m), min(max(q[1], r.y0 + m), r.y1 - m)], 3)
    stairs: list[tuple[Door, list[str]]] = []
    for d in scene.doors:
        if d.kind != "stairs":
            continue
        lower, upper = sorted((rooms[d.rooms[0]], rooms[d.rooms[1]]), key=lambda r: r.floor)
        x, y, _ = d.position
        run = abs(y) * 2 - 1.0
        pts = [(x - 0.6, -run / 2 + 0.2, FLOOR_HEIGHT / 4), (x, 2 * y + 0.6, FLOOR_HEIGHT / 2),
               (x + 0.6, -run / 2 + 0.2, 3 * FLOOR_HEIGHT / 4)]
        vps = [add((px, py, pz + lower.floor * FLOOR_HEIGHT + CAMERA_HEIGHT),
                   ViewpointInfo("stairs", lower.id, (lower.id, upper.id), lower.floor, d.id)) for px, py, pz in pts]
        stairs.append((d, vps))

    def dist(a: str, b: str) -> float:
        return float(np.linalg.norm(pos[a] - pos[b]))

    edges: list[tuple[str, str]] = []
    for vps in by_room.values():
        edges += [(a, b) for i, a in enumerate(vps) for b in vps[i + 1:] if dist(a, b) <= MAX_EDGE]
        comp = {vps[0]} if vps else set()
        while len(comp) < len(vps):       # keep every room connected
            a, b = min(((a, b) for a in comp for b in vps if b not in comp), key=lambda ab: dist(*ab))
            edges.append((a, b))
            comp.add(b)

    def link(vp: str, cands: list[str], k: int = 2) -> None:
        near = sorted(cands, key=lambda c: dist(vp, c))
        edges.extend((vp, c) for i, c in enumerate(near) if i == 0 or (i < k and dist(vp, c) <= MAX_EDGE))

    for d in scene.doors:
        if d.id in door_vp:
            vp = door_vp[d.id]
            for rid in d.rooms:
                link(vp, by_room[rid])
            if d.kind == "opening":
                ra, rb = d.rooms
                edges += [(a, b) for a in by_room[ra] for b in by_room[rb]
                          if dist(a, b) <= MAX_EDGE and dist(a, vp) <= MAX_EDGE and dist(b, vp) <= MAX_EDGE]
    for d, (s0, s1, s2) in stairs:
        lower, upper = sorted((rooms[d.rooms[0]], rooms[d.rooms[1]]), key=lambda r: r.floor)
        edges += [(s0, s1), (s1, s2)]
        link(s0, by_room[lower.id], k=1)
        link(s2, by_room[upper.id], k=1)
    return pos, info, edges


def _region(scene: Scene, vi: ViewpointInfo) -> str:
    return "stairs" if vi.kind == "stairs" else scene.room(vi.room).type


def _attempt(scan: str, rng: np.random.Generator) -> tuple[str, _Plan]:
    layout = LAYOUTS[int(rng.integers(len(LAYOUTS)))]
    two = rng.random() < 0.7
    ground, upper = _program(rng, two)
    plan = _Plan()
    hall, length, wc, ds, stair_x = _ground(plan, rng, layout, ground, two)
    if two:
        _upper(plan, rng, upper, length, wc, ds, stair_x, hall)
        st = plan.doors[-1]
        plan.objects.append(SceneObject("o000", "stairs", hall.id, (st.position[0], st.position[1], FLOOR_HEIGHT / 2),
                                        (STAIRWELL, round(ds, 3), FLOOR_HEIGHT), colour="brown", material="wooden"))
    return layout, plan


def generate_house(scan: str, seed: int, source: str | None = None) -> House:
    """The toy house v2 `scan` from `seed` (deterministic); 80-150 viewpoints, one connected graph."""
    if "_" in scan:
        raise WorldError(f"toy scan id {scan!r} must not contain '_' (feature keys are '{{scan}}_{{viewpoint}}')")
    for attempt in range(50):
        rng = np.random.default_rng([int(seed), attempt])
        layout, plan = _attempt(scan, rng)
        scene = Scene(scan=scan, rooms=plan.rooms, doors=plan.doors, objects=[])
        pos, info, edges = _viewpoints(scene, rng)
        if MIN_VIEWPOINTS <= len(pos) <= MAX_VIEWPOINTS:
            break
    else:
        raise WorldError(f"scan {scan}: no toy house v2 with {MIN_VIEWPOINTS}-{MAX_VIEWPOINTS} viewpoints from seed {seed}")
    graph = NavGraph(scan, {vp: tuple(p) for vp, p in pos.items()}, edges, source=source or scan,
                     heights={vp: CAMERA_HEIGHT for vp in pos})
    if len(graph.connected_components()) != 1:
        raise WorldError(f"scan {scan}: toy house v2 graph from seed {seed} is not connected")
    clear: dict[str, list[tuple[float, float]]] = {r.id: [] for r in plan.rooms}
    for vp, vi in info.items():
        for rid in vi.rooms:
            clear[rid].append((float(pos[vp][0]), float(pos[vp][1])))
    fixed = list(plan.objects)
    plan.objects = []
    for r in plan.rooms:
        _furnish(plan, rng, r, clear[r.id])
    scene.objects = [SceneObject(f"o{i:03d}", o.type, o.room, o.position, o.size, o.colour, o.material)
                     for i, o in enumerate(plan.objects + fixed)]
    flooring = {r.id: str(rng.choice(FLOORINGS.get(r.type, DEFAULT_FLOORINGS))) for r in plan.rooms}
    walls = {r.id: str(rng.choice(WALL_COLOURS)) for r in plan.rooms}
    regions = {vp: _region(scene, vi) for vp, vi in info.items()}
    return House(scan=scan, seed=int(seed), layout=layout, scene=scene, graph=graph, regions=regions, info=info,
                 flooring=flooring, wall_colour=walls)

