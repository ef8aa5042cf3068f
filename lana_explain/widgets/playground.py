"""Playground, for teaching and probing: type an instruction for a house and a start viewpoint and watch
the agent follow it step by step; pick a goal and have the speaker describe the shortest route to it;
edit the instruction (swap left/right, drop landmark words) and see both runs side by side.

A typed instruction is an `Episode` built on the spot. Without a goal its reference path is the start
viewpoint alone (the Explainer and FollowRollout read only the start of the path when following), so
the explorer shows the path so far and claims no success; with a goal, the reference path is the
shortest path from the start to it and the metrics and tags are real.

Child widgets: `scan_select`, `start_select`, `goal_select` (None = unknown), `heading_slider`
(degrees), `instruction_text`, `follow_button`, `describe_button`, `edit_select`, `whatif_button`,
`edited_html`, `description_html`, `route_image`, `output_box` (holds `explorer`, a live StepExplorer,
or `comparison`, the what-if CompareWidget), `errors`.
"""
from __future__ import annotations

import dataclasses
import math
import re
from typing import Callable, Iterable

import ipywidgets as W

from ..data.episodes import Episode
from ..errors import ConfigError
from ..explain.failures import LANDMARK_WORDS
from ..explain.reports import describe_routes
from ..metrics.claims import ROOM_NAMES, room_type
from ..viz.topdown import draw_topdown
from ._common import ErrorArea, esc, image, png, show_png
from .compare import CompareWidget
from .explorer import StepExplorer

__all__ = ["Playground", "swap_left_right", "drop_landmarks", "EDITS"]

_LR = re.compile(r"\b(left|right)\b", re.IGNORECASE)


def swap_left_right(text: str) -> str:
    """Every "left" becomes "right" and the other way round (case kept)."""
    def swap(m):
        w = m.group(0)
        new = "right" if w.lower() == "left" else "left"
        return new.capitalize() if w[0].isupper() else new

    return _LR.sub(swap, text)


def drop_landmarks(text: str, rooms: Iterable[str] = ()) -> str:
    """`text` without its landmarks (with their article): objects (`LANDMARK_WORDS`) and the rooms in
    `rooms` (region labels, with every name of their room types in the claims lexicon)."""
    types = {room_type(r) for r in rooms}
    names = {" ".join(k) for k, t in ROOM_NAMES.items() if t in types} | types
    phrases = sorted(set(LANDMARK_WORDS) | names, key=lambda p: (-len(p), p))
    pattern = re.compile(r"\b(?:(?:the|a|an)\s+)?(?:" + "|".join(re.escape(p) for p in phrases) + r")\b",
                         re.IGNORECASE)
    out = pattern.sub("", text)
    out = re.sub(r"\s+([.,;])", r"\1", re.sub(r"[ \t]+", " ", out))
    return out.strip()


#: what-if edits by id: (label, text -> text given the room names of the house)
EDITS: dict[str, tuple[str, Callable[[str, Iterable[str]], str]]] = {
    "swap_left_right": ("swap left and right", lambda text, rooms: swap_left_right(text)),
    "drop_landmarks": ("drop landmark words", drop_landmarks),
}


