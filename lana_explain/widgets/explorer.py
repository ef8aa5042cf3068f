"""StepExplorer: one explained episode, step by step — map, candidates, instruction heat map, the report
of the route so far, the selected attention or attribution and the failure tags, all at step t.

    StepExplorer(ep, world, explainer)        # an ExplainedEpisode (explainer: attributions on demand)
    StepExplorer.live(explainer, episode)     # drive a run: "Next step" advances the agent

Child widgets (for notebooks, tests and browsers): `slider` (IntSlider over t), `play` (Play,
jslinked to the slider), `back_button`/`forward_button`, `advance_button`/`finish_button` (live runs),
`method_select` ("attention" or an attribution method), `subject_select` (words | views), `target_select`
(what of the chosen action an attribution explains: `explain.attribution.OBJECTIVES`, or the default),
`view_select`/`layer_select`/`head_select` (attention), `rows_checkbox` (every query row of an
attention map, else the action tokens' only), `compute_all_button`, `progress` (IntProgress
of on-demand work), `header_html`, `step_html`, `map_image`, `candidates_image`, `instruction_image`,
`report_html` (the model's own words, each claim coloured by its verdict, the evidence on hover and the
false ones listed), `constrained_checkbox` (shows the constrained decoding beside them, where it ran),
`report_image`, `detail_image` (attention matrix or attribution bars), `detail_html`
(why the detail is missing, when it is), `tags_html`, `errors` (an ErrorArea).
"""
from __future__ import annotations

from contextlib import ExitStack, contextmanager

import ipywidgets as W
import numpy as np

from ..errors import ConfigError, DataError
from ..explain.attribution import OBJECTIVES, list_methods
from ..explain.episode import ExplainedEpisode
from ..explain.failures import decisive_steps
from ..explain.html import claims_html, warnings_html
from ..viz.matrices import attention_size, draw_attention, draw_attribution
from ..viz.frames import FigureFrames
from ..viz.step import (candidates_figure, draw_candidates, draw_instruction, draw_report, instruction_figure,
                        report_figure, shaded_words)
from ..viz.style import figure_style, new_figure
from ..viz.topdown import EpisodeMapFrames
from ._common import ErrorArea, PngCache, esc, image, render_dpi, show_png, tags_html

__all__ = ["StepExplorer", "ATTENTION", "SUBJECTS", "path_summary", "metrics_summary"]


def _reason(evidence: dict) -> str:
    """A claim's evidence in a line: its reason first."""
    ev = dict(evidence)
    head = ev.pop("reason", None)
    return "; ".join(([str(head)] if head else []) + [f"{k} {v}" for k, v in sorted(ev.items())])

ATTENTION = "attention"
SUBJECTS = ("words", "views")


def path_summary(ep: ExplainedEpisode, graph) -> str:
    """What can be said of a route without a goal: moves, length, rooms passed, whether it stopped."""
    path = ep.path
    rooms: list[str] = []
    for vp in path:
        r = ep.episode.regions.get(vp)
        if r and (not rooms or rooms[-1] != r):
            rooms.append(r)
    ended = "stopped" if ep.steps and ep.steps[-1].stopped else "not stopped yet"
    return (f"goal unknown — path so far: {len(path) - 1} moves, {graph.path_length(path):.1f} m"
            + (f", rooms {' → '.join(rooms)}" if rooms else "") + f", {ended}")


def metrics_summary(ep: ExplainedEpisode, final: bool = True) -> str:
    m = ep.metrics
    verdict = ("success" if ep.success else "failure") if final else "so far"
    return (f"NE {m.get('nav_error', float('nan')):.2f} m · {verdict} · SPL {m.get('spl', float('nan')):.2f}"
            f" · nDTW {m.get('ndtw', float('nan')):.2f}")


def _one_axes():
    """A figure of one axes (its size set by each frame)."""
    fig = new_figure()
    fig.add_subplot()
    return fig


