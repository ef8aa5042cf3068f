"""CompareWidget: two or more agents on one instruction, their steps synchronised by one slider, the step
where they diverge highlighted, their reports side by side.

Child widgets: `overview_image` (every trajectory on one map, the divergence ringed), `slider`, `play`
(jslinked), `divergence_button` (go to the divergence step), `divergence_html` (the banner), `split_html`
(the split's paired statistics, where given), and per
agent, in source order: `columns` (VBox, outlined at the divergence step), `titles`, `maps`,
`candidate_images`, `step_htmls`, `report_htmls`; `errors`.
"""
from __future__ import annotations

from contextlib import ExitStack
from typing import Sequence

import ipywidgets as W

from ..explain.compare import AgentComparison
from ..explain.episode import ExplainedEpisode
from ..explain.html import claims_html, paired_html, warnings_html
from ..viz.compare import comparison_episodes, draw_comparison
from ..viz.frames import FigureFrames
from ..viz.step import candidates_figure, draw_candidates
from ..viz.style import agent_color
from ..viz.topdown import EpisodeMapFrames, draw_episode_map
from ._common import ErrorArea, PngCache, esc, image, png, render_dpi, show_png, tags_html
from .explorer import metrics_summary, path_summary

__all__ = ["CompareWidget"]

_MARK = "2px solid #D55E00"


