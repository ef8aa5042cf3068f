"""The claim checker: a route description, claim by claim, judged against the world's ground truth.

It lives with the metrics (as CIDEr-D does) because it is one: the Explainer stores its verdicts beside
every report (`explain.claims` re-exports it), and the speaker's truth-reward training stage
(`agent.self_critical`) scores sampled descriptions with it, the speaker itself seeing only its inputs.

A report (the speaker's own words for a route r_s..r_t) is parsed into claims, each with its kind, its
word span [start, end), a verdict and the evidence that decided it:

- ``room``: a room named (by type or synonym: "hall", "restroom", "lounge", ...) outside any event
  below: true when a viewpoint of the route stands in a room of that type.
- ``enter`` / ``exit`` / ``pass`` / ``start``, in route order: "enter X" (into, walk to, reach) holds at
  a viewpoint in X reached from outside X or from a doorway of X; "walk out of X" (exit, leave) once the
  route has been in X and then outside it or on its threshold (a doorway of X, after a viewpoint inside
  it); "walk down / through / across / along X" at a viewpoint in X; "starting in X" at the first
  viewpoint. Events are matched in the order they are told ("B after you A" tells A first), each at or
  after where the previous one began (an exit begins with the stay in X it ends, so "leave the bedroom,
  turning a little right" may tell a turn made on the way out after the exit); an event that happened
  only before it is false, "out of order"; one turn of the route backs one turn claim.
- ``flooring`` / ``walls`` / ``shape``: "the tiled hallway", "the kitchen with white walls", "the long
  hallway" — of the room instance its event matched (any visited room of that type otherwise).
- ``object``: an object with its attributes (colour, material, size; "the room with the piano", "the
  two armchairs"): true when an instance of that type with those attributes (and that count) stands in a
  room the route has reached; ``side``: "with the sofa on your left" — the object lies on that side of
  some move of the route; ``between``: one on each side of a move.
- ``turn``: direction and rough size (slight 15-75 deg, plain >= 40 deg, sharp >= 90 deg, around >=
  120 deg) against the heading change at some step (also summed over consecutive turns one way), in order.
- ``stairs``: up or down, against the height change of the route (>= 1 m, >= 2.7 m for "two flights"),
  in order; "until you reach the stairs": a viewpoint on or next to the stairs.
- ``door``: "walk until you reach the doorway", "take the second door on the left": a doorway
  viewpoint on the route, in order; ``door_order``: the ordinal or count of such a phrase ("second",
  "pass two doors"), left ``unverifiable``.
- ``stop``: a stop or wait claim: true only where the route has ended; ``stop_near`` / ``stop_facing`` /
  ``stop_side`` (the last viewpoint within 2 m of the object's footprint; within 45 deg of the last
  heading and 5 m; 45-135 deg to that side and 4 m), ``doorway`` ("stop in the doorway of X": the last
  viewpoint is a doorway of a room of type X) and ``inside`` ("stop just inside X": it is in X, entered).

A world without ground truth for a kind gives ``unverifiable``, never ``true``: rooms need region
labels or a scene, objects a scene, floorings and walls a toy house, doorways a toy house's viewpoint
kinds. The lexicon (`LEXICON`: rooms, objects, attributes and their synonyms: the toy generator's, the
Matterport3D region names, plurals) is the one that reports, failure tags and the checker share.
Knowledge of the world only judges the words here; it never reaches the speaker.
"""
from __future__ import annotations

import math
import weakref
from dataclasses import dataclass, field
from typing import Sequence

import numpy as np

from ..world.toy2.catalog import CLUTTER, COLOURS, MATERIALS, OBJECTS, ROOM_TYPES
from ..world.toy2.language import FLOOR_ADJECTIVES, SYNONYMS
from ..world.world import World

__all__ = ["Claim", "CLAIM_KINDS", "VERDICTS", "LEXICON", "ROOM_NAMES", "OBJECT_NAMES", "MATTERPORT_REGIONS", "SceneTruth",
           "scene_truth", "check_words", "room_type", "room_mentions", "object_mentions"]

CLAIM_KINDS = ("room", "enter", "exit", "pass", "start", "flooring", "walls", "shape", "object", "side", "between",
               "turn", "stairs", "door", "door_order", "stop", "stop_near", "stop_facing", "stop_side", "doorway", "inside")
VERDICTS = ("true", "false", "unverifiable")

#: Matterport3D region codes (house_segmentations) -> room type
MATTERPORT_REGIONS = {"a": "bathroom", "b": "bedroom", "c": "closet", "d": "dining room", "e": "entryway",
                      "h": "hallway", "k": "kitchen", "l": "living room", "o": "office", "r": "laundry room",
                      "s": "stairs", "g": "garage", "x": "gym", "u": "storeroom", "f": "family room", "t": "toilet",
                      "p": "porch", "j": "lounge", "w": "workout room"}
#: further room names (Matterport3D / R2R usage) beside the generator's synonyms
_MORE_ROOM_NAMES = {"bathroom": ("toilet room", "powder room"), "bedroom": ("bed room", "guest room", "master bedroom"),
                    "closet": ("walk-in closet", "wardrobe room"), "entryway": ("lobby", "entry hall"),
                    "laundry room": ("mudroom",), "living room": ("living area",), "office": (),
                    "garage": ("garage",), "gym": ("gym", "exercise room"), "storeroom": ("storeroom", "storage room", "pantry"),
                    "hallway": ("hall way",)}
CORRIDOR_TYPES = ("hallway", "landing")


def _tok(text: str) -> tuple[str, ...]:
    from ..data.vocab import tokenize

    return tuple(tokenize(text))


def _plural(name: str) -> str:
    head, _, last = name.rpartition(" ")
    if last.endswith("s"):
        pass
    elif last.endswith(("x", "ch", "sh")):
        last += "es"
    elif last.endswith("f"):
        last = last[:-1] + "ves"
    elif last.endswith("y") and last[-2:-1] not in tuple("aeiou"):
        last = last[:-1] + "ies"
    else:
        last += "s"
    return f"{head} {last}" if head else last


