"""Paths and instructions for toy houses v2, every phrase true of the house, with exact step alignment.

A path is analysed once (`analyse_route`) into facts measured on the scene and the graph; sentences
are then drawn from those facts only, so "the second door on the left" counts the doors on that side
of the corridor between where the route enters it and the door it takes, "the white sofa" is white,
and "stop facing the fridge" has the fridge within 30 deg of the last move's heading.

- Legs. The path is cut at doorway viewpoints, where it crosses a wide opening, and around runs of
  stairs viewpoints: leg j covers path indices [b_j, b_{j+1}] (legs share their boundary).
  Each sub-instruction covers one leg or several consecutive ones (a merged or skipped leg: "exit the
  bedroom and enter the kitchen" says nothing of the corridor between), in order, covering the path.
- Facts per leg: the turn at its start (relative to the previous move, or to the start heading), the
  room and how to name it (type, synonym, or by its content: "the room with the piano", "the bedroom
  with the blue bed"), landmarks passed with their side ("with the sofa on your left"), pairs passed
  on both sides ("between the bed and the desk"), for a corridor leg that ends in a side door: the
  door's ordinal among the doors on that side, whether it is the first / last one, and how many doors
  were passed on the other side; stairs (two flights, up or down); for the last leg: the stop (next
  to an object, facing an object, with an object on one side, in a doorway).
- Language. Several sentence orders ("A, then B", "after A, B", "B once A"), merged legs, terse
  one-sentence instructions and long ones (5-100 words), synonyms, rare paraphrases and rare typos
  (0.5% of words of 4+ letters), so the vocabulary and 3-grams look like R2R's.
"""
from __future__ import annotations

import math
import random
from contextlib import contextmanager
from contextvars import ContextVar
from dataclasses import dataclass, field
from typing import Sequence

import numpy as np
from scipy.sparse import csgraph, csr_matrix

from ...data.episodes import Episode, SubInstruction
from ...errors import DataError
from .catalog import CLUTTER, LANDMARK_MIN_SALIENCE, OBJECTS, size_word
from .houses import CORRIDORS, House

__all__ = ["LegFacts", "RouteFacts", "analyse_route", "describe_route", "sample_paths", "make_episodes",
           "relative_bearing", "SYNONYMS", "FLOOR_ADJECTIVES", "PHENOMENA", "PAIRABLE_PHENOMENA",
           "without_phenomenon"]

_DEG = math.pi / 180


def _wrap(a: float) -> float:
    return (a + math.pi) % (2 * math.pi) - math.pi


def _heading(a, b) -> float:
    return math.atan2(float(b[0] - a[0]), float(b[1] - a[1])) % (2 * math.pi)


def relative_bearing(pos, heading: float, target) -> float:
    """Bearing of `target` seen from `pos` facing `heading`, in [-pi, pi): > 0 right, < 0 left."""
    return _wrap(_heading(pos, target) - heading)


# ------------------------------------------------------------------------------------------ facts
@dataclass
class Mark:
    """An object as a landmark: its id, type and its attribute words (colour, material, size)."""

    id: str
    type: str
    colour: str | None
    material: str | None
    size: str | None
    side: str | None = None          # where it is relative to the walker when mentioned


@dataclass
class LegFacts:
    kind: str                         # "room" or "stairs"
    start: int
    end: int
    room: str | None = None           # room id of a room leg
    room_type: str | None = None
    content: Mark | None = None       # an object that names the room ("the room with the piano")
    content_count: int = 1            # how many objects of that type the room holds
    turn: float = 0.0                 # heading change at the leg's start (radians, > 0 right)
    inner_turn: float = 0.0           # largest summed heading change inside the leg
    passed: list[Mark] = field(default_factory=list)         # landmarks passed, with their side
    between: tuple[Mark, Mark] | None = None                  # passed on the left and on the right
    exit_door: str | None = None      # id of the door viewpoint the leg ends on
    exit_to: str | None = None        # room id behind that door
    door_side: str | None = None      # corridor legs: side of the exit door
    door_ordinal: int | None = None   # its rank among the doors on that side, from the leg's start
    door_is_last: bool = False        # no further door on that side of the corridor
    doors_other_side: int = 0         # doors passed on the other side before it
    direction: str | None = None      # "up" / "down" on stairs
    flooring: str | None = None       # the room's floor material
    walls: str | None = None          # the room's wall colour
    corridor_shape: str | None = None  # "long" (>= 7 m), "short" (<= 3.5 m) or "narrow" (<= 1.7 m wide)
    exit_kind: str | None = None      # "door" or "opening" of the exit door
    first: bool = False
    last: bool = False


@dataclass
class RouteFacts:
    scan: str
    path: list[str]
    heading: float
    legs: list[LegFacts]
    goal_kind: str
    goal_near: Mark | None = None     # nearest landmark within 1.6 m of the goal
    goal_facing: Mark | None = None   # a landmark within 30 deg of the last heading, < 4 m
    goal_side: Mark | None = None     # a landmark 60-120 deg to one side, < 3 m
    goal_door_to: str | None = None   # goal on a doorway: the room type on its other side
    goal_entered: str | None = None   # goal one step past a doorway into its room: that room's type
    final_heading: float = 0.0
    kinds: list[str] = field(default_factory=list)   # "room" / "door" / "stairs" per path index


def _mark(o, side: str | None = None) -> Mark:
    return Mark(o.id, o.type, o.colour, o.material, size_word(o.type, o.size), side)


def _landmark_objects(house: House, room: str):
    return [o for o in house.scene.objects if o.room == room and o.type not in CLUTTER
            and o.type not in ("rug", "railing", "stairs") and OBJECTS[o.type][4] >= LANDMARK_MIN_SALIENCE]


def _cuts(house: House, path: Sequence[str]) -> tuple[list[int], list[tuple[int, int]]]:
    n = len(path) - 1
    kinds = [house.info[vp].kind for vp in path]
    bounds = {0, n}
    stairs: list[tuple[int, int]] = []
    i = 0
    while i <= n:
        if kinds[i] == "stairs":
            j = i
            while j < n and kinds[j + 1] == "stairs":
                j += 1
            stairs.append((max(i - 1, 0), min(j + 1, n)))
            bounds.update(stairs[-1])
            i = j + 1
        else:
            i += 1
    for i in range(1, n):
        if kinds[i] == "door":
            bounds.add(i)
    for i in range(n):
        a, b = house.info[path[i]], house.info[path[i + 1]]
        if a.kind == "room" and b.kind == "room" and a.room != b.room:
            bounds.add(i + 1)
    return sorted(bounds), stairs


