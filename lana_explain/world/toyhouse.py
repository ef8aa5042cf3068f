"""Procedural toy houses: floor plans, viewpoints, navigation graph, regions and view features.

A house is generated from an integer seed, deterministically, in about 10 ms (features: ~70 ms more):

- Floor plan. Each floor is a hallway (a corridor along +x) with two bands of rooms, one on each side
  (north, y > corridor; south, y < 0), plus optional end rooms (a large living room at the west end,
  a garage or entryway at the east end) and optional back rooms reached only through a front room (a
  closet or en-suite bathroom behind a bedroom, a storeroom behind a kitchen or garage). Rooms are
  axis-aligned rectangles of realistic sizes; every front room has a door onto the hallway, some
  neighbours share a door or a wide opening (kitchen / dining room / living room), so every room is
  reachable and the graph has cycles. About half the houses have a second floor above the first,
  reached by a U-shaped staircase in a stairwell slot of the north band: the staircase is a
  `Door(kind="stairs")` joining the two hallways, with three viewpoints on it (middle of the lower
  flight, landing, middle of the upper flight) and a "stairs" object.
- Viewpoints. A grid inside every room (1.9-3.2 m apart, jittered), one viewpoint in every doorway
  and three on the stairs; camera positions z = floor x FLOOR_HEIGHT + CAMERA_HEIGHT (the stairs
  viewpoints in between). Navigable edges join viewpoints of the same room that see each other
  (<= `max_edge`, 3.5 m by default) and each doorway viewpoint to the near viewpoints of both rooms.
- Regions. Every viewpoint gets the type of its room ("kitchen", ...). A doorway viewpoint gets the
  type of the room the door belongs to, `door.rooms[0]`: the room that is *not* the hallway for a
  hallway door (so the doorway of a bedroom is "bedroom"), the back room for a back-room door (the
  doorway of an en-suite bathroom is "bathroom"), the west room for a door between band neighbours.
  Stairs viewpoints get "stairs" (a Matterport3D region category as well).
- View features. Each of the 36 views (heading (k % 12) x 30 deg clockwise from +y, elevation
  (k // 12 - 1) x 30 deg) gets a D-dim L2-normalised vector mixing fixed concept vectors: the room it
  looks into (its own room, or the room behind a door in that direction), the objects in its angular
  sector weighted by distance and size, floor / wall / ceiling by elevation, door and stairs cues, a
  per-house and a per-room appearance vector, and Gaussian noise. Concept vectors come from one
  global `CONCEPT_SEED` shared by all houses, so the semantics transfer to unseen houses.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from functools import lru_cache
from typing import Sequence

import numpy as np

from ..errors import WorldError
from .features import LazyScanFeatureStore
from .graph import NavGraph
from .panorama import N_VIEWS, view_angles
from .scene import CAMERA_HEIGHT, FLOOR_HEIGHT, Door, Room, Scene, SceneObject
from .toy2.houses import ViewpointInfo   # v1 doorways: `room` is the door's first room, door.rooms[0]

__all__ = [
    "ROOM_TYPES", "OBJECT_TYPES", "CONCEPTS", "CONCEPT_SEED", "DEFAULT_FEATURE_DIM", "OBJECT_SALIENCE",
    "ViewpointInfo", "ToyHouse", "generate_house", "house_from_scene", "concept_vectors",
    "compute_view_features", "ToyFeatureStore",
]

CONCEPT_SEED = 20230618
DEFAULT_FEATURE_DIM = 512
MAX_EDGE = 3.5

ROOM_TYPES = (
    "bedroom", "bathroom", "kitchen", "dining room", "living room", "hallway", "office", "laundry room",
    "closet", "storeroom", "garage", "entryway", "gym",
)

# object type -> (footprint w, footprint d, height, placement, salience)
# placement: "wall" (against a wall), "center" (free standing), "corner"
_OBJECTS: dict[str, tuple[float, float, float, str, float]] = {
    "bed": (1.6, 2.0, 0.6, "wall", 1.0),
    "nightstand": (0.5, 0.4, 0.6, "wall", 0.45),
    "wardrobe": (1.2, 0.6, 2.0, "wall", 0.8),
    "dresser": (1.2, 0.5, 0.9, "wall", 0.6),
    "lamp": (0.4, 0.4, 1.6, "corner", 0.45),
    "mirror": (0.8, 0.1, 1.0, "wall", 0.5),
    "plant": (0.5, 0.5, 1.0, "corner", 0.6),
    "rug": (2.0, 1.4, 0.02, "center", 0.4),
    "toilet": (0.5, 0.7, 0.8, "wall", 0.9),
    "sink": (0.7, 0.5, 0.9, "wall", 0.8),
    "bathtub": (1.7, 0.8, 0.6, "wall", 1.0),
    "shower": (0.9, 0.9, 2.1, "corner", 0.9),
    "towel rack": (0.7, 0.1, 1.2, "wall", 0.4),
    "fridge": (0.8, 0.7, 1.9, "wall", 1.0),
    "stove": (0.8, 0.6, 0.9, "wall", 0.9),
    "counter": (2.0, 0.6, 0.9, "wall", 0.8),
    "microwave": (0.5, 0.4, 0.3, "wall", 0.4),
    "dishwasher": (0.6, 0.6, 0.85, "wall", 0.5),
    "cabinet": (1.0, 0.5, 1.8, "wall", 0.6),
    "dining table": (1.8, 1.0, 0.75, "center", 1.0),
    "chairs": (1.8, 1.6, 0.9, "center", 0.6),
    "sideboard": (1.6, 0.5, 0.9, "wall", 0.6),
    "sofa": (2.2, 0.9, 0.85, "wall", 1.0),
    "armchair": (0.9, 0.9, 0.9, "corner", 0.7),
    "coffee table": (1.1, 0.6, 0.45, "center", 0.6),
    "tv": (1.3, 0.2, 0.8, "wall", 0.8),
    "fireplace": (1.5, 0.5, 1.2, "wall", 0.9),
    "bookshelf": (1.0, 0.4, 2.0, "wall", 0.8),
    "piano": (1.5, 0.6, 1.3, "wall", 0.9),
    "painting": (1.0, 0.05, 0.8, "wall", 0.5),
    "bench": (1.4, 0.5, 0.5, "wall", 0.6),
    "coat rack": (0.5, 0.5, 1.8, "corner", 0.5),
    "desk": (1.4, 0.7, 0.75, "wall", 1.0),
    "office chair": (0.6, 0.6, 1.1, "center", 0.5),
    "computer": (0.5, 0.3, 0.5, "wall", 0.6),
    "filing cabinet": (0.5, 0.6, 1.2, "wall", 0.5),
    "washing machine": (0.6, 0.6, 0.85, "wall", 1.0),
    "dryer": (0.6, 0.6, 0.85, "wall", 0.8),
    "ironing board": (1.3, 0.4, 0.9, "wall", 0.5),
    "laundry basket": (0.5, 0.4, 0.5, "corner", 0.4),
    "shelves": (1.4, 0.5, 2.0, "wall", 0.7),
    "boxes": (1.0, 0.8, 0.8, "corner", 0.6),
    "car": (1.9, 4.4, 1.5, "center", 1.0),
    "workbench": (1.8, 0.7, 0.95, "wall", 0.8),
    "bicycle": (1.7, 0.5, 1.0, "wall", 0.7),
    "treadmill": (0.8, 1.8, 1.4, "wall", 1.0),
    "exercise bike": (0.6, 1.2, 1.2, "center", 0.8),
    "weights": (1.0, 0.6, 0.6, "corner", 0.6),
    "front door": (1.0, 0.1, 2.1, "wall", 0.9),
    "stairs": (2.4, 4.0, 3.0, "center", 1.0),
    "railing": (2.4, 0.1, 1.0, "wall", 0.6),
}
OBJECT_TYPES = tuple(_OBJECTS)
OBJECT_SALIENCE = {k: v[4] for k, v in _OBJECTS.items()}

_EXTRA_CONCEPTS = ("floor", "wall", "ceiling", "door", "opening")
CONCEPTS = ROOM_TYPES + tuple(o for o in OBJECT_TYPES) + _EXTRA_CONCEPTS
_CONCEPT_INDEX = {c: i for i, c in enumerate(CONCEPTS)}
# "stairs" is both an object type and the region label of stairs viewpoints; its concept is the object's

# room type -> list of (object type, probability, max count); probability 1 = always present
_FURNITURE: dict[str, list[tuple[str, float, int]]] = {
    "bedroom": [("bed", 1, 1), ("nightstand", 0.8, 2), ("wardrobe", 0.7, 1), ("dresser", 0.4, 1),
                ("lamp", 0.5, 1), ("mirror", 0.3, 1), ("plant", 0.3, 1), ("rug", 0.3, 1), ("painting", 0.3, 1)],
    "bathroom": [("toilet", 1, 1), ("sink", 1, 1), ("bathtub", 0.55, 1), ("shower", 0.5, 1), ("mirror", 0.7, 1),
                 ("towel rack", 0.5, 1), ("plant", 0.15, 1)],
    "kitchen": [("fridge", 1, 1), ("stove", 1, 1), ("counter", 1, 1), ("sink", 0.8, 1), ("microwave", 0.5, 1),
                ("dishwasher", 0.5, 1), ("cabinet", 0.6, 1), ("plant", 0.2, 1)],
    "dining room": [("dining table", 1, 1), ("chairs", 1, 1), ("sideboard", 0.5, 1), ("painting", 0.5, 1),
                    ("plant", 0.4, 1), ("lamp", 0.2, 1)],
    "living room": [("sofa", 1, 1), ("coffee table", 0.8, 1), ("tv", 0.8, 1), ("armchair", 0.6, 2),
                    ("fireplace", 0.4, 1), ("bookshelf", 0.4, 1), ("piano", 0.2, 1), ("plant", 0.5, 1),
                    ("lamp", 0.5, 1), ("rug", 0.4, 1), ("painting", 0.4, 1)],
    "hallway": [("plant", 0.5, 1), ("painting", 0.5, 1), ("bench", 0.3, 1), ("coat rack", 0.2, 1),
                ("lamp", 0.2, 1)],
    "office": [("desk", 1, 1), ("office chair", 0.9, 1), ("computer", 0.8, 1), ("bookshelf", 0.7, 1),
               ("filing cabinet", 0.5, 1), ("lamp", 0.4, 1), ("plant", 0.3, 1)],
    "laundry room": [("washing machine", 1, 1), ("dryer", 0.8, 1), ("sink", 0.4, 1), ("ironing board", 0.5, 1),
                     ("laundry basket", 0.6, 1), ("shelves", 0.4, 1)],
    "closet": [("shelves", 1, 1), ("laundry basket", 0.3, 1), ("boxes", 0.3, 1)],
    "storeroom": [("shelves", 1, 1), ("boxes", 0.9, 2), ("cabinet", 0.4, 1), ("bicycle", 0.2, 1)],
    "garage": [("car", 1, 1), ("workbench", 0.8, 1), ("shelves", 0.6, 1), ("bicycle", 0.5, 1),
               ("boxes", 0.5, 1)],
    "entryway": [("front door", 1, 1), ("coat rack", 0.7, 1), ("bench", 0.5, 1), ("mirror", 0.4, 1),
                 ("plant", 0.5, 1)],
    "gym": [("treadmill", 1, 1), ("exercise bike", 0.7, 1), ("weights", 0.8, 1), ("mirror", 0.6, 1)],
}

# width range along the hallway (m) of a band slot of each room type
_SLOT_WIDTH = {
    "bedroom": (3.2, 4.6), "bathroom": (2.2, 3.0), "kitchen": (3.4, 4.8), "dining room": (3.2, 4.6),
    "living room": (4.4, 6.0), "office": (2.8, 3.8), "laundry room": (2.2, 2.9), "closet": (1.6, 2.2),
    "storeroom": (1.8, 2.6), "garage": (3.4, 5.0), "entryway": (2.6, 3.4), "gym": (3.2, 4.2),
}
_BACK_DEPTH = {"closet": (1.6, 2.0), "bathroom": (2.0, 2.6), "storeroom": (1.6, 2.2), "laundry room": (2.0, 2.4)}
_OPENING_PAIRS = {frozenset(("kitchen", "dining room")), frozenset(("dining room", "living room")),
                  frozenset(("kitchen", "living room"))}
_OPEN_TO_HALL = {"kitchen", "dining room", "living room", "entryway"}
STAIRWELL_WIDTH = 2.4


# --------------------------------------------------------------------------------------------- data
@dataclass
class ToyHouse:
    """One toy house: geometry (`scene`), navigation graph, regions and per-viewpoint information.

    View features are computed on first use of `features()` and cached on the house.
    """

    scan: str
    seed: int
    scene: Scene
    graph: NavGraph
    regions: dict[str, str]
    info: dict[str, ViewpointInfo]
    feature_dim: int = DEFAULT_FEATURE_DIM
    concept_seed: int = CONCEPT_SEED
    _features: dict | None = field(default=None, repr=False)

    @property
    def n_floors(self) -> int:
        return len(self.scene.floors)

    @property
    def viewpoints(self) -> list[str]:
        return self.graph.viewpoints

    def room_of(self, viewpoint: str) -> Room:
        return self.scene.room(self.info[viewpoint].room)

    def feature_array(self, dim: int | None = None, concept_seed: int | None = None) -> np.ndarray:
        """(N, 36, D) float32 features, in the order of `graph.viewpoints`."""
        dim = self.feature_dim if dim is None else dim
        concept_seed = self.concept_seed if concept_seed is None else concept_seed
        key = (dim, concept_seed)
        if self._features is None:
            self._features = {}
        if key not in self._features:
            self._features[key] = compute_view_features(self, dim=dim, concept_seed=concept_seed)
        return self._features[key]

    def features(self, dim: int | None = None, concept_seed: int | None = None) -> dict[str, np.ndarray]:
        """{viewpoint: (36, D) float32} view features."""
        arr = self.feature_array(dim, concept_seed)
        return dict(zip(self.graph.viewpoints, arr))

    def drop_features(self) -> None:
        self._features = None


# ------------------------------------------------------------------------------------- floor plans
class _Plan:
    """Mutable floor-plan builder."""

    def __init__(self, scan: str) -> None:
        self.scan = scan
        self.rooms: list[Room] = []
        self.doors: list[Door] = []
        self.objects: list[SceneObject] = []
        self.stairs: list[dict] = []   # stairwell descriptions (internal)

    def add_room(self, type_: str, floor: int, x0: float, y0: float, x1: float, y1: float) -> Room:
        r = Room(id=f"r{len(self.rooms):02d}", type=type_, floor=floor,
                 x0=round(x0, 3), y0=round(y0, 3), x1=round(x1, 3), y1=round(y1, 3))
        self.rooms.append(r)
        return r

    def add_door(self, a: Room, b: Room, pos: tuple[float, float, float], width: float, kind: str) -> Door:
        d = Door(id=f"d{len(self.doors):02d}", rooms=(a.id, b.id),
                 position=tuple(round(float(v), 3) for v in pos), width=round(width, 3), kind=kind)
        self.doors.append(d)
        return d


def _shared_wall(a: Room, b: Room, tol: float = 1e-6):
    """The wall segment shared by two rooms on the same floor: ("x"|"y", coordinate, lo, hi) or None.

    "y" means a wall at constant y (a horizontal wall in the plan), spanning x in [lo, hi].
    """
    if a.floor != b.floor:
        return None
    for ya, yb in ((a.y1, b.y0), (a.y0, b.y1)):
        if abs(ya - yb) < tol:
            lo, hi = max(a.x0, b.x0), min(a.x1, b.x1)
            if hi - lo > 0.5:
                return ("y", ya, lo, hi)
    for xa, xb in ((a.x1, b.x0), (a.x0, b.x1)):
        if abs(xa - xb) < tol:
            lo, hi = max(a.y0, b.y0), min(a.y1, b.y1)
            if hi - lo > 0.5:
                return ("x", xa, lo, hi)
    return None


def _connect(plan: _Plan, rng: np.random.Generator, owner: Room, other: Room, kind: str,
             width: float | None = None) -> Door | None:
    wall = _shared_wall(owner, other)
    if wall is None:
        return None
    axis, c, lo, hi = wall
    if width is None:
        width = 0.9 if kind == "door" else float(rng.uniform(1.4, 2.2))
    width = min(width, hi - lo - 0.2)
    margin = width / 2 + 0.35
    if hi - lo <= 2 * margin:
        t = (lo + hi) / 2
    else:
        t = float(rng.uniform(lo + margin, hi - margin))
    z = owner.floor * FLOOR_HEIGHT
    pos = (t, c, z) if axis == "y" else (c, t, z)
    return plan.add_door(owner, other, pos, width, kind)


def _widths(rng: np.random.Generator, types: Sequence[str]) -> list[float]:
    return [float(rng.uniform(*_SLOT_WIDTH[t])) if t != "stairwell" else STAIRWELL_WIDTH for t in types]


def _fit(widths: list[float], types: Sequence[str], length: float) -> list[float]:
    """Scale the non-stairwell widths so that they sum to `length`."""
    fixed = sum(w for w, t in zip(widths, types) if t == "stairwell")
    free = sum(w for w, t in zip(widths, types) if t != "stairwell")
    if free <= 0:
        return widths
    k = (length - fixed) / free
    return [w if t == "stairwell" else w * k for w, t in zip(widths, types)]


def _fill_types(rng: np.random.Generator, length: float, pool: Sequence[str]) -> list[str]:
    """Room types whose mean slot widths fill about `length` metres, drawn from `pool` in order, then
    from fillers."""
    out: list[str] = []
    total = 0.0
    fillers = ["closet", "storeroom", "bathroom", "office"]
    items = list(pool)
    while length - total > 1.4:
        if items:
            t = items.pop(0)
        else:
            gap = length - total
            t = "closet" if gap < 2.4 else ("bathroom" if gap < 3.2 else fillers[int(rng.integers(len(fillers)))])
        out.append(t)
        total += sum(_SLOT_WIDTH[t]) / 2
    return out


def _band_layout(rng: np.random.Generator, rooms: list[str]) -> tuple[list[str], list[str]]:
    """Split a list of room types into north and south band sequences, keeping kitchen and dining
    room neighbours."""
    units: list[list[str]] = []
    rest = list(rooms)
    if "kitchen" in rest and "dining room" in rest:
        rest.remove("kitchen")
        rest.remove("dining room")
        units.append(["dining room", "kitchen"] if rng.random() < 0.5 else ["kitchen", "dining room"])
    units.extend([t] for t in rest)
    order = rng.permutation(len(units))
    north: list[str] = []
    south: list[str] = []
    wn = ws = 0.0
    for i in order:
        u = units[int(i)]
        w = sum(sum(_SLOT_WIDTH[t]) / 2 for t in u)
        if wn <= ws:
            north.extend(u)
            wn += w
        else:
            south.extend(u)
            ws += w
    return north, south


def _uniform(rng: np.random.Generator, lo: float, hi: float) -> float:
    return float(rng.uniform(lo, hi)) if hi > lo else (lo + hi) / 2


def _furnish(plan: _Plan, rng: np.random.Generator, room: Room, avoid: list[tuple[float, float]]) -> None:
    """Place the typical objects of `room` along its walls / in its middle, clear of doors."""
    placed: list[tuple[float, float, float, float]] = []   # footprints x0, y0, x1, y1
    z0 = room.floor * FLOOR_HEIGHT
    for obj, p, max_n in _FURNITURE.get(room.type, []):
        n = 1 if p >= 1 else int(rng.random() < p)
        if n and max_n > 1 and rng.random() < 0.4:
            n = max_n
        for _ in range(n):
            w, d, h, placement, _sal = _OBJECTS[obj]
            spot = None
            for _attempt in range(24):
                if placement == "center":
                    fw, fd = (w, d) if rng.random() < 0.5 else (d, w)
                    if fw > room.x1 - room.x0 - 0.4 or fd > room.y1 - room.y0 - 0.4:
                        fw, fd = min(fw, room.x1 - room.x0 - 0.4), min(fd, room.y1 - room.y0 - 0.4)
                    fw, fd = max(fw, 0.2), max(fd, 0.2)
                    cx = _uniform(rng, room.x0 + fw / 2 + 0.2, room.x1 - fw / 2 - 0.2)
                    cy = _uniform(rng, room.y0 + fd / 2 + 0.2, room.y1 - fd / 2 - 0.2)
                else:
                    side = int(rng.integers(4))
                    along = (room.x1 - room.x0) if side < 2 else (room.y1 - room.y0)
                    if placement == "corner":
                        t = 0.35 if rng.random() < 0.5 else along - 0.35
                    else:
                        half = min(w, along - 0.2) / 2
                        t = float(rng.uniform(half + 0.1, along - half - 0.1)) if along > 2 * half + 0.2 else along / 2
                    fw, fd = (min(w, along), d) if side < 2 else (d, min(w, along))
                    if side == 0:      # south wall
                        cx, cy = room.x0 + t, room.y0 + fd / 2 + 0.02
                    elif side == 1:    # north wall
                        cx, cy = room.x0 + t, room.y1 - fd / 2 - 0.02
                    elif side == 2:    # west wall
                        cx, cy = room.x0 + fw / 2 + 0.02, room.y0 + t
                    else:              # east wall
                        cx, cy = room.x1 - fw / 2 - 0.02, room.y0 + t
                fp = (cx - fw / 2, cy - fd / 2, cx + fw / 2, cy + fd / 2)
                if any(fp[0] - 0.1 < q[2] and q[0] < fp[2] + 0.1 and fp[1] - 0.1 < q[3] and q[1] < fp[3] + 0.1
                       for q in placed) and obj not in ("rug", "chairs"):
                    continue
                if _attempt >= 16 and p >= 1:    # a room's signature object is always placed
                    spot = (cx, cy, fw, fd)
                    break
                clear = 0.4
                if any(fp[0] - clear < ax < fp[2] + clear and fp[1] - clear < ay < fp[3] + clear
                                 for ax, ay in avoid):
                    continue
                spot = (cx, cy, fw, fd)
                break
            if spot is None:
                continue
            cx, cy, fw, fd = spot
            if obj not in ("rug", "chairs"):
                placed.append((cx - fw / 2, cy - fd / 2, cx + fw / 2, cy + fd / 2))
            zc = z0 + (1.5 if obj in ("painting", "mirror") else h / 2)
            plan.objects.append(SceneObject(
                id=f"o{len(plan.objects):03d}", type=obj, room=room.id,
                position=(round(cx, 3), round(cy, 3), round(zc, 3)),
                size=(round(fw, 3), round(fd, 3), round(h, 3))))


def _floor_program(rng: np.random.Generator, two_floors: bool) -> tuple[list[str], list[str], dict]:
    """Room types of the ground floor (band rooms), of the upper floor, and the end-room choices."""
    ground = ["kitchen"]
    upper: list[str] = []
    ends: dict[str, str | None] = {"west": None, "east": None}
    if rng.random() < 0.8:
        ground.append("dining room")
    if rng.random() < 0.55:
        ends["west"] = "living room"
    else:
        ground.append("living room")
    r = rng.random()
    if r < 0.35:
        ends["east"] = "garage"
    elif r < 0.6:
        ends["east"] = "entryway"
    elif r < 0.75:
        ground.append("entryway")
    n_bed = int(rng.integers(2, 4))
    if two_floors:
        ground.append("bathroom")
        upper.extend(["bedroom"] * (n_bed + int(rng.random() < 0.4)))
        upper.extend(["bathroom"] * (1 + int(rng.random() < 0.4)))
        if rng.random() < 0.5:
            upper.append("office" if rng.random() < 0.7 else "gym")
        if rng.random() < 0.4:
            upper.append("closet")
        if rng.random() < 0.5:
            ground.append("office")
        if rng.random() < 0.5:
            ground.append("laundry room")
        if rng.random() < 0.25:
            ground.append("storeroom")
    else:
        ground.extend(["bedroom"] * n_bed)
        ground.extend(["bathroom"] * (1 + int(rng.random() < 0.35)))
        for t, p in (("office", 0.5), ("laundry room", 0.4), ("gym", 0.12), ("storeroom", 0.2), ("closet", 0.3)):
            if rng.random() < p:
                ground.append(t)
    return ground, upper, ends


def _band_rooms(plan: _Plan, rng: np.random.Generator, floor: int, types: list[str], widths: list[float],
                y0: float, y1: float, north: bool, hall: Room, x_start: float = 0.0) -> list[Room | None]:
    """Create the rooms of one band, with back rooms and doors onto the hallway."""
    out: list[Room | None] = []
    x = x_start
    for t, w in zip(types, widths):
        if t == "stairwell":
            out.append(None)
            x += w
            continue
        depth = y1 - y0
        back = None
        if t == "bedroom" and depth >= 4.4 and rng.random() < 0.45:
            back = "closet" if rng.random() < 0.55 else "bathroom"
        elif t == "kitchen" and depth >= 4.4 and rng.random() < 0.3:
            back = "storeroom" if rng.random() < 0.5 else "laundry room"
        elif t == "garage" and depth >= 4.4 and rng.random() < 0.4:
            back = "storeroom"
        if back is not None:
            bd = float(rng.uniform(*_BACK_DEPTH[back]))
            if north:
                front = plan.add_room(t, floor, x, y0, x + w, y1 - bd)
                br = plan.add_room(back, floor, x, y1 - bd, x + w, y1)
            else:
                front = plan.add_room(t, floor, x, y0 + bd, x + w, y1)
                br = plan.add_room(back, floor, x, y0, x + w, y0 + bd)
            _connect(plan, rng, br, front, "door")
        else:
            front = plan.add_room(t, floor, x, y0, x + w, y1)
        kind = "opening" if (t in _OPEN_TO_HALL and rng.random() < 0.6) else "door"
        _connect(plan, rng, front, hall, kind)
        out.append(front)
        x += w
    return out


def _neighbour_doors(plan: _Plan, rng: np.random.Generator, band: list[Room | None]) -> None:
    for a, b in zip(band[:-1], band[1:]):
        if a is None or b is None:
            continue
        pair = frozenset((a.type, b.type))
        if pair in _OPENING_PAIRS:
            _connect(plan, rng, a, b, "opening")
        elif a.type == "bedroom" and b.type == "bathroom" or a.type == "bathroom" and b.type == "bedroom":
            if rng.random() < 0.3:
                _connect(plan, rng, a, b, "door")
        elif rng.random() < 0.08 and "garage" not in pair:
            _connect(plan, rng, a, b, "door")


def _generate_plan(scan: str, rng: np.random.Generator, n_floors: int | None) -> _Plan:
    plan = _Plan(scan)
    two = (rng.random() < 0.5) if n_floors is None else n_floors >= 2
    ground, upper, ends = _floor_program(rng, two)
    wc = float(rng.uniform(1.6, 2.2))
    dn = float(rng.uniform(4.0, 5.6))
    ds = float(rng.uniform(4.0, 5.6))
    north, south = _band_layout(rng, ground)
    if two:
        pos = int(rng.integers(0, len(north) + 1))
        north.insert(pos, "stairwell")
    wn, ws = _widths(rng, north), _widths(rng, south)
    length = max(sum(wn), sum(ws))
    # pad the shorter band with fillers when the gap is large, then scale both to the same length
    for types, widths in ((north, wn), (south, ws)):
        gap = length - sum(widths)
        if gap > 2.0:
            extra = _fill_types(rng, gap, [])
            types.extend(extra)
            widths.extend(_widths(rng, extra))
    length = max(sum(wn), sum(ws))
    wn, ws = _fit(wn, north, length), _fit(ws, south, length)

    # ground floor
    hall0 = plan.add_room("hallway", 0, 0.0, 0.0, length, wc)
    nb = _band_rooms(plan, rng, 0, north, wn, wc, wc + dn, True, hall0)
    sb = _band_rooms(plan, rng, 0, south, ws, -ds, 0.0, False, hall0)
    _neighbour_doors(plan, rng, nb)
    _neighbour_doors(plan, rng, sb)
    if ends["west"]:
        width = float(rng.uniform(4.2, 6.0))
        span = rng.random()
        y0, y1 = (-ds, wc + dn) if span < 0.5 else ((0.0, wc + dn) if span < 0.75 else (-ds, wc))
        west = plan.add_room(ends["west"], 0, -width, y0, 0.0, y1)
        _connect(plan, rng, west, hall0, "opening", width=min(wc - 0.2, 1.6))
        for band in (nb, sb):
            first = band[0] if band else None
            if first is not None and frozenset((first.type, west.type)) in _OPENING_PAIRS:
                _connect(plan, rng, west, first, "opening")
    if ends["east"]:
        width = float(rng.uniform(*_SLOT_WIDTH[ends["east"]])) + (1.0 if ends["east"] == "garage" else 0.0)
        y0, y1 = (-ds, wc) if rng.random() < 0.5 else (0.0, wc + dn)
        east = plan.add_room(ends["east"], 0, length, y0, length + width, y1)
        _connect(plan, rng, east, hall0, "door", width=min(wc - 0.2, 1.0))

    if two:
        i = north.index("stairwell")
        sx0 = sum(wn[:i])
        hall1 = plan.add_room("hallway", 1, 0.0, 0.0, length, wc)
        # upper floor: fill the north band around the stairwell and the whole south band
        left, right = sx0, length - sx0 - STAIRWELL_WIDTH
        pool = list(upper)
        rng.shuffle(pool)
        segs = {}
        for name, seg in (("left", left), ("right", right), ("south", length)):
            if seg < 1.4:
                segs[name] = []
                continue
            take: list[str] = []
            tot = 0.0
            while pool and tot + sum(_SLOT_WIDTH[pool[0]]) / 2 <= seg + 1.0:
                t = pool.pop(0)
                take.append(t)
                tot += sum(_SLOT_WIDTH[t]) / 2
            take += _fill_types(rng, seg - tot, [])
            if not take:
                take = ["closet"]
            segs[name] = take
        ub: dict[str, list[Room | None]] = {}
        for name, (x_start, seg, y0, y1, is_north) in {
            "left": (0.0, left, wc, wc + dn, True), "right": (sx0 + STAIRWELL_WIDTH, right, wc, wc + dn, True),
            "south": (0.0, length, -ds, 0.0, False),
        }.items():
            types = segs[name]
            if not types:
                ub[name] = []
                continue
            widths = _fit(_widths(rng, types), types, seg)
            ub[name] = _band_rooms(plan, rng, 1, types, widths, y0, y1, is_north, hall1, x_start=x_start)
            _neighbour_doors(plan, rng, ub[name])
        plan.stairs.append({"x0": sx0, "x1": sx0 + STAIRWELL_WIDTH, "y0": wc, "y1": wc + dn,
                            "lower": hall0, "upper": hall1})
        door = plan.add_door(hall0, hall1, (sx0 + STAIRWELL_WIDTH / 2, wc + dn / 2, FLOOR_HEIGHT / 2),
                             STAIRWELL_WIDTH, "stairs")
        plan.stairs[-1]["door"] = door
        plan.objects.append(SceneObject(
            id=f"o{len(plan.objects):03d}", type="stairs", room=hall0.id,
            position=(round(sx0 + STAIRWELL_WIDTH / 2, 3), round(wc + dn / 2, 3), FLOOR_HEIGHT / 2),
            size=(STAIRWELL_WIDTH, round(dn, 3), FLOOR_HEIGHT)))
        plan.objects.append(SceneObject(
            id=f"o{len(plan.objects):03d}", type="railing", room=hall1.id,
            position=(round(sx0 + STAIRWELL_WIDTH / 2, 3), round(wc - 0.05, 3), FLOOR_HEIGHT + 0.5),
            size=(STAIRWELL_WIDTH, 0.1, 1.0)))
    return plan


# ------------------------------------------------------------------------------ viewpoints, graph
def _grid(lo: float, hi: float, spacing: float = 2.4) -> list[float]:
    n = max(1, int(round((hi - lo) / spacing)))
    step = (hi - lo) / n
    return [lo + (i + 0.5) * step for i in range(n)]


def _stairs_from_scene(scene: Scene) -> list[dict]:
    out = []
    for d in scene.doors:
        if d.kind != "stairs":
            continue
        a, b = scene.room(d.rooms[0]), scene.room(d.rooms[1])
        lower, upper = (a, b) if a.floor < b.floor else (b, a)
        x, y, _ = d.position
        # the stairwell touches the lower hallway's wall nearest to the door position
        depth = 2 * min(abs(y - lower.y1), abs(y - lower.y0))
        if abs(y - lower.y1) <= abs(y - lower.y0):
            y0, y1 = lower.y1, lower.y1 + depth
        else:
            y0, y1 = lower.y0 - depth, lower.y0
        out.append({"x0": x - d.width / 2, "x1": x + d.width / 2, "y0": y0, "y1": y1,
                    "lower": lower, "upper": upper, "door": d})
    return out


def house_from_scene(scan: str, scene: Scene, seed: int = 0, max_edge: float = MAX_EDGE,
                     jitter: float = 0.15, source: str | None = None,
                     feature_dim: int = DEFAULT_FEATURE_DIM, concept_seed: int = CONCEPT_SEED) -> ToyHouse:
    """Place viewpoints and navigable edges in a given floor plan (rooms, doors, objects).

    Used by `generate_house`; also builds hand-made houses for tests and teaching.
    """
    rng = np.random.default_rng([seed, 1])
    positions: dict[str, tuple[float, float, float]] = {}
    info: dict[str, ViewpointInfo] = {}
    by_room: dict[str, list[str]] = {r.id: [] for r in scene.rooms}
    rooms = {r.id: r for r in scene.rooms}

    def add(pos, vinfo: ViewpointInfo) -> str:
        vp = f"v{len(positions):03d}"
        positions[vp] = tuple(round(float(c), 3) for c in pos)
        info[vp] = vinfo
        return vp

    for r in scene.rooms:
        z = r.floor * FLOOR_HEIGHT + CAMERA_HEIGHT
        long_x = (r.x1 - r.x0) >= (r.y1 - r.y0)
        for gx in _grid(r.x0, r.x1):
            for gy in _grid(r.y0, r.y1):
                jx, jy = rng.uniform(-jitter, jitter, size=2)
                if r.type == "hallway":   # on the centre line across the corridor
                    jx, jy = (jx, 0.0) if long_x else (0.0, jy)
                vp = add((gx + jx, gy + jy, z), ViewpointInfo("room", r.id, (r.id,), r.floor))
                by_room[r.id].append(vp)
    door_vps: dict[str, str] = {}
    for d in scene.doors:
        if d.kind == "stairs":
            continue
        x, y, z = d.position
        owner = rooms[d.rooms[0]]
        door_vps[d.id] = add((x, y, z + CAMERA_HEIGHT),
                             ViewpointInfo("door", owner.id, tuple(d.rooms), owner.floor, d.id))
    # keep room viewpoints at least ~1.1 m from the doorway viewpoints of their room
    for d in scene.doors:
        if d.kind == "stairs":
            continue
        dp = np.asarray(positions[door_vps[d.id]][:2])
        for rid in d.rooms:
            r = rooms[rid]
            for vp in by_room[rid]:
                p = np.asarray(positions[vp][:2])
                off = p - dp
                dd = float(np.linalg.norm(off))
                if dd >= 1.1:
                    continue
                u = off / dd if dd > 1e-6 else np.array([r.center[0], r.center[1]]) - dp
                u = u / max(float(np.linalg.norm(u)), 1e-9)
                q = dp + u * 1.1
                m = min(0.45, (r.x1 - r.x0) / 2, (r.y1 - r.y0) / 2)
                q = (min(max(q[0], r.x0 + m), r.x1 - m), min(max(q[1], r.y0 + m), r.y1 - m))
                positions[vp] = (round(float(q[0]), 3), round(float(q[1]), 3), positions[vp][2])
    stairs = _stairs_from_scene(scene)
    stair_vps: list[tuple[dict, list[str]]] = []
    for st in stairs:
        lower, upper, d = st["lower"], st["upper"], st["door"]
        x0, x1, y0, y1 = st["x0"], st["x1"], st["y0"], st["y1"]
        inward = 1.0 if y0 >= lower.y1 - 1e-6 else -1.0       # direction away from the hallway
        wall = y0 if inward > 0 else y1
        far = y1 if inward > 0 else y0
        run = abs(far - wall) - 1.2
        zf = lower.floor * FLOOR_HEIGHT
        xa, xb = x0 + (x1 - x0) / 4, x1 - (x1 - x0) / 4
        pts = [(xa, wall + inward * run / 2, zf + FLOOR_HEIGHT / 4 + CAMERA_HEIGHT),
               ((x0 + x1) / 2, far - inward * 0.6, zf + FLOOR_HEIGHT / 2 + CAMERA_HEIGHT),
               (xb, wall + inward * run / 2, zf + 3 * FLOOR_HEIGHT / 4 + CAMERA_HEIGHT)]
        vps = [add(p, ViewpointInfo("stairs", lower.id, (lower.id, upper.id), lower.floor, d.id)) for p in pts]
        stair_vps.append((st, vps))

    pos_arr = {vp: np.asarray(p) for vp, p in positions.items()}

    def dist(a: str, b: str) -> float:
        return float(np.linalg.norm(pos_arr[a] - pos_arr[b]))

    edges: list[tuple[str, str]] = []
    for rid, vps in by_room.items():
        for i, a in enumerate(vps):
            for b in vps[i + 1:]:
                if dist(a, b) <= max_edge:
                    edges.append((a, b))
        # keep the room connected even where its grid is sparse
        if len(vps) > 1:
            comp = {vps[0]}
            while len(comp) < len(vps):
                a, b = min(((a, b) for a in comp for b in vps if b not in comp), key=lambda ab: dist(*ab))
                edges.append((a, b))
                comp.add(b)

    def link_near(vp: str, candidates: list[str], k_min: int = 1) -> None:
        if not candidates:
            return
        ds = sorted(candidates, key=lambda c: dist(vp, c))
        for i, c in enumerate(ds):
            if i < k_min or dist(vp, c) <= max_edge:
                edges.append((vp, c))

    for d in scene.doors:
        if d.kind == "stairs":
            continue
        vp = door_vps[d.id]
        for rid in d.rooms:
            link_near(vp, by_room[rid])
        if d.kind == "opening":   # viewpoints on both sides of a wide opening see each other
            ra, rb = d.rooms
            for a in by_room[ra]:
                for b in by_room[rb]:
                    if dist(a, b) <= max_edge and dist(a, vp) <= max_edge and dist(b, vp) <= max_edge:
                        edges.append((a, b))
    for st, (a, b, c) in stair_vps:
        edges.extend([(a, b), (b, c)])
        link_near(a, by_room[st["lower"].id])
        link_near(c, by_room[st["upper"].id])

    heights = {vp: CAMERA_HEIGHT for vp in positions}
    graph = NavGraph(scan, positions, edges, source=source or scan, heights=heights)
    regions = {}
    for vp, vi in info.items():
        regions[vp] = "stairs" if vi.kind == "stairs" else rooms[vi.room].type
    return ToyHouse(scan=scan, seed=seed, scene=scene, graph=graph, regions=regions, info=info,
                    feature_dim=feature_dim, concept_seed=concept_seed)


def generate_house(scan: str, seed: int, n_floors: int | None = None, max_edge: float = MAX_EDGE,
                   source: str | None = None, feature_dim: int = DEFAULT_FEATURE_DIM,
                   concept_seed: int = CONCEPT_SEED) -> ToyHouse:
    """Generate the toy house `scan` from `seed` (deterministic).

    `n_floors` forces one or two floors (default: two with probability 1/2). Features are computed
    lazily by `house.features()` / `house.feature_array()`.
    """
    if "_" in scan:
        raise WorldError(f"toy scan id {scan!r} must not contain '_' (feature keys are '{{scan}}_{{viewpoint}}')")
    rng = np.random.default_rng([int(seed), 0])
    plan = _generate_plan(scan, rng, n_floors)
    # furnish after viewpoints are known so that objects stay clear of doorways and viewpoints
    scene = Scene(scan=scan, rooms=plan.rooms, doors=plan.doors, objects=[])
    bare = house_from_scene(scan, scene, seed=seed, max_edge=max_edge, source=source)
    vp_xy: dict[str, list[tuple[float, float]]] = {r.id: [] for r in plan.rooms}
    for vp, vi in bare.info.items():
        p = bare.graph.position(vp)
        for rid in vi.rooms:
            vp_xy[rid].append((float(p[0]), float(p[1])))
    stairs_objects = list(plan.objects)
    plan.objects = []
    for r in plan.rooms:
        _furnish(plan, rng, r, vp_xy[r.id])
    objects = plan.objects + stairs_objects
    objects = [SceneObject(id=f"o{i:03d}", type=o.type, room=o.room, position=o.position, size=o.size)
               for i, o in enumerate(objects)]
    scene.objects = objects
    bare.feature_dim = feature_dim
    bare.concept_seed = concept_seed
    return bare


# --------------------------------------------------------------------------------------- features
@lru_cache(maxsize=8)
def concept_vectors(dim: int = DEFAULT_FEATURE_DIM, seed: int = CONCEPT_SEED) -> np.ndarray:
    """(len(CONCEPTS), dim) unit vectors, one per concept, fixed by `seed` (shared by all houses)."""
    rng = np.random.default_rng([int(seed), int(dim)])
    v = rng.standard_normal((len(CONCEPTS), dim))
    v /= np.linalg.norm(v, axis=1, keepdims=True)
    v.setflags(write=False)
    return v


def concept_vector(name: str, dim: int = DEFAULT_FEATURE_DIM, seed: int = CONCEPT_SEED) -> np.ndarray:
    try:
        return concept_vectors(dim, seed)[_CONCEPT_INDEX[name]]
    except KeyError:
        raise WorldError(f"no toy concept {name!r}") from None


_HALF_VIEW = math.radians(15.0)
_DEG10 = math.radians(10.0)


def _wrap(a: np.ndarray) -> np.ndarray:
    return (a + np.pi) % (2 * np.pi) - np.pi


def _portals(house: ToyHouse) -> dict[str, list[tuple]]:
    """Per room: openings it can see through: (x, y, width, normal (nx, ny) out of the room, what
    lies behind (concept names with weights), cue concept, other room id or None)."""
    rooms = {r.id: r for r in house.scene.rooms}
    out: dict[str, list[tuple]] = {r.id: [] for r in house.scene.rooms}
    for d in house.scene.doors:
        x, y, _ = d.position
        if d.kind == "stairs":
            for rid in d.rooms:
                r = rooms[rid]
                wy = r.y1 if abs(y - r.y1) <= abs(y - r.y0) else r.y0
                ny = 1.0 if wy == r.y1 else -1.0
                out[rid].append((x, wy, d.width, (0.0, ny), (("stairs", 1.0),), "stairs", None))
            continue
        for rid, oid in ((d.rooms[0], d.rooms[1]), (d.rooms[1], d.rooms[0])):
            r, o = rooms[rid], rooms[oid]
            oc = o.center
            n = (0.0, 1.0 if oc[1] > y else -1.0) if abs(y - r.y0) < 1e-3 or abs(y - r.y1) < 1e-3 \
                else (1.0 if oc[0] > x else -1.0, 0.0)
            out[rid].append((x, y, d.width, n, ((o.type, 1.0),), d.kind, oid))
    return out


def compute_view_features(house: ToyHouse, dim: int = DEFAULT_FEATURE_DIM, concept_seed: int = CONCEPT_SEED,
                          noise: float = 0.3, house_style: float = 0.35, room_style: float = 0.2) -> np.ndarray:
    """(N, 36, dim) float32 L2-normalised view features of every viewpoint of `house`.

    Mixing weights per view over the concept vectors (room types, objects, floor / wall / ceiling,
    door, opening, stairs), plus a per-house appearance vector, a per-room appearance vector and noise.
    """
    C = concept_vectors(dim, concept_seed)
    ci = _CONCEPT_INDEX
    heads, elevs = view_angles()                     # (36,)
    vps = house.graph.viewpoints
    n = len(vps)
    W = np.zeros((n, N_VIEWS, len(CONCEPTS)))
    rooms = {r.id: r for r in house.scene.rooms}
    room_ids = [r.id for r in house.scene.rooms]
    room_idx = {rid: i for i, rid in enumerate(room_ids)}
    R = np.zeros((n, N_VIEWS, len(room_ids)))        # weights of per-room appearance vectors
    portals = _portals(house)
    objs_by_room: dict[str, list[SceneObject]] = {rid: [] for rid in rooms}
    for o in house.scene.objects:
        objs_by_room[o.room].append(o)
    obj_arrays = {}
    for rid, objs in objs_by_room.items():
        if objs:
            obj_arrays[rid] = (
                np.array([o.position for o in objs], dtype=float),
                np.array([max(o.size[0], o.size[1]) for o in objs]),
                np.array([o.size[2] for o in objs]),
                np.array([OBJECT_SALIENCE[o.type] for o in objs]),
                np.array([ci[o.type] for o in objs]),
            )
    elev_level = np.round(elevs / math.radians(30)).astype(int) + 1
    W[:, elev_level == 0, ci["floor"]] += 0.45
    W[:, elev_level == 1, ci["wall"]] += 0.3
    W[:, elev_level == 2, ci["ceiling"]] += 0.45
    portal_elev = np.array([0.7, 1.0, 0.35])[elev_level]
    dirs = np.stack([np.sin(heads), np.cos(heads)], axis=1)  # (36, 2)

    def objects_seen(i: int, p: np.ndarray, rid: str, gain: float, mask_fn=None) -> None:
        if rid not in obj_arrays:
            return
        pos, ext, hgt, sal, cidx = obj_arrays[rid]
        d = pos[:, :2] - p[None, :2]
        dist = np.maximum(np.linalg.norm(d, axis=1), 0.3)
        phi = np.arctan2(d[:, 0], d[:, 1])
        alpha = np.arctan2(ext / 2, dist)
        eps = np.arctan2(pos[:, 2] - p[2], dist)
        beta = np.arctan2(np.maximum(hgt, 0.3) / 2, dist)
        delta = np.abs(_wrap(phi[None, :] - heads[:, None]))              # (36, M)
        ang = np.clip((_HALF_VIEW + alpha[None, :] + _DEG10 - delta) / (2 * _DEG10), 0, 1)
        el = np.clip((math.radians(30) + beta[None, :] - np.abs(eps[None, :] - elevs[:, None]))
                     / math.radians(30), 0, 1)
        w = gain * 1.3 * sal[None, :] / (1.0 + (dist[None, :] / 2.5) ** 2) * ang * el
        if mask_fn is not None:
            w = w * mask_fn(phi)[None, :]
        np.add.at(W[i], (slice(None), cidx), w)

    for i, vp in enumerate(vps):
        vi = house.info[vp]
        p = house.graph.position(vp)
        if vi.kind == "stairs":
            W[i, :, ci["stairs"]] += 1.0
            W[i, :, ci["hallway"]] += 0.3
            for rid in vi.rooms:
                R[i, :, room_idx[rid]] += 0.5
            continue
        if vi.kind == "door":
            door = next(d for d in house.scene.doors if d.id == vi.door)
            a, b = rooms[door.rooms[0]], rooms[door.rooms[1]]
            bc = b.center
            on_y_wall = abs(p[1] - a.y0) < 1e-3 or abs(p[1] - a.y1) < 1e-3
            nrm = np.array([0.0, 1.0 if bc[1] > p[1] else -1.0]) if on_y_wall \
                else np.array([1.0 if bc[0] > p[0] else -1.0, 0.0])
            s = dirs @ nrm                                    # > 0: looking into b
            wb = 1.0 / (1.0 + np.exp(-5.0 * s))
            W[i, :, ci[b.type]] += wb
            W[i, :, ci[a.type]] += 1.0 - wb
            R[i, :, room_idx[b.id]] += wb
            R[i, :, room_idx[a.id]] += 1.0 - wb
            W[i, :, ci["door" if door.kind == "door" else "opening"]] += 0.5 * (1.0 - np.abs(s)) * portal_elev
            objects_seen(i, p, a.id, 1.0, lambda phi: (np.cos(phi) * nrm[1] + np.sin(phi) * nrm[0] < 0.1))
            objects_seen(i, p, b.id, 1.0, lambda phi: (np.cos(phi) * nrm[1] + np.sin(phi) * nrm[0] > -0.1))
            continue
        rid = vi.room
        own = np.ones(N_VIEWS)
        for (x, y, width, nrm, behind, cue, other) in portals[rid]:
            dx, dy = x - p[0], y - p[1]
            dd = max(math.hypot(dx, dy), 0.3)
            phi = math.atan2(dx, dy)
            omega = math.atan2(width / 2, dd)
            delta = _wrap(phi - heads)
            overlap = np.clip(np.minimum(_HALF_VIEW, delta + omega) - np.maximum(-_HALF_VIEW, delta - omega), 0, None)
            f = np.clip(overlap / (2 * _HALF_VIEW) * (1.5 if dd < 2.5 else 1.0), 0, 1) * portal_elev
            if not f.any():
                continue
            own -= 0.6 * f
            for name, wgt in behind:
                W[i, :, ci[name]] += 0.9 * wgt * f
            W[i, :, ci[cue]] += 0.6 * f
            if other is not None:
                R[i, :, room_idx[other]] += 0.5 * f
                # objects of the next room seen through the opening
                lo, hi = phi - omega - math.radians(5), phi + omega + math.radians(5)
                objects_seen(i, p, other, 0.5 * float(f.max() > 0),
                             lambda ph, lo=lo, hi=hi, c=phi: (np.abs(_wrap(ph - c)) <= (hi - lo) / 2))
        W[i, :, ci[rooms[rid].type]] += np.clip(own, 0.25, 1.0)
        R[i, :, room_idx[rid]] += np.clip(own, 0.25, 1.0)
        objects_seen(i, p, rid, 1.0)

    rng = np.random.default_rng([int(house.seed), int(dim), int(concept_seed), 2])
    house_vec = rng.standard_normal(dim)
    house_vec /= np.linalg.norm(house_vec)
    room_vecs = rng.standard_normal((len(room_ids), dim))
    room_vecs /= np.linalg.norm(room_vecs, axis=1, keepdims=True)
    feats = W.reshape(-1, len(CONCEPTS)) @ C
    feats += room_style * (R.reshape(-1, len(room_ids)) @ room_vecs)
    feats += house_style * house_vec[None, :]
    feats += (noise / math.sqrt(dim)) * rng.standard_normal(feats.shape)
    feats /= np.linalg.norm(feats, axis=1, keepdims=True)
    return feats.reshape(n, N_VIEWS, dim).astype(np.float32)


# ----------------------------------------------------------------------------------- lazy store
class ToyFeatureStore(LazyScanFeatureStore):
    """View features of toy houses, computed per house on first request and cached.

    `house_fn(scan) -> ToyHouse` supplies the houses (e.g. the world's house cache). At most
    `max_cached_houses` houses' features are held at once (least recently used dropped first;
    None keeps every house: the "unless asked" case).
    """

    def __init__(self, scans: Sequence[str], house_fn, dim: int = DEFAULT_FEATURE_DIM,
                 concept_seed: int = CONCEPT_SEED, max_cached_houses: int | None = 16,
                 source: str = "toy features") -> None:
        self.concept_seed = int(concept_seed)
        super().__init__(scans, lambda scan: house_fn(scan).graph.viewpoints,
                         lambda scan: compute_view_features(house_fn(scan), dim=int(dim), concept_seed=self.concept_seed),
                         dim=dim, max_cached_houses=max_cached_houses, source=source)