def _build_lexicon() -> dict[tuple[str, ...], tuple[str, str]]:
    """phrase (tokens) -> (category, value); categories below, longest phrase wins at a position."""
    lex: dict[tuple[str, ...], tuple[str, str]] = {}

    def put(phrase: str, cat: str, value: str, overwrite: bool = False) -> None:
        key = _tok(phrase)
        if key and (overwrite or key not in lex):
            lex[key] = (cat, value)

    rooms = [t for t in ROOM_TYPES if t != "stairs"] + ["garage", "gym", "storeroom"]
    for t in rooms:
        put(t, "room", t)
    for t in rooms:
        for name, _ in SYNONYMS.get(t, ()):
            put(name, "room", t)
        for name in _MORE_ROOM_NAMES.get(t, ()):
            put(name, "room", t)
    for t in OBJECTS:
        if t in ("stairs",):
            continue
        put(t, "object", t)
        put(_plural(t), "object", t)
        for name, _ in SYNONYMS.get(t, ()):
            put(name, "object", t)
            put(_plural(name), "object", t)
    for t in CLUTTER:
        put(t, "object", t)
        put(_plural(t), "object", t)
    for c in COLOURS:
        put(c, "colour", c)
        for name, _ in SYNONYMS.get(c, ()):
            put(name, "colour", c)
    for m in MATERIALS:
        put(m, "material", m)
        for name, _ in SYNONYMS.get(m, ()):
            put(name, "material", m)
    put("carpeted", "material", "carpet")
    for flooring, adj in FLOOR_ADJECTIVES.items():
        put(adj, "floor_adj", flooring, overwrite=True)
    for w in ("large", "big"):
        put(w, "size", "large")
    for w in ("small",):
        put(w, "size", "small")
    for w in ("long", "short", "narrow"):
        put(w, "shape", w)
    for w in ("room", "area", "space"):
        put(w, "generic_room", w)
    for w in ("floor", "flooring", "floors"):
        put(w, "floor_noun", w)
    for w in ("walls", "wall"):
        put(w, "walls_noun", w)
    for w in ("stairs", "staircase", "stairway", "steps", "stair", "flight of stairs", "flights of stairs",
              "upstairs", "downstairs"):
        put(w, "stairs_noun", w, overwrite=True)
    for w in ("door", "doorway", "doorframe", "door frame", "threshold", "opening", "archway", "gap in the wall",
              "doors", "doorways"):
        put(w, "door_noun", w, overwrite=True)
    for w in ("two", "three", "four", "five"):
        put(w, "number", str(("two", "three", "four", "five").index(w) + 2))
    for w in ("first", "second", "third", "fourth", "fifth", "last", "next"):
        put(w, "ordinal", w)
    for w in ("left", "right"):
        put(w, "side", w)
    # stop claims (the generator's and R2R's): a phrase of its own
    for w in ("stop", "stops", "stopping", "stopped", "wait", "waiting", "halt", "come to a stop", "stand", "standing",
              "pause", "remain", "stay", "stand still", "freeze", "you have arrived", "that is your goal",
              "you are done", "this is your destination", "you have reached your goal", "you made it",
              "mission complete", "that's it"):
        put(w, "stop", w, overwrite=True)
    cues = {
        "exit": ("out of", "exit", "exits", "exiting", "leave", "leaving", "get out of"),
        "enter": ("into", "enter", "enters", "entering", "to", "reach", "get to", "come to", "arrive at", "are at",
                  "and into"),
        "pass": ("down", "along", "through", "across", "cross", "crossing", "follow", "up", "in", "past", "passing",
                 "by", "going past", "go past", "walk past", "pass", "pass through"),
        "start": ("starting in", "start in", "begin in", "beginning in"),
        "doorway": ("doorway of", "door of", "door to", "doorway to", "entrance to", "entrance of", "just outside",
                    "outside", "outside of", "entrance"),
        "inside": ("just inside", "inside", "as soon as you enter", "right after you enter", "one step into",
                   "after you enter", "once you enter", "just after you enter"),
        "near": ("next to", "right next to", "beside", "near", "close to", "just by", "adjacent to", "alongside",
                 "right by"),
        "facing": ("facing", "directly facing", "in front of", "looking at", "opposite", "straight ahead"),
        "between": ("between", "in between"),
        "with": ("with", "keeping", "so that"),
    }
    for role, phrases in cues.items():
        for p in phrases:
            put(p, "cue", role, overwrite=True)
    for p in ("a few steps", "a little", "the other way", "all the way"):
        put(p, "filler", p, overwrite=True)
    return lex


LEXICON: dict[tuple[str, ...], tuple[str, str]] = _build_lexicon()
_MAX_PHRASE = max(len(k) for k in LEXICON)
#: room name (tokens) -> room type; object name (tokens) -> object type
ROOM_NAMES = {k: v for k, (c, v) in LEXICON.items() if c == "room"}
OBJECT_NAMES = {k: v for k, (c, v) in LEXICON.items() if c == "object"}


def room_type(label: str | None) -> str | None:
    """A region label as a room type (Matterport3D codes, underscores)."""
    if label is None:
        return None
    return MATTERPORT_REGIONS.get(label, label).replace("_", " ")


@dataclass
class Claim:
    """One claim of a report: its kind, its words [start, end), a verdict (true / false / unverifiable) and
    the evidence that decided it (viewpoints, rooms, angles)."""

    kind: str
    words: list
    verdict: str
    evidence: dict = field(default_factory=dict)


# ------------------------------------------------------------------------------------ ground truth
@dataclass
class SceneTruth:
    """What one scan lets a claim be judged by. Per viewpoint: its position, the rooms it stands in
    (ids; a doorway stands in both), their types, its kind ("room", "door", "stairs"; None unknown).
    Per room: type, flooring, walls, footprint (w, d). Objects: (type, room, position, size, colour,
    material, size word). `has_*` say which kinds of claim the scan can judge."""

    scan: str
    positions: dict
    rooms: dict
    kinds: dict
    room_types: dict
    flooring: dict
    walls: dict
    footprint: dict
    objects: list
    neighbours: dict
    has_rooms: bool
    has_objects: bool
    has_appearance: bool
    has_kinds: bool

    def types_at(self, vp: str) -> set:
        return {self.room_types[r] for r in self.rooms.get(vp, ())}


