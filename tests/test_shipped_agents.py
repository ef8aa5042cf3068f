"""The agents shipped in the package: they load on a fresh install, meet the floors, match the README.

The numbers come from running the agents here (greedy decoding), not from stored metadata.
"""
from __future__ import annotations

import re

import pytest

from conftest import REPO
from lana_explain.agent import SHIPPED_AGENTS, load_agent, shipped_agent_dir
from lana_explain.world import load_world


@pytest.fixture(scope="session")
def world():
    return load_world("toy")


@pytest.fixture(scope="session")
def tables(world):
    from lana_explain.agent.tables import results_tables

    return results_tables(load_agent("mt"), load_agent("st-follower"), load_agent("st-speaker"), world)


def test_shipped_agents_load_with_identity():
    total = 0
    for name in SHIPPED_AGENTS:
        agent = load_agent(name)
        assert agent.recipe == name and agent.name == f"LANA_{name}"
        meta = agent.metadata
        assert meta["world"] == "toy" and meta["seed"] == 0 and meta["training_steps"] > 0
        assert meta["package_version"] and meta["train_config"]["recipe"] == name
        assert len(agent.digest) == 64
        total += sum(f.stat().st_size for f in shipped_agent_dir(name).iterdir())
    assert total < 50 * 2**20


def test_mt_floors_on_val_unseen(tables):
    nav = tables["rows"]["LANA_mt"]["val_unseen"]
    gen = tables["rows"]["LANA_mt"]["generation"]["val_unseen"]
    assert nav["episodes"] == 1200 and gen["episodes"] == 1200
    assert nav["success_rate"] >= 0.55
    assert gen["bleu_4"] >= 0.25
    assert gen["cider"] >= 0.5


def test_metrics_are_consistent(tables):
    for name in ("LANA_st", "LANA_mt"):
        for split in ("val_seen", "val_unseen", "r4r"):
            x = tables["rows"][name][split]
            assert 0 <= x["spl"] <= x["success_rate"] <= x["oracle_success_rate"] <= 1
            assert x["sdtw"] <= x["ndtw"] and x["oracle_error"] <= x["nav_error"]
        g = tables["rows"][name]["generation"]["val_unseen"]
        assert g["bleu_4"] <= g["bleu_1"] and g["spice"] is None   # no CoreNLP jars here: unavailable, not 0


def test_readme_table_is_what_the_command_prints(tables):
    from lana_explain.agent.tables import format_tables

    readme = (REPO / "README.md").read_text()
    block = re.search(r"<!-- results-table:begin -->\n(.*?)<!-- results-table:end -->", readme, re.S)
    assert block, "README has no results table block"
    assert block.group(1) == format_tables(tables)
