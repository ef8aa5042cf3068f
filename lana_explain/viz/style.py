"""One figure style for every viz function, paper column widths, and deterministic export.

- `PALETTE`: the Okabe–Ito colour-blind-safe palette (Okabe & Ito 2008), by name; `ROLE` maps what a
  colour means in our figures (reference path, agent, second agent, chosen candidate, failure) to it.
- `COLUMN_WIDTH` (3.3 in) and `TEXT_WIDTH` (6.9 in): one and two columns of a two-column paper.
- `RC`: the matplotlib rc settings (DejaVu Sans, the font matplotlib ships, so every machine draws
  the same glyphs; 8 pt text; SVG text kept as text; a fixed SVG hash salt).
- `figure_style()`: a context manager that applies `RC`; `new_figure(...)` makes a Figure under it.
- `save_figure(fig, path)`: PNG, PDF or SVG by suffix, atomically, with fixed metadata, so the same
  ExplainedEpisode gives the same file byte for byte.

Figures are made with `matplotlib.figure.Figure` directly (no pyplot state, no `plt.show()`).
"""
from __future__ import annotations

import functools
import os
from contextlib import contextmanager
from pathlib import Path
from typing import Callable, Iterator, Sequence

import matplotlib as mpl
from matplotlib.figure import Figure

from ..errors import ConfigError
from ..files import atomic_file

__all__ = ["PALETTE", "ROLE", "AGENT_COLORS", "COLUMN_WIDTH", "TEXT_WIDTH", "RC", "figure_style", "new_figure",
           "save_figure", "save_all", "styled", "agent_color", "FORMATS"]

#: Okabe–Ito: distinguishable under the common colour-vision deficiencies
PALETTE = {
    "black": "#000000", "orange": "#E69F00", "sky_blue": "#56B4E9", "bluish_green": "#009E73",
    "yellow": "#F0E442", "blue": "#0072B2", "vermillion": "#D55E00", "reddish_purple": "#CC79A7",
    "grey": "#999999",
}
ROLE = {
    "reference": PALETTE["bluish_green"], "agent": PALETTE["vermillion"], "agent2": PALETTE["blue"],
    "chosen": PALETTE["vermillion"], "candidate": PALETTE["sky_blue"], "stop": PALETTE["reddish_purple"],
    "failure": PALETTE["black"], "positive": PALETTE["vermillion"], "negative": PALETTE["blue"],
    "graph": "#9e9e9e", "viewpoint": "#424242",
}
#: a claim's verdict (the claim checker) as a text colour
VERDICT_COLORS = {"true": PALETTE["bluish_green"], "false": PALETTE["vermillion"], "unverifiable": "#6e6e6e"}
#: agents in the order they are drawn (the first is LANA_mt in the paper figures)
AGENT_COLORS = (PALETTE["vermillion"], PALETTE["blue"], PALETTE["orange"], PALETTE["reddish_purple"],
                PALETTE["sky_blue"], PALETTE["bluish_green"])
COLUMN_WIDTH = 3.3
TEXT_WIDTH = 6.9
FORMATS = ("pdf", "svg", "png")

RC = {
    "font.family": "sans-serif",
    "font.sans-serif": ["DejaVu Sans"],
    "font.size": 8,
    "axes.titlesize": 8,
    "axes.labelsize": 8,
    "xtick.labelsize": 7,
    "ytick.labelsize": 7,
    "legend.fontsize": 7,
    "legend.frameon": False,
    "axes.spines.top": False,
    "axes.spines.right": False,
    "axes.linewidth": 0.6,
    "lines.linewidth": 1.2,
    "axes.prop_cycle": mpl.cycler(color=list(AGENT_COLORS)),
    "figure.dpi": 100,
    "savefig.dpi": 200,
    "savefig.bbox": None,
    "pdf.fonttype": 42,
    "ps.fonttype": 42,
    "svg.fonttype": "none",
    "svg.hashsalt": "lana_explain",
    "image.cmap": "viridis",
    "path.simplify": False,
}

_METADATA = {
    "png": {"Software": None},
    "pdf": {"Creator": None, "Producer": None, "CreationDate": None, "ModDate": None},
    "svg": {"Creator": None, "Date": None, "Format": None, "Type": None},
}


def agent_color(i: int) -> str:
    """The colour of the i-th agent of a comparison."""
    return AGENT_COLORS[i % len(AGENT_COLORS)]


def styled(fn: Callable) -> Callable:
    """Decorator: the figure function draws under `RC` (fonts and sizes are fixed when an artist is made)."""
    @functools.wraps(fn)
    def wrapper(*args, **kwargs):
        with figure_style():
            return fn(*args, **kwargs)

    return wrapper


@contextmanager
def figure_style(**overrides) -> Iterator[None]:
    """Apply `RC` (and `overrides`) for the duration: draw and save inside it."""
    with mpl.rc_context({**RC, **overrides}):
        yield


def new_figure(width: float = COLUMN_WIDTH, height: float | None = None, **kwargs) -> Figure:
    """A Figure of `width` inches (default one column) with constrained layout, under `RC`."""
    with figure_style():
        return Figure(figsize=(width, height if height is not None else width * 0.75),
                      layout=kwargs.pop("layout", "constrained"), **kwargs)


def save_figure(fig: Figure, path: str | os.PathLike, dpi: int | None = None) -> Path:
    """Write `fig` to `path` (.png, .pdf or .svg) atomically; fixed metadata and fonts make the bytes
    a function of the figure's content only (no dates, no version strings, a fixed SVG id salt)."""
    path = Path(path)
    fmt = path.suffix.lower().lstrip(".")
    if fmt not in _METADATA:
        raise ConfigError(f"{path}: figures are saved as .png, .pdf or .svg, not {path.suffix or 'no suffix'!r}")
    with figure_style(), atomic_file(path) as tmp:
        fig.savefig(tmp, format=fmt, dpi=dpi or RC["savefig.dpi"], metadata=_METADATA[fmt])
    return path


def save_all(fig: Figure, stem: str | os.PathLike, formats: Sequence[str] = FORMATS, dpi: int | None = None) -> list[Path]:
    """`stem`.pdf, `stem`.svg, `stem`.png (or the given formats); returns the paths written."""
    stem = Path(stem)
    return [save_figure(fig, stem.with_name(f"{stem.name}.{f}"), dpi=dpi) for f in formats]
