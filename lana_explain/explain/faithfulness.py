"""How good are the explanations: deletion curves / AOPC (faithfulness) and plausibility on toy houses.

Deletion (Samek et al. 2017; DeYoung et al. 2020): the instruction words (replaced by PAD, the word
attribution baseline) or the panorama views of O_t (features set to zero, the view baseline, on every
token that shows the view) are removed in the order a method ranks them, k = 0..K, and the
probability of the chosen action (or the attribution target's value: `objective`) is read after each removal;
AOPC = mean_{k=1..K} (f_0 - f_k). Higher
is more faithful; a random ranking is the floor. Attention ranks words by D^r's cross-attention of the
chosen token, views by D^r's self-attention of the chosen token over O_t's tokens (summed per view).

Plausibility (toy episodes carry the sub-instruction <-> step alignment): at a step on the reference
path, `aligned_mass` is the share of |scores| on the words of the sub-instruction aligned with that
step, and the pointing game asks whether the top-scored word lies inside it.
"""
from __future__ import annotations

from typing import Callable, Sequence

import numpy as np
import torch

from ..data.episodes import Episode
from ..progress import progress_bar
from .attention import instruction_relevance
from .attribution import OBJECTIVES, expand_args, objective_values, views_problem
from .context import candidate_token, step_context
from .episode import ExplainedEpisode, StepRecord

__all__ = ["FAITHFULNESS_METHODS", "FAITHFULNESS_SUBJECTS", "deletion_curve", "view_deletion_curve", "aopc",
           "aligned_span", "plausibility", "faithfulness_table", "view_relevance"]

FAITHFULNESS_METHODS = ("attention", "integrated_gradients", "saliency", "input_x_gradient", "occlusion", "random")
FAITHFULNESS_SUBJECTS = ("words", "views")


def deletion_curve(model, ctx, ranking: Sequence[int], target: int, k_max: int, objective: str = "prob",
                   contrast: int | None = None) -> np.ndarray:
    """The objective of output `target` (`attribution.OBJECTIVES`: p(target) by default) after removing
    the top-k ranked words, k = 0..k_max: one batched forward."""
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
        p = objective_values(out.logits.float(), target, objective, contrast)
    return p.cpu().numpy()


def view_deletion_curve(model, ctx, ranking: Sequence[int], target: int, k_max: int, objective: str = "prob",
                        contrast: int | None = None) -> np.ndarray:
    """The objective of output `target` (p(target) by default) after zeroing the features of the top-k
    ranked views (every O_t token showing one), k = 0..k_max: one batched forward."""
    views = np.asarray(ctx.observation.token_views)
    k_max = min(k_max, len(ranking))
    n = k_max + 1
    rows = ctx.features.repeat(n, 1, 1)
    for k in range(1, k_max + 1):
        rows[k:, torch.as_tensor(views == int(ranking[k - 1]))] = 0.0
    with torch.no_grad():
        prob = views_problem(model, ctx)
        p = objective_values(prob.forward(rows, *expand_args(prob.args, n)).float(), target, objective, contrast)
    return p.cpu().numpy()


def view_relevance(step: StepRecord, views: Sequence[int], token: int) -> np.ndarray | None:
    """D^r self-attention of S_t's token `token` (index into O_t + STOP) over O_t's tokens, heads and
    layers averaged, summed per panorama view: (36,)."""
    v = step.attention.get("route_decoder_self")
    if v is None:
        return None
    a = v.array[:, :, v.query_index(step.t + token), step.t: step.t + len(views)].mean(axis=(0, 1))
    out = np.zeros(36, np.float64)
    np.add.at(out, np.asarray(views), a)
    return out.astype(np.float32)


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


def _scores(explainer, ep: ExplainedEpisode, ctx, t: int, method: str, subject: str,
            rng: np.random.Generator, objective: str = "prob") -> np.ndarray:
    step = ep.steps[t]
    n = len(ep.episode.words) if subject == "words" else 36
    if method == "random":
        return rng.random(n)
    if method == "attention":
        token = candidate_token(ctx, step.chosen)
        if subject == "views":
            return view_relevance(step, ctx.observation.token_views, token)
        return instruction_relevance(step.attention, token)[:n]
    return explainer.attribute(ep, t, method, subject, store=False, objective=objective).scores[:n]


