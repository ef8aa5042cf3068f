"""Failure tags on trajectories built to have each one (and not the others), on a hand-built corridor.

    a0 - a1 - a2 - a3 - a4 - a5 - a6      (the reference path a0..a4, 2 m apart, goal a4)
          |         |
          b1        b3 - c3               (side rooms, 2 m off the corridor)
"""
from __future__ import annotations

import numpy as np
import pytest

from lana_explain.explain.episode import (AgentInfo, AttentionView, Attribution, Candidate, EpisodeInfo, ExplainedEpisode,
                                          Report, StepRecord)
from lana_explain.explain.failures import failure_tags, histogram, tag_steps, tag_trajectory
from lana_explain.world.graph import NavGraph

POS = {f"a{i}": (2.0 * i, 0.0, 0.0) for i in range(7)}
POS.update({"b1": (2.0, 2.0, 0.0), "b3": (6.0, 2.0, 0.0), "c3": (6.0, 4.0, 0.0)})
EDGES = [(f"a{i}", f"a{i + 1}") for i in range(6)] + [("a1", "b1"), ("a3", "b3"), ("b3", "c3")]
REF = ["a0", "a1", "a2", "a3", "a4"]


@pytest.fixture(scope="module")
def graph():
    return NavGraph("corridor", POS, EDGES)


def kinds(traj, graph, **kw):
    return sorted(t.kind for t in tag_trajectory(traj, REF, graph, **kw))


@pytest.mark.parametrize("traj, expected", [
    (REF, ["success"]),
    (["a0", "a1", "a2", "a3", "a4", "a5", "a6"], ["overshoot"]),          # passed the goal, stopped 4 m beyond
    (["a0", "a1"], ["early_stop"]),                                        # stopped on the route, 6 m short
    (["a0", "a1", "b1"], ["wrong_turn"]),                                  # left the route at step 1, 7.2 m away
    (["a0", "a1", "a2", "a3", "b3", "c3", "b3", "a3", "a4"], ["loop", "success"]),
])
def test_trajectory_tags(graph, traj, expected):
    assert kinds(traj, graph, stopped=True) == expected


def test_wrong_turn_names_the_step_and_the_reference_move(graph):
    (tag,) = tag_trajectory(["a0", "a1", "b1"], REF, graph, stopped=True)
    assert tag.kind == "wrong_turn" and tag.step == 1
    assert tag.evidence["chosen"] == "b1" and tag.evidence["reference_next"] == "a2"
    assert tag.evidence["off_route"] == pytest.approx(2.0)


def test_timeout_from_the_rollout_or_the_budget(graph):
    short = ["a0", "a1", "a2"]                                          # on the route, 4 m short, no STOP
    assert kinds(short, graph, stopped=False) == ["timeout"] == kinds(short, graph, max_actions=2)
    assert kinds(short, graph, stopped=True) == ["early_stop"]
    wander = ["a0", "a1", "b1", "a1", "b1"]
    assert "timeout" in kinds(wander, graph, stopped=False)
    assert "timeout" in kinds(wander, graph, max_actions=4)            # results file: 4 moves = the budget
    assert "timeout" not in kinds(wander, graph, max_actions=15)


def test_overshoot_evidence_and_early_stop_distances(graph):
    (t,) = tag_trajectory(["a0", "a1", "a2", "a3", "a4", "a5", "a6"], REF, graph, stopped=True)
    assert t.evidence["reached_at"] == 3 and t.evidence["nav_error"] == pytest.approx(4.0)   # a3 is 2 m from a4
    (t,) = tag_trajectory(["a0", "a1"], REF, graph, stopped=True)
    assert t.evidence["nav_error"] == pytest.approx(6.0) and t.evidence["nearest_reference_index"] == 1


