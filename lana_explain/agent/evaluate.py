"""Run an agent on a split and score it with the field's metrics (navigation and language)."""
from __future__ import annotations

from typing import Sequence

from ..data.episodes import Episode
from ..errors import ConfigError
from ..world.world import World
from .agent import LanaAgent

__all__ = ["evaluate_follow", "evaluate_describe", "evaluate_agent", "NAV_KEYS", "LANG_KEYS"]

NAV_KEYS = ("nav_error", "oracle_error", "success_rate", "oracle_success_rate", "spl", "trajectory_length",
            "ndtw", "sdtw", "cls")
LANG_KEYS = ("bleu_1", "bleu_4", "meteor", "rouge_l", "cider", "spice")


def evaluate_follow(agent: LanaAgent, world: World, episodes: Sequence[Episode], r4r: bool = False,
                    progress: bool = False, batch_size: int = 64) -> tuple[dict, list]:
    """Greedy rollouts; returns (means of the navigation metrics, FollowResults)."""
    from ..metrics.navigation import aggregate_navigation, navigation_metrics

    results = agent.follow(world, episodes, batch_size=batch_size, progress=progress, keep_steps=False)
    scores = [navigation_metrics(r.path, r.episode.path, world.graph(r.episode.scan), r4r=r4r) for r in results]
    return aggregate_navigation(scores), results


def evaluate_describe(agent: LanaAgent, world: World, episodes: Sequence[Episode], beam_size: int = 1,
                      progress: bool = False, batch_size: int = 64) -> tuple[dict, dict]:
    """One description per path (not per instruction), scored against all of that path's references.

    Returns (language metrics, {path key: generated text}).
    """
    from ..metrics.language import language_metrics

    paths: dict = {}
    refs: dict = {}
    for e in episodes:
        key = f"{e.scan}/{e.path_id}"
        paths.setdefault(key, e)
        refs.setdefault(key, []).append(e.instruction)
    keys = list(paths)
    descs = agent.describe(world, [paths[k] for k in keys], beam_size=beam_size, progress=progress,
                           batch_size=batch_size)
    candidates = {k: (d.text or ".") for k, d in zip(keys, descs)}
    return language_metrics(candidates, refs), candidates


def evaluate_agent(agent: LanaAgent, world: World, split: str, task: str = "both", r4r: bool | None = None,
                   limit: int | None = None, beam_size: int = 1, progress: bool = False) -> dict:
    """One JSON-ready dict: navigation keys, language keys (None where not computed), `episodes`."""
    episodes = world.episodes(split)
    if limit is not None:
        episodes = episodes[:limit]
    r4r = split.startswith("r4r_") if r4r is None else r4r
    out: dict = {k: None for k in NAV_KEYS + LANG_KEYS}
    if task == "both":                  # what the agent was trained for: no SR 0 for a speaker-only agent
        task = "both" if len(agent.tasks) == 2 else agent.tasks[0]
    elif task not in agent.tasks:
        raise ConfigError(f"{agent.name} (recipe {agent.recipe}) was trained for {' and '.join(agent.tasks)}, "
                          f"not to {task}; evaluate it with --task {agent.tasks[0]}")
    if task in ("follow", "both"):
        nav, _ = evaluate_follow(agent, world, episodes, r4r=r4r, progress=progress)
        out.update({k: nav[k] for k in NAV_KEYS})
    if task in ("describe", "both"):
        lang, _ = evaluate_describe(agent, world, episodes, beam_size=beam_size, progress=progress)
        out.update({k: lang.get(k) for k in LANG_KEYS})
    out["episodes"] = len(episodes)
    return out
