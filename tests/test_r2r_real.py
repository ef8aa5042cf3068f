"""The real R2R / Matterport3D files load with the facts their README states."""
from __future__ import annotations

import json

import numpy as np
import pytest

from lana_explain.data.episodes import load_r2r_annotations
from lana_explain.world import load_connectivity, world_stats


def test_all_90_scans_load_with_published_counts(r2r):
    assert len(r2r.scans) == 90
    graphs = [r2r.graph(s) for s in r2r.scans]
    n = sum(len(g) for g in graphs)
    assert n == 10567
    mean_degree = sum(2 * g.n_edges for g in graphs) / n
    assert mean_degree == pytest.approx(4.06, abs=0.005)


def test_val_unseen_paths_and_instructions(r2r):
    eps = r2r.episodes("val_unseen")
    assert len(eps) == 2349
    assert len({e.path_id for e in eps}) == 783
    assert len({e.scan for e in eps}) == 11
    assert {e.instr_id.rsplit("_", 1)[1] for e in eps} == {"0", "1", "2"}
    for e in eps:
        g = r2r.graph(e.scan)
        assert abs(g.path_length(e.path) - e.distance) < 0.01, e.instr_id
        for a, b in zip(e.path[:-1], e.path[1:]):
            assert g.has_edge(a, b), (e.instr_id, a, b)


def test_val_unseen_stats_match_readme(r2r):
    st = world_stats(r2r, "val_unseen")
    assert st.mean_path_viewpoints == pytest.approx(5.97, abs=0.005)
    assert st.mean_path_length_m == pytest.approx(9.50, abs=0.005)
    assert (st.scans, st.episodes, st.instructions) == (11, 783, 2349)


def test_train_split_loads(r2r):
    eps = r2r.episodes("train")
    assert len(eps) == 14039 and len({e.path_id for e in eps}) == 4675 and len({e.scan for e in eps}) == 61


def test_position_is_pose_translation(r2r_dir):
    scan = "8194nk5LbLH"
    raw = json.loads((r2r_dir / "connectivity" / f"{scan}_connectivity.json").read_text())
    g = load_connectivity(r2r_dir / "connectivity" / f"{scan}_connectivity.json")
    item = next(x for x in raw if x["included"])
    p = item["pose"]
    np.testing.assert_allclose(g.position(item["image_id"]), [p[3], p[7], p[11]])
    excluded = [x["image_id"] for x in raw if not x["included"]]
    assert all(vp not in g for vp in excluded)


def test_geodesic_is_at_most_path_length_and_symmetric(r2r):
    for e in r2r.episodes("val_unseen")[:300:3]:
        g = r2r.graph(e.scan)
        d = g.distance(e.start, e.goal)
        assert d <= g.path_length(e.path) + 1e-6
        assert d == pytest.approx(g.distance(e.goal, e.start))
        sp = g.shortest_path(e.start, e.goal)
        assert g.path_length(sp) == pytest.approx(d)


def test_r4r_joins_paths_within_3m(r2r):
    r4r = r2r.episodes("r4r_val_unseen")
    # every joined path: 9 instructions, navigable, first goal within 3 m of second start
    by_path = {}
    for e in r4r:
        by_path.setdefault(e.path_id, []).append(e)
    assert all(len(v) == 9 for v in by_path.values())
    r2r_paths = {e.path_id: e for e in r2r.episodes("val_unseen") if e.instr_id.endswith("_0")}
    for pid in list(by_path)[:200]:
        e = by_path[pid][0]
        a, b = (r2r_paths[i] for i in e.extra["joined_from"])
        g = r2r.graph(e.scan)
        assert g.distance(a.goal, b.start) <= 3.0
        g.check_path(e.path)
        assert e.path[: len(a.path) - 1] == a.path[:-1] and e.path[-len(b.path):] == b.path
        assert e.instruction.startswith(a.instruction.strip())
    # R4R val_unseen as published by Jain et al. 2019 holds 45,234 instructions
    assert len(r4r) == 45234


def test_annotation_round_trip(tmp_path, r2r_dir):
    from lana_explain.data.episodes import write_r2r_annotations

    eps = load_r2r_annotations(r2r_dir / "R2R_val_unseen.json")
    out = write_r2r_annotations(tmp_path / "R2R_x.json", eps)
    back = load_r2r_annotations(out)
    assert [e.to_dict() for e in back] == [e.to_dict() for e in eps]


def test_connectivity_round_trip(tmp_path, r2r):
    from lana_explain.world import write_connectivity

    g = r2r.graph("8194nk5LbLH")
    f = write_connectivity(tmp_path / "8194nk5LbLH_connectivity.json", g)
    g2 = load_connectivity(f)
    assert g2.viewpoints == g.viewpoints
    assert sorted(g2.edges()) == sorted(g.edges())
    np.testing.assert_allclose(g2.positions, g.positions)
