"""Property-based fuzzing (hypothesis) of every reader and the tokenizer: arbitrary JSON-ish values,
mutations of valid files and random bytes. The property: a reader either returns or raises the
package's `LanaExplainError`; nothing else escapes (no TypeError, KeyError, RecursionError, ...).

The budget is fixed and the examples are derandomized, so CI runs the same cases every time. Each case
is counted by reader and input kind; the counts are written to tests/out/fuzz_counts.json (untracked)
at the end of the session, for the README table of bad inputs tried.
"""
from __future__ import annotations

import copy
import json
import shutil
import warnings
from collections import defaultdict
from pathlib import Path

import h5py
import numpy as np
import pytest
import torch
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from lana_explain.data.episodes import Episode, SubInstruction, load_r2r_annotations
from lana_explain.data.vocab import Vocabulary, detokenize, tokenize
from lana_explain.errors import LanaExplainError
from lana_explain.metrics.results import load_results_file, score_results
from lana_explain.model import LanaConfig, LanaModel, load_checkpoint, save_checkpoint
from lana_explain.model.checkpoint import CONFIG_FILE, METADATA_FILE, VOCAB_FILE, WEIGHTS_FILE, checkpoint_digest
from lana_explain.world import (HDF5FeatureStore, InMemoryFeatureStore, NavGraph, load_connectivity, r2r_world,
                                write_hdf5_features)
from lana_explain.world.r2r import load_regions, load_scene

COUNTS_FILE = Path(__file__).resolve().parent / "out" / "fuzz_counts.json"

FAST = settings(max_examples=100, deadline=None, derandomize=True, database=None,
                suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])
SLOW = settings(FAST, max_examples=30)   # checkpoints and HDF5 files: each case writes and reads files


# ------------------------------------------------------------------------------------ counting
class Tally:
    def __init__(self) -> None:
        self.counts: dict[str, dict[str, int]] = defaultdict(lambda: defaultdict(int))

    def run(self, reader: str, kind: str, fn) -> None:
        """Run one case: returning or raising LanaExplainError passes; any other exception fails the test."""
        c = self.counts[reader]
        c["cases"] += 1
        c[f"kind:{kind}"] += 1
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                fn()
        except LanaExplainError:
            c["refused"] += 1
        except Exception:
            c["other"] += 1            # counted, then the test fails on it
            raise
        else:
            c["accepted"] += 1

    def must_refuse(self, reader: str, kind: str, fn) -> None:
        """A case that must be refused with the package's error: accepting it fails the test."""
        before = self.counts[reader]["refused"]
        self.run(reader, kind, fn)
        assert self.counts[reader]["refused"] == before + 1, f"{reader}: a {kind} case was accepted"


@pytest.fixture(scope="session")
def tally():
    t = Tally()
    yield t
    COUNTS_FILE.parent.mkdir(parents=True, exist_ok=True)
    old = json.loads(COUNTS_FILE.read_text()) if COUNTS_FILE.is_file() else {}
    if not isinstance(old, dict):
        old = {}
    for reader, c in t.counts.items():     # a partial run (-k) keeps the other readers' last counts
        kinds = {k[5:]: v for k, v in sorted(c.items()) if k.startswith("kind:")}
        old[reader] = {"cases": c["cases"], "refused": c["refused"], "accepted": c["accepted"], "other": c["other"],
                       "kinds": kinds}
    COUNTS_FILE.write_text(json.dumps(dict(sorted(old.items())), indent=2) + "\n")


_FUZZ_DIR: list[Path] = []


@pytest.fixture(scope="session")
def work(tmp_path_factory) -> Path:
    if not _FUZZ_DIR:
        _FUZZ_DIR.append(tmp_path_factory.mktemp("fuzz"))
    return _FUZZ_DIR[0]


# ------------------------------------------------------------------------------------ strategies
TRICKY = st.sampled_from(["false", "true", "", "0", "NaN", "null", "../x", "v0", -1, 0, 1, 2**70, -2**70,
                          1e308, -0.0, float("nan"), float("inf"), True, False, None, [], {}])
