"""R2R-like paths and instructions for toy houses, with sub-instruction <-> path-step alignment.

Paths are shortest paths of 4-6 edges and 5-20 m between two viewpoints of a house (never starting or
ending on the stairs), with a random start heading. Each path gets instructions in English from a
small grammar with a shared core and controlled variation:

- The route is cut into *legs* at doorways and around the stairs: leg j covers path indices
  [b_j, b_{j+1}] (consecutive legs share their boundary viewpoint), one sentence = one
  `SubInstruction(text, start=b_j, end=b_{j+1})`, in order, covering the whole path.
- Turns come from the geometry: the heading change at each viewpoint (at the start, relative to the
  start heading; then between consecutive moves); consecutive turns of one sign are summed, and a
  sum of at least 45 deg (30 deg at the start) becomes "turn left" (< 0, counter-clockwise) or
  "turn right" (> 0, clockwise, as the relative heading convention says); 135 deg or more at the
  start is "turn around"; 30-50 deg at the start is "turn slightly left/right".
- A leg says what happens in its room: leaving the start room ("walk out of the bedroom"), going
  down the hallway or through a room, up / down the stairs, entering the last room and stopping
  ("enter the kitchen and stop next to the fridge"). Landmarks (the most salient object near the
  leg, the object nearest the goal) are chosen from the geometry once per path and mentioned by each
  instruction with some probability; verbs have a canonical form (most frequent) and synonyms.
"""
from __future__ import annotations

import math
import random
from dataclasses import dataclass
from typing import TYPE_CHECKING, Sequence

import numpy as np

from ..errors import DataError
from .episodes import Episode, SubInstruction

if TYPE_CHECKING:
    from ..world.toyhouse import ToyHouse

__all__ = ["TurnEvent", "Leg", "turn_events", "route_legs", "describe_path", "sample_paths", "make_episodes",
           "turn_word"]

_DEG = math.pi / 180


# ------------------------------------------------------------------------------------- geometry
@dataclass(frozen=True)
class TurnEvent:
    """A turn starting at path index `index`, of `angle` radians (> 0 clockwise = right)."""

    index: int
    angle: float

    @property
    def word(self) -> str:
        return turn_word(self.angle, at_start=self.index == 0)


def turn_word(angle: float, at_start: bool = False) -> str:
    """"left", "right", "slightly left", "slightly right" or "around" for a heading change."""
    a = abs(angle)
    side = "right" if angle > 0 else "left"
    if at_start and a >= 135 * _DEG:
        return "around"
    if at_start and a < 50 * _DEG:
        return f"slightly {side}"
    return side


def _wrap(a: float) -> float:
    return (a + math.pi) % (2 * math.pi) - math.pi


def move_headings(positions: np.ndarray) -> list[float]:
    """Absolute heading (clockwise from +y) of each move between consecutive positions."""
    d = np.diff(np.asarray(positions, dtype=float), axis=0)
    return [math.atan2(float(x), float(y)) % (2 * math.pi) for x, y in d[:, :2]]


def turn_events(positions: np.ndarray, start_heading: float, straight: float = 20 * _DEG,
                threshold: float = 45 * _DEG, start_threshold: float = 30 * _DEG) -> list[TurnEvent]:
    """Turns along a path: at the start relative to `start_heading`, then between moves."""
    heads = move_headings(positions)
    if not heads:
        return []
    deltas = [_wrap(heads[0] - start_heading)] + [_wrap(b - a) for a, b in zip(heads[:-1], heads[1:])]
    events: list[TurnEvent] = []
    if abs(deltas[0]) >= start_threshold:
        events.append(TurnEvent(0, deltas[0]))
    acc, first = 0.0, None
    for i, d in enumerate(deltas[1:], start=1):
        if abs(d) < straight or (first is not None and (d > 0) != (acc > 0)):
            if first is not None and abs(acc) >= threshold:
                events.append(TurnEvent(first, acc))
            acc, first = 0.0, None
            if abs(d) < straight:
                continue
        if first is None:
            first = i
        acc += d
    if first is not None and abs(acc) >= threshold:
        events.append(TurnEvent(first, acc))
    return events