def _leg_room(house: House, path: Sequence[str], s: int, e: int, last: bool) -> str:
    """The room a leg walks in: of its room viewpoints before its end (the end viewpoint belongs to the
    next leg unless this is the last leg, whose room is the goal's)."""
    infos = [house.info[path[k]] for k in range(s, e + 1)]
    if last and infos[-1].kind == "room":
        return infos[-1].room
    inner = [vi.room for vi in infos[:-1] if vi.kind == "room"]
    if inner:
        return inner[-1]
    common = sorted(set(infos[0].rooms) & set(infos[-1].rooms))
    return common[0] if common else infos[-1].room


def _content(house: House, room: str) -> tuple[Mark | None, int]:
    """What names the room: an object type found in no other room of the house (most salient first),
    else a type the room holds several of ("the room with the two armchairs"); with its count."""
    objs = _landmark_objects(house, room)
    elsewhere = {o.type for o in house.scene.objects if o.room != room}
    count = {t: sum(o.type == t for o in objs) for t in {o.type for o in objs}}
    own = sorted((t for t in count if t not in elsewhere), key=lambda t: (-OBJECTS[t][4], t))
    own = own or sorted((t for t in count if count[t] >= 2), key=lambda t: (-OBJECTS[t][4], t))
    if not own:
        return None, 0
    return _mark(next(o for o in objs if o.type == own[0])), count[own[0]]


def _passed(house: House, pos: np.ndarray, s: int, e: int, room: str) -> tuple[list[Mark], tuple | None]:
    """Landmarks passed beside a leg's moves: 0.6-2.5 m to the side, alongside a move."""
    objs = _landmark_objects(house, room)
    if not objs or e <= s:
        return [], None
    q = np.array([o.position[:2] for o in objs])                       # (M, 2)
    a, b = pos[s:e, :2], pos[s + 1:e + 1, :2]                           # (K, 2) move ends
    L = np.linalg.norm(b - a, axis=1)
    u = (b - a) / np.maximum(L, 1e-9)[:, None]
    v = q[None, :, :] - a[:, None, :]                                   # (K, M, 2)
    t = np.einsum("kmi,ki->km", v, u)
    lat = u[:, None, 0] * v[..., 1] - u[:, None, 1] * v[..., 0]         # > 0: left of the move
    ok = (L[:, None] >= 0.5) & (t >= 0.2 * L[:, None]) & (t <= 0.9 * L[:, None]) & (np.abs(lat) >= 0.6) & (np.abs(lat) <= 2.5)
    sal = np.array([OBJECTS[o.type][4] for o in objs])
    score = np.where(ok, sal[None, :] / (0.5 + np.abs(lat)), -1.0)
    best = score.argmax(axis=0)
    found = [(float(score[best[j], j]), _mark(o, "left" if lat[best[j], j] > 0 else "right"))
             for j, o in enumerate(objs) if score[best[j], j] > 0]
    marks = [m for _, m in sorted(found, key=lambda x: (-x[0], x[1].id))]
    types = [m.type for m in marks]
    marks = [m for m in marks if types.count(m.type) == 1]           # one per type: "the sofa" is one sofa
    left = [m for m in marks if m.side == "left"]
    right = [m for m in marks if m.side == "right"]
    between = (left[0], right[0]) if left and right and left[0].type != right[0].type else None
    return marks[:3], between


def _corridor_doors(house: House, path: Sequence[str], pos: np.ndarray, leg: LegFacts) -> None:
    """Ordinal of the exit door among the corridor's doors on its side, counted from where the leg
    enters the corridor along its long axis; openings are not doors and are not counted."""
    s, e = leg.start, leg.end
    hall = house.scene.room(leg.room)
    exit_door = next(d for d in house.scene.doors if d.id == leg.exit_door)
    if exit_door.kind != "door" or e - s < 2:
        return
    axis = 0 if hall.x1 - hall.x0 >= hall.y1 - hall.y0 else 1
    travel = float(pos[e - 1][axis] - pos[s][axis])
    if abs(travel) < 1.5:
        return
    u = np.zeros(2)
    u[axis] = 1.0 if travel > 0 else -1.0
    a, c = pos[s][:2], hall.center[:2]

    def coords(d):
        q = np.asarray(d.position[:2])
        v = q - c
        return float(np.dot(q - a, u)), float(u[0] * v[1] - u[1] * v[0])     # along, left of the centre line

    te, le = coords(exit_door)
    if abs(le) < 0.5 or te < 1.0:
        return
    same = other = beyond = 0
    for d in house.scene.doors:
        if leg.room not in d.rooms or d.kind != "door" or d.id in (exit_door.id, house.info[path[s]].door):
            continue
        t, lat = coords(d)
        if abs(lat) < 0.5:
            continue
        on_side = (lat > 0) == (le > 0)
        if abs(t) < 0.5 or abs(t - te) < 0.5:       # too close to call
            if on_side:
                return
            other = -99                              # no count of the other side
            continue
        if 0 < t < te:
            same += on_side
            other += not on_side
        elif t > te and on_side:
            beyond += 1
    leg.door_side = "left" if le > 0 else "right"
    leg.door_ordinal = same + 1
    leg.door_is_last = beyond == 0
    leg.doors_other_side = max(other, 0)