class Playground(W.VBox):
    """Follow, describe and what-if on any house of `world` with the explainer's agent (and speaker)."""

    def __init__(self, explainer, world) -> None:
        self.explainer, self.world = explainer, world
        self.explorer: StepExplorer | None = None
        self.comparison: CompareWidget | None = None
        self.description: str | None = None
        self._count = 0
        self.errors = ErrorArea()
        g = self.errors.guard
        self.scan_select = W.Dropdown(options=world.scans, description="house")
        self.start_select = W.Dropdown(description="start")
        self.goal_select = W.Dropdown(description="goal")
        self.heading_slider = W.IntSlider(value=0, min=0, max=330, step=30, description="heading °")
        self.instruction_text = W.Textarea(placeholder="Type an instruction, e.g. Walk out of the bedroom and "
                                           "turn left into the hallway.", layout=W.Layout(width="100%"))
        self.follow_button = W.Button(description="Follow", button_style="primary")
        self.describe_button = W.Button(description="Describe the route", tooltip="the speaker describes the "
                                        "shortest route from start to goal")
        self.edit_select = W.Dropdown(options=[(label, k) for k, (label, _) in EDITS.items()], description="what if")
        self.whatif_button = W.Button(description="Re-run edited")
        self.edited_html, self.description_html = W.HTML(), W.HTML()
        self.route_image = image()
        self.route_image.layout.display = "none"
        self.output_box = W.VBox()
        self.scan_select.observe(g(lambda _: self._set_viewpoints()), names="value")
        self.follow_button.on_click(g(lambda _: self.follow()))
        self.describe_button.on_click(g(lambda _: self.describe()))
        self.whatif_button.on_click(g(lambda _: self.what_if()))
        self._set_viewpoints()
        super().__init__([W.HBox([self.scan_select, self.start_select, self.goal_select, self.heading_slider],
                                 layout=W.Layout(flex_flow="row wrap")),
                          self.instruction_text,
                          W.HBox([self.follow_button, self.describe_button, self.edit_select, self.whatif_button]),
                          self.description_html, self.route_image, self.edited_html, self.errors, self.output_box])

    # ------------------------------------------------------------------ choices
    def _set_viewpoints(self) -> None:
        scan = self.scan_select.value
        opts = [(f"{vp} ({self.world.region(scan, vp) or '?'})", vp) for vp in self.world.graph(scan).viewpoints]
        self.start_select.options = opts
        self.goal_select.options = [("unknown", None)] + opts
        self.goal_select.value = None

    def episode(self, instruction: str | None = None) -> Episode:
        """The chosen house, start, heading and goal with `instruction` (default: the typed one)."""
        text = (self.instruction_text.value if instruction is None else instruction).strip()
        if not text:
            raise ConfigError("type an instruction first")
        scan, start, goal = self.scan_select.value, self.start_select.value, self.goal_select.value
        path = [start] if goal is None else self.world.graph(scan).shortest_path(start, goal)
        self._count += 1
        return Episode(instr_id=f"playground_{self._count}", path_id="playground", scan=scan, path=path,
                       heading=math.radians(self.heading_slider.value), instruction=text)

    # ------------------------------------------------------------------ actions
    def follow(self) -> StepExplorer:
        """The agent follows the typed instruction: a live explorer ("Next step" advances it)."""
        ep = self.episode()
        self.explorer = StepExplorer.live(self.explainer, ep, goal_known=self.goal_select.value is not None)
        self.comparison = None
        self.output_box.children = [self.explorer]
        return self.explorer

    def describe(self) -> str:
        """The speaker's description of the shortest route start → goal; it becomes the instruction, so
        Follow then asks whether the agent follows those words back to the goal."""
        ex, scan = self.explainer, self.scan_select.value
        start, goal = self.start_select.value, self.goal_select.value
        if goal is None:
            raise ConfigError("pick a goal to describe the route to it")
        if ex.speaker is None:
            raise ConfigError(f"{ex.agent.name} does not describe routes: give the Explainer a speaker=")
        graph = self.world.graph(scan)
        path = graph.shortest_path(start, goal)
        (d,) = describe_routes(ex.speaker, self.world, [(scan, path, math.radians(self.heading_slider.value), True)])
        self.description = d.text
        self.instruction_text.value = d.text
        self.description_html.value = (f"<b>{esc(ex.speaker.name)}</b> describes {esc(start)} → {esc(goal)} "
                                       f"({len(path) - 1} moves, {graph.path_length(path):.1f} m): "
                                       f"<q>{esc(d.text)}</q>")
        show_png(self.route_image, png(draw_topdown(graph, self.world.scene(scan), path=path, highlight=start,
                                                  title=f"{scan}: route {start} → {goal}")))
        self.route_image.layout.display = None
        return d.text

    def edited(self) -> str:
        """The typed instruction under the selected edit."""
        scan = self.scan_select.value
        rooms = sorted(set((self.world.regions(scan) or {}).values()))
        return EDITS[self.edit_select.value][1](self.instruction_text.value, rooms)

    def what_if(self) -> CompareWidget:
        """Run the typed and the edited instruction to the end and compare them."""
        original, edited = self.instruction_text.value.strip(), self.edited()
        if edited == original:
            raise ConfigError(f"'{EDITS[self.edit_select.value][0]}' changes nothing in this instruction")
        self.edited_html.value = f"edited: <q>{esc(edited)}</q>"
        first = self.episode(original)
        second = dataclasses.replace(first, instruction=edited)
        runs = []
        for e, label in ((first, "original"), (second, "edited")):
            ep = self.explainer.run(e)
            runs.append(dataclasses.replace(ep, agent=dataclasses.replace(ep.agent, name=f"{ep.agent.name} ({label})")))
        self.comparison = CompareWidget(runs, self.world, goal_known=self.goal_select.value is not None)
        self.explorer = None
        self.output_box.children = [self.comparison]
        return self.comparison
