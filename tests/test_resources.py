"""The memory budget (lana_explain.resources): attribution chunks cut to fit with the same scores, work that
cannot fit refused before it starts, with the estimate and the budget named; bounded feature caches."""
from __future__ import annotations

import os
import subprocess
import sys

import numpy as np
import pytest
import torch

from conftest import REPO
from lana_explain.explain import Explainer
from lana_explain.explain.attribution import attribute, words_problem
from lana_explain.explain.context import candidate_token, step_context
from lana_explain.resources import (BACKWARD_FACTOR, MEMORY_ENV, MemoryBudgetWarning, ResourceError,
                                    explained_episode_bytes, memory_budget_mb, saved_bytes_per_row)
from lana_explain.world import load_world
from lana_explain.world.features import HDF5FeatureStore, LazyScanFeatureStore, write_hdf5_features



@pytest.fixture(scope="module")
def step(world, mt):
    e = world.episodes("val_unseen")[0]
    ep = Explainer(mt, world, attention=False).run(e)
    ctx = step_context(mt.model, mt.vocab, world, e, ep.trajectory, 1)
    return words_problem(mt.model, ctx, ep.episode.words), candidate_token(ctx, ep.steps[1].chosen)


@pytest.mark.outcome("accepted")
def test_saved_bytes_grow_with_the_rows(step):
    problem, _ = step
    one = saved_bytes_per_row(problem.forward, problem.inputs, problem.args, problem.model)
    two_args = tuple(a.expand(2, *a.shape[1:]) if isinstance(a, torch.Tensor) and a.shape[:1] == (1,) else a
                     for a in problem.args)
    two = saved_bytes_per_row(problem.forward, problem.inputs.expand(2, -1), two_args, problem.model)
    assert 1.8 < two / one < 2.2
    # without the model, the weight matrices the forward multiplies by (E^l, D^r, F^r: E^r's part of the
    # step is computed beforehand) are counted too
    with_weights = saved_bytes_per_row(problem.forward, problem.inputs, problem.args)
    m = problem.model
    used = [q for part in (m.language_encoder, m.route_decoder, m.action_head) for q in part.parameters() if q.dim() == 2]
    assert with_weights > one + 0.9 * sum(q.numel() * 4 for q in used)


@pytest.mark.outcome("accepted")
def test_ig_chunks_are_cut_to_the_budget_with_the_same_scores(step, monkeypatch):
    problem, target = step
    monkeypatch.delenv(MEMORY_ENV, raising=False)
    free = attribute(problem, target, "integrated_gradients", n_steps=24, internal_batch_size=24)
    per_row = saved_bytes_per_row(problem.forward, problem.inputs, problem.args, problem.model) * BACKWARD_FACTOR
    monkeypatch.setenv(MEMORY_ENV, str(3.5 * per_row / 2 ** 20))          # room for 3 points at a time
    with pytest.warns(MemoryBudgetWarning, match=r"24 rows at a time .* running 3 at a time"):
        cut = attribute(problem, target, "integrated_gradients", n_steps=24, internal_batch_size=24)
    assert np.allclose(cut.scores, free.scores, atol=1e-5)
    assert cut.delta == pytest.approx(free.delta, abs=1e-5)


def test_a_point_that_cannot_fit_is_refused_by_name(step, monkeypatch):
    problem, target = step
    monkeypatch.setenv(MEMORY_ENV, "0.01")
    with pytest.raises(ResourceError, match=r"integrated_gradients over words \(n_steps 16\): one row needs about "
                                            r"[\d.]+ MB, more than the memory budget of 0.0 MB \(set by "
                                            + MEMORY_ENV):
        attribute(problem, target, "integrated_gradients", n_steps=16)
    assert isinstance(ResourceError("x"), MemoryError)


@pytest.mark.parametrize("bad", ["abc", "-5", "0", "inf", "nan"])
def test_a_bad_budget_variable_is_named(bad, monkeypatch):
    monkeypatch.setenv(MEMORY_ENV, bad)
    with pytest.raises(ResourceError, match=f"{MEMORY_ENV}="):
        memory_budget_mb()