LEAVES = st.none() | st.booleans() | st.integers() | st.floats() | st.text(max_size=12) | TRICKY
JSON = st.recursive(LEAVES, lambda c: st.lists(c, max_size=4) | st.dictionaries(st.text(max_size=8), c, max_size=4),
                    max_leaves=12)


def mutate(data, obj):
    """Apply 1-3 random edits to a copy of `obj`: replace a value, delete a key/item, or duplicate one."""
    obj = copy.deepcopy(obj)
    for _ in range(data.draw(st.integers(1, 3), label="edits")):
        parent, key, node = None, None, obj
        while isinstance(node, (list, dict)) and node and data.draw(st.integers(0, 3), label="descend") > 0:
            keys = list(range(len(node))) if isinstance(node, list) else sorted(node, key=str)
            key = data.draw(st.sampled_from(keys), label="key")
            parent, node = node, node[key]
        op = data.draw(st.sampled_from(["replace", "delete", "duplicate"]), label="op")
        if parent is None:
            if op == "replace":
                obj = data.draw(JSON, label="root")
            continue
        if op == "replace":
            parent[key] = data.draw(JSON, label="value")
        elif op == "delete":
            del parent[key]
        elif isinstance(parent, list):
            parent.append(copy.deepcopy(parent[key]))
        else:
            parent[data.draw(st.text(max_size=6), label="newkey")] = copy.deepcopy(parent[key])
    return obj


def _conn(n: int = 4) -> list[dict]:
    return [{"image_id": f"v{i}", "pose": [1, 0, 0, 1.5 * i, 0, 1, 0, 0.5 * i, 0, 0, 1, 1.5, 0, 0, 0, 1],
             "included": True, "unobstructed": [abs(i - j) == 1 for j in range(n)],
             "visible": [abs(i - j) == 1 for j in range(n)], "height": 1.5} for i in range(n)]


def _annotations() -> list[dict]:
    return [{"scan": "scanA", "path_id": 7, "path": ["v0", "v1", "v2"], "heading": 0.5, "distance": 3.0,
             "instructions": ["walk past the door", "turn left", "stop"],
             "sub_instructions": [[{"text": "walk", "steps": [0, 2]}]] * 3},
            {"scan": "scanA", "path_id": "8", "path": ["v3"], "heading": 1.0, "instructions": ["stay"]}]


def _results() -> list[dict]:
    return [{"instr_id": "7_0", "trajectory": [["v0", 0.5, 0.0], ["v1", 0.5, 0.0], ["v2", 0.1, 0.0]]},
            {"instr_id": "7_1", "trajectory": [["v0", 0.5, 0.0]]}]


_SCENE: list[dict] = []


def _scene() -> dict:
    """Two rooms of a toy house's scene, with its doors and objects (computed once)."""
    if not _SCENE:
        from lana_explain.world import load_world

        world = load_world("toy")
        full = world.scene(world.scans[0]).to_dict()
        door = full["doors"][0]                    # the two rooms it joins, and two of their objects
        rooms = [r for r in full["rooms"] if r["id"] in door["rooms"]]
        objects = [o for o in full["objects"] if o["room"] in door["rooms"]][:2]
        _SCENE.append({"scan": "scanA", "rooms": rooms, "doors": [door], "objects": objects})
    return copy.deepcopy(_SCENE[0])


READERS = {
    "scene": (_scene, load_scene, "scanA_scene.json"),
    "annotations": (_annotations, load_r2r_annotations, "R2R_val.json"),
    "connectivity": (_conn, load_connectivity, "scanA_connectivity.json"),
    "regions": (lambda: {"v0": "kitchen", "v1": "hallway"}, load_regions, "scanA_regions.json"),
    "results": (_results, load_results_file, "results.json"),
    "vocabulary": (lambda: Vocabulary(["walk", "left"]).to_dict(), Vocabulary.load, "vocab.json"),
}


def _write_json(path: Path, obj) -> Path:
    path.write_text(json.dumps(obj))
    return path