@dataclass(frozen=True)
class Leg:
    """A piece of a route: `kind` "room" or "stairs"; path indices start..end (inclusive)."""

    kind: str
    start: int
    end: int
    room: str | None = None            # room id of a room leg
    direction: str | None = None       # "up" / "down" for stairs


def route_legs(house: "ToyHouse", path: Sequence[str]) -> list[Leg]:
    """Cut a path into legs at doorway viewpoints and around runs of stairs viewpoints."""
    n = len(path) - 1
    kinds = [house.info[vp].kind for vp in path]
    cuts: list[tuple[int, int, str]] = []     # (start, end, kind) of stairs runs
    i = 0
    while i <= n:
        if kinds[i] == "stairs":
            j = i
            while j + 1 <= n and kinds[j + 1] == "stairs":
                j += 1
            cuts.append((max(i - 1, 0), min(j + 1, n), "stairs"))
            i = j + 1
        else:
            i += 1
    bounds = {0, n}
    for i in range(1, n):
        if kinds[i] == "door":
            bounds.add(i)
    for i in range(n):   # viewpoints of two rooms joined directly across a wide opening
        if kinds[i] == "room" and kinds[i + 1] == "room" and house.info[path[i]].room != house.info[path[i + 1]].room:
            bounds.add(i + 1)
            if i + 1 == n:
                bounds.add(i)
    for s, e, _ in cuts:
        bounds.update((s, e))
    b = sorted(bounds)
    legs: list[Leg] = []
    for s, e in zip(b[:-1], b[1:]):
        if any(cs == s and ce == e for cs, ce, _ in cuts):
            z0, z1 = house.graph.position(path[s])[2], house.graph.position(path[e])[2]
            legs.append(Leg("stairs", s, e, direction="up" if z1 > z0 else "down"))
            continue
        room = None
        first, last = s == b[0], e == b[-1]
        order = ([e] if last else []) + ([s] if first else []) + list(range(s + 1, e)) + [s, e]
        for k in order:
            if kinds[k] == "room":
                room = house.info[path[k]].room
                break
        if room is None:     # door to door or door to stairs: take the room both ends share
            common = set(house.info[path[s]].rooms) & set(house.info[path[e]].rooms)
            room = sorted(common)[0] if common else house.info[path[e]].room
        legs.append(Leg("room", s, e, room=room))
    if not legs:       # a path of one viewpoint
        legs.append(Leg("room", 0, 0, room=house.info[path[0]].room))
    return legs


def _landmarks(house: "ToyHouse", room: str, points: list[np.ndarray], radius: float,
               exclude: set[str] = frozenset()) -> list[str]:
    """Object types of `room` within `radius` (horizontal, from the object's edge) of any of `points`,
    most salient first (salience / (0.5 m + distance)); each type once."""
    from ..world.toyhouse import OBJECT_SALIENCE

    scored: dict[str, float] = {}
    for o in house.scene.objects:
        if o.room != room or o.type in exclude or o.type in ("rug", "railing"):
            continue
        p = np.asarray(o.position[:2])
        d = min(float(np.linalg.norm(p - q[:2])) for q in points) if points else math.inf
        d = max(0.0, d - max(o.size[0], o.size[1]) / 2)
        if d <= radius:
            sc = OBJECT_SALIENCE[o.type] / (0.5 + d)
            scored[o.type] = max(scored.get(o.type, 0.0), sc)
    return sorted(scored, key=lambda t: (-scored[t], t))


def _landmark(house: "ToyHouse", room: str, points: list[np.ndarray], radius: float,
              exclude: set[str] = frozenset()) -> str | None:
    """The most salient object type of `room` near `points` (see `_landmarks`), or None."""
    found = _landmarks(house, room, points, radius, exclude)
    return found[0] if found else None


