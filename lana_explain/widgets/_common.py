"""What every widget shares: figures as PNG bytes, the error area and the one callback guard."""
from __future__ import annotations

import functools
import html
import io
import struct
import traceback
from typing import Callable

import ipywidgets as W
import numpy as np
from matplotlib.figure import Figure

from ..errors import ConfigError, DataError
from ..viz.style import figure_style

__all__ = ["CSS_DPI", "device_pixel_ratio", "set_device_pixel_ratio", "render_dpi", "png", "png_size", "show_png",
           "PngCache", "image", "ErrorArea", "tags_html", "esc"]

#: CSS pixels per inch of figure: a widget shows a w x h inch figure at (w x CSS_DPI) x (h x CSS_DPI) CSS
#: pixels (the CSS inch; 8 pt text reads as 10.7 px)
CSS_DPI = 96
_DPR = [2.0]

esc = html.escape


def device_pixel_ratio() -> float:
    """Device pixels per CSS pixel that widget images are rendered for (default 2, a HiDPI screen)."""
    return _DPR[0]


def set_device_pixel_ratio(ratio: float) -> None:
    """Render the images of widgets drawn from now on for `ratio` device pixels per CSS pixel (1: a
    plain screen, half the pixels per side and faster; 2: HiDPI)."""
    if not 0.5 <= float(ratio) <= 4:
        raise ConfigError(f"device pixel ratio {ratio!r}: pick one between 0.5 and 4")
    _DPR[0] = float(ratio)


def render_dpi() -> float:
    """The dpi widget figures are rendered at: CSS_DPI x the device pixel ratio."""
    return CSS_DPI * device_pixel_ratio()


def png(fig: Figure, dpi: float | None = None) -> bytes:
    """`fig` as PNG bytes at `dpi` (default `render_dpi()`), no metadata: the same figure gives the same
    bytes. Drawn on an Agg canvas at `dpi` (the pixels `savefig` draws; its layout engine runs as in
    savefig) and written by PIL at zlib level 1 (a widget's image is made while the user waits), as RGB
    where every pixel is opaque (a quarter less to compress), else RGBA."""
    return agg_png(fig, render_dpi() if dpi is None else dpi)


def agg_png(fig: Figure, dpi: float, canvas=None) -> bytes:
    """`png`'s drawing: `fig` at `dpi` on `canvas` (default a new FigureCanvasAgg), the figure's own dpi
    kept as it was."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg

    canvas = canvas if canvas is not None else FigureCanvasAgg(fig)
    old = fig.dpi
    with figure_style():
        fig.dpi = dpi
        try:
            canvas.draw()
        finally:
            fig.dpi = old
        return rgba_png(np.asarray(canvas.buffer_rgba()))


def rgba_png(rgba: np.ndarray) -> bytes:
    """An RGBA pixel array as PNG bytes (zlib level 1, no metadata): RGB where it is all opaque."""
    from PIL import Image

    opaque = bool((rgba[..., 3] == 255).all())
    buf = io.BytesIO()
    Image.fromarray(np.ascontiguousarray(rgba[..., :3]) if opaque else rgba).save(buf, format="png", compress_level=1)
    return buf.getvalue()


def png_size(data: bytes) -> tuple[int, int]:
    """(width, height) in pixels of PNG bytes, from the IHDR chunk."""
    if not bytes(data[:8]) == b"\x89PNG\r\n\x1a\n":
        raise DataError("not PNG bytes")
    return struct.unpack(">II", bytes(data[16:24]))


def show_png(widget: W.Image, data: bytes, dpr: float | None = None) -> None:
    """Show PNG bytes rendered for `dpr` (default `device_pixel_ratio()`) in an Image widget at their
    CSS size, pixels / dpr: a screen of that ratio draws them pixel for pixel, never upscaled (the
    widget's max-width of 100% may only scale them down)."""
    dpr = device_pixel_ratio() if dpr is None else dpr
    widget.value = data
    widget.layout.width = f"{png_size(data)[0] / dpr:g}px" if data else None


class PngCache:
    """Figures as PNG by key, drawn once: `cache(key, draw)` calls `draw()` (a Figure) on a miss; the
    oldest entries go beyond `size`."""

    def __init__(self, size: int = 256) -> None:
        self.size = size
        self._png: dict[tuple, bytes] = {}

    def __call__(self, key: tuple, draw: Callable[[], Figure]) -> bytes:
        return self.image(key, lambda: png(draw()))

    def image(self, key: tuple, make: Callable[[], bytes]) -> bytes:
        """PNG bytes by key (and the device pixel ratio they are rendered for), made by `make()` on a miss."""
        key = (*key, device_pixel_ratio())
        if key not in self._png:
            if len(self._png) >= self.size:
                self._png.pop(next(iter(self._png)))
            self._png[key] = make()
        return self._png[key]

    def clear(self) -> None:
        self._png.clear()


def image() -> W.Image:
    """An empty PNG Image widget that scales down to its box; `show_png` gives it its width."""
    return W.Image(format="png", layout=W.Layout(max_width="100%", height="auto", object_fit="contain"))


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