# ------------------------------------------------------------------------------------ JSON readers
@pytest.mark.parametrize("reader", sorted(READERS))
@FAST
@given(data=st.data())
def test_json_reader_mutated_valid_file(tally, work, reader, data):
    valid, load, name = READERS[reader]
    f = _write_json(work / name, mutate(data, valid()))
    tally.run(reader, "mutated", lambda: load(f))


@pytest.mark.parametrize("reader", sorted(READERS))
@FAST
@given(value=JSON)
def test_json_reader_arbitrary_json(tally, work, reader, value):
    _, load, name = READERS[reader]
    f = _write_json(work / name, value)
    tally.run(reader, "json", lambda: load(f))


@pytest.mark.parametrize("reader", sorted(READERS))
@FAST
@given(raw=st.binary(max_size=300) | st.sampled_from([b"[" * 50_000, b"\xff\xfe[]", b'{"a": 1' * 3, b"1" * 5000]))
def test_json_reader_random_bytes(tally, work, reader, raw):
    _, load, name = READERS[reader]
    f = work / name
    f.write_bytes(raw)
    tally.run(reader, "bytes", lambda: load(f))


def test_valid_files_are_accepted(work):
    """The fuzz bases are valid: a mutation is what makes a case bad (else the fuzzing proves little)."""
    for reader, (valid, load, name) in READERS.items():
        load(_write_json(work / name, valid()))
    g = load_connectivity(_write_json(work / "scanA_connectivity.json", _conn()))
    assert g.n_edges == 3


@FAST
@given(data=st.data())
def test_episode_record_mutated(tally, data):
    record = Episode("7_0", 7, "scanA", ["v0", "v1"], 0.5, "walk", 1.5,
                     [SubInstruction("walk", 0, 1)], {"joined_from": [1, 2]}).to_dict()
    tally.run("Episode.from_dict", "mutated", lambda: Episode.from_dict(mutate(data, record)))


# ------------------------------------------------------------------------------------ results scoring
_EPISODES = [Episode("7_0", 7, "scanA", ["v0", "v1", "v2"], 0.5, "walk", 3.0),
             Episode("7_1", 7, "scanA", ["v0", "v1"], 0.5, "turn", 1.5)]


@FAST
@given(data=st.data())
def test_score_results_mutated(tally, work, data):
    graph = load_connectivity(_write_json(work / "scanA_connectivity.json", _conn()))
    results = mutate(data, _results())
    tally.run("score_results", "mutated",
              lambda: score_results(results, _EPISODES, {"scanA": graph}, allow_missing=True))


# ------------------------------------------------------------------------------------ a whole R2R directory
@FAST
@given(scans=st.binary(max_size=80) | st.text(max_size=40).map(str.encode), data=st.data())
def test_r2r_directory(tally, work, scans, data):
    root = work / "r2r_dir"
    shutil.rmtree(root, ignore_errors=True)
    (root / "connectivity").mkdir(parents=True)
    (root / "regions").mkdir()
    (root / "scenes").mkdir()
    _write_json(root / "connectivity" / "scanA_connectivity.json", mutate(data, _conn()))
    _write_json(root / "regions" / "scanA_regions.json", {"v0": "kitchen"})
    _write_json(root / "scenes" / "scanA_scene.json", _scene())
    _write_json(root / "R2R_val.json", _annotations())
    if data.draw(st.booleans(), label="scans.txt"):
        (root / "connectivity" / "scans.txt").write_bytes(scans)

    def load():
        world = r2r_world(root)
        for scan in world.scans:
            world.graph(scan)
            world.regions(scan)
            world.scene(scan)
        world.episodes("val")

    tally.run("r2r_world", "directory", load)


# ------------------------------------------------------------------------------------ NavGraph
@FAST
@given(positions=st.dictionaries(st.text(max_size=3), JSON, max_size=4) |
       st.dictionaries(st.text(max_size=3), st.lists(st.floats(), max_size=4), max_size=4),
       edges=st.lists(JSON, max_size=4) | st.lists(st.tuples(st.text(max_size=3), st.text(max_size=3)), max_size=4))