def _episode(steps, words, success, regions, trajectory):
    info = EpisodeInfo(instr_id="1_0", scan="corridor", path=REF, heading=0.0, instruction=" ".join(words),
                       words=words, regions=regions)
    return ExplainedEpisode(episode=info, agent=AgentInfo("A", "mt"), steps=steps,
                            trajectory=[[v, 0.0, 0.0] for v in trajectory], stopped=True,
                            metrics={"success": float(success)})


def _step(t, vp, probs, report=None, attention=None):
    cands = [Candidate(f"n{k}", 0.0, 0.0, k, float(p), 0.0, 2.0) for k, p in enumerate(probs[:-1])]
    entropy = float(-sum(p * np.log(p) for p in probs if p > 0))
    s = sorted(probs, reverse=True)
    return StepRecord(t=t, viewpoint=vp, heading=0.0, elevation=0.0, region=None, candidates=cands,
                      stop_prob=float(probs[-1]), chosen=int(np.argmax(probs)), entropy=entropy, margin=s[0] - s[1],
                      on_reference=True, report=report, attention=attention or {})


def test_hesitation_on_a_flat_step_only():
    steps = [_step(0, "a0", [0.9, 0.05, 0.05]), _step(1, "a1", [0.45, 0.40, 0.15]), _step(2, "a2", [0.02, 0.98])]
    ep = _episode(steps, ["go"], True, {}, REF)
    (tag,) = tag_steps(ep)
    assert tag.kind == "hesitation" and tag.steps == [1]
    assert tag.evidence["uncertain"][0]["margin"] == pytest.approx(0.05)


def test_room_confusion_reads_where_the_word_attends():
    regions = {"a0": "bedroom", "a1": "hallway", "a2": "hallway", "a3": "storeroom", "a4": "storeroom"}
    words = ["walk", "into", "the", "bedroom"]
    att = np.zeros((4, 3), np.float32)
    att[:, 0] = 1.0                      # right: 'bedroom' attends to step 0 (a0 -> a1: bedroom, hallway)
    ok = Report("walk into the bedroom", words, np.zeros(4, np.float32), att, [0, 2])
    att2 = att.copy()
    att2[3] = [0, 0, 1.0]                # wrong: attends to step 2 (a2 -> a3: hallway, storeroom)
    bad = Report("walk into the bedroom", words, np.zeros(4, np.float32), att2, [0, 2])
    p = [1.0, 0.0]
    ep_ok = _episode([_step(2, "a2", p, ok)], ["go"], True, regions, REF)
    ep_bad = _episode([_step(2, "a2", p, bad)], ["go"], True, regions, REF)
    assert [t.kind for t in tag_steps(ep_ok)] == []
    (tag,) = tag_steps(ep_bad)
    assert tag.kind == "room_confusion" and tag.evidence["mentions"][0]["named"] == "bedroom"
    assert tag.evidence["mentions"][0]["true_regions"] == ["hallway", "storeroom"]


def _instruction_view(weights):
    w = np.asarray(weights, np.float32)
    a = np.broadcast_to(w, (1, 1, 38, len(w))).copy()      # 36 views, 1 candidate, STOP
    return {"instruction": AttentionView("instruction", a, ["layer", "head", "token", "word"])}


def test_landmark_neglect_only_when_failing_and_unattended():
    words = ["walk", "past", "the", "piano", "and", "stop"]
    looked = _instruction_view([0.05, 0.05, 0.05, 0.6, 0.05, 0.2])
    ignored = _instruction_view([0.3, 0.3, 0.2, 0.0, 0.1, 0.1])
    report = Report("walk and stop", ["walk", "and", "stop"], np.zeros(3, np.float32), np.ones((3, 1), np.float32), [0, 0])
    p = [0.05, 0.95]
    fail_ignored = _episode([_step(0, "a0", p, report, ignored)], words, False, {}, ["a0"])
    fail_looked = _episode([_step(0, "a0", p, report, looked)], words, False, {}, ["a0"])
    ok_ignored = _episode([_step(0, "a0", p, report, ignored)], words, True, {}, ["a0"])
    (tag,) = tag_steps(fail_ignored)
    assert tag.kind == "landmark_neglect" and tag.evidence["landmarks"][0]["word"] == "piano"
    assert tag_steps(fail_looked) == [] and tag_steps(ok_ignored) == []
    mentioned = Report("pass the piano", ["pass", "the", "piano"], np.zeros(3, np.float32), np.ones((3, 1), np.float32),
                       [0, 0])
    assert tag_steps(_episode([_step(0, "a0", p, mentioned, ignored)], words, False, {}, ["a0"])) == []


