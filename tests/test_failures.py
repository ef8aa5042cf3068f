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
from lana_explain.explain.failures import (NEAR_MISS_DISTANCE, SUCCESS_DISTANCE, WRONG_TURN_TOLERANCE, decisive_steps,
                                          failure_tags, tag_results,
                                          histogram, hops_to_success, move_costs, tag_steps, tag_trajectory)
from lana_explain.agent.calibration import step_uncertainty
from lana_explain.world.graph import NavGraph

POS = {f"a{i}": (2.0 * i, 0.0, 0.0) for i in range(7)}
POS.update({"b1": (2.0, 2.0, 0.0), "b3": (6.0, 2.0, 0.0), "c3": (6.0, 4.0, 0.0), "s1": (3.0, 0.5, 0.0)})
EDGES = [(f"a{i}", f"a{i + 1}") for i in range(6)] + [("a1", "b1"), ("a3", "b3"), ("b3", "c3"), ("a1", "s1"),
                                                      ("s1", "a2")]
REF = ["a0", "a1", "a2", "a3", "a4"]
SIDESTEP = 2 * np.hypot(1.0, 0.5) - 2.0          # a1 -> s1 -> a2 against a1 -> a2: 0.236 m


@pytest.fixture(scope="module")
def graph():
    return NavGraph("corridor", POS, EDGES)


def kinds(traj, graph, **kw):
    return sorted(t.kind for t in tag_trajectory(traj, REF, graph, **kw))


@pytest.mark.parametrize("traj, expected", [
    (REF, ["success"]),
    (["a0", "a1", "a2", "a3", "a4", "a5", "a6"], ["near_miss", "overshoot"]),  # passed the goal, stopped 4 m beyond
    (["a0", "a1"], ["early_stop"]),                                        # stopped on the route, 6 m short
    (["a0", "a1", "b1"], ["off_reference", "wrong_turn"]),                 # into the side room at step 1: 8 m away
    (["a0", "a1", "s1", "a2"], ["early_stop", "near_miss", "off_reference"]),   # a 0.24 m sidestep, 4 m short
    (["a0", "a1", "a2", "a3", "b3", "c3", "b3", "a3", "a4"], ["loop", "success"]),
])
def test_trajectory_tags(graph, traj, expected):
    assert kinds(traj, graph, stopped=True) == expected


def test_move_costs_by_hand(graph):
    # a0 -> a1 -> s1 -> a2 -> a3 -> b3: on the way, the sidestep, on the way, then 2 m off for d 2 -> 4 m
    np.testing.assert_allclose(move_costs(["a0", "a1", "s1", "a2", "a3", "b3"], "a4", graph),
                               [0.0, SIDESTEP, 0.0, 0.0, 4.0], atol=1e-9)


def test_wrong_turn_is_the_costly_move_with_its_alternatives(graph):
    tags = tag_trajectory(["a0", "a1", "b1"], REF, graph, stopped=True)
    (tag,) = [t for t in tags if t.kind == "wrong_turn"]
    assert tag.step == 1 and tag.evidence["chosen"] == "b1" and tag.evidence["reference_next"] == "a2"
    assert tag.evidence["cost_m"] == pytest.approx(4.0)                  # 2 m there + 8 - 6 m to the goal
    assert tag.evidence["goal_distance_before"] == pytest.approx(6.0)
    assert tag.evidence["goal_distance_after"] == pytest.approx(8.0)
    assert tag.evidence["keeps_progress"] == ["a2", "s1"]               # a0 costs 4 m too, s1 0.24 m
    assert tag.evidence["winnable_after"] is True
    (off,) = [t for t in tags if t.kind == "off_reference"]
    assert off.step == 1 and off.evidence["off_route"] == pytest.approx(2.0)


def test_the_decisive_wrong_turn_is_the_last_from_a_winnable_step(graph):
    """Budget 5; success needs a3, a4 or a5 (within 3 m of a4): 2 moves from a1, 3 from b1. Into b1 at
    step 1 (recoverable), back, into b1 again at step 3: from b1 at step 4 one move is left, so the
    episode is lost there. Step 3 decided it, where a2 would have kept it winnable."""
    traj = ["a0", "a1", "b1", "a1", "b1", "a1"]
    tag = next(t for t in tag_trajectory(traj, REF, graph, stopped=False, max_actions=5) if t.kind == "wrong_turn")
    assert tag.step == 3 and tag.evidence["last_winnable_step"] == 3 and tag.evidence["winnable_after"] is False
    assert tag.evidence["keeps_winnable"] == ["a2"] and tag.evidence["keeps_progress"] == ["a2", "s1"]
    assert [m["step"] for m in tag.evidence["costly_moves"]] == [1, 3]
    # with budget for both detours the last costly move is still the decisive one, and the episode stays winnable
    tag = next(t for t in tag_trajectory(traj, REF, graph, stopped=True, max_actions=15) if t.kind == "wrong_turn")
    assert tag.step == 3 and tag.evidence["winnable_after"] is True and tag.evidence["last_winnable_step"] == 5
    assert hops_to_success(graph, "a4") == {"a3": 0, "a4": 0, "a5": 0, "a2": 1, "b3": 1, "a6": 1, "a1": 2, "s1": 2,
                                             "c3": 2, "a0": 3, "b1": 3}


@pytest.mark.parametrize("cost, tagged", [(0.0, False), (WRONG_TURN_TOLERANCE - 0.05, False),
                                          (WRONG_TURN_TOLERANCE + 0.05, True), (3.0, True)])
def test_a_detour_is_a_wrong_turn_only_beyond_the_tolerance(cost, tagged):
    """s -> d -> m with |sd| = |dm| and |sm| = 6: c = 2 |sd| - 6; the goal 4 m beyond m, never reached."""
    h = np.sqrt(((6.0 + cost) / 2) ** 2 - 9.0)
    g = NavGraph("detour", {"s": (0, 0, 0), "d": (3, h, 0), "m": (6, 0, 0), "g": (10, 0, 0)},
                 [("s", "d"), ("d", "m"), ("s", "m"), ("m", "g")])
    assert move_costs(["s", "d"], "g", g)[0] == pytest.approx(cost, abs=1e-9)
    tags = {t.kind: t for t in tag_trajectory(["s", "d", "m"], ["s", "m", "g"], g, stopped=True)}
    assert ("wrong_turn" in tags) is tagged and ("early_stop" in tags) is (not tagged)
    assert "off_reference" in tags                                      # d is off the reference either way
    if tagged:
        assert tags["wrong_turn"].step == 0 and tags["wrong_turn"].evidence["keeps_progress"] == ["m"]


@pytest.mark.parametrize("end, expected", [("x3", ["near_miss"]), ("x5", []), ("x4", ["near_miss"])])
def test_near_miss_radius_edges(end, expected):
    """On a line g - x3 - x4 - x5 - x7 (metres from g): 3.0 m is no success but a near miss; 5.0 m is not."""
    pos = {"g": (0, 0, 0), "x3": (3, 0, 0), "x4": (4, 0, 0), "x5": (5, 0, 0), "x7": (7, 0, 0)}
    line = NavGraph("line", pos, [("g", "x3"), ("x3", "x4"), ("x4", "x5"), ("x5", "x7")])
    path = {"x3": ["x7", "x5", "x4", "x3"], "x4": ["x7", "x5", "x4"], "x5": ["x7", "x5"]}[end]
    got = [t.kind for t in tag_trajectory(path, ["x7", "x5", "x4", "x3", "g"], line, stopped=True)]
    assert [k for k in got if k in ("near_miss", "success")] == expected
    assert NEAR_MISS_DISTANCE == 5.0 and SUCCESS_DISTANCE == 3.0


