"""Diagnostics over a split (`lana_explain.diagnose`): word classes, the probes' right actions on a
constructed house, the generator's phenomenon labels against an independent reading of the text, the
aggregates against hand counts with stub agents, and the command end to end on a small sample."""
from __future__ import annotations

import json
import math
import random
import re
from types import SimpleNamespace

import numpy as np
import pytest
import torch

from lana_explain.agent.follow import FollowResult, FollowRollout, action_targets, instruction_tensors, teacher_actions
from lana_explain.data.episodes import Episode, SubInstruction
from lana_explain.data.vocab import Vocabulary, tokenize
from lana_explain.diagnose.ablations import follow_scores
from lana_explain.diagnose.cycle import cycle_consistency, walk_scores
from lana_explain.diagnose.probes import (STOP, arrival_heading, build_probes, cut_distributions,
                                          probe_targets)
from lana_explain.diagnose.skills import skill_success
from lana_explain.diagnose.token_classes import ablated_ids, class_pools, random_positions, word_classes
from lana_explain.world.graph import NavGraph
from lana_explain.world.scene import Scene, SceneObject
from lana_explain.world.world import World


# ------------------------------------------------------------------------------------ word classes
def test_word_classes_of_a_hand_read_instruction():
    words = tokenize("Walk past the dining room and turn left at the second door, then go up the stairs.")
    got = dict(zip(range(len(words)), word_classes(words)))
    expect = {0: None, 1: "stop_word", 2: "stop_word", 3: "landmark", 4: "landmark", 5: "stop_word", 6: None,
              7: "direction", 8: "stop_word", 9: "stop_word", 10: "number", 11: "landmark", 12: None,
              13: "stop_word", 14: None, 15: "direction", 16: "stop_word", 17: "landmark", 18: None}
    assert words[3:5] == ["dining", "room"] and words[10:12] == ["second", "door"]
    assert got == expect


def test_mask_replace_and_random_positions():
    vocab = Vocabulary(["turn", "left", "right", "around", "the", "sofa", "bed", ".", "and"])
    words = ["turn", "left", "and", "the", "sofa", "."]
    ids = vocab.encode(words)
    masked = ablated_ids(vocab, words, [1, 4], "mask")
    assert masked == [ids[0], vocab.pad_id, ids[2], ids[3], vocab.pad_id, ids[5]]
    pools = class_pools(vocab)
    assert sorted(pools["direction"]) == ["around", "left", "right"] and sorted(pools["landmark"]) == ["bed", "sofa"]
    for seed in range(20):
        rep = ablated_ids(vocab, words, [1, 4], "replace", random.Random(seed), pools["direction"])
        assert rep[4] != ids[4] and vocab.itos[rep[1]] in ("right", "around") and rep[:1] + rep[2:4] == ids[:1] + ids[2:4]
    for seed in range(20):
        pos = random_positions(words, 3, random.Random(seed))
        assert len(set(pos)) == 3 and 5 not in pos            # punctuation is never drawn
    with pytest.raises(ValueError, match="mask' or 'replace"):
        ablated_ids(vocab, words, [0], "drop")


# ---------------------------------------------------------------------- a constructed house: probes
def _plus_world() -> World:
    """c at the origin; w / e / s 2 m west / east / south, n 2 m north in the kitchen, u up 1 m of stairs
    (north-east); a piano 2.5 m east, two sofas (not unique) to the south-west."""
    pos = {"c": (0, 0, 0), "n": (0, 2, 0), "e": (2, 0, 0), "w": (-2, 0, 0), "s": (0, -2, 0), "u": (0.6, 1.2, 1.0)}
    graph = NavGraph("plus", pos, [("c", v) for v in "news"] + [("c", "u")])
    regions = {"c": "living room", "e": "living room", "w": "living room", "s": "living room", "u": "living room",
               "n": "kitchen"}
    scene = Scene("plus", objects=[SceneObject("o1", "piano", "r0", (2.5, 0.3, 0.5)),
                                   SceneObject("o2", "sofa", "r0", (-1.5, -1.0, 0.4)),
                                   SceneObject("o3", "sofa", "r0", (-1.0, -2.5, 0.4))])
    return World("plus-world", ["plus"], lambda s: graph, {}, region_loader=lambda s: regions,
                 scene_loader=lambda s: scene)


