"""`explain.batch` with stub explainers (no model, no world): chunking, the files written byte for byte, the
run record, resume after a crash or a torn line, every refusal by its text, the Dask path with a fake client,
trajectories, the summary's means worked by hand."""
from __future__ import annotations

import errno
import hashlib
import json
import os
from collections import namedtuple
from contextlib import contextmanager
from dataclasses import replace
from types import SimpleNamespace

import pytest

from lana_explain.data.episodes import Episode
from lana_explain.errors import ConfigError, DataError
from lana_explain.explain import batch
from lana_explain.explain.batch import (EPISODES_FILE, RUN_FILE, SUMMARY_FILE, check_records, describe_scores,
                                        episodes_fingerprint, explain_split, explainer_spec, features_fingerprint,
                                        iter_records, read_episodes, record_line, summarize, trajectories_file,
                                        write_trajectories)
from lana_explain.explain.compare import split_comparison
from lana_explain.explain.episode import ExplainedEpisode
from lana_explain.outdir import OutputDir

# ------------------------------------------------------------------ records and stub explainers

#: per (agent, instr_id): nav_error, success, oov_share, warnings, trained_on
FACTS = {("A", "e0"): (1.0, 1.0, 0.12345, ["w2"], "first"), ("A", "e1"): (3.0, 0.0, 0.00001, ["w1"], "second"),
         ("A", "e2"): (2.0, 1.0, 0.0, [], "x"), ("A", "e3"): (4.0, 0.0, 0.0, [], "x"),
         ("A", "e4"): (5.0, 0.0, 0.0, [], "x")}
for (_, i), f in list(FACTS.items()):
    FACTS[("B", i)] = (f[0] + 1.0, 0.0, None, [], "b")


def record(agent: str, iid: str) -> dict:
    nav, success, oov, warnings, trained = FACTS.get((agent, iid), (1.0, 1.0, 0.0, [], "x"))
    tag = {"kind": "success" if success else "near_miss", "steps": [1], "severity": "info", "evidence": {},
           "message": "m"}
    return {"episode": {"instr_id": iid, "scan": "s1", "path": ["v1", "v2"], "heading": 0.0, "instruction": "go",
                        "words": [], "sub_instructions": [], "regions": {}},
            "agent": {"name": agent, "recipe": "stub"}, "steps": [], "trajectory": [["v1", 0.0, 0.0], ["v2", 0.5, 0.0]],
            "stopped": True,
            "metrics": {"nav_error": nav, "oracle_error": nav, "success": success, "oracle_success": success,
                        "spl": success, "trajectory_length": 2.0, "reference_length": 2.0, "shortest_distance": 2.0,
                        "ndtw": 0.5, "sdtw": 0.5 * success, "cls": 0.5, "dtw": 1.0, "steps": 1},
            "failure_tags": [tag], "final_report": None, "world": "toy", "settings": {"report_mode": "none"},
            "provenance": {"features": {"kind": None}, "world": "toy", "trained_on": {agent: trained},
                           "warnings": warnings, "oov_share": oov},
            "schema_version": 3, "schema": "lana_explain.explained_episode", "instr_id": iid, "scan": "s1"}


def episode(k: int, path_id=None) -> Episode:
    return Episode(instr_id=f"e{k}", path_id=k if path_id is None else path_id, scan="s1", path=["v1", "v2"],
                   heading=0.0, instruction=f"go {k}")


EPS = [episode(k) for k in range(5)]


class StubAgent:
    def __init__(self, name):
        self.name, self.device = name, "cpu"

    def identity(self):
        return {"name": self.name, "recipe": "stub"}


class Stub:
    """An Explainer's surface as explain_split uses it; run_batch returns `record`s and logs its calls."""

    def __init__(self, name, nbytes=100, speaker=None, world=None, fail_at=None, episodes=()):
        self.agent, self.speaker, self.nbytes, self.fail_at = StubAgent(name), speaker, nbytes, fail_at
        self.world = world or SimpleNamespace(features=None,
                                              episodes=lambda split: list(episodes) if split == "val" else [])
        self.settings = SimpleNamespace(to_dict=lambda: {"report_mode": "none", "subjects": ["words"]})
        self.calls, self.memory = [], []

    def check_batch_memory(self, n):
        self.memory.append(n)

    def record_bytes(self):
        return self.nbytes

    def run_batch(self, chunk, batch_size, progress=None):
        self.calls.append(([e.instr_id for e in chunk], batch_size))
        if self.fail_at == len(self.calls):
            raise RuntimeError("crash")
        if progress is not None:
            progress(f"{self.agent.name} batch")
        return [SimpleNamespace(to_dict=lambda e=e: record(self.agent.name, e.instr_id)) for e in chunk]


def lines_of(path):
    return [(json.loads(x)["agent"]["name"], json.loads(x)["instr_id"]) for x in path.read_bytes().splitlines()]


