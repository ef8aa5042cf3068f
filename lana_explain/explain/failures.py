"""Failure-mode tags: a documented taxonomy with exact rules; each tag has kind, steps, evidence, severity.

Trajectory-level tags need only the trajectory, the reference path and the graph (so they work on any
agent's R2R results file, `tag_trajectory`); d(·,·) is the geodesic distance, d_th = 3 m, g the goal,
p_0..p_n the trajectory, R the reference path, B the action budget. Step t is the decision at p_t.
The cost of move k is c_k = |p_k p_{k+1}| + d(p_{k+1}, g) - d(p_k, g) (`move_costs`): 0 on a shortest
way to g. Step k is winnable when some viewpoint within d_th of g is at most B - k moves from p_k.

- ``success``: d(p_n, g) < d_th.
- ``timeout``: the agent did not choose STOP within its action budget (known from the rollout; for a
  results file: n >= the budget).
- ``overshoot`` (missed stop): not a success, but some p_i had d(p_i, g) < d_th; steps = the first such i.
- ``near_miss``: not a success, and d(p_n, g) < `NEAR_MISS_DISTANCE` (5 m) or p_n in g's room (where
  the world labels rooms).
- ``wrong_turn``: the decisive move that lost progress. Not a success; the costly moves are those before
  the agent first came within d_th of g with c_k > `WRONG_TURN_TOLERANCE` (1 m): a sidestep or a detour
  that costs less is none. The decisive one is the last costly move made from a winnable step, else the
  costliest. Evidence: its cost, the goal distance before and after, whether the episode was winnable
  after it, the last winnable step, the neighbours that would have kept progress (c <= tolerance) and
  those that would have kept it winnable, and every costly move. On an explained episode
  (`failure_tags`) it adds the 3 instruction words most behind the move: the highest scores of the step's
  word attribution (the first one computed), else of D^r's cross-attention from the chosen token.
- ``early_stop``: the agent chose STOP, not a success, never within d_th of g, and no costly move: it
  stopped on a shortest way, short of the goal (so it never co-occurs with ``wrong_turn``).
- ``off_reference`` (minor): the first move to a viewpoint off R before first coming within d_th of g,
  the former ``wrong_turn`` rule: leaving the annotator's path, which may cost nothing.
- ``loop``: a viewpoint visited twice; steps = the revisits.

Step-level tags need the explained steps (`MODEL_TAG_KINDS`; a results file cannot have them):
- ``forced_stop``: the budget ended the episode; the claims of its last reports that say the agent
  stopped (`STOP_CLAIM_KINDS`) are listed, and make the tag major.
- ``hesitation``: a step with at least two options whose normalised entropy H/log(n) or top-2 margin
  p_1 - p_2 is beyond the agent's own thresholds (`agent.calibration`: its val_seen 5% tails, stored
  with the agent), else the fixed 0.8 / 0.1.
- ``room_confusion``: a report claim about a room (`ROOM_CLAIM_KINDS`: named, entered, left, passed,
  started in) that the claim checker (`metrics.claims`) judges false on the steps it describes.
- ``landmark_neglect`` (failures only): an instruction word that names a landmark (an object or a
  room: `LANDMARK_WORDS` and the claims lexicon) that the agent never attends to (never among the 3
  words with the most D^r attention from the chosen token, nor twice the uniform share) and never
  mentions in a report (by type: "hall" mentions a "hallway").
"""
from __future__ import annotations

import math
from typing import Iterable, Mapping, Sequence

import numpy as np

from ..agent.calibration import HESITATION_QUANTILE, step_uncertainty
from ..world.graph import NavGraph
from .attention import instruction_relevance
from .episode import ExplainedEpisode, FailureTag
from ..metrics.claims import object_mentions, room_mentions

__all__ = ["SUCCESS_DISTANCE", "WRONG_TURN_TOLERANCE", "NEAR_MISS_DISTANCE", "TAG_KINDS", "MODEL_TAG_KINDS", "move_costs",
           "hops_to_success", "decisive_steps", "tag_trajectory", "tag_steps", "failure_tags", "histogram", "tag_results",
           "LANDMARK_WORDS"]