def test_probe_targets_facing_north():
    got = probe_targets(_plus_world(), "plus", "c", 0.0)
    assert got == {"turn_left": ("turn left.", ("w",)), "turn_right": ("turn right.", ("e",)),
                   "turn_around": ("turn around.", ("s",)), "stairs_up": ("go up the stairs.", ("u",)),
                   "stop": ("stop.", (STOP,)), "enter_room": ("go into the kitchen.", ("n",)),
                   "walk_to_object": ("walk to the piano.", ("e",))}


def test_probe_targets_turn_with_the_heading():
    """Facing east (R2R headings are clockwise from north), left is north and behind is west; u, at a
    bearing of atan2(0.6, 1.2) = 26.6 deg, is 63.4 deg to the left."""
    got = probe_targets(_plus_world(), "plus", "c", math.pi / 2)
    assert got["turn_left"][1] == ("n", "u") and got["turn_right"][1] == ("s",) and got["turn_around"][1] == ("w",)
    assert got["walk_to_object"][1] == ("e",)          # the piano is straight ahead now


def test_stairs_down_probe():
    """On a landing 1 m up: "lo" ahead and 1 m down, "fl" on the landing to the right; "up" 0.2 m higher
    is under the 0.25 m rise and no stairs."""
    pos = {"c": (0, 0, 1.0), "lo": (0, 2, 0.0), "fl": (2, 0, 1.0), "up": (-2, 0, 1.2)}
    graph = NavGraph("landing", pos, [("c", "lo"), ("c", "fl"), ("c", "up")])
    got = probe_targets(World("landing-world", ["landing"], lambda s: graph, {}), "landing", "c", 0.0)
    assert got["stairs_down"] == ("go down the stairs.", ("lo",)) and "stairs_up" not in got
    assert got["turn_right"][1] == ("fl",) and got["turn_left"][1] == ("up",)


def test_no_probe_where_every_candidate_is_right():
    """One neighbour straight ahead: no turn or stairs probe has a right candidate; a world without
    regions or a scene has no room or object probe. Only STOP is left."""
    pos = {"a": (0, 0, 0), "b": (0, 2, 0)}
    graph = NavGraph("two", pos, [("a", "b")])
    world = World("bare", ["two"], lambda s: graph, {})
    got = probe_targets(world, "two", "a", 0.0)
    assert set(got) == {"stop"}


def test_build_probes_at_inner_boundaries_only():
    world = _plus_world()
    e = Episode("7_0", 7, "plus", ["w", "c", "n"], math.pi / 2, "Walk east. Go north.",
                sub_instructions=[SubInstruction("Walk east.", 0, 1), SubInstruction("Go north.", 1, 2)])
    probes = build_probes(world, [e])
    assert {p.cut for p in probes} == {1}
    assert arrival_heading(world, "plus", e.path, e.heading, 1) == pytest.approx(math.pi / 2)
    by = {p.skill: p for p in probes}
    assert by["turn_left"].correct == ("n", "u") and by["turn_left"].instruction == "Walk east. Turn left."
    assert by["turn_left"].options == 6 and by["turn_left"].path == ("w", "c")
    ep = by["stop"].episode()
    assert ep.path == ["w", "c"] and ep.instruction == "Walk east. Stop." and ep.extra["probe"]["cut"] == 1


def test_cut_distributions_are_the_teacher_forced_step_probabilities(world, mt):
    """The distribution read at the cut equals the StepOutput probabilities of a teacher-forced rollout
    kept step by step (an independent path through FollowRollout)."""
    eps = [e for e in world.episodes("val_unseen")[:40] if len(e.path) >= 4][:3]
    cuts = [2, 1, 3]
    got = cut_distributions(mt, world, eps, cuts)

    def teacher(logits, rollout):
        return action_targets(rollout.current_observations, teacher_actions(world, rollout), logits.shape[-1] - 1)

    with torch.no_grad():
        ref = FollowRollout(mt.model, mt.vocab, world, eps, max_actions=6, policy=teacher).run()
    for r, cut, d in zip(ref, cuts, got):
        step = r.steps[cut]
        assert step.viewpoint == r.episode.path[cut]
        want = dict(zip(step.candidates + [STOP], step.probs.tolist()))
        assert d.keys() == want.keys()
        assert all(d[k] == pytest.approx(want[k], abs=1e-5) for k in want)
        assert sum(d.values()) == pytest.approx(1.0, abs=1e-5)