def analyse_route(house: House, path: Sequence[str], heading: float) -> RouteFacts:
    """Every fact the sentences of `path` may state, measured on the house (see the module docstring)."""
    if len(path) < 2:
        raise DataError(f"scan {house.scan}: a route needs at least two viewpoints, got {list(path)}")
    g = house.graph
    pos = np.stack([g.position(vp) for vp in path])
    moves = [_heading(pos[k], pos[k + 1]) for k in range(len(path) - 1)]
    bounds, stairs = _cuts(house, path)
    legs: list[LegFacts] = []
    for j, (s, e) in enumerate(zip(bounds[:-1], bounds[1:])):
        prev = heading if s == 0 else moves[s - 1]
        leg = LegFacts(kind="room", start=s, end=e, turn=_wrap(moves[s] - prev), first=j == 0,
                       last=e == len(path) - 1)
        acc = best = 0.0
        for k in range(s + 1, e):
            d = _wrap(moves[k] - moves[k - 1])
            acc = acc + d if abs(d) >= 20 * _DEG and (acc == 0 or (d > 0) == (acc > 0)) else (d if abs(d) >= 20 * _DEG else 0.0)
            best = acc if abs(acc) > abs(best) else best
        leg.inner_turn = best
        if (s, e) in stairs:
            leg.kind = "stairs"
            leg.direction = "up" if pos[e][2] > pos[s][2] else "down"
        else:
            leg.room = _leg_room(house, path, s, e, last=leg.last)
            room = house.scene.room(leg.room)
            leg.room_type = room.type
            leg.content, leg.content_count = _content(house, leg.room)
            leg.flooring, leg.walls = house.flooring[leg.room], house.wall_colour[leg.room]
            if room.type in CORRIDORS:
                long_side, short_side = sorted((room.x1 - room.x0, room.y1 - room.y0), reverse=True)
                leg.corridor_shape = ("long" if long_side >= 7.0 else "short" if long_side <= 3.5 else
                                      "narrow" if short_side <= 1.7 else None)
            leg.passed, leg.between = _passed(house, pos, s, e, leg.room)
            end_info = house.info[path[e]]
            if end_info.kind == "door" and not leg.last:
                leg.exit_door = end_info.door
                leg.exit_kind = next(d.kind for d in house.scene.doors if d.id == end_info.door)
                others = [r for r in end_info.rooms if r != leg.room]
                leg.exit_to = others[0] if others else None
                if room.type in CORRIDORS:
                    _corridor_doors(house, path, pos, leg)
        legs.append(leg)
    facts = RouteFacts(scan=house.scan, path=list(path), heading=float(heading), legs=legs,
                       goal_kind=house.info[path[-1]].kind, final_heading=moves[-1],
                       kinds=[house.info[vp].kind for vp in path])
    gi = house.info[path[-1]]
    goal = pos[-1]
    if gi.kind == "door":
        last_room = legs[-1].room
        other = [r for r in gi.rooms if r != last_room]
        facts.goal_door_to = house.scene.room(other[0] if other else gi.room).type
    else:
        before = house.info[path[-2]]
        if before.kind == "door" and gi.room in before.rooms:
            facts.goal_entered = house.scene.room(gi.room).type
        objs = [o for o in _landmark_objects(house, gi.room)]
        types = [o.type for o in objs]
        objs = [o for o in objs if types.count(o.type) == 1]   # unambiguous in the goal room
        near = []
        for o in objs:
            q = np.asarray(o.position)
            d = max(0.0, float(np.linalg.norm(q[:2] - goal[:2])) - max(o.size[0], o.size[1]) / 2)
            b = relative_bearing(goal, facts.final_heading, q)
            near.append((d, b, o))
        close = sorted((x for x in near if x[0] <= 1.6), key=lambda x: (x[0], x[2].id))
        if close:
            facts.goal_near = _mark(close[0][2])
        ahead = sorted((x for x in near if abs(x[1]) <= 30 * _DEG and x[0] <= 4.0), key=lambda x: (x[0], x[2].id))
        if ahead:
            facts.goal_facing = _mark(ahead[0][2])
        beside = sorted((x for x in near if 60 * _DEG <= abs(x[1]) <= 120 * _DEG and x[0] <= 3.0),
                        key=lambda x: (x[0], x[2].id))
        if beside:
            facts.goal_side = _mark(beside[0][2], "right" if beside[0][1] > 0 else "left")
    return facts


