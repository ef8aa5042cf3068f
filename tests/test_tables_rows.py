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


def test_every_cell_sits_in_its_own_column_with_all_distinct_values():
    """Each number of a row distinct, so a swapped column, split or metric shows (nav: SR .11 SPL .12 OR .13
    TL 14 NE 1.5 nDTW .16 on val_seen, +.2 on val_unseen; R4R CLS .31 nDTW .32 SDTW .33 SR .34 TL 35;
    generation BLEU-1 .41 BLEU-4 .42 CIDEr .43 METEOR .44 ROUGE-L .45)."""
    def nav(base):
        return {"success_rate": base + 0.01, "spl": base + 0.02, "oracle_success_rate": base + 0.03,
                "trajectory_length": 14.0 + 10 * base, "nav_error": 1.5 + base, "ndtw": base + 0.06,
                "cls": 0.31, "sdtw": 0.33}
    r4r = {**nav(0.0), "cls": 0.31, "ndtw": 0.32, "sdtw": 0.33, "success_rate": 0.34, "trajectory_length": 35.0}
    gen = {"val_seen": {"bleu_1": 0.41, "bleu_4": 0.42, "cider": 0.43, "meteor": 0.44, "rouge_l": 0.45, "spice": None},
           "val_unseen": {"bleu_1": 0.51, "bleu_4": 0.52, "cider": 0.53, "meteor": 0.54, "rouge_l": 0.55, "spice": 0.56}}
    row = {"val_seen": nav(0.1), "val_unseen": nav(0.2), "r4r": r4r, "generation": gen}
    t = {"rows": {"LANA_st": row, "LANA_mt": row}, "episodes": {"val_seen": 10, "val_unseen": 12, "r4r_val_unseen": 5},
         "world": "toy", "parameters": {"LANA_mt": 3, "LANA_st": 4, "st-follower": 2, "st-speaker": 2},
         "paper_parameters": {"LANA_mt": 143e6, "LANA_st": 220e6, "vocab_size": 3000}}
    text = format_tables(t)
    assert "| LANA_mt | 11.0 | 12.0 | 13.0 | 15.00 | 1.60 | 16.0 | 21.0 | 22.0 | 23.0 | 16.00 | 1.70 | 26.0 |" in text
    assert "| LANA_mt | 31.0 | 32.0 | 33.0 | 34.0 | 35.00 |" in text
    assert "| LANA_mt | val_seen | 41.0 | 42.0 | 43.0 | 44.0 | 45.0 | n/a |" in text
    assert "| LANA_mt | val_unseen | 51.0 | 52.0 | 53.0 | 54.0 | 55.0 | 56.0 |" in text