# ------------------------------------------------------------------------------ ablations' engine
def test_instruction_tokens_give_the_tokenised_instruction_rollout(world, mt):
    eps = world.episodes("val_unseen")[:6]
    cfg = mt.model.config
    tokens = instruction_tensors(mt.vocab, [e.instruction for e in eps], cfg.max_words, cfg.pad_id)
    with torch.no_grad():
        a = FollowRollout(mt.model, mt.vocab, world, eps, keep_steps=False).run()
        b = FollowRollout(mt.model, mt.vocab, world, eps, keep_steps=False, instruction_tokens=tokens).run()
        blind = FollowRollout(mt.model, mt.vocab, world, eps, keep_steps=False,
                              instruction_tokens=torch.where(tokens > 0, torch.ones_like(tokens), tokens)).run()
    assert [r.path for r in a] == [r.path for r in b]
    assert [r.path for r in a] != [r.path for r in blind]          # every word UNK: the routes change
    with pytest.raises(Exception, match="instruction_tokens must be"):
        FollowRollout(mt.model, mt.vocab, world, eps, instruction_tokens=tokens[:2])


def test_follow_scores_against_evaluate_and_instruction_use(world, mt):
    """SR per episode against `evaluate_follow`; the pooled teacher-forced accuracy against
    `instruction_use`'s real_accuracy (two other implementations)."""
    from lana_explain.agent.evaluate import evaluate_follow, instruction_use

    eps = world.episodes("val_unseen")[:12]
    got = follow_scores(mt, world, eps, [mt.vocab.encode(e.instruction) for e in eps], batch_size=5)
    agg, _ = evaluate_follow(mt, world, eps)
    assert got["success_rate"].mean() == pytest.approx(agg["success_rate"])
    assert got["spl"].mean() == pytest.approx(agg["spl"])
    use = instruction_use(mt, world, eps)
    assert got["tf_steps"][0].sum() / got["tf_steps"][1].sum() == pytest.approx(use["real_accuracy"])


# ----------------------------------------------------------------------------- phenomenon labels
_PATTERNS = {
    "until": r"\b(until|till)\b",
    "stairs": r"\b(stairs|staircase|stairway|flights?)\b",
    "ordinal": r"\b(first|second|third|fourth|fifth|last|next)( \w+)? (door|doorway|room)s?\b",
    "counting": r"\b(two|three|four|five)\b(?! flights)",
    "direction": r"\b(turn|bear|veer|angle|curve|swing|pivot|u-turn|spin|face the other way)\b"
                 r"|\b(take|make|hang) a (slight |sharp |hard )?(left|right)\b|\bgo (left|right)\b",
}


def test_generator_labels_agree_with_the_text(world):
    """Each label against a regular expression over the instruction: they disagree only where a rare typo
    broke the word the expression looks for ("util you reach")."""
    from lana_explain.world.toy2.world import toy2_phenomena

    eps = world.episodes("val_unseen")[::3]
    for kind, pattern in _PATTERNS.items():
        agree = sum((re.search(pattern, e.instruction.lower()) is not None) == (kind in toy2_phenomena(world, e)[0])
                    for e in eps)
        assert agree >= len(eps) - 3, kind
    counts = {k: sum(k in toy2_phenomena(world, e)[0] for e in eps) for k in ("stairs", "ordinal", "until")}
    assert all(v >= 10 for v in counts.values()), counts


