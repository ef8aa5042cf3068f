"""The step panel: what the agent could do at step t, which words moved it, and what it says.

- `draw_candidates(step)`: candidate probabilities around the agent's heading (polar; 0° = the way it
  faces, clockwise as headings are), the chosen one highlighted, STOP at the centre.
- `draw_instruction(ep, t, key)`: the instruction with each word shaded by a score: an attribution by
  its key in ``step.attributions`` (e.g. ``"integrated_gradients:words"``), ``"attention"`` (D^r
  cross-attention of the chosen token over the words, mean of layers and heads) or
  ``"attention:LAYER:HEAD"`` (one layer/head; either may be ``mean``). Positive scores are vermillion,
  negative blue, opacity |score| / max |score|.
- `draw_report(report)`: the report of the route so far, each word shaded by how unsure the speaker
  was of it (1 - q_l(word)).
- `draw_step_panel(ep, t, ...)`: the three (and the map, given the graph) in one figure.

`word_scores(step, key, n)` returns the numbers that `draw_instruction` shades, for widgets and tests.
"""
from __future__ import annotations

import math
import textwrap
from typing import Sequence

import numpy as np
from matplotlib.backends.backend_agg import RendererAgg
from matplotlib.colors import to_rgb
from matplotlib.figure import Figure
from matplotlib.font_manager import FontProperties
from matplotlib.transforms import ScaledTranslation

from ..errors import ConfigError, DataError
from ..explain.attention import instruction_relevance
from ..explain.episode import ExplainedEpisode, Report, StepRecord
from .style import PALETTE, RC, ROLE, TEXT_WIDTH, VERDICT_COLORS, new_figure, styled

__all__ = ["word_scores", "score_keys", "draw_candidates", "draw_instruction", "draw_report", "draw_step_panel",
           "shaded_words", "candidates_figure", "instruction_figure", "report_figure"]

_MEASURE = RendererAgg(10, 10, 72)


def _text_width(text: str, size: float, weight: str = "normal") -> float:
    """Width in points of `text` at `size` pt in the style's font."""
    prop = FontProperties(family=RC["font.sans-serif"], size=size, weight=weight)
    w, _, _ = _MEASURE.get_text_width_height_descent(text, prop, ismath=False)
    return float(w)


def score_keys(step: StepRecord) -> list[str]:
    """The keys `word_scores` accepts at this step."""
    keys = [k for k, a in step.attributions.items() if a.subject == "words"]
    if "instruction" in step.attention:
        keys += ["attention"]
    return keys


def word_scores(step: StepRecord, key: str, n_words: int) -> np.ndarray:
    """Per-word scores of the instruction at `step` by `key` (see the module docstring), length n_words."""
    if key in step.attributions:
        a = step.attributions[key]
        if a.subject != "words":
            raise DataError(f"step {step.t}: attribution {key!r} is over {a.subject}, not the instruction words")
        return np.asarray(a.scores, np.float64)[:n_words]
    if key == "attention" or key.startswith("attention:"):
        view = step.attention.get("instruction")
        if view is None:
            raise DataError(f"step {step.t}: no instruction attention recorded (Explainer attention=False?)")
        token = 36 + step.chosen
        if key == "attention":
            return np.asarray(instruction_relevance(step.attention, token), np.float64)[:n_words]
        parts = key.split(":")
        if len(parts) != 3:
            raise ConfigError(f"attention key {key!r}: expected 'attention:LAYER:HEAD' (numbers or 'mean')")
        layer, head = (p if p == "mean" else int(p) for p in parts[1:])
        a = view.array[:, :, token, :]
        a = a.mean(0) if layer == "mean" else a[layer]
        a = a.mean(0) if head == "mean" else a[head]
        return np.asarray(a, np.float64)[:n_words]
    raise DataError(f"step {step.t}: no word scores {key!r}; available: {', '.join(score_keys(step)) or 'none'}")


