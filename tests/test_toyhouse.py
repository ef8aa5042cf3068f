"""Toy houses: determinism, floor plans, graph statistics, features and their learnability, splits."""
from __future__ import annotations

import math
import time
from collections import Counter

import numpy as np
import pytest

from lana_explain.errors import FeatureError, UnknownScanError, WorldError
from lana_explain.world import toy_world, world_stats
from lana_explain.world.features import FeatureStore
from lana_explain.world.panorama import N_VIEWS, view_angles
from lana_explain.world.scene import CAMERA_HEIGHT, FLOOR_HEIGHT
from lana_explain.world.toy import toy_house
from lana_explain.world.toyhouse import (CONCEPTS, OBJECT_TYPES, ROOM_TYPES, ToyFeatureStore, concept_vectors,
                                         generate_house)

N_HOUSES = 40


@pytest.fixture(scope="module")
def houses():
    return [generate_house(f"th{i:03d}", 100 + i) for i in range(N_HOUSES)]


@pytest.fixture(scope="module")
def world():
    return toy_world(0)


# ------------------------------------------------------------------------------- determinism
def test_same_seed_same_house_and_features():
    a, b = generate_house("hx", 7), generate_house("hx", 7)
    assert a.graph.viewpoints == b.graph.viewpoints
    np.testing.assert_array_equal(a.graph.positions, b.graph.positions)
    assert a.graph.edges() == b.graph.edges()
    assert a.regions == b.regions
    assert a.scene.to_dict() == b.scene.to_dict()
    np.testing.assert_array_equal(a.feature_array(), b.feature_array())


def test_different_seeds_differ():
    a, b = generate_house("hx", 7), generate_house("hx", 8)
    assert a.scene.to_dict() != b.scene.to_dict()
    assert len(a.graph) != len(b.graph) or not np.allclose(a.graph.positions, b.graph.positions)


def test_generation_is_fast():
    t = time.perf_counter()
    for i in range(20):
        generate_house(f"speed{i}", i)
    assert (time.perf_counter() - t) / 20 < 0.2


def test_scan_id_without_underscore():
    with pytest.raises(WorldError, match="must not contain"):
        generate_house("bad_scan", 0)


# --------------------------------------------------------------------------------- floor plans
def test_rooms_realistic_and_reachable(houses):
    types = Counter()
    for h in houses:
        assert len(h.graph.connected_components()) == 1, h.scan
        rooms_with_vp = {rid for vi in h.info.values() for rid in vi.rooms}
        assert rooms_with_vp == {r.id for r in h.scene.rooms}, h.scan
        for r in h.scene.rooms:
            assert r.type in ROOM_TYPES
            assert 1.4 <= min(r.x1 - r.x0, r.y1 - r.y0) and r.area <= 80, (h.scan, r)
            types[r.type] += 1
        for d in h.scene.doors:
            assert d.kind in ("door", "opening", "stairs")
        # every object lies inside its room
        for o in h.scene.objects:
            r = h.scene.room(o.room)
            if o.type != "stairs":
                assert r.contains(o.position[0], o.position[1], margin=1e-6), (h.scan, o)
                assert r.floor * FLOOR_HEIGHT <= o.position[2] <= r.floor * FLOOR_HEIGHT + FLOOR_HEIGHT
    for t in ("bedroom", "bathroom", "kitchen", "dining room", "living room", "hallway", "office", "closet"):
        assert types[t] > 0, t
    # signature objects: every kitchen has a fridge, every bedroom a bed, every bathroom a toilet
    for h in houses:
        for r in h.scene.rooms:
            objs = {o.type for o in h.scene.objects_in(r.id)}
            sig = {"kitchen": "fridge", "bedroom": "bed", "bathroom": "toilet", "living room": "sofa"}.get(r.type)
            if sig:
                assert sig in objs, (h.scan, r)


def test_second_floor_with_stairs(houses):
    two = [h for h in houses if h.n_floors == 2]
    assert 0.2 * len(houses) <= len(two) <= 0.8 * len(houses)
    for h in two:
        stairs = [d for d in h.scene.doors if d.kind == "stairs"]
        assert len(stairs) == 1
        a, b = (h.scene.room(r) for r in stairs[0].rooms)
        assert {a.floor, b.floor} == {0, 1} and a.type == b.type == "hallway"
        svps = [vp for vp, vi in h.info.items() if vi.kind == "stairs"]
        assert len(svps) == 3 and all(h.regions[vp] == "stairs" for vp in svps)
        zs = [h.graph.position(vp)[2] for vp in svps]
        assert all(CAMERA_HEIGHT < z < FLOOR_HEIGHT + CAMERA_HEIGHT for z in zs)
        down = next(vp for vp, vi in h.info.items() if vi.kind == "room" and vi.floor == 0)
        up = next(vp for vp, vi in h.info.items() if vi.kind == "room" and vi.floor == 1)
        assert set(svps) <= set(h.graph.shortest_path(down, up))
        assert any(o.type == "stairs" for o in h.scene.objects)


