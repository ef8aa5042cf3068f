"""`lana-explain bench --quick`: every key of the performance report, the identity checks hold (no timing asserted)."""
from __future__ import annotations

import pytest

from lana_explain.cli import main


def test_bench_quick_prints_every_key(capsys):
    import json

    assert main(["bench", "--quick", "--json"]) == 0
    r = json.loads(capsys.readouterr().out)
    for k in ("report_speedup_paper", "report_tokens_identical", "decode_matmul_fraction_b16", "ig_batched_speedup",
              "batch_explain_speedup", "dask_speedup", "widget_step_s", "compare_step_s", "playground_follow_s",
              "explain_episode_s",
              "record_bytes"):
        assert k in r
    x = r["interactive"]
    assert x["steps"] >= 2 and x["widget_step_s"] <= x["widget_step_max_s"] and x["record_bytes"] == r["record_bytes"]
    assert 10_000 < r["record_bytes"] < 2_000_000
    assert r["report_tokens_identical"] is True and r["ig"]["same_scores"] is True
    # every timed report runs to its full length (8 words in the quick run), whatever the random weights
    assert r["report_tiny"]["words"] == 8 * r["report_tiny"]["steps"]
    for case, variants in (("report_tiny", ("cached", "full")), ("ig", ("batched", "one_point")),
                           ("batch", ("batched", "one_at_a_time"))):
        assert set(variants) <= set(r[case]["peak_mb_above_start"]), case


def test_peak_rss_sees_a_block_that_allocates():
    import numpy as np

    from lana_explain.bench import PeakRSS

    with PeakRSS() as m:
        a = np.ones((64, 2**20 // 8))        # 64 MB, touched
        del a
    assert 50 <= m.above_start_mb <= 200
    with PeakRSS() as idle:
        pass
    assert idle.above_start_mb < 20


def test_first_run_memory_of_a_case():
    import pytest

    from lana_explain.bench import FIRST_RUN_CASES, first_run_mb

    r = first_run_mb("ig.one_point")
    assert 0 <= r["first_run_mb"] < r["process_peak_mb"]
    assert len(FIRST_RUN_CASES) == 8
    with pytest.raises(ValueError, match="unknown benchmark case 'ig.nope'"):
        first_run_mb("ig.nope")


def test_interleaved_timing_takes_turns_and_keeps_each_fastest(monkeypatch):
    """The two ways of a ratio run in turns (a, b, a, b, a, b), each reported by its fastest run: a slow
    spell of the machine (here: the clock jumping during a's second run) falls on one run, not one side."""
    from lana_explain import bench

    calls: list[str] = []
    clock = iter([0.0, 1.0, 1.0, 3.0, 3.0, 13.0, 13.0, 15.0, 15.0, 16.0, 16.0, 18.0])
    monkeypatch.setattr(bench.time, "perf_counter", lambda: next(clock))
    best = bench._best_interleaved({"a": lambda: calls.append("a"), "b": lambda: calls.append("b")}, repeats=3)
    assert calls == ["a", "b", "a", "b", "a", "b"]
    assert best == {"a": 1.0, "b": 2.0}          # a: 1, 10, 1 s; b: 2, 2, 2 s


def test_ig_profile_counts_the_same_arithmetic_both_ways_and_bounds_the_ratio(world, mt):
    """profile_ig: batching IG changes how fast the matmuls run, not how many FLOPs they do; the
    perfect-batch bound is the one-point time over those FLOPs at torch.matmul's rate."""
    from lana_explain.bench import profile_ig

    r = profile_ig(world, mt, n_steps=6)
    b, o = r["batched"], r["one_point"]
    assert b["matmul_gflop"] > 0 and abs(b["matmul_gflop"] - o["matmul_gflop"]) <= 0.01 * o["matmul_gflop"]
    assert 0 < b["matmul_share"] <= 1 and 0 < o["matmul_share"] <= 1
    assert r["perfect_batch_s"] == pytest.approx(b["matmul_gflop"] / r["matmul_gflops"]["batched"], rel=1e-2)
    assert r["speedup_bound"] == pytest.approx(o["seconds"] / r["perfect_batch_s"], rel=1e-2)
    assert r["speedup"] == pytest.approx(o["seconds"] / b["seconds"], rel=1e-2)
    assert set(b["top_operators"]) & {"aten::addmm", "aten::mm"}
