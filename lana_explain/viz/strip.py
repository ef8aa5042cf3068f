"""The step strip, after the paper's behavioural-explanation figure: the steps of a route left to right,
and under each segment of the route the agent's report of it.

Segments (`report_segments`):
- episodes explained with ``report_mode="segment"``: each report covers its own span of steps
  (`Report.steps`); a segment is a span, and its text is the report at the span's last step;
- cumulative reports (each describes the whole route so far): the route is cut where the agent enters
  another room, or after `every` steps (the Explainer's own segment rule, `segment_starts`); the text
  of a segment is the cumulative report at its last step less the sentences the previous segment's
  report already said (shown as "…"), so each box says what the report added there ("(no new
  sentence)" when it added nothing).

Boxes wider than their segment are staggered over rows so that none overlaps another.
"""
from __future__ import annotations

import textwrap
from dataclasses import dataclass

import numpy as np
from matplotlib.figure import Figure

from ..explain.episode import ExplainedEpisode, Report
from ..explain.reports import segment_starts
from .style import PALETTE, ROLE, TEXT_WIDTH, VERDICT_COLORS, new_figure, styled

__all__ = ["Segment", "report_segments", "draw_step_strip", "detokenize"]

_PUNCT = {".", ",", ";", ":", "!", "?"}


def detokenize(words) -> str:
    """Report words joined as text ("walk out . turn" -> "walk out. turn")."""
    out = ""
    for w in words:
        out += w if (w in _PUNCT or not out) else " " + w
    return out


@dataclass
class Segment:
    """Steps first..last (inclusive) and the words that describe them."""

    first: int
    last: int
    text: str
    report: Report | None
    continued: bool = False        # the text continues the previous segment's (cumulative reports)


def report_segments(ep: ExplainedEpisode, every: int | None = 3) -> list[Segment]:
    """The episode's route in segments with their report text (see the module docstring)."""
    steps = ep.steps
    if not steps:
        return []
    reports = [s.report for s in steps]
    segment_mode = any(r is not None and r.mode == "segment" for r in reports)
    if segment_mode:
        starts = [r.steps[0] if r is not None else (i if i == 0 else None) for i, r in enumerate(reports)]
        for i in range(len(starts)):
            if starts[i] is None:
                starts[i] = starts[i - 1]
    else:
        regions = [ep.episode.regions.get(v) for v in ep.path]
        starts = segment_starts(regions, len(steps), every)
    groups: list[tuple[int, int]] = []
    for t, s in enumerate(starts):
        if groups and groups[-1][0] == s:
            groups[-1] = (s, t)
        else:
            groups.append((s, t))
    out: list[Segment] = []
    previous: set[str] = set()
    for a, b in groups:
        r = reports[b]
        if r is None:
            out.append(Segment(a, b, "", None))
            continue
        if segment_mode:
            out.append(Segment(a, b, detokenize(r.words), r))
            continue
        sentences = _sentences(r.words)
        new = [x for x in sentences if x not in previous]
        shared = len(new) < len(sentences)
        text = " ".join(new) if new else "(no new sentence)"
        out.append(Segment(a, b, ("… " if shared and new else "") + text, r, continued=shared))
        previous = set(sentences)
    return out


def _sentences(words) -> list[str]:
    """Sentences of a report ('.'-terminated), as text."""
    out, cur = [], []
    for w in words:
        cur.append(w)
        if w == ".":
            out.append(detokenize(cur))
            cur = []
    if cur:
        out.append(detokenize(cur))
    return out


def _rows(spans: list[tuple[float, float]]) -> list[int]:
    """Greedy row per box so that boxes in one row do not overlap (spans in x order)."""
    ends: list[float] = []
    rows = []
    for x0, x1 in spans:
        for r, e in enumerate(ends):
            if x0 >= e + 0.1:
                ends[r] = x1
                rows.append(r)
                break
        else:
            ends.append(x1)
            rows.append(len(ends) - 1)
    return rows