def file_bytes(pairs):
    return b"".join(record_line(record(a, i)) for a, i in pairs)


# ------------------------------------------------------------------ record lines and reading them back

def test_record_line_is_compact_json_with_a_newline_and_no_nan():
    assert record_line({"b": [1, 2.5], "a": "x"}) == b'{"b":[1,2.5],"a":"x"}\n'
    with pytest.raises(ValueError):
        record_line({"x": float("nan")})


def test_iter_records_numbers_lines_skips_blank_ones_and_drops_a_torn_last_line(tmp_path):
    assert list(iter_records(tmp_path)) == []                      # no file: nothing
    (tmp_path / EPISODES_FILE).write_bytes(b'{"instr_id":"e0","agent":"A"}\n\n  \n{"instr_id":"e1","agent":"B"}\n'
                                           b'{"instr_id":"e2","ag')
    assert list(iter_records(tmp_path)) == [(1, {"instr_id": "e0", "agent": "A"}), (4, {"instr_id": "e1", "agent": "B"})]


@pytest.mark.parametrize("text, what", [(b'{"instr_id":"e0","agent":"A"}\n{bad\n', "line 2 is not a JSON record"),
                                        (b"\xff\xfe\n", "line 1 is not a JSON record"),
                                        (b"[" * 100000 + b"\n", "line 1 is not a JSON record"),
                                        (b"[1]\n", "line 1 is not an explained-episode record (no instr_id/agent)"),
                                        (b'{"agent":"A"}\n', "line 1 is not an explained-episode record (no instr_id/agent)"),
                                        (b'{"instr_id":"e"}\n', "line 1 is not an explained-episode record (no instr_id/agent)")])
def test_iter_records_names_the_bad_line(tmp_path, text, what):
    (tmp_path / EPISODES_FILE).write_bytes(text)
    with pytest.raises(DataError) as e:
        list(iter_records(tmp_path))
    assert str(e.value) == f"{tmp_path / EPISODES_FILE}: {what}"


def test_read_episodes_repairs_a_torn_tail_only_when_asked(tmp_path, monkeypatch):
    assert read_episodes(tmp_path, repair=True) == [] and not (tmp_path / EPISODES_FILE).exists()
    good = b'{"instr_id":"e0","agent":"A"}\n'
    p = tmp_path / EPISODES_FILE
    p.write_bytes(good + b'{"instr')
    assert read_episodes(tmp_path) == [{"instr_id": "e0", "agent": "A"}] and p.read_bytes() == good + b'{"instr'
    assert read_episodes(tmp_path, repair=True) == [{"instr_id": "e0", "agent": "A"}] and p.read_bytes() == good
    cuts = []
    monkeypatch.setattr(OutputDir, "truncate", lambda self, name, size: cuts.append((name, size)))
    read_episodes(tmp_path, repair=True)                         # nothing torn: nothing cut
    p.write_bytes(good + good + b"x")
    read_episodes(tmp_path, repair=True)
    assert cuts == [(EPISODES_FILE, 2 * len(good))]


def test_episodes_fingerprint_is_the_sha256_of_each_episodes_json():
    h = hashlib.sha256()
    h.update(b'["e0", "s1", ["v1", "v2"], 0.0, "go 0"]')
    h.update(b'["e1", "s1", ["v1", "v2"], 0.0, "go 1"]')
    assert episodes_fingerprint(EPS[:2]) == h.hexdigest()
    assert episodes_fingerprint([]) == hashlib.sha256().hexdigest()
    e = Episode(instr_id="x", path_id=1, scan="s", path=("a",), heading=1, instruction="i")
    assert episodes_fingerprint([e]) == hashlib.sha256(b'["x", "s", ["a"], 1.0, "i"]').hexdigest()


def test_features_fingerprint_of_no_store_a_generator_and_a_file(tmp_path):
    assert features_fingerprint(SimpleNamespace()) == {"kind": None}
    assert features_fingerprint(SimpleNamespace(features=None)) == {"kind": None}
    gen = {"kind": "generator", "source": "world toy features"}
    assert features_fingerprint(SimpleNamespace(features=SimpleNamespace(provenance=lambda: gen))) == gen
    real = tmp_path / "feats.npz"
    real.write_bytes(b"12345")
    link = tmp_path / "link.npz"
    link.symlink_to(real)
    st = real.stat()
    world = SimpleNamespace(features=SimpleNamespace(provenance=lambda: {"kind": "file", "source": str(link)}))
    assert features_fingerprint(world) == {"kind": "file", "source": str(link), "path": str(real), "size": 5,
                                           "mtime_ns": st.st_mtime_ns}
    gone = tmp_path / "gone.npz"
    world = SimpleNamespace(features=SimpleNamespace(provenance=lambda: {"kind": "file", "source": str(gone)}))
    assert features_fingerprint(world) == {"kind": "file", "source": str(gone), "path": str(gone), "missing": True}