def test_near_miss_in_the_goal_room(graph):
    far = ["a0", "a1", "b1"]                                            # 8 m from the goal
    assert "near_miss" not in kinds(far, graph, stopped=True)
    (tag,) = [t for t in tag_trajectory(far, REF, graph, stopped=True, regions={"b1": "r1", "a4": "r1"})
              if t.kind == "near_miss"]
    assert tag.evidence["same_region"] is True and tag.evidence["nav_error"] == pytest.approx(8.0)
    assert "near_miss" not in kinds(far, graph, stopped=True, regions={"b1": "r1", "a4": "r2"})


def test_timeout_from_the_rollout_or_the_budget(graph):
    short = ["a0", "a1", "a2"]                                          # on the route, 4 m short, no STOP
    assert kinds(short, graph, stopped=False) == ["near_miss", "timeout"] == kinds(short, graph, max_actions=2)
    assert kinds(short, graph, stopped=True) == ["early_stop", "near_miss"]
    wander = ["a0", "a1", "b1", "a1", "b1"]
    assert "timeout" in kinds(wander, graph, stopped=False)
    assert "timeout" in kinds(wander, graph, max_actions=4)            # results file: 4 moves = the budget
    assert "timeout" not in kinds(wander, graph, max_actions=15)


def test_overshoot_evidence_and_early_stop_distances(graph):
    t = next(t for t in tag_trajectory(["a0", "a1", "a2", "a3", "a4", "a5", "a6"], REF, graph, stopped=True)
             if t.kind == "overshoot")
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


def test_hesitation_by_the_agents_own_thresholds_each_rule_at_its_edge():
    # step 1: H/log 3 of (.45, .40, .15) = 0.9060 and margin 0.05; step 0: H/log 3 = 0.3591, margin 0.85
    h1 = -(0.45 * np.log(0.45) + 0.40 * np.log(0.40) + 0.15 * np.log(0.15)) / np.log(3)
    assert step_uncertainty([0.45, 0.40, 0.15]) == (pytest.approx(h1), pytest.approx(0.05))
    assert step_uncertainty([1.0, 0.0, 0.0]) is None                    # one option with p > 0
    steps = [_step(0, "a0", [0.9, 0.05, 0.05]), _step(1, "a1", [0.45, 0.40, 0.15])]

    def hesitant(limits):
        ep = _episode(steps, ["go"], True, {}, REF)
        ep.agent.hesitation = limits
        return [t.steps for t in tag_steps(ep) if t.kind == "hesitation"]

    assert hesitant({"normalised_entropy": 0.99, "margin": 0.01}) == []            # unusual for this agent: none
    assert hesitant({"normalised_entropy": h1 - 1e-6, "margin": 0.01}) == [[1]]     # the entropy rule alone
    assert hesitant({"normalised_entropy": 0.99, "margin": 0.05 + 1e-9}) == [[1]]   # the margin rule alone
    assert hesitant({"normalised_entropy": 0.35, "margin": 0.01}) == [[0, 1]]
    assert hesitant(None) == [[1]]                                                  # fixed 0.8 / 0.1


def test_hesitation_thresholds_are_the_val_seen_tails_of_the_agents_own_steps():
    """20 two-option steps with margins 0, .05, ..., .95: the 5% quantile (linear) is 0.95 x 0.05."""
    from types import SimpleNamespace

    from lana_explain.agent.calibration import hesitation_thresholds

    margins = np.arange(20) * 0.05
    probs = [np.array([(1 + m) / 2, (1 - m) / 2]) for m in margins]
    forced = SimpleNamespace(probs=np.array([0.5, 0.5]), forced=True)          # budget stops are not decisions
    results = [SimpleNamespace(steps=[SimpleNamespace(probs=p, forced=False) for p in probs[:10]] + [forced]),
               SimpleNamespace(steps=[SimpleNamespace(probs=p, forced=False) for p in probs[10:]])]
    agent = SimpleNamespace(follow=lambda world, eps, progress=False: results)
    world = SimpleNamespace(name="w")
    got = hesitation_thresholds(agent, world, episodes=["e1", "e2"])
    assert got["margin"] == pytest.approx(0.95 * 0.05, abs=1e-4) and got["steps"] == 20 and got["episodes"] == 2
    h = [-(p * np.log(p)).sum() / np.log(2) for p in probs]
    assert got["normalised_entropy"] == pytest.approx(np.quantile(h, 0.95), abs=1e-4)
    assert got["normalised_entropy"] == pytest.approx(h[1] + 0.05 * (h[0] - h[1]), abs=1e-4)  # 19 x .95 = 18.05


def test_shipped_agents_carry_their_hesitation_thresholds(mt):
    from lana_explain.agent import load_agent

    for agent in (mt, load_agent("st-follower")):
        h = agent.metadata["hesitation"]
        assert h["split"] == "val_seen" and h["quantile"] == 0.05 and h["steps"] > 1000
        assert 0.3 < h["normalised_entropy"] < 1.0 and 0.0 <= h["margin"] < 0.3
        assert agent.identity()["hesitation"] == h


def test_forced_stop_flags_the_reports_that_claim_a_chosen_stop(graph):
    from lana_explain.metrics.claims import Claim

    words = ["walk", "down", "the", "hall", "and", "stop"]
    said = Report(" ".join(words), words, np.zeros(6, np.float32), np.zeros((6, 2), np.float32), [0, 1],
                  claims=[Claim("pass", [1, 4], "true"), Claim("stop", [5, 6], "true")])
    quiet = Report("walk down the hall", words[:4], np.zeros(4, np.float32), np.zeros((4, 2), np.float32), [0, 1],
                   claims=[Claim("pass", [1, 4], "true")])
    p = [0.6, 0.4]
    for report, severity, n_claims in ((said, "major", 1), (quiet, "minor", 0)):
        ep = _episode([_step(0, "a0", p), _step(1, "a1", p, report)], ["go"], False, {}, ["a0", "a1", "a2"])
        ep.stopped = False
        (tag,) = [t for t in tag_steps(ep) if t.kind == "forced_stop"]
        assert tag.steps == [2] and tag.severity == severity and len(tag.evidence["stop_claims"]) == n_claims
        ep.stopped = True
        assert not [t for t in tag_steps(ep) if t.kind == "forced_stop"]
    ep = _episode([_step(0, "a0", p, said), _step(1, "a1", p)], ["go"], False, {}, ["a0", "a1", "a2"])
    ep.stopped = False                                   # a stop said mid-route is not the ended route's claim
    (tag,) = [t for t in tag_steps(ep) if t.kind == "forced_stop"]
    assert tag.evidence["stop_claims"] == []


