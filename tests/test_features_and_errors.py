"""Feature stores (memory, HDF5) and clear errors on bad input, with nothing half-written."""
from __future__ import annotations

import json

import h5py
import numpy as np
import pytest

from lana_explain.data.episodes import load_r2r_annotations
from lana_explain.errors import DataError, FeatureError, LanaExplainError, WorldError
from lana_explain.world import HDF5FeatureStore, InMemoryFeatureStore, load_connectivity, r2r_world, write_hdf5_features


def _feat(seed, d=8):
    return np.random.default_rng(seed).standard_normal((36, d)).astype(np.float32)


def test_memory_store_checks_shape_and_nans():
    st = InMemoryFeatureStore(dim=8)
    st.set("scanA", "v1", _feat(0))
    np.testing.assert_array_equal(st.get("scanA", "v1"), _feat(0))
    with pytest.raises(FeatureError, match=r"scanA viewpoint v2: features have shape \(35, 8\)"):
        st.set("scanA", "v2", _feat(1)[:35])
    bad = _feat(2)
    bad[3, 1] = np.nan
    with pytest.raises(FeatureError, match="NaN"):
        st.set("scanA", "v3", bad)
    with pytest.raises(FeatureError, match="no features for scan scanA viewpoint zz"):
        st.get("scanA", "zz")


@pytest.mark.outcome("accepted")
def test_hdf5_round_trip_is_lazy_and_exact(tmp_path):
    items = [("scanA", f"v{i}", _feat(i)) for i in range(5)]
    f = write_hdf5_features(tmp_path / "f.hdf5", items)
    st = HDF5FeatureStore(f)
    assert st.dim == 8 and len(st) == 5 and ("scanA", "v3") in st
    with h5py.File(f) as h:
        assert sorted(h.keys()) == [f"scanA_v{i}" for i in range(5)]
    for s, v, a in items:
        np.testing.assert_array_equal(st.get(s, v), a)
    assert list(st.keys())[0] == ("scanA", "v0")


def test_hdf5_reports_bad_dataset_by_key(tmp_path):
    f = tmp_path / "bad.hdf5"
    with h5py.File(f, "w") as h:
        h["s_v1"] = _feat(0)
        h["s_v2"] = np.full((36, 8), np.nan, dtype=np.float32)
        h["s_v3"] = _feat(0)[:, :4]
    st = HDF5FeatureStore(f)
    with pytest.raises(FeatureError, match=r"bad.hdf5: dataset 's_v2': features contain NaN"):
        st.get("s", "v2")
    with pytest.raises(FeatureError, match=r"dataset 's_v3': features have shape \(36, 4\)"):
        st.get("s", "v3")


def test_failed_feature_write_leaves_nothing(tmp_path):
    items = [("s", "v1", _feat(0)), ("s", "v2", _feat(1)[:, :3])]
    with pytest.raises(FeatureError):
        write_hdf5_features(tmp_path / "out.hdf5", items)
    assert list(tmp_path.iterdir()) == []


def test_malformed_annotation_json(tmp_path):
    f = tmp_path / "R2R_bad.json"
    f.write_text('[{"scan": "s", "path_id": 1, ')
    with pytest.raises(DataError, match=r"R2R_bad.json: malformed JSON at line 1"):
        load_r2r_annotations(f)
    f.write_text(json.dumps([{"scan": "s", "path_id": 4, "path": ["a"], "heading": 0.0}]))
    with pytest.raises(DataError, match=r"entry 0 \(path_id 4\) has no field 'instructions'"):
        load_r2r_annotations(f)
    with pytest.raises(DataError, match="not found"):
        load_r2r_annotations(tmp_path / "missing.json")


def _mini_r2r(tmp_path, path):
    root = tmp_path / "r2r"
    (root / "connectivity").mkdir(parents=True)
    n = 3
    items = []
    for i in range(n):
        flags = [abs(i - j) == 1 for j in range(n)]
        items.append({"image_id": f"v{i}", "pose": [1, 0, 0, 2.0 * i, 0, 1, 0, 0, 0, 0, 1, 1.5, 0, 0, 0, 1],
                      "included": True, "unobstructed": flags, "visible": flags, "height": 1.5})
    (root / "connectivity" / "scanA_connectivity.json").write_text(json.dumps(items))
    (root / "R2R_val.json").write_text(json.dumps(
        [{"scan": "scanA", "path_id": 9, "path": path, "heading": 0.0, "distance": 4.0, "instructions": ["go"]}]))
    return root