# --------------------------------------------------------------------------------------- language
#: word -> (synonym, weight) pairs the instructions name it by (rooms, objects, colours, materials)
SYNONYMS = _SYN = {
    "sofa": (("sofa", 5), ("couch", 4), ("settee", 0.3), ("loveseat", 0.1)), "tv": (("tv", 4), ("television", 3), ("tv screen", 0.5)),
    "fridge": (("fridge", 5), ("refrigerator", 3)), "bathroom": (("bathroom", 8), ("restroom", 1), ("washroom", 0.4)),
    "hallway": (("hallway", 6), ("hall", 3), ("corridor", 2), ("passage", 0.3), ("passageway", 0.2)),
    "landing": (("landing", 6), ("upstairs landing", 1)), "stove": (("stove", 4), ("oven", 2), ("cooker", 0.3)),
    "counter": (("counter", 4), ("countertop", 1.5), ("kitchen counter", 1)),
    "bed": (("bed", 8), ("double bed", 0.3)), "table": (("table", 6), ("dining table", 2)),
    "bookshelf": (("bookshelf", 4), ("bookcase", 2), ("book shelf", 0.5)), "plant": (("plant", 5), ("potted plant", 2)),
    "painting": (("painting", 4), ("picture", 3), ("artwork", 0.5), ("wall picture", 0.1)),
    "armchair": (("armchair", 4), ("arm chair", 0.5), ("easy chair", 0.3)),
    "nightstand": (("nightstand", 4), ("bedside table", 2), ("night table", 0.5)),
    "living room": (("living room", 6), ("lounge", 1), ("sitting room", 0.5)),
    "entryway": (("entryway", 4), ("foyer", 2), ("entrance hall", 1), ("vestibule", 0.2)),
    "office": (("office", 5), ("home office", 1), ("workroom", 0.2)), "study": (("study", 5), ("reading room", 0.4)),
    "closet": (("closet", 5), ("storage closet", 0.5), ("walk in closet", 0.3)),
    "family room": (("family room", 4), ("den", 1), ("rec room", 0.3)), "kitchen": (("kitchen", 8), ("kitchen area", 0.5)),
    "dining room": (("dining room", 6), ("dining area", 1)), "bedroom": (("bedroom", 8), ("sleeping room", 0.1)),
    "washing machine": (("washing machine", 4), ("washer", 2)), "dryer": (("dryer", 4), ("tumble dryer", 0.5)),
    "laundry room": (("laundry room", 5), ("laundry", 1), ("utility room", 0.6)),
    "bathtub": (("bathtub", 4), ("tub", 2), ("bath", 1)), "island": (("kitchen island", 3), ("island", 2)),
    "shelves": (("shelves", 4), ("shelving", 1), ("shelf unit", 0.5)), "sink": (("sink", 6), ("basin", 0.6)),
    "dresser": (("dresser", 4), ("chest of drawers", 1)), "cabinet": (("cabinet", 4), ("cupboard", 2)),
    "sideboard": (("sideboard", 3), ("buffet", 0.6), ("credenza", 0.3)), "lamp": (("lamp", 5), ("floor lamp", 1)),
    "desk": (("desk", 6), ("writing desk", 0.5)), "clock": (("clock", 4), ("grandfather clock", 1)),
    "shower": (("shower", 5), ("shower stall", 0.8)), "towel rack": (("towel rack", 3), ("towel rail", 1)),
    "boxes": (("boxes", 4), ("cardboard boxes", 1)), "fireplace": (("fireplace", 5), ("hearth", 0.3)),
    "toilet": (("toilet", 6), ("commode", 0.2)), "wardrobe": (("wardrobe", 5), ("armoire", 0.3)),
    "coffee table": (("coffee table", 5), ("low table", 0.4)), "coat rack": (("coat rack", 4), ("coat stand", 1)),
    "grey": (("grey", 3), ("gray", 2)), "silver": (("silver", 4), ("steel", 0.5), ("stainless steel", 0.3)),
    "golden": (("golden", 1),), "gold": (("gold", 3), ("golden", 1)), "beige": (("beige", 3), ("cream", 1)),
    "fabric": (("fabric", 3), ("cloth", 1), ("upholstered", 0.4)), "ceramic": (("ceramic", 3), ("porcelain", 1)),
    "framed": (("framed", 1),), "brown": (("brown", 4), ("dark brown", 0.3), ("light brown", 0.3)),
    "piano": (("piano", 5), ("upright piano", 0.3)),
    "vase": (("vase", 5), ("flower vase", 0.4)), "mirror": (("mirror", 6), ("wall mirror", 0.3)),
    "chair": (("chair", 6), ("seat", 0.3)), "wooden": (("wooden", 4), ("wood", 2)), "metal": (("metal", 4), ("metallic", 1)),
    "stairs": (("stairs", 6), ("staircase", 2), ("stairway", 1), ("steps", 1)),
}
_WALK = (("walk", 8), ("go", 5), ("head", 2.5), ("move", 1.2), ("proceed", 0.8), ("continue", 1), ("step", 0.3),
         ("make your way", 0.6), ("travel", 0.2), ("stroll", 0.1), ("wander", 0.05), ("keep walking", 0.3),
         ("carry on", 0.1), ("go straight", 0.6), ("walk straight", 0.8), ("walk forward", 0.5), ("go ahead", 0.2),
         ("walk slowly", 0.1), ("walk ahead", 0.2), ("continue walking", 0.3), ("keep going", 0.3), ("advance", 0.05),
         ("navigate", 0.05), ("journey", 0.02), ("stride", 0.03), ("hurry", 0.02), ("amble", 0.02), ("saunter", 0.01),
         ("move forward", 0.3), ("go forward", 0.4), ("walk on", 0.1), ("press on", 0.03), ("venture", 0.02))
_UNTIL = (("until you reach", 5), ("until you get to", 2), ("until you come to", 1.5), ("till you reach", 0.4),
          ("until you arrive at", 0.5), ("until you are at", 0.6))
_ON = (("on your", 5), ("to your", 3), ("at your", 0.3), ("off to your", 0.2), ("just to your", 0.2))
_STOP = (("stop", 8), ("wait", 3), ("halt", 0.3), ("come to a stop", 0.6), ("stand", 0.6), ("pause", 0.2),
         ("wait there", 0.8), ("remain", 0.2), ("stay", 0.3), ("stop walking", 0.3), ("end", 0.1),
         ("wait right", 0.05), ("stop and wait", 0.3), ("stand still", 0.1), ("freeze", 0.02), ("finish", 0.05))
_ENTER = (("enter", 4), ("walk into", 3), ("go into", 2), ("step into", 0.8), ("head into", 0.6), ("move into", 0.3),
          ("come into", 0.2))
_EXIT = (("walk out of", 4), ("exit", 3), ("leave", 2), ("go out of", 1.2), ("step out of", 0.5), ("get out of", 0.3),
         ("head out of", 0.4))
_MANNER = (("slowly", 2), ("carefully", 1), ("quickly", 1), ("a few steps", 1), ("briefly", 0.3))
_OPENERS = (("from where you are, ", 2), ("from here, ", 2), ("okay, ", 1), ("alright, ", 1), ("please ", 2),
            ("now ", 1), ("to begin, ", 1), ("from your starting point, ", 1), ("right away, ", 0.3))
_ORD = {1: "first", 2: "second", 3: "third", 4: "fourth", 5: "fifth"}
_NUM = {2: "two", 3: "three", 4: "four", 5: "five"}
#: flooring -> the adjective that names a room by it ("the carpeted hallway")
FLOOR_ADJECTIVES = _FLOOR_ADJ = {"wooden": "wood floored", "carpet": "carpeted", "tiled": "tiled", "marble": "marble floored",
              "stone": "stone floored", "concrete": "concrete floored"}


#: what an instruction can carry, as `describe_route(..., phenomena=set())` records it while it writes:
#: a turn, the stairs, a room entered or left by name, an object as a landmark, an attribute (colour,
#: material, size, flooring, walls), a side ("on your left"), an ordinal ("the second door"), a count
#: ("pass two doors", "the room with the two lamps") and "until"
PHENOMENA = ("direction", "stairs", "room_to_room", "landmark", "attribute", "relative_side", "ordinal", "counting",
             "until")
_TAGS: ContextVar[list | None] = ContextVar("toy2_phenomena", default=None)


def _tag(*names: str) -> None:
    """Record phenomena of the phrase being written (no-op unless `describe_route` collects them)."""
    stack = _TAGS.get()
    if stack:
        stack[-1].update(names)


@contextmanager
def _collecting():
    """Phenomena tagged inside go to a fresh set, for the caller to keep only if the phrase is used."""
    got: set = set()
    stack = _TAGS.get()
    if stack is None:
        yield got
        return
    stack.append(got)
    try:
        yield got
    finally:
        stack.pop()


def _pick(rng: random.Random, options) -> str:
    r = rng.random() * math.fsum(w for _, w in options) if len(options) > 1 else 0.0
    for text, w in options:
        r -= w
        if r <= 0:
            return text
    return options[-1][0]


