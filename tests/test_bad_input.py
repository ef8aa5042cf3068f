"""Issue 10, the readers' part: each bad input is built here and refused with the package's error, whose
message names the file, the field and the id (or the input is handled in a bounded, documented way)."""
from __future__ import annotations

import json
import math
import os
import stat
import time
import warnings
from pathlib import Path

import h5py
import numpy as np
import pytest
import torch

from lana_explain.data.episodes import Episode, SubInstruction, load_r2r_annotations, write_r2r_annotations
from lana_explain.data.vocab import TruncationWarning, Vocabulary, tokenize
from lana_explain.errors import CheckpointError, ConfigError, DataError, FeatureError, WorldError
from lana_explain.files import atomic_write_json, read_json
from lana_explain.metrics.results import load_results_file
from lana_explain.model import LanaConfig, LanaModel, load_checkpoint, save_checkpoint
from lana_explain.model.checkpoint import CONFIG_FILE, METADATA_FILE, WEIGHTS_FILE, checkpoint_digest
from lana_explain.world import HDF5FeatureStore, InMemoryFeatureStore, NavGraph, load_connectivity, r2r_world
from lana_explain.world.features import check_feature_dim, write_hdf5_features
from lana_explain.world.r2r import load_regions


# ------------------------------------------------------------------------------------------ helpers
def _conn_items(n: int = 3) -> list[dict]:
    items = []
    for i in range(n):
        flags = [abs(i - j) == 1 for j in range(n)]
        items.append({"image_id": f"v{i}", "pose": [1, 0, 0, 2.0 * i, 0, 1, 0, 0, 0, 0, 1, 1.5, 0, 0, 0, 1],
                      "included": True, "unobstructed": flags, "visible": flags, "height": 1.5})
    return items


def _write(path: Path, obj) -> Path:
    path.write_text(json.dumps(obj))
    return path


def _entry(**over) -> dict:
    e = {"scan": "scanA", "path_id": 9, "path": ["v0", "v1"], "heading": 0.5, "distance": 2.0,
         "instructions": ["walk to the door", "go ahead", "stop"]}
    e.update(over)
    return e


# ------------------------------------------------------------------------ connectivity (silent wrong graphs)
def _set(i: int, field: str, value, index: int | None = None):
    def edit(items: list[dict]) -> None:
        if index is None:
            items[i][field] = value
        else:
            items[i][field][index] = value
    return edit


@pytest.mark.parametrize("edit,match", [
    # truthiness would make v0-v2 an edge
    (_set(0, "unobstructed", "false", 2),
     r"scanA_connectivity\.json: entry 0, viewpoint v0 field 'unobstructed'\[2\] must be a list of true/false flags"),
    (_set(2, "included", "false"), r"entry 2, viewpoint v2 field 'included' must be true or false"),
    (_set(2, "included", 0), r"entry 2, viewpoint v2 field 'included' must be true or false"),
    (_set(3, "image_id", "v1"), r"scanA_connectivity\.json: viewpoint v1 is listed twice \(entries 1 and 3\)"),
    (_set(1, "height", "tall"), r"viewpoint v1 field 'height'"),
    (_set(1, "pose", float("nan"), 7), r"viewpoint v1 field 'pose'\[7\] must be 16 numbers.*finite"),
    (_set(1, "pose", "1.5", 3), r"viewpoint v1 field 'pose'\[3\] must be 16 numbers"),
    (_set(0, "visible", [True]), r"viewpoint v0 field 'visible' has 1 flags, expected 4"),
    (_set(0, "unobstructed", True, 3), r"viewpoint v0 field 'unobstructed' marks v3 navigable but viewpoint v3 "
                                       r"does not mark v0"),
], ids=["unobstructed-string", "included-string", "included-int", "duplicate-image_id", "height-string",
        "pose-nan", "pose-string", "visible-length", "one-sided-edge"])
def test_connectivity_refused_by_name(tmp_path, edit, match):
    items = _conn_items(4)
    edit(items)
    with pytest.raises(WorldError, match=match):
        load_connectivity(_write(tmp_path / "scanA_connectivity.json", items))