_TRUTHS: "weakref.WeakKeyDictionary[World, dict]" = weakref.WeakKeyDictionary()


def scene_truth(world: World, scan: str) -> SceneTruth:
    """The SceneTruth of `scan`, built once per world and scan: a toy house gives all of it; another
    world its region labels (each label a room) and, where it has a scene, its rooms and objects."""
    cache = _TRUTHS.setdefault(world, {})
    if scan not in cache:
        cache[scan] = _build_truth(world, scan)
    return cache[scan]


def _build_truth(world: World, scan: str) -> SceneTruth:
    from ..errors import ConfigError
    from ..world.toy2 import toy2_house
    from ..world.toy2.catalog import size_word

    g = world.graph(scan)
    positions = {v: np.asarray(g.position(v), float) for v in g.viewpoints}
    neighbours = {v: tuple(g.neighbors(v)) for v in g.viewpoints}
    try:
        house = toy2_house(world, scan)
    except ConfigError:
        house = None
    scene = world.scene(scan)
    rooms, kinds, types, flooring, walls, footprint = {}, {}, {}, {}, {}, {}
    if house is not None:
        for r in house.scene.rooms:
            types[r.id] = r.type
            footprint[r.id] = (r.x1 - r.x0, r.y1 - r.y0)
        flooring, walls = dict(house.flooring), dict(house.wall_colour)
        for v in g.viewpoints:
            info = house.info[v]
            kinds[v] = info.kind
            rooms[v] = tuple(info.rooms) if info.kind != "stairs" else ("stairs",)
        types["stairs"] = "stairs"
    elif scene is not None and scene.rooms:
        for r in scene.rooms:
            types[r.id] = r.type
            footprint[r.id] = (r.x1 - r.x0, r.y1 - r.y0)
        for v in g.viewpoints:
            room = scene.room_at(positions[v])
            rooms[v] = (room.id,) if room is not None else ()
            kinds[v] = None
    else:
        regions = world.regions(scan) or {}
        for v in g.viewpoints:
            t = room_type(regions.get(v))
            rooms[v] = (f"region:{t}",) if t else ()
            if t:
                types[f"region:{t}"] = t
            kinds[v] = None
    objects = []
    if scene is not None:
        for o in scene.objects:
            objects.append((o.type, o.room, np.asarray(o.position, float), tuple(o.size), o.colour, o.material,
                            size_word(o.type, o.size)))
    return SceneTruth(scan=scan, positions=positions, rooms=rooms, kinds=kinds, room_types=types, flooring=flooring,
                      walls=walls, footprint=footprint, objects=objects, neighbours=neighbours,
                      has_rooms=bool(types), has_objects=bool(objects), has_appearance=bool(flooring),
                      has_kinds=house is not None)


# ------------------------------------------------------------------------------------------ parsing
@dataclass
class _Item:
    start: int
    end: int
    cat: str
    value: str


def _items(words: Sequence[str]) -> list[_Item]:
    """Longest-match phrases of `LEXICON` over the words; other words are items of category "word"."""
    out, i, n = [], 0, len(words)
    while i < n:
        for k in range(min(_MAX_PHRASE, n - i), 0, -1):
            hit = LEXICON.get(tuple(words[i:i + k]))
            if hit:
                out.append(_Item(i, i + k, *hit))
                i += k
                break
        else:
            w = words[i]
            out.append(_Item(i, i + 1, "punct" if w in ".,;:!?" else "word", w))
            i += 1
    return out


@dataclass
class _NP:
    """A noun phrase: "the large white sofa", "the carpeted hallway with white walls", "the room with the piano"."""

    start: int
    end: int
    head: str                      # room | object | generic_room | stairs | door
    value: str | None              # room or object type
    head_span: tuple[int, int]
    attrs: list                    # (cat, value, span) before the head
    count: int | None = None
    content: "_NP | None" = None   # "with the piano"
    floor: tuple | None = None     # ("tiled", span) from "with the tiled floor"
    wall: tuple | None = None      # ("white", span) from "with white walls"


_HEADS = {"room": "room", "object": "object", "generic_room": "generic_room", "stairs_noun": "stairs",
          "door_noun": "door"}
_DETS = {"the", "a", "an", "your", "this", "that", "its"}


def _np_at(items: list[_Item], k: int) -> tuple[_NP | None, int]:
    """The noun phrase starting at item k (a determiner, a number, attributes, then a head), and the
    index after it; (None, k) if none starts there."""
    j, n = k, len(items)
    if j < n and items[j].cat == "word" and items[j].value in _DETS:
        j += 1
    count = None
    if j < n and items[j].cat == "number":
        count = int(items[j].value)
        j += 1
    attrs = []
    while j < n and items[j].cat in ("colour", "material", "size", "floor_adj", "shape"):
        attrs.append((items[j].cat, items[j].value, (items[j].start, items[j].end)))
        j += 1
    if j >= n or items[j].cat not in _HEADS or (j == k and items[j].cat == "generic_room"):
        return None, k
    h = items[j]
    np_ = _NP(items[k].start, h.end, _HEADS[h.cat], h.value if h.cat in ("room", "object") else None,
              (h.start, h.end), attrs, count)
    j += 1
    # "with the piano (in it)", "with the tiled floor", "with white walls"
    if np_.head in ("room", "generic_room") and j < n and items[j].cat == "cue" and items[j].value == "with":
        m = j + 1
        if m < n and items[m].cat == "word" and items[m].value in _DETS:
            m += 1
        if m + 1 < n and items[m].cat in ("material", "floor_adj", "colour") and items[m + 1].cat == "floor_noun":
            np_.floor = (items[m].value, (items[j].start, items[m + 1].end))
            np_.end, j = items[m + 1].end, m + 2
        elif m + 1 < n and items[m].cat == "colour" and items[m + 1].cat == "walls_noun":
            np_.wall = (items[m].value, (items[j].start, items[m + 1].end))
            np_.end, j = items[m + 1].end, m + 2
        else:
            inner, after = _np_at(items, j + 1)
            if inner is not None and inner.head == "object" and not _side_follows(items, after):
                np_.content, np_.end, j = inner, inner.end, after
                if j + 1 < n and items[j].value == "in" and items[j + 1].value == "it":
                    np_.end, j = items[j + 1].end, j + 2
    return np_, j


