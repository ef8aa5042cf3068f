"""Failure-mode tags: a documented taxonomy with exact rules; each tag has kind, steps, evidence, severity.

Trajectory-level tags need only the trajectory, the reference path and the graph (so they work on any
agent's R2R results file, `tag_trajectory`); d(·,·) is the geodesic distance, d_th = 3 m, g the goal,
p_0..p_n the trajectory, R the reference path. Step t is the decision at p_t.

- ``success``: d(p_n, g) < d_th.
- ``timeout``: the agent did not choose STOP within its action budget (known from the rollout; for a
  results file: n >= the budget).
- ``overshoot`` (missed stop): not a success, but some p_i had d(p_i, g) < d_th; steps = the first such i.
- ``early_stop``: the agent chose STOP, not a success, never within d_th of g, and it never left the
  route: every p_i is a viewpoint of R (it stopped along the route, short of the goal). Leaving the
  route is a ``wrong_turn`` instead, so the two never co-occur.
- ``wrong_turn``: not a success, and the first move p_k -> p_{k+1} to a viewpoint off R made before the
  agent first came within d_th of g; step k. On an explained episode (`failure_tags`) its evidence adds
  the 3 instruction words most behind the move at k: the highest scores of the step's word attribution
  (the first one computed), else of D^r's cross-attention from the chosen token.
- ``loop``: a viewpoint visited twice; steps = the revisits.

Step-level tags need the explained steps:
- ``hesitation``: a step with at least two options whose normalised entropy H/log(n) >= 0.8 or whose
  top-2 margin p_1 - p_2 <= 0.1.
- ``room_confusion``: a report word that names a room (the claims lexicon, synonyms included) other
  than the region of the viewpoints it describes: the step j it attends to most (D^l cross-attention)
  covers p_j and p_{j+1}, and neither is in that room.
- ``landmark_neglect`` (failures only): an instruction word that names a landmark (an object or a
  room: `LANDMARK_WORDS` and the claims lexicon) that the agent never attends to (never among the 3
  words with the most D^r attention from the chosen token, nor twice the uniform share) and never
  mentions in a report (by type: "hall" mentions a "hallway").
"""
from __future__ import annotations

import math
from typing import Iterable, Sequence

import numpy as np

from ..world.graph import NavGraph
from .attention import instruction_relevance
from .episode import ExplainedEpisode, FailureTag
from ..metrics.claims import object_mentions, room_mentions, room_type

__all__ = ["SUCCESS_DISTANCE", "TAG_KINDS", "tag_trajectory", "tag_steps", "failure_tags", "histogram", "tag_results",
           "LANDMARK_WORDS"]

SUCCESS_DISTANCE = 3.0
HESITATION_ENTROPY = 0.8
HESITATION_MARGIN = 0.1
TAG_KINDS = ("success", "timeout", "overshoot", "early_stop", "wrong_turn", "loop", "hesitation",
             "room_confusion", "landmark_neglect")

#: common R2R / toy landmark nouns (objects); rooms come from the region lexicon
LANDMARK_WORDS = frozenset("""
armchair bathtub bed bench bookshelf bookcase cabinet chair chairs couch counter desk dishwasher door doors
dresser fireplace fridge refrigerator lamp microwave mirror nightstand ottoman painting piano picture plant
plants rug shelf shower sink sofa stairs staircase stove table toilet towel tv television wardrobe washer
window windows bar island railing columns pillar sideboard treadmill car workbench boxes shelves
""".split())


def _tag(kind, steps, severity, message, **evidence) -> FailureTag:
    return FailureTag(kind=kind, steps=[int(s) for s in steps], severity=severity, evidence=evidence, message=message)


