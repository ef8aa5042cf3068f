"""FailureBrowser: the episodes of a batch result directory (`explain.batch.explain_split`), filtered by
failure tag and agent, sorted by a metric; the selected one opens in a StepExplorer below.

Child widgets: `summary_html` (the run's summary.json per agent), `tag_select`, `agent_select`,
`sort_select`, `descending` (Checkbox), `count_html`, `histogram_image` (failure tags of the filtered
episodes), `episode_select` (Select; values are indices into `records`), `explorer_box` (holds
`explorer`, the open StepExplorer), `errors`.
"""
from __future__ import annotations

import json
import math
import os
from collections import Counter
from pathlib import Path
from typing import Mapping

import ipywidgets as W

from ..errors import DataError
from ..explain.batch import SUMMARY_FILE, read_episodes
from ..explain.episode import ExplainedEpisode
from ..explain.failures import TAG_KINDS, histogram
from ..explain.html import warnings_html
from ..viz.charts import draw_failure_histogram
from ._common import ErrorArea, esc, image, png, show_png
from .explorer import StepExplorer

__all__ = ["FailureBrowser", "SORT_METRICS"]

#: metrics the list can be sorted by (those the records carry)
SORT_METRICS = ("nav_error", "spl", "ndtw", "sdtw", "cls", "success", "oracle_error", "trajectory_length", "steps")
ANY = "(any)"