def _side_follows(items: list[_Item], j: int) -> str | None:
    """"on your left", "to the right", "off to your left", "is on your right": the side, else None."""
    m = j
    while m < len(items) and items[m].cat in ("word", "cue") and items[m].value in (
            "is", "on", "to", "at", "off", "just", "your", "the", "enter"):
        m += 1
        if m - j > 4:
            break
    if m < len(items) and items[m].cat == "side" and m > j:
        return items[m].value
    return None


def _side_end(items: list[_Item], j: int) -> int:
    m = j
    while m < len(items) and items[m].cat != "side":
        m += 1
    return m + 1


# turns: token patterns, "S" the side slot; (pattern, size)
_TURNS = [(p.split(), size) for p, size in (
    ("turn around", "around"), ("turn back", "around"), ("face the other way", "around"), ("do a u - turn", "around"),
    ("turn all the way around", "around"), ("spin around", "around"), ("turn round", "around"), ("u - turn", "around"),
    ("turn slightly S", "slight"), ("bear S", "slight"), ("veer S", "slight"), ("turn a little to the S", "slight"),
    ("turn a little to your S", "slight"), ("angle S", "slight"), ("make a slight S", "slight"),
    ("take a slight S", "slight"), ("curve S", "slight"), ("slight S", "slight"), ("slightly S", "slight"),
    ("turn sharply S", "sharp"), ("make a sharp S", "sharp"), ("take a hard S", "sharp"), ("turn sharp S", "sharp"),
    ("sharp S", "sharp"), ("hard S", "sharp"),
    ("make a S turn", "plain"), ("turn to your S", "plain"), ("turn to the S", "plain"), ("turn S", "plain"),
    ("take a S", "plain"), ("make a S", "plain"), ("go S", "plain"), ("hang a S", "plain"), ("swing S", "plain"),
    ("pivot S", "plain"), ("turns S", "plain"), ("turning S", "plain"))]
_TURN_BANDS = {"slight": (15.0, 75.0), "plain": (40.0, 181.0), "sharp": (90.0, 181.0), "around": (120.0, 181.0)}


def _turn_at(words: Sequence[str], i: int) -> tuple[int, str, str | None] | None:
    """(end, size, side) of a turn phrase starting at word i."""
    for pat, size in _TURNS:
        if i + len(pat) > len(words):
            continue
        side = None
        for a, b in zip(pat, words[i:i + len(pat)]):
            if a == "S":
                if b not in ("left", "right"):
                    break
                side = b
            elif a != b:
                break
        else:
            return i + len(pat), size, side
    return None


_SEPARATORS = {".", ";", "!", "?"}


def _sentences(words: Sequence[str]) -> list[tuple[int, int]]:
    out, s = [], 0
    for i, w in enumerate(words):
        if w in _SEPARATORS:
            if i > s:
                out.append((s, i))
            s = i + 1
    if s < len(words):
        out.append((s, len(words)))
    return out


def _tell_order(words: Sequence[str]) -> list[int]:
    """Rank of each word in the order the route is told: "B after you A" tells A before B."""
    rank = list(range(len(words)))
    for s, e in _sentences(words):
        for p in range(s + 1, e - 1):
            if words[p] == "after" and words[p + 1] == "you" and words[p - 1] not in ("right", "just") \
                    and not (p + 2 < e and words[p + 2] in ("enter", "reach")) and words[s] not in ("after", "once"):
                tail = list(range(p, e))
                head = list(range(s, p))
                for r, w in enumerate(tail + head):
                    rank[w] = s + r
                break
    return rank


@dataclass
class _Pending:
    kind: str
    span: tuple[int, int]
    rank: int
    data: dict


def _parse(words: Sequence[str]) -> list[_Pending]:
    """The claims of a report, unjudged, with their tell-order rank."""
    items = _items(words)
    rank = _tell_order(words)
    stops = [it.start for it in items if it.cat == "stop"]
    sentences = _sentences(words)

    def sentence_of(i: int) -> tuple[int, int]:
        return next(((s, e) for s, e in sentences if s <= i < e), (i, i + 1))

    def after_stop(i: int) -> bool:
        """A stop word before word i in its sentence ("stop next to the sofa"), and no "after you" between
        them (that tells what came before the stop)."""
        s, _ = sentence_of(i)
        return any(s <= j < i and not any(words[m] == "after" and words[m + 1] == "you" for m in range(j, i - 1))
                   for j in stops)

    def before_stop(i: int) -> bool:
        """A stop word after word i in its sentence ("walk until you reach the sofa and stop")."""
        s, e = sentence_of(i)
        return any(i < j < e for j in stops)

    out: list[_Pending] = []
    k, n = 0, len(items)
    used_turn_until = -1
    while k < n:
        it = items[k]
        if it.start < used_turn_until:
            k += 1
            continue
        turn = _turn_at(words, it.start)
        if turn is not None and (turn[2] is not None or turn[1] == "around"):
            end, size, side = turn
            out.append(_Pending("turn", (it.start, end), rank[it.start], {"size": size, "side": side}))
            used_turn_until = end
            k += 1
            continue
        if it.cat == "stop":
            out.append(_Pending("stop", (it.start, it.end), rank[it.start], {"word": it.value}))
            k += 1
            continue
        if it.cat == "ordinal" or (it.cat == "number" and k + 1 < n and items[k + 1].cat == "door_noun"):
            m = k + 1
            while m < n and items[m].cat not in ("door_noun", "punct", "stop", "cue") and m - k < 4:
                m += 1
            if m < n and items[m].cat == "door_noun":
                end = items[m].end
                side = _side_follows(items, m + 1)
                if side:
                    end = items[_side_end(items, m + 1) - 1].end
                if it.cat == "ordinal":       # "take the second door on the left": a doorway reached, in order
                    out.append(_Pending("door", (it.start, end), rank[it.start], {"reach": True}))
                out.append(_Pending("door_order", (it.start, end), rank[it.start], {"ordinal": it.value}))
                k = m + 1
                continue
        role = None
        if it.cat == "cue":
            role = it.value
            k2 = k + 1
        else:
            k2 = k
        np_, after = _np_at(items, k2)
        if np_ is None:
            k += 1
            continue
        start = it.start if role else np_.start
        stopping = after_stop(np_.start) or (role == "enter" and np_.head == "object" and before_stop(np_.start))
        side = _side_follows(items, after) if np_.head in ("object", "door") else None
        side_end = items[_side_end(items, after) - 1].end if side else None
        out.extend(_np_claims(np_, role, start, rank[start], stopping, side, side_end))
        if role == "between":
            # "between the bed and the desk": the second object
            if after < n and items[after].value == "and":
                second, after2 = _np_at(items, after + 1)
                if second is not None and second.head == "object":
                    out.extend(_np_claims(second, None, second.start, rank[second.start], stopping, None, None))
                    out.append(_Pending("between", (start, second.end), rank[start],
                                        {"objects": [_object_spec(np_), _object_spec(second)]}))
                    after = after2
        k = max(after, k + 1)
    _stairs_claims(words, items, rank, out)
    return out