def test_path_through_unconnected_viewpoints(tmp_path):
    w = r2r_world(_mini_r2r(tmp_path, ["v0", "v2"]))
    with pytest.raises(WorldError, match="episode 9_0 jumps from v0 to v2"):
        w.episodes("val")
    w = r2r_world(_mini_r2r(tmp_path / "b", ["v0", "vX"]))
    with pytest.raises(WorldError, match="unknown viewpoint in path of episode 9_0 'vX' in scan scanA"):
        w.episodes("val")


def test_unknown_and_missing_scans(tmp_path):
    root = _mini_r2r(tmp_path, ["v0", "v1", "v2"])
    w = r2r_world(root)
    assert w.episodes("val")[0].instr_id == "9_0"
    with pytest.raises(WorldError, match="unknown scan 'nope'"):
        w.graph("nope")
    (root / "connectivity" / "scans.txt").write_text("scanA\nscanB\n")
    w = r2r_world(root)
    with pytest.raises(WorldError, match="scanB_connectivity.json: connectivity file of scan scanB not found"):
        w.graph("scanB")
    with pytest.raises(DataError, match="unknown split 'test'"):
        w.episodes("test")


def test_malformed_connectivity(tmp_path):
    f = tmp_path / "s_connectivity.json"
    f.write_text(json.dumps([{"image_id": "a", "pose": [0] * 16, "included": True, "unobstructed": [False, True]}]))
    with pytest.raises(WorldError, match="viewpoint a field 'unobstructed' has 2 flags, expected 1"):
        load_connectivity(f)
    f.write_text(json.dumps([{"image_id": "a", "pose": [0] * 12, "included": True, "unobstructed": [False]}]))
    with pytest.raises(WorldError, match="viewpoint a field 'pose' must be 16 numbers"):
        load_connectivity(f)
    f.write_text("{")
    with pytest.raises(LanaExplainError, match="s_connectivity.json: malformed JSON"):
        load_connectivity(f)


@pytest.mark.parametrize("scan, vp, what", [("a/b", "v1", "scan 'a/b'"), ("s1", "v/1", "viewpoint 'v/1'"),
                                            ("s1", "v\x001", "viewpoint 'v\\x001'"), ("..", "v1", "scan '..'"),
                                            ("s1", "v 1", "viewpoint 'v 1'")])
def test_hdf5_writer_refuses_ids_its_reader_cannot_read_back(tmp_path, scan, vp, what):
    arr = np.zeros((36, 4), np.float32)
    import re

    with pytest.raises(FeatureError, match=re.escape(f"item 1: {what} cannot be an HDF5 key")):
        write_hdf5_features(tmp_path / "f.hdf5", [("s0", "v0", arr), (scan, vp, arr)])
    assert not (tmp_path / "f.hdf5").exists()                    # nothing half-written


def test_hdf5_reader_refuses_a_virtual_dataset_without_its_source_and_external_links(tmp_path):
    import h5py

    arr = np.ones((36, 4), np.float32)
    write_hdf5_features(tmp_path / "src.hdf5", [("s0", "v0", arr)])
    layout = h5py.VirtualLayout(shape=(36, 4), dtype="f4")
    layout[:] = h5py.VirtualSource(str(tmp_path / "src.hdf5"), "s0_v0", shape=(36, 4))
    with h5py.File(tmp_path / "virtual.hdf5", "w") as f:
        f.create_virtual_dataset("s0_v0", layout, fillvalue=0)
        f["s0_v1"] = h5py.ExternalLink(str(tmp_path / "src.hdf5"), "s0_v0")
    store = HDF5FeatureStore(tmp_path / "virtual.hdf5")
    np.testing.assert_array_equal(store.get("s0", "v0"), arr)            # the source is there: read through
    with pytest.raises(FeatureError, match="external link"):
        store.get("s0", "v1")
    np.testing.assert_array_equal(HDF5FeatureStore(tmp_path / "virtual.hdf5", allow_external_links=True)
                                  .get("s0", "v1"), arr)
    store.close()
    (tmp_path / "src.hdf5").unlink()
    with pytest.raises(FeatureError, match="is virtual and its source .* is missing"):
        HDF5FeatureStore(tmp_path / "virtual.hdf5").get("s0", "v0")