def test_check_records_names_the_record_and_what_is_wrong():
    ok = [record("A", "e0"), record("B", "e0")]
    check_records(ok, {"A", "B"}, {"e0"}, "SRC")
    cases = [([record("C", "e0")], "SRC: record 1 is of agent 'C', not of this run (A, B); it does not belong in "
                                   "this directory: use another --out"),
             ([record("A", "e0"), {**record("A", "e0"), "agent": "Z"}],
              "SRC: record 2 is of agent 'Z', not of this run (A, B); it does not belong in this directory: use another --out"),
             ([record("A", "e9")], "SRC: record 1 is of episode 'e9', not one this run explains; use another --out"),
             ([record("A", "e0"), record("B", "e0"), record("A", "e0")],
              "SRC: record 3 repeats A on e0; remove the duplicate line or use another --out")]
    for recs, msg in cases:
        with pytest.raises(DataError) as e:
            check_records(recs, {"B", "A"}, {"e0"}, "SRC")
        assert str(e.value) == msg
    with pytest.raises(DataError, match=r"^SRC: record 1: field 'schema' is 'x'"):
        check_records([{**record("A", "e0"), "schema": "x"}], {"A"}, {"e0"}, "SRC")


# ------------------------------------------------------------------ explain_split

@pytest.fixture()
def no_describe(monkeypatch):
    """describe_scores without a speaker model: evaluate_describe replaced, its calls logged."""
    import lana_explain.agent.evaluate as ev

    calls = []

    def fake(speaker, world, episodes, progress=False, metrics=None):
        calls.append((speaker.name, [e.instr_id for e in episodes], progress, metrics, getattr(world, "name", None)))
        return {"bleu_4": 0.25, "cider": 1.5, "meteor": 9.0}, {p: "t" for p in {e.path_id for e in episodes}}

    monkeypatch.setattr(ev, "evaluate_describe", fake)
    return calls


GEN = {"kind": "generator", "source": "world toy features", "synthetic": False}


def two_stubs(**kw):
    world = SimpleNamespace(features=SimpleNamespace(provenance=lambda: dict(GEN)), name="worldA")
    return {"A": Stub("A", speaker=SimpleNamespace(name="spk"), world=world, **kw), "B": Stub("B", nbytes=200)}


ORDER = [("A", "e0"), ("A", "e1"), ("B", "e0"), ("B", "e1"), ("A", "e2"), ("A", "e3"), ("B", "e2"), ("B", "e3"),
         ("A", "e4"), ("B", "e4")]


def run_info_of(batch_size, extra=None):
    h = hashlib.sha256()
    for k in range(5):
        h.update(f'["e{k}", "s1", ["v1", "v2"], 0.0, "go {k}"]'.encode())
    s = {"report_mode": "none", "subjects": ["words"]}
    return {"agents": {"A": {"name": "A", "recipe": "stub", "speaker": "spk"},
                       "B": {"name": "B", "recipe": "stub", "speaker": None}},
            "episodes": [f"e{k}" for k in range(5)], "episodes_sha256": h.hexdigest(), "batch_size": batch_size,
            "features": {"A": GEN, "B": {"kind": None}}, "settings": {"A": s, "B": s}, **(extra or {})}


