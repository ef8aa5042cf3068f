"""Run an agent on a split and score it with the field's metrics (navigation and language)."""
from __future__ import annotations

from typing import Sequence

from ..data.episodes import Episode
from ..errors import ConfigError
from ..world.world import World
from .agent import LanaAgent

__all__ = ["evaluate_follow", "evaluate_describe", "evaluate_agent", "instruction_use", "INSTRUCTION_VARIANTS",
           "NAV_KEYS", "LANG_KEYS"]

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
                      progress: bool = False, batch_size: int = 64,
                      metrics: Sequence[str] | None = None) -> tuple[dict, dict]:
    """One description per path (not per instruction), scored against all of that path's references.

    Returns (language metrics — all, or only `metrics` —, {path key: generated text}).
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
    return language_metrics(candidates, refs, metrics=metrics), candidates


def evaluate_agent(agent: LanaAgent, world: World, split: str, task: str = "both", r4r: bool | None = None,
                   limit: int | None = None, beam_size: int = 1, progress: bool = False) -> dict:
    """One JSON-ready dict: navigation keys, language keys (None where not computed), `episodes`."""
    from ..arguments import require_str

    episodes = world.episodes(require_str(split, "split", "evaluate_agent"))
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


#: what `instruction_use` replaces the instructions with
INSTRUCTION_VARIANTS = ("real", "blind", "shuffled")


def instruction_use(agent: LanaAgent, world: World, episodes: Sequence[Episode], seed: int = 0,
                    batch_size: int = 64) -> dict:
    """Does the follower read the instruction? Teacher-forced next-action accuracy along the reference
    paths with the real instructions, with none ("blind": one word, "walk"), and with another episode's
    ("shuffled", a seeded permutation); plus E^l's collapse: the mean pairwise cosine of x̄'s word
    states (1.0 = every word encoded as the same vector).

    An agent that ignores language scores the same on all three; `uses_instruction` = real - blind.
    """
    import dataclasses

    import numpy as np
    import torch

    from .follow import FollowRollout, action_targets, instruction_tensors, teacher_actions

    if "follow" not in agent.tasks:
        raise ConfigError(f"{agent.name} (recipe {agent.recipe}) was trained for {' and '.join(agent.tasks)}, "
                          "not to follow: instruction_use needs a follower")
    from ..arguments import require_episodes

    agent._check_features(world)
    episodes = require_episodes(episodes, "episodes", "instruction_use")
    if len(episodes) < 2:
        raise ConfigError("instruction_use needs at least 2 episodes (one to shuffle with)")
    model, vocab = agent.model, agent.vocab
    perm = np.random.default_rng(seed).permutation(len(episodes))
    perm = np.where(perm == np.arange(len(episodes)), np.roll(perm, 1), perm)   # no episode keeps its own
    variants = {"real": episodes,
                "blind": [dataclasses.replace(e, instruction="walk") for e in episodes],
                "shuffled": [dataclasses.replace(e, instruction=episodes[int(j)].instruction)
                             for e, j in zip(episodes, perm)]}
    out: dict = {"episodes": len(episodes)}
    was_training = model.training
    model.eval()
    try:
        with torch.no_grad():
            for name, eps in variants.items():
                right, total = 0, 0
                for i in range(0, len(eps), batch_size):
                    def policy(logits, rollout):
                        nonlocal right, total
                        tgt = action_targets(rollout.current_observations, teacher_actions(world, rollout),
                                             logits.shape[-1] - 1).to(logits.device)
                        free = ~rollout.forced
                        right += int((logits.argmax(-1) == tgt)[free].sum())
                        total += int(free.sum())
                        return tgt
                    FollowRollout(model, vocab, world, eps[i:i + batch_size], policy=policy, keep_steps=False).run()
                out[f"{name}_accuracy"] = right / max(total, 1)
            cos = []
            for i in range(0, len(episodes), batch_size):
                cfg = model.config
                tokens = instruction_tensors(vocab, [e.instruction for e in episodes[i:i + batch_size]],
                                             cfg.max_words, cfg.pad_id, device=next(model.parameters()).device)
                enc = model.encode_instruction(tokens)              # x̄, as a rollout encodes it
                h = torch.nn.functional.normalize(enc.hidden, dim=-1)
                for row, m in zip(h, enc.mask):
                    x = row[m]
                    n = len(x)
                    if n > 1:
                        cos.append(float(((x @ x.T).sum() - n) / (n * (n - 1))))
            out["word_state_cosine"] = float(np.mean(cos)) if cos else float("nan")
    finally:
        model.train(was_training)
    out["uses_instruction"] = out["real_accuracy"] - out["blind_accuracy"]
    return out