def _name(rng: random.Random, word: str) -> str:
    return _pick(rng, _SYN[word]) if word in _SYN else word


def _np(rng: random.Random, m: Mark, attr_p: float = 0.45) -> str:
    """"the white sofa", "the large wooden table", "the couch"."""
    words = []
    if rng.random() < attr_p:
        opts = [w for w in (m.size, m.colour, m.material) if w]
        if opts:
            k = 2 if len(opts) > 1 and rng.random() < 0.25 else 1
            chosen = rng.sample(opts, k)
            order = {"large": 0, "small": 0, m.colour: 1, m.material: 2}
            words = sorted(chosen, key=lambda w: order.get(w, 3))
    _tag("landmark", *(("attribute",) if words else ()))
    return "the " + " ".join([_name(rng, w) for w in words] + [_name(rng, m.type)])


def _plural(word: str) -> str:
    return word if word.endswith("s") else word + ("es" if word.endswith(("ch", "sh", "x")) else "s")


def _room_np(rng: random.Random, leg: LegFacts) -> str:
    """The leg's room: by type, by its content, its flooring or its walls."""
    rt = leg.room_type or "room"
    r = rng.random()
    head = _pick(rng, (("room", 3), (rt, 2))) if rt not in CORRIDORS else _name(rng, rt)
    if leg.content is not None and rt not in CORRIDORS and r < 0.3:
        c = leg.content
        _tag("landmark")
        if leg.content_count in _NUM:           # several: always counted
            _tag("counting")
            return f"the {head} with the {_NUM[leg.content_count]} {_plural(_name(rng, c.type))}"
        return f"the {head} with {_np(rng, c, 0.5)}" + (" in it" if rng.random() < 0.15 else "")
    if r < 0.4 and leg.flooring:
        _tag("attribute")
        return _pick(rng, ((f"the {_FLOOR_ADJ.get(leg.flooring, leg.flooring)} {_name(rng, rt)}", 2),
                           (f"the {_name(rng, rt)} with the {leg.flooring if leg.flooring != 'carpet' else 'carpeted'} floor", 1)))
    if r < 0.48 and leg.walls:
        _tag("attribute")
        return _pick(rng, ((f"the {_name(rng, rt)} with {leg.walls} walls", 2), (f"the {leg.walls} {_name(rng, rt)}", 1)))
    return "the " + _name(rng, rt)


def _turn(rng: random.Random, a: float, at_start: bool = False) -> str | None:
    d = abs(a)
    side = "right" if a > 0 else "left"
    if at_start and d >= 135 * _DEG:
        return _pick(rng, (("turn around", 5), ("turn back", 1), ("face the other way", 0.5), ("do a u-turn", 0.2),
                           ("turn all the way around", 0.5), ("spin around", 0.2)))
    if d < (30 if at_start else 45) * _DEG:
        return None
    if d < 60 * _DEG:
        return _pick(rng, ((f"turn slightly {side}", 4), (f"bear {side}", 2), (f"veer {side}", 1),
                           (f"turn a little to the {side}", 0.6), (f"angle {side}", 0.2), (f"make a slight {side}", 0.8),
                           (f"take a slight {side}", 0.4), (f"curve {side}", 0.2)))
    sharp = (((f"turn sharply {side}", 1), (f"make a sharp {side}", 1), (f"take a hard {side}", 0.3),
              (f"turn sharp {side}", 0.3)) if d >= 110 * _DEG else ())
    return _pick(rng, ((f"turn {side}", 8), (f"take a {side}", 1.5), (f"make a {side}", 1.5), (f"go {side}", 1),
                       (f"hang a {side}", 0.2), (f"make a {side} turn", 0.8), (f"turn to your {side}", 0.8),
                       (f"turn to the {side}", 0.5), (f"swing {side}", 0.1), (f"pivot {side}", 0.1)) + sharp)


def _side_phrase(rng: random.Random, m: Mark) -> str:
    _tag("relative_side")
    on, it = _pick(rng, _ON), _np(rng, m)
    return _pick(rng, ((f"with {it} {on} {m.side}", 4), (f"keeping {it} {on} {m.side}", 1.5),
                       (f"passing {it} {on} {m.side}", 2), (f"past {it} {on} {m.side}", 1),
                       (f"so that {it} is {on} {m.side}", 0.4)))


def _stairs_clause(rng: random.Random, leg: LegFacts) -> str:
    _tag("stairs")
    d = leg.direction
    two = rng.random() < 0.6
    flights = _pick(rng, (("both flights of", 1), ("the two flights of", 2), ("two flights of", 1))) if two else "the"
    return _pick(rng, ((f"{_pick(rng, _WALK)} {d} {flights} stairs", 5), (f"take {flights} stairs {d}", 2),
                       ((f"climb {flights} stairs" if d == "up" else f"descend {flights} stairs"), 2),
                       (f"use {flights} stairs to go {d}{'stairs' if rng.random() < 0.5 else ''}", 0.5)))


def _door_clause(rng: random.Random, leg: LegFacts) -> str | None:
    """The corridor door the leg takes, by its rank on its side (facts from `_corridor_doors`)."""
    side, k = leg.door_side, leg.door_ordinal
    on = _pick(rng, (("on the", 3), ("on your", 2), ("to the", 0.5), ("to your", 0.5)))
    what = _pick(rng, (("door", 6), ("doorway", 2), ("room", 1.5)))
    take = _pick(rng, (("take", 4), ("go through", 2), ("enter", 1.5), ("walk through", 1), ("turn into", 1)))
    r = rng.random()
    _tag("ordinal", "relative_side")
    if k >= 3 and r < 0.35:
        _tag("counting")
        return f"pass the first {_NUM[k - 1] if k - 1 in _NUM else k - 1} {what}s {on} {side} and {take} the {_ORD.get(k, 'next')}"
    if k == 1 and r < 0.5:
        return f"{take} the first {what} {on} {side}"
    if leg.door_is_last and r < 0.25:
        return f"{take} the last {what} {on} {side}"
    if k in _ORD:
        text = _pick(rng, ((f"{take} the {_ORD[k]} {what} {on} {side}", 4),
                           (f"{_pick(rng, _WALK)} {_pick(rng, _UNTIL)} the {_ORD[k]} {what} {on} {side}", 1.5)))
        if any(u in text for u, _ in _UNTIL):
            _tag("until")
        return text
    return None


