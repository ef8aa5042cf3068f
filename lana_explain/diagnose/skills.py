"""Success per phenomenon (NavNuances 2024), with labels the toy generator wrote, and its paired descriptions.

Every episode of a toy world is labelled with the `PHENOMENA` its instruction carries, exactly as the
generator wrote them (`toy2_phenomena`). Per phenomenon: SR of the episodes that carry it and of those that
do not, each with a 95% bootstrap interval by path (the two groups differ in more than the phenomenon).
The paired view holds the path fixed: for `PAIRABLE_PHENOMENA`, the same path and seed described again
with that phenomenon's facts removed ("without"), and SR with - SR without by a paired bootstrap; only
episodes whose instruction carries it and whose "without" text does not are paired.
"""
from __future__ import annotations

from dataclasses import replace
from typing import Callable, Sequence

import numpy as np

from ..data.episodes import Episode
from ..errors import ConfigError
from ..metrics.navigation import navigation_metrics
from ..metrics.paired import bootstrap_mean, paired_bootstrap

__all__ = ["episode_labels", "skill_success", "success_of"]


def episode_labels(world, episodes: Sequence[Episode]) -> dict[str, list[str]]:
    """instr_id -> its phenomena (sorted), as the toy generator wrote them."""
    from ..world.toy2.world import toy2_phenomena

    return {e.instr_id: sorted(toy2_phenomena(world, e)[0]) for e in episodes}


def success_of(agent, world, episodes: Sequence[Episode], batch_size: int = 64) -> np.ndarray:
    """1/0 per episode: the greedy rollout stops within 3 m of the goal."""
    res = agent.follow(world, episodes, batch_size=batch_size, keep_steps=False)
    return np.array([navigation_metrics(r.path, r.episode.path, world.graph(r.episode.scan)).success for r in res])


def skill_success(agent, world, episodes: Sequence[Episode], seed: int = 0, batch_size: int = 64,
                  tick: Callable[[str], None] | None = None) -> dict:
    """SR per phenomenon with and without it, and on the paired descriptions (module docstring)."""
    from ..world.toy2.language import PAIRABLE_PHENOMENA, PHENOMENA
    from ..world.toy2.world import toy2_phenomena

    try:
        labels = episode_labels(world, episodes)
    except ConfigError as exc:
        return {"available": False, "reason": str(exc)}
    success = success_of(agent, world, episodes, batch_size)
    if tick:
        tick("episodes")
    clusters = [f"{e.scan}/{e.path_id}" for e in episodes]
    out: dict = {"available": True, "episodes": len(episodes), "success_rate": float(success.mean()),
                 "phenomena": {}, "labels": labels}
    pairs: dict[str, list[tuple[int, Episode]]] = {p: [] for p in PAIRABLE_PHENOMENA}
    for i, e in enumerate(episodes):
        for p in PAIRABLE_PHENOMENA:
            if p in labels[e.instr_id]:
                tags, text = toy2_phenomena(world, e, without=p)
                if p not in tags:
                    pairs[p].append((i, replace(e, instruction=text, extra={**e.extra, "without": p})))
    flat = [x for p in PAIRABLE_PHENOMENA for x in pairs[p]]
    without = success_of(agent, world, [e for _, e in flat], batch_size) if flat else np.zeros(0)
    if tick:
        tick("paired descriptions")
    k = 0
    for p in PHENOMENA:
        has = [i for i, e in enumerate(episodes) if p in labels[e.instr_id]]
        lacks = sorted(set(range(len(episodes))) - set(has))
        row: dict = {"with": _group(success, clusters, has, seed), "without": _group(success, clusters, lacks, seed)}
        if p in pairs:
            got = pairs[p]
            w = without[k:k + len(got)]
            k += len(got)
            row["paired"] = (paired_bootstrap([success[i] for i, _ in got], w, [clusters[i] for i, _ in got], seed=seed)
                             if got else {"episodes": 0})
            row["paired_examples"] = [{"instr_id": e.instr_id, "with": episodes[i].instruction, "without": e.instruction}
                                      for i, e in got[:3]]
        out["phenomena"][p] = row
    return out


def _group(success: np.ndarray, clusters: Sequence[str], idx: Sequence[int], seed: int) -> dict:
    if not idx:
        return {"episodes": 0, "success_rate": None}
    b = bootstrap_mean([success[i] for i in idx], [clusters[i] for i in idx], seed=seed)
    return {"episodes": len(idx), "paths": b["clusters"], "success_rate": b["mean"], "ci": b["ci"]}
