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
    """SR >= 0.50; whole-route descriptions (`evaluate`, the paper's metric, never guarded) BLEU-4 >= 0.30
    and CIDEr >= 0.45 for both speakers (the truth issue's floors: the truth stage must not buy true reports
    with worse descriptions)."""
    nav = tables["rows"]["LANA_mt"]["val_unseen"]
    assert nav["episodes"] == 1200 and nav["success_rate"] >= 0.50
    for row in ("LANA_mt", "LANA_st"):
        gen = tables["rows"][row]["generation"]["val_unseen"]
        assert gen["episodes"] == 1200
        assert gen["bleu_4"] >= 0.30, row
        assert gen["cider"] >= 0.45, row


def test_mt_reads_the_instruction(world):
    """Teacher-forced next-action accuracy with the real instruction beats the blind and shuffled ones, and
    E^l's word states are distinct (an early follower of this project had collapsed to one vector: cosine 0.99998)."""
    from lana_explain.agent.evaluate import instruction_use

    u = instruction_use(load_agent("mt"), world, world.episodes("val_unseen")[:300])
    assert u["real_accuracy"] >= u["blind_accuracy"] + 0.08
    assert u["real_accuracy"] >= u["shuffled_accuracy"] + 0.08
    assert u["word_state_cosine"] < 0.5


def test_lana_st_is_the_papers_definition():
    """LANA_st (§4): jointly pre-trained with mt, then fine-tuned on one task each."""
    meta = {n: load_agent(n).metadata for n in SHIPPED_AGENTS}
    digests = {meta[n]["pretrained"]["digest"] if isinstance(meta[n].get("pretrained"), dict)
               else meta[n].get("pretrained") for n in SHIPPED_AGENTS}
    assert len(digests) == 1 and None not in digests          # one shared pre-trained checkpoint
    assert load_agent("st-follower").tasks == ("follow",) and load_agent("st-speaker").tasks == ("describe",)


@pytest.fixture(scope="session")
def truth_runs(world, tmp_path_factory):
    """`lana-explain explain --agent {mt,st} --split val_unseen --sample 30 --seed 0` (the issue's command),
    its summary.json's report_truth per agent: the model's own words, no guard."""
    from lana_explain.cli import main

    out = tmp_path_factory.mktemp("truth") / "run"
    assert main(["explain", "--agent", "mt", "--compare", "st", "--split", "val_unseen", "--sample", "30", "--seed", "0",
                 "--no-attention", "--out", str(out), "--json"]) == 0
    return __import__("json").loads((out / "summary.json").read_text())


#: regression floors of the shipped speakers' own words on the issue's sample (docs/reports.md has the
#: numbers: LANA_mt 0.763 true / 0.141 stale after its five truth stages and a 22-step polish, 0.781 / 0.453
#: with four truth stages, 0.563 / 0.328 with one, 0.405 / 0.344 before; LANA_st 0.603 / 0.585). LANA_mt's are
#: the truth issue's floors (>= 0.75 with no false claim, <= 0.20 stale); LANA_st's keep what ships.
TRUTH_FLOORS = {"LANA_mt": (0.75, 0.20), "LANA_st-follower": (0.55, 0.65)}


@pytest.mark.parametrize("name", sorted(TRUTH_FLOORS))
def test_reports_in_the_models_own_words_hold_their_truth(truth_runs, name):
    """On 30 val_unseen episodes drawn from all 10 houses, each agent's step reports (the speaker's own
    words, no constrained decoding stored): the share with no false claim and of stale reports at
    region-entering steps against the regression floors, words repeated back to back <= 0.02 (the issue's
    floor), and something checkable said (not by saying nothing)."""
    rt = truth_runs["agents"][name]["report_truth"]
    true_floor, stale_ceiling = TRUTH_FLOORS[name]
    assert rt["episodes"] == 30 and rt["scans"] == 10 and rt["reports"] >= 150
    assert "constrained" not in rt
    assert rt["true_rate"] >= true_floor, rt
    assert rt["stale_rate"] <= stale_ceiling, rt
    assert rt["disfluent_rate"] <= 0.02, rt
    assert rt["empty_rate"] <= 0.05 and rt["claims_per_report"] >= 2.0, rt
    assert truth_runs["agents"][name]["warnings"] == []                          # trained on this world