@pytest.mark.outcome("accepted")
def test_real_booleans_still_make_the_graph(tmp_path):
    items = _conn_items()
    items[2]["included"] = False
    g = load_connectivity(_write(tmp_path / "scanA_connectivity.json", items))
    assert g.viewpoints == ["v0", "v1"] and g.edges() == [("v0", "v1")]


def test_no_included_viewpoint_is_named(tmp_path):
    items = _conn_items()
    for it in items:
        it["included"] = False
    with pytest.raises(WorldError, match="no viewpoint of scan scanA is included"):
        load_connectivity(_write(tmp_path / "scanA_connectivity.json", items))


def test_deeply_nested_json_is_named_in_both_readers(tmp_path):
    deep = "[" * 100_000 + "]" * 100_000
    (tmp_path / "scanA_connectivity.json").write_text(deep)
    with pytest.raises(WorldError, match=r"scanA_connectivity\.json: .*nested too deeply"):
        load_connectivity(tmp_path / "scanA_connectivity.json")
    (tmp_path / "R2R_val.json").write_text(deep)
    with pytest.raises(DataError, match=r"R2R_val\.json: annotation file is nested too deeply"):
        load_r2r_annotations(tmp_path / "R2R_val.json")
    (tmp_path / "results.json").write_text(deep)
    with pytest.raises(DataError, match=r"results\.json: results file is nested too deeply"):
        load_results_file(tmp_path / "results.json")


def _root(tmp_path: Path) -> Path:
    root = tmp_path / "r2r"
    (root / "connectivity").mkdir(parents=True)
    _write(root / "connectivity" / "scanA_connectivity.json", _conn_items())
    _write(root / "R2R_val.json", [_entry(path=["v0", "v1", "v2"])])
    return root


def test_non_utf8_scans_txt_is_named(tmp_path):
    root = _root(tmp_path)
    (root / "connectivity" / "scans.txt").write_bytes(b"scanA\n\xff\xfescanB\n")
    with pytest.raises(WorldError, match=r"scans\.txt: scan list is not UTF-8 text"):
        r2r_world(root)


def test_scans_txt_refuses_paths_and_repeats(tmp_path):
    root = _root(tmp_path)
    (root / "connectivity" / "scans.txt").write_text("scanA\n../../etc/passwd\n")
    with pytest.raises(WorldError, match=r"scans\.txt: scan 2 '\.\./\.\./etc/passwd' is not a scan id"):
        r2r_world(root)
    (root / "connectivity" / "scans.txt").write_text("scanA\nscanA\n")
    with pytest.raises(WorldError, match=r"scans\.txt: scan scanA is listed twice"):
        r2r_world(root)


def test_regions_must_map_viewpoints_to_labels(tmp_path):
    f = _write(tmp_path / "scanA_regions.json", {"v0": "kitchen", "v1": 3})
    with pytest.raises(WorldError, match=r"scanA_regions\.json: viewpoint v1 room label: .*string, got 3"):
        load_regions(f)
    with pytest.raises(WorldError, match=r"expected an object"):
        load_regions(_write(f, ["kitchen"]))
    assert load_regions(_write(f, {"v0": "kitchen"})) == {"v0": "kitchen"}


# ------------------------------------------------------------------------------------------ NavGraph
@pytest.mark.parametrize("bad", [(1.0, 2.0), (1.0, 2.0, 3.0, 4.0), "xyz", None, [[1, 2, 3]]])
def test_navgraph_refuses_positions_of_the_wrong_shape(bad):
    # Two 2-D positions used to be reshaped silently into one 3-D position.
    with pytest.raises(WorldError, match=r"scan s viewpoint b has position .* expected 3 numbers"):
        NavGraph("s", {"a": (0.0, 0.0, 0.0), "b": bad}, [])


def test_navgraph_refuses_bad_edges_and_heights():
    with pytest.raises(WorldError, match=r"edge 0 is 'ab', expected a pair"):
        NavGraph("s", {"a": (0, 0, 0), "b": (1, 0, 0)}, ["ab"])
    with pytest.raises(WorldError, match=r"viewpoint a has height nan"):
        NavGraph("s", {"a": (0, 0, 0)}, [], heights={"a": float("nan")})


