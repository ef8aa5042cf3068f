"""Paired mt-vs-st statistics against hand-worked cases: McNemar's exact test, the bootstrap by path, the
episodes only one agent solves, the caveats of small comparisons, in both directions."""
from __future__ import annotations

import numpy as np
import pytest

from lana_explain.errors import DataError
from lana_explain.explain.compare import paired_statistics, split_comparison
from lana_explain.explain.episode import AgentInfo, EpisodeInfo, ExplainedEpisode
from lana_explain.metrics.paired import mcnemar_exact, paired_bootstrap


def test_mcnemar_exact_by_hand():
    # 9 vs 1 discordant: P(X <= 1 | n=10, 1/2) = 11/1024, two-sided 22/1024
    assert mcnemar_exact(9, 1)["p_value"] == pytest.approx(22 / 1024)
    assert mcnemar_exact(1, 9)["p_value"] == pytest.approx(22 / 1024)
    assert mcnemar_exact(3, 0)["p_value"] == pytest.approx(2 / 8)          # 2 x (1/2)^3
    assert mcnemar_exact(5, 5)["p_value"] == 1.0 and mcnemar_exact(0, 0)["p_value"] == 1.0
    with pytest.raises(DataError, match="a_only must be a count"):
        mcnemar_exact(-1, 2)


def test_bootstrap_resamples_paths_not_episodes():
    """Path A: two episodes with d = 1; path B: one with d = 0. Resampling 2 paths gives mean d = 1 (AA, 1/4),
    2/3 (AB or BA, 1/2) or 0 (BB, 1/4): the 90% interval is [0, 1]. Resampled as 3 independent episodes,
    an all-ones draw has probability (2/3)^3 = 0.30 and all-zeros (1/3)^3 = 0.04, so the 5% quantile is 1/3."""
    by_path = paired_bootstrap([1, 1, 0], [0, 0, 0], ["A", "A", "B"], samples=20000, level=0.9)
    assert by_path["diff"] == pytest.approx(2 / 3) and by_path["ci"] == [0.0, 1.0]
    assert by_path["clusters"] == 2 and by_path["episodes"] == 3
    alone = paired_bootstrap([1, 1, 0], [0, 0, 0], ["A", "B", "C"], samples=20000, level=0.9)
    assert alone["ci"] == [pytest.approx(1 / 3), 1.0]
    same = paired_bootstrap([0.5, 0.7], [0.25, 0.45], ["A", "B"])
    assert same["ci"] == [pytest.approx(0.25), pytest.approx(0.25)] and same["a"] == pytest.approx(0.6)
    with pytest.raises(DataError, match="one cluster per episode"):
        paired_bootstrap([1, 0], [0, 0], ["A"])
    with pytest.raises(DataError, match="finite"):
        paired_bootstrap([np.nan], [0], ["A"])


def _ep(iid: str, scan: str, ne: float, spl: float) -> ExplainedEpisode:
    info = EpisodeInfo(instr_id=iid, scan=scan, path=["a", "b"], heading=0.0, instruction="go", words=["go"])
    return ExplainedEpisode(episode=info, agent=AgentInfo("A", "mt"), steps=[], trajectory=[["a", 0, 0]],
                            stopped=True, metrics={"success": float(ne < 3.0), "spl": spl, "ndtw": 1 - ne / 10,
                                                   "nav_error": ne, "oracle_error": ne, "oracle_success": float(ne < 3),
                                                   "trajectory_length": 10.0, "sdtw": 0.0, "cls": 0.5})