def test_paired_descriptions_drop_the_phenomenon(world):
    from lana_explain.world.toy2.world import toy2_phenomena

    eps = world.episodes("val_unseen")[:200]
    for kind in ("direction", "landmark", "ordinal", "attribute"):
        have = [e for e in eps if kind in toy2_phenomena(world, e)[0]]
        assert len(have) >= 5, kind
        for e in have:
            tags, text = toy2_phenomena(world, e, without=kind)
            assert kind not in tags and text != e.instruction, (kind, e.instr_id)


def test_an_edited_instruction_has_no_labels(world):
    from lana_explain.errors import DataError
    from lana_explain.world.toy2.world import toy2_phenomena

    e = world.episodes("val_unseen")[0]
    with pytest.raises(DataError, match=f"episode {e.instr_id} .*not the toy generator's"):
        toy2_phenomena(world, Episode(**{**e.__dict__, "instruction": e.instruction + " Then dance."}))


# ------------------------------------------------------------------------- aggregates with stubs
class _StubFollower:
    """Reaches the goal exactly in the episodes `wins` names, stays at the start otherwise."""

    name = "stub"

    def __init__(self, wins):
        self.wins = wins

    def follow(self, world, episodes, batch_size=64, keep_steps=False):
        return [FollowResult(e, [[v, 0.0, 0.0] for v in (e.path if self.wins(e) else e.path[:1])]) for e in episodes]


def test_skill_success_by_hand(world):
    from lana_explain.world.toy2.world import toy2_phenomena

    eps = world.episodes("val_unseen")[:60]
    wins = lambda e: e.instr_id.endswith("_0")               # noqa: E731
    got = skill_success(_StubFollower(wins), world, eps)
    labels = {e.instr_id: toy2_phenomena(world, e)[0] for e in eps}
    for p, row in got["phenomena"].items():
        has = [e for e in eps if p in labels[e.instr_id]]
        lacks = [e for e in eps if p not in labels[e.instr_id]]
        assert row["with"]["episodes"] == len(has) and row["without"]["episodes"] == len(lacks)
        if has:
            assert row["with"]["success_rate"] == pytest.approx(sum(map(wins, has)) / len(has))
        if lacks:
            assert row["without"]["success_rate"] == pytest.approx(sum(map(wins, lacks)) / len(lacks))
    # the stub's success does not read the words: the paired difference is 0 for every pair
    for p in ("direction", "landmark"):
        assert got["phenomena"][p]["paired"]["diff"] == 0.0 and got["phenomena"][p]["paired"]["episodes"] > 0
    assert got["success_rate"] == pytest.approx(np.mean([wins(e) for e in eps]))


class _EchoSpeaker:
    """Describes a route by the human instruction of the episode given (only for reference routes)."""

    name = "echo"

    def describe(self, world, routes, batch_size=64):
        return [SimpleNamespace(text=r.instruction or "walk forward and stop.") for r in routes]


def test_cycle_consistency_of_an_echo_speaker_is_the_first_instruction_of_each_path(world, mt):
    eps = world.episodes("val_unseen")[:12]                      # 4 paths, 3 instructions each
    got = cycle_consistency({"LANA_mt": (mt, _EchoSpeaker())}, world, eps)
    first: dict = {}
    for e in eps:
        first.setdefault((e.scan, e.path_id), e)
    firsts = list(first.values())
    assert got["paths"] == 4 and got["episodes"] == 12
    want = walk_scores(mt, world, firsts)
    whole = got["agents"]["LANA_mt"]["whole_routes"]["followers"]["LANA_mt"]
    assert whole["success_rate"] == pytest.approx(want["success_rate"]) and whole["ndtw"] == pytest.approx(want["ndtw"])
    assert got["human_references"]["LANA_mt"]["routes"] == 12
    assert 0.0 <= whole["ndtw"] <= 1.0 and whole["success_rate_ci"][0] <= whole["success_rate"] <= whole["success_rate_ci"][1]