def test_room_confusion_is_a_room_claim_the_checker_finds_false(world):
    """On a toy house: "walk into the T" for the goal room's type T (not where the route starts) is true;
    for a type the route never visits it is false, and only that report is a room confusion."""
    from lana_explain.metrics.claims import check_words, scene_truth

    for e in world.episodes("val_unseen"):
        truth = scene_truth(world, e.scan)
        on_route = set().union(*(truth.types_at(v) for v in e.path))
        goal = sorted(truth.types_at(e.path[-1]) - truth.types_at(e.path[0]) - {"hallway", "corridor"})
        absent = sorted({"kitchen", "bathroom", "bedroom", "office", "laundry room"} - on_route)
        if goal and absent:
            break
    reports = {}
    for room in (goal[0], absent[0]):
        words = ["walk", "into", "the", *room.split()]
        claims = check_words(words, truth, e.path, e.heading, ended=True)
        reports[room] = Report(" ".join(words), words, np.zeros(len(words), np.float32),
                               np.zeros((len(words), 1), np.float32), [0, len(e.path) - 1], claims=claims)
    assert [c.verdict for c in reports[goal[0]].claims if c.kind == "enter"] == ["true"]
    assert [c.verdict for c in reports[absent[0]].claims if c.kind == "enter"] == ["false"]

    def tags(report):
        ep = _episode([_step(0, e.path[0], [1.0, 0.0], report)], ["go"], True, {}, e.path)
        return [t for t in tag_steps(ep) if t.kind == "room_confusion"]

    assert tags(reports[goal[0]]) == []
    (tag,) = tags(reports[absent[0]])
    assert tag.steps == [0] and tag.evidence["mentions"][0]["room"] == absent[0]
    assert tag.evidence["mentions"][0]["words"] == [1, 3 + len(absent[0].split())]       # "into the X"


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
    plain = next(t for t in tag_trajectory(ep.path, REF, graph, stopped=True) if t.kind == "wrong_turn")
    assert "words" not in plain.evidence and "words_source" not in plain.evidence       # a results file: no model


def test_histogram_counts_each_kind_once_per_episode(graph):
    tags = [tag_trajectory(t, REF, graph, stopped=True) for t in (REF, ["a0", "a1"], ["a0", "a1"])]
    h = histogram(tags)
    assert h["success"] == 1 and h["early_stop"] == 2 and h["wrong_turn"] == 0


def _costs_on(graph, path, goal):
    """(k, w, cost) of every move from path[k] to a neighbour w off the path."""
    return [(k, w, move_costs([path[k], w], goal, graph)[0]) for k in range(len(path) - 1)
            for w in graph.neighbors(path[k]) if w not in path]


@pytest.mark.parametrize("source", ["toy", "r2r"])
def test_wrong_turns_on_real_graphs_are_the_costly_moves_only(source, world, request):
    """On toy houses and real R2R (Matterport3D) graphs: a sidestep that costs at most the tolerance,
    then the shortest way on, is no wrong turn (a success); one costly move, then a stop there, is the
    wrong turn at its step, whatever the reference path does after it."""
    w = world if source == "toy" else request.getfixturevalue("r2r")
    sidesteps = costly = 0
    for e in w.episodes("val_unseen")[:200]:
        graph, goal = w.graph(e.scan), e.path[-1]
        for k, v, cost in _costs_on(graph, e.path, goal):
            if graph.distance(e.path[k], goal) < SUCCESS_DISTANCE:
                continue
            if cost <= WRONG_TURN_TOLERANCE and sidesteps < 5:
                traj = e.path[:k + 1] + [v] + graph.shortest_path(v, goal)[1:]
                got = {t.kind for t in tag_trajectory(traj, e.path, graph, stopped=True)}
                assert "wrong_turn" not in got and "success" in got, (e.instr_id, k, v, cost)
                sidesteps += 1
            elif cost > WRONG_TURN_TOLERANCE + 0.5 and costly < 5:
                traj = e.path[:k + 1] + [v]
                tags = {t.kind: t for t in tag_trajectory(traj, e.path, graph, stopped=True)}
                if graph.distance(v, goal) < SUCCESS_DISTANCE:
                    continue
                assert tags["wrong_turn"].step == k and tags["wrong_turn"].evidence["cost_m"] == \
                    pytest.approx(cost, abs=1e-3), (e.instr_id, k, v)
                assert e.path[k + 1] in tags["wrong_turn"].evidence["keeps_progress"]
                costly += 1
        if sidesteps >= 5 and costly >= 5:
            break
    assert costly == 5 and sidesteps >= 1


def test_loop_names_every_revisit_and_its_first_visit(graph):
    traj = ["a0", "a1", "b1", "a1", "a2", "a1", "b1"]
    (loop,) = [t for t in tag_trajectory(traj, REF, graph, stopped=True) if t.kind == "loop"]
    assert loop.steps == [3, 5, 6] and loop.severity == "major"
    assert loop.evidence["revisits"] == [{"step": 3, "viewpoint": "a1", "first_visit": 1},
                                         {"step": 5, "viewpoint": "a1", "first_visit": 1},
                                         {"step": 6, "viewpoint": "b1", "first_visit": 2}]
    assert "revisits a1 (first seen at step 1) at step 3 and 2 more" == loop.message
    ok = [t for t in tag_trajectory(["a0", "a1", "a0", "a1", "a2", "a3", "a4"], REF, graph, stopped=True)
          if t.kind == "loop"]
    assert ok[0].severity == "minor" and ok[0].steps == [2, 3]               # a success's loop is minor


# ------------------------------------------------------------------ every rule's full output, worked by hand
# The corridor plus three viewpoints whose distances are not round, so that rounding is seen:
#     d4 (9, 1) between a4 and a5 (|a4 d4| = sqrt 2 = 1.41421 m: within 3 m of the goal a4),
#     f5 (11, 1) off a5 (d(f5, a4) = 2 + sqrt 2 = 3.41421 m), x4 (8, 3) off a4 (exactly 3 m: no success).
# d(., a4): a0 8, a1 6, a2 4, a3 2, a5 2, a6 4, b1 8, b3 4, c3 6, s1 4 + sqrt 1.25 = 5.11803, d4 1.41421,
# f5 3.41421, x4 3.
POS2 = {**POS, "d4": (9.0, 1.0, 0.0), "f5": (11.0, 1.0, 0.0), "x4": (8.0, 3.0, 0.0)}
EDGES2 = EDGES + [("a4", "d4"), ("d4", "a5"), ("a5", "f5"), ("a4", "x4")]


@pytest.fixture(scope="module")
def g2():
    return NavGraph("corridor2", POS2, EDGES2)


def plain(tags):
    return [{"kind": t.kind, "steps": t.steps, "severity": t.severity, "message": t.message, "evidence": t.evidence}
            for t in tags]


def test_hops_to_success_leaves_out_a_viewpoint_exactly_at_the_radius(g2):
    # within 3 m: a3 (2), a4, a5 (2), d4 (1.414); x4 at exactly 3.0 m is one move out, as a2, b3, a6, f5
    assert hops_to_success(g2, "a4") == {"a3": 0, "a4": 0, "a5": 0, "d4": 0, "a2": 1, "b3": 1, "x4": 1, "a6": 1,
                                          "f5": 1, "a1": 2, "s1": 2, "c3": 2, "a0": 3, "b1": 3}


def test_success_in_full_with_a_distance_that_rounds(g2):
    assert plain(tag_trajectory(["a0", "a1", "a2", "a3", "a4", "d4"], REF, g2, stopped=True)) == [
        {"kind": "success", "steps": [5], "severity": "info", "message": "stopped 1.41 m from the goal",
         "evidence": {"nav_error": 1.414}}]


def test_ending_exactly_at_the_success_radius_is_an_overshoot_and_a_near_miss(g2):
    """x4 is 3.0 m from the goal: d < 3 fails, so the passed a3 (2 m) is the overshoot's step."""
    assert plain(tag_trajectory(["a0", "a1", "a2", "a3", "a4", "x4"], REF, g2, stopped=True)) == [
        {"kind": "overshoot", "steps": [3], "severity": "major",
         "message": "within 2.00 m of the goal at step 3, stopped 3.00 m away",
         "evidence": {"closest": 0.0, "nav_error": 3.0, "reached_at": 3}},
        {"kind": "near_miss", "steps": [5], "severity": "minor", "message": "ended 3.00 m from the goal",
         "evidence": {"nav_error": 3.0, "short_by": 0.0, "same_region": False}}]