# ------------------------------------------------------------------------------------- language
def _pick(rng: random.Random, options: Sequence[tuple[str, float]]) -> str:
    r = rng.random() * sum(w for _, w in options)
    for text, w in options:
        r -= w
        if r <= 0:
            return text
    return options[-1][0]


def _room_name(rng: random.Random, rtype: str) -> str:
    if rtype == "hallway":
        return _pick(rng, (("hallway", 0.7), ("hall", 0.2), ("corridor", 0.1)))
    return rtype


def _turn_phrase(rng: random.Random, word: str) -> str:
    if word == "around":
        return _pick(rng, (("turn around", 0.8), ("turn back", 0.2)))
    if word.startswith("slightly"):
        side = word.split()[1]
        return _pick(rng, ((f"turn {word}", 0.6), (f"bear {side}", 0.2), (f"veer {side}", 0.2)))
    return _pick(rng, ((f"turn {word}", 0.7), (f"go {word}", 0.1), (f"take a {word}", 0.1),
                       (f"make a {word}", 0.1)))


def _join(clauses: list[str], rng: random.Random | None = None) -> str:
    if len(clauses) == 1:
        return clauses[0]
    last = " and " if rng is None or rng.random() < 0.8 else ", then "
    return ", ".join(clauses[:-1]) + last + clauses[-1]


def _sentence(text: str) -> str:
    return text[0].upper() + text[1:] + "."


def _plan_route(house: "ToyHouse", path: Sequence[str], heading: float) -> dict:
    """Everything the sentences say, computed once per path (deterministic from the geometry)."""
    g = house.graph
    pos = np.stack([g.position(vp) for vp in path]) if path else np.zeros((0, 3))
    legs = route_legs(house, path)
    events = turn_events(pos, heading)
    rooms = {r.id: r for r in house.scene.rooms}
    goal_info = house.info[path[-1]]
    goal_obj = None
    if goal_info.kind == "room":
        goal_obj = _landmark(house, goal_info.room, [pos[-1]], 1.6)
    marks = []
    for j, leg in enumerate(legs):
        mark = None
        if leg.kind == "room" and leg.end - leg.start >= 1:
            inner = [pos[k] for k in range(leg.start + (0 if j == 0 else 1), leg.end)
                     if house.info[path[k]].kind == "room"]
            if j == len(legs) - 1:
                inner = inner[:-1] if goal_info.kind == "room" else inner
            if inner:
                mark = _landmarks(house, leg.room, inner, 1.2, exclude={goal_obj} if goal_obj else set())[:2]
        marks.append(mark or None)
    leg_events: list[list[TurnEvent]] = [[] for _ in legs]
    for ev in events:
        for j, leg in enumerate(legs):
            if leg.start <= ev.index < leg.end or (j == len(legs) - 1 and ev.index == leg.end):
                leg_events[j].append(ev)
                break
    return {"legs": legs, "events": leg_events, "marks": marks, "goal_obj": goal_obj, "rooms": rooms,
            "goal_info": goal_info, "path": list(path)}


def _walk(rng: random.Random) -> str:
    return _pick(rng, (("walk", 0.6), ("go", 0.25), ("head", 0.15)))


