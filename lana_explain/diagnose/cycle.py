"""Can the agent's words guide someone? Cycle consistency of descriptions (the compatibility view of Zhao
et al. 2021), closing the loop between LANA's two tasks.

- Whole routes: the speaker describes each reference path (greedy, one description per path); every
  follower walks that description from the path's start and heading. Scored against the path: SR (stop
  within 3 m of its end) and nDTW.
- Its own rollouts: the agent's follower walks the human instruction; its speaker describes the route
  it walked; every follower walks that description, scored against the walked route.
- Human references, the ceiling: every follower on the human instructions of the same paths.

BLEU-4 and CIDEr of the whole-route descriptions against the paths' references stand beside them (all of a
path's instructions in the split, as `evaluate` scores them, where the caller gives the split).
"""
from __future__ import annotations

from typing import Callable, Mapping, Sequence

from ..data.episodes import Episode
from ..metrics.navigation import navigation_metrics
from ..metrics.paired import bootstrap_mean

__all__ = ["cycle_consistency", "walk_scores"]


def walk_scores(follower, world, episodes: Sequence[Episode], batch_size: int = 64) -> dict:
    """SR and nDTW (means with 95% intervals by path) of `follower` walking `episodes`' instructions,
    against each episode's path."""
    res = follower.follow(world, episodes, batch_size=batch_size, keep_steps=False)
    scores = [navigation_metrics(r.path, r.episode.path, world.graph(r.episode.scan)) for r in res]
    clusters = [f"{e.scan}/{e.path_id}" for e in episodes]
    out = {"routes": len(episodes)}
    for key, field in (("success_rate", "success"), ("ndtw", "ndtw")):
        b = bootstrap_mean([getattr(s, field) for s in scores], clusters)
        out[key], out[f"{key}_ci"] = b["mean"], b["ci"]
    return out


def _described(speaker, world, routes: Sequence[Episode], batch_size: int) -> list[Episode]:
    from dataclasses import replace

    texts = [d.text or "." for d in speaker.describe(world, routes, batch_size=batch_size)]
    return [replace(r, instruction=t) for r, t in zip(routes, texts)]


def cycle_consistency(agents: Mapping[str, tuple], world, episodes: Sequence[Episode], batch_size: int = 64,
                      tick: Callable[[str], None] | None = None,
                      references: Sequence[Episode] | None = None) -> dict:
    """`agents`: name -> (follower, speaker). Per speaker, its descriptions walked by every follower, on
    whole reference routes and on its own follower's rollouts; and the human references (module docstring).
    BLEU-4 / CIDEr score each path's description against every instruction of that path in `references`
    (the whole split: R2R's three), else in `episodes`."""
    from ..metrics.language import language_metrics

    tick = tick or (lambda label: None)
    paths: dict[str, Episode] = {}
    refs: dict[str, list[str]] = {}
    for e in episodes:
        key = f"{e.scan}/{e.path_id}"
        paths.setdefault(key, e)
        refs.setdefault(key, []).append(e.instruction)
    if references is not None:
        refs = {k: [] for k in paths}
        for e in references:
            key = f"{e.scan}/{e.path_id}"
            if key in refs:
                refs[key].append(e.instruction)
        refs = {k: v or [paths[k].instruction] for k, v in refs.items()}
    routes = list(paths.values())
    followers = {name: f for name, (f, _s) in agents.items()}
    out: dict = {"paths": len(routes), "episodes": len(episodes), "followers": list(followers),
                 "references_per_path": sum(map(len, refs.values())) / len(refs),
                 "human_references": {n: walk_scores(f, world, episodes, batch_size) for n, f in followers.items()},
                 "agents": {}}
    tick("human references")
    for name, (follower, speaker) in agents.items():
        whole = _described(speaker, world, routes, batch_size)
        lang = language_metrics({k: e.instruction for k, e in zip(paths, whole)}, refs, metrics=("bleu_4", "cider"))
        row = {"speaker": speaker.name,
               "whole_routes": {"bleu_4": lang["bleu_4"], "cider": lang["cider"],
                                "followers": {n: walk_scores(f, world, whole, batch_size) for n, f in followers.items()}}}
        walked = follower.follow(world, routes, batch_size=batch_size, keep_steps=False)
        own = [Episode(instr_id=f"{r.episode.instr_id}:rollout", path_id=r.episode.path_id, scan=r.episode.scan,
                       path=r.path, heading=r.episode.heading, instruction="")
               for r in walked if len(r.path) > 1]
        if own:
            described = _described(speaker, world, own, batch_size)
            row["own_rollouts"] = {"rollouts": len(own), "skipped_no_move": len(walked) - len(own),
                                   "followers": {n: walk_scores(f, world, described, batch_size)
                                                 for n, f in followers.items()}}
        else:
            row["own_rollouts"] = {"rollouts": 0, "skipped_no_move": len(walked)}
        out["agents"][name] = row
        tick(name)
    return out