def test_viewpoint_positions_and_regions(houses):
    for h in houses:
        for vp, vi in h.info.items():
            p = h.graph.position(vp)
            if vi.kind == "room":
                r = h.scene.room(vi.room)
                assert r.contains(p[0], p[1], margin=1e-6)
                assert p[2] == pytest.approx(r.floor * FLOOR_HEIGHT + CAMERA_HEIGHT)
                assert h.regions[vp] == r.type
            elif vi.kind == "door":
                door = next(d for d in h.scene.doors if d.id == vi.door)
                assert np.allclose(p[:2], door.position[:2])
                # a doorway viewpoint carries the type of the room the door belongs to (rooms[0])
                assert h.regions[vp] == h.scene.room(door.rooms[0]).type
                if h.scene.room(door.rooms[1]).type == "hallway" and h.scene.room(door.rooms[0]).type != "hallway":
                    assert h.regions[vp] != "hallway"


def test_spacing_edges_and_degree(houses):
    degrees, edge_len, same_room_nn, nn = [], [], [], []
    for h in houses:
        g = h.graph
        pos = g.positions
        d = np.linalg.norm(pos[:, None] - pos[None], axis=2)
        np.fill_diagonal(d, np.inf)
        nn.extend(d.min(1))
        ids = g.viewpoints
        rooms = [h.info[v].room if h.info[v].kind == "room" else None for v in ids]
        for i, r in enumerate(rooms):
            same = [d[i, j] for j, q in enumerate(rooms) if q == r and r is not None and j != i]
            if same:
                same_room_nn.append(min(same))
        for u, v in g.edges():
            edge_len.append(g.edge_length(u, v))
        degrees.extend(len(g.neighbors(v)) for v in ids)
    assert min(degrees) >= 1 and max(degrees) <= 12
    assert 3.4 <= np.mean(degrees) <= 4.8                       # R2R: 4.06
    assert max(edge_len) <= 3.6 and min(edge_len) >= 0.4
    assert 1.5 <= np.median(edge_len) <= 3.0                     # R2R median 2.06 m
    assert 1.5 <= min(same_room_nn) and max(same_room_nn) <= 3.5  # grid inside rooms, 1.5-3.5 m apart
    assert min(nn) >= 0.4 and 1.0 <= np.median(nn) <= 2.5        # doorway viewpoints sit ~1.1 m from rooms'


def test_house_sizes(houses):
    n = [len(h.graph) for h in houses]
    assert 25 <= min(n) and max(n) <= 130
    assert 40 <= np.mean(n) <= 90


# ------------------------------------------------------------------------------------- features
def test_features_shape_and_norm(houses):
    h = houses[0]
    f = h.feature_array()
    assert f.shape == (len(h.graph), N_VIEWS, 512) and f.dtype == np.float32
    np.testing.assert_allclose(np.linalg.norm(f, axis=-1), 1.0, atol=1e-5)
    feats = h.features()
    assert set(feats) == set(h.graph.viewpoints)
    assert feats[h.graph.viewpoints[3]].shape == (36, 512)
    assert generate_house("small", 3, feature_dim=64).feature_array().shape[-1] == 64


def test_concepts_shared_and_fixed():
    c1, c2 = concept_vectors(512), concept_vectors(512)
    assert c1 is c2 or np.array_equal(c1, c2)
    assert c1.shape == (len(CONCEPTS), 512)
    assert len(set(OBJECT_TYPES)) >= 30
    g = c1 @ c1.T
    assert np.abs(g - np.eye(len(CONCEPTS))).max() < 0.25      # near-orthogonal concepts


def _room_concepts():
    c = concept_vectors(512)
    return c[[CONCEPTS.index(t) for t in ROOM_TYPES]]