def _leg_sentence(rng: random.Random, house: "ToyHouse", plan: dict, j: int, landmark_p: float,
                  stop_landmark_p: float) -> str:
    legs: list[Leg] = plan["legs"]
    leg = legs[j]
    first, last = j == 0, j == len(legs) - 1
    path = plan["path"]
    rooms = plan["rooms"]
    evs: list[TurnEvent] = plan["events"][j]
    pre = [e for e in evs if e.index == leg.start]
    post = [e for e in evs if e.index != leg.start][:2]
    clauses: list[str] = [_turn_phrase(rng, e.word) for e in pre]
    once = ""
    marks = plan["marks"][j] or []
    mark = None
    if marks and rng.random() < landmark_p:
        mark = marks[1] if len(marks) > 1 and rng.random() < 0.2 else marks[0]
    start_kind = house.info[path[leg.start]].kind
    then = (not first) and not pre and rng.random() < 0.15

    if leg.kind == "stairs":
        verb = "up" if leg.direction == "up" else "down"
        main = _pick(rng, ((f"{_walk(rng)} {verb} the stairs", 0.8), (f"take the stairs {verb}", 0.1),
                           ("climb the stairs" if verb == "up" else "descend the stairs", 0.1)))
        clauses.append(main)
        clauses += [_turn_phrase(rng, e.word) for e in post]
        if last:
            where = "top" if leg.direction == "up" else "bottom"
            clauses.append(_pick(rng, ((f"stop at the {where} of the stairs", 0.6),
                                       (f"wait at the {where} of the stairs", 0.3),
                                       (f"stop at the {where}", 0.1))))
        text = _join(clauses, rng)
        return _sentence(("then " if then else "") + text)

    rtype = rooms[leg.room].type
    name = _room_name(rng, rtype)
    past = (" " + _pick(rng, ((f"past the {mark}", 0.75), (f"passing the {mark}", 0.25)))) if mark else ""
    if first and not last and start_kind != "door":
        # leaving the start room
        if mark and rng.random() < 0.4:
            main = f"{_walk(rng)} past the {mark} and " + _pick(rng, ((f"out of the {name}", 0.6),
                                                                      (f"exit the {name}", 0.4)))
        else:
            main = _pick(rng, ((f"{_walk(rng)} out of the {name}", 0.5), (f"exit the {name}", 0.3),
                               (f"leave the {name}", 0.2))) + past
    elif not last:
        if rtype == "hallway":
            main = _pick(rng, ((f"{_walk(rng)} down the {name}", 0.6), (f"continue down the {name}", 0.2),
                               (f"{_walk(rng)} along the {name}", 0.2))) + past
        elif first:
            main = _pick(rng, ((f"{_walk(rng)} into the {name}", 0.7), (f"enter the {name}", 0.3))) + past
        else:
            main = _pick(rng, ((f"{_walk(rng)} through the {name}", 0.6), (f"cross the {name}", 0.2),
                               (f"{_walk(rng)} across the {name}", 0.2))) + past
    else:
        prev = house.info[path[leg.start - 1]] if leg.start > 0 else None
        entering = start_kind == "door" or house.info[path[leg.start]].room != leg.room or \
            (prev is not None and prev.kind == "room" and prev.room != leg.room)
        if first and start_kind != "door" or not first and not entering:
            # the whole path stays in one room (or ends in its doorway), or goes on after the stairs
            if rtype == "hallway":
                main = _pick(rng, ((f"{_walk(rng)} down the {name}", 0.7), (f"{_walk(rng)} along the {name}", 0.3)))
            else:
                main = _pick(rng, ((f"{_walk(rng)} across the {name}", 0.6),
                                   (f"{_walk(rng)} through the {name}", 0.2), (f"cross the {name}", 0.2)))
            main += past
        else:
            main = _pick(rng, ((f"enter the {name}", 0.4), (f"{_walk(rng)} into the {name}", 0.6))) + past
    if pre and not first and not last and rng.random() < 0.15:
        once = f"once in the {name}, "      # "Once in the hallway, turn left and walk down it"
        main = main.replace(f"the {name}", "it", 1)
    clauses.append(main)
    clauses += [_turn_phrase(rng, e.word) for e in post]
    tail = ""
    if last:
        gi = plan["goal_info"]
        obj = plan["goal_obj"]
        if gi.kind == "door":
            other = [r for r in gi.rooms if r != leg.room]
            oname = _room_name(rng, rooms[other[0]].type) if other else name
            stop = _pick(rng, ((f"stop in the doorway of the {oname}", 0.5),
                               (f"stop at the door to the {oname}", 0.3),
                               (f"wait in the doorway of the {oname}", 0.2)))
        elif obj and rng.random() < stop_landmark_p:
            stop = _pick(rng, ((f"stop next to the {obj}", 0.45), (f"wait by the {obj}", 0.15),
                               (f"stop in front of the {obj}", 0.15), (f"stop near the {obj}", 0.15),
                               (f"wait next to the {obj}", 0.1)))
        else:
            stop = _pick(rng, (("stop", 0.5), ("wait there", 0.3), ("stop there", 0.2)))
        if rng.random() < 0.2 and stop not in ("stop", "stop there", "wait there"):
            tail = " " + _sentence(stop)       # "Enter the kitchen. Stop next to the fridge."
        else:
            clauses.append(stop)
    text = _join(clauses, rng)
    return _sentence(once + ("then " if then else "") + text) + tail


