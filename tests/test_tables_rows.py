"""The results table prints every row it was given, LANA_st and LANA_mt first, ablation rows after them."""
from __future__ import annotations

from lana_explain.agent.tables import format_tables

NAV = {"success_rate": 0.5, "spl": 0.4, "oracle_success_rate": 0.6, "trajectory_length": 10.0, "nav_error": 3.0,
       "ndtw": 0.5, "cls": 0.5, "sdtw": 0.3}
GEN = {"bleu_1": 0.5, "bleu_4": 0.2, "cider": 0.6, "meteor": 0.2, "rouge_l": 0.4, "spice": None}


def _row(sr):
    nav = {**NAV, "success_rate": sr}
    return {"val_seen": nav, "val_unseen": nav, "r4r": nav, "generation": {"val_seen": GEN, "val_unseen": GEN}}


def test_ablation_rows_follow_st_and_mt_in_every_table():
    t = {"rows": {"LANA_st": _row(0.1), "LANA_mt": _row(0.2), "scratch (ablation)": _row(0.3)},
         "episodes": {"val_seen": 10, "val_unseen": 12, "r4r_val_unseen": 5}, "world": "toy",
         "parameters": {"LANA_mt": 3, "LANA_st": 4, "st-follower": 2, "st-speaker": 2},
         "paper_parameters": {"LANA_mt": 143e6, "LANA_st": 220e6, "vocab_size": 3000}}
    lines = format_tables(t).splitlines()
    rows = [ln.split(" | ")[0].lstrip("| ") for ln in lines if ln.startswith("| ") and not ln.startswith(("| agent", "| ---"))]
    assert rows == ["LANA_st", "LANA_mt", "scratch (ablation)"] * 2 + ["LANA_st"] * 2 + ["LANA_mt"] * 2 + \
        ["scratch (ablation)"] * 2
    assert "| scratch (ablation) | 30.0 | 40.0 | 60.0 | 10.00 | 3.00 | 50.0 | 30.0 |" in format_tables(t)