def test_overshoot_and_near_miss_in_full_and_in_the_goals_room(g2):
    traj = ["a0", "a1", "a2", "a3", "a4", "a5", "f5"]          # f5: 3.41421 m from a4
    overshoot = {"kind": "overshoot", "steps": [3], "severity": "major",
                 "message": "within 2.00 m of the goal at step 3, stopped 3.41 m away",
                 "evidence": {"closest": 0.0, "nav_error": 3.414, "reached_at": 3}}
    assert plain(tag_trajectory(traj, REF, g2, stopped=True)) == [overshoot, {
        "kind": "near_miss", "steps": [6], "severity": "minor", "message": "ended 3.41 m from the goal",
        "evidence": {"nav_error": 3.414, "short_by": 0.414, "same_region": False}}]
    # f5's room as a name, the goal's as the list of rooms a doorway stands in
    got = plain(tag_trajectory(traj, REF, g2, stopped=True, regions={"f5": "hall", "a4": ["kitchen", "hall"]}))
    assert got[1] == {"kind": "near_miss", "steps": [6], "severity": "minor",
                      "message": "ended 3.41 m from the goal, in its room (hall)",
                      "evidence": {"nav_error": 3.414, "short_by": 0.414, "same_region": True}}


def test_a_far_stop_in_the_goals_room_is_a_near_miss_by_the_room_alone(g2):
    got = plain(tag_trajectory(["a0", "a1", "b1"], REF, g2, stopped=True, regions={"b1": ["bedroom"], "a4": "bedroom"}))
    (near,) = [t for t in got if t["kind"] == "near_miss"]
    assert near == {"kind": "near_miss", "steps": [2], "severity": "minor",
                    "message": "ended 8.00 m from the goal, in its room (bedroom)",
                    "evidence": {"nav_error": 8.0, "short_by": 5.0, "same_region": True}}


def test_wrong_turn_and_off_reference_in_full(g2):
    """a0 a1 a2 then off to s1: c = |a2 s1| + d(s1) - d(a2) = 1.11803 + 5.11803 - 4 = 2.23607 > 1 m. From a2 the
    other moves cost a1: 2 + 6 - 4 = 4, a3: 2 + 2 - 4 = 0; with 12 moves left both keep it winnable (h 2, 0).
    s1 is 1.11803 m from a1 and a2, its nearest reference viewpoints."""
    assert plain(tag_trajectory(["a0", "a1", "a2", "s1"], REF, g2, stopped=True)) == [
        {"kind": "wrong_turn", "steps": [2], "severity": "major",
         "message": "step 2: the move a2 -> s1 cost 2.24 m of progress (goal 4.00 -> 5.12 m); a3 kept it",
         "evidence": {"viewpoint": "a2", "chosen": "s1", "cost_m": 2.236, "goal_distance_before": 4.0,
                      "goal_distance_after": 5.118, "winnable_after": True, "last_winnable_step": 3,
                      "keeps_progress": ["a3"], "keeps_winnable": ["a1", "a3"],
                      "costly_moves": [{"step": 2, "cost_m": 2.236}], "reference_next": "a3"}},
        {"kind": "off_reference", "steps": [2], "severity": "minor",
         "message": "step 2: moved to s1 off the reference path (the path goes to a3)",
         "evidence": {"viewpoint": "a2", "chosen": "s1", "reference_next": "a3", "off_route": 1.118}}]


def test_a_lost_wrong_turn_says_so_and_without_a_winnable_step_the_costliest_decides(g2):
    """Budget 3 from a0 (3 moves from success): a0 -> a1 -> b1 leaves b1 (3 moves out) with 1 move: lost.
    a0 was winnable (3 <= 3), a1 (2 <= 2) too, b1 not (3 > 1): the move at step 1 decided it."""
    (tag,) = [t for t in plain(tag_trajectory(["a0", "a1", "b1", "a1"], REF, g2, stopped=False, max_actions=3))
              if t["kind"] == "wrong_turn"]
    assert tag["message"] == ("step 1: the move a1 -> b1 cost 4.00 m of progress (goal 6.00 -> 8.00 m); "
                              "the episode could not be won after it; a2, s1 kept it")
    assert tag["evidence"]["winnable_after"] is False and tag["evidence"]["last_winnable_step"] == 1
    assert tag["evidence"]["keeps_winnable"] == ["a2"]          # a0 (h 3), s1 (h 2) need more than the 1 move left
    assert tag["evidence"]["costly_moves"] == [{"step": 1, "cost_m": 4.0}]
    # budget 2: a0 needs 3 moves, so no step is winnable; the costlier of b1 -> a1 (c = 2 + 6 - 8 = 0) and
    # a1 -> b1 (4) ... only a1 -> b1 costs: the costliest costly move, step 1, with no winnable step at all
    (tag,) = [t for t in plain(tag_trajectory(["a0", "a1", "b1", "a1", "b1"], REF, g2, stopped=False, max_actions=2))
              if t["kind"] == "wrong_turn"]
    assert tag["evidence"]["last_winnable_step"] is None and tag["evidence"]["keeps_winnable"] == []
    assert [m["step"] for m in tag["evidence"]["costly_moves"]] == [1, 3] and tag["steps"] == [1]


def test_the_costliest_move_decides_when_none_was_made_while_winnable():
    """The line s(0) - m(5) - t(8) - g(10) with spurs p off s (1.5 m: c = 3) and q off m (2.5 m: c = 5).
    Within 3 m of g: t, g; h(m) = 1, h(s) = h(q) = 2, h(p) = 3. The walk s p s m q makes costly moves at
    steps 0 (3 m) and 3 (5 m). Step k is winnable when h(p_k) <= B - k."""
    pos = {"s": (0, 0, 0), "p": (0, 1.5, 0), "m": (5, 0, 0), "q": (5, 2.5, 0), "t": (8, 0, 0), "g": (10, 0, 0)}
    g = NavGraph("spurs", pos, [("s", "p"), ("s", "m"), ("m", "q"), ("m", "t"), ("t", "g")])
    walk, ref = ["s", "p", "s", "m", "q"], ["s", "m", "t", "g"]
    assert move_costs(walk, "g", g) == pytest.approx([3.0, 0.0, 0.0, 5.0])

    def wrong(budget):
        (tag,) = [t for t in tag_trajectory(walk, ref, g, stopped=False, max_actions=budget) if t.kind == "wrong_turn"]
        return tag.step, tag.evidence["last_winnable_step"], tag.evidence["cost_m"]

    assert wrong(1) == (3, None, 5.0)     # s at k = 0 needs 2 > 1: no step winnable, the costliest move decides
    assert wrong(3) == (0, 0, 3.0)        # k = 0: 2 <= 3, k = 1: 3 > 2, ..., m at k = 3: 1 > 0: the last from a winnable step
    assert wrong(4) == (3, 3, 5.0)        # m at k = 3: 1 <= 1, q at k = 4: 2 > 0


