"""Attention matrices and attribution bars, labelled by word, route step and panorama view.

- `draw_attention(view, layer, head)`: any `AttentionView` (instruction cross-attention: tokens ×
  words; route self-attention: S_t × S_t; views: a_t × O_t) as a heat map with its own axis labels,
  one layer/head or their mean.
- `draw_report_attention(report)`: D^l's attention of each report word over the route steps.
- `draw_attribution(attribution)`: signed scores over words, views or route steps as bars.
"""
from __future__ import annotations

from typing import Sequence

import numpy as np
from matplotlib.figure import Figure

from ..errors import ConfigError
from ..explain.episode import Attribution, AttentionView, Report
from .style import COLUMN_WIDTH, ROLE, TEXT_WIDTH, new_figure, styled

__all__ = ["draw_attention", "draw_report_attention", "draw_attribution", "select_rows", "attention_size"]


def select_rows(labels: Sequence[str], keep: Sequence[int] | None) -> list[int]:
    """Row indices to show (all, or `keep` checked against the labels)."""
    if keep is None:
        return list(range(len(labels)))
    bad = [i for i in keep if not 0 <= i < len(labels)]
    if bad:
        raise ConfigError(f"row {bad[0]} is outside 0..{len(labels) - 1}")
    return list(keep)


def _ticks(ax, axis: str, labels: Sequence[str], max_labels: int) -> None:
    n = len(labels)
    every = max(1, int(np.ceil(n / max_labels)))
    idx = list(range(0, n, every))
    if axis == "x":
        ax.set_xticks(idx)
        ax.set_xticklabels([labels[i] for i in idx], rotation=90, fontsize=5.5)
    else:
        ax.set_yticks(idx)
        ax.set_yticklabels([labels[i] for i in idx], fontsize=5.5)


@styled
def draw_attention(view: AttentionView, layer: int | str = "mean", head: int | str = "mean", ax=None,
                   rows: Sequence[int] | None = None, max_labels: int = 48, colorbar: bool = True) -> Figure:
    """Heat map of `view` at `layer`/`head` ("mean" averages), rows = the query axis (e.g. O_t's tokens),
    columns = the key axis (e.g. instruction words), labelled from `view.labels`; `rows` picks rows."""
    if not isinstance(view, AttentionView):
        raise ConfigError(f"draw_attention takes an AttentionView, not {type(view).__name__}")
    for name, v, axis in (("layer", layer, "layer"), ("head", head, "head")):
        if v != "mean" and axis in view.axes:
            size = view.array.shape[view.axes.index(axis)]
            if not isinstance(v, (int, np.integer)) or not 0 <= int(v) < size:
                raise ConfigError(f"{view.name}: {name} must be 'mean' or 0..{size - 1}, not {v!r}")
    m, q_labels, k_labels = _matrix(view, layer, head, rows)
    q_axis, k_axis = view.axes[-2], view.axes[-1]
    if ax is None:
        fig = new_figure(*_size(m, q_labels, k_labels))
        ax = fig.add_subplot()
    im = ax.imshow(m, aspect="auto", cmap="viridis", interpolation="nearest", vmin=0.0)
    im.set_gid("attention")
    _ticks(ax, "x", k_labels, max_labels)
    _ticks(ax, "y", q_labels, max_labels)
    ax.set_xlabel(k_axis)
    ax.set_ylabel(q_axis)
    what = f"layer {layer}" if layer != "mean" else "layers mean"
    what += f", head {head}" if head != "mean" else ", heads mean"
    ax.set_title(f"attention '{view.name}' ({what})", loc="left")
    if colorbar:
        ax.figure.colorbar(im, ax=ax, shrink=0.8, pad=0.01)
    return ax.figure


def _matrix(view: AttentionView, layer, head, rows) -> tuple[np.ndarray, list[str], list[str]]:
    """The matrix `draw_attention` shows (rows picked) and its row and column labels."""
    m = np.asarray(view.reduced(layer, head), np.float64)
    if m.ndim == 1:
        m = m[None]
    q_labels = view.labels.get(view.axes[-2], [str(i) for i in range(m.shape[0])])
    k_labels = view.labels.get(view.axes[-1], [str(i) for i in range(m.shape[1])])
    keep = select_rows(q_labels, rows)
    return m[keep], [q_labels[i] for i in keep], k_labels


def _size(m: np.ndarray, q_labels: Sequence[str], k_labels: Sequence[str]) -> tuple[float, float]:
    w = TEXT_WIDTH if m.shape[1] > 24 else COLUMN_WIDTH + 1.2
    return w, min(8.0, 1.2 + 0.09 * len(q_labels) + 0.04 * max(len(s) for s in k_labels))


def attention_size(view: AttentionView, layer: int | str = "mean", head: int | str = "mean",
                   rows: Sequence[int] | None = None) -> tuple[float, float]:
    """(width, height) in inches of the figure `draw_attention` makes for these arguments."""
    return _size(*_matrix(view, layer, head, rows))


@styled
def draw_report_attention(report: Report, ax=None, step_labels: Sequence[str] | None = None) -> Figure:
    """D^l's attention of each report word (rows) over the route steps it describes (columns)."""
    a = np.asarray(report.route_attention, np.float64)
    first = report.steps[0]
    cols = list(step_labels) if step_labels is not None else [f"step {first + j}" for j in range(a.shape[1])]
    view = AttentionView("report → route", a, ["word", "route step"], {"word": list(report.words), "route step": cols})
    return draw_attention(view, ax=ax, max_labels=60)


@styled
def draw_attribution(attribution: Attribution, ax=None, top: int | None = None, horizontal: bool | None = None) -> Figure:
    """Signed attribution scores as bars in feature order (vermillion > 0, blue < 0), or the `top` by
    |score|; bar heights equal the scores (gid ``feature-i``)."""
    s = np.asarray(attribution.scores, np.float64)
    labels = list(attribution.labels)
    idx = list(range(len(s)))
    if top is not None:
        idx = sorted(sorted(idx, key=lambda i: -abs(s[i]))[:top])
    horizontal = len(idx) > 30 if horizontal is None else horizontal
    if ax is None:
        fig = new_figure(COLUMN_WIDTH if len(idx) <= 24 else TEXT_WIDTH,
                         max(1.8, 0.12 * len(idx)) if horizontal else 1.9)
        ax = fig.add_subplot()
    colors = [ROLE["positive"] if s[i] >= 0 else ROLE["negative"] for i in idx]
    pos = np.arange(len(idx))
    bars = (ax.barh(pos, s[idx], color=colors) if horizontal else ax.bar(pos, s[idx], color=colors))
    for i, b in zip(idx, bars):
        b.set_gid(f"feature-{i}")
    names = [labels[i] for i in idx]
    if horizontal:
        ax.set_yticks(pos)
        ax.set_yticklabels(names, fontsize=5.5)
        ax.invert_yaxis()
        ax.axvline(0, color="k", lw=0.5)
        ax.set_xlabel("attribution")
    else:
        ax.set_xticks(pos)
        ax.set_xticklabels(names, rotation=90, fontsize=6)
        ax.axhline(0, color="k", lw=0.5)
        ax.set_ylabel("attribution")
    extra = f", δ = {attribution.delta:.3f}" if attribution.delta is not None else ""
    ax.set_title(f"{attribution.method} over {attribution.subject} → {attribution.target_label}{extra}", loc="left")
    return ax.figure