def test_mt_carries_its_truth_stages_and_the_follower_it_continued():
    """LANA_mt continued the default schedule (6,600 steps) by the truth stage (TRUTH_STAGE, 900 steps), two
    more of 600 steps, a fourth of 300 with the divergence margin, a fifth of 300 that gave D^l its route-end
    embedding ε (4 positions), and a polish of 22 steps with ε frozen, whose settings its metadata records;
    the stages update D^l and F^l alone (tests/test_self_critical.py), so the follower is bit for bit the
    one it continued: the hash of every tensor outside the speaker's modules equals the one stored from the
    previous weights."""
    from lana_explain.agent.self_critical import follower_sha256
    from lana_explain.agent.train import TRUTH_STAGE, Stage

    agent = load_agent("mt")
    meta = agent.metadata
    stages = [Stage(**x) for x in meta["train_config"]["stages"]]
    assert [s.name for s in stages[-6:]] == ["truth", "truth2", "truth3", "truth4", "truth5", "polish2"]
    assert stages[-6] == TRUTH_STAGE
    assert [(s.objective, s.steps) for s in stages[-5:]] == [("truth", 600), ("truth", 600), ("truth", 300),
                                                            ("truth", 300), ("cider", 22)]
    assert meta["continued_from"]["training_steps"] == 6600 + TRUTH_STAGE.steps + 1500
    assert meta["training_steps"] == 6600 + TRUTH_STAGE.steps + 1500 + 300 + 22
    assert set(meta["stage_settings"]) == {"truth2", "truth3", "truth4", "truth5", "polish2"}
    assert meta["stage_settings"]["truth3"]["settings"]["GREEDY_IN_UPDATE"] is True
    fourth = meta["stage_settings"]["truth4"]["settings"]
    assert fourth["STALE_MARGIN"] == 3.0 and fourth["STALE_MARGIN_SHORTER"] == 1.0 and fourth["CIDER_WEIGHT"] == 2.0
    fifth = meta["stage_settings"]["truth5"]["settings"]
    assert fifth["ROUTE_END_POSITIONS"] == 4 and fifth["ROUTE_END_LR_SCALE"] == 1000.0 and fifth["CIDER_WEIGHT"] == 2.5
    assert meta["stage_settings"]["polish2"]["settings"] == {"ROUTE_END_LR_SCALE": 0.0}
    assert agent.model.config.route_end_positions == 4
    assert agent.model.language_decoder.route_end_embedding.weight.abs().max() > 0.1     # trained, not the zero start
    assert follower_sha256(shipped_agent_dir("mt") / "model.safetensors") == meta["continued_from"]["follower_sha256"]


# Another kind of CPU rounds differently and flips a few close argmax decisions of the rollouts and the
# decoder: on the machine of 2026-12-18 08:18 (commit 680730f), LANA_mt val_seen SR 58.6 vs the README's 59.6 (11 of 1,080 episodes),
# BLEU-4 29.8 vs 29.7, CIDEr 38.8 vs 38.6; val_unseen was the same to the digit. Numbers with a decimal
# point may move that much, counts and the words around them may not.
POINTS = 2.0          # a number with one decimal is a percentage: it may move by 2 points
METRES_REL = 0.05     # one with two decimals is metres (trajectory length, errors): by 5% of itself
_NUMBER = re.compile(r"-?\d[\d,]*(?:\.\d+)?")


def _close(u: str, v: str) -> bool:
    fu, fv = float(u.replace(",", "")), float(v.replace(",", ""))
    decimals = max(len(x.split(".")[1]) if "." in x else 0 for x in (u, v))
    if decimals == 0:
        return fu == fv                    # counts
    if decimals == 1:
        return abs(fu - fv) <= POINTS
    return abs(fu - fv) <= METRES_REL * max(abs(fu), abs(fv))


def differences(printed: str, readme: str) -> list[str]:
    """Where `readme` is not `printed`: lines whose words differ, integers that differ, percentages more
    than POINTS apart, metres more than METRES_REL apart."""
    a, b = printed.splitlines(), readme.splitlines()
    if len(a) != len(b):
        return [f"{len(a)} lines printed, {len(b)} in the README"]
    out = []
    for x, y in zip(a, b):
        nx, ny = _NUMBER.findall(x), _NUMBER.findall(y)
        if _NUMBER.sub("#", x) != _NUMBER.sub("#", y) or len(nx) != len(ny):
            out.append(f"printed {x!r}, README {y!r}")
            continue
        out += [f"{u} printed, {v} in the README: {y!r}" for u, v in zip(nx, ny) if not _close(u, v)]
    return out


def test_differences_tell_drift_from_a_stale_table():
    row = "| LANA_mt | 59.6 | 57.1 | 9.77 | 1,080 |"
    assert differences(row, "| LANA_mt | 58.6 | 56.1 | 9.78 | 1,080 |") == []           # round-off
    assert differences(row, "| LANA_mt | 57.6 | 59.1 | 9.30 | 1,080 |") == []           # 2 points, 4.8%
    assert differences(row, "| LANA_mt | 53.5 | 57.1 | 9.77 | 1,080 |")                  # another agent
    assert differences(row, "| LANA_mt | 59.6 | 57.1 | 10.30 | 1,080 |")                 # 0.53 m is 5.1%
    assert differences("| 0.50 |", "| 0.53 |") and not differences("| 0.50 |", "| 0.52 |")   # metres: relative
    assert differences("| 1.0 |", "| 3.1 |") and not differences("| 1.0 |", "| 3.0 |")       # points: absolute
    assert differences(row, "| LANA_mt | 59.6 | 57.1 | 9.77 | 1,200 |")                  # a count
    assert differences(row, "| LANA_st | 59.6 | 57.1 | 9.77 | 1,080 |")                  # a word
    assert differences(row, row + "\n| LANA_st |")


def test_readme_says_which_way_mt_vs_st_falls(tables):
    from lana_explain.agent.tables import mt_vs_st_sentence

    sentence = mt_vs_st_sentence(tables)
    readme = (REPO / "README.md").read_text()
    found = [line for line in readme.splitlines() if line.startswith(sentence.split(":")[0] + ":")]
    assert len(found) == 1, "README has no mt-vs-st sentence"
    assert differences(sentence, found[0]) == []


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
    assert differences(format_tables(tables), block.group(1)) == []