def _object_spec(np_: _NP) -> dict:
    spec = {"type": np_.value}
    for cat, value, _ in np_.attrs:
        if cat in ("colour", "material", "size"):
            spec[cat] = value
        elif cat == "floor_adj":            # "tiled shower": a material
            spec["material"] = value
    if np_.count:
        spec["count"] = np_.count
    return spec


def _np_claims(np_: _NP, role: str | None, start: int, rank: int, stopping: bool, side: str | None,
               side_end: int | None) -> list[_Pending]:
    out: list[_Pending] = []
    if np_.head == "object":
        spec = _object_spec(np_)
        span = (np_.start, np_.end)
        if stopping and role in ("near", "facing", "with"):
            kind = {"near": "stop_near", "facing": "stop_facing", "with": "stop_side"}[role]
            if kind != "stop_side" or side:     # "stop with the sofa" (no side): only the object claim below
                out.append(_Pending(kind, (start, side_end or np_.end), rank, {"object": spec, "side": side}))
                return out
        elif stopping and role == "enter":          # "walk until you reach the sofa and stop"
            out.append(_Pending("stop_near", (start, np_.end), rank, {"object": spec}))
            return out
        out.append(_Pending("object", span, rank, {"object": spec}))
        if side and not stopping:
            out.append(_Pending("side", (start, side_end), rank, {"object": spec, "side": side}))
        return out
    if np_.head == "stairs":
        if role in ("enter", "near"):                   # "until you reach the stairs", "near the stairs"
            out.append(_Pending("stairs", (start, np_.end), rank, {"direction": None, "reach": True}))
        return out
    if np_.head == "door":
        if np_.count is not None:                       # "pass two doors on your right"
            out.append(_Pending("door_order", (start, side_end or np_.end), rank, {"count": np_.count}))
        elif role in ("enter", "pass", "near"):
            out.append(_Pending("door", (start, np_.end), rank, {"reach": True}))
        return out
    # rooms
    rtype = np_.value                               # None for "the room with ..."
    kind = {"exit": "exit", "enter": "enter", "pass": "pass", "start": "start", "doorway": "doorway",
            "inside": "inside"}.get(role or "", "room")
    span = (start, np_.head_span[1])
    room = {"type": rtype}
    mods = []
    for cat, value, sp in np_.attrs:
        if cat == "floor_adj" or (cat == "material" and value in ("carpet", "tiled", "wooden", "marble", "stone",
                                                                   "concrete")):
            mods.append(("flooring", value, sp))
        elif cat == "colour":
            mods.append(("walls", value, sp))
        elif cat == "shape":
            mods.append(("shape", value, sp))
    if np_.floor:
        mods.append(("flooring", np_.floor[0], np_.floor[1]))
    if np_.wall:
        mods.append(("walls", np_.wall[0], np_.wall[1]))
    content = _object_spec(np_.content) if np_.content is not None else None
    if rtype is not None or content is not None:
        out.append(_Pending(kind, span, rank, {"room": room, "mods": [(m, v) for m, v, _ in mods],
                                                 "content": content}))
    event = out[0] if out else None
    for m, v, sp in mods:
        out.append(_Pending(m, sp, rank, {"room": room, "value": v, "of": event}))
    if content is not None:
        out.append(_Pending("object", (np_.content.start, np_.content.end), rank,
                            {"object": content, "in_room_of": event}))
    return out


_STAIRS_UP = {"up", "upstairs", "climb", "ascend", "top"}
_STAIRS_DOWN = {"down", "downstairs", "descend", "bottom"}


def _stairs_claims(words: Sequence[str], items: list[_Item], rank: list[int], out: list[_Pending]) -> None:
    """Stairs with a direction: "walk up the two flights of stairs", "take the stairs down", "go upstairs"."""
    for s, e in _sentences(words):
        for it in items:
            if it.cat != "stairs_noun" or not s <= it.start < e:
                continue
            if any(p.kind == "stairs" and p.span[0] <= it.start < p.span[1] for p in out):
                continue
            lo, hi = it.start, it.end
            direction = None
            if it.value in ("upstairs", "downstairs"):
                direction = "up" if it.value == "upstairs" else "down"
            for j in list(range(it.start - 1, max(s, it.start - 6) - 1, -1)) + list(range(it.end, min(e, it.end + 4))):
                w = words[j]
                if w in (",", "and", "then") and j > it.start:
                    break
                if w in _STAIRS_UP or w in _STAIRS_DOWN:
                    direction = direction or ("up" if w in _STAIRS_UP else "down")
                    lo, hi = min(lo, j), max(hi, j + 1)
            if direction is None:
                continue
            flights = any(words[j] in ("two", "both", "flights") for j in range(lo, hi))
            out.append(_Pending("stairs", (lo, hi), rank[lo], {"direction": direction, "full": flights}))


