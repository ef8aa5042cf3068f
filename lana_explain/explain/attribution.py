"""Attributions with Captum: a registry of methods by string id, and the three things they explain.

Subjects (what the scores are over):
- ``words``: the instruction words, for an action logit of D^r/F^r at step t. Gradient and path
  methods attach to the word-embedding module (`LayerIntegratedGradients`, `LayerGradientXActivation`)
  with the token ids as input; perturbation methods replace a word's id by PAD.
- ``views``: the 36 panorama views of O_t (a candidate token counts with the view it shows), for the
  same logit; inputs are the raw view features, the baseline zeros.
- ``route``: the route steps r_1..r_T, for one report word's log q_l under D^l (teacher-forced).

Methods are registered by id (`register_method`), listed by `list_methods()`; Captum does the
arithmetic, this module only says what the input, baseline, target and interpretable features are.
Any Captum attribution class registers in one line: the forward is an `nn.Module` (for the methods
that hook modules: DeepLift, GuidedBackprop), and a gradient method with no layer variant attributes
words through their embeddings (inputs E(x), baseline E(PAD) = 0) instead of the token ids.
IG's interpolation points run through the model in batches of `internal_batch_size` (Captum's knob),
so memory stays bounded at any ``n_steps``.
"""
from __future__ import annotations

from dataclasses import dataclass, field, replace
from typing import Any, Callable

import numpy as np
import torch
from captum.attr import (FeatureAblation, InputXGradient, IntegratedGradients, LayerGradientXActivation,
                         LayerIntegratedGradients, Occlusion, Saliency, ShapleyValueSampling)

from ..errors import ConfigError
from ..resources import rows_that_fit, saved_bytes_and_output
from .episode import Attribution

__all__ = ["AttributionMethod", "AttributionProblem", "register_method", "list_methods", "get_method",
           "attribute", "SUBJECTS", "OBJECTIVES", "objective_values", "words_problem", "views_problem", "route_problem"]

SUBJECTS = ("words", "views", "route")
from .objectives import OBJECTIVES  # noqa: E402  (what an attribution explains: names only)


@dataclass(frozen=True)
class AttributionMethod:
    """A Captum method under an id. family: "path" (baseline + n_steps, convergence delta), "baseline"
    (a baseline, no points: DeepLift, GradientShap; delta as for path), "gradient" (no baseline) or
    "perturbation" (baseline + interpretable-feature mask, no gradients)."""

    id: str
    captum_class: type
    family: str
    layer_class: type | None = None            # the layer variant used for word embeddings
    init_kwargs: dict = field(default_factory=dict)
    layer_init_kwargs: dict = field(default_factory=dict)
    call_kwargs: dict = field(default_factory=dict)
    absolute: bool = False                      # report |attribution| (saliency)
    description: str = ""


_METHODS: dict[str, AttributionMethod] = {}
FAMILIES = ("path", "baseline", "gradient", "perturbation")


def register_method(id: str, captum_class: type, family: str, *, layer_class: type | None = None,
                    init_kwargs: dict | None = None, call_kwargs: dict | None = None, absolute: bool = False,
                    description: str = "", layer_init_kwargs: dict | None = None) -> AttributionMethod:
    """Make a Captum method available by `id` (one line per method)."""
    if family not in FAMILIES:
        raise ConfigError(f"attribution family must be one of {', '.join(FAMILIES)}, not {family!r}")
    m = AttributionMethod(id, captum_class, family, layer_class, dict(init_kwargs or {}),
                          dict(layer_init_kwargs or {}), dict(call_kwargs or {}), absolute, description)
    _METHODS[id] = m
    return m


def list_methods() -> list[str]:
    return sorted(_METHODS)


def get_method(id: str) -> AttributionMethod:
    try:
        return _METHODS[id]
    except KeyError:
        raise ConfigError(f"unknown attribution method {id!r}; available: {', '.join(list_methods())}") from None


register_method("integrated_gradients", IntegratedGradients, "path", layer_class=LayerIntegratedGradients,
                description="Integrated Gradients (Sundararajan et al. 2017), Gauss-Legendre points")
register_method("saliency", Saliency, "gradient", layer_class=LayerGradientXActivation,
                layer_init_kwargs={"multiply_by_inputs": False}, absolute=True,
                description="|gradient| (Simonyan et al. 2014)")
register_method("input_x_gradient", InputXGradient, "gradient", layer_class=LayerGradientXActivation,
                description="input × gradient")
register_method("occlusion", Occlusion, "perturbation", description="drop in the target when a feature is occluded")
register_method("feature_ablation", FeatureAblation, "perturbation",
                description="drop in the target when one interpretable feature is set to its baseline")