def shaded_words(ax, words: Sequence[str], scores: Sequence[float] | None, *, size: float = 8.0,
                 width_pt: float | None = None, top: float = 1.0, gid: str = "word",
                 bold: Sequence[int] = (), colors: Sequence[str | None] | None = None, framed: Sequence[int] = (),
                 face: str | None = None) -> list:
    """Lay `words` out in lines inside `ax` (axes off), each a text with a box shaded by its score
    (vermillion positive, blue negative, opacity |s| / max|s|; `face`: one colour for every score);
    returns the Text artists (gid ``{gid}-{i}``). `bold`: word indices set in bold (e.g. the aligned
    sub-instruction); `colors`: a text colour per word (None: black); `framed`: words in a black frame."""
    ax.set_axis_off()
    fig = ax.figure
    if width_pt is None:
        engine = fig.get_layout_engine()      # settle the layout: the axes' final width (what a draw
        if engine is not None:                # would set first; the artists need not be drawn for it)
            engine.execute(fig)
        width_pt = fig.get_figwidth() * 72 * ax.get_position().width * 0.97
    s = None if scores is None else np.asarray(scores, np.float64)
    peak = float(np.max(np.abs(s))) if s is not None and s.size and np.any(s) else 1.0
    space, line_h = _text_width(" ", size) + 2.5, size * 1.9
    x = y = 0.0
    out = []
    bold, framed = set(bold), set(framed)
    for i, w in enumerate(words):
        weight = "bold" if i in bold else "normal"
        wpt = _text_width(w, size, weight) + 3.0
        if x > 0 and x + wpt > width_pt:
            x, y = 0.0, y + line_h
        fill, alpha = "white", 0.0
        if s is not None and i < len(s) and math.isfinite(s[i]):
            fill = face or (ROLE["positive"] if s[i] >= 0 else ROLE["negative"])
            alpha = min(1.0, abs(s[i]) / peak)
        off = ScaledTranslation(x / 72, -y / 72, fig.dpi_scale_trans)
        color = (colors[i] if colors is not None and i < len(colors) else None) or "black"
        txt = ax.text(0, top, w, transform=ax.transAxes + off, ha="left", va="top", fontsize=size,
                      fontweight=weight, color=color,
                      bbox=dict(boxstyle="square,pad=0.15", facecolor=_blend(fill, alpha),
                                edgecolor="black" if i in framed else "none", linewidth=0.8))
        txt.set_gid(f"{gid}-{i}")
        txt.set_in_layout(False)
        out.append(txt)
        x += wpt + space - 3.0
    return out


#: which verdict a word shows where claims overlap: a false claim's words show false
_VERDICT_RANK = {"false": 3, "unverifiable": 2, "true": 1}


def claim_colors(n_words: int, claims) -> list[str | None]:
    """A text colour per word from the claims over it (`VERDICT_COLORS`; None outside every claim)."""
    best: list[str | None] = [None] * n_words
    for c in claims:
        verdict = c["verdict"] if isinstance(c, dict) else c.verdict
        a, b = c["words"] if isinstance(c, dict) else c.words
        for i in range(max(a, 0), min(b, n_words)):
            if best[i] is None or _VERDICT_RANK[verdict] > _VERDICT_RANK[best[i]]:
                best[i] = verdict
    return [VERDICT_COLORS[v] if v else None for v in best]


def _verdict_legend(ax, y: float = -0.05) -> None:
    """The verdict colours in a row and what the colour and the shade mean under it, laid out by
    matplotlib's offset boxes (their text widths measured, so nothing overlaps at any axes width)."""
    from matplotlib.offsetbox import AnchoredOffsetbox, HPacker, TextArea, VPacker

    row = HPacker(children=[TextArea(f"■ {v}", textprops=dict(fontsize=6, color=col))
                            for v, col in VERDICT_COLORS.items()], align="baseline", pad=0, sep=8)
    note = TextArea("text colour: the claim checker's verdict;\nshade: the speaker's doubt 1 − q(word)",
                    textprops=dict(fontsize=5.5, color=PALETTE["grey"]))
    box = AnchoredOffsetbox(loc="upper left", child=VPacker(children=[row, note], align="left", pad=0, sep=2),
                            bbox_to_anchor=(0.0, y), bbox_transform=ax.transAxes, frameon=False, pad=0, borderpad=0)
    ax.add_artist(box)