def test_paired_statistics_on_constructed_episodes_both_ways():
    # 4 episodes over 2 paths of 1 scan: A solves 1_0, 1_1 and 2_0 (2.8 m: borderline), B solves 2_1 only
    a = [_ep("1_0", "s", 1.0, 0.9), _ep("1_1", "s", 2.0, 0.8), _ep("2_0", "s", 2.8, 0.5), _ep("2_1", "s", 5.0, 0.0)]
    b = [_ep("1_0", "s", 4.0, 0.0), _ep("1_1", "s", 6.0, 0.0), _ep("2_0", "s", 3.2, 0.0), _ep("2_1", "s", 1.0, 0.7)]
    st = paired_statistics(a, b)
    sr = st["metrics"]["success_rate"]
    assert (sr["a"], sr["b"], sr["diff"]) == (0.75, 0.25, 0.5)
    # paths: 1 -> d = (1, 1), 2 -> d = (1, -1): resamples 11 -> 1, 12/21 -> 0.5, 22 -> 0
    assert sr["ci"] == [0.0, 1.0] and st["paths"] == 2 and st["scans"] == 1
    assert st["metrics"]["nav_error"]["diff"] == pytest.approx((1 + 2 + 2.8 + 5 - 4 - 6 - 3.2 - 1) / 4)
    assert st["mcnemar"] == {"a_only": 3, "b_only": 1, "p_value": pytest.approx(2 * 5 / 16)}
    assert st["only"] == {"a": 3, "b": 1, "a_borderline": 1, "b_borderline": 0}
    assert any("only 4 episodes" in c for c in st["caveats"]) and any("only 1 scan " in c for c in st["caveats"])
    back = paired_statistics(b, a)
    assert back["metrics"]["success_rate"]["diff"] == -0.5 and back["metrics"]["success_rate"]["ci"] == [-1.0, 0.0]
    assert back["only"] == {"a": 1, "b": 3, "a_borderline": 0, "b_borderline": 1}
    assert back["mcnemar"]["p_value"] == st["mcnemar"]["p_value"]
    big = [_ep(f"{p}_{i}", f"s{p % 4}", 2.0, 0.5) for p in range(40) for i in range(3)]
    assert paired_statistics(big, big)["caveats"] == []                 # 120 episodes over 4 scans
    comp = split_comparison({"A": a, "B": b}, generation={"A": {"bleu_4": 0.3, "cider": 0.5, "paths": 2},
                                                          "B": {"bleu_4": 0.2, "cider": 0.4, "paths": 60}})
    assert comp["paired"]["A vs B"]["only"] == st["only"]
    assert "2 paths" in comp["table"]["A"]["language_note"] and "language_note" not in comp["table"]["B"]
    assert comp["table"]["B"]["language_paths"] == 60


def _tables(mt_sr, st_sr, mt_bleu, st_bleu, paired=None):
    row = lambda sr, bleu: {"val_unseen": {"success_rate": sr}, "generation": {"val_unseen": {"bleu_4": bleu,  # noqa
                                                                                              "cider": 0.5}}}
    return {"rows": {"LANA_mt": row(mt_sr, mt_bleu), "LANA_st": row(st_sr, st_bleu)}, "paired": paired}


def test_the_mt_vs_st_sentence_in_both_directions_with_its_intervals():
    from lana_explain.agent.tables import mt_vs_st_sentence

    assert mt_vs_st_sentence(_tables(0.52, 0.44, 0.30, 0.36)) == \
        "On val_unseen LANA_mt vs LANA_st: SR 8.0 points higher, BLEU-4 6.0 points lower, CIDEr equal " \
        "(LANA_mt minus LANA_st)."
    paired = {"episodes": 1200, "paths": 400, "mcnemar": {"a_only": 150, "b_only": 60, "p_value": 0.0004},
              "metrics": {"success_rate": {"diff": -0.075, "ci": [-0.1, -0.05]},
                          "spl": {"diff": 0.01, "ci": [-0.02, 0.04]}}}
    s = mt_vs_st_sentence(_tables(0.40, 0.475, 0.36, 0.30, paired))
    assert s.startswith("On val_unseen LANA_mt vs LANA_st: SR 7.5 points lower, BLEU-4 6.0 points higher")
    assert "SR -7.5 [-10.0, -5.0], SPL +1.0 [-2.0, +4.0] points" in s and "(400 paths)" in s
    assert "150 episodes solved by LANA_mt only, 60 by LANA_st only, p < 0.001." in s
    paired["mcnemar"]["p_value"] = 0.0312
    assert s.replace("p < 0.001", "p = 0.031") == mt_vs_st_sentence(_tables(0.40, 0.475, 0.36, 0.30, paired))


@pytest.mark.parametrize("paths, expected", [
    ([["a", "b", "c"], ["a", "b", "d"]], 1),          # both at b, then apart
    ([["a", "x"], ["a", "y"]], 0),                    # apart at the first decision
    ([["a", "b"], ["a", "b", "c"]], 1),               # one stopped at b, the other moved on
    ([["a", "b", "c"], ["a", "b"]], 1),
    ([["a", "b", "c"], ["a", "b", "c"]], None),       # identical
    ([["a", "b", "c"], ["a", "b", "c"], ["a", "q"]], 0),
])
def test_divergence_step_by_hand(paths, expected):
    from lana_explain.explain.compare import divergence_step

    assert divergence_step(paths) == expected