@styled
def draw_step_strip(ep: ExplainedEpisode, ax=None, every: int | None = 3, width: float = TEXT_WIDTH,
                    fontsize: float = 6.5) -> Figure:
    """Steps 0..n-1 as nodes (on the reference path: green, off it: vermillion, STOP: a square; the
    room below each), segment brackets, and under each segment a box with its report text (gid
    ``segment-i``). A wrong-turn step is marked with an ×."""
    segs = report_segments(ep, every)
    n = len(ep.steps)
    step_in = width / max(n, 1)
    chars_per_in = 72 / (0.55 * fontsize)
    line_h = fontsize * 1.45 / 72                      # inches per text line
    boxes = []
    for s in segs:
        span = max(s.last - s.first + 1, 2.6)          # a box is at least 2.6 steps wide
        cols = max(10, int(span * step_in * chars_per_in * 0.85))
        txt = textwrap.fill(s.text or "(no report)", cols)
        if s.report is not None and s.report.claims:
            v = [c.verdict for c in s.report.claims]
            txt += f"\n✓ {v.count('true')}  ✗ {v.count('false')}  ? {v.count('unverifiable')}"
        c = (s.first + s.last) / 2
        boxes.append((txt, c, (c - span / 2, c + span / 2)))
    rows = _rows([b[2] for b in boxes])
    row_lines = [0] * (max(rows, default=0) + 1)
    for (txt, _, _), r in zip(boxes, rows):
        row_lines[r] = max(row_lines[r], txt.count("\n") + 1)
    text_in = sum(row_lines) * line_h + 0.12 * len(row_lines)
    head_in = 0.95
    height = head_in + text_in
    if ax is None:
        fig = new_figure(width, height)
        ax = fig.add_subplot()
    fig = ax.figure
    ax.set_axis_off()
    ax.set_xlim(-0.5, n - 0.5)
    unit = 1.0 / 0.55                                   # y units per inch: the node band is ~0.55 in
    ax.set_ylim(-0.75 - text_in * unit, 0.9)
    wrong = {t.steps[0] for t in ep.tags("wrong_turn") if t.steps}
    xs = np.arange(n)
    ax.plot(xs, np.zeros(n), color=PALETTE["grey"], lw=0.8, zorder=1)
    for s in ep.steps:
        color = ROLE["reference"] if s.on_reference else ROLE["agent"]
        node = ax.scatter([s.t], [0], s=55, marker="s" if s.stopped else "o", color=color, edgecolor="k",
                          linewidths=0.4, zorder=3)
        node.set_gid(f"step-{s.t}")
        ax.text(s.t, 0.32, str(s.t), ha="center", va="bottom", fontsize=fontsize)
        ax.text(s.t, -0.28, (s.region or "?")[:11], ha="center", va="top", fontsize=fontsize - 1.5,
                color="#555555")
        if s.t in wrong:
            m = ax.scatter([s.t], [0.62], s=30, marker="X", color=ROLE["failure"], zorder=4)
            m.set_gid("failure-wrong_turn")
    tops = [-0.8 - unit * (sum(row_lines[:r]) * line_h + 0.12 * r) for r in range(len(row_lines))]
    for i, (seg, (txt, c, _), r) in enumerate(zip(segs, boxes, rows)):
        x0, x1 = seg.first - 0.42, seg.last + 0.42
        ax.plot([x0, x0, x1, x1], [-0.55, -0.65, -0.65, -0.55], color="#333333", lw=0.7)
        if r:
            ax.plot([c, c], [-0.65, tops[r]], color="#bbbbbb", lw=0.5, zorder=0)
        claims = seg.report.claims if seg.report is not None else []
        edge = (VERDICT_COLORS["false"] if any(c.verdict == "false" for c in claims) else
                VERDICT_COLORS["true"] if any(c.verdict == "true" for c in claims) else "#bbbbbb")
        t = ax.text(c, tops[r], txt, ha="center", va="top", fontsize=fontsize, linespacing=1.2,
                    fontstyle="italic" if seg.report is None else "normal",
                    bbox=dict(boxstyle="round,pad=0.25", facecolor="#f7f7f7", edgecolor=edge,
                              lw=1.0 if claims else 0.5))
        t.set_gid(f"segment-{i}")
    warn = f"\n⚠ {'; '.join(ep.warnings)}" if ep.warnings else ""
    ax.set_title(f"{ep.agent.name} on {ep.instr_id}: the route in steps and, under each segment, "
                 f"its report ({'success' if ep.success else 'failure'})\nbox edge: a false claim in "
                 f"vermillion, else green where a claim is true; ✓ true ✗ false ? unverifiable{warn}", loc="left",
                 wrap=True)
    return fig