register_method("shapley_value_sampling", ShapleyValueSampling, "perturbation", call_kwargs={"n_samples": 8},
                description="sampled Shapley values over interpretable features")


@dataclass
class AttributionProblem:
    """What is explained: forward(inputs, *args) -> (B, n_out); inputs (1, N[, D]); feature groups."""

    subject: str
    forward: Callable[..., torch.Tensor]
    inputs: torch.Tensor
    baseline: torch.Tensor | int | float
    baseline_label: str
    args: tuple
    feature_mask: torch.Tensor                   # like inputs, int64 group ids 0..n_features-1
    labels: list[str]
    layer: torch.nn.Module | None = None         # word embeddings: layer methods attach here
    word: int | None = None
    model: torch.nn.Module | None = None         # whose parameters a memory estimate leaves out
    embedded_forward: Callable[..., torch.Tensor] | None = None   # forward(layer(inputs), *args), for methods
                                                                 # with no layer variant

    def through_layer(self) -> "AttributionProblem":
        """The same problem with `layer`'s output as the input (words: embeddings (1, L, d))."""
        with torch.no_grad():
            x = self.layer(self.inputs).detach()
            base = self.layer(_baseline_input(self)).detach()
        return AttributionProblem(self.subject, self.embedded_forward, x, base, self.baseline_label, self.args,
                                  self.feature_mask[..., None].expand(x.shape).contiguous(), self.labels, None,
                                  self.word, self.model)

    @property
    def n_features(self) -> int:
        return len(self.labels)


def _group(scores: torch.Tensor, mask: torch.Tensor, n: int, mean: bool = False) -> np.ndarray:
    """Sum (or mean) of element scores per interpretable feature."""
    s = scores.detach().double().reshape(-1)
    m = mask.reshape(-1).to(s.device)
    out = torch.zeros(n, dtype=torch.float64, device=s.device).index_add_(0, m, s)
    if mean:
        out = out / torch.bincount(m, minlength=n).clamp(min=1).double()
    return out.cpu().numpy().astype(np.float32)


#: |delta| below this (in the target's units) counts as converged whatever the gap (`attribute(tolerance=...)`)
DELTA_FLOOR = 0.01


def objective_values(logits: torch.Tensor, target: int, objective: str = "logit",
                     contrast: int | None = None) -> torch.Tensor:
    """(B,) the objective (`OBJECTIVES`) of output `target` from logits (B, n): logit, softmax
    probability, or logit(target) - logit(contrast) for either contrast."""
    if objective == "logit":
        return logits[:, target]
    if objective == "prob":
        return torch.softmax(logits.float(), -1)[:, target]
    if objective not in OBJECTIVES:
        raise ConfigError(f"attribution target must be one of {', '.join(OBJECTIVES)}, not {objective!r}")
    if contrast is None or contrast == target:
        raise ConfigError(f"target {objective} needs an output other than {target} to contrast with")
    return logits[:, target] - logits[:, contrast]


def _objective_problem(p: AttributionProblem, target: int, objective: str, contrast: int | None) -> AttributionProblem:
    """The same problem whose forward returns (B, 1): the objective of output `target`."""
    def wrap(f):
        if f is None:
            return None
        return lambda *a, **kw: objective_values(f(*a, **kw), target, objective, contrast)[:, None]

    return replace(p, forward=wrap(p.forward), embedded_forward=wrap(p.embedded_forward))


def attribute(problem: AttributionProblem, target: int, method: str = "integrated_gradients", *,
              target_label: str = "", n_steps: int = 50, internal_batch_size: int | None = 64,
              tolerance: float | None = None, max_n_steps: int = 1024, objective: str = "logit",
              contrast: int | None = None, contrast_label: str | None = None, **kwargs: Any) -> Attribution:
    """Scores of `method` for output `target` over the problem's interpretable features, explaining its
    `objective` (`OBJECTIVES`; the contrasts against output `contrast`).

    Path methods (only they have points) with a `tolerance`: while the convergence delta exceeds tolerance * |F(x) - F(x')| +
    `DELTA_FLOOR`, the points are doubled (up to `max_n_steps`); the result records the points used.
    Route attributions need it: E^r starts with a LayerNorm, so along alpha * r (zero baseline) the
    output hardly moves until alpha is tiny, and 32 points miss that spike."""
    if objective != "logit" and problem.subject == "route":
        raise ConfigError(f"route attributions explain a report word's log q_l; target {objective!r} is for "
                          "words and views")
    p, out = (problem, target) if objective == "logit" else (_objective_problem(problem, target, objective, contrast), 0)
    a = _attribute_once(p, out, method, target_label, n_steps, internal_batch_size, **kwargs)
    doubles = get_method(method).family == "path"          # "baseline" methods have a delta but no points
    while (doubles and tolerance is not None and a.delta is not None and n_steps < max_n_steps
           and abs(a.delta) > tolerance * abs(a.target_value - a.baseline_value) + DELTA_FLOOR):
        n_steps = min(2 * n_steps, max_n_steps)
        a = _attribute_once(p, out, method, target_label, n_steps, internal_batch_size, **kwargs)
    if objective != "logit":
        a = replace(a, target=int(target), objective=objective, contrast=contrast, contrast_label=contrast_label)
    return a