def test_early_stop_in_full(g2):
    """a0 -> a1 -> s1 (the 0.236 m sidestep) and STOP: no costly move; 5.118 m from the goal, 1.118 m from
    reference viewpoints 1 and 2 (the first is named)."""
    assert plain(tag_trajectory(["a0", "a1", "s1"], REF, g2, stopped=True)) == [
        {"kind": "early_stop", "steps": [2], "severity": "major",
         "message": "stopped 5.12 m from the goal with every move on a shortest way to it; "
                    "1.12 m from reference viewpoint 1 of 4",
         "evidence": {"nav_error": 5.118, "nearest_reference_index": 1, "distance_to_route": 1.118}},
        {"kind": "off_reference", "steps": [1], "severity": "minor",
         "message": "step 1: moved to s1 off the reference path (the path goes to a2)",
         "evidence": {"viewpoint": "a1", "chosen": "s1", "reference_next": "a2", "off_route": 1.118}}]


def test_timeout_in_full_from_the_rollout_and_from_the_default_budget(g2):
    assert plain(tag_trajectory(["a0", "a1", "s1"], REF, g2, stopped=False))[0] == {
        "kind": "timeout", "steps": [2], "severity": "major", "message": "no STOP within 15 actions",
        "evidence": {"actions": 2, "nav_error": 5.118}}
    back_and_forth = ["a0", "a1"] * 8                               # 15 moves: the default budget, no STOP known
    assert "timeout" in kinds(back_and_forth, g2) and "timeout" not in kinds(back_and_forth[:-1], g2)
    assert plain(tag_trajectory(back_and_forth, REF, g2))[0]["message"] == "no STOP within 15 actions"


def test_reference_next_after_the_references_last_viewpoint_is_none():
    """Where the agent stands on the reference's last viewpoint the reference goes nowhere (the goal, so no
    tag reaches it; the helper says None rather than failing), and off the reference it has no next either."""
    from lana_explain.explain.failures import _reference_next

    assert _reference_next(["a2", "a1"], "a1", 1) is None and _reference_next(["a2", "a1"], "a1", 0) is None
    assert _reference_next(["a2", "a1"], "b1", 1) is None and _reference_next(["a2", "a1"], "a2", 5) == "a1"


def test_reference_next_takes_the_visit_nearest_in_time(g2):
    """A reference to a6 that passes a1 twice (a0 a1 s1 a1 a2 ... a6): the agent leaving a1 for b1 at step 3 is
    at the reference's second visit (next a2); at step 1 at its first (next s1)."""
    ref = ["a0", "a1", "s1", "a1", "a2", "a3", "a4", "a5", "a6"]

    def next_of(traj):
        (off,) = [t for t in tag_trajectory(traj, ref, g2, stopped=True) if t.kind == "off_reference"]
        return off.step, off.evidence["reference_next"]

    assert next_of(["a0", "a1", "s1", "a1", "b1"]) == (3, "a2")
    assert next_of(["a0", "a1", "b1"]) == (1, "s1")


@pytest.mark.parametrize("traj, message", [
    (["a0", "a1", "a0"], "revisits a0 (first seen at step 0) at step 2"),
    (["a0", "a1", "a0", "a1"], "revisits a0 (first seen at step 0) at step 2 and 1 more"),
    (["a0", "a1", "b1", "a1", "b1"], "revisits a1 (first seen at step 1) at step 3 and 1 more"),
])
def test_loop_message_counts_the_other_revisits(g2, traj, message):
    (loop,) = [t for t in tag_trajectory(traj, REF, g2, stopped=True) if t.kind == "loop"]
    assert loop.message == message and loop.severity == "major"


def test_tags_of_a_results_file_and_their_histogram(g2):
    """tag_results: any agent's R2R results file, validated, tagged per instr_id; the model's tags are None."""
    from lana_explain.data.episodes import Episode

    eps = [Episode("1_0", 1, "corridor2", REF, 0.0, "walk to a4"), Episode("2_0", 2, "corridor2", REF, 0.0, "walk"),
           Episode("3_0", 3, "corridor2", ["a0", "a1", "b1"], 0.0, "walk into b1")]
    results = [{"instr_id": "1_0", "trajectory": [[v, 0.0, 0.0] for v in REF]},
               {"instr_id": "2_0", "trajectory": [[v, 0.0, 0.0] for v in ["a0", "a1", "s1"]]},
               {"instr_id": "3_0", "trajectory": [[v, 0.0, 0.0] for v in ["a0", "a1", "a2", "a3", "b3"]]}]
    got = tag_results(results, eps, {"corridor2": g2}, rooms_for_scan=lambda scan: {"b3": "r", "b1": "r"})
    assert got["episodes"]["1_0"] == [{"kind": "success", "step": 4, "steps": [4], "severity": "info",
                                        "message": "stopped 0.00 m from the goal", "evidence": {"nav_error": 0.0}}]
    assert [t["kind"] for t in got["episodes"]["2_0"]] == ["early_stop", "off_reference"]
    # 3_0: goal b1, passed at a1 (2 m: step 1, the overshoot); b3 is d(b3, b1) = 2 + 2 + 2 + 2 = 8 m away but in
    # b1's room r: a near miss by the room; nothing is tagged after step 1, where the goal was first in reach
    assert [t["kind"] for t in got["episodes"]["3_0"]] == ["overshoot", "near_miss"]
    assert got["episodes"]["3_0"][1]["evidence"] == {"nav_error": 8.0, "short_by": 5.0, "same_region": True}
    h = got["histogram"]
    assert h["success"] == 1 and h["early_stop"] == 1 and h["near_miss"] == 1 and h["off_reference"] == 1
    assert h["overshoot"] == 1 and h["wrong_turn"] == 0 and h["loop"] == 0
    assert h["timeout"] == 0 and all(h[k] is None for k in ("forced_stop", "hesitation", "room_confusion",
                                                            "landmark_neglect"))
    # a graph function instead of a mapping; 15 moves with the default budget is a timeout
    loop = ["a0", "a1"] * 8
    got = tag_results([{"instr_id": "1_0", "trajectory": [[v, 0.0, 0.0] for v in loop]}], eps[:1], lambda scan: g2)
    assert "timeout" in [t["kind"] for t in got["episodes"]["1_0"]]
    from lana_explain.errors import LanaExplainError as LanaError

    with pytest.raises(LanaError, match="4_0"):
        tag_results([{"instr_id": "4_0", "trajectory": [["a0", 0.0, 0.0]]}], eps, {"corridor2": g2})
    with pytest.raises(LanaError):                                 # a jump between unconnected viewpoints
        tag_results([{"instr_id": "1_0", "trajectory": [["a0", 0, 0], ["a4", 0, 0]]}], eps[:1], {"corridor2": g2})
    with pytest.raises(LanaError, match="2_0"):                    # every episode must be answered when asked
        tag_results(results[:1], eps[:2], {"corridor2": g2}, allow_missing=False)


def test_histogram_of_plain_tag_dicts():
    assert histogram([[{"kind": "loop"}, {"kind": "loop"}], [{"kind": "loop"}, {"kind": "timeout"}], []]) == \
        {**{k: 0 for k in ("success", "overshoot", "near_miss", "early_stop", "wrong_turn", "off_reference",
                           "forced_stop", "hesitation", "room_confusion", "landmark_neglect")}, "loop": 2, "timeout": 1}


# ------------------------------------------------------------------ step-level rules through each branch
def _calibrated(limits):
    ep = _episode([_step(0, "a0", [0.5, 0.5]), _step(1, "a1", [0.75, 0.25]), _step(2, "a2", [0.61235, 0.38765]),
                   _step(3, "a3", [1.0, 0.0])], ["go"], True, {}, REF)
    ep.agent.hesitation = limits
    return [t for t in tag_steps(ep) if t.kind == "hesitation"]