def test_a_run_in_chunks_writes_records_run_summary_and_trajectories(tmp_path, no_describe, monkeypatch):
    bars = []

    @contextmanager
    def fake_bar(**kw):
        bar = SimpleNamespace(kw=kw, updates=[], posts=[])
        bar.update = bar.updates.append
        bar.set_postfix_str = lambda s, refresh=False: bar.posts.append((s, refresh))
        bars.append(bar)
        yield bar

    monkeypatch.setattr(batch, "progress_bar", fake_bar)
    ex = two_stubs()
    refs = EPS + [episode(9, path_id=1)]
    summary = explain_split(ex, EPS, tmp_path / "run", batch_size=2, progress=False, run_info={"split": "val"},
                            references=refs)
    out = tmp_path / "run"
    # chunks [e0 e1] [e2 e3] [e4], each explainer in turn, each chunk one batch of its own size
    assert ex["A"].calls == [(["e0", "e1"], 2), (["e2", "e3"], 2), (["e4"], 1)] == ex["B"].calls
    assert ex["A"].memory == [2] and ex["B"].memory == [2]
    assert (out / EPISODES_FILE).read_bytes() == file_bytes(ORDER)
    assert json.loads((out / RUN_FILE).read_text()) == run_info_of(2, {"split": "val"})
    assert (out / RUN_FILE).read_text().startswith('{\n "agents": {\n  "A": {\n   "name"')      # indent 1
    # progress: 10 episodes, none done, one update per chunk's records, the stub's messages shown after the bar
    assert bars[0].kw == {"total": 10, "initial": 0, "desc": "explain", "unit": "episode", "disable": True}
    assert bars[0].updates == [2, 2, 2, 2, 1, 1]
    assert bars[0].posts == [("A batch", True), ("B batch", True)] * 3
    # BLEU/CIDEr of A's speaker on the episodes' paths 0..4, against the references on them (e9 is on path 1)
    assert no_describe == [("spk", ["e0", "e1", "e2", "e3", "e4", "e9"], False, ("bleu_4", "cider"), "worldA")]
    gen = {"A": {"speaker": "spk", "paths": 5, "references": 6, "bleu_4": 0.25, "cider": 1.5}}
    explained = {n: [ExplainedEpisode.from_dict(record(n, f"e{k}")) for k in range(5)] for n in "AB"}
    assert summary["comparison"] == json.loads(json.dumps(split_comparison(explained, generation=gen)))
    assert summary["trajectories"] == {"A": "trajectories.json", "B": "trajectories.B.json"}
    traj = [["v1", 0.0, 0.0], ["v2", 0.5, 0.0]]
    assert json.loads((out / "trajectories.json").read_text()) == [{"instr_id": f"e{k}", "trajectory": traj}
                                                                    for k in range(5)]
    assert json.loads((out / SUMMARY_FILE).read_text()) == json.loads(json.dumps(summary))
    assert (out / SUMMARY_FILE).read_text().startswith('{\n "episodes": 5,\n "agent": "A",\n "metrics": {\n  "nav')
    # A: nav errors 1, 3, 2, 4, 5 -> 3.0; successes 1, 0, 1, 0, 0 -> 0.4; B: 2..6 -> 4.0, 0
    assert summary["episodes"] == 5 and summary["agent"] == "A"
    assert summary["metrics"]["nav_error"] == pytest.approx(3.0) and summary["metrics"]["success_rate"] == pytest.approx(0.4)
    assert summary["agents"]["B"]["metrics"]["nav_error"] == pytest.approx(4.0)
    assert summary["failure_modes"]["success"] == 2 and summary["failure_modes"]["near_miss"] == 3
    # a finished run rerun explains nothing and writes the same files
    before = {p.name: p.read_bytes() for p in out.iterdir() if p.name != ".lock"}
    ex2 = two_stubs()
    bars.clear()
    assert explain_split(ex2, EPS, out, batch_size=2, run_info={"split": "val"}, references=refs) == summary
    assert ex2["A"].calls == [] == ex2["B"].calls
    assert bars[0].kw == {"total": 10, "initial": 10, "desc": "explain", "unit": "episode", "disable": False}
    assert no_describe[1] == ("spk", ["e0", "e1", "e2", "e3", "e4", "e9"], True, ("bleu_4", "cider"), "worldA")
    assert {p.name: p.read_bytes() for p in out.iterdir() if p.name != ".lock"} == before


def test_a_crashed_run_resumes_to_the_uninterrupted_files(tmp_path, no_describe):
    ref = tmp_path / "ref"
    explain_split(two_stubs(), EPS, ref, batch_size=2, progress=False)
    out = tmp_path / "run"
    ex = two_stubs(fail_at=2)                        # A's second chunk crashes
    with pytest.raises(RuntimeError, match="crash"):
        explain_split(ex, EPS, out, batch_size=2, progress=False)
    assert lines_of(out / EPISODES_FILE) == ORDER[:4] and not (out / SUMMARY_FILE).exists()
    with open(out / EPISODES_FILE, "ab") as f:           # and a torn line, as a kill mid-write leaves
        f.write(record_line(record("A", "e2"))[:50])
    ex = two_stubs()
    explain_split(ex, EPS, out, batch_size=2, progress=False)
    assert ex["A"].calls == [(["e2", "e3"], 2), (["e4"], 1)] == ex["B"].calls
    for name in (EPISODES_FILE, RUN_FILE, SUMMARY_FILE, "trajectories.json", "trajectories.B.json"):
        assert (out / name).read_bytes() == (ref / name).read_bytes(), name
    # half a chunk on disk: the whole chunk is recomputed (the same batch), only the missing record appended
    (out / EPISODES_FILE).write_bytes(file_bytes(ORDER[:3]))
    ex = two_stubs()
    explain_split(ex, EPS, out, batch_size=2, progress=False)
    assert ex["A"].calls == [(["e2", "e3"], 2), (["e4"], 1)]
    assert ex["B"].calls == [(["e0", "e1"], 2), (["e2", "e3"], 2), (["e4"], 1)]
    assert lines_of(out / EPISODES_FILE) == ORDER            # B's e1 first: its chunk comes first