def _leg_clauses(rng: random.Random, facts: RouteFacts, j: int) -> list[str]:
    """Clauses for one leg, in the order they happen."""
    leg = facts.legs[j]
    out: list[str] = []
    t = _turn(rng, leg.turn, at_start=j == 0)
    if t and (j > 0 or rng.random() < 0.9):
        out.append(t)
        _tag("direction")
    if leg.kind == "stairs":
        out.append(_stairs_clause(rng, leg))
        if leg.last and rng.random() < 0.6:
            out[-1] += f" {_pick(rng, (('to the', 2), ('all the way to the', 1)))} {'top' if leg.direction == 'up' else 'bottom'}"
        return out
    corridor = leg.room_type in CORRIDORS
    name = _room_np(rng, leg)
    if corridor and leg.corridor_shape and name.count(" ") == 1 and rng.random() < 0.3:
        name = f"the {leg.corridor_shape} {name[4:]}"          # "the long hallway", "the narrow corridor"
        _tag("attribute")
    walk = _pick(rng, _WALK) + (" " + _pick(rng, _MANNER) if rng.random() < 0.04 else "")
    if leg.first and not leg.last and not corridor:
        main = _pick(rng, ((f"{_pick(rng, _EXIT)} {name}", 8), (f"starting in {name}, {walk} to the door", 0 if out else 0.6)))
    elif corridor:
        main = _pick(rng, ((f"{walk} down {name}", 5), (f"{walk} along {name}", 2), (f"follow {name}", 1),
                           (f"{walk} through {name}", 0.6), (f"{walk} up {name}", 0.4)))
    elif j > 0:
        main = _pick(rng, ((f"{_pick(rng, _ENTER)} {name}", 8), (f"{walk} through {name}", 2),
                           (f"{walk} across {name}", 1)))
    else:
        main = _pick(rng, ((f"{walk} across {name}", 4), (f"{walk} forward in {name}", 1), (f"cross {name}", 1)))
    if not corridor and main.startswith(tuple(f"{p} " for p, _ in _ENTER + _EXIT)):
        _tag("room_to_room")
    if leg.passed and rng.random() < 0.6:
        m = leg.passed[0]
        main += " " + (_side_phrase(rng, m) if rng.random() < 0.75 else
                       _pick(rng, (("past", 3), ("passing", 1), ("going past", 0.5), ("by", 0.3))) + " " + _np(rng, m))
    elif leg.between and rng.random() < 0.5:
        a, b = leg.between
        main += f" {_pick(rng, (('between', 5), ('in between', 1)))} {_np(rng, a, 0.3)} and {_np(rng, b, 0.3)}"
    out.append(main)
    it = _turn(rng, leg.inner_turn)
    if it and not leg.last:
        out.append(it)
        _tag("direction")
    with _collecting() as door_tags:
        door = _door_clause(rng, leg) if leg.door_ordinal is not None and rng.random() < 0.9 else None
    if door:
        _tag(*door_tags)
        if leg.doors_other_side in _NUM and rng.random() < 0.8:
            _tag("counting", "relative_side")
            other = "right" if leg.door_side == "left" else "left"
            out.append(f"{_pick(rng, (('pass', 3), ('walk past', 1), ('go past', 1)))} {_NUM[leg.doors_other_side]} "
                       f"doors {_pick(rng, _ON)} {other}")
        out.append(door)
    elif leg.exit_to is not None and rng.random() < 0.12:
        what = (("opening", 3), ("archway", 0.3), ("gap in the wall", 0.2)) if leg.exit_kind == "opening" else \
            (("door", 3), ("doorway", 2), ("doorframe", 0.3), ("threshold", 0.2), ("door frame", 0.2))
        out.append(f"{_pick(rng, _WALK)} {_pick(rng, _UNTIL)} the {_pick(rng, what)}")
        _tag("until")
    if j + 1 < len(facts.legs) and facts.legs[j + 1].kind == "stairs" and rng.random() < 0.4:
        _tag("until", "stairs")
        out.append(f"{_pick(rng, _WALK)} {_pick(rng, _UNTIL)} the {_pick(rng, (('stairs', 4), ('staircase', 2), ('steps', 1)))}")
    return out


def _stop_clause(rng: random.Random, facts: RouteFacts) -> str:
    stop = _pick(rng, _STOP)
    opts: list[tuple[str, float]] = []
    tags: dict[str, set] = {}          # option text -> the phenomena it carries

    def group(options, *kinds: str, found: set = frozenset()) -> None:
        for text, w in options:
            opts.append((text, w))
            tags.setdefault(text, set()).update(kinds, found)

    if facts.goal_entered:
        room = _name(rng, facts.goal_entered)
        group(((f"{stop} just inside the {room}", 1), (f"{stop} as soon as you enter the {room}", 1),
               (f"{stop} right after you enter the {room}", 0.6), (f"{stop} one step into the {room}", 0.3)),
              "room_to_room")
    if facts.goal_door_to:
        room = _name(rng, facts.goal_door_to)
        group(((f"{stop} in the doorway of the {room}", 3), (f"{stop} at the door to the {room}", 2),
               (f"{stop} at the entrance to the {room}", 1), (f"{stop} just outside the {room}", 0.5)), "room_to_room")
    if facts.goal_near:
        with _collecting() as found:
            it = _np(rng, facts.goal_near)
        group(((f"{stop} next to {it}", 3), (f"{stop} by {it}", 1.5), (f"{stop} beside {it}", 1), (f"{stop} near {it}", 1),
               (f"{stop} right next to {it}", 0.4), (f"{stop} close to {it}", 0.4), (f"{stop} just by {it}", 0.2),
               (f"{stop} adjacent to {it}", 0.1), (f"{stop} alongside {it}", 0.1)), found=found)
        group(((f"{_pick(rng, _WALK)} {_pick(rng, _UNTIL)} {it} and {stop}", 1.5),), "until", found=found)
    if facts.goal_facing:
        with _collecting() as found:
            it = _np(rng, facts.goal_facing)
        group(((f"{stop} facing {it}", 3), (f"{stop} in front of {it}", 1), (f"{stop} when {it} is straight ahead", 0.8),
               (f"{stop} directly facing {it}", 0.3), (f"{stop} when you see {it} in front of you", 0.4),
               (f"{stop} opposite {it}", 0.2), (f"{stop} looking at {it}", 0.7)), found=found)
    if facts.goal_side:
        m = facts.goal_side
        on = _pick(rng, _ON)
        with _collecting() as found:
            it = _np(rng, m)
        group(((f"{stop} with {it} {on} {m.side}", 3), (f"{stop} so that {it} is {on} {m.side}", 0.8),
               (f"{stop} once {it} is {on} {m.side}", 0.6)), "relative_side", found=found)
    group(((_pick(rng, ((f"{stop} there", 2), (stop, 2), (f"{stop} here", 0.5), (f"{stop} right there", 0.3),
                        ("you have arrived", 0.2), ("that is your goal", 0.1), ("you are done", 0.1),
                        ("this is your destination", 0.1), ("that's it", 0.05), ("you have reached your goal", 0.05),
                        ("you made it", 0.03), ("mission complete", 0.01))), 1.0),))
    text = _pick(rng, opts)
    _tag(*tags[text])
    return text