class StepExplorer(W.VBox):
    """An ExplainedEpisode step by step (see the module docstring for the child widgets).

    `explainer` computes attributions the steps lack, on demand (stored in the step); without one the
    method selector lists only what the episode stores. `goal_known=False` (an instruction typed for
    a start viewpoint only) shows the path so far instead of metrics and tags. `run`: the unfinished
    ExplanationRun that `ep` comes from (what `live` passes). `show_3d`: the house in 3D below the map
    (`scene_html`, meshcat in an iframe), built once; its current step follows the slider in the
    browser, the kernel sends nothing per step."""

    def __init__(self, ep: ExplainedEpisode, world, explainer=None, *, goal_known: bool = True,
                 run=None, show_3d: bool = False) -> None:
        if not isinstance(ep, ExplainedEpisode):
            raise ConfigError(f"StepExplorer takes an ExplainedEpisode, not {type(ep).__name__}")
        if not ep.steps:
            raise DataError(f"{ep.instr_id}: the episode has no steps to explore")
        self.ep, self.world, self.explainer, self.goal_known = ep, world, explainer, goal_known
        self.run = run                                     # the ExplanationRun of a live explorer
        self.graph, self.scene = world.graph(ep.episode.scan), world.scene(ep.episode.scan)
        self._cache = PngCache()
        self._frames: dict[tuple, EpisodeMapFrames] = {}     # the map of this episode, laid out once
        self._panels: dict[tuple, FigureFrames] = {}         # candidates, instruction, report: built once
        self._quiet = False
        self._pending: list | None = None                     # updates of a `_together` block
        self.errors = ErrorArea()
        last = len(ep.steps) - 1
        self.slider = W.IntSlider(value=0, min=0, max=last, description="step", continuous_update=False)
        self.play = W.Play(value=0, min=0, max=last, interval=1500, description="play")
        self._link = W.jslink((self.play, "value"), (self.slider, "value"))
        self.back_button = W.Button(icon="step-backward", tooltip="previous step", layout=W.Layout(width="40px"))
        self.forward_button = W.Button(icon="step-forward", tooltip="next step", layout=W.Layout(width="40px"))
        live = {} if run is not None else {"display": "none"}
        self.advance_button = W.Button(description="Next step", button_style="primary",
                                       tooltip="the agent takes its next action", layout=W.Layout(**live))
        self.finish_button = W.Button(description="Run to the end", layout=W.Layout(**live))
        if run is not None:
            self._live_state()
        self.method_select = W.Dropdown(options=self._method_options(), value=ATTENTION, description="explain")
        self.subject_select = W.Dropdown(options=SUBJECTS, value="words", description="over")
        self.target_select = W.Dropdown(options=[("default", None)] + [(o, o) for o in OBJECTIVES], value=None,
                                        description="target", tooltip="what of the chosen action is explained: "
                                        "default is contrast:reference at a failed episode's wrong turn, else logit")
        self.view_select = W.Dropdown(options=self._view_options(), description="view")
        self.layer_select = W.Dropdown(description="layer", layout=W.Layout(width="150px"))
        self.head_select = W.Dropdown(description="head", layout=W.Layout(width="150px"))
        self.rows_checkbox = W.Checkbox(value=False, description="every query row", indent=False,
                                        tooltip="off: only the action tokens' rows (candidates, STOP)")
        self.compute_all_button = W.Button(description="for every step", tooltip="compute the selected "
                                           "attribution at every step", disabled=explainer is None)
        self.progress = W.IntProgress(value=0, min=0, max=1, description="", layout=W.Layout(visibility="hidden"))
        self.constrained_checkbox = W.Checkbox(value=False, description="show the constrained decoding", indent=False,
                                               tooltip="the guard's words beside the model's (only where it ran)",
                                               layout=W.Layout(display="none"))
        self.header_html, self.step_html, self.report_html = W.HTML(), W.HTML(), W.HTML()
        self.detail_html, self.tags_html = W.HTML(), W.HTML()
        self.map_image, self.candidates_image = image(), image()
        self.show_3d, self.scene_html = show_3d, W.HTML()
        if show_3d:
            self._draw_3d()
        self.instruction_image, self.report_image, self.detail_image = image(), image(), image()
        self._set_heads()

        g = self.errors.guard
        self.slider.observe(g(lambda _: self.refresh()), names="value")
        self.back_button.on_click(g(lambda _: self.show(self.t - 1)))
        self.forward_button.on_click(g(lambda _: self.show(self.t + 1)))
        self.advance_button.on_click(g(lambda _: self.advance()))
        self.finish_button.on_click(g(lambda _: self.advance(until_end=True)))
        for w in (self.method_select, self.subject_select, self.target_select, self.view_select, self.layer_select,
                  self.head_select, self.rows_checkbox):
            w.observe(g(self._selection_changed), names="value")
        self.constrained_checkbox.observe(g(lambda _: self._show_report()), names="value")
        self.compute_all_button.on_click(g(lambda _: self.compute_all()))

        controls = W.HBox([self.play, self.back_button, self.slider, self.forward_button, self.advance_button,
                           self.finish_button])
        selectors = W.HBox([self.method_select, self.subject_select, self.target_select, self.view_select, self.layer_select,
                            self.head_select, self.rows_checkbox, self.compute_all_button, self.progress],
                           layout=W.Layout(flex_flow="row wrap"))
        side = W.VBox([self.candidates_image, self.step_html], layout=W.Layout(width="280px"))
        super().__init__([self.header_html, controls, selectors, W.HBox([self.map_image, side]),
                          *([self.scene_html] if show_3d else []),
                          self.instruction_image, self.constrained_checkbox, self.report_html, self.report_image,
                          self.detail_html,
                          self.detail_image, self.tags_html, self.errors])
        self.refresh()

    # ------------------------------------------------------------------ live runs
    @classmethod
    def live(cls, explainer, episode, *, goal_known: bool = True) -> "StepExplorer":
        """An explorer that drives `explainer` on `episode`: it takes the first action now, and one
        more per click on "Next step" (or all of them with "Run to the end")."""
        run = explainer.start(episode)
        run.step()
        return cls(run.result(), explainer.world, explainer, goal_known=goal_known, run=run)

    def advance(self, until_end: bool = False) -> None:
        """Take the live run's next action (all remaining ones with `until_end`) and show it."""
        if self.run is None:
            raise ConfigError("this explorer shows a finished episode; StepExplorer.live(...) drives a run")
        if self.run.finished:
            raise DataError(f"{self.ep.instr_id}: the agent has stopped; there is no next step")
        while True:
            self.run.step()
            if not until_end or self.run.finished:
                break
        self.ep = self.run.result()
        self._cache.clear()                                # the map of every t shows the longer route
        self._frames.clear()
        last = len(self.ep.steps) - 1
        self.play.max = self.slider.max = last
        self._live_state()
        if self.show_3d:
            self._draw_3d()                                # the page holds one group per step: more steps now
        self.show(last)

    def _live_state(self) -> None:
        done = self.run.finished
        self.advance_button.disabled = self.finish_button.disabled = done
        self.advance_button.description = "stopped" if done else "Next step"

    # ------------------------------------------------------------------ state
    @property
    def t(self) -> int:
        return int(self.slider.value)

    @property
    def step(self):
        return self.ep.steps[self.t]

    @property
    def finished(self) -> bool:
        return self.run is None or self.run.finished

    def show(self, t: int) -> None:
        """Go to step t (clipped to the episode); the slider's observer redraws."""
        t = max(0, min(int(t), len(self.ep.steps) - 1))
        if t == self.slider.value:
            self.refresh()
        self.slider.value = t

    def _method_options(self) -> list[str]:
        if self.explainer is not None:
            return [ATTENTION] + list_methods()
        stored = {k.split(":")[0] for s in self.ep.steps for k in s.attributions}
        return [ATTENTION] + sorted(stored)

    def _view_options(self) -> list[str]:
        names: list[str] = []
        for s in self.ep.steps:
            names += [n for n in s.attention if n not in names]
        return names or ["(none recorded)"]

    def _selection_changed(self, change) -> None:
        if not self._quiet:
            self.refresh()

    def _set_heads(self) -> None:
        """Layer/head options of the selected attention view ("mean" and each index)."""
        view = self.step.attention.get(self.view_select.value)
        self._quiet = True                    # option changes are not a user's selection
        try:
            for sel, axis in ((self.layer_select, "layer"), (self.head_select, "head")):
                n = view.array.shape[view.axes.index(axis)] if view is not None and axis in view.axes else 0
                if view is not None and view.labels.get(axis) == ["mean"]:
                    n = 0                         # only the mean was kept (the default, not full_attention)
                opts = [("mean", "mean")] + [(str(i), i) for i in range(n)]
                if [o if isinstance(o, tuple) else (o, o) for o in sel.options] != opts:
                    keep = sel.value if sel.value in [v for _, v in opts] else "mean"
                    sel.options = opts
                    sel.value = keep
            every_row = view is not None and view.labels.get("query", 0) == view.labels.get("key", 1)
            self.rows_checkbox.disabled = view is None or ("query" in view.axes and not every_row)
            if self.rows_checkbox.disabled:
                self.rows_checkbox.value = False
        finally:
            self._quiet = False

    # ------------------------------------------------------------------ on-demand attributions
    def _objective(self, t: int) -> str:
        """The attribution target at step t: the selected one, or the Explainer's default there."""
        if self.target_select.value is not None:
            return self.target_select.value
        return "contrast:reference" if t in decisive_steps(self.ep) else "logit"

    def _key(self, subject: str, t: int | None = None) -> str:
        """Where the selected method's attribution over `subject` at step t is stored (`Explainer.attribute`)."""
        objective = self._objective(self.t if t is None else t)
        return f"{self.method_select.value}:{subject}" + ("" if objective == "logit" else f":{objective}")

    def _keys(self, t: int | None = None) -> list[str]:
        """The attribution keys the current selection needs (instruction words, then the subject)."""
        if self.method_select.value == ATTENTION:
            return []
        return list(dict.fromkeys([self._key("words", t), self._key(self.subject_select.value, t)]))

    def compute(self, steps, keys=None) -> int:
        """Compute the selected attribution (or `keys`, "method:subject") where `steps` lack it,
        through the explainer, with progress; returns how many were computed."""
        if self.explainer is None:
            raise ConfigError("no explainer: this explorer shows only the attributions the episode stores")
        todo = [(t, k) for t in steps for k in (self._keys(t) if keys is None else list(keys))
                if k not in self.ep.steps[t].attributions]
        if not todo:
            return 0
        p = self.progress
        p.max, p.value, p.layout.visibility = len(todo), 0, "visible"
        try:
            for i, (t, k) in enumerate(todo):
                method, subject, *objective = k.split(":", 2)
                p.description = f"{method} t={t}"
                self.explainer.attribute(self.ep, t, method, subject, objective=objective[0] if objective else "logit")
                p.value = i + 1
        finally:
            p.layout.visibility = "hidden"
        return len(todo)

    def compute_all(self) -> None:
        self.compute(range(len(self.ep.steps)))
        self.refresh()

    # ------------------------------------------------------------------ drawing
    def _word_key(self) -> str | None:
        """The key that shades the instruction at t: the method over words, else attention."""
        step, m = self.step, self.method_select.value
        if m != ATTENTION and self._key("words") in step.attributions:
            return self._key("words")
        if "instruction" not in step.attention:
            return None
        layer, head = self.layer_select.value, self.head_select.value
        if m == ATTENTION and self.view_select.value == "instruction" and (layer, head) != ("mean", "mean"):
            return f"{ATTENTION}:{layer}:{head}"
        return ATTENTION

    def refresh(self) -> None:
        """Redraw everything at step t, every panel drawn first and then shown at once (`_together`). The
        selected attribution, where the step lacks it, is computed after that (given an explainer), the
        instruction shaded by attention and the detail saying so meanwhile, so the panels show step t
        throughout and a failure there leaves the rest of step t shown."""
        t, ep, step = self.t, self.ep, self.step
        self._set_heads()
        missing = ([k for k in self._keys() if k not in step.attributions] if self.explainer is not None else [])
        with self._together():
            self._set(self.header_html, self._header())
            marks = self.goal_known and self.finished
            self._show(self.map_image, self._cache.image(("map", t, marks), lambda: self._map_frames(marks).png(t)))
            self._show(self.candidates_image, self._cache.image(("candidates", t), lambda: self._panel(
                "candidates", candidates_figure).png(lambda fig: draw_candidates(step, fig.axes[0]))))
            p = step.probs[step.chosen]
            self._set(self.step_html, f"<b>step {t}</b> at <code>{esc(step.viewpoint)}</code> "
                      f"({esc(step.region or '?')})<br>→ <b>{esc(step.action_label)}</b> (p {p:.2f}, STOP "
                      f"{step.stop_prob:.2f})<br>entropy {step.entropy:.2f}, margin {step.margin:.2f}"
                      f"<br>{'on' if step.on_reference else 'off'} the reference path")
            self._show_report()
            if self.goal_known and self.finished:
                self._set(self.tags_html, tags_html(ep.failure_tags, t))
            else:
                self._set(self.tags_html, "<i>failure tags come when the run has ended</i>" if self.goal_known
                          else "<i>goal unknown: no failure tags</i>")
            self._show_instruction()
            if missing:
                self._no_detail(f"computing {', '.join(missing)} at step {t} …")
            else:
                self._show_detail()
        if missing:
            try:
                self.compute([t])
            finally:
                with self._together():
                    self._show_instruction()
                    self._show_detail()

    # ------------------------------------------------------------------ updates shown together
    @contextmanager
    def _together(self):
        """The widget updates made inside (`_set`, `_show`) are applied at its end, one after the other
        with nothing drawn in between, each widget's changes in one message (hold_sync); also where the
        block fails, so what was drawn is shown."""
        if self._pending is not None:
            yield
            return
        self._pending = []
        try:
            yield
        finally:
            pending, self._pending = self._pending, None
            with ExitStack() as stack:
                for w in dict.fromkeys(w for ws, _ in pending for w in ws):
                    stack.enter_context(w.hold_sync())
                for _, apply in pending:
                    apply()

    def _set(self, widget, value) -> None:
        """widget.value = value, at the end of the `_together` block it is in (else now)."""
        self._later((widget,), lambda: setattr(widget, "value", value))

    def _show(self, widget, data: bytes) -> None:
        """`show_png(widget, data)`, at the end of the `_together` block it is in (else now)."""
        self._later((widget, widget.layout), lambda: show_png(widget, data))

    def _later(self, widgets, apply) -> None:
        if self._pending is None:
            apply()
        else:
            self._pending.append((widgets, apply))

    def _show_instruction(self) -> None:
        t, wk = self.t, self._word_key()
        self._show(self.instruction_image, self._cache.image(("instruction", t, wk), lambda: self._panel(
            "instruction", instruction_figure).png(lambda fig: self._draw_instruction(wk, fig.axes[0]))))

    def _panel(self, name: str, make, **kwargs) -> FigureFrames:
        """The figure of panel `name` (made by `make`), drawn again at every step (`viz.frames.FigureFrames`:
        as a new figure would look, without making one)."""
        key = (name, render_dpi())
        if key not in self._panels:
            self._panels[key] = FigureFrames(make, render_dpi(), **kwargs)
        return self._panels[key]

    def _map_frames(self, marks: bool) -> EpisodeMapFrames:
        """The map of every step t (`viz.topdown.EpisodeMapFrames`: drawn as `draw_episode_map` draws it)."""
        key = (marks, render_dpi())
        if key not in self._frames:
            self._frames[key] = EpisodeMapFrames(self.ep, self.graph, self.scene, failures=marks, dpi=render_dpi())
        return self._frames[key]

    def _draw_3d(self) -> None:
        """The 3D page of this episode, every step drawn once, the shown one following the slider."""
        from ..viz.scene3d import scene3d

        self.scene3d = scene3d(self.graph, self.scene, self.ep, t=self.t).follow_slider(self.slider)
        self.scene_html.value = self.scene3d._repr_html_()

    def _header(self) -> str:
        ep = self.ep
        facts = metrics_summary(ep, self.finished) if self.goal_known else path_summary(ep, self.graph)
        live = "" if self.run is None else (" · live run" + (", ended" if self.run.finished else ""))
        return (warnings_html(ep.warnings)
                + f"<b>{esc(ep.agent.name)}</b> on <code>{esc(ep.instr_id)}</code> (scan {esc(ep.episode.scan)}){live}"
                f"<br>{esc(facts)}<br><i>{esc(ep.episode.instruction)}</i>")

    def _draw_instruction(self, key: str | None, ax=None):
        """The instruction at t shaded by `key` into `ax` (default a new `instruction_figure`)."""
        if key is not None:
            return draw_instruction(self.ep, self.t, key, ax=ax)
        with figure_style():
            ax = instruction_figure().axes[0] if ax is None else ax
            shaded_words(ax, self.ep.episode.words, np.zeros(len(self.ep.episode.words)), top=0.82)
            ax.set_title(f"instruction at step {self.t} (no word scores recorded)", loc="left", fontsize=7)
        return ax.figure

    def _show_report(self) -> None:
        r, t = self.step.report, self.t
        if r is None:
            self._set(self.report_html, "<i>no report at this step</i>")
            self._show(self.report_image, b"")
            return
        who = f" by {esc(r.speaker)}" if r.speaker else ""
        display = None if r.constrained is not None else "none"
        self._later((self.constrained_checkbox.layout,),
                    lambda: setattr(self.constrained_checkbox.layout, "display", display))
        constrained = bool(self.constrained_checkbox.value and r.constrained is not None)
        false = [c for c in r.claims if c.verdict == "false"]
        why = "".join(f"<li><span style='color:#D55E00'>{esc(' '.join(r.words[c.words[0]:c.words[1]]))}</span> "
                      f"({esc(c.kind)}): {esc(_reason(c.evidence))}</li>" for c in false)
        text = (f"<b>report of steps {r.steps[0]}–{r.steps[1]}</b> ({esc(r.mode)}{who}), its own words: "
                f"<q>{claims_html(r.words, r.claims)}</q> — {len(r.claims)} claims, {len(false)} false"
                + (f"<ul>{why}</ul>" if why else ""))
        if constrained:
            c = r.constrained
            text += (f"<br><b>constrained decoding</b> (the guard, from the world's labels; not the model's own "
                     f"words, changed words framed): <q>{claims_html(c['words'], c.get('claims') or [], c['changed_words'])}"
                     "</q>")
        self._set(self.report_html, text)
        self._show(self.report_image, self._cache.image(("report", t, constrained), lambda: self._panel(
            "report", report_figure).png(lambda fig: draw_report(r, ax=fig.axes[0], constrained=constrained))))

    def _show_detail(self) -> None:
        step, t, m = self.step, self.t, self.method_select.value
        if m == ATTENTION:
            view = step.attention.get(self.view_select.value)
            if view is None:
                return self._no_detail(f"no attention view {self.view_select.value!r} at step {t}")
            layer, head, rows = self.layer_select.value, self.head_select.value, self._rows(view)
            key = ("attention", t, view.name, layer, head, rows)
            picked = None if rows is None else list(rows)

            def draw(fig):
                fig.set_size_inches(attention_size(view, layer, head, picked))    # rows and labels vary by step
                draw_attention(view, layer, head, ax=fig.axes[0], rows=picked)
            self._show(self.detail_image, self._cache.image(
                key, lambda: self._panel("attention", _one_axes, always_solve=True).png(draw)))
        else:
            k = self._key(self.subject_select.value)
            a = step.attributions.get(k)
            if a is None:
                return self._no_detail(f"{k} is not stored at step {t}" +
                                       ("" if self.explainer else "; pass an explainer to compute it"))
            self._show(self.detail_image, self._cache(("attribution", t, k), lambda: draw_attribution(a)))
        self._set(self.detail_html, "")
        self._later((self.detail_image.layout,), lambda: setattr(self.detail_image.layout, "display", None))

    def _rows(self, view) -> tuple[int, ...] | None:
        """Query rows to draw: all (checkbox on), else those of the action tokens (candidates, STOP)."""
        if self.rows_checkbox.value:
            return None
        labels = view.labels.get(view.axes[-2], [])
        rows = tuple(i for i, s in enumerate(labels) if s.startswith("→ ") or s == "STOP")
        return rows or None

    def _no_detail(self, why: str) -> None:
        self._set(self.detail_html, f"<i>{esc(why)}</i>")
        self._later((self.detail_image.layout,), lambda: setattr(self.detail_image.layout, "display", "none"))
