"""Toy houses v2: plans, graphs, regions, scenes, features, export; properties over many seeds."""
from __future__ import annotations

import dataclasses
import math
import time
from collections import Counter

import numpy as np
import pytest

from lana_explain.world import load_world, r2r_world
from lana_explain.world.panorama import N_VIEWS, view_index
from lana_explain.world.r2r import export_world
from lana_explain.world.scene import Scene
from lana_explain.world.toy2 import compute_view_features, concept_vectors, generate_house, toy2_house, toy2_world
from lana_explain.world.toy2.catalog import FURNITURE, OBJECTS
from lana_explain.world.toy2.houses import CORRIDORS, LAYOUTS
from lana_explain.world.toy2.views import _CI

SEEDS = range(40)


@pytest.fixture(scope="module")
def houses():
    return [generate_house(f"t{s}", s) for s in SEEDS]


def test_size_degree_edges_like_r2r(houses):
    sizes = [len(h.graph) for h in houses]
    assert min(sizes) >= 80 and max(sizes) <= 150
    degree = np.mean([len(h.graph.neighbors(v)) for h in houses for v in h.graph.viewpoints])
    lengths = [h.graph.edge_length(u, v) for h in houses for u, v in h.graph.edges()]
    print(f"viewpoints {np.mean(sizes):.1f}, degree {degree:.2f}, edge {np.mean(lengths):.2f} m")
    assert 3.6 <= degree <= 4.4                       # R2R: 4.1
    assert 1.7 <= np.mean(lengths) <= 2.5 and np.percentile(lengths, 95) <= 3.3   # R2R: 2.2 m mean, 4.3 m p95
    assert all(len(h.graph.connected_components()) == 1 for h in houses)


def test_layout_variety(houses):
    layouts = Counter(h.layout for h in houses)
    assert set(layouts) == set(LAYOUTS) and min(layouts.values()) >= 5
    two = [h for h in houses if len(h.scene.floors) == 2]
    assert 0.5 <= len(two) / len(houses) <= 0.9
    for h in two:   # a staircase of three viewpoints rising to a landing
        stairs = [d for d in h.scene.doors if d.kind == "stairs"]
        assert len(stairs) == 1
        rooms = {h.scene.room(r).type for r in stairs[0].rooms}
        assert rooms == {"hallway", "landing"}
        sv = [v for v, vi in h.info.items() if vi.kind == "stairs"]
        z = sorted(h.graph.position(v)[2] for v in sv)
        assert len(sv) == 3 and z[0] < z[1] < z[2]
    social = {"living room", "dining room", "kitchen", "family room"}
    open_plan = sum(any(d.kind == "opening" and {h.scene.room(r).type for r in d.rooms} <= social
                        and len({h.scene.room(r).type for r in d.rooms}) == 2 for d in h.scene.doors) for h in houses)
    assert open_plan >= len(houses) // 2


def test_repeated_room_types_along_a_corridor(houses):
    """Most houses have two doors of rooms of one type on one corridor: "the second door" is needed."""
    n = 0
    for h in houses:
        rooms = {r.id: r for r in h.scene.rooms}
        per = Counter()
        for d in h.scene.doors:
            a, b = (rooms[r] for r in d.rooms)
            if a.type in CORRIDORS and b.type not in CORRIDORS:
                per[a.id, b.type] += 1
            elif b.type in CORRIDORS and a.type not in CORRIDORS:
                per[b.id, a.type] += 1
        n += max(per.values()) >= 2
    assert n >= 0.7 * len(houses)


def test_regions_and_scene(houses):
    for h in houses[:10]:
        assert set(h.regions) == set(h.graph.viewpoints)
        for vp, vi in h.info.items():
            if vi.kind == "stairs":
                assert h.regions[vp] == "stairs"
            elif vi.kind == "room":
                r = h.scene.room(vi.room)
                x, y, _ = h.graph.position(vp)
                assert h.regions[vp] == r.type and r.contains(x, y, margin=1e-6)
        for o in h.scene.objects:
            if o.type in OBJECTS and o.type != "stairs":
                assert o.colour in OBJECTS[o.type][5] and o.material in OBJECTS[o.type][6]
                assert h.scene.room(o.room).contains(o.position[0], o.position[1], margin=1e-6)