SUCCESS_DISTANCE = 3.0
#: a move that makes the best way to the goal at most this much longer (metres) is no wrong turn
WRONG_TURN_TOLERANCE = 1.0
#: a failure that ends within this distance of the goal (or in the goal's room) is a near miss
NEAR_MISS_DISTANCE = 5.0
#: hesitation thresholds of an agent without its own (`agent.calibration`)
HESITATION_ENTROPY = 0.8
HESITATION_MARGIN = 0.1
#: claim kinds (`metrics.claims`) that name a room of the route, and those that say the agent stopped
ROOM_CLAIM_KINDS = ("room", "enter", "exit", "pass", "start", "inside")
STOP_CLAIM_KINDS = ("stop", "stop_near", "stop_facing", "stop_side", "doorway", "inside")
TAG_KINDS = ("success", "timeout", "overshoot", "near_miss", "early_stop", "wrong_turn", "off_reference", "loop",
             "forced_stop", "hesitation", "room_confusion", "landmark_neglect")
#: the tags that need the explained steps (a model's probabilities, attention, reports): a results file has none
MODEL_TAG_KINDS = ("forced_stop", "hesitation", "room_confusion", "landmark_neglect")

#: common R2R / toy landmark nouns (objects); rooms come from the region lexicon
LANDMARK_WORDS = frozenset("""
armchair bathtub bed bench bookshelf bookcase cabinet chair chairs couch counter desk dishwasher door doors
dresser fireplace fridge refrigerator lamp microwave mirror nightstand ottoman painting piano picture plant
plants rug shelf shower sink sofa stairs staircase stove table toilet towel tv television wardrobe washer
window windows bar island railing columns pillar sideboard treadmill car workbench boxes shelves
""".split())


def _tag(kind, steps, severity, message, **evidence) -> FailureTag:
    return FailureTag(kind=kind, steps=[int(s) for s in steps], severity=severity, evidence=evidence, message=message)


def move_costs(trajectory: Sequence[str], goal: str, graph: NavGraph) -> list[float]:
    """c_k = |p_k p_{k+1}| + d(p_{k+1}, g) - d(p_k, g) of every move: how much longer the best way to the
    goal became by it (0 on a shortest path; >= 0 by the triangle inequality)."""
    return [graph.edge_length(u, v) + graph.distance(v, goal) - graph.distance(u, goal)
            for u, v in zip(trajectory, trajectory[1:])]


def hops_to_success(graph: NavGraph, goal: str, radius: float = SUCCESS_DISTANCE) -> dict[str, int]:
    """h(v): the fewest moves from v to a viewpoint u with d(u, g) < radius (breadth first from all of them)."""
    frontier = [v for v in graph.viewpoints if graph.distance(v, goal) < radius]
    hops = {v: 0 for v in frontier}
    while frontier:
        nxt = []
        for u in frontier:
            for v in graph.neighbors(u):
                if v not in hops:
                    hops[v] = hops[u] + 1
                    nxt.append(v)
        frontier = nxt
    return hops


