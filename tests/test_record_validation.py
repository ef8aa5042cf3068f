"""ExplainedEpisode.from_dict validates like every other reader: types from the dataclass annotations, then
indices and lengths against each other. A tampered record is refused with the package's error naming the
field; nothing is folded in silently."""
from __future__ import annotations

import copy
import json

import pytest

from lana_explain.errors import DataError
from lana_explain.explain import Explainer, ExplainedEpisode


@pytest.fixture(scope="module")
def record(world, mt):
    ep = Explainer(mt, world, attention=False, attributions=("saliency",)).run(world.episodes("val_unseen")[2])
    assert ep.steps[1].report is not None and ep.steps[1].report.claims
    return json.loads(ep.to_json())


def _set(d, path, value):
    for k in path[:-1]:
        d = d[k]
    d[path[-1]] = value


@pytest.mark.parametrize("path, value, message", [
    (["steps", 0, "chosen"], -1, "chosen -1 is neither a candidate"),
    (["steps", 0, "chosen"], 99, "chosen 99 is neither a candidate"),
    (["steps", 0, "chosen"], 1.5, "field 'chosen' must be an integer"),
    (["steps", 0, "chosen"], True, "field 'chosen' must be an integer"),
    (["steps", 1, "t"], "1", "field 't' must be an integer"),
    (["steps", 1, "t"], 5, "step 1 says t = 5"),
    (["steps", 0, "stop_prob"], "0.5", "field 'stop_prob' must be a finite number"),
    (["steps", 0, "viewpoint"], 7, "field 'viewpoint' must be a string"),
    (["metrics", "success"], "yes", "metric 'success' must be a finite number"),
    (["metrics"], "SR 1.0", "field 'metrics' must be a dict"),
    (["agent", "name"], 5, "AgentInfo field 'name' must be a string"),
    (["agent"], "LANA_mt", "expected an object for AgentInfo"),
    (["steps", 1, "report", "steps"], [0, 99], "report steps [0, 99] are not [first, last] within the trajectory"),
    (["steps", 1, "report", "steps"], [2, 1], "are not [first, last]"),
    (["steps", 1, "report", "claims", 0, "words"], [0, 999], "spans words [0, 999]"),
    (["trajectory", 0], ["v000", "north", 0.0], "trajectory entry 0 must be [viewpoint, heading, elevation]"),
    (["failure_tags", 0, "steps"], "all", "field 'steps' must be a list of an integer"),
    (["failure_tags", 0, "severity"], "urgent", "severity 'urgent', not one of info, minor, major"),
    (["steps", 1, "report", "claims", 0, "verdict"], "maybe", "verdict 'maybe', not one of true, false"),
])
def test_a_tampered_record_is_refused_naming_what_is_wrong(record, path, value, message):
    d = copy.deepcopy(record)
    if path[0] == "failure_tags" and not d["failure_tags"]:
        d["failure_tags"] = [{"kind": "loop", "steps": [1], "severity": "minor", "evidence": {}, "message": "m"}]
    _set(d, path, value)
    with pytest.raises(DataError, match=message.replace("[", r"\[").replace("]", r"\]").replace("(", r"\(")):
        ExplainedEpisode.from_dict(d, source="rec 3")


def test_array_lengths_agree_with_the_words_and_labels(record):
    d = copy.deepcopy(record)
    r = d["steps"][1]["report"]
    r["log_probs"] = {"__ndarray__": "float32", "shape": [1], "data": [0.0]}
    with pytest.raises(DataError, match="report words with 1 log-probabilities"):
        ExplainedEpisode.from_dict(d, source="rec")
    d = copy.deepcopy(record)
    a = next(iter(d["steps"][0]["attributions"].values()))
    a["labels"] = a["labels"][:-1]
    with pytest.raises(DataError, match="scores for"):
        ExplainedEpisode.from_dict(d, source="rec")
    d = copy.deepcopy(record)
    d["schema_version"] = True
    with pytest.raises(DataError, match="schema_version True is not supported"):
        ExplainedEpisode.from_dict(d, source="rec")


@pytest.mark.outcome("accepted")
def test_a_sound_record_reads_back_equal(record):
    assert json.loads(ExplainedEpisode.from_dict(copy.deepcopy(record)).to_json()) == record


def test_load_opens_regular_files_only_and_checks_the_npz_before_reading(record, tmp_path, monkeypatch):
    import os

    import numpy as np

    ep = ExplainedEpisode.from_dict(copy.deepcopy(record))
    path = ep.save(tmp_path / "ep.json", arrays="npz")
    assert json.loads(ExplainedEpisode.load(path).to_json()) == record
    npz = path.with_suffix(".npz")
    npz.write_bytes(b"PK\x03\x04 not really a zip")
    with pytest.raises(DataError, match=r"ep.npz: not a readable \.npz"):
        ExplainedEpisode.load(path)
    np.savez_compressed(npz, big=np.zeros((64, 1024, 1024), np.float32))        # 256 MB unpacked, KB packed
    monkeypatch.setenv("LANA_EXPLAIN_MEMORY_MB", "64")
    with pytest.raises(DataError, match="take 256 MB unpacked, more than the memory budget of 64 MB"):
        ExplainedEpisode.load(path)
    fifo = tmp_path / "fifo.json"
    os.mkfifo(fifo)
    with pytest.raises(DataError, match="is not a regular file"):
        ExplainedEpisode.load(fifo)