def _blend(color: str, alpha: float) -> str:
    """`color` at opacity `alpha` over white, as an opaque hex colour (identical in PNG, PDF and SVG)."""
    c = np.array(to_rgb(color), np.float64) * 255
    mixed = np.round(255 - alpha * (255 - c)).astype(int)
    return "#" + "".join(f"{v:02x}" for v in mixed)


@styled
def draw_candidates(step: StepRecord, ax=None, labels: bool = True) -> Figure:
    """Polar bars: each candidate at its heading relative to the agent (0° ahead, clockwise) with its
    probability as the radius (gid ``candidate-k``); the chosen one vermillion; STOP at the centre
    with its probability (gid ``stop``)."""
    if ax is None:
        ax = candidates_figure().axes[0]
    elif getattr(ax, "name", None) != "polar":
        raise ConfigError("draw_candidates needs polar axes: fig.add_subplot(projection='polar')")
    fig = ax.figure
    ax.set_theta_zero_location("N")
    ax.set_theta_direction(-1)
    for k, c in enumerate(step.candidates):
        chosen = k == step.chosen
        (bar,) = ax.bar([c.rel_heading], [c.prob], width=math.radians(22), bottom=0.0,
                        color=ROLE["chosen"] if chosen else ROLE["candidate"], edgecolor="k", linewidth=0.4,
                        zorder=3)
        bar.set_gid(f"candidate-{k}")
    if labels:
        # the STOP label and the radius ticks' labels ("0.5", "1" at _RLABEL_AT) are there first
        placed = [(math.pi, 0.35, *_STOP_HALF)] + [(math.radians(_RLABEL_AT), r, 0.06, 0.05) for r in (0.5, 1.0)]
        shown = [k for k, c in enumerate(step.candidates) if k == step.chosen or c.prob >= 0.05]
        for k in sorted(shown, key=lambda k: (k != step.chosen, -step.candidates[k].prob)):
            c, chosen = step.candidates[k], k == step.chosen
            inside = c.prob > 0.75                     # near the rim: write inside the bar
            r = c.prob - 0.2 if inside else _free_radius(c.rel_heading, c.prob + 0.13, placed)
            placed.append((c.rel_heading, r, *_LABEL_HALF))
            ax.text(c.rel_heading, r, f"{c.viewpoint}\n{c.prob:.2f}",
                    ha="center", va="center", fontsize=5.5, fontweight="bold" if chosen else "normal",
                    color="white" if inside and r == c.prob - 0.2 else "black", zorder=5)
    stop = ax.scatter([0.0], [0.0], s=60 + 300 * step.stop_prob, color=ROLE["stop"], zorder=4,
                      edgecolor="k" if step.stopped else "none", linewidths=1.2)
    stop.set_gid("stop")
    ax.text(math.pi, 0.35, f"STOP {step.stop_prob:.2f}", ha="center", va="center", fontsize=6,
            color=ROLE["stop"], fontweight="bold" if step.stopped else "normal")
    ax.set_ylim(0, 1.0)
    ax.set_yticks([0.5, 1.0])
    ax.set_yticklabels(["0.5", "1"], fontsize=5)
    ax.set_rlabel_position(_RLABEL_AT)
    ax.set_xticks(np.radians([0, 90, 180, 270]))
    ax.set_xticklabels(["ahead", "right", "behind", "left"], fontsize=6)
    ax.tick_params(axis="x", pad=1)
    ax.set_title(f"step {step.t}: p(action)")
    return fig