def tag_trajectory(trajectory: Sequence[str], reference: Sequence[str], graph: NavGraph, *,
                   stopped: bool | None = None, max_actions: int = 15,
                   regions: Mapping[str, str | Iterable[str]] | None = None) -> list[FailureTag]:
    """Trajectory-level tags of one episode (see the module docstring for the rules); `regions`
    (viewpoint -> its room, or the rooms a doorway stands in) lets a stop in the goal's room count as a
    near miss."""
    traj, ref = list(trajectory), list(reference)
    goal = ref[-1]
    d_goal = [graph.distance(v, goal) for v in traj]
    ne = d_goal[-1]
    n = len(traj) - 1
    tags: list[FailureTag] = []
    success = ne < SUCCESS_DISTANCE
    if stopped is None:
        stopped = n < max_actions
    if success:
        tags.append(_tag("success", [n], "info", f"stopped {ne:.2f} m from the goal", nav_error=round(ne, 3)))
    if not stopped:
        tags.append(_tag("timeout", [n], "major", f"no STOP within {max_actions} actions", actions=n,
                         nav_error=round(ne, 3)))
    near = [i for i, d in enumerate(d_goal) if d < SUCCESS_DISTANCE]
    if not success and near:
        i = near[0]
        tags.append(_tag("overshoot", [i], "major",
                         f"within {d_goal[i]:.2f} m of the goal at step {i}, stopped {ne:.2f} m away",
                         closest=round(min(d_goal), 3), nav_error=round(ne, 3), reached_at=i))
    if not success:
        shared = sorted(_rooms_at(regions, traj[-1]) & _rooms_at(regions, goal))
        same_room = bool(shared)
        if ne < NEAR_MISS_DISTANCE or same_room:
            tags.append(_tag("near_miss", [n], "minor",
                             f"ended {ne:.2f} m from the goal" + (f", in its room ({shared[0]})" if same_room else ""),
                             nav_error=round(ne, 3), short_by=round(ne - SUCCESS_DISTANCE, 3), same_region=same_room))
    limit = near[0] if near else n
    wrong = None if success else _decisive_move(traj, goal, graph, limit, max_actions)
    if wrong is not None:
        k = wrong.pop("step")
        nxt = _reference_next(ref, traj[k], k)
        wrong["reference_next"] = nxt
        tags.append(_tag("wrong_turn", [k], "major",
                         f"step {k}: the move {traj[k]} -> {traj[k + 1]} cost {wrong['cost_m']:.2f} m of progress "
                         f"(goal {wrong['goal_distance_before']:.2f} -> {wrong['goal_distance_after']:.2f} m)"
                         + ("" if wrong["winnable_after"] else "; the episode could not be won after it")
                         + (f"; {', '.join(wrong['keeps_progress'])} kept it" if wrong["keeps_progress"] else ""),
                         **wrong))
    if stopped and not success and not near and wrong is None:
        to_ref = [graph.distance(traj[-1], r) for r in ref]
        j = int(np.argmin(to_ref))
        tags.append(_tag("early_stop", [n], "major",
                         f"stopped {ne:.2f} m from the goal with every move on a shortest way to it; "
                         f"{to_ref[j]:.2f} m from reference viewpoint {j} of {len(ref) - 1}", nav_error=round(ne, 3),
                         nearest_reference_index=j, distance_to_route=round(to_ref[j], 3)))
    if not success:
        on = set(ref)
        for k in range(min(limit, n)):
            if traj[k + 1] not in on:
                nxt = _reference_next(ref, traj[k], k)
                tags.append(_tag("off_reference", [k], "minor",
                                 f"step {k}: moved to {traj[k + 1]} off the reference path"
                                 + (f" (the path goes to {nxt})" if nxt else ""),
                                 viewpoint=traj[k], chosen=traj[k + 1], reference_next=nxt,
                                 off_route=round(min(graph.distance(traj[k + 1], r) for r in ref), 3)))
                break
    seen: dict[str, int] = {}
    revisits = []
    for i, v in enumerate(traj):
        if v in seen:
            revisits.append((i, v, seen[v]))
        else:
            seen[v] = i
    if revisits:
        tags.append(_tag("loop", [i for i, _, _ in revisits], "minor" if success else "major",
                         f"revisits {revisits[0][1]} (first seen at step {revisits[0][2]}) at step {revisits[0][0]}"
                         + (f" and {len(revisits) - 1} more" if len(revisits) > 1 else ""),
                         revisits=[{"step": i, "viewpoint": v, "first_visit": f} for i, v, f in revisits]))
    return tags


def _rooms_at(regions: Mapping | None, vp: str) -> set:
    r = (regions or {}).get(vp)
    return set() if r is None else {r} if isinstance(r, str) else set(r)