def test_view_into_a_room_resembles_its_concept(houses):
    rc = _room_concepts()
    hits = total = 0
    door_hits = door_total = 0
    heads, elevs = view_angles()
    for h in houses[:15]:
        f = h.feature_array()
        for i, vp in enumerate(h.graph.viewpoints):
            vi = h.info[vp]
            if vi.kind == "room":
                pred = np.argmax(f[i, 12:24] @ rc.T, axis=1)
                hits += int((pred == ROOM_TYPES.index(h.regions[vp])).sum())
                total += 12
            elif vi.kind == "door":
                door = next(d for d in h.scene.doors if d.id == vi.door)
                a, b = (h.scene.room(r) for r in door.rooms)
                if a.type == b.type:
                    continue
                p = h.graph.position(vp)
                for room, other in ((a, b), (b, a)):
                    # the horizontal view pointing at the centre of `room`
                    c = room.center
                    hd = math.atan2(c[0] - p[0], c[1] - p[1]) % (2 * math.pi)
                    k = 12 + int(round(hd / (math.pi / 6))) % 12
                    s = f[i, k] @ rc.T
                    door_hits += int(s[ROOM_TYPES.index(room.type)] > s[ROOM_TYPES.index(other.type)])
                    door_total += 1
    assert hits / total > 0.75
    assert door_hits / door_total > 0.9


def test_kitchen_view_closest_to_kitchen_concept(houses):
    rc = _room_concepts()
    k = ROOM_TYPES.index("kitchen")
    n_ok = n = 0
    for h in houses[:20]:
        f = h.feature_array()
        for i, vp in enumerate(h.graph.viewpoints):
            if h.regions[vp] != "kitchen" or h.info[vp].kind != "room":
                continue
            for view in range(12, 24):
                n += 1
                n_ok += int(np.argmax(f[i, view] @ rc.T) == k)
    assert n > 50 and n_ok / n > 0.75


def test_object_visible_in_the_view_facing_it(houses):
    c = concept_vectors(512)
    ok = n = 0
    for h in houses[:20]:
        f = h.feature_array()
        for o in h.scene.objects:
            if o.type not in ("fridge", "bed", "sofa", "toilet", "desk", "dining table"):
                continue
            room_vps = [vp for vp, vi in h.info.items() if vi.kind == "room" and vi.room == o.room]
            for vp in room_vps:
                p = h.graph.position(vp)
                dist = math.hypot(o.position[0] - p[0], o.position[1] - p[1])
                if dist > 3.0:
                    continue
                hd = math.atan2(o.position[0] - p[0], o.position[1] - p[1]) % (2 * math.pi)
                toward = int(round(hd / (math.pi / 6))) % 12
                away = (toward + 6) % 12
                i = h.graph.viewpoints.index(vp)
                cv = c[CONCEPTS.index(o.type)]
                best_toward = max(f[i, lvl * 12 + toward] @ cv for lvl in range(3))
                best_away = max(f[i, lvl * 12 + away] @ cv for lvl in range(3))
                ok += int(best_toward > best_away)
                n += 1
    assert n > 50 and ok / n > 0.9


def test_room_type_classifier_transfers_to_unseen_houses(world):
    """Nearest-centroid classifier of room type fitted on train houses' horizontal views, tested on
    val_unseen houses: far above chance (1/13)."""
    def data(scans):
        xs, ys = [], []
        for s in scans:
            h = toy_house(world, s)
            f = h.feature_array()
            for i, vp in enumerate(h.graph.viewpoints):
                if h.info[vp].kind == "room":
                    xs.append(f[i, 12:24])
                    ys.extend([ROOM_TYPES.index(h.regions[vp])] * 12)
        return np.concatenate(xs), np.asarray(ys)

    xtr, ytr = data(world.split_scans("train")[:25])
    xte, yte = data(world.split_scans("val_unseen"))
    classes = sorted(set(ytr))
    cent = np.stack([xtr[ytr == k].mean(0) for k in classes])
    cent /= np.linalg.norm(cent, axis=1, keepdims=True)
    pred = np.asarray(classes)[np.argmax(xte @ cent.T, axis=1)]
    acc = float((pred == yte).mean())
    assert acc > 0.6, acc


# --------------------------------------------------------------------------------- lazy store
def test_lazy_feature_store(world):
    store = world.features
    assert isinstance(store, ToyFeatureStore) and isinstance(store, FeatureStore)
    store.clear_cache()
    assert store.cached_scans == []
    scan = world.scans[0]
    vp = world.graph(scan).viewpoints[0]
    f = world.view_features(scan, vp)
    assert f.shape == (36, 512) and store.dim == 512
    assert store.cached_scans == [scan]
    np.testing.assert_array_equal(f, toy_house(world, scan).feature_array()[0])
    for s in world.scans[: store.max_cached_houses + 3]:
        store.get(s, world.graph(s).viewpoints[0])
    assert len(store.cached_scans) == store.max_cached_houses
    assert (scan, vp) in store and (scan, "nope") not in store and ("nope", vp) not in store
    with pytest.raises(FeatureError, match="nope"):
        store.get(scan, "nope")
    with pytest.raises(FeatureError):
        store.get("nope", vp)
    # recomputed features after eviction are identical
    np.testing.assert_array_equal(store.get(scan, vp), f)


