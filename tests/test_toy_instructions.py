"""Toy instructions: geometry-consistent directions, sub-instruction alignment, paths, variety."""
from __future__ import annotations

import math
import random
from collections import Counter

import numpy as np
import pytest

from lana_explain.data.toy_instructions import (describe_path, make_episodes, route_legs, sample_paths,
                                                turn_events, turn_word)
from lana_explain.data.vocab import tokenize
from lana_explain.world import toy_world
from lana_explain.world.scene import Door, Room, Scene, SceneObject
from lana_explain.world.toy import toy_house
from lana_explain.world.toyhouse import house_from_scene

DIRECTION_WORDS = {"left", "right", "around", "back"}


@pytest.fixture(scope="module")
def world():
    return toy_world(0)


@pytest.fixture(scope="module")
def hand_house():
    """A hallway (x 0..12) with a bedroom to the north (door at x 1.2) and a kitchen to the south
    (door at x 8.4) with a fridge by the kitchen's east wall."""
    rooms = [
        Room("r0", "hallway", 0, 0.0, 0.0, 12.0, 2.0),
        Room("r1", "bedroom", 0, 0.0, 2.0, 2.4, 6.8),
        Room("r2", "kitchen", 0, 7.2, -4.8, 9.6, 0.0),
    ]
    doors = [Door("d0", ("r1", "r0"), (1.2, 2.0, 0.0)), Door("d1", ("r2", "r0"), (8.4, 0.0, 0.0))]
    objects = [SceneObject("o0", "fridge", "r2", (9.2, -1.2, 0.95), (0.8, 0.7, 1.9)),
               SceneObject("o1", "bed", "r1", (1.2, 6.0, 0.3), (1.6, 1.4, 0.6))]
    return house_from_scene("hand", Scene("hand", rooms, doors, objects), jitter=0.0)


def _vp_at(house, x, y):
    g = house.graph
    return min(g.viewpoints, key=lambda v: np.hypot(*(g.position(v)[:2] - (x, y))))


def _hand_path(house):
    pts = [(1.2, 5.6), (1.2, 3.2), (1.2, 2.0), (1.2, 0.9), (3.6, 1.0), (6.0, 1.0), (8.4, 1.1), (8.4, 0.0),
           (8.4, -1.2)]
    path = [_vp_at(house, x, y) for x, y in pts]
    house.graph.check_path(path)
    return path


def _directions(text):
    return [("around" if w == "back" else w) for w in tokenize(text) if w in DIRECTION_WORDS]


def test_turn_convention():
    assert turn_word(math.radians(90)) == "right"       # relative heading > 0: clockwise = right
    assert turn_word(math.radians(-90)) == "left"
    assert turn_word(math.radians(170), at_start=True) == "around"
    assert turn_word(math.radians(-40), at_start=True) == "slightly left"
    # walking north (+y), then east (+x): a right turn; then north again: a left turn
    pos = np.array([[0, 0, 0], [0, 2, 0], [2, 2, 0], [2, 4, 0]], float)
    ev = turn_events(pos, start_heading=0.0)
    assert [(e.index, e.word) for e in ev] == [(1, "right"), (2, "left")]
    # start heading east, first move north: turn left at the start
    ev = turn_events(pos, start_heading=math.pi / 2)
    assert (ev[0].index, ev[0].word) == (0, "left")


def test_hand_built_directions_agree_with_geometry(hand_house):
    path = _hand_path(hand_house)
    heading = 0.0   # facing north, into the bedroom; the route leaves southwards
    legs = route_legs(hand_house, path)
    assert [(leg.start, leg.end, hand_house.scene.room(leg.room).type) for leg in legs] == \
        [(0, 2, "bedroom"), (2, 7, "hallway"), (7, 8, "kitchen")]
    for k in range(30):
        text, subs = describe_path(hand_house, path, heading, rng=k)
        # turn around (to face south), left into the hallway (walking east), right into the kitchen
        assert _directions(text) == ["around", "left", "right"], text
        assert "bedroom" in subs[0].text
        assert any(w in subs[1].text for w in ("hallway", "hall", "corridor"))
        assert "kitchen" in subs[2].text and "right" in subs[1].text + subs[2].text
        assert [(s.start, s.end) for s in subs] == [(0, 2), (2, 7), (7, 8)]
    # mirrored start heading: facing south already, no turn at the start
    text, _ = describe_path(hand_house, path, math.pi, rng=0)
    assert _directions(text) == ["left", "right"]
    # the fridge next to the goal is the stop landmark in most instructions
    texts = [describe_path(hand_house, path, heading, rng=k)[0] for k in range(40)]
    assert sum("fridge" in t for t in texts) >= 25


def test_reverse_route_swaps_directions(hand_house):
    path = _hand_path(hand_house)[::-1]
    text, subs = describe_path(hand_house, path, 0.0, rng=1)   # facing north: into the hallway
    # from the kitchen walking north, left (west) down the hallway, right (north) into the bedroom
    assert _directions(text) == ["left", "right"], text
    assert "kitchen" in subs[0].text and "bedroom" in subs[-1].text


def _check_spans(e):
    subs = e.sub_instructions
    assert subs and subs[0].start == 0 and subs[-1].end == len(e.path) - 1
    for a, b in zip(subs[:-1], subs[1:]):
        assert b.start == a.end
    assert all(s.start < s.end for s in subs)
    assert " ".join(s.text for s in subs) == e.instruction


def test_episodes_spans_cover_paths_in_order(world):
    for split in ("train", "val_unseen"):
        for e in world.episodes(split)[:3000]:
            _check_spans(e)