def test_objects_overlap_across_room_types(houses):
    where: dict[str, set[str]] = {}
    for h in houses:
        for o in h.scene.objects:
            where.setdefault(o.type, set()).add(h.scene.room(o.room).type)
    assert {"office", "bedroom", "study"} <= where["desk"]
    assert {"kitchen", "bathroom", "laundry room"} <= where["sink"]
    assert {"living room", "bedroom", "family room"} <= where["tv"]
    assert sum(len(v) >= 3 for v in where.values()) >= 10


def test_deterministic_and_seeded():
    a, b, c = generate_house("x", 7), generate_house("x", 7), generate_house("x", 8)
    assert a.scene.to_dict() == b.scene.to_dict() and a.graph.edges() == b.graph.edges()
    assert a.scene.to_dict() != c.scene.to_dict()
    np.testing.assert_array_equal(compute_view_features(a), compute_view_features(b))


def test_features_shape_and_panorama_convention():
    """Removing one object changes most the view whose centre points at it (heading clockwise from +y,
    view = 12 x elevation level + heading index)."""
    h = generate_house("x", 3)
    F = compute_view_features(h)
    assert F.shape == (len(h.graph), N_VIEWS, 512) and F.dtype == np.float32
    np.testing.assert_allclose(np.linalg.norm(F, axis=2), 1.0, atol=1e-5)
    checked = 0
    for o in h.scene.objects:
        if o.type not in ("bed", "sofa", "table", "desk", "fridge", "wardrobe", "bookshelf"):
            continue
        vps = [v for v, vi in h.info.items() if vi.kind == "room" and vi.room == o.room]
        for vp in vps:
            p = h.graph.position(vp)
            d = np.asarray(o.position) - p
            if not 1.5 <= math.hypot(d[0], d[1]) <= 3.0:
                continue
            bearing = math.atan2(d[0], d[1]) % (2 * math.pi)
            level = int(np.clip(round(math.atan2(d[2], math.hypot(d[0], d[1])) / math.radians(30)) + 1, 0, 2))
            expect = view_index(level, int(round(bearing / math.radians(30))) % 12)
            without = dataclasses.replace(h, scene=Scene(h.scene.scan, h.scene.rooms, h.scene.doors,
                                                         [x for x in h.scene.objects if x.id != o.id]))
            G = compute_view_features(without)
            i = h.graph.viewpoints.index(vp)
            change = np.linalg.norm(F[i] - G[i], axis=1)
            heads = np.argsort(change)[::-1][:3] % 12
            assert int(expect % 12) in heads, (o.type, vp)
            checked += 1
            break
        if checked >= 4:
            break
    assert checked >= 3


def _room_means(world, scans):
    X, Y = [], []
    for scan in scans:
        h = toy2_house(world, scan)
        for vp in h.graph.viewpoints:
            if h.regions[vp] in FURNITURE and h.info[vp].kind == "room":
                X.append(world.view_features(scan, vp).mean(axis=0))
                Y.append(h.regions[vp])
    return np.asarray(X), np.asarray(Y)


def test_room_type_shortcut_fails_on_unseen_houses():
    """v1's shortcut: nearest fixed concept vector to the 36-view mean, no training. v2 has no room
    concept, so take the best fixed prototype there is (the room type's furniture, salience-weighted)."""
    world = load_world("toy2")
    C = concept_vectors()
    types = sorted(FURNITURE)
    P = np.stack([sum(p * OBJECTS[o][4] * C[_CI[o]] for o, p, _ in FURNITURE[t]) for t in types])
    X, Y = _room_means(world, world.split_scans("val_unseen"))
    pred = np.asarray(types)[np.argmax(X @ P.T, axis=1)]
    acc = float(np.mean(pred == Y))
    chance = max(Counter(Y).values()) / len(Y)
    print(f"nearest fixed prototype, val_unseen room viewpoints: {acc:.3f} (majority class {chance:.3f})")
    assert acc < 0.6