def test_navgraph(tally, positions, edges):
    def build():
        g = NavGraph("s", positions, edges)
        for vp in g.viewpoints:
            g.neighbors(vp)
        g.compute_shortest_paths()

    tally.run("NavGraph", "values", build)


# ------------------------------------------------------------------------------------ HDF5 features
def _dataset_values(data):
    shape = data.draw(st.sampled_from([(36, 4), (36, 0), (35, 4), (36,), (36, 4, 1), (), (4, 36)]), label="shape")
    dtype = data.draw(st.sampled_from(["float32", "float64", "float16", "int32", "bool", "S3"]), label="dtype")
    arr = np.zeros(shape, dtype=dtype)
    if arr.size and dtype.startswith("float"):
        fill = data.draw(st.sampled_from([0.0, 1.0, float("nan"), float("inf"), 1e300]), label="fill")
        with np.errstate(over="ignore"):
            arr.flat[0] = fill
    return arr


@SLOW
@given(data=st.data())
def test_hdf5_features(tally, work, data):
    f = work / "features.hdf5"
    if data.draw(st.booleans(), label="bytes"):
        f.write_bytes(data.draw(st.binary(max_size=600), label="raw"))
        kind = "bytes"
    else:
        with h5py.File(f, "w") as h:
            for k in range(data.draw(st.integers(0, 3), label="n")):
                key = data.draw(st.sampled_from(["scanA_v0", "scanA_v1", "scanB_v0", "nounderscore"]), label="key")
                if key in h:
                    continue
                if data.draw(st.integers(0, 4), label="group") == 0:
                    h.create_group(key)
                else:
                    h.create_dataset(key, data=_dataset_values(data))
        kind = "hdf5"

    def read():
        store = HDF5FeatureStore(f)
        try:
            for scan, vp in store.keys():
                store.get(scan, vp)
            store.get("scanZ", "v9")
        finally:
            store.close()

    tally.run("hdf5_features", kind, read)


# ------------------------------------------------------------------------------------ checkpoints
@pytest.fixture(scope="session")
def checkpoint(tmp_path_factory) -> Path:
    torch.manual_seed(0)
    vocab = Vocabulary(["walk", "left", "stop"])
    model = LanaModel(LanaConfig.tiny(len(vocab), view_dim=8, d_model=16, n_heads=2, d_ff=32)).eval()
    return save_checkpoint(tmp_path_factory.mktemp("ckpt") / "base", model, vocab,
                           {"recipe": "mt", "training_steps": 3, "train_config": {"seed": 0}})


def _mutate_weights(data, path: Path) -> None:
    from safetensors.torch import load_file, save_file

    state = load_file(str(path / WEIGHTS_FILE))
    name = data.draw(st.sampled_from(sorted(state)), label="tensor")
    op = data.draw(st.sampled_from(["nan", "inf", "shape", "int", "drop", "extra"]), label="tensor op")
    t = state[name]
    if op in ("nan", "inf"):
        t = t.clone()
        t.view(-1)[0] = float(op)
        state[name] = t
    elif op == "shape":
        state[name] = torch.zeros(t.numel() + 1)
    elif op == "int":
        state[name] = t.to(torch.int32)
    elif op == "drop":
        del state[name]
    else:
        state["extra.weight"] = torch.zeros(2)
    save_file(state, str(path / WEIGHTS_FILE), metadata={"format": "pt"})
    meta = json.loads((path / METADATA_FILE).read_text())
    meta["weights_sha256"] = checkpoint_digest(path)       # consistent digest: reach the tensor checks
    (path / METADATA_FILE).write_text(json.dumps(meta))


@SLOW
@given(data=st.data())
def test_checkpoint(tally, work, checkpoint, data):
    path = work / "ckpt"
    shutil.rmtree(path, ignore_errors=True)
    shutil.copytree(checkpoint, path)
    target = data.draw(st.sampled_from([CONFIG_FILE, VOCAB_FILE, METADATA_FILE, WEIGHTS_FILE, "tensors"]),
                       label="target")
    if target == "tensors":
        _mutate_weights(data, path)
        kind = "tensors"
    elif target == WEIGHTS_FILE or data.draw(st.integers(0, 4), label="raw") == 0:
        (path / target).write_bytes(data.draw(st.binary(max_size=400), label="raw bytes"))
        kind = "bytes"
    else:
        _write_json(path / target, mutate(data, json.loads((path / target).read_text())))
        kind = "mutated"
    tally.run("checkpoint", kind, lambda: load_checkpoint(path, require_metadata=("train_config",)))