def test_a_single_explainer_has_no_comparison_and_no_description_scores(tmp_path, no_describe):
    ex = {"A": Stub("A", speaker=SimpleNamespace(name="spk"))}
    summary = explain_split(ex, EPS[:3], tmp_path, progress=False)
    assert ex["A"].calls == [(["e0", "e1", "e2"], 3)] and ex["A"].memory == [3]
    assert "comparison" not in summary and no_describe == []
    assert summary["trajectories"] == {"A": "trajectories.json"}
    assert json.loads((tmp_path / RUN_FILE).read_text())["batch_size"] == 16


def test_other_settings_in_the_same_directory_are_refused_naming_what_differs(tmp_path, no_describe):
    explain_split(two_stubs(), EPS, tmp_path, batch_size=2, progress=False, run_info={"split": "val"})
    run = tmp_path / RUN_FILE
    tail = (f" ({run}; a run started by another lana_explain version may record other settings); "
            "use another --out directory")
    for kw, differ in [(dict(batch_size=3, run_info={"split": "val"}), "batch_size"),
                       (dict(batch_size=2, run_info={"split": "test"}), "split"),
                       (dict(batch_size=2), "split"),
                       (dict(batch_size=2, run_info={"split": "val"}, episodes=EPS[:4]), "episodes, episodes_sha256")]:
        eps = kw.pop("episodes", EPS)
        with pytest.raises(ConfigError) as e:
            explain_split(two_stubs(), eps, tmp_path, progress=False, **kw)
        assert str(e.value) == f"{tmp_path}: holds a run with other {differ}" + tail
    run.write_text("[" * 100000)
    with pytest.raises(ConfigError) as e:
        explain_split(two_stubs(), EPS, tmp_path, batch_size=2, progress=False)
    assert str(e.value) == f"{run}: run record is nested too deeply to parse"
    run.write_text("[1]")
    with pytest.raises(ConfigError) as e:
        explain_split(two_stubs(), EPS, tmp_path, batch_size=2, progress=False)
    assert str(e.value) == (f"{tmp_path}: holds a run with other agents, batch_size, episodes, episodes_sha256, "
                            "features, settings" + tail)


def test_records_without_a_run_record_are_refused_but_an_empty_file_is_not(tmp_path, no_describe):
    (tmp_path / EPISODES_FILE).write_bytes(record_line(record("A", "e0")))
    with pytest.raises(ConfigError) as e:
        explain_split({"A": Stub("A")}, EPS[:1], tmp_path, progress=False)
    assert str(e.value) == (f"{tmp_path}: holds explained episodes but no run.json, so what run made them is "
                            "unknown; use another --out directory (or delete the records)")
    (tmp_path / EPISODES_FILE).write_bytes(b"")
    assert explain_split({"A": Stub("A")}, EPS[:1], tmp_path, progress=False)["episodes"] == 1


def test_foreign_records_in_the_directory_are_refused(tmp_path, no_describe):
    explain_split({"A": Stub("A")}, EPS[:2], tmp_path, progress=False)
    with open(tmp_path / EPISODES_FILE, "ab") as f:
        f.write(record_line(record("A", "e0")))
    with pytest.raises(DataError) as e:
        explain_split({"A": Stub("A")}, EPS[:2], tmp_path, progress=False)
    assert str(e.value) == (f"{tmp_path / EPISODES_FILE}: record 3 repeats A on e0; remove the duplicate line or "
                            "use another --out")


def test_the_space_check_counts_every_explainers_record_bytes_per_episode(tmp_path, monkeypatch):
    import lana_explain.outdir as outdir

    usage = namedtuple("usage", "total used free")
    monkeypatch.setattr(outdir.shutil, "disk_usage", lambda p: usage(0, 0, 5_000_000))
    ex = {"A": Stub("A", nbytes=1_000_000), "B": Stub("B", nbytes=2_000_000)}
    with pytest.raises(ConfigError) as e:         # (1 MB + 2 MB) x 2 episodes = 6 MB > 5 MB
        explain_split(ex, EPS[:2], tmp_path / "run", progress=False)
    assert str(e.value) == f"{tmp_path / 'run'}: 5 MB free, the run needs about 6 MB"
    assert not (tmp_path / "run" / EPISODES_FILE).exists() and ex["A"].memory == [2]
    ex = {"A": Stub("A", nbytes=2_000_000), "B": Stub("B", nbytes=2_000_000)}
    with pytest.raises(ConfigError, match="5 MB free, the run needs about 8 MB"):
        explain_split(ex, EPS[:2], tmp_path / "run", progress=False)
    ex = {"A": Stub("A", nbytes=1_500_000), "B": Stub("B", nbytes=1_500_000)}     # 3 MB x 1: fits
    assert explain_split(ex, EPS[:1], tmp_path / "run", progress=False, batch_size=2)["episodes"] == 1
    assert ex["A"].memory == [1]