def test_hesitation_at_each_thresholds_exact_edge():
    """Step 0 (.5, .5): H / log 2 = 1 exactly, margin 0; step 1 (.75, .25): H / log 2 = 0.81128, margin 0.5
    exactly; step 2 (.61235, .38765): 0.96327, margin 0.2247; step 3 has one option with p > 0: never."""
    assert [t.steps for t in _calibrated({"normalised_entropy": 1.0, "margin": -1.0})] == [[0]]     # H = limit
    assert [t.steps for t in _calibrated({"normalised_entropy": 2.0, "margin": 0.5})] == [[0, 1, 2]]  # margin = limit
    assert [t.steps for t in _calibrated({"normalised_entropy": 2.0, "margin": 0.2})] == [[0]]
    assert _calibrated({"normalised_entropy": 1.0 + 1e-9, "margin": -1.0}) == []


def test_hesitation_in_full_with_the_agents_own_thresholds():
    (tag,) = _calibrated({"normalised_entropy": 0.9, "margin": 0.3, "split": "train", "quantile": 0.1})
    assert (tag.steps, tag.severity) == ([0, 2], "minor")
    assert tag.message == "uncertain at step(s) 0, 2 (beyond the agent's train 0.1 quantiles)"
    assert tag.evidence == {"uncertain": [{"step": 0, "normalised_entropy": 1.0, "margin": 0.0},
                                          {"step": 2, "normalised_entropy": 0.963, "margin": 0.225}],
                            "thresholds": {"normalised_entropy": 0.9, "margin": 0.3,
                                           "source": "the agent's train 0.1 quantiles"}}
    (tag,) = _calibrated({"normalised_entropy": 0.8, "margin": 0.0})          # no split, no quantile recorded
    assert tag.steps == [0, 1, 2] and tag.evidence["uncertain"][1] == {"step": 1, "normalised_entropy": 0.811,
                                                                        "margin": 0.5}
    assert tag.evidence["thresholds"]["source"] == "the agent's val_seen 0.05 quantiles"
    (tag,) = _calibrated({"margin": 0.3})                                     # incomplete: the fixed 0.8 / 0.1
    assert tag.steps == [0, 1, 2] and tag.evidence["thresholds"] == {"normalised_entropy": 0.8, "margin": 0.1,
                                                                      "source": "the fixed thresholds"}
    assert tag.message == "uncertain at step(s) 0, 1, 2 (beyond the fixed thresholds)"


def _claims_report(text, claims):
    words = text.split()
    return Report(text, words, np.zeros(len(words), np.float32), np.zeros((len(words), 1), np.float32), [0, 1],
                  claims=claims)


def test_room_confusion_in_full_from_the_step_and_final_reports():
    from lana_explain.metrics.claims import Claim

    into = _claims_report("walk into the kitchen", [Claim("enter", [1, 4], "false", {"room": "kitchen",
                                                                                     "reason": "never entered"})])
    past = _claims_report("walk past the bedroom", [Claim("pass", [1, 4], "false", {"room": "bedroom"}),
                                                    Claim("stop", [0, 1], "false")])
    plain_false = _claims_report("go in", [Claim("inside", [0, 2], "false")])
    right = _claims_report("walk into the hall", [Claim("enter", [1, 4], "true", {"room": "hall"})])
    p = [0.6, 0.4]
    ep = _episode([_step(0, "a0", p, right), _step(1, "a1", p, into), _step(2, "a2", p)], ["go"], False, {},
                  ["a0", "a1", "a2"])
    ep.final_report = past                                   # the final report counts at the last step, 2
    (tag,) = [t for t in tag_steps(ep) if t.kind == "room_confusion"]
    assert (tag.steps, tag.severity) == ([1, 2], "major")
    assert tag.message == "step 1: the report's enter claim about a kitchen is false (never entered)"
    assert tag.evidence["mentions"] == [
        {"step": 1, "words": [1, 4], "kind": "enter", "report": "walk into the kitchen", "room": "kitchen",
         "reason": "never entered"},
        {"step": 2, "words": [1, 4], "kind": "pass", "report": "walk past the bedroom", "room": "bedroom"}]
    ep.metrics["success"] = 1.0
    ep.final_report = None
    ep.steps[1].report = past
    (tag,) = [t for t in tag_steps(ep) if t.kind == "room_confusion"]
    assert (tag.steps, tag.severity) == ([1], "minor")
    assert tag.message == "step 1: the report's pass claim about a bedroom is false"
    ep.steps[1].report = plain_false                        # no room in the evidence
    (tag,) = [t for t in tag_steps(ep) if t.kind == "room_confusion"]
    assert tag.message == "step 1: the report's inside claim about a room is false"


def test_forced_stop_in_full_names_the_first_stop_claim():
    from lana_explain.metrics.claims import Claim

    said = _claims_report("and stop", [Claim("stop", [1, 2], "true")])
    near = _claims_report("stop near the sofa", [Claim("stop_near", [0, 4], "true")])
    p = [0.6, 0.4]
    ep = _episode([_step(0, "a0", p), _step(1, "a1", p, said)], ["go"], False, {}, ["a0", "a1", "a2"])
    ep.stopped = False
    ep.final_report = near                                   # the last step's report and the final one
    (tag,) = [t for t in tag_steps(ep) if t.kind == "forced_stop"]
    assert (tag.steps, tag.severity) == ([2], "major")
    assert tag.message == "the action budget ended the episode after 2 moves; the report says it stopped ('and stop')"
    assert tag.evidence == {"stop_claims": [{"step": 1, "kind": "stop", "words": [1, 2], "report": "and stop"},
                                            {"step": 1, "kind": "stop_near", "words": [0, 4],
                                             "report": "stop near the sofa"}]}
    ep.steps[1].report, ep.final_report = None, None
    (tag,) = [t for t in tag_steps(ep) if t.kind == "forced_stop"]
    assert tag.message == "the action budget ended the episode after 2 moves" and tag.severity == "minor"


FILLER = ["go", "up", "the", "piano", "then", "walk", "and", "wait", "a", "bit"]       # 10 words: uniform share 0.1


def _scored(*score_rows, words=FILLER, report=None, final=None, success=False):
    steps = []
    for t, row in enumerate(score_rows):
        s = _step(t, f"a{t}", [0.05, 0.95], report)
        if row is not None:
            s.attributions["ig"] = Attribution("integrated_gradients", "words", 37, "→ n1", "<pad>",
                                               np.asarray(row, np.float32), words)
        steps.append(s)
    ep = _episode(steps, words, success, {}, [f"a{t}" for t in range(len(score_rows))])
    ep.final_report = final
    return [t for t in tag_steps(ep) if t.kind == "landmark_neglect"]


def test_landmark_neglect_at_the_top3_and_twice_uniform_edges():
    """'piano' (word 3) fourth by its score in every case. Scores 5 5 5 4 (of 20): share 0.2 = twice the
    uniform 0.1: attended. 6 6 6 3 (of 21): share 1/7 = 0.142857 < 0.2 and not top 3: neglected."""
    assert _scored([5, 5, 5, 4, 1, 0, 0, 0, 0, 0]) == []
    (tag,) = _scored([6, 6, 6, 3, 0, 0, 0, 0, 0, 0], [10, 10, 10, 1, 0, 0, 0, 0, 0, 0])   # best share: step 0's
    assert (tag.steps, tag.severity, tag.evidence) == ([], "major", {
        "source": "integrated_gradients", "landmarks": [{"word_index": 3, "word": "piano", "max_share": 0.1429}]})
    assert tag.message == "the instruction names 'piano'; the agent neither attends to nor mentions it"
    assert _scored([6, 6, 6, 3, 0, 0, 0, 0, 0, 0], [0, 0, 9, 9, 0, 0, 0, 0, 0, 0]) == []   # step 1: top 2
    assert _scored([6, 6, 6, 3, 0, 0, 0, 0, 0, 0], success=True) == []                   # successes: never
    assert _scored([-6, 6, -6, 3, 0, 0, 0, 0, 0, 0], [0, 0, 0, -9, 0, 0, 0, 0, 0, 0]) == []   # by |score|


