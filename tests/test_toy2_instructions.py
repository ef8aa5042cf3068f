"""Toy instructions v2: exact alignment, R2R-like paths, the statistics' targets, and every checked phrase
true of the house (ordinals, attributes, sides, facings, stairs, content-named rooms, doorways), each
re-measured here on the scene with its own geometry."""
from __future__ import annotations

import json
import math
import re

import numpy as np
import pytest

from lana_explain.cli import main
from lana_explain.data.language_stats import words
from lana_explain.world import load_world
from lana_explain.world.toy2 import toy2_house
from lana_explain.world.toy2.catalog import ROOM_TYPES, size_word
from lana_explain.world.toy2.language import _SYN

ORD = {"second": 2, "third": 3, "fourth": 4, "fifth": 5}
STAIRS_RE = re.compile(r"\b(?:(up|down|climb|descend) (?:the |both |the two |two )?(?:flights of )?"
                       r"(?:stairs|staircase|stairway|steps)|take (?:the |both |the two |two )?(?:flights of )?"
                       r"(?:stairs|staircase|stairway|steps) (up|down))\b")


@pytest.fixture(scope="module")
def world():
    return load_world("toy2")


@pytest.fixture(scope="module")
def episodes(world):
    return world.episodes("val_unseen")


def _forms() -> tuple[dict[str, set[str]], dict[str, str]]:
    """Surface form -> object types it may name; attribute surface form -> canonical attribute."""
    from lana_explain.world.toy2.catalog import COLOURS, MATERIALS, OBJECTS

    objects: dict[str, set[str]] = {t: {t} for t in OBJECTS}
    attrs = {a: a for a in (*COLOURS, *MATERIALS, "large", "small")}
    for canon, opts in _SYN.items():
        for form, _w in opts:
            if canon in OBJECTS:
                objects.setdefault(form, set()).add(canon)
            elif canon in attrs:
                attrs[form] = canon
    return objects, attrs


OBJECT_FORMS, ATTR_FORMS = _forms()
_OBJ_RE = "|".join(sorted(map(re.escape, OBJECT_FORMS), key=len, reverse=True))
_ATTR_RE = "|".join(sorted(map(re.escape, ATTR_FORMS), key=len, reverse=True))
NP = re.compile(rf"\bthe ((?:(?:{_ATTR_RE}) )*)({_OBJ_RE})\b")


_ROOM_FORMS = set(ROOM_TYPES) | {f for t, opts in _SYN.items() if t in ROOM_TYPES for f, _ in opts}
DOORWAY_RE = re.compile(r"(?:doorway of|door to|entrance to) the ("
                        + "|".join(sorted(map(re.escape, _ROOM_FORMS), key=len, reverse=True)) + r")\b")


def _attrs_of(prefix: str) -> set[str]:
    out, rest = set(), prefix.strip()
    while rest:
        m = re.match(rf"({_ATTR_RE})( |$)", rest)
        assert m, rest
        out.add(ATTR_FORMS[m.group(1)])
        rest = rest[m.end():]
    return out


def _fits(o, attrs: set[str]) -> bool:
    have = {o.colour, o.material, size_word(o.type, o.size)}
    return attrs <= have


def _span_rooms(house, path, s, e) -> set[str]:
    return {r for vp in path[s:e + 1] for r in house.info[vp].rooms}


def _headings(house, path) -> list[float]:
    p = [house.graph.position(v) for v in path]
    hs = [math.atan2(b[0] - a[0], b[1] - a[1]) for a, b in zip(p[:-1], p[1:])]
    return hs + [hs[-1]]          # at the goal: the last move's heading


def _bearing(house, vp, heading, obj) -> float:
    p = house.graph.position(vp)
    b = math.atan2(obj.position[0] - p[0], obj.position[1] - p[1]) - heading
    return (b + math.pi) % (2 * math.pi) - math.pi