def test_a_full_disk_while_appending_is_the_packages_error(tmp_path, monkeypatch):
    synced = []
    monkeypatch.setattr(batch.os, "fsync", lambda fd: synced.append(fd))
    od = OutputDir(tmp_path).create()
    batch._append(od, [record("A", "e0"), record("B", "e1")])
    assert (tmp_path / EPISODES_FILE).read_bytes() == file_bytes([("A", "e0"), ("B", "e1")]) and len(synced) == 1

    def full(fd):
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(batch.os, "fsync", full)
    with pytest.raises(ConfigError) as e:
        batch._append(od, [record("A", "e2")])
    assert str(e.value) == (f"{tmp_path / EPISODES_FILE}: the disk is full; free space and rerun (a run resumes "
                            "where it stopped)")


# ------------------------------------------------------------------ the Dask path

class FakeClient:
    def __init__(self):
        self.submitted, self.cancelled = [], None

    def submit(self, fn, *args, pure=True):
        self.submitted.append((fn, args, pure))
        return SimpleNamespace(result=lambda: fn(*args))

    def cancel(self, futures):
        self.cancelled = futures


def test_a_dask_run_needs_specs_for_every_explainer_and_the_split(tmp_path):
    for kw in [dict(specs=None, split="val"), dict(specs={"A": {}, "B": {}}, split=None),
               dict(specs={"A": {}}, split="val")]:
        with pytest.raises(ConfigError, match=r"^a Dask run needs specs for every explainer and the split name$"):
            explain_split(two_stubs(), EPS, tmp_path / "x", client=FakeClient(), progress=False, **kw)
    assert not (tmp_path / "x").exists()


def test_a_dask_run_writes_the_single_process_runs_files(tmp_path, no_describe, monkeypatch):
    ref = tmp_path / "ref"
    explain_split(two_stubs(), EPS, ref, batch_size=2, progress=False)
    specs = {"A": {"agent": "a", "threads": 1}, "B": {"agent": "b", "threads": 1}}
    workers = {n: Stub(n, episodes=list(reversed(EPS))) for n in "AB"}
    for n, spec in specs.items():
        monkeypatch.setitem(batch._WORKER_EXPLAINERS, json.dumps(spec, sort_keys=True), workers[n])
    client = FakeClient()
    out = tmp_path / "run"
    local = two_stubs()
    explain_split(local, EPS, out, batch_size=2, progress=False, client=client, specs=specs, split="val")
    assert local["A"].calls == [] == local["B"].calls
    assert [(a[0]["agent"], a[1], a[2], pure) for _, a, pure in client.submitted] == \
        [(n, "val", ids, False) for ids in (["e0", "e1"], ["e2", "e3"], ["e4"]) for n in "ab"]
    assert all(fn is batch._explain_chunk for fn, _, _ in client.submitted) and len(client.cancelled) == 6
    assert workers["A"].calls == [(["e0", "e1"], 2), (["e2", "e3"], 2), (["e4"], 1)]
    for name in (EPISODES_FILE, SUMMARY_FILE, "trajectories.json", "trajectories.B.json"):
        assert (out / name).read_bytes() == (ref / name).read_bytes(), name
    # futures are cancelled when a chunk fails too
    client = FakeClient()
    workers["A"].fail_at = len(workers["A"].calls) + 1
    with pytest.raises(RuntimeError, match="crash"):
        explain_split(two_stubs(), EPS, tmp_path / "run2", batch_size=2, progress=False, client=client, specs=specs,
                      split="val")
    assert len(client.cancelled) == 6


def test_a_worker_builds_its_explainer_once_per_spec(monkeypatch):
    import torch

    import lana_explain.agent as agent_pkg
    import lana_explain.explain.explainer as explainer_mod
    import lana_explain.world as world_pkg

    log = []

    class Loaded:
        def __init__(self, name):
            self.name = name

        def to(self, device):
            log.append(("to", self.name, device))
            return self

    monkeypatch.setattr(torch, "set_num_threads", lambda n: log.append(("threads", n)))
    monkeypatch.setattr(world_pkg, "load_world", lambda w, features=None: log.append(("world", w, features)) or "W")
    monkeypatch.setattr(agent_pkg, "load_agent", lambda name: log.append(("agent", name)) or Loaded(name))
    monkeypatch.setattr(explainer_mod, "ExplainSettings", lambda **kw: ("settings", kw))
    monkeypatch.setattr(explainer_mod, "Explainer",
                        lambda agent, world, speaker=None, settings=None: (agent.name, world, speaker and speaker.name,
                                                                           settings))
    monkeypatch.setattr(batch, "_WORKER_EXPLAINERS", {})
    spec = {"agent": "mt", "speaker": "spk", "world": "toy", "features": "f.npz", "settings": {"n_steps": 8},
            "threads": 3, "device": "meta"}
    want = ("mt", "W", "spk", ("settings", {"n_steps": 8}))
    assert batch._worker_explainer(spec) == want
    assert log == [("threads", 3), ("world", "toy", "f.npz"), ("agent", "spk"), ("to", "spk", "meta"),
                   ("agent", "mt"), ("to", "mt", "meta")]
    batch.warm_worker(dict(reversed(list(spec.items()))))         # the same spec, keys in another order: cached
    assert batch._worker_explainer(spec) == want and len(log) == 6
    log.clear()
    bare = {"agent": "mt", "speaker": None, "world": "toy", "settings": {}, "threads": 1}
    assert batch._worker_explainer(bare) == ("mt", "W", None, ("settings", {}))
    assert log == [("threads", 1), ("world", "toy", None), ("agent", "mt"), ("to", "mt", "cpu")]
    assert list(batch._WORKER_EXPLAINERS) == [json.dumps(spec, sort_keys=True), json.dumps(bare, sort_keys=True)]