# ------------------------------------------------------------------------------------------ annotations
def test_empty_instruction_list_is_refused_not_dropped(tmp_path):
    f = _write(tmp_path / "R2R_val.json", [_entry(path_id=1), _entry(path_id=2, instructions=[])])
    with pytest.raises(DataError, match=r"R2R_val\.json: entry 1 \(path_id 2\) field 'instructions' "
                                        r"must be a non-empty list"):
        load_r2r_annotations(f)


def test_blank_instruction_is_refused_by_instr_id(tmp_path):
    f = _write(tmp_path / "R2R_val.json", [_entry(path_id=5, instructions=["go", "  \n"])])
    with pytest.raises(DataError, match=r"entry 0 \(path_id 5\): instruction 1 \(instr_id 5_1\) is empty"):
        load_r2r_annotations(f)


def test_nan_heading_is_refused(tmp_path):
    f = tmp_path / "R2R_val.json"
    f.write_text(json.dumps([_entry(path_id=3, heading=float("nan"))]))   # json writes NaN
    assert "NaN" in f.read_text()
    with pytest.raises(DataError, match=r"entry 0 \(path_id 3\) field 'heading': .*finite"):
        load_r2r_annotations(f)
    f.write_text(json.dumps([_entry(path_id=3, heading="north")]))
    with pytest.raises(DataError, match=r"path_id 3\) field 'heading'"):
        load_r2r_annotations(f)


def test_non_number_distance_is_named(tmp_path):
    f = _write(tmp_path / "R2R_val.json", [_entry(path_id=4, distance="far")])
    with pytest.raises(DataError, match=r"entry 0 \(path_id 4\) field 'distance'"):
        load_r2r_annotations(f)
    with pytest.raises(DataError, match=r"entry 0 \(path_id 4\) field 'distance'"):
        load_r2r_annotations(_write(f, [_entry(path_id=4, distance=-1.0)]))


def test_path_id_of_the_wrong_type(tmp_path):
    f = _write(tmp_path / "R2R_val.json", [_entry(path_id=1.5)])
    with pytest.raises(DataError, match=r"entry 0 \(path_id 1\.5\) field 'path_id': Input should be an integer "
                                        r"or a non-empty string"):
        load_r2r_annotations(f)


def test_duplicate_instr_id_names_both_entries(tmp_path):
    f = _write(tmp_path / "R2R_val.json", [_entry(path_id=1), _entry(path_id=2), _entry(path_id="1")])
    with pytest.raises(DataError, match=r"instr_id 1_0 occurs twice \(path_id '1' in entries 0 and 2\)"):
        load_r2r_annotations(f)


def test_sub_instruction_steps_must_lie_on_the_path(tmp_path):
    subs = [[{"text": "go", "steps": [0, 1]}], [{"text": "go", "steps": [0, 5]}]]
    f = _write(tmp_path / "R2R_val.json", [_entry(path_id=6, instructions=["a", "b"], sub_instructions=subs)])
    with pytest.raises(DataError, match=r"path_id 6\): field 'sub_instructions'\[1\]\[0\] covers steps 0\.\.5"):
        load_r2r_annotations(f)


def test_duplicate_detection_is_linear(tmp_path):
    # 60,000 instructions with the repeat at the very end: the old `ids.count` loop took minutes here.
    entries = [_entry(path_id=i) for i in range(20_000)] + [_entry(path_id=0)]
    f = _write(tmp_path / "R2R_big.json", entries)
    t0 = time.perf_counter()
    with pytest.raises(DataError, match=r"instr_id 0_0 occurs twice \(path_id 0 in entries 0 and 20000\)"):
        load_r2r_annotations(f)
    assert time.perf_counter() - t0 < 10.0


@pytest.mark.outcome("accepted")
def test_valid_annotations_round_trip(tmp_path):
    eps = [Episode("7_0", 7, "scanA", ["v0", "v1"], 1.25, "walk", 2.0),
           Episode("7_1", 7, "scanA", ["v0", "v1"], 1.25, "turn", 2.0)]
    back = load_r2r_annotations(write_r2r_annotations(tmp_path / "R2R_x.json", eps))
    assert [e.to_dict() for e in back] == [e.to_dict() for e in eps]
    assert isinstance(back[0].heading, float) and back[0].path_id == 7