# ------------------------------------------------------------------------------------ wrong types
WRONG = JSON | st.binary(max_size=8) | st.builds(object) | st.just(Path)


def _api() -> dict:
    from lana_explain.model import read_config

    return {
        "load_r2r_annotations": load_r2r_annotations, "load_connectivity": load_connectivity,
        "load_regions": load_regions, "load_scene": load_scene, "load_results_file": load_results_file,
        "Vocabulary.load": Vocabulary.load, "Vocabulary.from_dict": Vocabulary.from_dict,
        "HDF5FeatureStore": HDF5FeatureStore, "load_checkpoint": load_checkpoint, "read_config": read_config,
        "checkpoint_digest": checkpoint_digest, "r2r_world": r2r_world, "tokenize": tokenize,
        "score_results(results)": lambda v: score_results(v, _EPISODES, {}),
        "score_results(episodes)": lambda v: score_results(_results(), v, {}),
        "score_results(graphs)": lambda v: score_results(_results(), _EPISODES, v, allow_missing=True),
        "NavGraph(positions)": lambda v: NavGraph("s", v, []),
        "InMemoryFeatureStore": InMemoryFeatureStore,
        "write_hdf5_features(items)": lambda v: write_hdf5_features(_FUZZ_DIR[0] / "w.hdf5", v),
        "Episode.from_dict": Episode.from_dict, "SubInstruction.from_dict": SubInstruction.from_dict,
        "NavGraph(edges)": lambda v: NavGraph("s", {"a": (0, 0, 0)}, v),
    }


@pytest.mark.parametrize("name", sorted(_api()))
@settings(FAST, max_examples=30)
@given(value=WRONG)
def test_public_readers_given_wrong_types(tally, work, name, value):
    tally.run("wrong_types", name, lambda: _api()[name](value))


@pytest.fixture(scope="module")
def engine():
    """A world, an untrained agent (the types matter here, not the weights) and an Explainer."""
    from lana_explain.agent.agent import LanaAgent
    from lana_explain.explain import Explainer
    from lana_explain.world import load_world

    world = load_world("toy")
    vocab = Vocabulary.build(e.instruction for e in world.episodes("train")[:300])
    torch.manual_seed(0)
    agent = LanaAgent(LanaModel(LanaConfig.tiny(len(vocab), dropout=0.0)), vocab, name="LANA_mt", recipe="mt")
    return world, agent, Explainer(agent, world, report_mode="cumulative")


def _engine_api(world, agent, explainer) -> dict:
    from lana_explain.agent import load_agent
    from lana_explain.agent.evaluate import evaluate_agent, instruction_use
    from lana_explain.explain import ExplainedEpisode, Explainer
    from lana_explain.explain.failures import tag_results
    from lana_explain.world import load_world

    ep = world.episodes("val_unseen")[0]
    return {
        "load_world": load_world, "load_agent": load_agent,
        "Explainer(agent)": lambda v: Explainer(v, world), "Explainer(world)": lambda v: Explainer(agent, v),
        **{f"Explainer({k})": (lambda k: lambda v: Explainer(agent, world, **{k: v}))(k)
           for k in ("report_mode", "segment_every", "attributions", "subjects", "n_steps", "max_actions",
                     "decode", "policy", "beam_size")},
        "Explainer.run": explainer.run, "Explainer.start": explainer.start,
        "ExplainedEpisode.from_dict": ExplainedEpisode.from_dict, "ExplainedEpisode.load": ExplainedEpisode.load,
        "tag_results": lambda v: tag_results(v, world.episodes("val_unseen"), world.graph),
        "evaluate_agent(split)": lambda v: evaluate_agent(agent, world, v, limit=2),
        "instruction_use(episodes)": lambda v: instruction_use(agent, world, v),
        "World.episodes": world.episodes, "World.graph": world.graph,
        "LanaAgent.follow(world)": lambda v: agent.follow(v, [ep]),
        "LanaAgent.follow(episodes)": lambda v: agent.follow(world, v),
        "LanaAgent.start(episodes)": lambda v: agent.start(world, v),
        "LanaAgent.describe(routes)": lambda v: agent.describe(world, v),
        "LanaAgent.describe(route)": lambda v: agent.describe(world, [v]),
    }