def test_explainer_spec_names_what_a_worker_rebuilds(monkeypatch):
    import torch

    ex = SimpleNamespace(settings=SimpleNamespace(to_dict=lambda: {"subjects": ["words", "views"], "n_steps": 32}),
                         agent=SimpleNamespace(device="cuda:1"))
    monkeypatch.setattr(torch, "get_num_threads", lambda: 7)
    assert explainer_spec(ex, "mt", "toy") == {"agent": "mt", "speaker": None, "world": "toy", "features": None,
                                               "settings": {"subjects": ("words", "views"), "n_steps": 32},
                                               "threads": 7, "device": "cuda:1"}
    assert explainer_spec(ex, "a.pt", "r2r", speaker="s.pt", features="f.npz") == {
        "agent": "a.pt", "speaker": "s.pt", "world": "r2r", "features": "f.npz",
        "settings": {"subjects": ("words", "views"), "n_steps": 32}, "threads": 7, "device": "cuda:1"}


def test_explain_chunk_explains_the_named_episodes_in_the_order_given(monkeypatch):
    w = Stub("A", episodes=EPS)
    monkeypatch.setattr(batch, "_WORKER_EXPLAINERS", {json.dumps({"k": 1}): w})
    assert batch._explain_chunk({"k": 1}, "val", ["e3", "e1"]) == [record("A", "e3"), record("A", "e1")]
    assert w.calls == [(["e3", "e1"], 2)]


# ------------------------------------------------------------------ trajectories, description scores, summary

def test_trajectories_files_per_agent_in_the_order_given(tmp_path):
    assert trajectories_file(0, "LANA_mt") == "trajectories.json"
    assert trajectories_file(1, "a/b") == "trajectories.a_b.json" and trajectories_file(2, "B") == "trajectories.B.json"
    recs = [record("A", "e0"), record("C", "e0"), record("A", "e1"), record("B", "e1")]
    recs[2]["trajectory"] = [["v9", 1.0, 0.0]]
    (tmp_path / EPISODES_FILE).write_bytes(b"".join(record_line(r) for r in recs))
    assert write_trajectories(tmp_path, ["B", "A"], ["e1", "e0", "e9"]) == {"B": "trajectories.json",
                                                                             "A": "trajectories.A.json"}
    assert json.loads((tmp_path / "trajectories.json").read_text()) == [{"instr_id": "e1",
                                                                          "trajectory": recs[3]["trajectory"]}]
    assert json.loads((tmp_path / "trajectories.A.json").read_text()) == [
        {"instr_id": "e1", "trajectory": [["v9", 1.0, 0.0]]}, {"instr_id": "e0", "trajectory": recs[0]["trajectory"]}]
    assert not (tmp_path / "trajectories.C.json").exists()


def test_describe_scores_uses_every_reference_on_the_episodes_paths(no_describe):
    ex = {"B": Stub("B"), "A": Stub("A", speaker=SimpleNamespace(name="spk"), world=SimpleNamespace(name="wA"))}
    eps = [episode(0), episode(2)]
    refs = [episode(0), episode(7, path_id=0), episode(1), episode(2), episode(8, path_id=3)]
    assert describe_scores(ex, eps, references=refs) == {"A": {"speaker": "spk", "paths": 2, "references": 3,
                                                               "bleu_4": 0.25, "cider": 1.5}}
    assert no_describe == [("spk", ["e0", "e7", "e2"], False, ("bleu_4", "cider"), "wA")]
    assert describe_scores(ex, eps, progress=True) == {"A": {"speaker": "spk", "paths": 2, "references": 2,
                                                             "bleu_4": 0.25, "cider": 1.5}}
    assert no_describe[1] == ("spk", ["e0", "e2"], True, ("bleu_4", "cider"), "wA")
    other = replace(episode(0), scan="s2")                   # same path id, another scan: not the same path
    describe_scores(ex, eps, references=[other, episode(2)])
    assert no_describe[2][1] == ["e2"]


