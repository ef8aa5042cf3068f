"""Route reports: the agent's own words for the route so far, with their claims judged.

A report at step t describes the route after the action a_t: cumulative (r_1..r_t) or one segment
(since the previous boundary: every `segment_every` steps, or where the region changes). A route that
has not ended is described without a STOP state (as a rollout's route so far). The words are always
the speaker's own decoding (`Report.text`); `claims.check_words` judges every claim of them against the
world. A constrained decoding (`guard_bans`: no room the route has not visited, no object in none of
the rooms it reached, and while it has not ended no stop claim) runs only where it is asked for, and is
kept beside the model's words (`Report.constrained`, the changed words marked), never instead of them:
it reads the world's region labels and object positions, which the speaker is never given.
"""
from __future__ import annotations

import difflib
from dataclasses import asdict
from typing import Sequence

import numpy as np

from ..agent.describe import Description, PhraseBans, describe_states, path_observations, routes_states
from ..world.world import World
from ..metrics.claims import LEXICON, SceneTruth, check_words, scene_truth
from .episode import Report

__all__ = ["guard_bans", "describe_routes", "segment_starts", "to_report", "constrained_words", "prefix_references",
           "report_route", "visited_regions"]


def segment_starts(regions: Sequence[str | None], moves: int, every: int | None) -> list[int]:
    """Start step of the segment each step 0..moves-1 belongs to.

    `regions[i]` is the region of the i-th viewpoint of the route; a segment closes after step t when it
    has `every` steps or when the move of step t enters another region.
    """
    starts, s = [], 0
    for t in range(moves):
        starts.append(s)
        changed = t + 1 < len(regions) and regions[t + 1] != regions[t] and regions[t] is not None
        if (every and t - s + 1 >= every) or changed:
            s = t + 1
    return starts


def guard_bans(vocab, truth: SceneTruth, route: Sequence[str], ended: bool) -> PhraseBans:
    """The constrained decoding's bans for a route (word-id phrases for `describe_states(bans=...)`):
    every name (`claims.LEXICON`) of a room type the route has not stood in and of an object type in
    none of the rooms it reached, and while it has not ended every stop phrase. Names of reached objects
    stay allowed where a banned one ends them ("coffee table" reached, "table" not)."""
    def ids(phrase):
        return tuple(vocab.stoi[w] for w in phrase) if all(w in vocab.stoi for w in phrase) else None

    seen_types = set().union(*(truth.types_at(v) for v in route)) if route else set()
    reached_rooms = set().union(*(truth.rooms.get(v, ()) for v in route)) if route else set()
    reached = {o[0] for o in truth.objects if o[1] in reached_rooms}
    banned, allowed = [], []
    for phrase, (cat, value) in sorted(LEXICON.items()):
        p = ids(phrase)
        if p is None:
            continue
        if cat == "stop" and not ended:
            banned.append(p)
        elif cat == "room" and truth.has_rooms and value not in seen_types:
            banned.append(p)
        elif cat == "object" and truth.has_objects:
            (allowed if value in reached else banned).append(p)
    return PhraseBans(banned, allowed)


def describe_routes(speaker, world: World, scan_paths: Sequence[tuple[str, Sequence[str], float, bool]],
                    beam_size: int = 1, max_len: int | None = None, guard: bool = False) -> list[Description]:
    """The speaker's descriptions of routes (scan, viewpoints, start heading, ended-with-STOP); with
    `guard`, the constrained decoding under `guard_bans`."""
    routes = [path_observations(world, scan, path, heading, stop=stopped) for scan, path, heading, stopped in scan_paths]
    states = routes_states(speaker.model, routes)
    bans = [guard_bans(speaker.vocab, scene_truth(world, scan), path, stopped)
            for scan, path, _, stopped in scan_paths] if guard else None
    return describe_states(speaker.model, speaker.vocab, states, beam_size=beam_size, max_len=max_len, bans=bans)


def constrained_words(own: Sequence[str], constrained: Description, claims=None) -> dict:
    """`Report.constrained` of a constrained decoding beside the model's own words: its text, words,
    the indices of its words that differ from the model's (`difflib` opcodes) and its claims."""
    sm = difflib.SequenceMatcher(a=list(own), b=list(constrained.words), autojunk=False)
    changed = sorted({j for tag, _, _, b0, b1 in sm.get_opcodes() if tag != "equal" for j in range(b0, b1)})
    out = {"text": constrained.text, "words": list(constrained.words), "changed_words": changed}
    if claims is not None:
        out["claims"] = [asdict(c) for c in claims]
    return out


def to_report(d: Description, steps: tuple[int, int], mode: str, speaker: str | None = None,
              heads: bool = False, claims=(), constrained: dict | None = None) -> Report:
    """A Report of a Description; `heads` keeps D^l's per-layer/head attention (L, layers, heads, T)."""
    return Report(text=d.text, words=list(d.words), log_probs=np.asarray(d.log_probs, np.float32),
                  route_attention=np.asarray(d.route_attention, np.float32), steps=[int(steps[0]), int(steps[1])],
                  mode=mode, speaker=speaker, claims=list(claims), constrained=constrained,
                  route_attention_heads=d.route_attention_heads if heads else None)


def report_route(trajectory: Sequence[Sequence], report: Report, ended: bool) -> tuple[list[str], float]:
    """(viewpoints, start heading) of the route a report describes: steps s..t of the trajectory, the
    viewpoint reached by a_t included unless a_t is STOP (`ended`)."""
    a, b = report.steps
    path = [p[0] for p in trajectory]
    return (path[a: b + 1] if ended else path[a: b + 2]), float(trajectory[a][1])


def judge(world: World, scan: str, words: Sequence[str], path: Sequence[str], heading: float, ended: bool):
    """The claims of `words` about a route of `scan` (`claims.check_words` on the scan's truth)."""
    return check_words(words, scene_truth(world, scan), path, heading, ended)


def prefix_references(episodes: Sequence, path_index: int) -> list[str]:
    """Reference texts for the reference-path prefix ending at viewpoint `path_index` (mid-route).

    For each instruction of the path whose alignment has a sub-instruction ending exactly there, the
    sub-instructions it covers (`agent.train.prefix_reference`, what D^l is trained on). Empty when no
    alignment has a boundary at `path_index`."""
    from ..agent.train import prefix_reference

    refs = []
    for e in episodes:
        if any(s.end == path_index for s in e.sub_instructions or []):
            ref = prefix_reference(e, path_index)
            if ref:
                refs.append(ref)
    return refs


def visited_regions(world: World, scan: str, path: Sequence[str]) -> list[str | None]:
    return [world.region(scan, vp) for vp in path]
