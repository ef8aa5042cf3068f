"""Named attention views of a step, their axis labels, and reductions (head mean, attention rollout).

At step t the route side runs over the sequence S_t = [r_1..r_{t-1}, O_t (36 views + candidates), STOP]:
- ``instruction``: D^r cross-attention, S_t's O_t and STOP tokens over the instruction words
  (layer, head, token, word);
- ``route_decoder_self``: D^r self-attention over S_t (layer, head, query, key);
- ``route_encoder_self``: E^r self-attention over S_t (layer, head, query, key);
- ``views``: E^r's cross-attention of the action token a_t over O_t (Eq. 3) (layer, head, action, token);
- ``instruction_self`` (step 0 only, it does not change with t): E^l's self-attention over the words;
- per report word, D^l's cross-attention over the route steps is in `Report.route_attention`.
"""
from __future__ import annotations

import math
from typing import Mapping, Sequence

import numpy as np

from ..agent.observation import N_VIEWS
from .episode import AttentionView

__all__ = ["step_attention_views", "compact_view", "ATTENTION_PRECISION", "instruction_self_view", "attention_rollout", "view_labels", "token_labels", "head_mean",
           "instruction_relevance"]


def view_labels(heading: float | None = None) -> list[str]:
    """Labels of the 36 views (12 headings × 3 levels): view k looks at the absolute heading (k mod 12) × 30°
    (`world.panorama`). Given the agent's `heading` (radians), 'view k (h°, e°)' with h the heading relative
    to the agent's, in [-180, 180), positive clockwise (to its right), and e the elevation; without it
    'view k (abs h°, e°)' with the absolute heading in [0, 360)."""
    out = []
    for k in range(N_VIEWS):
        level, h = divmod(k, 12)
        e = (level - 1) * 30
        if heading is None:
            out.append(f"view {k} (abs {h * 30}°, {e:+d}°)")
        else:
            rel = (h * 30 - math.degrees(heading) + 180.0) % 360.0 - 180.0
            out.append(f"view {k} ({round(rel):+d}°, {e:+d}°)")
    return out


def token_labels(candidates: Sequence[str], heading: float | None = None) -> list[str]:
    """Labels of O_t's tokens: the 36 views (relative to `heading` where given) then one per candidate."""
    return view_labels(heading) + [f"→ {c}" for c in candidates]


def _stack(att: Mapping[str, np.ndarray], prefix: str, kind: str) -> np.ndarray | None:
    layers = []
    i = 0
    while f"{prefix}.{i}.{kind}" in att:
        layers.append(att[f"{prefix}.{i}.{kind}"])
        i += 1
    return np.stack(layers).astype(np.float32) if layers else None


def step_attention_views(att: Mapping[str, np.ndarray], t: int, candidates: Sequence[str],
                         words: Sequence[str], heading: float | None = None) -> dict[str, AttentionView]:
    """The named views of one step from the rollout's raw maps (name -> (heads, Lq, Lk)); the views'
    labels relative to the agent's `heading` there."""
    tokens = token_labels(candidates, heading)
    history = [f"r_{j + 1}" for j in range(t)]
    seq = history + tokens + ["STOP"]
    n_hist, n_tok = len(history), len(tokens)
    out: dict[str, AttentionView] = {}
    cross = _stack(att, "route_decoder", "cross")
    # a batched rollout pads O_t to the batch's largest K: keep this agent's tokens and the STOP (last)
    if cross is not None:
        rows = list(range(n_hist, n_hist + n_tok)) + [cross.shape[2] - 1]
        a = cross[:, :, rows, : len(words)]
        out["instruction"] = AttentionView("instruction", a, ["layer", "head", "token", "word"],
                                           {"token": tokens + ["STOP"], "word": list(words)})
    for name, prefix in (("route_decoder_self", "route_decoder"), ("route_encoder_self", "route_encoder")):
        a = _stack(att, prefix, "self")
        if a is not None:
            keep = list(range(n_hist + n_tok)) + [a.shape[2] - 1]
            a = a[:, :, keep][:, :, :, keep]
            out[name] = AttentionView(name, a, ["layer", "head", "query", "key"], {"query": seq, "key": seq})
    if "route_state.cross" in att:
        a = att["route_state.cross"][None].astype(np.float32)
        out["views"] = AttentionView("views", a[..., : n_tok], ["layer", "head", "action", "token"],
                                     {"action": [f"a_{t + 1}"], "token": tokens})
    return out