def test_toy_house_of_other_world_refused(world):
    from lana_explain.errors import ConfigError
    from lana_explain.world.world import World

    other = World("x", [], lambda s: None, {})
    with pytest.raises(ConfigError):
        toy_house(other, "toyhouse000")
    with pytest.raises(UnknownScanError):
        world.graph("toyhouse999")


# --------------------------------------------------------------------------------------- splits
def test_world_splits_and_sizes(world):
    assert world.name == "toy"
    r2r_style = {"train", "val_seen", "val_unseen", "test"}
    assert set(world.splits) == r2r_style | {f"r4r_{s}" for s in r2r_style}
    train, unseen, test = (set(world.split_scans(s)) for s in ("train", "val_unseen", "test"))
    assert len(train) >= 60 and len(unseen) >= 10 and len(test) >= 10
    assert not train & unseen and not train & test and not unseen & test
    assert set(world.split_scans("val_seen")) == train
    assert all("_" not in s for s in world.scans)
    eps = world.episodes("train")
    assert len(eps) >= 10_000 and len({e.path_id for e in eps}) >= 3334
    for split in ("val_seen", "val_unseen", "test"):
        n_paths = len({e.path_id for e in world.episodes(split)})
        assert 200 <= n_paths <= 1000, (split, n_paths)
    # val_seen paths are new (start, goal) pairs of the train houses
    tr_pairs = {(e.scan, e.path[0], e.path[-1]) for e in eps}
    assert not tr_pairs & {(e.scan, e.path[0], e.path[-1]) for e in world.episodes("val_seen")}
    # ids: unique integer path ids across splits, instr ids f"{path_id}_{k}"
    all_eps = [e for s in world.splits if not s.startswith("r4r_") for e in world.episodes(s)]
    assert len({e.instr_id for e in all_eps}) == len(all_eps)
    pids = {e.path_id for e in all_eps}
    assert all(isinstance(p, int) for p in pids)
    assert all(e.instr_id == f"{e.path_id}_{e.instr_id.rsplit('_', 1)[1]}" for e in all_eps)
    assert Counter(Counter(e.path_id for e in all_eps).values()) == {3: len(pids)}
    # regions and scenes travel with the world
    s = world.scans[0]
    assert set(world.regions(s)) == set(world.graph(s).viewpoints)
    assert world.scene(s).scan == s


def test_world_statistics_in_r2r_range(world):
    st = world_stats(world, "val_unseen")
    assert 30 <= st.viewpoints / st.scans <= 100          # R2R: 117 viewpoints per scan
    assert 3.4 <= st.mean_degree <= 4.8                    # R2R: 4.06
    assert 5.0 <= st.mean_path_viewpoints <= 7.0           # R2R val_unseen: 5.97
    assert 8.0 <= st.mean_path_length_m <= 13.0            # R2R val_unseen: 9.50 m


def test_world_determinism():
    a, b, c = toy_world(0), toy_world(0), toy_world(1)
    assert a.name == "toy" and c.name == "toy:1"
    ea, eb, ec = (w.episodes("val_unseen") for w in (a, b, c))
    assert [e.to_dict() for e in ea] == [e.to_dict() for e in eb]
    assert [e.instruction for e in ea] != [e.instruction for e in ec]
    s = a.split_scans("val_unseen")[0]
    vp = a.graph(s).viewpoints[5]
    np.testing.assert_array_equal(a.view_features(s, vp), b.view_features(s, vp))
    sc = c.split_scans("val_unseen")[0]
    assert a.scene(s).to_dict()["rooms"] != c.scene(sc).to_dict()["rooms"]


def test_object_types_across_split(world):
    types = {o.type for s in world.split_scans("train") for o in world.scene(s).objects}
    assert len(types) >= 30
    assert {"bed", "sofa", "fridge", "sink", "toilet", "dining table", "chairs", "stairs", "plant", "lamp"} <= types


def test_whole_world_is_fast():
    t = time.perf_counter()
    w = toy_world(3)
    for s in w.splits:
        w.episodes(s)
    assert time.perf_counter() - t < 20