def test_probe_shift_by_hand(world, mt):
    """The skill's shift is the mean of p_after - p_before over its probes (recomputed from the list)."""
    from lana_explain.diagnose.probes import skill_probes

    eps = world.episodes("val_unseen")[:9]
    got = skill_probes(mt, world, eps)
    for skill, row in got["skills"].items():
        items = [p for p in got["list"] if p["skill"] == skill]
        assert row["probes"] == len(items)
        if items:
            assert row["shift"]["diff"] == pytest.approx(np.mean([p["p_after"] - p["p_before"] for p in items]))
            assert all(0.0 <= p["p_after"] <= 1.0 + 1e-6 for p in items)
    assert got["probes"] == len(got["list"]) > 0


# -------------------------------------------------------------------------------- the command
def test_diagnose_command_writes_resumes_and_fills_the_readme(tmp_path, capsys):
    from lana_explain.cli import main

    readme = tmp_path / "README.md"
    readme.write_text("top\n<!-- diagnostics-table:begin -->\nold\n<!-- diagnostics-table:end -->\nbottom\n")
    out = tmp_path / "d"
    args = ["diagnose", "--agent", "mt", "--sample", "2", "--out", str(out), "--readme", str(readme)]
    assert main(args) == 0
    data = json.loads((out / "diagnostics.json").read_text())
    assert list(data)[1:] == ["token_ablations", "skill_probes", "skill_success", "cycle_consistency"]
    assert set(data["skill_probes"]) == {"LANA_mt", "random-init"} and data["run"]["episodes"] == 2
    abl = data["token_ablations"]["LANA_mt"]["classes"]["direction"]
    assert {"mask", "replace", "control"} <= set(abl) and "vs_control" in abl["mask"]
    for section in ("token_ablations", "skill_probes", "skill_success", "cycle_consistency"):
        for ext in ("pdf", "svg", "png"):
            assert (out / f"diagnostics_{section}.{ext}").stat().st_size > 1000
    printed = capsys.readouterr().out
    text = readme.read_text()
    table = text.split("<!-- diagnostics-table:begin -->\n")[1].split("<!-- diagnostics-table:end -->")[0]
    assert table.strip() and table in printed and "old" not in text and text.endswith("bottom\n")
    parts = {p.name: p.read_bytes() for p in out.glob("part.*.json")}
    assert len(parts) == 5
    import lana_explain.diagnose.ablations as ablations

    def refuse(*a, **k):
        raise AssertionError("a finished part was computed again")

    orig, ablations.follow_scores = ablations.follow_scores, refuse
    try:
        assert main(args[:-2]) == 0                                    # resumed: every part reused
    finally:
        ablations.follow_scores = orig
    assert {p.name: p.read_bytes() for p in out.glob("part.*.json")} == parts


def test_fgr2r_chunk_views_become_sub_instructions_and_probes(tmp_path):
    """An FGR2R entry (sub-instructions as word lists in a literal string, 1-based view ranges) loads as
    0-based sub-instructions, and its inner boundary is where the probes cut."""
    from lana_explain.data.episodes import load_r2r_annotations
    from lana_explain.errors import DataError

    entry = {"scan": "plus", "path_id": 3, "path": ["w", "c", "n"], "heading": math.pi / 2,
             "instructions": ["Walk east then go north."],
             "new_instructions": "[[['walk', 'east'], ['then', 'go', 'north']]]", "chunk_view": [[[1, 2], [2, 3]]]}
    f = tmp_path / "FGR2R_val.json"
    f.write_text(json.dumps([entry]))
    (e,) = load_r2r_annotations(f)
    assert [(s.text, s.start, s.end) for s in e.sub_instructions] == [("walk east", 0, 1), ("then go north", 1, 2)]
    assert {p.cut for p in build_probes(_plus_world(), [e])} == {1}
    f.write_text(json.dumps([{**entry, "chunk_view": [[[1, 2], [2, 4]]]}]))
    with pytest.raises(DataError, match=r"entry 0 \(path_id 3\): field 'chunk_view'\[0\]\[1\] is viewpoints 2..4, "
                                        r"outside the path's 1..3"):
        load_r2r_annotations(f)
    f.write_text(json.dumps([{**entry, "new_instructions": "[[['walk']]]"}]))
    with pytest.raises(DataError, match="not an FGR2R alignment .*1 sub-instructions and 2 view ranges"):
        load_r2r_annotations(f)