def _decisive_move(traj: list[str], goal: str, graph: NavGraph, limit: int, max_actions: int) -> dict | None:
    """The wrong turn's evidence (module docstring): the last costly move made while the episode was
    still winnable, else the costliest; None without a costly move before step `limit`."""
    costs = move_costs(traj, goal, graph)
    costly = [k for k in range(min(limit, len(costs))) if costs[k] > WRONG_TURN_TOLERANCE]
    if not costly:
        return None
    hops = hops_to_success(graph, goal)
    winnable = [hops.get(v, math.inf) <= max_actions - k for k, v in enumerate(traj)]
    last = max((k for k, w in enumerate(winnable) if w), default=None)
    while_winnable = [k for k in costly if last is not None and k <= last]
    k = while_winnable[-1] if while_winnable else max(costly, key=lambda j: costs[j])
    here, budget_after = traj[k], max_actions - k - 1
    alternatives = [v for v in graph.neighbors(here) if v != traj[k + 1]]
    cost_of = {v: graph.edge_length(here, v) + graph.distance(v, goal) - graph.distance(here, goal)
               for v in alternatives}
    return {"step": k, "viewpoint": here, "chosen": traj[k + 1], "cost_m": round(costs[k], 3),
            "goal_distance_before": round(graph.distance(here, goal), 3),
            "goal_distance_after": round(graph.distance(traj[k + 1], goal), 3),
            "winnable_after": bool(winnable[k + 1]), "last_winnable_step": last,
            "keeps_progress": sorted(v for v in alternatives if cost_of[v] <= WRONG_TURN_TOLERANCE),
            "keeps_winnable": sorted(v for v in alternatives if hops.get(v, math.inf) <= budget_after),
            "costly_moves": [{"step": j, "cost_m": round(costs[j], 3)} for j in costly]}


def _reference_next(ref: Sequence[str], vp: str, t: int) -> str | None:
    idx = [i for i, r in enumerate(ref) if r == vp]
    if not idx:
        return None
    i = min(idx, key=lambda j: abs(j - t))
    return ref[i + 1] if i + 1 < len(ref) else None


def _word_scores(ep: ExplainedEpisode, t: int) -> tuple[np.ndarray | None, str]:
    """Per-word relevance at step t: an attribution over words if one was computed, else D^r attention."""
    step = ep.steps[t]
    for a in step.attributions.values():
        if a.subject == "words":
            return np.abs(a.scores), a.method
    tok = _chosen_token(step)
    rel = instruction_relevance(step.attention, tok)
    return rel, "attention"


def _chosen_token(step) -> int:
    """Index of the chosen action among the instruction view's tokens (36 views, candidates, STOP)."""
    return 36 + step.chosen


def tag_steps(ep: ExplainedEpisode, landmarks: Iterable[str] = LANDMARK_WORDS) -> list[FailureTag]:
    """Step-level tags of an explained episode (see the module docstring for the rules)."""
    tags: list[FailureTag] = []
    limits = hesitation_limits(ep.agent.hesitation)
    hes = []
    for s in ep.steps:
        u = step_uncertainty(s.probs)
        if u is not None and (u[0] >= limits["normalised_entropy"] or u[1] <= limits["margin"]):
            hes.append((s.t, round(u[0], 3), round(u[1], 3)))
    if hes:
        tags.append(_tag("hesitation", [t for t, _, _ in hes], "minor",
                         f"uncertain at step(s) {', '.join(str(t) for t, _, _ in hes)} (beyond {limits['source']})",
                         uncertain=[{"step": t, "normalised_entropy": h, "margin": m} for t, h, m in hes],
                         thresholds=limits))
    conf = [{"step": t, "words": c.words, "kind": c.kind, "report": r.text, **c.evidence}
            for t, r in _reports(ep) for c in r.claims if c.kind in ROOM_CLAIM_KINDS and c.verdict == "false"]
    if conf:
        c = conf[0]
        tags.append(_tag("room_confusion", sorted({x["step"] for x in conf}), "minor" if ep.success else "major",
                         f"step {c['step']}: the report's {c['kind']} claim about a {c.get('room', 'room')} is false"
                         + (f" ({c['reason']})" if c.get("reason") else ""), mentions=conf))
    if not ep.stopped:
        said = [{"step": t, "kind": c.kind, "words": c.words, "report": r.text}
                for t, r in _reports(ep) if t >= len(ep.steps) - 1 for c in r.claims if c.kind in STOP_CLAIM_KINDS]
        n = len(ep.path) - 1
        tags.append(_tag("forced_stop", [n], "major" if said else "minor",
                         f"the action budget ended the episode after {n} moves"
                         + (f"; the report says it stopped ({', '.join(repr(x['report']) for x in said[:1])})"
                            if said else ""), stop_claims=said))
    if not ep.success:
        tags.extend(_landmark_neglect(ep, landmarks, rooms=bool(ep.episode.regions)))
    return tags