#: half width and half height of a candidate's two-line label and of the STOP label, in the polar axes'
#: radius units (radius 1 = the rim) at the candidates figure's size
_LABEL_HALF = (0.14, 0.12)
_STOP_HALF = (0.3, 0.06)
#: where the radius ticks' labels sit (degrees clockwise from ahead): clear of the STOP label behind the centre
_RLABEL_AT = 120.0


def _free_radius(heading: float, r: float, placed: list[tuple[float, float, float, float]]) -> float:
    """The first radius from `r` outwards (steps of 0.2, up to 1.25) where a candidate's label at
    `heading` keeps clear of the labels `placed` (heading, radius, half width, half height), reckoned in
    the axes' radius units, so a step's labels sit the same in every figure; `r` where none is clear."""
    half_w, half_h = _LABEL_HALF
    for rr in np.arange(r, 1.2501, 0.2):
        x, y = rr * math.sin(heading), rr * math.cos(heading)
        if all(abs(x - r2 * math.sin(h2)) >= half_w + w2 or abs(y - r2 * math.cos(h2)) >= half_h + hh2
               for h2, r2, w2, hh2 in placed):
            return float(rr)
    return float(r)


def _aligned_words(ep: ExplainedEpisode, step: StepRecord) -> range:
    """Word indices of the sub-instruction aligned with the step (toy episodes), else empty."""
    from ..explain.faithfulness import aligned_span

    span = aligned_span(ep, step)
    return range(*span) if span else range(0)


@styled
def draw_instruction(ep: ExplainedEpisode, t: int, key: str | None = None, ax=None, size: float = 8.0) -> Figure:
    """The instruction's words shaded by `key`'s scores at step t (see the module docstring; None: the
    first of `score_keys(step)`, unshaded where the step has none); the words of the sub-instruction
    aligned with the step, where known, are bold."""
    step = _step(ep, t)
    words = ep.episode.words
    if key is None:
        key = next(iter(score_keys(step)), None)
    scores = word_scores(step, key, len(words)) if key is not None else None
    if ax is None:
        ax = instruction_figure().axes[0]
    shaded_words(ax, words, scores, size=size, top=0.82, bold=_aligned_words(ep, step))
    ax.set_title(f"instruction at step {t} (→ {step.action_label})\nshade: {key or 'none recorded'}", loc="left",
                 fontsize=7)
    return ax.figure


@styled
def draw_report(report: Report | None, ax=None, size: float = 8.0, title: str | None = None,
                constrained: bool = False, title_chars: int | None = None) -> Figure:
    """The report's own words, each coloured by the verdict of the claims over it (true, false,
    unverifiable: the claim checker) and shaded by 1 - q_l(word) (the speaker's doubt). With
    `constrained` (only where the report has one): the constrained decoding's words instead, the words
    it changed framed — they are not the model's own choice. `title_chars`: the default title wrapped at
    that many characters (a narrow panel)."""
    if ax is None:
        ax = report_figure().axes[0]
    if report is None:
        ax.set_axis_off()
        ax.text(0, 0.8, "(no report at this step)", transform=ax.transAxes, va="top", fontsize=size,
                color=PALETTE["grey"])
        ax.set_title(title or "report", loc="left")
        return ax.figure
    a, b = report.steps
    who = f" by {report.speaker}" if report.speaker else ""
    if constrained:
        c = report.constrained
        if c is None:
            raise ConfigError("this report has no constrained decoding (explain with report_guard=True / --guard)")
        words = c["words"]
        shaded_words(ax, words, None, size=size, top=0.82, gid="constrained-word",
                     colors=claim_colors(len(words), c.get("claims") or []), framed=c["changed_words"])
        ax.set_title(title or f"constrained decoding of steps {a}–{b} (the guard: not the model's own words; "
                     f"{len(c['changed_words'])} changed, framed)", loc="left", fontsize=7)
    else:
        doubt = 1.0 - np.exp(np.asarray(report.log_probs, np.float64))
        shaded_words(ax, report.words, doubt, size=size, top=0.82, gid="report-word",
                     colors=claim_colors(len(report.words), report.claims), face=PALETTE["grey"])
        false = sum(c.verdict == "false" for c in report.claims)
        default = (f"report of steps {a}–{b} ({report.mode}{who}), its own words: {len(report.claims)} claims, "
                   f"{false} false")
        ax.set_title(title or (textwrap.fill(default, title_chars) if title_chars else default), loc="left", fontsize=7)
    _verdict_legend(ax)
    return ax.figure


