"""`lana-explain evaluate --agent` and `demo` with the shipped agents."""
from __future__ import annotations

import json

from lana_explain.cli import main

KEYS = {"nav_error", "oracle_error", "success_rate", "oracle_success_rate", "spl", "trajectory_length", "ndtw",
        "sdtw", "cls", "bleu_1", "bleu_4", "meteor", "rouge_l", "cider", "spice", "episodes"}


def test_evaluate_json_keys_and_nulls(capsys):
    assert main(["evaluate", "--agent", "mt", "--world", "toy", "--split", "val_unseen", "--task", "follow",
                 "--limit", "30", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert set(out) == KEYS and out["episodes"] == 30
    assert all(out[k] is None for k in ("bleu_1", "bleu_4", "meteor", "rouge_l", "cider", "spice"))
    assert 0 <= out["spl"] <= out["success_rate"] <= out["oracle_success_rate"] <= 1
    assert main(["evaluate", "--agent", "st-speaker", "--world", "toy", "--split", "val_unseen", "--task",
                 "describe", "--limit", "30", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["success_rate"] is None and 0 < out["bleu_4"] <= out["bleu_1"] <= 1 and out["spice"] is None


def test_demo_reports_the_route_at_every_step(tmp_path, capsys):
    assert main(["demo", "--out", str(tmp_path)]) == 0
    text = capsys.readouterr().out
    steps = [line for line in text.splitlines() if line.strip().startswith("step ")]
    reports = [line for line in text.splitlines() if "route so far, in its own words" in line]
    assert steps and len(reports) == len(steps)
    assert any("STOP" in line for line in steps[-1:])
    assert list(tmp_path.glob("demo_*_map.png"))


def test_unknown_agent_is_named(capsys):
    assert main(["evaluate", "--agent", "/no/such/agent", "--split", "val_unseen"]) == 2
    assert "/no/such/agent: no such checkpoint" in capsys.readouterr().err