def describe_path(house: "ToyHouse", path: Sequence[str], heading: float, rng: random.Random | int | None = None,
                  landmark_p: float = 0.55, stop_landmark_p: float = 0.85, plan: dict | None = None
                  ) -> tuple[str, list[SubInstruction]]:
    """An instruction for `path` (starting at `heading`) and its sub-instructions (one per leg)."""
    if not path:
        raise DataError(f"scan {house.scan}: cannot describe an empty path")
    if not isinstance(rng, random.Random):
        rng = random.Random(rng)
    plan = plan or _plan_route(house, path, heading)
    subs = []
    for j, leg in enumerate(plan["legs"]):
        text = _leg_sentence(rng, house, plan, j, landmark_p, stop_landmark_p)
        subs.append(SubInstruction(text=text, start=leg.start, end=leg.end))
    return " ".join(s.text for s in subs), subs


# ------------------------------------------------------------------------------------- sampling
def sample_paths(house: "ToyHouse", n: int, rng: random.Random | int, min_edges: int = 4, max_edges: int = 6,
                 min_length: float = 5.0, max_length: float = 20.0, exclude: set = frozenset(),
                 max_tries: int | None = None) -> list[tuple[list[str], float]]:
    """Up to `n` distinct R2R-like (path, start heading) pairs: shortest paths with `min_edges` ..
    `max_edges` edges and `min_length` .. `max_length` metres, not starting or ending on the stairs;
    (start, goal) pairs in `exclude` are skipped. The number of edges is drawn uniformly first."""
    if not isinstance(rng, random.Random):
        rng = random.Random(rng)
    g = house.graph.compute_shortest_paths()
    ends = [vp for vp in g.viewpoints if house.info[vp].kind != "stairs"]
    out: list[tuple[list[str], float]] = []
    seen = set(exclude)
    tries = 0
    max_tries = max_tries or 200 * n + 1000
    want = rng.randint(min_edges, max_edges)
    while len(out) < n and tries < max_tries:
        tries += 1
        a, b = rng.choice(ends), rng.choice(ends)
        if a == b or (a, b) in seen:
            continue
        path = g.shortest_path(a, b)
        edges = len(path) - 1
        if edges != want and tries % 50 != 0:
            continue
        if not (min_edges <= edges <= max_edges):
            continue
        length = g.path_length(path)
        if not (min_length <= length <= max_length):
            continue
        seen.add((a, b))
        out.append((path, rng.uniform(0.0, 2 * math.pi)))
        want = rng.randint(min_edges, max_edges)
    return out


def make_episodes(house: "ToyHouse", paths: Sequence[tuple[list[str], float]], path_ids: Sequence[int],
                  seed: int | str = 0, n_instructions: int = 3) -> list[Episode]:
    """Episodes `f"{path_id}_{k}"` with `n_instructions` instructions per path and their alignment."""
    out = []
    for (path, heading), pid in zip(paths, path_ids):
        plan = _plan_route(house, path, heading)
        dist = round(house.graph.path_length(path), 4)
        for k in range(n_instructions):
            rng = random.Random(f"{seed}/{house.scan}/{pid}/{k}")
            text, subs = describe_path(house, path, heading, rng, plan=plan)
            out.append(Episode(instr_id=f"{pid}_{k}", path_id=int(pid), scan=house.scan, path=list(path),
                               heading=float(heading), instruction=text, distance=dist, sub_instructions=subs))
    return out