def test_landmark_neglect_of_two_landmarks_and_what_counts_as_mentioned():
    words = ["pass", "the", "treadmill", "and", "the", "sofa", "then", "go", "on", "now"]
    row = [9, 9, 1, 0, 9, 1, 0, 0, 0, 0]                    # treadmill and sofa both 1/29 and 4th-6th
    (tag,) = _scored(row, words=words)
    assert [x["word"] for x in tag.evidence["landmarks"]] == ["treadmill", "sofa"]
    assert [x["max_share"] for x in tag.evidence["landmarks"]] == [0.0345, 0.0345]
    assert tag.message == "the instruction names 'treadmill', 'sofa'; the agent neither attends to nor mentions them"
    treadmill = _claims_report("pass the treadmill", [])     # said word for word ('treadmill' is no lexicon object)
    couch = _claims_report("walk by the couch", [])          # the lexicon's sofa, by another name
    assert [x["word"] for x in _scored(row, words=words, report=treadmill)[0].evidence["landmarks"]] == ["sofa"]
    assert [x["word"] for x in _scored(row, words=words, final=couch)[0].evidence["landmarks"]] == ["treadmill"]
    # a step with neither a word attribution nor attention: nothing to judge by
    assert _scored(row, None, words=words) == []


def test_landmark_neglect_without_word_attributions_reads_the_chosen_tokens_attention():
    """The chosen action's token in the instruction view is 36 + chosen (36 views first): chosen 1 -> token 37.
    Token 37 attends to 'piano'; token 35 (a view) and every other token do not."""
    a = np.zeros((1, 1, 38, len(FILLER)), np.float32)
    a[:, :, :, 0] = 1.0
    a[:, :, 37, :] = 0.0
    a[:, :, 37, 3] = 1.0
    view = {"instruction": AttentionView("instruction", a, ["layer", "head", "token", "word"])}
    ep = _episode([_step(0, "a0", [0.2, 0.7, 0.1], attention=view)], FILLER, False, {}, ["a0"])
    assert ep.steps[0].chosen == 1 and [t for t in tag_steps(ep) if t.kind == "landmark_neglect"] == []
    ep.steps[0].chosen = 0                                   # token 36: attends to 'go' only
    (tag,) = [t for t in tag_steps(ep) if t.kind == "landmark_neglect"]
    assert tag.evidence["source"] == "attention" and tag.evidence["landmarks"][0]["max_share"] == 0.0


def _wrong_turn_episode(words, attributions=None, attention=None):
    steps = [_step(0, "a0", [0.9, 0.1]), _step(1, "a1", [0.2, 0.7, 0.1], attention=attention), _step(2, "b1", [0.1, 0.9])]
    steps[1].attributions.update(attributions or {})
    return _episode(steps, words, False, {}, ["a0", "a1", "b1"])


def test_words_behind_a_wrong_turn_prefer_the_contrast_with_the_reference(graph):
    words = ["walk", "down", "the", "hall", "then", "turn", "left"]

    def attr(scores, objective):
        return Attribution("integrated_gradients", "words", 37, "→ n1", "<pad>", np.asarray(scores, np.float32), words,
                           objective=objective)

    logit = attr([3.0, 0.0, 0.0, 0.0, 0.0, 2.0, 1.0], "logit")
    contrast = attr([0.0, 0.123456, 0.0, 0.5, 0.0, 0.0, 0.25], "contrast:reference")
    ep = _wrong_turn_episode(words, {"a": logit, "b": contrast})
    tags = failure_tags(ep, graph)
    (tag,) = [t for t in tags if t.kind == "wrong_turn"]
    assert tag.evidence["words"] == [{"word_index": 3, "word": "hall", "score": 0.5},
                                     {"word_index": 6, "word": "left", "score": 0.25},
                                     {"word_index": 1, "word": "down", "score": 0.1235}]
    assert tag.evidence["words_source"] == "integrated_gradients"
    assert tag.evidence["words_objective"] == "contrast:reference"
    assert tag.message == ("step 1: the move a1 -> b1 cost 4.00 m of progress (goal 6.00 -> 8.00 m); a2, s1 kept it; "
                           "words behind it (integrated_gradients, contrast:reference): 'hall', 'left', 'down'")
    assert all("words" not in t.evidence for t in tags if t.kind != "wrong_turn")   # only the wrong turn's
    ep = _wrong_turn_episode(words, {"a": logit})
    (tag,) = [t for t in failure_tags(ep, graph) if t.kind == "wrong_turn"]
    assert tag.evidence["words_objective"] == "logit"
    assert tag.message.endswith("; words behind it (integrated_gradients): 'walk', 'turn', 'left'")
    ep = _wrong_turn_episode([], attention=_instruction_view([]))              # an empty instruction: no words
    (tag,) = [t for t in failure_tags(ep, graph) if t.kind == "wrong_turn"]
    assert "words" not in tag.evidence and "words behind" not in tag.message


def test_failure_tags_pass_the_rollouts_stop_the_budget_and_the_rooms(graph):
    ep = _wrong_turn_episode(["go"])
    ep.stopped = False
    tags = {t.kind: t for t in failure_tags(ep, graph, max_actions=3, rooms={"b1": ["r"], "a4": ["r"]})}
    assert tags["timeout"].message == "no STOP within 3 actions"              # 2 moves: the rollout says no STOP
    assert tags["near_miss"].evidence["same_region"] is True
    assert tags["forced_stop"].steps == [2]
    assert failure_tags(ep, graph)[0].message == "no STOP within 15 actions"
    ep.stopped = True
    assert "timeout" not in {t.kind for t in failure_tags(ep, graph, max_actions=2)}


def test_decisive_steps_are_the_wrong_turns_of_a_failure(graph):
    ep = _wrong_turn_episode(["go"])
    ep.failure_tags = failure_tags(ep, graph)
    assert {t.kind for t in ep.failure_tags} >= {"wrong_turn", "off_reference"}
    assert decisive_steps(ep) == {1}
    ep.metrics["success"] = 1.0
    assert decisive_steps(ep) == set()


# ------------------------------------------------------------------ edges the first survivors showed
# T: h(0) - m(5) - g(10) on a line, spurs q (0.5 m up from h) and p (2 m behind h). R: h(0, 0) - n(5, 5) - g(10, 0),
# a spur p at (-1, -1): |hn| = |ng| = 5 sqrt 2 = 7.07107, d(h, g) = 14.14214, |hp| = sqrt 2 = 1.41421.
@pytest.fixture(scope="module")
def line_t():
    return NavGraph("t", {"h": (0, 0, 0), "m": (5, 0, 0), "g": (10, 0, 0), "q": (0, 0.5, 0), "p": (-2, 0, 0)},
                    [("h", "m"), ("m", "g"), ("h", "q"), ("h", "p")])


@pytest.fixture(scope="module")
def diag_r():
    return NavGraph("r", {"h": (0, 0, 0), "n": (5, 5, 0), "g": (10, 0, 0), "p": (-1, -1, 0)},
                    [("h", "n"), ("n", "g"), ("h", "p")])