def hesitation_limits(calibrated: Mapping | None) -> dict:
    """The thresholds `tag_steps` applies: the agent's own (`agent.calibration`) or the fixed fallback."""
    if calibrated and {"normalised_entropy", "margin"} <= set(calibrated):
        return {"normalised_entropy": float(calibrated["normalised_entropy"]), "margin": float(calibrated["margin"]),
                "source": f"the agent's {calibrated.get('split', 'val_seen')} "
                          f"{calibrated.get('quantile', HESITATION_QUANTILE):g} quantiles"}
    return {"normalised_entropy": HESITATION_ENTROPY, "margin": HESITATION_MARGIN, "source": "the fixed thresholds"}


def _reports(ep: ExplainedEpisode) -> list[tuple[int, object]]:
    """(step, report) of every step report, the final report at the last step."""
    out = [(s.t, s.report) for s in ep.steps if s.report is not None]
    if ep.final_report is not None:
        out.append((len(ep.steps) - 1, ep.final_report))
    return out


def _landmark_neglect(ep: ExplainedEpisode, landmarks: Iterable[str], rooms: bool) -> list[FailureTag]:
    words = ep.episode.words
    marks = set(landmarks)
    named = {i: t for i, t in object_mentions(words)}
    if rooms:
        named.update(room_mentions(words))
    positions = sorted(set(named) | {i for i, w in enumerate(words) if w in marks})
    per_step = [_word_scores(ep, s.t) for s in ep.steps]
    if not positions or not per_step or any(sc is None for sc, _ in per_step):
        return []
    uniform = 1.0 / max(len(words), 1)
    reports = [s.report for s in ep.steps if s.report] + ([ep.final_report] if ep.final_report else [])
    spoken = {w for r in reports for w in r.words}
    spoken |= {t for r in reports for _, t in object_mentions(r.words) + room_mentions(r.words)}
    out = []
    for i in positions:
        attended = False
        best = 0.0
        for scores, _ in per_step:
            sc = scores[: len(words)]
            total = float(np.abs(sc).sum()) or 1.0
            share = float(abs(sc[i])) / total
            best = max(best, share)
            if i in np.argsort(-np.abs(sc))[:3] or share >= 2 * uniform:
                attended = True
                break
        if not attended and words[i] not in spoken and named.get(i) not in spoken:
            out.append((i, words[i], best))
    if not out:
        return []
    return [_tag("landmark_neglect", [], "major",
                 f"the instruction names {', '.join(repr(w) for _, w, _ in out)}; the agent neither attends to "
                 f"nor mentions {'it' if len(out) == 1 else 'them'}", source=per_step[0][1],
                 landmarks=[{"word_index": i, "word": w, "max_share": round(b, 4)} for i, w, b in out])]


def failure_tags(ep: ExplainedEpisode, graph: NavGraph, max_actions: int = 15,
                 rooms: Mapping[str, Iterable[str]] | None = None) -> list[FailureTag]:
    """Every tag of an explained episode: the trajectory's (a wrong turn with the words behind it) and the steps'.
    `rooms`: viewpoint -> the rooms it stands in (`metrics.claims.SceneTruth.rooms`), for near misses."""
    tags = tag_trajectory(ep.path, ep.episode.path, graph, stopped=ep.stopped, max_actions=max_actions, regions=rooms)
    for tag in tags:
        if tag.kind == "wrong_turn" and tag.step < len(ep.steps):
            _add_words_behind(tag, ep, tag.step)
    return tags + tag_steps(ep)


