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


def _walk(iid: str, scan: str, path: list[str], ne: float, spl: float, ndtw: float, tags=()) -> ExplainedEpisode:
    from lana_explain.explain.episode import FailureTag

    e = _ep(iid, scan, ne, spl)
    e.trajectory = [[v, 0.0, 0.0] for v in path]
    e.metrics["ndtw"] = ndtw
    e.failure_tags = [FailureTag(k, [0], "minor", {}, k) for k in tags]
    return e


def test_split_comparison_on_constructed_episodes_with_all_distinct_values():
    """Three agents; A has one episode the others lack (left out everywhere). By hand over 1_0, 1_1, 2_0:
    A: SR 2/3, SPL (0.9+0.6+0.3)/3 = 0.6, nDTW (0.8+0.7+0.1)/3, NE (1+2+7)/3; B solves 1_0 and 2_0;
    C solves 1_1 only. Divergence steps (A, B, C): 1_0 at 1 (c vs d), 1_1 none, 2_0 at 0."""
    a = [_walk("1_0", "s1", ["a", "b", "c"], 1.0, 0.9, 0.8, ["success"]),
         _walk("1_1", "s1", ["a", "b"], 2.0, 0.6, 0.7, ["success", "loop"]),
         _walk("2_0", "s2", ["x", "y"], 7.0, 0.3, 0.1, ["timeout", "loop", "loop"]),
         _walk("9_0", "s3", ["q"], 0.5, 1.0, 1.0, ["success"])]
    b = [_walk("2_0", "s2", ["x", "z"], 2.5, 0.4, 0.6, ["success"]),
         _walk("1_0", "s1", ["a", "b", "d"], 0.2, 0.5, 0.9, ["success"]),
         _walk("1_1", "s1", ["a", "b"], 4.0, 0.0, 0.3, ["near_miss"])]
    c = [_walk("1_0", "s1", ["a", "b", "c"], 6.0, 0.0, 0.2, ["overshoot"]),
         _walk("1_1", "s1", ["a", "b"], 1.5, 0.7, 0.4, ["success"]),
         _walk("2_0", "s2", ["x"], 9.0, 0.0, 0.05, ["early_stop"])]
    comp = split_comparison({"A": a, "B": b, "C": c}, generation={"B": {"bleu_4": 0.21, "cider": 0.43, "paths": 70}})
    assert comp["episodes"] == 3
    ta, tb, tc = (comp["table"][k] for k in "ABC")
    assert ta == {"success_rate": pytest.approx(2 / 3), "spl": pytest.approx(0.6), "ndtw": pytest.approx(1.6 / 3),
                  "nav_error": pytest.approx(10 / 3), "episodes": 3}
    assert tb["success_rate"] == pytest.approx(2 / 3) and tb["nav_error"] == pytest.approx(6.7 / 3)
    assert (tb["bleu_4"], tb["cider"], tb["language_paths"]) == (0.21, 0.43, 70) and "language_note" not in tb
    assert tc["spl"] == pytest.approx(0.7 / 3) and tc["ndtw"] == pytest.approx(0.65 / 3) and "bleu_4" not in tc
    only = comp["solved_by_one_only"]
    assert only == {"A not B": ["1_1"], "A not C": ["1_0"], "B not A": ["2_0"], "B not C": ["1_0", "2_0"],
                    "C not A": [], "C not B": ["1_1"]}
    assert comp["agreement"] == 0.0                 # no episode where all three agree
    assert comp["failure_modes"]["A"]["loop"] == 2 and comp["failure_modes"]["A"]["success"] == 2
    assert comp["failure_modes"]["A"]["timeout"] == 1 and comp["failure_modes"]["C"]["early_stop"] == 1
    assert comp["mean_divergence_step"] == pytest.approx(0.5)           # (1 + 0) / 2, 1_1 identical
    assert set(comp["paired"]) == {"A vs B", "A vs C"}
    ab = comp["paired"]["A vs B"]
    assert ab["episodes"] == 3 and ab["paths"] == 2 and ab["scans"] == 2
    assert ab["only"]["a"] == 1 and ab["only"]["b"] == 1 and ab["only"]["b_borderline"] == 1    # B: 2.5 m
    assert ab["metrics"]["spl"]["diff"] == pytest.approx((0.9 - 0.5 + 0.6 - 0.0 + 0.3 - 0.4) / 3)
    two = split_comparison({"A": a[:1], "C": c[:1]})            # the same path: no divergence, A alone solves
    assert two["agreement"] == 0.0 and two["mean_divergence_step"] is None
    both = split_comparison({"A": a[:1], "B": [b[1]]})
    assert both["agreement"] == 1.0 and both["mean_divergence_step"] == 1.0
    agree = split_comparison({"A": a[:2], "B": [b[1], b[2]]})
    assert agree["agreement"] == 0.5 and agree["solved_by_one_only"] == {"A not B": ["1_1"], "B not A": []}


def test_compare_runs_every_explainer_and_finds_where_they_part():
    from lana_explain.errors import ConfigError
    from lana_explain.explain.compare import compare

    class Fake:
        def __init__(self, name, ep):
            self.agent, self.ep = type("A", (), {"name": name})(), ep

        def run(self, episode):
            assert episode is x.episode
            return self.ep

    x = _walk("1_0", "s1", ["a", "b", "c"], 1.0, 0.9, 0.8, ["success"])
    y = _walk("1_0", "s1", ["a", "b", "d", "e"], 5.0, 0.0, 0.2, ["overshoot"])
    got = compare([Fake("mt", x), Fake("st", y)], x.episode)
    assert got.instr_id == "1_0" and got.divergence == 1 and list(got.episodes) == ["mt", "st"]
    assert got.metrics == {"mt": x.metrics, "st": y.metrics}
    d = got.to_dict()
    assert d["divergence_step"] == 1 and d["tags"] == {"mt": ["success"], "st": ["overshoot"]}
    assert d["reports"] == {"mt": [], "st": []}
    assert compare({"one": Fake("mt", x), "two": Fake("mt", x)}, x.episode).divergence is None
    with pytest.raises(ConfigError, match="at least two agents"):
        compare([Fake("mt", x)], x.episode)