@pytest.mark.outcome("accepted")
def test_default_budget_is_half_the_available_memory(monkeypatch):
    monkeypatch.delenv(MEMORY_ENV, raising=False)
    with open("/proc/meminfo") as f:
        avail = next(int(x.split()[1]) for x in f if x.startswith("MemAvailable:")) / 1024
    assert memory_budget_mb() == pytest.approx(avail / 2, rel=0.2)


@pytest.mark.outcome("accepted")
def test_episode_estimate_bounds_what_an_explained_episode_holds(world, mt):
    def arrays(obj, seen):
        if id(obj) in seen:
            return 0
        seen.add(id(obj))
        if isinstance(obj, np.ndarray):
            return obj.nbytes
        if isinstance(obj, dict):
            return sum(arrays(v, seen) for v in obj.values())
        if isinstance(obj, (list, tuple)):
            return sum(arrays(v, seen) for v in obj)
        return sum(arrays(v, seen) for v in vars(obj).values()) if hasattr(obj, "__dict__") else 0

    from lana_explain.explain.batch import record_line

    cfg = mt.model.config
    for attention, full in ((True, True), (True, False), (False, False)):
        ex = Explainer(mt, world, attention=attention, full_attention=full)
        for e in world.episodes("val_unseen")[:3]:
            explained = ex.run(e)
            held = arrays(explained, set())
            est = explained_episode_bytes(cfg, 15, cfg.max_words, attention, cfg.max_words - 1, full)
            assert held < est
            n, w = len(explained.steps) - 1, len(explained.episode.words)        # this episode's own sizes
            own = explained_episode_bytes(cfg, n, w, attention, max(len(s.report.words) for s in explained.steps), full)
            assert held < own < 10 * held, (attention, full, own, held)
            line = len(record_line(explained.to_dict()))          # the record on disk: under its estimate
            assert line < ex.record_bytes() < 40 * line, (attention, full, line, ex.record_bytes())


def test_a_batch_that_cannot_fit_is_refused_before_any_work(world, mt, monkeypatch, tmp_path):
    ex = Explainer(mt, world)
    monkeypatch.setenv(MEMORY_ENV, "5")
    with pytest.raises(ResourceError, match=r"explaining 16 episodes at a time \(LANA_mt, attention on\) needs "
                                            r"about \d+ MB, more than the memory budget of 5 MB .*--batch-size"):
        ex.run_batch(world.episodes("val_unseen")[:40], batch_size=16)
    Explainer(mt, world, attention=False).run_batch(world.episodes("val_unseen")[:2], batch_size=2)   # fits
    env = dict(os.environ, **{MEMORY_ENV: "5", "PYTHONPATH": str(REPO)})
    out = tmp_path / "run"
    r = subprocess.run([sys.executable, "-m", "lana_explain.cli", "explain", "--agent", "mt", "--split",
                        "val_unseen", "--limit", "32", "--batch-size", "32", "--out", str(out)],
                       cwd=REPO, env=env, capture_output=True, text=True, timeout=300)
    assert r.returncode != 0 and "--batch-size" in r.stderr and "Traceback" not in r.stderr
    assert not out.exists()                                     # nothing written


@pytest.mark.outcome("accepted")
def test_hdf5_read_cache_stays_within_its_bound(tmp_path):
    rng = np.random.default_rng(0)
    items = [("scan", f"vp{i}", rng.normal(size=(36, 8)).astype(np.float32)) for i in range(10)]
    path = write_hdf5_features(tmp_path / "f.hdf5", items)
    one = items[0][2].nbytes
    store = HDF5FeatureStore(path, max_cache_mb=3.5 * one / 2 ** 20)
    for _ in range(2):
        for scan, vp, arr in items:
            assert np.array_equal(store.get(scan, vp), arr)
            assert store.cache_bytes <= store.max_cache_bytes
    assert store.cache_bytes == 3 * one
    store.close()


def test_caching_every_house_is_refused_when_it_cannot_fit(monkeypatch):
    world = load_world("toy")
    feats = world.features
    assert isinstance(feats, LazyScanFeatureStore)
    before = list(feats.cached_scans)
    monkeypatch.setenv(MEMORY_ENV, "50")
    with pytest.raises(ResourceError, match=r"keeping the view features of all \d+ scans needs about \d+ MB"):
        feats.cache_all()
    assert feats.cached_scans == before