def test_episode_record_round_trip_and_refusals():
    ep = Episode("7_0", 7, "scanA", ["v0", "v1"], 1.25, "walk", 2.0, [SubInstruction("walk", 0, 1)])
    assert Episode.from_dict(ep.to_dict()) == ep
    with pytest.raises(DataError, match=r"ep\.json: field 'heading': .*finite"):
        Episode.from_dict({**ep.to_dict(), "heading": float("inf")}, source="ep.json")
    with pytest.raises(DataError, match=r"episode: has no field 'path'"):
        Episode.from_dict({k: v for k, v in ep.to_dict().items() if k != "path"})
    with pytest.raises(DataError, match=r"sub-instruction .* must be"):
        SubInstruction.from_dict({"text": "go", "steps": [0]})


# ------------------------------------------------------------------------------------------ results
def test_results_nan_heading_is_named(tmp_path):
    f = tmp_path / "res.json"
    f.write_text(json.dumps([{"instr_id": "7_0", "trajectory": [["A", 0.0, 0.0], ["B", float("nan"), 0.0]]}]))
    with pytest.raises(DataError, match=r"res\.json: entry 0 \(instr_id '7_0'\): trajectory step 1 has heading nan, "
                                        r"expected a finite number"):
        load_results_file(f)


# ------------------------------------------------------------------------------------------ features
def test_hdf5_group_where_a_dataset_belongs(tmp_path):
    f = tmp_path / "features.hdf5"
    with h5py.File(f, "w") as h:
        h.create_group("scanA_v0")
    with pytest.raises(FeatureError, match=r"features\.hdf5: entry 'scanA_v0' is a Group, expected a dataset"):
        HDF5FeatureStore(f)
    with h5py.File(f, "w") as h:
        h.create_dataset("scanA_v0", data=np.zeros((36, 8), np.float32))
        h.create_group("scanA_v1")
    store = HDF5FeatureStore(f)
    with pytest.raises(FeatureError, match=r"entry 'scanA_v1' is a Group"):
        store.get("scanA", "v1")
    store.close()


def test_hdf5_integer_features_and_float32_overflow(tmp_path):
    f = tmp_path / "features.hdf5"
    with h5py.File(f, "w") as h:
        h.create_dataset("scanA_v0", data=np.zeros((36, 8), np.int64))
    with pytest.raises(FeatureError, match=r"dataset /scanA_v0 has dtype int64"):
        HDF5FeatureStore(f)
    big = np.full((36, 8), 1e300)
    with pytest.raises(FeatureError, match="beyond float32's range"):
        InMemoryFeatureStore({("scanA", "v0"): big})


@pytest.mark.outcome("accepted")
def test_feature_membership_takes_only_pairs(tmp_path):
    arr = np.zeros((36, 4), np.float32)
    mem = InMemoryFeatureStore({("a", "b"): arr})
    h5 = HDF5FeatureStore(write_hdf5_features(tmp_path / "f.hdf5", [("a", "b", arr)]))
    for store in (mem, h5):
        assert ("a", "b") in store and store.holds("a", "b")
        assert "ab" not in store and ("a", "c") not in store and (["a"], "b") not in store and 3 not in store
    h5.close()


def test_feature_dimension_must_match_the_model():
    store = InMemoryFeatureStore({("s", "a"): np.zeros((36, 64), np.float32)}, source="feats.hdf5")
    with pytest.raises(FeatureError, match=r"feats\.hdf5: view features have dimension 64, but agent X "
                                           r"expects view_dim 512"):
        check_feature_dim(store, 512, "agent X")
    with pytest.raises(FeatureError, match="has no view features"):
        check_feature_dim(None, 512)
    check_feature_dim(store, 64)


def test_agent_refuses_features_of_another_dimension(tmp_path):
    from lana_explain.agent import load_agent

    store = InMemoryFeatureStore({("scanA", f"v{i}"): np.zeros((36, 64), np.float32) for i in range(3)})
    world = r2r_world(_root(tmp_path), features=store)     # a fresh world: the cached toy world stays as it is
    agent = load_agent("mt")
    ep = world.episodes("val")[0]
    for call in (lambda: agent.follow(world, [ep]), lambda: agent.start(world, [ep]),
                 lambda: agent.describe(world, [ep])):
        with pytest.raises(FeatureError, match=r"dimension 64, but agent LANA_mt expects view_dim 512"):
            call()