class _Forward(torch.nn.Module):
    """A problem's forward as a module holding the model (Captum's DeepLift, GuidedBackprop hook modules)."""

    def __init__(self, fn: Callable[..., torch.Tensor], model: torch.nn.Module | None) -> None:
        super().__init__()
        self.fn = fn
        self.model = model

    def forward(self, *args):
        return self.fn(*args)


def _attribute_once(problem: AttributionProblem, target: int, method: str, target_label: str, n_steps: int,
                    internal_batch_size: int | None, **kwargs: Any) -> Attribution:
    m = get_method(method)
    p = problem
    if p.layer is not None and m.layer_class is None and m.family != "perturbation":
        if p.embedded_forward is None:
            raise ConfigError(f"{m.id} has no layer variant and {p.subject} have no embedding forward")
        p = p.through_layer()
    call = {**m.call_kwargs, **kwargs}
    with_delta = m.family in ("path", "baseline")
    target_value, baseline_value, row_bytes = _end_values(p, target, with_delta)
    forward = _Forward(p.forward, p.model)
    with torch.enable_grad():
        delta = None
        mask_mean = False
        if m.family == "perturbation":
            algo = m.captum_class(forward, **m.init_kwargs)
            if m.captum_class is Occlusion:
                # one window per token row (a word, an O_t token, a route step); each element of the window
                # carries the window's drop, so a feature's score is the sum of its tokens' drops
                window = (1,) + tuple(p.inputs.shape[2:])
                raw = algo.attribute(p.inputs, sliding_window_shapes=window, strides=window, baselines=p.baseline,
                                     target=target, additional_forward_args=p.args, **call)
                raw = raw / float(np.prod(window))
            else:
                raw = algo.attribute(p.inputs, baselines=p.baseline, target=target, additional_forward_args=p.args,
                                     feature_mask=p.feature_mask, **call)
                mask_mean = True             # every element of a group carries the group's score
        else:
            if p.layer is not None:     # word embeddings: the layer variant
                algo = m.layer_class(forward, p.layer, **m.layer_init_kwargs)
            else:
                algo = m.captum_class(forward, **m.init_kwargs)
            if m.family == "path":
                rows = rows_that_fit(row_bytes, min(internal_batch_size or n_steps, n_steps),
                                     f"{m.id} over {p.subject} (n_steps {n_steps})")
                raw = algo.attribute(p.inputs, baselines=p.baseline, target=target, additional_forward_args=p.args,
                                     n_steps=n_steps, internal_batch_size=rows, **call)
            elif m.family == "baseline":
                raw = algo.attribute(p.inputs, baselines=_baseline_input(p), target=target,
                                     additional_forward_args=p.args, **call)
            else:
                raw = algo.attribute(p.inputs, target=target, additional_forward_args=p.args, **call)
            if with_delta:
                # Captum's convergence delta, sum(attributions) - (F(x) - F(x')), from the F values above
                # (Captum's return_convergence_delta would run both forwards again)
                delta = float(raw.detach().double().sum()) - (target_value - baseline_value)
    if m.absolute:
        raw = raw.abs()
    mask = p.feature_mask
    if raw.shape != mask.shape:            # layer methods on words: (1, L, d) over a (1, L) mask
        mask = mask[..., None].expand(raw.shape)
    scores = _group(raw, mask, p.n_features, mean=mask_mean)
    return Attribution(method=m.id, subject=p.subject, target=int(target), target_label=target_label,
                       baseline=p.baseline_label, scores=scores, labels=list(p.labels), target_value=target_value,
                       baseline_value=baseline_value, delta=delta,
                       n_steps=n_steps if m.family == "path" else None, word=p.word)


def _end_values(p: AttributionProblem, target: int, with_baseline: bool) -> tuple[float, float | None, int | None]:
    """F(x)[target] and, for path methods, F(x')[target] and the bytes autograd keeps per interpolation
    point (counted on this forward of the two rows, halved), in one forward."""
    if not with_baseline:
        with torch.no_grad():
            return float(p.forward(p.inputs, *p.args)[0, target]), None, None
    both = torch.cat([p.inputs, _baseline_input(p)])
    saved, out = saved_bytes_and_output(p.forward, both, expand_args(p.args, 2), p.model)
    return float(out[0, target]), float(out[1, target]), saved // 2


