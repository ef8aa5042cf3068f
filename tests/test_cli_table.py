"""`lana-explain table --readme`: the results block of a README is replaced by what the command prints,
and a README without the block is refused by name (evaluation replaced by a constructed table)."""
from __future__ import annotations

import lana_explain.agent.tables as tables
from lana_explain.cli import main
from test_tables_rows import _row


def _fake(*agents, **kw):
    return {"rows": {"LANA_st": _row(0.1), "LANA_mt": _row(0.2)},
            "episodes": {"val_seen": 10, "val_unseen": 12, "r4r_val_unseen": 5}, "world": "toy",
            "parameters": {"LANA_mt": 3, "LANA_st": 4, "st-follower": 2, "st-speaker": 2},
            "paper_parameters": {"LANA_mt": 143e6, "LANA_st": 220e6, "vocab_size": 3000}}


def test_table_readme_replaces_the_block(tmp_path, monkeypatch, capsys):
    monkeypatch.setattr(tables, "results_tables", _fake)
    readme = tmp_path / "README.md"
    readme.write_text("# x\n\nbefore\n<!-- results-table:begin -->\nold numbers\n<!-- results-table:end -->\nafter\n")
    assert main(["table", "--readme", str(readme)]) == 0
    printed = capsys.readouterr().out
    text = readme.read_text()
    assert "old numbers" not in text and text.startswith("# x\n\nbefore\n<!-- results-table:begin -->\n")
    assert text == ("# x\n\nbefore\n<!-- results-table:begin -->\n" + tables.format_tables(_fake())
                    + "<!-- results-table:end -->\nafter\n")
    assert printed == tables.format_tables(_fake())


def test_table_readme_without_the_block_is_refused(tmp_path, monkeypatch, capsys):
    monkeypatch.setattr(tables, "results_tables", _fake)
    readme = tmp_path / "README.md"
    readme.write_text("no block here\n")
    assert main(["table", "--readme", str(readme)]) == 2
    assert f"{readme}: no <!-- results-table:begin -->" in capsys.readouterr().err
    assert readme.read_text() == "no block here\n"


def test_table_ablations_adds_the_scratch_row(tmp_path, monkeypatch, capsys):
    from lana_explain.agent import LanaAgent, load_agent

    seen = {}

    def fake(*agents, ablations=None, **kw):
        seen.update(ablations or {})
        return _fake()

    monkeypatch.setattr(tables, "results_tables", fake)
    base = load_agent("st-speaker")
    for r in ("scratch-follower", "scratch-speaker"):
        LanaAgent(base.model, base.vocab, name=f"LANA_{r}", recipe=r).save(tmp_path / r / "final")
    assert main(["table", "--ablations", str(tmp_path)]) == 0
    follower, speaker = seen["scratch (ablation)"]
    assert (follower.recipe, speaker.recipe) == ("scratch-follower", "scratch-speaker")
    assert main(["table", "--ablations", str(tmp_path / "none")]) == 2
    assert "scratch-follower/final: no such checkpoint" in capsys.readouterr().err