# ------------------------------------------------------------------------------------------ judging
@dataclass
class _Route:
    truth: SceneTruth
    path: list
    heading: float
    ended: bool

    def __post_init__(self) -> None:
        self.pos = np.stack([self.truth.positions[v] for v in self.path])
        self.rooms = [set(self.truth.rooms.get(v, ())) for v in self.path]
        self.moves = [math.atan2(*(self.pos[k + 1, :2] - self.pos[k, :2])) % (2 * math.pi)
                      for k in range(len(self.path) - 1)]

    def reached_rooms(self) -> set:
        return set().union(*self.rooms) if self.rooms else set()

    def final_heading(self) -> float:
        return self.moves[-1] if self.moves else self.heading


def _wrap(a: float) -> float:
    return (a + math.pi) % (2 * math.pi) - math.pi


def _room_hits(route: _Route, kind: str, rtype: str | None) -> list[tuple[int, str, int]]:
    """(order index, room id, event index) where an event of `kind` about a room of type `rtype` (None:
    any room but corridors) holds. The event index is where it is complete (the viewpoint in X for
    enter / pass, the first one outside X or on its threshold for exit); the order index where it
    begins (for an exit, the start of the stay in X it ends), so that what happens on the way out of X
    ("leave the bedroom, turning a little right") may be told after the exit."""
    t, out = route.truth, []
    ids = {r for r, ty in t.room_types.items() if rtype is None or ty == rtype}
    if rtype is None:
        ids = {r for r in ids if t.room_types[r] not in CORRIDOR_TYPES + ("stairs",)}
    rooms = route.rooms
    for j, here in enumerate(rooms):
        for r in sorted(here & ids):
            if kind in ("pass", "room"):
                out.append((j, r, j))
            elif kind == "start" and j == 0:
                out.append((j, r, j))
            elif kind == "enter" and j > 0 and (r not in rooms[j - 1] or (
                    t.kinds.get(route.path[j - 1]) == "door" and t.kinds.get(route.path[j]) == "room")):
                out.append((j, r, j))       # from outside X, or from its threshold into it
        if kind == "exit" and j > 0:
            for r in sorted(ids & rooms[j - 1]):
                outside = r not in here
                threshold = (t.kinds.get(route.path[j]) == "door" and r in here and t.kinds.get(route.path[j - 1]) == "room")
                if outside or threshold:
                    first = j - 1
                    while first > 0 and r in rooms[first - 1]:
                        first -= 1
                    out.append((first, r, j))
    return out


def _object_instances(route: _Route, spec: dict, rooms: set | None = None) -> tuple[list, list]:
    """(instances of spec's type in `rooms` (default: the rooms reached), those also matching its attributes)."""
    rooms = route.reached_rooms() if rooms is None else rooms
    typed = [o for o in route.truth.objects if o[0] == spec["type"] and o[1] in rooms]
    ok = [o for o in typed if all(spec.get(a) is None or o[i] == spec[a]
                                  for a, i in (("colour", 4), ("material", 5), ("size", 6)))]
    if spec.get("count"):
        by_room: dict = {}
        for o in typed:
            by_room.setdefault(o[1], []).append(o)
        ok = [o for o in ok if len(by_room[o[1]]) == spec["count"]]
    return typed, ok


def _describe_object(o) -> dict:
    return {k: v for k, v in (("type", o[0]), ("room", o[1]), ("colour", o[4]), ("material", o[5]),
                              ("size", o[6])) if v is not None}


def _lateral(route: _Route, q: np.ndarray) -> list[tuple[int, float]]:
    """(move k, signed lateral offset, > 0 left) of point q beside each move it lies alongside."""
    out = []
    for k in range(len(route.path) - 1):
        a, b = route.pos[k, :2], route.pos[k + 1, :2]
        if abs(route.pos[k + 1, 2] - q[2]) > 2.5 and abs(route.pos[k, 2] - q[2]) > 2.5:
            continue
        L = float(np.linalg.norm(b - a))
        if L < 0.3:
            continue
        u = (b - a) / L
        v = q[:2] - a
        t = float(v @ u)
        lat = float(u[0] * v[1] - u[1] * v[0])
        if -0.5 <= t <= L + 0.5 and 0.2 <= abs(lat) <= 3.5:
            out.append((k, lat))
    return out


def _footprint_distance(route: _Route, o, p: np.ndarray) -> float:
    return max(0.0, float(np.linalg.norm(o[2][:2] - p[:2])) - max(o[3][0], o[3][1]) / 2)


def _turn_hits(route: _Route, size: str, side: str | None) -> list[int]:
    """Viewpoint indices k where the heading changes as told (the change into move k, or summed over
    consecutive same-way changes ending there)."""
    lo, hi = _TURN_BANDS[size]
    prev = route.heading
    changes = []
    for k, m in enumerate(route.moves):
        changes.append(_wrap(m - prev))
        prev = m
    out = []
    for k in range(len(changes)):
        acc = 0.0
        for j in range(k, -1, -1):
            d = changes[j]
            if j < k and (abs(d) < math.radians(20) or (d > 0) != (acc > 0)):
                break
            acc += d
            deg = abs(math.degrees(acc))
            way = "right" if acc > 0 else "left"
            if lo <= deg < hi and (side is None or side == way):
                out.append(j)
                break
    return sorted(set(out))