def test_linear_probe_seen_vs_unseen_gap():
    """A linear probe on train houses' 36-view means: held-out viewpoints of those houses vs new houses."""
    world = load_world("toy2")
    Xt, Yt = _room_means(world, world.split_scans("train")[:30])
    Xu, Yu = _room_means(world, world.split_scans("val_unseen"))
    types = sorted(set(Yt))
    yt, yu = np.searchsorted(types, Yt), np.searchsorted(types, Yu)
    held = np.random.default_rng(0).random(len(yt)) < 0.2
    mu, sd = Xt[~held].mean(0), Xt[~held].std(0) + 1e-6
    Z = (Xt - mu) / sd
    W = np.zeros((Z.shape[1], len(types)))
    for _ in range(300):                                   # softmax regression, full-batch gradient descent
        S = Z[~held] @ W
        S = np.exp(S - S.max(1, keepdims=True))
        S /= S.sum(1, keepdims=True)
        S[np.arange(len(S)), yt[~held]] -= 1
        W -= 0.5 * (Z[~held].T @ S / len(S) + 1e-3 * W)
    seen = float(np.mean(np.argmax(Z[held] @ W, 1) == yt[held]))
    unseen = float(np.mean(np.argmax(((Xu - mu) / sd) @ W, 1) == np.where(np.isin(Yu, types), yu, -1)))
    print(f"linear probe room type: val_seen {seen:.3f}, val_unseen {unseen:.3f}")
    assert unseen < seen - 0.15          # unseen houses look different
    assert unseen > max(Counter(Yu).values()) / len(Yu) + 0.15       # contents still tell rooms apart


def test_export_to_r2r_layout_and_back(tmp_path):
    w = toy2_world(5, n_train=2, n_val_unseen=1, n_test=1, train_paths=4, val_seen_paths=2, eval_paths=3)
    out = export_world(w, tmp_path / "exp", features=False)
    back = r2r_world(out)
    for scan in w.scans:
        assert back.graph(scan).edges() == w.graph(scan).edges()
        assert back.regions(scan) == w.regions(scan)
        assert back.scene(scan).to_dict() == w.scene(scan).to_dict()
    a, b = w.episodes("val_unseen"), back.episodes("val_unseen")
    assert [e.instruction for e in a] == [e.instruction for e in b]
    assert [e.sub_instructions for e in a] == [e.sub_instructions for e in b]


def test_default_world_generates_in_seconds():
    t = time.perf_counter()
    w = toy2_world(11)
    n = sum(len(w.episodes(s)) for s in ("train", "val_seen", "val_unseen", "test"))
    dt = time.perf_counter() - t
    print(f"toy2:11 houses + {n} instructions in {dt:.1f} s")
    assert n == 3 * (3480 + 360 + 400 + 400) and dt < 30


def test_degree_distribution_like_r2r(houses, r2r):
    def hist(graphs):
        d = np.array([len(g.neighbors(v)) for g in graphs for v in g.viewpoints])
        return np.bincount(np.minimum(d, 12), minlength=13) / len(d)

    toy = hist([h.graph for h in houses])
    real = hist([r2r.graph(s) for s in r2r.split_scans("train")])
    tv = 0.5 * float(np.abs(toy - real).sum())
    print(f"degree histogram 1..8, toy2 {np.round(toy[1:9], 3)}, R2R {np.round(real[1:9], 3)}; TV {tv:.3f}")
    assert tv <= 0.25


def test_errors_are_named():
    from lana_explain.errors import ConfigError, DataError, FeatureError, UnknownScanError, WorldError
    from lana_explain.world.toy2 import analyse_route

    w = toy2_world(2, n_train=1, n_val_unseen=1, n_test=1)
    with pytest.raises(UnknownScanError, match="unknown toy scan 'nohouse'"):
        toy2_house(w, "nohouse")
    with pytest.raises(FeatureError, match=r"scan toy2s2house000 viewpoint v999"):
        w.features.get("toy2s2house000", "v999")
    with pytest.raises(DataError, match="scan toy2s2house000: a route needs at least two viewpoints"):
        analyse_route(toy2_house(w, "toy2s2house000"), ["v000"], 0.0)
    with pytest.raises(WorldError, match="must not contain '_'"):
        generate_house("bad_scan", 1)
    with pytest.raises(ConfigError, match="world 'toy2:x': the toy seed must be an integer"):
        load_world("toy2:x")
    with pytest.raises(ConfigError, match="toy2 world n_test must be at least 1"):
        toy2_world(0, n_test=0)


def test_r4r_splits():
    w = toy2_world(4, n_train=2, n_val_unseen=2, n_test=1)
    eps = w.episodes("r4r_val_unseen")
    assert eps and all(len(e.path) > 7 for e in eps)
    per_path = Counter(e.path_id for e in eps)
    assert set(per_path.values()) == {9}
    for e in eps:
        w.graph(e.scan).check_path(e.path)


def test_map_of_a_toy2_house_through_the_cli(tmp_path):
    from lana_explain.cli import main

    ep = load_world("toy2").episodes("val_unseen")[0]
    out = tmp_path / "m.png"
    assert main(["map", "--world", "toy2", "--scan", ep.scan, "--episode", ep.instr_id, "--out", str(out)]) == 0
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and out.stat().st_size > 20_000