def expand_args(args: tuple, n: int) -> tuple:
    """A problem's extra forward arguments for n input rows (batch-1 tensors expanded, the rest as they are)."""
    return tuple(a.expand(n, *a.shape[1:]) if isinstance(a, torch.Tensor) and a.shape[:1] == (1,) else a for a in args)


def _baseline_input(p: AttributionProblem) -> torch.Tensor:
    if isinstance(p.baseline, torch.Tensor):
        return p.baseline
    return torch.full_like(p.inputs, p.baseline)


# ------------------------------------------------------------------------ the three problems
def words_problem(model, ctx, words: list[str]) -> AttributionProblem:
    """Instruction words -> action logits (1, K+1) at step t; layer methods on `model.word_embedding`.

    E^r over [r_1..r_{t-1}, O_t, STOP] does not read the words: it is computed once and shared by every
    point (Captum's interpolation points, perturbations) instead of once per point."""
    obs = model.embed_observation(ctx.features, ctx.angles, ctx.step, navigable=ctx.candidate_mask).detach()
    with torch.no_grad():
        step_tokens = model.encode_step(ctx.history.detach(), ctx.history_mask, obs, ctx.obs_mask)

    def forward(tokens, instr_mask, history, history_mask, obs_tokens, obs_mask, candidate_mask, embedded=False):
        enc = model.encode_instruction(**({"word_embeds": tokens} if embedded else {"tokens": tokens}), mask=instr_mask)
        return model.follow_step(enc.hidden, instr_mask, history, history_mask, obs_tokens, obs_mask,
                                 candidate_mask, encoded=step_tokens).logits

    def embedded_forward(embeds, *args):
        return forward(embeds, *args, embedded=True)

    n = ctx.tokens.shape[1]
    pad = model.config.pad_id
    return AttributionProblem(
        subject="words", forward=forward, inputs=ctx.tokens, baseline=torch.full_like(ctx.tokens, pad),
        baseline_label="<pad> (zero word embedding)",
        args=(ctx.instruction_mask, ctx.history.detach(), ctx.history_mask, obs, ctx.obs_mask, ctx.candidate_mask),
        feature_mask=torch.arange(n, device=ctx.tokens.device)[None], labels=list(words)[:n],
        layer=model.word_embedding, model=model, embedded_forward=embedded_forward)


def views_problem(model, ctx) -> AttributionProblem:
    """The 36 views of O_t (candidate tokens count with the view they show) -> action logits (1, K+1)."""
    from .attention import view_labels

    enc = model.encode_instruction(ctx.tokens, mask=ctx.instruction_mask)
    instr = enc.hidden.detach()

    def forward(features, angles, step, candidate_mask, obs_mask, instr, instr_mask, history, history_mask):
        obs = model.embed_observation(features, angles, step, navigable=candidate_mask)
        return model.follow_step(instr, instr_mask, history, history_mask, obs, obs_mask, candidate_mask).logits

    views = torch.as_tensor(ctx.observation.token_views, dtype=torch.long, device=ctx.features.device)
    mask = views[None, :, None].expand_as(ctx.features).contiguous()
    return AttributionProblem(
        subject="views", forward=forward, inputs=ctx.features, baseline=torch.zeros_like(ctx.features),
        baseline_label="zero view features",
        args=(ctx.angles, ctx.step, ctx.candidate_mask, ctx.obs_mask, instr, ctx.instruction_mask,
              ctx.history.detach(), ctx.history_mask),
        feature_mask=mask, labels=view_labels(ctx.observation.panorama.heading), model=model)


def route_problem(model, states: torch.Tensor, token_ids: list[int], word: int, labels: list[str]) -> AttributionProblem:
    """Route steps r_1..r_T -> log q_l(w) of report word `word` (teacher-forced on the words before it)."""
    cfg = model.config
    device = states.device
    prev = torch.tensor([[cfg.bos_id] + list(token_ids[:word])], dtype=torch.long, device=device)
    route_mask = torch.ones(1, states.shape[0], dtype=torch.bool, device=device)

    def forward(route, route_mask, prev):
        enc = model.encode_route(route, route_mask)
        out = model.decode_words(prev, enc.hidden, enc.mask)
        return torch.log_softmax(out.logits[:, -1].float(), -1)

    x = states.detach()[None]
    t = x.shape[1]
    return AttributionProblem(
        subject="route", forward=forward, inputs=x, baseline=torch.zeros_like(x), baseline_label="zero route states",
        args=(route_mask, prev), feature_mask=torch.arange(t, device=device)[None, :, None].expand_as(x).contiguous(),
        labels=list(labels)[:t], word=word, model=model)
