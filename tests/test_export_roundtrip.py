"""Toy houses export to the real R2R formats and load back through the same loader: one code path."""
from __future__ import annotations

import numpy as np
import pytest

from lana_explain.errors import WorldError
from lana_explain.world import export_world, load_world, r2r_world, world_stats


@pytest.fixture(scope="module")
def exported(tmp_path_factory):
    toy = load_world("toy")
    scans = toy.split_scans("val_unseen")[:2]
    root = export_world(toy, tmp_path_factory.mktemp("export") / "toy_r2r", splits=["val_unseen"], scans=scans)
    return toy, scans, root


def test_layout(exported):
    _, scans, root = exported
    assert (root / "R2R_val_unseen.json").is_file() and (root / "features.hdf5").is_file()
    for s in scans:
        assert (root / "connectivity" / f"{s}_connectivity.json").is_file()
        assert (root / "regions" / f"{s}_regions.json").is_file()
        assert (root / "scenes" / f"{s}_scene.json").is_file()
    assert (root / "connectivity" / "scans.txt").read_text().split() == scans


def test_same_world_back(exported):
    toy, scans, root = exported
    back = r2r_world(root)
    assert back.scans == scans
    for s in scans:
        g, h = toy.graph(s), back.graph(s)
        assert g.viewpoints == h.viewpoints and sorted(g.edges()) == sorted(h.edges())
        np.testing.assert_allclose(g.positions, h.positions)
        assert back.regions(s) == toy.regions(s)
        assert back.scene(s).to_dict() == toy.scene(s).to_dict()
        for vp in g.viewpoints[::7]:
            np.testing.assert_array_equal(back.view_features(s, vp), toy.view_features(s, vp))
            a, b = toy.panorama(s, vp, 1.0), back.panorama(s, vp, 1.0)
            assert [c.viewpoint for c in a.candidates] == [c.viewpoint for c in b.candidates]
    want = [e.to_dict() for e in toy.episodes("val_unseen") if e.scan in scans]
    got = [e.to_dict() for e in back.episodes("val_unseen")]
    for w, g in zip(want, got):
        w["distance"], g["distance"] = None, None  # toy episodes may carry no distance field
    assert got == want and all(e.sub_instructions for e in back.episodes("val_unseen"))
    # and the R4R-style split is built by the same joining code
    assert len(back.episodes("r4r_val_unseen")) > 0


def test_stats_agree(exported):
    toy, scans, root = exported
    back = r2r_world(root)
    st = world_stats(back, "val_unseen")
    assert st.scans == 2 and st.viewpoints == sum(len(toy.graph(s)) for s in scans)


def test_export_refuses_non_empty_target(exported, tmp_path):
    toy, scans, root = exported
    with pytest.raises(WorldError, match="exists and is not empty"):
        export_world(toy, root, splits=["val_unseen"], scans=scans)
    with pytest.raises(WorldError, match="unknown scan 'nope'"):
        export_world(toy, tmp_path / "x", scans=["nope"])
    assert not (tmp_path / "x").exists()