class CompareWidget(W.VBox):
    """`source`: an AgentComparison or ExplainedEpisodes of one instruction (agent names label the
    columns). `goal_known=False` (a typed instruction without a goal) leaves metrics and tags out.
    `split`: the split comparison these agents belong to (a summary.json's "comparison", or its
    "paired"), shown above the episode in `split_html`: each metric's paired difference with its
    interval, McNemar's test and the caveats, so one episode is read against the split."""

    def __init__(self, source: AgentComparison | Sequence[ExplainedEpisode], world, *,
                 goal_known: bool = True, split: dict | None = None) -> None:
        self.episodes, self.divergence = comparison_episodes(source)
        self.world, self.goal_known = world, goal_known
        first = self.episodes[0]
        self.graph, self.scene = world.graph(first.episode.scan), world.scene(first.episode.scan)
        self.errors = ErrorArea()
        self._cache = PngCache()
        self._frames: dict[tuple, EpisodeMapFrames] = {}
        self._panels: dict[tuple, FigureFrames] = {}       # each column's candidates figure, built once
        g = self.errors.guard
        last = max(len(e.steps) for e in self.episodes) - 1
        self.slider = W.IntSlider(value=0, min=0, max=last, description="step", continuous_update=False)
        self.play = W.Play(value=0, min=0, max=last, interval=1500)
        self._link = W.jslink((self.play, "value"), (self.slider, "value"))
        div = self.divergence
        self.divergence_button = W.Button(description=f"go to the divergence (step {div})" if div is not None
                                          else "identical trajectories", disabled=div is None)
        self.divergence_html = W.HTML()
        paired = (split or {}).get("paired", split or {})
        self.split_html = W.HTML("".join(paired_html(k, v) for k, v in paired.items()))
        self.overview_image = image()
        show_png(self.overview_image, png(self._overview()))
        same_words = len({e.episode.instruction for e in self.episodes}) == 1
        parts = [(W.HTML(self._title(k, e, same_words)), image(), image(), W.HTML(), W.HTML())
                 for k, e in enumerate(self.episodes)]
        self.titles, self.maps, self.candidate_images, self.step_htmls, self.report_htmls = map(list, zip(*parts))
        width = f"{100 // len(parts)}%"
        self.columns = [W.VBox(list(p), layout=W.Layout(padding="4px", margin="2px", width=width)) for p in parts]
        self.slider.observe(g(lambda _: self.refresh()), names="value")
        self.divergence_button.on_click(g(lambda _: setattr(self.slider, "value", self.divergence)))
        super().__init__([self.split_html, self.overview_image, W.HBox([self.play, self.slider, self.divergence_button]),
                          self.divergence_html, W.HBox(self.columns), self.errors])
        self.refresh()

    @property
    def t(self) -> int:
        return int(self.slider.value)

    def _title(self, k: int, e: ExplainedEpisode, same_words: bool) -> str:
        facts = metrics_summary(e) if self.goal_known else path_summary(e, self.graph)
        return (warnings_html(e.warnings) + f'<b style="color:{agent_color(k)}">{esc(e.agent.name)}</b><br><small>{esc(facts)}</small>'
                + ("" if same_words else f"<br><i>{esc(e.episode.instruction)}</i>")
                + (f"<br>{tags_html(e.failure_tags)}" if self.goal_known else ""))

    def _overview(self):
        if self.goal_known:
            return draw_comparison(self.episodes, self.graph, self.scene)
        first, rest = self.episodes[0], self.episodes[1:]
        return draw_episode_map(first, self.graph, self.scene, others=rest, failures=False,
                                title=first.instr_id + (f": diverge at step {self.divergence}"
                                                        if self.divergence is not None else ": same route"))

    def _map_frames(self, k: int) -> EpisodeMapFrames:
        """Agent k's map of every step (`EpisodeMapFrames`: drawn as `draw_episode_map` draws it, laid out once)."""
        key = (k, render_dpi())
        if key not in self._frames:
            e = self.episodes[k]
            self._frames[key] = EpisodeMapFrames(e, self.graph, self.scene, failures=self.goal_known, step_numbers=False,
                                                 title=lambda t, name=e.agent.name: f"{name}, step {t}", dpi=render_dpi())
        return self._frames[key]

    def _candidates(self, k: int, step) -> bytes:
        """Agent k's candidates at `step` as PNG, drawn into the column's one figure (`viz.frames.FigureFrames`)."""
        key = (k, render_dpi())
        if key not in self._panels:
            self._panels[key] = FigureFrames(candidates_figure, render_dpi())
        return self._panels[key].png(lambda fig: draw_candidates(step, fig.axes[0]))

    def refresh(self) -> None:
        """Every column at step t (an agent that stopped earlier shows its last step): every image drawn
        first, then all the widgets changed at once, each in one message (hold_sync)."""
        t, div = self.t, self.divergence
        here = div is not None and t == div
        updates: list[tuple[W.Widget, str, object]] = []
        if div is None:
            banner = "<b>identical trajectories</b>"
        elif here:
            moves = "; ".join(f"{esc(e.agent.name)} → {esc(e.steps[t].action_label)}" for e in self.episodes
                              if t < len(e.steps))
            banner = (f'<div style="border:{_MARK};padding:3px"><b>step {t}: the agents '
                      f'diverge here</b> — {moves}</div>')
        else:
            rel = "agree up to it" if t < div else "have parted"
            banner = f"divergence at step {div} (at step {t} they {rel})"
        updates.append((self.divergence_html, "value", banner))
        images = []
        for k, e in enumerate(self.episodes):
            te = min(t, len(e.steps) - 1)
            s = e.steps[te]
            updates.append((self.columns[k].layout, "border", _MARK if here else "1px solid #ddd"))
            images.append((self.maps[k], self._cache.image(("map", k, te), lambda: self._map_frames(k).png(te))))
            images.append((self.candidate_images[k], self._cache.image(("candidates", k, te),
                                                                       lambda: self._candidates(k, s))))
            ended = f" (stopped at step {te})" if te < t else ""
            updates.append((self.step_htmls[k], "value", f"<b>step {te}</b>{ended} at <code>{esc(s.viewpoint)}</code> "
                            f"({esc(s.region or '?')}) → <b>{esc(s.action_label)}</b> (p {s.probs[s.chosen]:.2f})"))
            r = s.report
            updates.append((self.report_htmls[k], "value", "<i>no report</i>" if r is None else
                            f"report of steps {r.steps[0]}–{r.steps[1]}: <q>{claims_html(r.words, r.claims)}</q> "
                            f"({sum(c.verdict == 'false' for c in r.claims)} of {len(r.claims)} claims false)"))
        widgets = [w for w, _, _ in updates] + [x for w, _ in images for x in (w, w.layout)]
        with ExitStack() as stack:
            for w in dict.fromkeys(widgets):
                stack.enter_context(w.hold_sync())
            for w, name, value in updates:
                setattr(w, name, value)
            for w, data in images:
                show_png(w, data)