def test_landmark_neglect_knows_synonyms_and_entrance_is_no_room():
    """"hall" in the instruction is mentioned by a report's "hallway"; "entrance" names no room."""
    words = ["walk", "down", "the", "hall", "to", "the", "entrance"]
    ignored = _instruction_view([0.4, 0.3, 0.2, 0.0, 0.05, 0.05, 0.0])
    says = Report("walk down the hallway", ["walk", "down", "the", "hallway"], np.zeros(4, np.float32),
                  np.ones((4, 1), np.float32), [0, 0])
    silent = Report("walk", ["walk"], np.zeros(1, np.float32), np.ones((1, 1), np.float32), [0, 0])
    regions = {"a0": "hallway"}
    p = [0.05, 0.95]
    assert tag_steps(_episode([_step(0, "a0", p, says, ignored)], words, False, regions, ["a0"])) == []
    (tag,) = tag_steps(_episode([_step(0, "a0", p, silent, ignored)], words, False, regions, ["a0"]))
    assert [x["word"] for x in tag.evidence["landmarks"]] == ["hall"]


def test_wrong_turn_on_an_explained_episode_names_the_words_behind_it(graph):
    """At the wrong turn (step 1: a1 -> b1) the evidence names the words with the most D^r attention
    from the chosen token, or, where the step has a word attribution, the highest attributed ones."""
    words = ["walk", "down", "the", "hall", "then", "turn", "left"]
    steps = [_step(0, "a0", [0.9, 0.1]),
             _step(1, "a1", [0.2, 0.7, 0.1], attention=_instruction_view([0.05, 0.05, 0.0, 0.1, 0.1, 0.3, 0.4])),
             _step(2, "b1", [0.1, 0.9])]
    ep = _episode(steps, words, False, {}, ["a0", "a1", "b1"])
    tag = next(t for t in failure_tags(ep, graph) if t.kind == "wrong_turn")
    assert tag.step == 1 and [w["word"] for w in tag.evidence["words"]] == ["left", "turn", "hall"]
    assert tag.evidence["words_source"] == "attention" and "'left', 'turn', 'hall'" in tag.message
    steps[1].attributions["ig"] = Attribution("integrated_gradients", "words", 37, "→ n1", "<pad>",
                                              np.array([0.1, 2.0, -3.0, 0.5, 0.0, 0.2, 1.0], np.float32), words)
    tag = next(t for t in failure_tags(ep, graph) if t.kind == "wrong_turn")
    assert [w["word"] for w in tag.evidence["words"]] == ["down", "left", "hall"]       # signed: 'the' pushed away
    assert tag.evidence["words"][0]["score"] == pytest.approx(2.0) and tag.evidence["words_source"] == "integrated_gradients"
    assert tag_trajectory(ep.path, REF, graph, stopped=True)[0].evidence.keys() == {"viewpoint", "chosen", "reference_next",
                                                                                 "off_route"}   # a results file: no model


def test_histogram_counts_each_kind_once_per_episode(graph):
    tags = [tag_trajectory(t, REF, graph, stopped=True) for t in (REF, ["a0", "a1"], ["a0", "a1"])]
    h = histogram(tags)
    assert h["success"] == 1 and h["early_stop"] == 2 and h["wrong_turn"] == 0
