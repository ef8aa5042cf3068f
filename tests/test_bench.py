"""`lana-explain bench --quick`: every key of the performance report, the identity checks hold (no timing asserted)."""
from __future__ import annotations

from lana_explain.cli import main


def test_bench_quick_prints_every_key(capsys):
    import json

    assert main(["bench", "--quick", "--json"]) == 0
    r = json.loads(capsys.readouterr().out)
    for k in ("report_speedup_paper", "report_tokens_identical", "decode_matmul_fraction_b16", "ig_batched_speedup",
              "batch_explain_speedup", "dask_speedup"):
        assert k in r
    assert r["report_tokens_identical"] is True and r["ig"]["same_scores"] is True
