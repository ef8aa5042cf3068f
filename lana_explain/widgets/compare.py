"""CompareWidget: two or more agents on one instruction, their steps synchronised by one slider, the step
where they diverge highlighted, their reports side by side.

Child widgets: `overview_image` (every trajectory on one map, the divergence ringed), `slider`, `play`
(jslinked), `divergence_button` (go to the divergence step), `divergence_html` (the banner), `split_html`
(the split's paired statistics, where given), and per
agent, in source order: `columns` (VBox, outlined at the divergence step), `titles`, `maps`,
`candidate_images`, `step_htmls`, `report_htmls`; `errors`.
"""
from __future__ import annotations

from typing import Sequence

import ipywidgets as W

from ..explain.compare import AgentComparison
from ..explain.episode import ExplainedEpisode
from ..explain.html import claims_html, paired_html, warnings_html
from ..viz.compare import comparison_episodes, draw_comparison
from ..viz.step import draw_candidates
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

    def refresh(self) -> None:
        """Every column at step t (an agent that stopped earlier shows its last step)."""
        t, div = self.t, self.divergence
        here = div is not None and t == div
        if div is None:
            self.divergence_html.value = "<b>identical trajectories</b>"
        elif here:
            moves = "; ".join(f"{esc(e.agent.name)} → {esc(e.steps[t].action_label)}" for e in self.episodes
                              if t < len(e.steps))
            self.divergence_html.value = (f'<div style="border:{_MARK};padding:3px"><b>step {t}: the agents '
                                          f'diverge here</b> — {moves}</div>')
        else:
            rel = "agree up to it" if t < div else "have parted"
            self.divergence_html.value = f"divergence at step {div} (at step {t} they {rel})"
        for k, e in enumerate(self.episodes):
            te = min(t, len(e.steps) - 1)
            s = e.steps[te]
            self.columns[k].layout.border = _MARK if here else "1px solid #ddd"
            show_png(self.maps[k], self._cache.image(("map", k, te), lambda: self._map_frames(k).png(te)))
            show_png(self.candidate_images[k], self._cache(("candidates", k, te), lambda: draw_candidates(s)))
            ended = f" (stopped at step {te})" if te < t else ""
            self.step_htmls[k].value = (f"<b>step {te}</b>{ended} at <code>{esc(s.viewpoint)}</code> "
                                        f"({esc(s.region or '?')}) → <b>{esc(s.action_label)}</b> "
                                        f"(p {s.probs[s.chosen]:.2f})")
            r = s.report
            self.report_htmls[k].value = ("<i>no report</i>" if r is None else
                                          f"report of steps {r.steps[0]}–{r.steps[1]}: "
                                          f"<q>{claims_html(r.words, r.claims)}</q> "
                                          f"({sum(c.verdict == 'false' for c in r.claims)} of {len(r.claims)} "
                                          "claims false)")