# ------------------------------------------------------------------------------------------ checkpoints
def _small(tmp_path: Path, name: str = "ckpt", metadata: dict | None = None) -> Path:
    torch.manual_seed(0)
    vocab = Vocabulary(["walk", "left", "stop"])
    model = LanaModel(LanaConfig.tiny(len(vocab), view_dim=8, d_model=16, n_heads=2, d_ff=32)).eval()
    return save_checkpoint(tmp_path / name, model, vocab, metadata or {"recipe": "mt", "training_steps": 3})


def _rewrite_tensor(path: Path, name: str, value: float) -> None:
    from safetensors.torch import load_file, save_file

    state = load_file(str(path / WEIGHTS_FILE))
    state[name] = torch.full_like(state[name], value)
    save_file(state, str(path / WEIGHTS_FILE), metadata={"format": "pt"})


@pytest.mark.parametrize("with_digest", [True, False])
def test_nan_weights_are_refused_at_load(tmp_path, with_digest):
    path = _small(tmp_path)
    tensor = sorted(load_checkpoint(path)[0].state_dict())[-1]
    _rewrite_tensor(path, tensor, float("nan"))
    meta = json.loads((path / METADATA_FILE).read_text())
    if with_digest:
        meta["weights_sha256"] = checkpoint_digest(path)   # a consistent digest: finiteness still checked
    else:
        del meta["weights_sha256"]
    (path / METADATA_FILE).write_text(json.dumps(meta))
    with pytest.raises(CheckpointError, match=rf"{WEIGHTS_FILE}: tensor '{tensor}' holds NaN or inf"):
        load_checkpoint(path)


class _Payload:
    """Unpickling this creates the file `marker`: proof that a pickle ran."""

    def __init__(self, marker: Path) -> None:
        self.marker = marker

    def __reduce__(self):
        return (open, (str(self.marker), "w"))


@pytest.mark.parametrize("how", ["torch.save", "pickle"])
def test_pickled_weights_are_refused_never_run(tmp_path, how):
    import pickle

    path = _small(tmp_path)
    marker = tmp_path / "pwned"
    if how == "torch.save":
        torch.save({"x": _Payload(marker)}, path / WEIGHTS_FILE)
    else:
        (path / WEIGHTS_FILE).write_bytes(pickle.dumps(_Payload(marker)))
    torch.save({"x": _Payload(marker)}, path / "model.pt")            # a pickle beside it is never read
    with pytest.raises(CheckpointError, match=rf"{WEIGHTS_FILE}: this is a pickle \(torch\.save\) file, not "
                                              r"safetensors; it was not loaded"):
        load_checkpoint(path, verify_digest=False)
    assert not marker.exists()


def test_digest_is_always_written_and_checked(tmp_path):
    path = _small(tmp_path, metadata={"weights_sha256": "0" * 64, "recipe": "mt"})
    meta = json.loads((path / METADATA_FILE).read_text())
    assert meta["weights_sha256"] == checkpoint_digest(path) != "0" * 64
    meta["weights_sha256"] = "f" * 64
    (path / METADATA_FILE).write_text(json.dumps(meta))
    with pytest.raises(CheckpointError, match=r"sha256 .* differs from metadata\.json field 'weights_sha256'"):
        load_checkpoint(path)


def test_metadata_fields_of_the_wrong_type(tmp_path):
    path = _small(tmp_path)
    meta = json.loads((path / METADATA_FILE).read_text())
    for field, bad in (("weights_sha256", 5), ("weights_sha256", "abc"), ("training_steps", -1),
                       ("training_steps", "12"), ("train_config", [1])):
        (path / METADATA_FILE).write_text(json.dumps({**meta, field: bad}))
        with pytest.raises(CheckpointError, match=rf"{METADATA_FILE}: field '{field}'"):
            load_checkpoint(path)