def instruction_self_view(att: Mapping, row: int, words: Sequence[str]) -> dict[str, AttentionView]:
    """E^l's self-attention over the instruction (layer, head, word, word) of batch row `row`."""
    n = len(words)
    maps = _stack({k: v[row].detach().cpu().numpy() for k, v in att.items()}, "language_encoder", "self")
    if maps is None:
        return {}
    return {"instruction_self": AttentionView("instruction_self", maps[:, :, :n, :n], ["layer", "head", "query", "key"],
                                              {"query": list(words), "key": list(words)})}


#: the precision the default attention views are kept at (in memory and on disk): float16's 11 significant bits, about
#: 3 significant digits, far below what a heatmap or a top-k shows, and half the bytes
ATTENTION_PRECISION = np.float16


def compact_view(view: AttentionView, full: bool = False) -> AttentionView:
    """`view` as an explained episode keeps it by default: the mean over heads (the head axis kept, of size 1,
    labelled "mean") and, of a self-attention map over S_t, only the action tokens' query rows (the candidates
    and STOP: what decided a_t; the explorer shows these), its values rounded to `ATTENTION_PRECISION` (held
    as float32); with `full`, every head and every row at float32, as computed."""
    a, labels = view.array, dict(view.labels)
    if not full and "head" in view.axes:
        a = a.mean(axis=view.axes.index("head"), keepdims=True)
        labels["head"] = ["mean"]
    if not full and view.axes[-2:] == ["query", "key"] and labels.get("query") == labels.get("key"):
        rows = [i for i, q in enumerate(labels["query"]) if q.startswith("→ ") or q == "STOP"]
        if rows:
            a = np.take(a, rows, axis=-2)
            labels["query"] = [labels["query"][i] for i in rows]
    a = np.asarray(a, np.float32)
    if not full:
        a = a.astype(ATTENTION_PRECISION).astype(np.float32)
    return AttentionView(view.name, a, list(view.axes), labels)


def head_mean(view: AttentionView) -> np.ndarray:
    """(layer, query, key) with heads averaged."""
    return view.array.mean(axis=view.axes.index("head"))


def attention_rollout(view: AttentionView, residual: float = 0.5) -> np.ndarray:
    """Attention rollout (Abnar & Zuidema 2020) of a self-attention stack: prod_l (residual I + (1-residual) Ā_l),
    rows renormalised; (query, key)."""
    if view.axes[:2] != ["layer", "head"] or view.array.shape[-1] != view.array.shape[-2]:
        from ..errors import ConfigError

        raise ConfigError(f"attention rollout needs a square self-attention stack (every query row: explain with "
                          f"full_attention=True, --full-attention), not {view.name} {view.axes} of shape "
                          f"{tuple(view.array.shape)}")
    a = head_mean(view)
    n = a.shape[-1]
    out = np.eye(n)
    for layer in a:
        m = residual * np.eye(n) + (1 - residual) * layer
        m = m / m.sum(-1, keepdims=True)
        out = m @ out
    return out.astype(np.float32)


def instruction_relevance(views: Mapping[str, AttentionView], token: int) -> np.ndarray | None:
    """Attention of O_t/STOP token `token` (index into the instruction view's tokens) over the words:
    D^r cross-attention averaged over heads and layers, rows sum to 1."""
    v = views.get("instruction")
    if v is None:
        return None
    a = v.array[:, :, token, :].mean(axis=(0, 1))
    s = a.sum()
    return (a / s if s > 0 and math.isfinite(s) else a).astype(np.float32)
