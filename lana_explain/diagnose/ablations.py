"""Token-class ablations: what the follower relies on (Zhu et al. 2022), each beside its control.

For every class of `token_classes` the instructions are run masked and replaced, and the control masks
as many words at random (`CONTROL_SEEDS` draws, averaged per episode). Per variant: SR and SPL of the
greedy rollouts, and teacher-forced next-action accuracy along the reference path; each against the
unmasked run and against the control by a paired bootstrap over paths.
"""
from __future__ import annotations

import random
from typing import Callable, Sequence

import numpy as np
import torch

from ..data.episodes import Episode
from ..data.vocab import tokenize
from ..metrics.navigation import navigation_metrics
from ..metrics.paired import paired_bootstrap
from .token_classes import TOKEN_CLASSES, ablated_ids, class_pools, class_positions, random_positions

__all__ = ["token_ablations", "follow_scores", "CONTROL_SEEDS", "ABLATION_METRICS"]

CONTROL_SEEDS = 5
ABLATION_METRICS = ("success_rate", "spl", "tf_accuracy")


def _tensor(rows: Sequence[Sequence[int]], pad_id: int, max_words: int) -> torch.Tensor:
    rows = [list(r[:max_words]) or [pad_id] for r in rows]
    t = torch.full((len(rows), max(len(r) for r in rows)), pad_id, dtype=torch.long)
    for i, r in enumerate(rows):
        t[i, :len(r)] = torch.tensor(r, dtype=torch.long)
    return t


@torch.no_grad()
def follow_scores(agent, world, episodes: Sequence[Episode], id_rows: Sequence[Sequence[int]],
                  batch_size: int = 64, max_actions: int = 15, tick: Callable[[str], None] | None = None
                  ) -> dict[str, np.ndarray]:
    """Per episode, with the instructions given as word ids: success and SPL of the greedy rollout, and
    the share of reference-path steps where the argmax action is the expert's (teacher forcing)."""
    from ..agent.follow import FollowRollout, action_targets, teacher_actions

    model, cfg = agent.model, agent.model.config
    model.eval()
    n = len(episodes)
    success, spl, right, total = np.zeros(n), np.zeros(n), np.zeros(n), np.zeros(n)
    for s in range(0, n, batch_size):
        eps = list(episodes[s:s + batch_size])
        tokens = _tensor(id_rows[s:s + batch_size], cfg.pad_id, cfg.max_words)
        res = FollowRollout(model, agent.vocab, world, eps, max_actions=max_actions, keep_steps=False,
                            instruction_tokens=tokens).run()
        for j, r in enumerate(res):
            m = navigation_metrics(r.path, r.episode.path, world.graph(r.episode.scan))
            success[s + j], spl[s + j] = m.success, m.spl

        def policy(logits, rollout, s=s):
            tgt = action_targets(rollout.current_observations, teacher_actions(world, rollout),
                                 logits.shape[-1] - 1).to(logits.device)
            hit = (logits.argmax(-1) == tgt).tolist()
            for j, i in enumerate(rollout.active):
                if not bool(rollout.forced[j]):
                    right[s + i] += hit[j]
                    total[s + i] += 1
            return tgt

        FollowRollout(model, agent.vocab, world, eps, max_actions=max_actions, policy=policy, keep_steps=False,
                      instruction_tokens=tokens).run()
        if tick:
            tick(f"rollouts {min(s + batch_size, n)}/{n}")
    return {"success_rate": success, "spl": spl, "tf_accuracy": right / np.maximum(total, 1),
            "tf_steps": (right, total)}


def _means(scores: dict) -> dict:
    return {k: float(np.mean(scores[k])) for k in ABLATION_METRICS}


def _versus(a: dict, b: dict, clusters: Sequence[str], seed: int) -> dict:
    return {k: paired_bootstrap(a[k], b[k], clusters, seed=seed) for k in ABLATION_METRICS}


def token_ablations(agent, world, episodes: Sequence[Episode], classes: Sequence[str] = TOKEN_CLASSES,
                    seeds: int = CONTROL_SEEDS, seed: int = 0, batch_size: int = 128,
                    tick: Callable[[str], None] | None = None) -> dict:
    """The ablation table of one follower over `episodes` (module docstring). Every variant's rows run
    in the same batches (a rollout step costs nearly the same for 12 rows as for 128); `tick(label)` is
    called after each batch (progress)."""
    vocab, cfg = agent.vocab, agent.model.config
    words = [tokenize(e.instruction)[:cfg.max_words] for e in episodes]
    clusters = [f"{e.scan}/{e.path_id}" for e in episodes]
    pools = class_pools(vocab, classes)
    variants: dict[tuple[str, str], list[list[int]]] = {("none", "none"): [vocab.encode(w) for w in words]}
    counts: dict[str, list[int]] = {}
    for c in classes:
        positions = [class_positions(w, c) for w in words]
        counts[c] = [len(p) for p in positions]
        for k in range(seeds):
            variants[(c, f"control{k}")] = [
                ablated_ids(vocab, w, random_positions(w, len(p), random.Random(f"{seed}/{k}/{e.instr_id}")), "mask")
                for w, p, e in zip(words, positions, episodes)]
        for mode in ("mask", "replace"):
            variants[(c, mode)] = [ablated_ids(vocab, w, p, mode, random.Random(f"{seed}/{mode}/{e.instr_id}"), pools[c])
                                   for w, p, e in zip(words, positions, episodes)]
    keys = list(variants)
    n = len(episodes)
    flat = follow_scores(agent, world, list(episodes) * len(keys), [r for k in keys for r in variants[k]],
                         batch_size=batch_size, tick=tick)
    got = {k: {m: flat[m][i * n:(i + 1) * n] for m in ABLATION_METRICS} for i, k in enumerate(keys)}
    base = got[("none", "none")]
    out: dict = {"episodes": n, "paths": len(set(clusters)), "scans": len({e.scan for e in episodes}),
                 "control_seeds": seeds, "unmasked": _means(base), "classes": {}}
    for c in classes:
        control = {m: np.mean([got[(c, f"control{k}")][m] for k in range(seeds)], axis=0) for m in ABLATION_METRICS}
        row: dict = {"words_per_instruction": float(np.mean(counts[c])),
                     "instructions_with_class": int(sum(1 for k in counts[c] if k)), "pool": len(pools[c]),
                     "control": {**_means(control), "vs_unmasked": _versus(control, base, clusters, seed)}}
        for mode in ("mask", "replace"):
            row[mode] = {**_means(got[(c, mode)]), "vs_unmasked": _versus(got[(c, mode)], base, clusters, seed),
                         "vs_control": _versus(got[(c, mode)], control, clusters, seed)}
        out["classes"][c] = row
    return out