def check_words(words: Sequence[str], truth: SceneTruth, path: Sequence[str], heading: float,
                ended: bool) -> list[Claim]:
    """The claims of a report's `words` about the route `path` (viewpoints, starting at `heading`) that
    has ended (with STOP) or not, judged by `truth` (see the module docstring)."""
    route = _Route(truth, list(path), float(heading), bool(ended))
    pending = _parse(words)
    order = sorted(range(len(pending)), key=lambda i: (pending[i].rank, pending[i].span[0]))
    verdicts: list[tuple[str, dict] | None] = [None] * len(pending)
    matched_room: dict[int, str | None] = {}          # id(event) -> the room instance it matched
    cursor, last_turn = 0, -1
    for i in order:
        p = pending[i]
        if p.kind in ("room", "enter", "exit", "pass", "start"):
            verdicts[i], room, cursor = _judge_room_event(route, p, cursor)
            matched_room[id(p)] = room
        elif p.kind == "turn":
            hits = [k for k in _turn_hits(route, p.data["size"], p.data["side"]) if k > last_turn]
            verdicts[i], cursor = _ordered(hits, cursor, {"size": p.data["size"], "side": p.data["side"]},
                                           route, "no such heading change")
            if verdicts[i][0] == "true":
                last_turn = verdicts[i][1]["index"]      # one turn of the route backs one turn claim
        elif p.kind == "stairs":
            verdicts[i], cursor = _judge_stairs(route, p, cursor)
        elif p.kind == "door_order":
            verdicts[i] = ("unverifiable", {"reason": "door ordinals and counts are not checked"})
        elif p.kind == "door":
            if not truth.has_kinds:
                verdicts[i] = ("unverifiable", {"reason": "the world does not say which viewpoints are doorways"})
            else:
                hits = [j for j, v in enumerate(route.path) if truth.kinds.get(v) == "door"]
                verdicts[i], cursor = _ordered(hits, cursor, {}, route, "no doorway on the route")
    for i, p in enumerate(pending):
        if verdicts[i] is not None:
            continue
        if p.kind in ("flooring", "walls", "shape"):
            verdicts[i] = _judge_room_attribute(route, p, matched_room.get(id(p.data.get("of"))))
        elif p.kind in ("object", "side", "between", "stop_near", "stop_facing", "stop_side"):
            rooms = None
            if p.kind == "object" and p.data.get("in_room_of") is not None:
                r = matched_room.get(id(p.data["in_room_of"]))
                rooms = {r} if r else None
            verdicts[i] = _judge_object(route, p, rooms)
        elif p.kind == "stop":
            verdicts[i] = ("true", {"ended": True}) if route.ended else \
                ("false", {"ended": False, "at": route.path[-1]})
        elif p.kind in ("doorway", "inside"):
            verdicts[i] = _judge_final_room(route, p)
    return [Claim(kind=p.kind, words=[int(p.span[0]), int(p.span[1])], verdict=v[0], evidence=v[1])
            for p, v in zip(pending, verdicts)]


def _ordered(hits: list[int], cursor: int, evidence: dict, route: _Route, none: str) -> tuple[tuple[str, dict], int]:
    later = [j for j in hits if j >= cursor]
    if later:
        return ("true", {**evidence, "at": route.path[later[0]], "index": later[0]}), later[0]
    if hits:
        return ("false", {**evidence, "reason": "out of order", "only_at": [route.path[j] for j in hits][:4]}), cursor
    return ("false", {**evidence, "reason": none}), cursor


def _judge_room_event(route: _Route, p: _Pending, cursor: int):
    """(verdict, evidence), the room instance matched (or None), the new cursor."""
    t = route.truth
    rtype, mods, content = p.data["room"]["type"], p.data["mods"], p.data["content"]
    if not t.has_rooms:
        return ("unverifiable", {"reason": "the world has no room labels for this scan"}), None, cursor
    hits = _room_hits(route, p.kind, rtype)
    if content is not None and not t.has_objects:
        content = None

    def score(r: str) -> int:
        s = sum(_room_has(t, r, m, v) is True for m, v in mods)
        if content is not None:
            s += bool(_object_instances(route, content, {r})[1])
        return s

    window = [h for h in hits if h[0] >= cursor] if p.kind != "room" else hits
    pool = window or hits
    if not pool:
        seen = sorted({t.room_types[r] for rs in route.rooms for r in rs})
        what = {"room": "visit", "pass": "visit"}.get(p.kind, p.kind)
        return ("false", {"room": rtype, "reason": f"no {what} of a {rtype or 'room like that'} on the route",
                          "route_rooms": seen}), None, cursor
    order, r, j = max(pool, key=lambda h: (score(h[1]), -h[0]))
    ev = {"room": rtype or t.room_types[r], "room_id": r, "at": route.path[j], "index": j}
    if not window:
        return ("false", {**ev, "reason": "out of order"}), r, cursor
    return ("true", ev), r, (order if p.kind != "room" else cursor)


def _room_has(t: SceneTruth, r: str, what: str, value: str) -> bool | None:
    if what == "flooring":
        have = t.flooring.get(r)
        return None if have is None else have == value
    if what == "walls":
        have = t.walls.get(r)
        return None if have is None else have == value
    if what == "shape":
        if r not in t.footprint or t.room_types.get(r) not in CORRIDOR_TYPES:
            return None if r not in t.footprint else False
        long_side, short_side = sorted(t.footprint[r], reverse=True)
        return {"long": long_side >= 6.0, "short": long_side <= 4.0, "narrow": short_side <= 2.0}[value]
    return None


def _judge_room_attribute(route: _Route, p: _Pending, room: str | None) -> tuple[str, dict]:
    t = route.truth
    what, value, rtype = p.kind, p.data["value"], p.data["room"]["type"]
    if what in ("flooring", "walls") and not t.has_appearance:
        return "unverifiable", {"reason": f"the world has no {what} for this scan"}
    if what == "shape" and not t.footprint:
        return "unverifiable", {"reason": "the world has no room geometry for this scan"}
    candidates = [room] if room else sorted({r for rs in route.rooms for r in rs
                                             if rtype is None or t.room_types.get(r) == rtype})
    if not candidates:
        return "false", {"value": value, "reason": f"no {rtype or 'room'} on the route"}
    verdicts = [(r, _room_has(t, r, what, value)) for r in candidates]
    if any(v for _, v in verdicts):
        r = next(r for r, v in verdicts if v)
        return "true", {"room_id": r, what: value}
    if all(v is None for _, v in verdicts):
        return "unverifiable", {"reason": f"no {what} known for {', '.join(candidates)}"}
    r = candidates[0]
    have = {"flooring": t.flooring, "walls": t.walls}.get(what, {}).get(r)
    return "false", {"room_id": r, "said": value, "actual": have if what != "shape" else list(t.footprint.get(r, ()))}


