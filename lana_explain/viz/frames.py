"""FigureFrames: one figure drawn again for every step of a widget, as the figure drawn anew would look.

A widget panel (the candidates, the instruction, the report) is the same figure at every step with other
artists in it. `FigureFrames(make, dpi)` builds the figure once (`make()`: a Figure and its axes, under
`RC`); `frames.png(draw)` removes what the last frame added, calls `draw(fig)` (which draws into
``fig.axes`` as the `draw_*` functions do given ``ax=``) and renders the figure on its Agg canvas at
`dpi`. The constrained layout is solved again, from the positions a new figure starts at, only when what
it reads has changed: the figure's size and each axes' tight box around its current position (titles,
tick labels and every text that counts in the layout). A frame therefore looks as ``png(draw(new
figure))`` does (tests/test_widgets.py compares their pixels), at a fraction of the cost: no figure,
axes or ticks are made, and the layout, most of a small figure's time, is usually reused.
"""
from __future__ import annotations

from typing import Callable

import numpy as np
from matplotlib.figure import Figure

from .style import figure_style

__all__ = ["FigureFrames"]


class FigureFrames:
    """Frames of one figure (see the module docstring). `solves` counts the layouts solved."""

    def __init__(self, make: Callable[[], Figure], dpi: float, *, always_solve: bool = False) -> None:
        """`always_solve`: every frame starts from the axes' positions as `make` left them and solves the
        layout, as a new figure does (for figures whose layout changes at every frame anyway, or whose
        draw moves axes: a colorbar takes its room from its parent's position)."""
        from matplotlib.backends.backend_agg import FigureCanvasAgg

        with figure_style():
            self.fig = make()
        self.dpi = float(dpi)
        self.fig.set_dpi(self.dpi)
        self.canvas = FigureCanvasAgg(self.fig)
        self._engine = self.fig.get_layout_engine()
        self._base_fig = set(self.fig.get_children())
        self._base = {ax: set(ax.get_children()) for ax in self.fig.axes}
        self._start: dict = {}          # where the layout starts from (see `png`)
        self._made = {ax: ax.get_position(original=True).frozen() for ax in self.fig.axes}
        self.always_solve = always_solve
        self._solved_for = None         # what the layout read when it was last solved
        self.solves = 0

    def _clear(self) -> None:
        """Remove the artists the last frame added (the axes and what `make` made stay)."""
        for ax, base in self._base.items():
            for c in ax.get_children():
                if c not in base:
                    if getattr(c, "colorbar", None) is not None:
                        c.colorbar.remove()        # its axes, and its parent's place for it in the layout
                    c.remove()
            ax.containers.clear()
            ax.relim()                             # the data limits of a new axes: none
        for c in self.fig.get_children():
            if c not in self._base_fig:
                c.remove()

    def _layout_input(self, renderer) -> tuple:
        """What the constrained layout reads: the figure's size and each axes' position and tight box."""
        from matplotlib import artist

        out = [tuple(self.fig.get_size_inches())]
        for ax in self.fig.axes:
            tb = artist._get_tightbbox_for_layout_only(ax, renderer)
            out.append((tuple(ax.get_position(original=True).bounds), None if tb is None else tuple(tb.bounds)))
        return tuple(out)

    def _layout(self) -> None:
        if self._engine is None:
            return
        renderer = self.canvas.get_renderer()
        if self.always_solve:
            self._engine.execute(self.fig)                   # from where the draw left the axes
            self.solves += 1
            return
        seen = self._layout_input(renderer)
        if seen == self._solved_for:
            return                                           # the layout of the last solve stands
        for ax, pos in self._start.items():                  # where a new figure's axes start
            ax._set_position(pos)
        self._engine.execute(self.fig)
        self.solves += 1
        self._solved_for = self._layout_input(renderer)

    def png(self, draw: Callable[[Figure], object]) -> bytes:
        """The frame `draw(fig)` draws, as PNG bytes (see `widgets._common.png`)."""
        from ..widgets._common import rgba_png

        with figure_style():
            self._clear()
            if self.always_solve:
                for ax, pos in self._made.items():
                    ax._set_position(pos)
            self.fig.set_layout_engine(self._engine if self._solved_for is None or self.always_solve else "none")
            draw(self.fig)
            if not self._start:           # a new figure's layout starts here: where its axes are made, or
                self._start = {ax: ax.get_position(original=True).frozen()      # where the draw settled
                               for ax in self.fig.axes}                        # them (`shaded_words`)
            self.fig.set_layout_engine("none")
            self._layout()
            self.canvas.draw()
            return rgba_png(np.asarray(self.canvas.buffer_rgba()))