@pytest.mark.parametrize("name", ["load_world", "load_agent", "Explainer(agent)", "Explainer(world)",
                                  "Explainer(report_mode)", "Explainer(segment_every)", "Explainer(attributions)",
                                  "Explainer(subjects)", "Explainer(n_steps)", "Explainer(max_actions)",
                                  "Explainer(decode)", "Explainer(policy)", "Explainer(beam_size)",
                                  "Explainer.run", "Explainer.start", "ExplainedEpisode.from_dict",
                                  "ExplainedEpisode.load", "tag_results", "evaluate_agent(split)",
                                  "instruction_use(episodes)", "World.episodes", "World.graph",
                                  "LanaAgent.follow(world)", "LanaAgent.follow(episodes)",
                                  "LanaAgent.start(episodes)", "LanaAgent.describe(routes)",
                                  "LanaAgent.describe(route)"])
@settings(FAST, max_examples=20)
@given(value=WRONG)
def test_engine_api_given_wrong_types(tally, engine, name, value):
    """World, agent and explainer entry points: a wrong type is the package's error, never a TypeError."""
    tally.run("wrong_types", name, lambda: _engine_api(*engine)[name](value))


# ------------------------------------------------------------------------------------ tokenizer
VOCAB = Vocabulary(["walk", "left", "right", "stop", "café"])


@FAST
@given(text=st.text(max_size=200) | st.sampled_from(["", "   ", "?!.,", "walk " * 2000, "\x00\u202e\ufeff"]) | JSON,
       max_len=st.none() | st.integers(-3, 100) | TRICKY, bos=st.booleans(), eos=st.booleans())
def test_tokenizer(tally, text, max_len, bos, eos):
    def encode():
        ids = VOCAB.encode(text, max_len=max_len, add_bos=bos, add_eos=eos)
        assert all(isinstance(i, int) and 0 <= i < len(VOCAB) for i in ids)
        if isinstance(max_len, int) and not isinstance(max_len, bool):
            assert len(ids) <= max_len
        detokenize(VOCAB.decode_words(ids))
        if isinstance(text, str):
            assert all(w.strip() for w in tokenize(text))

    tally.run("tokenizer", "text", encode)


@FAST
@given(ids=st.lists(JSON | st.integers(-5, 50), max_size=10))
def test_decode(tally, ids):
    tally.run("tokenizer", "decode", lambda: VOCAB.decode(ids))


_ASCII_TOKENS = __import__("re").compile(r"[a-z0-9]+(?:'[a-z]+)?|[^\sa-z0-9]")   # the tokenizer before any-script words


@FAST
@given(text=st.text(alphabet=st.characters(min_codepoint=0, max_codepoint=127), max_size=80))
def test_tokenizer_unchanged_on_ascii(tally, text):
    """Shipped vocabularies were built on ASCII text: there, words in any script tokenize exactly as before."""
    def same():
        assert tokenize(text) == _ASCII_TOKENS.findall(text.lower())

    tally.run("tokenizer", "ascii-equivalence", same)


def test_engine_api_list_is_complete(engine):
    marks = [m for m in test_engine_api_given_wrong_types.pytestmark if m.name == "parametrize"]
    assert set(marks[0].args[1]) == set(_engine_api(*engine))


