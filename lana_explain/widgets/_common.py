"""What every widget shares: figures as PNG bytes, the error area and the one callback guard."""
from __future__ import annotations

import functools
import html
import io
import traceback
from typing import Callable

import ipywidgets as W
from matplotlib.figure import Figure

from ..viz.style import figure_style

__all__ = ["DPI", "png", "PngCache", "image", "ErrorArea", "tags_html", "esc"]

#: PNG resolution of widget figures (screen, not print)
DPI = 90

esc = html.escape


def png(fig: Figure, dpi: int = DPI) -> bytes:
    """`fig` as PNG bytes (no metadata: the same figure gives the same bytes)."""
    buf = io.BytesIO()
    with figure_style():
        fig.savefig(buf, format="png", dpi=dpi, metadata={"Software": None})
    return buf.getvalue()


class PngCache:
    """Figures as PNG by key, drawn once: `cache(key, draw)` calls `draw()` (a Figure) on a miss; the
    oldest entries go beyond `size`."""

    def __init__(self, size: int = 256) -> None:
        self.size = size
        self._png: dict[tuple, bytes] = {}

    def __call__(self, key: tuple, draw: Callable[[], Figure]) -> bytes:
        return self.image(key, lambda: png(draw()))

    def image(self, key: tuple, make: Callable[[], bytes]) -> bytes:
        """PNG bytes by key, made by `make()` on a miss."""
        if key not in self._png:
            if len(self._png) >= self.size:
                self._png.pop(next(iter(self._png)))
            self._png[key] = make()
        return self._png[key]

    def clear(self) -> None:
        self._png.clear()


def image(width: str | None = None) -> W.Image:
    """An empty PNG Image widget that scales down to its box."""
    return W.Image(format="png", layout=W.Layout(width=width, max_width="100%", height="auto",
                                                 object_fit="contain"))


class ErrorArea(W.HTML):
    """Where a failed callback says what went wrong (message, traceback folded); empty otherwise."""

    def __init__(self) -> None:
        super().__init__(value="")
        self.errors = 0

    def guard(self, fn: Callable) -> Callable:
        """`fn` as an observe/on_click handler: an exception is shown here instead of propagating, and
        the next call that succeeds clears it."""
        @functools.wraps(fn)
        def handler(*args, **kwargs):
            try:
                out = fn(*args, **kwargs)
            except Exception as exc:          # noqa: BLE001 — a widget callback must not die
                self.errors += 1
                tb = "".join(traceback.format_exception(type(exc), exc, exc.__traceback__))
                self.value = (f'<div style="color:#b00020;border:1px solid #b00020;padding:4px">'
                              f'<b>{esc(type(exc).__name__)}</b>: {esc(str(exc))}'
                              f'<details><summary>traceback</summary><pre style="font-size:10px">{esc(tb)}'
                              f'</pre></details></div>')
                return None
            self.value = ""
            return out

        return handler


def tags_html(tags, t: int | None = None) -> str:
    """Failure tags as chips; those concerning step `t` in bold with their message."""
    if not tags:
        return "<i>no failure tags</i>"
    chips = []
    for tag in tags:
        here = t is not None and t in tag.steps
        style = ("border:2px solid #D55E00;font-weight:bold" if here else "border:1px solid #888")
        steps = f" (steps {', '.join(map(str, tag.steps))})" if tag.steps else ""
        chips.append(f'<span title="{esc(tag.message)}" style="{style};border-radius:3px;padding:0 4px;'
                     f'margin-right:4px">{esc(tag.kind)}{esc(steps)}</span>'
                     + (f" <small>{esc(tag.message)}</small>" if here else ""))
    return "<div>tags: " + " ".join(chips) + "</div>"