def test_paths_are_r2r_like(world):
    for split in ("val_seen", "val_unseen", "test"):
        lengths = []
        for e in world.episodes(split)[::3]:
            g = world.graph(e.scan)
            assert 4 <= len(e.path) - 1 <= 6
            assert 5.0 <= e.distance <= 20.0
            assert e.distance == pytest.approx(g.path_length(e.path), abs=0.01)
            assert g.path_length(g.shortest_path(e.path[0], e.path[-1])) == pytest.approx(e.distance, abs=1e-3)
            assert 0 <= e.heading < 2 * math.pi
            assert world.regions(e.scan)[e.path[0]] != "stairs" and world.regions(e.scan)[e.path[-1]] != "stairs"
            lengths.append(len(e.path) - 1)
        assert set(Counter(lengths)) == {4, 5, 6}


def test_start_turn_matches_start_heading(world):
    """The first clause of every instruction says how to turn from the start heading."""
    n = 0
    for e in world.episodes("val_unseen"):
        g = world.graph(e.scan)
        p0, p1 = g.position(e.path[0]), g.position(e.path[1])
        rel = (math.atan2(p1[0] - p0[0], p1[1] - p0[1]) - e.heading + math.pi) % (2 * math.pi) - math.pi
        words = tokenize(e.sub_instructions[0].text)
        first = words[:3]
        deg = math.degrees(rel)
        if abs(deg) >= 135:
            assert "around" in first or "back" in first, (deg, e.instruction)
        elif deg >= 50:
            assert "right" in first and "slightly" not in first, (deg, e.instruction)
        elif deg <= -50:
            assert "left" in first and "slightly" not in first, (deg, e.instruction)
        elif abs(deg) < 30:
            assert not DIRECTION_WORDS & set(first), (deg, e.instruction)
        n += 1
    assert n == len(world.episodes("val_unseen"))


def test_last_sentence_names_goal_room(world):
    for e in world.episodes("val_unseen"):
        h = toy_house(world, e.scan)
        vi = h.info[e.path[-1]]
        last = e.sub_instructions[-1].text.lower()
        if vi.kind == "room":
            name = h.scene.room(vi.room).type
            names = ("hallway", "hall", "corridor") if name == "hallway" else (name,)
            assert any(n in last for n in names) or "stairs" in last, (name, e.instruction)
        elif vi.kind == "door":
            assert "door" in last


def test_language_varied_but_predictable(world):
    eps = world.episodes("train")
    texts = [e.instruction for e in eps]
    assert len(set(texts)) > 0.95 * len(texts)
    vocab = Counter(w for t in texts for w in tokenize(t))
    assert 100 <= len(vocab) <= 600
    by_path: dict = {}
    for e in eps:
        by_path.setdefault(e.path_id, []).append(e.instruction)
    distinct = [len(set(v)) for v in by_path.values()]
    assert np.mean(distinct) > 2.5                        # the 3 instructions of a path differ...
    # ...but share most of their words (a shared core of phrasing)
    overlaps = []
    for v in list(by_path.values())[:500]:
        a, b = set(tokenize(v[0])), set(tokenize(v[1]))
        overlaps.append(len(a & b) / len(a | b))
    assert 0.4 < np.mean(overlaps) < 0.9
    mean_len = np.mean([len(tokenize(t)) for t in texts])
    assert 15 <= mean_len <= 40


def test_stairs_described(world):
    found = 0
    for e in world.episodes("train"):
        regs = world.regions(e.scan)
        if any(regs[v] == "stairs" for v in e.path):
            z0 = world.graph(e.scan).position(e.path[0])[2]
            z1 = world.graph(e.scan).position(e.path[-1])[2]
            assert "stairs" in e.instruction
            stairs_text = " ".join(s.text.lower() for s in e.sub_instructions if "stairs" in s.text)
            assert f"{'up' if z1 > z0 else 'down'} the stairs" in stairs_text or \
                f"the stairs {'up' if z1 > z0 else 'down'}" in stairs_text or \
                ("climb" if z1 > z0 else "descend") in stairs_text, e.instruction
            found += 1
    assert found > 50


def test_sampling_deterministic_and_exclusive(world):
    h = toy_house(world, world.scans[0])
    a = sample_paths(h, 20, rng=5)
    b = sample_paths(h, 20, rng=5)
    assert a == b
    c = sample_paths(h, 20, rng=5, exclude={(p[0], p[-1]) for p, _ in a})
    assert not {(p[0], p[-1]) for p, _ in a} & {(p[0], p[-1]) for p, _ in c}
    e1 = make_episodes(h, a[:3], [1, 2, 3], seed=0)
    e2 = make_episodes(h, a[:3], [1, 2, 3], seed=0)
    assert [e.to_dict() for e in e1] == [e.to_dict() for e in e2]
    assert [e.instr_id for e in e1] == ["1_0", "1_1", "1_2", "2_0", "2_1", "2_2", "3_0", "3_1", "3_2"]
    e3 = make_episodes(h, a[:3], [1, 2, 3], seed=1)
    assert [e.instruction for e in e1] != [e.instruction for e in e3]
    r = random.Random(0)
    text, subs = describe_path(h, a[0][0], a[0][1], r)
    assert text and subs


def test_episodes_round_trip_r2r_format(world, tmp_path):
    from lana_explain.data.episodes import load_r2r_annotations, write_r2r_annotations

    eps = world.episodes("val_unseen")[:30]
    p = write_r2r_annotations(tmp_path / "R2R_toy.json", eps)
    back = load_r2r_annotations(p)
    assert [e.to_dict() for e in back] == [e.to_dict() for e in eps]