# ------------------------------------------------------------------------------------ cases that must be refused
def _must_refuse_cases(work: Path, checkpoint: Path) -> dict:
    """One input per fuzzed reader, each built to break one rule the reader checks (a fuzz property of
    "returns or raises the package's error" would pass a reader that accepted them all)."""
    def json_case(reader, edit):
        valid, load, name = READERS[reader]
        obj = valid()
        edit(obj)
        (work / "refuse").mkdir(exist_ok=True)
        f = _write_json(work / "refuse" / name, obj)
        return lambda: load(f)

    def r2r_dir():
        root = work / "refuse_r2r"
        shutil.rmtree(root, ignore_errors=True)
        (root / "connectivity").mkdir(parents=True)
        _write_json(root / "connectivity" / "scanA_connectivity.json", _conn())
        (root / "connectivity" / "scans.txt").write_text("scanA\nscanB\n")      # scanB has no graph
        _write_json(root / "R2R_val.json", _annotations())
        return lambda: r2r_world(root).graph("scanB")

    def hdf5():
        f = work / "refuse_features.hdf5"
        with h5py.File(f, "w") as h:
            h.create_dataset("scanA_v0", data=np.zeros((35, 4), "float32"))      # 35 views, not 36
        return lambda: HDF5FeatureStore(f).get("scanA", "v0")

    def ckpt():
        path = work / "refuse_ckpt"
        shutil.rmtree(path, ignore_errors=True)
        shutil.copytree(checkpoint, path)
        cfg = json.loads((path / CONFIG_FILE).read_text())
        cfg["vocab_size"] += 1                                                   # weights of another shape
        _write_json(path / CONFIG_FILE, cfg)
        return lambda: load_checkpoint(path)

    graph = lambda: load_connectivity(_write_json(work / "refuse_conn.json", _conn()))  # noqa: E731
    return {
        "annotations": json_case("annotations", lambda o: o[0].update(scan="../victim")),
        "connectivity": json_case("connectivity", lambda o: o[0].update(unobstructed=[False, True])),
        "regions": json_case("regions", lambda o: o.update(v1=5)),
        "results": json_case("results", lambda o: o[0].update(trajectory=[["v0", "north", 0.0]])),
        "scene": json_case("scene", lambda o: o["objects"][0].update(room="r99")),        # in no room of it
        "vocabulary": json_case("vocabulary", lambda o: o.update(itos=o["itos"] + ["walk"])),
        "Episode.from_dict": lambda: Episode.from_dict({"instr_id": "7_0", "path_id": 7, "scan": "scanA", "path": [],
                                                        "heading": 0.5, "instruction": "walk"}),
        "score_results": lambda: score_results([{"instr_id": "7_0", "trajectory": [["v0", 0.5, 0.0], ["v9", 0.5, 0.0]]}],
                                               _EPISODES, {"scanA": graph()}, allow_missing=True),
        "r2r_world": r2r_dir(),
        "NavGraph": lambda: NavGraph("s", {"a": (0, 0, 0)}, [("a", "zz")]),
        "hdf5_features": hdf5(),
        "checkpoint": ckpt(),
        "wrong_types": lambda: _api()["load_connectivity"](42),
        "tokenizer": lambda: VOCAB.encode("walk left", max_len=-1),
    }


_REFUSE_READERS = ["Episode.from_dict", "NavGraph", "annotations", "checkpoint", "connectivity", "hdf5_features",
                   "r2r_world", "regions", "results", "scene", "score_results", "tokenizer", "vocabulary",
                   "wrong_types"]


@pytest.mark.parametrize("reader", _REFUSE_READERS)
def test_every_fuzzed_reader_refuses_a_case_built_to_be_wrong(tally, work, checkpoint, reader):
    tally.must_refuse(reader, "must refuse", _must_refuse_cases(work, checkpoint)[reader])


def test_every_fuzzed_reader_has_a_case_that_must_be_refused(work, checkpoint):
    fuzzed = set(READERS) | {"Episode.from_dict", "score_results", "r2r_world", "NavGraph", "hdf5_features",
                             "checkpoint", "wrong_types", "tokenizer"}
    assert set(_REFUSE_READERS) == set(_must_refuse_cases(work, checkpoint)) == fuzzed