_DECLARATIVE = ("you ", "that", "this", "mission")


def _join(rng: random.Random, clauses: list[str]) -> str:
    """Clauses in order, with varied connectives and sentence orders."""
    if len(clauses) == 1:
        return clauses[0]
    if len(clauses) == 2 and rng.random() < 0.25:
        a, b = clauses
        if not a.startswith(("pass ", "with ", "starting")) and not b.startswith(_DECLARATIVE):
            return _pick(rng, ((f"after you {a}, {b}", 2), (f"{b} after you {a}", 1), (f"once you {a}, {b}", 1.5),
                               (f"when you {a}, {b}", 0.8), (f"as soon as you {a}, {b}", 0.3)))
    out = clauses[0]
    for c in clauses[1:]:
        out += _pick(rng, ((" and ", 5), (", then ", 3), (". then ", 0.6), (" and then ", 1.5), (", ", 1.5),
                           (". next, ", 0.2), (", and ", 0.8), (" then ", 0.6)))
        out += c
    return out


def _sentence(text: str) -> str:
    return ". ".join(p.strip()[0].upper() + p.strip()[1:] for p in text.split(". ")) + "."


def _typos(rng: random.Random, text: str, p: float = 0.005) -> str:
    """Rare typos: two adjacent letters swapped, one dropped or one doubled, in words of 4+ letters."""
    words = text.split(" ")
    for i, w in enumerate(words):
        if len(w) >= 4 and w.isalpha() and rng.random() < p:
            k = rng.randrange(1, len(w) - 2)
            words[i] = _pick(rng, ((w[:k] + w[k + 1] + w[k] + w[k + 2:], 2), (w[:k] + w[k + 1:], 1),
                                   (w[:k] + w[k] + w[k:], 1)))
    return " ".join(words)


def describe_route(facts: RouteFacts, rng: random.Random | int | None = None, stop: bool = True,
                   phenomena: set | None = None) -> tuple[str, list[SubInstruction]]:
    """One instruction for the analysed route and its sub-instructions (spans of legs, in order).

    `stop=False` describes a route that has not ended (a route so far): no stop clause, no terse form.
    `phenomena`: a set that receives the `PHENOMENA` the words carry, as they are written (the same
    draws of `rng` either way, so the text does not depend on it)."""
    if not isinstance(rng, random.Random):
        rng = random.Random(rng)
    if phenomena is None:
        return _describe(facts, rng, stop)
    token = _TAGS.set([phenomena])
    try:
        return _describe(facts, rng, stop)
    finally:
        _TAGS.reset(token)


def _describe(facts: RouteFacts, rng: random.Random, stop: bool) -> tuple[str, list[SubInstruction]]:
    legs = facts.legs
    n = len(facts.path) - 1
    if stop and rng.random() < 0.07 and legs[-1].kind == "room":         # terse: the goal only
        doorways = facts.kinds[1:n].count("door")
        go = _pick(rng, (("go to", 3), ("find", 1), ("head to", 1), ("get to", 0.5)))
        if doorways in _NUM and rng.random() < 0.5:
            _tag("counting")
            go = (f"{_pick(rng, _WALK)} through {_NUM[doorways]} {_pick(rng, (('doorways', 2), ('doors', 1)))} "
                  f"{_pick(rng, (('into', 2), ('to', 1)))}")
        _tag("room_to_room")
        text = _sentence(f"{go} {_room_np(rng, legs[-1])} and {_stop_clause(rng, facts)}")
        return text, [SubInstruction(text, 0, n)]
    groups: list[list[int]] = []
    j = 0
    while j < len(legs):
        a = legs[j]
        b = legs[j + 1] if j + 1 < len(legs) else None
        if b is not None and a.kind == b.kind == "room" and a.room_type != b.room_type and rng.random() < 0.25:
            groups.append([j, j + 1])            # merged: the first leg's details are skipped
            j += 2
        else:
            groups.append([j])
            j += 1
    subs: list[SubInstruction] = []
    for gi, g in enumerate(groups):
        if len(g) == 2:
            a, b = legs[g[0]], legs[g[1]]
            clauses = [t] if (t := _turn(rng, a.turn, at_start=g[0] == 0)) else []
            _tag("room_to_room", *(("direction",) if t else ()))
            if a.room_type in CORRIDORS:
                clauses.append(f"{_pick(rng, _WALK)} to {_room_np(rng, b)}")
            else:
                verb = _pick(rng, _EXIT) if a.first else _pick(rng, (("go through", 2), ("cross", 1), ("pass through", 1)))
                clauses.append(f"{verb} {_room_np(rng, a)} {_pick(rng, (('into', 3), ('and into', 1)))} {_room_np(rng, b)}")
        else:
            clauses = _leg_clauses(rng, facts, g[0])
        first = ("first, " if rng.random() < 0.6 else _pick(rng, _OPENERS)) if gi == 0 and rng.random() < 0.13 else ""
        if legs[g[-1]].last and stop:
            end = _stop_clause(rng, facts)
            if len(groups) > 1 and rng.random() < 0.12:
                end = _pick(rng, (("finally, ", 3), ("lastly, ", 1.5), ("at last, ", 0.3))) + end
                text = _sentence(first + _join(rng, clauses)) + " " + _sentence(end)
            elif rng.random() < 0.2:
                text = _sentence(first + _join(rng, clauses)) + " " + _sentence(end)
            else:
                text = _sentence(first + _join(rng, clauses + [end]))
        else:
            text = _sentence(first + _join(rng, clauses))
        subs.append(SubInstruction(_typos(rng, text), legs[g[0]].start, legs[g[-1]].end))
    return " ".join(s.text for s in subs), subs