def decisive_steps(ep: ExplainedEpisode) -> set[int]:
    """The steps of an episode's wrong turns (empty for a success)."""
    return set() if ep.success else {t.step for t in ep.tags("wrong_turn") if t.step is not None}


def _add_words_behind(tag: FailureTag, ep: ExplainedEpisode, k: int, n: int = 3) -> None:
    """The n instruction words with the highest scores for the move at step k (evidence and message): of
    a contrast:reference word attribution where the step has one, else its first word attribution."""
    step = ep.steps[k]
    words = ep.episode.words
    attrs = sorted((a for a in step.attributions.values() if a.subject == "words"),
                   key=lambda a: a.objective != "contrast:reference")
    attr = attrs[0] if attrs else None
    scores, source = (attr.scores, attr.method) if attr is not None else \
        (instruction_relevance(step.attention, _chosen_token(step)), "attention")
    if scores is None or not len(words):
        return
    sc = np.asarray(scores, np.float64)[: len(words)]
    top = [int(i) for i in np.argsort(-sc, kind="stable")[:n]]
    tag.evidence["words"] = [{"word_index": i, "word": words[i], "score": round(float(sc[i]), 4)} for i in top]
    tag.evidence["words_source"] = source
    if attr is not None:
        tag.evidence["words_objective"] = attr.objective
        source += "" if attr.objective == "logit" else f", {attr.objective}"
    tag.message += f"; words behind it ({source}): " + ", ".join(repr(words[i]) for i in top)


def histogram(tag_lists: Iterable[Iterable[FailureTag | dict]]) -> dict[str, int]:
    """kind -> number of episodes with that tag (each kind counted once per episode)."""
    out = {k: 0 for k in TAG_KINDS}
    for tags in tag_lists:
        for kind in {t["kind"] if isinstance(t, dict) else t.kind for t in tags}:
            out[kind] = out.get(kind, 0) + 1
    return out


def tag_results(results, episodes, graph_for_scan, max_actions: int = 15, allow_missing: bool = True,
                rooms_for_scan=None) -> dict:
    """Trajectory-level tags of an R2R results file (any agent, no model):
    {"episodes": {instr_id: [tag, ...]}, "histogram": {kind: count, or None for `MODEL_TAG_KINDS`:
    not computed without a model}}. `rooms_for_scan(scan)`: viewpoint -> rooms, for near misses.

    The file is validated as the scorer does (unknown or duplicated instr_ids, trajectories that do not
    start at the start or jump between unconnected viewpoints are errors naming the id)."""
    from ..metrics.results import load_results_file, parse_results, score_results

    if not isinstance(results, (list, tuple)):
        results = load_results_file(results)
    episodes = list(episodes)
    score_results(results, episodes, graph_for_scan, allow_missing=allow_missing)
    by_id = {e.instr_id: e for e in episodes}
    get = graph_for_scan.__getitem__ if isinstance(graph_for_scan, dict) else graph_for_scan
    out = {}
    for iid, traj in parse_results(results):
        e = by_id[iid]
        rooms = rooms_for_scan(e.scan) if rooms_for_scan is not None else None
        out[iid] = [_plain(t) for t in tag_trajectory(traj, e.path, get(e.scan), max_actions=max_actions,
                                                      regions=rooms)]
    counts = histogram(out.values())
    return {"episodes": out, "histogram": {k: (None if k in MODEL_TAG_KINDS else v) for k, v in counts.items()}}


def _plain(t: FailureTag) -> dict:
    return {"kind": t.kind, "step": t.step, "steps": t.steps, "severity": t.severity, "message": t.message,
            "evidence": t.evidence}