def candidates_figure() -> Figure:
    """The figure `draw_candidates` draws into when given no axes: 2.4 in square, one polar axes."""
    fig = new_figure(2.4, 2.4)
    fig.add_subplot(projection="polar")
    return fig


def instruction_figure() -> Figure:
    """The figure `draw_instruction` draws into when given no axes."""
    fig = new_figure(TEXT_WIDTH, 0.9)
    fig.add_subplot()
    return fig


def report_figure() -> Figure:
    """The figure `draw_report` draws into when given no axes."""
    fig = new_figure(TEXT_WIDTH, 0.8)
    fig.add_subplot()
    return fig


def _step(ep: ExplainedEpisode, t: int) -> StepRecord:
    if not isinstance(t, (int, np.integer)) or not 0 <= t < len(ep.steps):
        raise DataError(f"{ep.instr_id}: no step {t!r} (the episode has {len(ep.steps)})")
    return ep.steps[int(t)]


@styled
def draw_step_panel(ep: ExplainedEpisode, t: int, key: str | None = None, *, graph=None,
                    scene=None, axes: Sequence | None = None) -> Figure:
    """Step t in one figure: [map,] candidates (polar), the instruction shaded by `key` (as in
    `draw_instruction`), the report so far.

    `graph` (and `scene`) add the top-down map at step t. `axes`: your own (polar, instruction,
    report[, map]) axes instead of a new figure; the first must be polar."""
    from .topdown import draw_episode_map

    step = _step(ep, t)
    if axes is None:
        fig = new_figure(TEXT_WIDTH, 2.6 if graph is not None else 2.3)
        cols = 2 if graph is not None else 1
        gs = fig.add_gridspec(2, 1 + cols, width_ratios=[1.3] * (cols - 1) + [1.0, 1.8], height_ratios=[1, 1])
        polar = fig.add_subplot(gs[:, cols - 1], projection="polar")
        instr, rep = fig.add_subplot(gs[0, cols]), fig.add_subplot(gs[1, cols])
        axes = [polar, instr, rep] + ([fig.add_subplot(gs[:, 0])] if graph is not None else [])
    axes = list(axes)
    if len(axes) < 3 + (graph is not None):
        raise ConfigError("draw_step_panel axes: (polar, instruction, report) and a fourth for the map when graph= is given")
    draw_candidates(step, axes[0])
    draw_instruction(ep, t, key, axes[1], size=7)
    # the report's title wrapped to its axes' width (7 pt characters about 3.5 pt wide, with room for margins)
    width_pt = axes[2].get_position().width * axes[2].figure.get_figwidth() * 72
    draw_report(step.report, axes[2], size=7, title_chars=max(20, int(width_pt / 4.5)))
    if graph is not None:
        draw_episode_map(ep, graph, scene, t, ax=axes[3], title=f"step {t} at {step.viewpoint}", step_numbers=False,
                         legend=False)
    if ep.warnings:
        axes[0].figure.text(0.01, 0.005, "⚠ " + "; ".join(ep.warnings), fontsize=5.5, color=VERDICT_COLORS["false"],
                            va="bottom", gid="provenance-warning")
    return axes[0].figure