def tag_trajectory(trajectory: Sequence[str], reference: Sequence[str], graph: NavGraph, *,
                   stopped: bool | None = None, max_actions: int = 15) -> list[FailureTag]:
    """Trajectory-level tags of one episode (see the module docstring for the rules)."""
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
    if stopped and not success and not near and set(traj) <= set(ref):
        to_ref = [graph.distance(traj[-1], r) for r in ref]
        j = int(np.argmin(to_ref))
        if j < len(ref) - 1:
            tags.append(_tag("early_stop", [n], "major",
                             f"stopped {ne:.2f} m from the goal, {to_ref[j]:.2f} m from reference viewpoint {j} "
                             f"of {len(ref) - 1}", nav_error=round(ne, 3), nearest_reference_index=j,
                             distance_to_route=round(to_ref[j], 3)))
    if not success:
        on = set(ref)
        limit = near[0] if near else n
        for k in range(min(limit, n)):
            if traj[k + 1] not in on:
                nxt = _reference_next(ref, traj[k], k)
                tags.append(_tag("wrong_turn", [k], "major",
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
    hes = []
    for s in ep.steps:
        p = np.sort(s.probs)[::-1]
        n = int((p > 0).sum())
        if n < 2:
            continue
        h_norm = s.entropy / math.log(n)
        if h_norm >= HESITATION_ENTROPY or p[0] - p[1] <= HESITATION_MARGIN:
            hes.append((s.t, round(float(h_norm), 3), round(float(p[0] - p[1]), 3)))
    if hes:
        tags.append(_tag("hesitation", [t for t, _, _ in hes], "minor",
                         f"uncertain at step(s) {', '.join(str(t) for t, _, _ in hes)}",
                         uncertain=[{"step": t, "normalised_entropy": h, "margin": m} for t, h, m in hes]))
    regions = {v: room_type(r) for v, r in ep.episode.regions.items()}
    if regions:
        path = ep.path
        conf = []
        for s in ep.steps:
            r = s.report
            if r is None or not len(r.words):
                continue
            for i, room in room_mentions(r.words):
                j = r.steps[0] + int(np.argmax(r.route_attention[i])) if r.route_attention.size else r.steps[1]
                seen = {regions.get(path[j]) if j < len(path) else None,
                        regions.get(path[j + 1]) if j + 1 < len(path) else None}
                if room not in seen:
                    conf.append({"step": s.t, "word": i, "named": room, "described_step": j,
                                 "true_regions": sorted(x for x in seen if x), "report": r.text})
        if conf:
            c = conf[0]
            tags.append(_tag("room_confusion", sorted({x["step"] for x in conf}), "minor" if ep.success else "major",
                             f"step {c['step']}: the report calls step {c['described_step']}'s place a {c['named']} "
                             f"(it is {' / '.join(c['true_regions']) or 'unlabelled'})", mentions=conf))
    if not ep.success:
        tags.extend(_landmark_neglect(ep, landmarks, rooms=bool(regions)))
    return tags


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


def failure_tags(ep: ExplainedEpisode, graph: NavGraph, max_actions: int = 15) -> list[FailureTag]:
    """Every tag of an explained episode: the trajectory's (a wrong turn with the words behind it) and the steps'."""
    tags = tag_trajectory(ep.path, ep.episode.path, graph, stopped=ep.stopped, max_actions=max_actions)
    for tag in tags:
        if tag.kind == "wrong_turn" and tag.step < len(ep.steps):
            _add_words_behind(tag, ep, tag.step)
    return tags + tag_steps(ep)


def _add_words_behind(tag: FailureTag, ep: ExplainedEpisode, k: int, n: int = 3) -> None:
    """The n instruction words with the highest scores for the move at step k (evidence and message)."""
    step = ep.steps[k]
    words = ep.episode.words
    attr = next((a for a in step.attributions.values() if a.subject == "words"), None)
    scores, source = (attr.scores, attr.method) if attr is not None else \
        (instruction_relevance(step.attention, _chosen_token(step)), "attention")
    if scores is None or not len(words):
        return
    sc = np.asarray(scores, np.float64)[: len(words)]
    top = [int(i) for i in np.argsort(-sc, kind="stable")[:n]]
    tag.evidence["words"] = [{"word_index": i, "word": words[i], "score": round(float(sc[i]), 4)} for i in top]
    tag.evidence["words_source"] = source
    tag.message += f"; words behind it ({source}): " + ", ".join(repr(words[i]) for i in top)


def histogram(tag_lists: Iterable[Iterable[FailureTag | dict]]) -> dict[str, int]:
    """kind -> number of episodes with that tag (each kind counted once per episode)."""
    out = {k: 0 for k in TAG_KINDS}
    for tags in tag_lists:
        for kind in {t["kind"] if isinstance(t, dict) else t.kind for t in tags}:
            out[kind] = out.get(kind, 0) + 1
    return out


def tag_results(results, episodes, graph_for_scan, max_actions: int = 15, allow_missing: bool = True) -> dict:
    """Trajectory-level tags of an R2R results file (any agent, no model):
    {"episodes": {instr_id: [tag, ...]}, "histogram": {kind: count}}.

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
        out[iid] = [_plain(t) for t in tag_trajectory(traj, e.path, get(e.scan), max_actions=max_actions)]
    return {"episodes": out, "histogram": histogram(out.values())}


def _plain(t: FailureTag) -> dict:
    return {"kind": t.kind, "step": t.step, "steps": t.steps, "severity": t.severity, "message": t.message,
            "evidence": t.evidence}