def faithfulness_table(explainer, episodes: Sequence[Episode], methods: Sequence[str] = FAITHFULNESS_METHODS,
                       k_max: int = 10, steps_per_episode: int | None = None, seed: int = 0,
                       progress: bool = False, on_episode: Callable[[ExplainedEpisode], None] | None = None,
                       subject: str = "words", objective: str = "prob") -> dict:
    """method -> {"aopc", "aligned_mass", "pointing_game", "steps", "aligned_steps", "deletion_curve", "target"}.

    `objective` (`attribution.OBJECTIVES`) is both what every attribution explains and what the deletion
    curve reads, so a method is scored on the target it ranked for: p(chosen) by default; with
    contrast:reference only the steps whose chosen action is not the reference one count.

    `subject`: "words" (the instruction) or "views" (the 36 views of O_t; no plausibility there: the
    alignment is between words and steps, so aligned_mass and pointing_game are None).
    `deletion_curve`: mean p(target) after removing k = 0..k_max words (views), over the steps with at
    least k_max of them.

    Every method ranks the same steps (the agent's own rollout; all steps, or the first
    `steps_per_episode`); plausibility is averaged over the steps that have an aligned sub-instruction."""
    if subject not in FAITHFULNESS_SUBJECTS:
        raise ValueError(f"faithfulness subject must be one of {', '.join(FAITHFULNESS_SUBJECTS)}, not {subject!r}")
    if objective not in OBJECTIVES:
        raise ValueError(f"faithfulness target must be one of {', '.join(OBJECTIVES)}, not {objective!r}")
    delete = deletion_curve if subject == "words" else view_deletion_curve
    rng = np.random.default_rng(seed)
    acc = {m: {"aopc": [], "aligned_mass": [], "pointing_game": [], "curves": []} for m in methods}
    model = explainer.agent.model
    with progress_bar(total=len(episodes), desc="faithfulness", unit="episode", disable=not progress,
                      leave=False) as bar:
        for e in episodes:
            ep = explainer.run(e)
            if on_episode:
                on_episode(ep)
            steps = ep.steps[:steps_per_episode] if steps_per_episode else ep.steps
            for step in steps:
                if objective == "contrast:reference" and step.chosen == explainer.reference_option(step, e):
                    continue
                ctx = step_context(model, explainer.agent.vocab, explainer.world, e, ep.trajectory, step.t)
                target = candidate_token(ctx, step.chosen)
                other = explainer.contrast_index(step, step.chosen, objective, e)
                contrast = None if other is None else candidate_token(ctx, other)
                span = aligned_span(ep, step) if subject == "words" else None
                for m in methods:
                    bar.set_postfix_str(f"{e.instr_id} step {step.t}: {m}", refresh=False)
                    scores = np.asarray(_scores(explainer, ep, ctx, step.t, m, subject, rng, objective), np.float64)
                    order = np.argsort(-(np.abs(scores) if m in ("saliency", "attention") else scores), kind="stable")
                    curve = delete(model, ctx, order, target, k_max, objective, contrast)
                    acc[m]["aopc"].append(aopc(curve))
                    if len(curve) == k_max + 1:
                        acc[m]["curves"].append(curve)
                    if span is not None:
                        mass, hit = plausibility(scores, span)
                        acc[m]["aligned_mass"].append(mass)
                        acc[m]["pointing_game"].append(hit)
            bar.update(1)
    out = {}
    for m, v in acc.items():
        out[m] = {"aopc": float(np.mean(v["aopc"])) if v["aopc"] else None,
                  "aligned_mass": float(np.mean(v["aligned_mass"])) if v["aligned_mass"] else None,
                  "pointing_game": float(np.mean(v["pointing_game"])) if v["pointing_game"] else None,
                  "steps": len(v["aopc"]), "aligned_steps": len(v["aligned_mass"]),
                  "deletion_curve": np.mean(v["curves"], axis=0).round(6).tolist() if v["curves"] else None,
                  "target": objective}
    return out
