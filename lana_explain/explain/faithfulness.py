"""How good are the explanations: deletion curves / AOPC (faithfulness) and plausibility on toy houses.

Deletion (Samek et al. 2017; DeYoung et al. 2020): the instruction words are removed (replaced by PAD,
the attribution baseline) in the order a method ranks them, k = 0..K, and the probability of the
chosen action is read after each removal; AOPC = mean_{k=1..K} (p_0 - p_k). Higher is more faithful;
a random ranking is the floor.

Plausibility (toy episodes carry the sub-instruction <-> step alignment): at a step on the reference
path, `aligned_mass` is the share of |scores| on the words of the sub-instruction aligned with that
step, and the pointing game asks whether the top-scored word lies inside it.
"""
from __future__ import annotations

from typing import Callable, Sequence

import numpy as np
import torch
from tqdm.auto import tqdm

from ..data.episodes import Episode
from .attention import instruction_relevance
from .context import candidate_token, step_context
from .episode import ExplainedEpisode, StepRecord

__all__ = ["FAITHFULNESS_METHODS", "deletion_curve", "aopc", "aligned_span", "plausibility", "faithfulness_table"]

FAITHFULNESS_METHODS = ("attention", "integrated_gradients", "saliency", "input_x_gradient", "occlusion", "random")


def deletion_curve(model, ctx, ranking: Sequence[int], target: int, k_max: int) -> np.ndarray:
    """p(target) after removing the top-k ranked words, k = 0..k_max: one batched forward."""
    tokens = ctx.tokens
    pad = model.config.pad_id
    k_max = min(k_max, len(ranking))
    rows = tokens.repeat(k_max + 1, 1)
    for k in range(1, k_max + 1):
        rows[k:, int(ranking[k - 1])] = pad
    n = k_max + 1
    with torch.no_grad():
        enc = model.encode_instruction(rows, mask=ctx.instruction_mask.expand(n, -1))
        obs = model.embed_observation(ctx.features, ctx.angles, ctx.step, navigable=ctx.candidate_mask)
        step_tokens = model.encode_step(ctx.history, ctx.history_mask, obs, ctx.obs_mask)   # shared by the n rows
        out = model.follow_step(enc.hidden, ctx.instruction_mask.expand(n, -1), ctx.history, ctx.history_mask,
                                obs, ctx.obs_mask, ctx.candidate_mask.expand(n, -1), encoded=step_tokens)
        p = torch.softmax(out.logits.float(), -1)[:, target]
    return p.cpu().numpy()


def aopc(curve: np.ndarray) -> float:
    return float(np.mean(curve[0] - curve[1:])) if len(curve) > 1 else 0.0


def aligned_span(ep: ExplainedEpisode, step: StepRecord) -> tuple[int, int] | None:
    """[a, b) word span of the sub-instruction aligned with a step on the reference path, if any."""
    info = ep.episode
    idx = [i for i, v in enumerate(info.path) if v == step.viewpoint]
    if not idx or not info.sub_instructions:
        return None
    i = min(idx, key=lambda j: abs(j - step.t))
    j = info.sub_instruction_at(i)
    if j is None:
        return None
    a, b = info.sub_instructions[j]["words"]
    return (a, b) if b > a else None


def plausibility(scores: np.ndarray, span: tuple[int, int]) -> tuple[float, float]:
    """(aligned mass, pointing-game hit) of word scores for the aligned span [a, b)."""
    s = np.abs(np.asarray(scores, np.float64))
    total = s.sum()
    a, b = span
    mass = float(s[a:b].sum() / total) if total > 0 else 0.0
    hit = float(a <= int(np.argmax(s)) < b) if total > 0 else 0.0
    return mass, hit


def _scores(explainer, ep: ExplainedEpisode, t: int, method: str, rng: np.random.Generator) -> np.ndarray:
    step = ep.steps[t]
    n = len(ep.episode.words)
    if method == "random":
        return rng.random(n)
    if method == "attention":
        return instruction_relevance(step.attention, 36 + step.chosen)[:n]
    return explainer.attribute(ep, t, method, "words", store=False).scores[:n]


def faithfulness_table(explainer, episodes: Sequence[Episode], methods: Sequence[str] = FAITHFULNESS_METHODS,
                       k_max: int = 10, steps_per_episode: int | None = None, seed: int = 0,
                       progress: bool = False, on_episode: Callable[[ExplainedEpisode], None] | None = None) -> dict:
    """method -> {"aopc", "aligned_mass", "pointing_game", "steps", "aligned_steps", "deletion_curve"}.

    `deletion_curve`: mean p(target) after removing k = 0..k_max words, over the steps with at least
    k_max words.

    Every method ranks the same steps (the agent's own rollout; all steps, or the first
    `steps_per_episode`); plausibility is averaged over the steps that have an aligned sub-instruction."""
    rng = np.random.default_rng(seed)
    acc = {m: {"aopc": [], "aligned_mass": [], "pointing_game": [], "curves": []} for m in methods}
    model = explainer.agent.model
    for e in tqdm(episodes, desc="faithfulness", disable=not progress, leave=False):
        ep = explainer.run(e)
        if on_episode:
            on_episode(ep)
        steps = ep.steps[:steps_per_episode] if steps_per_episode else ep.steps
        for step in steps:
            ctx = step_context(model, explainer.agent.vocab, explainer.world, e, ep.trajectory, step.t)
            target = candidate_token(ctx, step.chosen)
            span = aligned_span(ep, step)
            for m in methods:
                scores = np.asarray(_scores(explainer, ep, step.t, m, rng), np.float64)
                order = np.argsort(-(np.abs(scores) if m in ("saliency", "attention") else scores), kind="stable")
                curve = deletion_curve(model, ctx, order, target, k_max)
                acc[m]["aopc"].append(aopc(curve))
                if len(curve) == k_max + 1:
                    acc[m]["curves"].append(curve)
                if span is not None:
                    mass, hit = plausibility(scores, span)
                    acc[m]["aligned_mass"].append(mass)
                    acc[m]["pointing_game"].append(hit)
    out = {}
    for m, v in acc.items():
        out[m] = {"aopc": float(np.mean(v["aopc"])) if v["aopc"] else None,
                  "aligned_mass": float(np.mean(v["aligned_mass"])) if v["aligned_mass"] else None,
                  "pointing_game": float(np.mean(v["pointing_game"])) if v["pointing_game"] else None,
                  "steps": len(v["aopc"]), "aligned_steps": len(v["aligned_mass"]),
                  "deletion_curve": np.mean(v["curves"], axis=0).round(6).tolist() if v["curves"] else None}
    return out