# --------------------------------------------------------------------------------------- sampling
def _geodesic_hops(house: House) -> tuple[np.ndarray, np.ndarray]:
    """(lengths, edges) of the shortest path between every pair of viewpoints, (N, N) each."""
    g = house.graph
    idx = {vp: i for i, vp in enumerate(g.viewpoints)}
    edges = g.edges()
    rows = [idx[u] for u, v in edges] + [idx[v] for u, v in edges]
    cols = [idx[v] for u, v in edges] + [idx[u] for u, v in edges]
    w = [max(g.edge_length(u, v), 1e-9) for u, v in edges] * 2
    n = len(idx)
    dist, pred = csgraph.shortest_path(csr_matrix((w, (rows, cols)), shape=(n, n)), directed=False,
                                       return_predecessors=True)
    hops = np.zeros((n, n), dtype=int)
    order, rows = np.argsort(dist, axis=1), np.arange(n)
    for r in range(1, n):          # in order of distance: a viewpoint's predecessor is done before it
        b = order[:, r]
        ok = np.isfinite(dist[rows, b])
        hops[rows[ok], b[ok]] = hops[rows[ok], pred[rows[ok], b[ok]]] + 1
    return dist, hops


def sample_paths(house: House, n: int, rng: random.Random | int, min_edges: int = 4, max_edges: int = 6,
                 min_length: float = 4.0, max_length: float = 20.0, cross_floor: float = 0.22,
                 exclude: set = frozenset()) -> list[tuple[list[str], float]]:
    """Up to `n` distinct (shortest path, start heading) pairs like R2R's: 4-6 edges drawn uniformly,
    4-20 m, never starting or ending on the stairs, a share `cross_floor` of them between floors
    where the house has two (about 70% of houses: ~13% of all paths, R2R's share); (start, goal) pairs
    in `exclude` are skipped."""
    if not isinstance(rng, random.Random):
        rng = random.Random(rng)
    g = house.graph
    vps = g.viewpoints
    dist, hops = _geodesic_hops(house)
    floor = np.array([house.info[vp].floor for vp in vps])
    end = np.array([house.info[vp].kind != "stairs" for vp in vps])
    ok = end[:, None] & end[None, :] & (dist >= min_length) & (dist <= max_length)
    groups: dict[tuple[int, bool], list[tuple[int, int]]] = {}
    for a, b in zip(*np.nonzero(ok & (hops >= min_edges) & (hops <= max_edges))):
        if (vps[a], vps[b]) not in exclude:
            groups.setdefault((int(hops[a, b]), bool(floor[a] != floor[b])), []).append((int(a), int(b)))
    for pairs in groups.values():
        rng.shuffle(pairs)
    out: list[tuple[list[str], float]] = []
    while len(out) < n:
        cross = rng.random() < cross_floor
        want = [(rng.randint(min_edges, max_edges), cross)] + [(k, c) for c in (cross, not cross)
                                                                for k in range(min_edges, max_edges + 1)]
        key = next((k for k in want if groups.get(k)), None)
        if key is None:
            break
        a, b = groups[key].pop()
        out.append((g.shortest_path(vps[a], vps[b]), rng.uniform(0.0, 2 * math.pi)))
    return out


def make_episodes(house: House, paths: Sequence[tuple[list[str], float]], path_ids: Sequence[int],
                  seed: int | str = 0, n_instructions: int = 3) -> list[Episode]:
    """Episodes `f"{path_id}_{k}"`, `n_instructions` per path, with their sub-instruction alignment."""
    out = []
    for (path, heading), pid in zip(paths, path_ids):
        facts = analyse_route(house, path, heading)
        dist = round(house.graph.path_length(path), 4)
        for k in range(n_instructions):
            text, subs = describe_route(facts, random.Random(f"{seed}/{house.scan}/{pid}/{k}"))
            out.append(Episode(instr_id=f"{pid}_{k}", path_id=int(pid), scan=house.scan, path=list(path),
                               heading=float(heading), instruction=text, distance=dist, sub_instructions=subs))
    return out


# ---------------------------------------------------------------------------------- phenomena
#: the phenomena a route's facts can be stripped of (`without_phenomenon`); the others (stairs, rooms
#: entered, "until") belong to the path or to a wording, not to a fact the generator may drop
PAIRABLE_PHENOMENA = ("direction", "landmark", "attribute", "relative_side", "ordinal", "counting")


def _bare(m: Mark | None) -> Mark | None:
    return None if m is None else Mark(m.id, m.type, None, None, None, m.side)


def without_phenomenon(facts: RouteFacts, phenomenon: str) -> RouteFacts:
    """The route's facts with those that let a sentence carry `phenomenon` removed (a copy)."""
    import copy

    if phenomenon not in PAIRABLE_PHENOMENA:
        raise DataError(f"no facts to strip for phenomenon {phenomenon!r}: one of {', '.join(PAIRABLE_PHENOMENA)}")
    f = copy.deepcopy(facts)
    for leg in f.legs:
        if phenomenon == "direction":
            leg.turn = leg.inner_turn = 0.0
        elif phenomenon == "landmark":
            leg.passed, leg.between, leg.content = [], None, None
        elif phenomenon == "attribute":
            leg.passed = [_bare(m) for m in leg.passed]
            leg.between = (_bare(leg.between[0]), _bare(leg.between[1])) if leg.between else None
            leg.content = _bare(leg.content)
            leg.flooring = leg.walls = leg.corridor_shape = None
        elif phenomenon == "relative_side":
            leg.passed = []
            leg.door_ordinal, leg.doors_other_side = None, 0
        elif phenomenon == "ordinal":
            leg.door_ordinal = None
        elif phenomenon == "counting":
            leg.doors_other_side = 0
            if leg.content_count > 1:
                leg.content, leg.content_count = None, 1
    if phenomenon == "landmark":
        f.goal_near = f.goal_facing = f.goal_side = None
    elif phenomenon == "attribute":
        f.goal_near, f.goal_facing, f.goal_side = _bare(f.goal_near), _bare(f.goal_facing), _bare(f.goal_side)
    elif phenomenon == "relative_side":
        f.goal_side = None
    return f