def _judge_object(route: _Route, p: _Pending, rooms: set | None) -> tuple[str, dict]:
    t = route.truth
    if not t.has_objects:
        return "unverifiable", {"reason": "the world has no objects for this scan"}
    if p.kind == "between":
        a, b = p.data["objects"]
        la = [(k, lat) for o in _object_instances(route, a)[1] for k, lat in _lateral(route, o[2])]
        lb = [(k, lat) for o in _object_instances(route, b)[1] for k, lat in _lateral(route, o[2])]
        ok = any((x > 0) != (y > 0) for _, x in la for _, y in lb)
        return ("true" if ok else "false"), {"objects": [a["type"], b["type"]]}
    spec = p.data["object"]
    if p.kind in ("stop_near", "stop_facing", "stop_side"):
        return _judge_stop_object(route, p.kind, spec, p.data.get("side"))
    typed, ok = _object_instances(route, spec, rooms)
    if p.kind == "side":
        sides = [(o, k, lat) for o in ok for k, lat in _lateral(route, o[2])]
        want = p.data["side"]
        good = [s for s in sides if (s[2] > 0) == (want == "left")]
        if good:
            o, k, lat = good[0]
            return "true", {"object": _describe_object(o), "move": k, "offset_m": round(abs(lat), 2), "side": want}
        if not ok:
            return "false", {"reason": "no such object in the rooms reached", "object": spec}
        return "false", {"side": want, "reason": "not on that side of any move",
                         "seen": [("left" if lat > 0 else "right") for _, _, lat in sides][:3]}
    if ok:
        return "true", {"object": _describe_object(ok[0])}
    if typed:
        return "false", {"said": spec, "reason": "attributes differ", "found": [_describe_object(o) for o in typed[:3]]}
    elsewhere = [o for o in t.objects if o[0] == spec["type"]]
    return "false", {"said": spec, "reason": "not in a room the route reached" if elsewhere else "not in this house"}


def _judge_stop_object(route: _Route, kind: str, spec: dict, side: str | None) -> tuple[str, dict]:
    p = route.pos[-1]
    h = route.final_heading()
    typed = [o for o in route.truth.objects if o[0] == spec["type"] and abs(o[2][2] - p[2]) < 2.5]
    ok = [o for o in typed if all(spec.get(a) is None or o[i] == spec[a] for a, i in (("colour", 4), ("material", 5),
                                                                                         ("size", 6)))]
    best = None
    for o in ok:
        d = _footprint_distance(route, o, p)
        bearing = math.degrees(_wrap(math.atan2(*(o[2][:2] - p[:2])) - h))
        if kind == "stop_near":
            good = d <= 2.0
        elif kind == "stop_facing":
            good = abs(bearing) <= 45 and d <= 5.0
        else:
            good = 45 <= abs(bearing) <= 135 and d <= 4.0 and ((bearing < 0) == (side == "left"))
        cand = (not good, d, o, bearing)
        if best is None or cand[:2] < best[:2]:
            best = cand
    if best is None:
        return "false", {"said": spec, "reason": "no such object on this floor" if not typed else "attributes differ",
                         "at": route.path[-1]}
    bad, d, o, bearing = best
    return ("false" if bad else "true"), {"object": _describe_object(o), "distance_m": round(d, 2),
                                          "bearing_deg": round(bearing), "at": route.path[-1]}


def _judge_stairs(route: _Route, p: _Pending, cursor: int):
    z = route.pos[:, 2]
    if p.data.get("reach"):
        t = route.truth
        if not t.has_kinds:
            return ("unverifiable", {"reason": "the world does not say which viewpoints are stairs"}), cursor
        hits = [j for j, v in enumerate(route.path)
                if t.kinds.get(v) == "stairs" or any(t.kinds.get(u) == "stairs" for u in t.neighbours.get(v, ()))]
        return _ordered(hits, cursor, {}, route, "the route never comes to the stairs")
    need = 2.7 if p.data.get("full") else 1.0
    sign = 1.0 if p.data["direction"] == "up" else -1.0
    hits = [i for i in range(len(z)) if any(sign * (z[j] - z[i]) >= need for j in range(i + 1, len(z)))]
    ev = {"direction": p.data["direction"], "rise_m": round(float(z.max() - z.min()), 2)}
    return _ordered(hits, cursor, ev, route, f"the route does not go {p.data['direction']} "
                                                          f"{'a floor' if p.data.get('full') else 'stairs'}")


def _judge_final_room(route: _Route, p: _Pending) -> tuple[str, dict]:
    t = route.truth
    rtype = p.data["room"]["type"]
    last = route.path[-1]
    if not t.has_rooms:
        return "unverifiable", {"reason": "the world has no room labels for this scan"}
    if p.kind == "doorway":
        if not t.has_kinds:
            return "unverifiable", {"reason": "the world does not say which viewpoints are doorways"}
        ok = t.kinds.get(last) == "door" and (rtype is None or rtype in t.types_at(last))
        return ("true" if ok else "false"), {"at": last, "kind": t.kinds.get(last), "rooms": sorted(t.types_at(last))}
    hits = [j for _, _, j in _room_hits(route, "enter", rtype)]
    ok = bool(hits) and rtype in t.types_at(last) if rtype else bool(hits)
    return ("true" if ok else "false"), {"at": last, "rooms": sorted(t.types_at(last))}


def room_mentions(words: Sequence[str]) -> list[tuple[int, str]]:
    """(word index, room type) of every room named in `words` (the shared lexicon, longest match)."""
    return [(it.start, it.value) for it in _items(words) if it.cat == "room"]


def object_mentions(words: Sequence[str]) -> list[tuple[int, str]]:
    """(word index, object type) of every object named in `words`."""
    return [(it.start, it.value) for it in _items(words) if it.cat == "object"]