def test_summarize_means_provenance_and_warnings_worked_by_hand(tmp_path, monkeypatch):
    with pytest.raises(DataError) as e:
        summarize(tmp_path)
    assert str(e.value) == f"{tmp_path}: no explained episodes"
    pairs = [("A", "e0"), ("B", "e0"), ("A", "e1"), ("B", "e1")]
    (tmp_path / EPISODES_FILE).write_bytes(file_bytes(pairs))
    s = summarize(tmp_path, ["A", "B"], generation={"A": {"bleu_4": 0.5}})
    a = s["agents"]["A"]
    assert a["episodes"] == 2 and a["warnings"] == ["w1", "w2"] and s["warnings"] == ["w1", "w2"]
    # oov shares 0.12345 and 0.00001: mean 0.06173, to 4 places 0.0617
    assert a["provenance"] == {"features": {"kind": None}, "world": "toy", "trained_on": {"A": "first"},
                               "oov_share": 0.0617}
    assert s["agents"]["B"]["provenance"]["oov_share"] is None and s["agents"]["B"]["warnings"] == []
    # A: nav errors 1, 3 -> 2.0, success 1, 0 -> 0.5; B: 2, 4 -> 3.0
    assert a["metrics"]["nav_error"] == pytest.approx(2.0) and a["metrics"]["success_rate"] == pytest.approx(0.5)
    assert s["agents"]["B"]["metrics"]["nav_error"] == pytest.approx(3.0)
    assert s["metrics"] == a["metrics"] and s["failure_modes"] == a["failure_modes"]
    assert s["report_truth"] == a["report_truth"] and s["episodes"] == 2 and s["agent"] == "A"
    assert a["failure_modes"]["success"] == 1 and a["failure_modes"]["near_miss"] == 1
    assert s["agents"]["B"]["failure_modes"]["near_miss"] == 2
    explained = {n: [ExplainedEpisode.from_dict(record(n, i)) for i in ("e0", "e1")] for n in "AB"}
    assert s["comparison"] == split_comparison(explained, generation={"A": {"bleu_4": 0.5}})
    assert list(s) == ["episodes", "agent", "metrics", "failure_modes", "report_truth", "warnings", "agents",
                       "comparison"]
    # the report-truth rows of every record, plain and constrained, go to truth_of_rows with the count
    seen = []
    monkeypatch.setattr(batch, "truth_rows", lambda ep, constrained=False: [(ep.agent.name, ep.episode.instr_id,
                                                                             constrained)])
    monkeypatch.setattr(batch, "truth_of_rows", lambda rows, crows, n: seen.append((rows, crows, n)) or {"n": n})
    s = summarize(tmp_path)
    assert seen == [([("A", "e0", False), ("A", "e1", False)], [("A", "e0", True), ("A", "e1", True)], 2),
                    ([("B", "e0", False), ("B", "e1", False)], [("B", "e0", True), ("B", "e1", True)], 2)]
    assert s["report_truth"] == {"n": 2}
    # the copies kept for the comparison drop the steps and the report
    real = ExplainedEpisode.from_dict
    monkeypatch.setattr(ExplainedEpisode, "from_dict", staticmethod(
        lambda d, arrays=None, source="": replace(real(d, arrays, source=source), steps=["heavy"], final_report="r")))
    kept = []
    monkeypatch.setattr(batch, "split_comparison", lambda explained, generation=None: kept.append(explained) or {})
    summarize(tmp_path)
    assert [(e.agent.name, e.steps, e.final_report) for n in "AB" for e in kept[0][n]] == \
        [(n, [], None) for n in "AB" for _ in range(2)]


def test_summarize_of_one_agent_has_no_comparison_and_tolerates_a_torn_line(tmp_path):
    (tmp_path / EPISODES_FILE).write_bytes(file_bytes([("B", "e3")]) + b'{"sch')
    s = summarize(tmp_path)
    assert "comparison" not in s and s["agent"] == "B" and s["episodes"] == 1
    assert s["agents"]["B"]["provenance"]["oov_share"] is None
    r1, r2, r3 = record("A", "e0"), record("A", "e1"), record("A", "e2")
    r2["provenance"]["oov_share"] = None
    del r3["provenance"]["warnings"]
    (tmp_path / EPISODES_FILE).write_bytes(record_line(r1) + record_line(r2) + record_line(r3))
    s = summarize(tmp_path)["agents"]["A"]
    assert s["provenance"]["oov_share"] == 0.0617 and s["warnings"] == ["w1", "w2"]   # (0.12345 + 0.0) / 2
    bad = {**record("A", "e0"), "schema": "x"}
    (tmp_path / EPISODES_FILE).write_bytes(file_bytes([("A", "e1")]) + record_line(bad))
    with pytest.raises(DataError, match=rf"^{tmp_path / EPISODES_FILE}: record 2: field 'schema' is 'x'"):
        summarize(tmp_path)