def test_alignment_exact(episodes):
    for e in episodes:
        subs = e.sub_instructions
        assert subs and subs[0].start == 0 and subs[-1].end == len(e.path) - 1, e.instr_id
        assert all(a.end == b.start for a, b in zip(subs[:-1], subs[1:])), e.instr_id
        assert all(s.start < s.end for s in subs), e.instr_id
        assert e.instruction == " ".join(s.text for s in subs)


def test_paths_like_r2r(world):
    eps = {e.path_id: e for e in world.episodes("train")}.values()
    n_vp = [len(e.path) for e in eps]
    lengths = [world.graph(e.scan).path_length(e.path) for e in eps]
    cross = np.mean([len({world.graph(e.scan).position(v)[2] // 3.0 for v in e.path}) > 1 for e in eps])
    print(f"path viewpoints {np.mean(n_vp):.2f}, length {np.mean(lengths):.2f} m (max {max(lengths):.1f}), "
          f"floor-crossing {cross:.3f}")
    assert set(n_vp) <= {5, 6, 7} and 5.7 <= np.mean(n_vp) <= 6.3
    assert max(lengths) <= 20.0 and 8.0 <= np.mean(lengths) <= 12.0
    assert 0.09 <= cross <= 0.18          # R2R: ~13%


def test_lengths_vary(episodes):
    n = [len(words(e.instruction)) for e in episodes]
    assert min(n) >= 5 and max(n) <= 100
    assert np.mean([x < 15 for x in n]) >= 0.03 and np.mean([x > 50 for x in n]) >= 0.03


def test_deterministic():
    from lana_explain.world.toy2 import toy2_world

    a = toy2_world(3, n_train=1, n_val_unseen=1, n_test=1).episodes("val_unseen")
    b = toy2_world(3, n_train=1, n_val_unseen=1, n_test=1).episodes("val_unseen")
    assert [e.instruction for e in a] == [e.instruction for e in b] and len(a) == 120


TARGETS = {"share_ordinal": 0.059 / 2, "share_first_last": 0.105 / 2, "share_counting": 0.097 / 2,
           "share_until": 0.071 / 2, "share_attribute_landmark": 0.25 / 2, "share_relative_side": 0.38 / 2}


@pytest.mark.parametrize("name", ["toy", "toy2"])      # toy: the default world (v2 houses, its own seed space)
def test_statistics_meet_targets(capsys, name):
    assert main(["world", "--world", name, "--split", "train", "--json"]) == 0
    train = json.loads(capsys.readouterr().out)
    assert main(["world", "--world", name, "--split", "val_unseen", "--json"]) == 0
    unseen = json.loads(capsys.readouterr().out)
    print(name, "train", train, f"\n{name} val_unseen", unseen)
    assert train["vocabulary"] >= 600
    assert train["top30_trigram_share"] <= 0.15
    assert unseen["sentences_seen_in_train"] <= 0.30
    for key, floor in TARGETS.items():
        assert train[key] >= floor, key
    assert 3.6 <= train["mean_degree"] <= 4.4


def test_object_phrases_are_true(world, episodes):
    """"the white sofa": some sofa the span's rooms hold is white (and every named object exists)."""
    checked = 0
    for e in episodes:
        h = toy2_house(world, e.scan)
        for s in e.sub_instructions:
            rooms = _span_rooms(h, e.path, s.start, s.end)
            objs = [o for o in h.scene.objects if o.room in rooms]
            for m in NP.finditer(s.text.lower()):
                attrs, types = _attrs_of(m.group(1)), OBJECT_FORMS[m.group(2)]
                if "stairs" in types:
                    continue
                assert any(o.type in types and _fits(o, attrs) for o in objs), (e.instr_id, m.group(0), s.text)
                checked += bool(attrs)
    assert checked >= 500


def test_sides_and_facings_are_true(world, episodes):
    """"with the X on your left" holds at some viewpoint of the span, facing along the route;
    "stop facing the X" has an X within 30 deg of the last heading."""
    side_re = re.compile(rf"the ((?:(?:{_ATTR_RE}) )*)({_OBJ_RE}) (?:is )?(?:on|to|at|off to|just to) your (left|right)")
    face_re = re.compile(rf"facing the ((?:(?:{_ATTR_RE}) )*)({_OBJ_RE})\b")
    n_side = n_face = 0
    for e in episodes:
        h = toy2_house(world, e.scan)
        heads = _headings(h, e.path)
        for s in e.sub_instructions:
            text = s.text.lower()
            rooms = _span_rooms(h, e.path, s.start, s.end)
            for m in side_re.finditer(text):
                attrs, types, side = _attrs_of(m.group(1)), OBJECT_FORMS[m.group(2)], m.group(3)
                sign = 1 if side == "right" else -1
                ok = any(o.type in types and o.room in rooms and _fits(o, attrs)
                         and 5 <= sign * math.degrees(_bearing(h, e.path[k], heads[k], o)) <= 175
                         for o in h.scene.objects for k in range(s.start, s.end + 1))
                assert ok, (e.instr_id, m.group(0), s.text)
                n_side += 1
            for m in face_re.finditer(text):
                attrs, types = _attrs_of(m.group(1)), OBJECT_FORMS[m.group(2)]
                goal = e.path[-1]
                ok = any(o.type in types and _fits(o, attrs) and o.room == h.info[goal].room
                         and abs(math.degrees(_bearing(h, goal, heads[-1], o))) <= 30
                         for o in h.scene.objects)
                assert ok and s is e.sub_instructions[-1], (e.instr_id, m.group(0), s.text)
                n_face += 1
    assert n_side >= 300 and n_face >= 50


def _corridor_count(h, e, s) -> tuple[str, int, int, int]:
    """For the corridor door a span leaves by: its side of the travel direction, the doors before it on
    its wall, after it on its wall, and before it on the other wall (doors, not openings), counted
    along the corridor from the viewpoint where the span starts."""
    k_exit = max(k for k in range(s.start, s.end + 1) if h.info[e.path[k]].kind == "door")
    door = next(d for d in h.scene.doors if d.id == h.info[e.path[k_exit]].door)
    hall = next(h.scene.room(r) for r in door.rooms if h.scene.room(r).type in ("hallway", "landing"))
    axis = 0 if hall.x1 - hall.x0 >= hall.y1 - hall.y0 else 1
    start = h.graph.position(e.path[s.start])[axis]
    sgn = 1.0 if door.position[axis] > start else -1.0
    wall = door.position[1 - axis]
    doors = [d for d in h.scene.doors if hall.id in d.rooms and d.kind == "door" and d.id != door.id
             and d.id != h.info[e.path[s.start]].door]
    along = [(sgn * (d.position[axis] - start), abs(d.position[1 - axis] - wall) < 1e-6) for d in doors]
    te = sgn * (door.position[axis] - start)
    before = sum(1 for t, same in along if same and 0 < t < te)
    after = sum(1 for t, same in along if same and t > te)
    other = sum(1 for t, same in along if not same and 0 < t < te)
    # left of the travel direction: +y when walking +x, -x when walking +y
    centre = (hall.y0 + hall.y1) / 2 if axis == 0 else (hall.x0 + hall.x1) / 2
    left = (wall > centre) if axis == 0 else (wall < centre)
    left = left if sgn > 0 else not left
    return ("left" if left else "right"), before, after, other


def test_door_ordinals_and_counts_are_true(world, episodes):
    """"the third door on the left", "the last door on the right", "pass two doors on your right",
    "pass the first two doors on the left and take the third": counted again here along the walls."""
    what = r"(?:door|doorway|room)s?"
    ord_re = re.compile(rf"\b(first|second|third|fourth|fifth|last) {what} (?:on|to) (?:the|your) (left|right)")
    first_n = re.compile(rf"pass the first (two|three|four) {what} (?:on|to) (?:the|your) (left|right) and \w+(?: \w+)? the "
                         r"(third|fourth|fifth)")
    pass_re = re.compile(r"(?:pass|walk past|go past) (two|three|four|five) doors (?:on|to|at|off to|just to) your (left|right)")
    num = {"two": 2, "three": 3, "four": 4, "five": 5}
    n = {"ordinal": 0, "first_n": 0, "pass": 0}
    for e in episodes:
        h = toy2_house(world, e.scan)
        for s in e.sub_instructions:
            t = s.text.lower()
            for m in first_n.finditer(t):
                side, before, _after, _other = _corridor_count(h, e, s)
                assert side == m.group(2) and before == num[m.group(1)] and ORD[m.group(3)] == before + 1, (e.instr_id, t)
                n["first_n"] += 1
            for m in ord_re.finditer(t):
                word, said = m.groups()
                if first_n.search(t) and word == "first":
                    continue
                side, before, after, _other = _corridor_count(h, e, s)
                assert said == side, (e.instr_id, t)
                if word == "last":
                    assert after == 0, (e.instr_id, t)
                else:
                    assert before + 1 == (1 if word == "first" else ORD[word]), (e.instr_id, t, before)
                n["ordinal"] += 1
            for m in pass_re.finditer(t):
                side, _before, _after, other = _corridor_count(h, e, s)
                assert m.group(2) != side and other == num[m.group(1)], (e.instr_id, t, other)
                n["pass"] += 1
    print(n)
    assert n["ordinal"] >= 40 and n["first_n"] >= 3 and n["pass"] >= 5


def test_counted_doorways_and_contents_are_true(world, episodes):
    """"walk through two doorways into the kitchen": two doorway viewpoints inside the span; "the room
    with the two armchairs": a room of the span holds exactly two."""
    through = re.compile(r"through (two|three|four|five) (?:doorways|doors) (?:into|to)")
    contents = re.compile(rf"with the (two|three|four|five) ({_OBJ_RE})(?:s|es)?\b")
    num = {"two": 2, "three": 3, "four": 4, "five": 5}
    n = [0, 0]
    for e in episodes + world.episodes("train")[:4000]:
        h = toy2_house(world, e.scan)
        for s in e.sub_instructions:
            t = s.text.lower()
            for m in through.finditer(t):
                inside = sum(h.info[v].kind == "door" for v in e.path[s.start + 1:s.end])
                assert inside == num[m.group(1)], (e.instr_id, t)
                n[0] += 1
            for m in contents.finditer(t):
                types = OBJECT_FORMS[m.group(2)]
                rooms = _span_rooms(h, e.path, s.start, s.end)
                counts = [sum(o.room == r and o.type in types for o in h.scene.objects) for r in rooms]
                assert num[m.group(1)] in counts, (e.instr_id, t)
                n[1] += 1
    print(n)
    assert n[0] >= 5 and n[1] >= 5


def test_stairs_rooms_and_doorways_are_true(world, episodes):
    n = {"stairs": 0, "content": 0, "doorway": 0}
    room_re = re.compile(rf"the (?:room|[a-z]+(?: room)?) with the (?:(?:{_ATTR_RE}) )*(?:two |three )?({_OBJ_RE})")
    for e in episodes:
        h = toy2_house(world, e.scan)
        z = [h.graph.position(v)[2] for v in e.path]
        for s in e.sub_instructions:
            t = s.text.lower()
            for m in STAIRS_RE.finditer(t):
                up = (m.group(1) or m.group(2)) in ("up", "climb")
                rise = z[s.end] - z[s.start]
                assert (rise > 1.0) if up else (rise < -1.0), (e.instr_id, t)
                n["stairs"] += 1
            if "flights" in t:
                assert any(h.info[v].kind == "stairs" for v in e.path[s.start:s.end + 1])
            for m in room_re.finditer(t):
                types = OBJECT_FORMS.get(m.group(1)) or {m.group(1).rstrip("s")}
                rooms = _span_rooms(h, e.path, s.start, s.end)
                assert any(o.room in rooms and o.type in types for o in h.scene.objects), (e.instr_id, m.group(0))
                n["content"] += 1
        m = DOORWAY_RE.search(e.sub_instructions[-1].text.lower())
        if m and h.info[e.path[-1]].kind == "door":
            names = {t for t, opts in _SYN.items() for f, _ in opts if f == m.group(1)} | {m.group(1)}
            assert names & {h.scene.room(r).type for r in h.info[e.path[-1]].rooms}, (e.instr_id, m.group(0))
            n["doorway"] += 1
    print(n)
    assert n["stairs"] >= 30 and n["content"] >= 50 and n["doorway"] >= 20


def test_stops_just_inside_are_true(world, episodes):
    """"stop just inside the kitchen": the goal is the first viewpoint of the kitchen past its doorway."""
    from lana_explain.world.toy2.language import _STOP

    stops = "|".join(sorted((re.escape(w) for w, _ in _STOP), key=len, reverse=True))
    # the stop clause only ("stop just inside the kitchen"); "As soon as you enter the kitchen, walk to ..."
    # opens a leg that goes on, and is checked by the leg tests
    inside = re.compile(rf"\b(?:{stops}) (?:just inside|as soon as you enter|right after you enter|one step into) the ("
                        + "|".join(sorted(map(re.escape, _ROOM_FORMS), key=len, reverse=True)) + r")\b")
    n = 0
    for e in episodes:
        h = toy2_house(world, e.scan)
        for m in inside.finditer(e.sub_instructions[-1].text.lower()):
            goal, before = h.info[e.path[-1]], h.info[e.path[-2]]
            names = {t for t, opts in _SYN.items() for f, _ in opts if f == m.group(1)} | {m.group(1)}
            assert before.kind == "door" and goal.kind == "room" and goal.room in before.rooms, (e.instr_id, m.group(0))
            assert h.scene.room(goal.room).type in names, (e.instr_id, m.group(0))
            n += 1
    assert n >= 10


def test_augmented_training_paths_are_new_train_house_paths():
    from lana_explain.errors import ConfigError
    from lana_explain.world.toy2 import toy2_world
    from lana_explain.world.toy2.world import AUG_PATH_ID_BASE, toy2_augmented_episodes

    w = toy2_world(3, n_train=2, n_val_unseen=1, n_test=1, train_paths=10, val_seen_paths=4)
    aug = toy2_augmented_episodes(w, 25)
    assert len(aug) == 2 * 25 * 3 and {e.scan for e in aug} == set(w.split_scans("train"))
    held = {(e.scan, e.path[0], e.path[-1]) for s in ("train", "val_seen") for e in w.episodes(s)}
    assert not held & {(e.scan, e.path[0], e.path[-1]) for e in aug}       # never a train / val_seen pair
    assert all(AUG_PATH_ID_BASE <= e.path_id < AUG_PATH_ID_BASE + 10_000_000 for e in aug)
    test_alignment_exact(aug)
    again = toy2_augmented_episodes(toy2_world(3, n_train=2, n_val_unseen=1, n_test=1, train_paths=10,
                                               val_seen_paths=4), 25)
    assert [e.instruction for e in again] == [e.instruction for e in aug]    # from the seed alone
    assert toy2_augmented_episodes(w, 0) == []
    with pytest.raises(ConfigError, match=r"\[0, 999\]"):
        toy2_augmented_episodes(w, 1000)
    with pytest.raises(ConfigError, match="world plain is not a toy2 world"):
        toy2_augmented_episodes(_not_toy2(), 5)


def _not_toy2():
    from lana_explain.world.world import World

    return World(name="plain", scans=[], graph_loader=lambda scan: None, splits={})