class FailureBrowser(W.VBox):
    """`explainer`: an Explainer (used for the episodes of its agent) or {agent name: Explainer}, so the
    opened explorer computes attributions on demand; without one it shows what the batch stored."""

    def __init__(self, batch_dir: str | os.PathLike, world, explainer=None) -> None:
        self.batch_dir = Path(batch_dir)
        self.records = read_episodes(self.batch_dir)
        if not self.records:
            raise DataError(f"{self.batch_dir}: no explained episodes (episodes.jsonl is missing or empty)")
        summary = self.batch_dir / SUMMARY_FILE
        self.summary = json.loads(summary.read_text()) if summary.exists() else None
        self.world = world
        if explainer is not None and not isinstance(explainer, Mapping):
            explainer = {explainer.agent.name: explainer}
        self.explainers = dict(explainer or {})
        self.explorer: StepExplorer | None = None
        self._opened: dict[int, ExplainedEpisode] = {}
        self._histogram_of: set[int] | None = None
        self.errors = ErrorArea()
        g = self.errors.guard

        counts = Counter(k for r in self.records for k in {t["kind"] for t in r["failure_tags"]})   # episodes per tag
        kinds = [k for k in TAG_KINDS if k in counts] + sorted(set(counts) - set(TAG_KINDS))
        agents = list(dict.fromkeys(r["agent"]["name"] for r in self.records))
        metrics = [m for m in SORT_METRICS if any(m in r["metrics"] for r in self.records)]
        self.tag_select = W.Dropdown(options=[(ANY, None)] + [(f"{k} ({counts[k]})", k) for k in kinds],
                                     description="tag")
        self.agent_select = W.Dropdown(options=[(ANY, None)] + [(a, a) for a in agents], description="agent")
        self.sort_select = W.Dropdown(options=metrics, value="nav_error" if "nav_error" in metrics else metrics[0],
                                      description="sort by")
        self.descending = W.Checkbox(value=True, description="descending", indent=False)
        self.count_html = W.HTML()
        self.histogram_image = image()
        self.summary_html = W.HTML(self._summary())
        self.episode_select = W.Select(options=[], rows=10, layout=W.Layout(width="100%"))
        self.explorer_box = W.VBox()
        for w in (self.tag_select, self.agent_select, self.sort_select, self.descending):
            w.observe(g(lambda _: self.update_list()), names="value")
        self.episode_select.observe(g(self._selected), names="value")
        filters = W.HBox([self.tag_select, self.agent_select, self.sort_select, self.descending])
        super().__init__([self.summary_html, filters,
                          W.HBox([W.VBox([self.count_html, self.episode_select], layout=W.Layout(width="55%")),
                                  self.histogram_image]),
                          self.errors, self.explorer_box])
        self.update_list()

    def _summary(self) -> str:
        if not self.summary:
            return f"<i>{esc(str(self.batch_dir))}: no {SUMMARY_FILE} (the run has not finished)</i>"
        rows = []
        for name, a in self.summary.get("agents", {}).items():
            m = a.get("metrics", {})
            nan = float("nan")
            rt = a.get("report_truth") or {}
            truth = (f"; reports {float(rt['true_rate']):.0%} with no false claim" if isinstance(rt.get("true_rate"),
                                                                                              (int, float)) else "")
            rows.append(warnings_html(a.get("warnings") or [])
                        + f"<b>{esc(name)}</b>: {esc(str(a.get('episodes', '?')))} episodes, "
                        f"SR {m.get('success_rate', nan):.2f}, SPL {m.get('spl', nan):.2f}, "
                        f"NE {m.get('nav_error', nan):.2f} m{truth}")
        return "<br>".join(rows)

    # ------------------------------------------------------------------ the list
    def filtered(self) -> list[int]:
        """Indices into `records` that pass the filters, in the selected order (missing values last)."""
        tag, agent, key = self.tag_select.value, self.agent_select.value, self.sort_select.value
        keep = [i for i, r in enumerate(self.records)
                if (agent is None or r["agent"]["name"] == agent)
                and (tag is None or any(t["kind"] == tag for t in r["failure_tags"]))]

        def value(i):
            v = self.records[i]["metrics"].get(key)
            return (v is None or not math.isfinite(v), -v if v is not None and self.descending.value else v or 0)

        return sorted(keep, key=value)

    def _label(self, i: int) -> str:
        r = self.records[i]
        v = r["metrics"].get(self.sort_select.value)
        tags = ", ".join(dict.fromkeys(t["kind"] for t in r["failure_tags"])) or "–"
        shown = f"{v:.2f}" if isinstance(v, (int, float)) else "n/a"
        return f"{r['instr_id']} · {r['agent']['name']} · {self.sort_select.value} {shown} · {tags}"

    def update_list(self) -> None:
        idx = self.filtered()
        self.episode_select.options = [(self._label(i), i) for i in idx]
        self.count_html.value = f"<b>{len(idx)}</b> of {len(self.records)} explained episodes"
        if set(idx) == self._histogram_of:
            return                                          # re-sorted only: the histogram stands
        self._histogram_of = set(idx)
        by_agent: dict[str, list] = {}
        for i in idx:
            r = self.records[i]
            by_agent.setdefault(r["agent"]["name"], []).append(r["failure_tags"])
        if by_agent:
            hist = {a: histogram(tags) for a, tags in by_agent.items()}
            show_png(self.histogram_image, png(draw_failure_histogram(hist, episodes={a: len(t) for a, t in
                                                                                     by_agent.items()})))
        self.histogram_image.layout.display = None if by_agent else "none"

    # ------------------------------------------------------------------ opening one
    def _selected(self, change) -> None:
        if change["new"] is not None:
            self.open_episode(change["new"])

    def episode(self, i: int) -> ExplainedEpisode:
        """Record i as an ExplainedEpisode (parsed once; on-demand attributions stay with it)."""
        if i not in self._opened:
            self._opened[i] = ExplainedEpisode.from_dict(self.records[i], source=f"{self.batch_dir} record {i}")
        return self._opened[i]

    def open_episode(self, i: int) -> StepExplorer:
        """Show record i in a StepExplorer below the list."""
        ep = self.episode(i)
        self.explorer = StepExplorer(ep, self.world, self.explainers.get(ep.agent.name))
        self.explorer_box.children = [self.explorer]
        return self.explorer