def test_a_move_costing_exactly_the_tolerance_is_no_wrong_turn_and_keeps_progress(line_t):
    """h -> q: c = 0.5 + (0.5 + 10) - 10 = 1.0 exactly, the tolerance: no wrong turn (an early stop on q);
    h -> p: c = 2 + 12 - 10 = 4, and of its alternatives m (c = 0) and q (c = 1.0) both keep progress."""
    assert move_costs(["h", "q"], "g", line_t) == [1.0]
    assert [t.kind for t in tag_trajectory(["h", "q"], ["h", "m", "g"], line_t, stopped=True)] == \
        ["early_stop", "off_reference"]
    (tag,) = [t for t in tag_trajectory(["h", "p"], ["h", "m", "g"], line_t, stopped=True) if t.kind == "wrong_turn"]
    assert tag.evidence["keeps_progress"] == ["m", "q"] and tag.evidence["cost_m"] == 4.0


def test_distances_with_a_fourth_decimal_round_to_three(diag_r):
    ref = ["h", "n", "g"]
    tags = plain(tag_trajectory(["h", "p"], ref, diag_r, stopped=False))
    assert tags[0] == {"kind": "timeout", "steps": [1], "severity": "major", "message": "no STOP within 15 actions",
                       "evidence": {"actions": 1, "nav_error": 15.556}}
    assert tags[1]["message"] == "step 0: the move h -> p cost 2.83 m of progress (goal 14.14 -> 15.56 m); n kept it"
    assert {k: tags[1]["evidence"][k] for k in ("cost_m", "goal_distance_before", "goal_distance_after")} == \
        {"cost_m": 2.828, "goal_distance_before": 14.142, "goal_distance_after": 15.556}
    assert tags[2]["evidence"]["off_route"] == 1.414
    # a stop where it started, off a reference that begins at n: 14.142 m from g, 7.071 m from n
    assert plain(tag_trajectory(["h"], ["n", "g"], diag_r, stopped=True)) == [
        {"kind": "early_stop", "steps": [0], "severity": "major",
         "message": "stopped 14.14 m from the goal with every move on a shortest way to it; "
                    "7.07 m from reference viewpoint 0 of 1",
         "evidence": {"nav_error": 14.142, "nearest_reference_index": 0, "distance_to_route": 7.071}}]
    # starting off that reference: the first move off it has no reference viewpoint to name; p is
    # d(p, n) = 1.41421 + 7.07107 = 8.48528 m from the nearest of n, g
    off = [t for t in plain(tag_trajectory(["h", "p"], ["n", "g"], diag_r, stopped=True)) if t["kind"] == "off_reference"]
    assert off == [{"kind": "off_reference", "steps": [0], "severity": "minor",
                    "message": "step 0: moved to p off the reference path",
                    "evidence": {"viewpoint": "h", "chosen": "p", "reference_next": None, "off_route": 8.485}}]


def test_the_closest_approach_of_an_overshoot(g2):
    """From f5 past a5 (2 m) to d4 (1.41421 m, the closest), back to a5 and a6 (4 m): reached at step 1."""
    (t,) = [t for t in plain(tag_trajectory(["f5", "a5", "d4", "a5", "a6"], ["f5", "a5", "a4"], g2, stopped=True))
            if t["kind"] == "overshoot"]
    assert t == {"kind": "overshoot", "steps": [1], "severity": "major",
                 "message": "within 2.00 m of the goal at step 1, stopped 4.00 m away",
                 "evidence": {"closest": 1.414, "nav_error": 4.0, "reached_at": 1}}


def test_passing_exactly_at_the_success_radius_is_no_overshoot():
    """g - x3 - x4 on a line: a walk x4 -> x3 (3.0 m) -> x4 (4 m) never came within 3 m: a near miss only."""
    line = NavGraph("line", {"g": (0, 0, 0), "x3": (3, 0, 0), "x4": (4, 0, 0)}, [("g", "x3"), ("x3", "x4")])
    got = [t.kind for t in tag_trajectory(["x4", "x3", "x4"], ["x4", "x3", "g"], line, stopped=True)]
    assert "overshoot" not in got and "near_miss" in got


def test_a_success_after_a_detour_has_no_wrong_turn(g2):
    # into b1 and back at steps 1-2 (a costly move), then on to a4: a success with a loop, nothing else
    assert kinds(["a0", "a1", "b1", "a1", "a2", "a3", "a4"], g2, stopped=True) == ["loop", "success"]


def test_landmark_attended_by_the_top3_rule_alone():
    """Scores 9 9 0 4 1 1 1 1 1 1 (of 28): 'piano' third (4), share 1/7 < twice uniform: attended by its rank."""
    assert _scored([9, 9, 0, 4, 1, 1, 1, 1, 1, 1]) == []
    assert len(_scored([9, 9, 5, 4, 1, 1, 1, 1, 1, 1])) == 1                  # fourth: neglected


def test_words_behind_a_wrong_turn_keep_instruction_order_on_ties(graph):
    """33 words, the first three scored 1, the other 30 scored 2: the top 3 are words 3, 4, 5 (a tie keeps the
    instruction's order)."""
    words = [f"w{i}" for i in range(33)]
    scores = np.array([1.0] * 3 + [2.0] * 30, np.float32)
    ep = _wrong_turn_episode(words, {"a": Attribution("saliency", "words", 37, "→ n1", "<pad>", scores, words)})
    (tag,) = [t for t in failure_tags(ep, graph) if t.kind == "wrong_turn"]
    assert [w["word_index"] for w in tag.evidence["words"]] == [3, 4, 5]


def test_results_files_by_path_with_missing_episodes_rooms_by_scan_and_a_budget(g2, tmp_path):
    import json

    from lana_explain.data.episodes import Episode

    eps = [Episode("1_0", 1, "corridor2", REF, 0.0, "walk"), Episode("2_0", 2, "corridor2", REF, 0.0, "walk")]
    path = tmp_path / "results.json"
    path.write_text(json.dumps([{"instr_id": "1_0", "trajectory": [["a0", 0, 0], ["a1", 0, 0], ["b1", 0, 0]]}]))
    rooms = {"corridor2": {"b1": "r", "a4": "r"}}
    got = tag_results(str(path), eps, {"corridor2": g2}, rooms_for_scan=rooms.__getitem__)   # 2_0 missing: allowed
    assert list(got["episodes"]) == ["1_0"]
    assert [t["evidence"]["same_region"] for t in got["episodes"]["1_0"] if t["kind"] == "near_miss"] == [True]
    assert "timeout" in [t["kind"] for t in tag_results(str(path), eps, {"corridor2": g2}, max_actions=2)["episodes"]["1_0"]]
    assert "timeout" not in [t["kind"] for t in tag_results(str(path), eps, {"corridor2": g2})["episodes"]["1_0"]]


def test_histogram_counts_a_kind_outside_the_taxonomy_too():
    assert histogram([[{"kind": "custom"}], [{"kind": "custom"}]])["custom"] == 2


def test_decisive_steps_read_only_the_wrong_turns():
    from lana_explain.explain.episode import FailureTag

    ep = _wrong_turn_episode(["go"])
    ep.failure_tags = [FailureTag("loop", [4], "major", {}, "m"), FailureTag("wrong_turn", [2], "major", {}, "m"),
                       FailureTag("off_reference", [1], "minor", {}, "m")]
    assert decisive_steps(ep) == {2}