def test_resume_metadata_without_train_config(tmp_path):
    path = _small(tmp_path)
    with pytest.raises(CheckpointError, match=rf"{METADATA_FILE}: no field 'train_config'"):
        load_checkpoint(path, require_metadata=("training_steps", "train_config"))
    assert load_checkpoint(path, require_metadata=("training_steps",))[2]["training_steps"] == 3


@pytest.mark.parametrize("field,value", [("n_route_decoder_layers", 20_000), ("d_model", 1 << 20),
                                         ("vocab_size", 10**9), ("max_words", 10**7)])
def test_config_upper_bounds_are_checked_before_building(tmp_path, field, value):
    path = _small(tmp_path)
    cfg = json.loads((path / CONFIG_FILE).read_text())
    cfg[field] = value
    (path / CONFIG_FILE).write_text(json.dumps(cfg))
    t0 = time.perf_counter()
    with pytest.raises(CheckpointError, match=rf"{CONFIG_FILE}: LanaConfig field '{field}' must be <="):
        load_checkpoint(path)
    assert time.perf_counter() - t0 < 2.0


def test_config_parameter_budget():
    with pytest.raises(ConfigError, match="parameters, more than"):
        LanaConfig.tiny(1000, d_model=8192, n_heads=8, d_ff=65536)
    paper = LanaConfig.paper(3000, view_dim=768)
    with torch.device("meta"):
        n = sum(p.numel() for p in LanaModel(paper).parameters())
    assert abs(paper.estimated_parameters() - n) / n < 0.05


def test_deeply_nested_checkpoint_json(tmp_path):
    path = _small(tmp_path)
    (path / CONFIG_FILE).write_text("[" * 100_000)
    with pytest.raises(CheckpointError, match=rf"{CONFIG_FILE}: {CONFIG_FILE} is nested too deeply"):
        load_checkpoint(path)


# ------------------------------------------------------------------------------------------ umask
@pytest.fixture()
def umask_022():
    old = os.umask(0o022)
    yield
    os.umask(old)


def _mode(p: Path) -> int:
    return stat.S_IMODE(p.stat().st_mode)


@pytest.mark.outcome("accepted")
def test_atomic_writes_follow_the_umask(tmp_path, umask_022):
    assert _mode(atomic_write_json(tmp_path / "a.json", [1])) == 0o644
    assert _mode(write_hdf5_features(tmp_path / "f.hdf5", [("s", "a", np.zeros((36, 4), np.float32))])) == 0o644
    path = _small(tmp_path)
    assert _mode(path) == 0o755
    assert {f.name: _mode(f) for f in path.iterdir()} == {n: 0o644 for n in
                                                          (WEIGHTS_FILE, CONFIG_FILE, "vocab.json", METADATA_FILE)}
    os.umask(0o077)
    assert _mode(atomic_write_json(tmp_path / "b.json", [1])) == 0o600
    assert _mode(_small(tmp_path, "private")) == 0o700


@pytest.mark.outcome("accepted")
def test_export_world_follows_the_umask(tmp_path, umask_022):
    from lana_explain.world import export_world, load_world

    world = load_world("toy")
    out = export_world(world, tmp_path / "export", splits=["val_unseen"], features=False)
    assert _mode(out) == 0o755
    assert _mode(out / "R2R_val_unseen.json") == 0o644
    assert all(_mode(f) == 0o644 for f in (out / "connectivity").iterdir())


# ------------------------------------------------------------------------------------------ tokenizer
def test_tokenizer_edge_cases():
    vocab = Vocabulary(["walk", "left"])
    assert vocab.encode("", add_bos=True, add_eos=True) == [vocab.bos_id, vocab.eos_id]
    assert vocab.encode(" \t\n ") == []
    assert vocab.encode("!!! ... ???") == [vocab.unk_id] * 9
    assert vocab.encode("Café naïve 客厅") == [vocab.unk_id] * 3     # one UNK per word, not per character
    assert tokenize("Walk LEFT, then stop.") == ["walk", "left", ",", "then", "stop", "."]
    with pytest.warns(TruncationWarning, match="instruction of 5000 words cut to the first 78"):
        ids = vocab.encode("walk " * 5000, max_len=80, add_bos=True, add_eos=True)
    assert len(ids) == 80 and ids[0] == vocab.bos_id and ids[-1] == vocab.eos_id
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert vocab.encode("walk left", max_len=80) == [4, 5]
    with pytest.raises(ConfigError, match="max_len must be an integer >= 2"):
        vocab.encode("walk", max_len=1, add_bos=True, add_eos=True)
    with pytest.raises(DataError, match="expected an instruction string"):
        vocab.encode(42)
    with pytest.raises(DataError, match="expected an instruction string"):
        tokenize(None)
    with pytest.raises(DataError, match="word id 'x' is not an integer"):
        vocab.decode(["x"])


@pytest.mark.outcome("accepted")
@pytest.mark.parametrize("text", ["", "   ", "?!.,;", "walk " * 3000, "Geh ins Schlafzimmer, dann nach links. 向左转",
                                  "zzqx blorf wug"])
def test_odd_instructions_never_crash_the_agent(text):
    from lana_explain.agent import load_agent
    from lana_explain.world import load_world

    world = load_world("toy")
    agent = load_agent("mt")
    ep = world.episodes("val_unseen")[0]
    odd = Episode(ep.instr_id, ep.path_id, ep.scan, ep.path, ep.heading, text, ep.distance)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", TruncationWarning)
        (res,) = agent.follow(world, [odd], max_actions=15)
    assert 1 <= len(res.trajectory) <= 16 and res.path[0] == ep.start


@pytest.mark.outcome("warned")
def test_a_batch_of_long_instructions_gives_one_warning_with_the_count():
    from lana_explain.agent.follow import instruction_tensors

    vocab = Vocabulary(["walk", "left"])
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        t = instruction_tensors(vocab, ["walk " * 100, "walk left", "left " * 90], 80, 0)
    cuts = [w for w in caught if issubclass(w.category, TruncationWarning)]
    assert len(cuts) == 1 and "2 of 3 instructions cut to the first 80 words (the longest has 100)" in str(cuts[0].message)
    assert t.shape == (3, 80) and t[1, :2].tolist() == [4, 5] and int(t[1, 2]) == 0


def _toy_scene() -> dict:
    from lana_explain.world import load_world

    world = load_world("toy")
    return json.loads(json.dumps(world.scene(world.scans[0]).to_dict()))


@pytest.mark.parametrize("edit, message", [
    (lambda d: d["rooms"][0].update(x0=float("nan")), r"field 'rooms'\[0\]\['x0'\]"),
    (lambda d: d["rooms"][0].update(floor=1.5), r"field 'rooms'\[0\]\['floor'\]"),
    (lambda d: d["doors"][0].update(kind="window"), r"field 'doors'\[0\]\['kind'\]"),
    (lambda d: d["objects"][0].update(size=[0.5, 0.0, 0.5]), r"field 'objects'\[0\]\['size'\]\[1\]"),
    (lambda d: d["objects"][0].update(shape="round"), r"field 'objects'\[0\]\['shape'\]"),
    (lambda d: d["rooms"][0].update(x1=d["rooms"][0]["x0"]), "is not a rectangle"),
    (lambda d: d["doors"][0].update(rooms=[d["doors"][0]["rooms"][0]] * 2), "must name two different rooms"),
    (lambda d: d["objects"].append(dict(d["objects"][0])), "object id 'o000' is given twice"),
    (lambda d: d.update(scan="another"), "the file is the scene of scan"),
])
def test_a_malformed_scene_is_refused_by_field(tmp_path, edit, message):
    from lana_explain.world.r2r import load_scene

    d = _toy_scene()
    edit(d)
    f = tmp_path / f"{_toy_scene()['scan']}_scene.json"
    f.write_text(json.dumps(d))
    with pytest.raises(WorldError, match=message):
        load_scene(f)


@pytest.mark.outcome("accepted")
def test_a_scene_reads_back_equal(tmp_path):
    from lana_explain.world import load_world
    from lana_explain.world.r2r import load_scene

    world = load_world("toy")
    for scan in world.scans[:5]:
        f = tmp_path / f"{scan}_scene.json"
        f.write_text(json.dumps(world.scene(scan).to_dict()))
        assert load_scene(f) == world.scene(scan)
