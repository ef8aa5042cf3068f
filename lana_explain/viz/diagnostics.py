"""Figures of `diagnose`'s sections, drawn from DIR/diagnostics.json's data (one per section).

Every bar is a mean with its 95% bootstrap interval by path as the error bar; agents in `agent_color`
order, the control in grey.
"""
from __future__ import annotations

import os
from pathlib import Path
from typing import Mapping, Sequence

import numpy as np
from matplotlib.figure import Figure

from .style import PALETTE, TEXT_WIDTH, agent_color, new_figure, save_all, styled

__all__ = ["draw_token_ablations", "draw_skill_probes", "draw_skill_success", "draw_cycle_consistency",
           "save_diagnostic_figures", "DIAGNOSTIC_FIGURES"]

_GREY = PALETTE["grey"]


def _bars(ax, x: float, width: float, stats: Sequence[tuple[float | None, Sequence[float] | None]], color: str,
          label: str | None, hatch: str | None = None) -> None:
    xs = np.arange(len(stats)) + x
    vals = np.array([np.nan if v is None else 100 * v for v, _ in stats])
    err = np.array([[0, 0] if ci is None or v is None else [100 * (v - ci[0]), 100 * (ci[1] - v)]
                    for v, ci in stats]).T
    ax.bar(xs, vals, width, color=color, label=label, hatch=hatch, edgecolor="white" if hatch is None else color,
           fill=hatch is None, linewidth=0.6, yerr=err, error_kw={"elinewidth": 0.6, "capsize": 1.5})


def _axes(ax):
    if ax is not None:
        return ax.figure, ax
    fig = new_figure(TEXT_WIDTH, 2.2)
    return fig, fig.add_subplot()


def _agents(section: Mapping) -> list[str]:
    return [n for n in section if n != "random-init"]


@styled
def draw_token_ablations(data: Mapping, metrics: Sequence[str] = ("success_rate", "tf_accuracy"), axes=None) -> Figure:
    """Change of each metric against the unmasked run, per word class: masked, replaced, and the random
    mask of as many words (the control), per agent; one panel (of `axes`, if given) per metric."""
    names = _agents(data)
    classes = list(next(iter(data.values()))["classes"]) if names else []
    if axes is None:
        fig = new_figure(TEXT_WIDTH, 2.0 * len(metrics) + 0.4)
        axes = fig.subplots(len(metrics), 1, sharex=True, squeeze=False)[:, 0]
    else:
        axes = list(np.ravel(axes))
        fig = axes[0].figure
    modes = (("mask", None, "masked"), ("replace", "////", "replaced"), ("control", None, "random mask (control)"))
    width = 0.8 / (len(names) * len(modes) or 1)
    for ax, metric in zip(axes, metrics):
        for a, n in enumerate(names):
            for m, (mode, hatch, label) in enumerate(modes):
                stats = [(c[mode]["vs_unmasked"][metric]["diff"], c[mode]["vs_unmasked"][metric]["ci"])
                         for c in (data[n]["classes"][k] for k in classes)]
                x = -0.4 + width * (a * len(modes) + m + 0.5)
                _bars(ax, x, width, stats, _GREY if mode == "control" else agent_color(a), f"{n} {label}", hatch)
        ax.axhline(0, color="black", linewidth=0.5)
        ax.set_ylabel({"success_rate": "SR", "spl": "SPL", "tf_accuracy": "next-action acc."}.get(metric, metric)
                      + "\nchange (points)")
    axes[-1].set_xticks(range(len(classes)), [c.replace("_", " ") + "s" for c in classes])
    axes[0].set_title("Token-class ablations: masked and replaced words, against the unmasked instructions")
    axes[-1].legend(ncols=3, loc="upper left", bbox_to_anchor=(0, -0.2))
    return fig


@styled
def draw_skill_probes(data: Mapping, ax=None) -> Figure:
    """Mean shift of probability to the right action per skill, per agent, and the random-init control."""
    names = _agents(data)
    skills = [s for s in next(iter(data.values()))["skills"]] if data else []
    fig, ax = _axes(ax)
    series = [(n, agent_color(i)) for i, n in enumerate(names)] + ([("random-init", _GREY)] if "random-init" in data else [])
    width = 0.8 / (len(series) or 1)
    for i, (n, color) in enumerate(series):
        stats = [(d["shift"]["diff"], d["shift"]["ci"]) if d.get("probes") else (None, None)
                 for d in (data[n]["skills"][s] for s in skills)]
        label = "random-init LANA (control)" if n == "random-init" else n
        _bars(ax, -0.4 + width * (i + 0.5), width, stats, color, label)
    counts = [data[names[0]]["skills"][s].get("probes", 0) for s in skills] if names else []
    ax.axhline(0, color="black", linewidth=0.5)
    ax.set_xticks(range(len(skills)), [f"{s.replace('_', chr(10))}\n({c})" for s, c in zip(skills, counts)])
    ax.set_ylabel("shift to the right action (points)")
    ax.set_title("Skill probes: cut at a sub-instruction boundary, a templated command appended (probes)")
    ax.legend(loc="upper left", bbox_to_anchor=(1, 1))
    return fig


@styled
def draw_skill_success(data: Mapping, ax=None) -> Figure:
    """SR of the episodes whose instruction carries each phenomenon (solid) and of those that do not
    (hatched), per agent; the counts under the labels."""
    names = [n for n in data if data[n].get("available")]
    fig, ax = _axes(ax)
    if not names:
        ax.text(0.5, 0.5, "no phenomenon labels for this world (toy worlds only)", ha="center", transform=ax.transAxes)
        return fig
    phen = list(data[names[0]]["phenomena"])
    width = 0.8 / (2 * len(names))
    for a, n in enumerate(names):
        for g, (group, hatch) in enumerate((("with", None), ("without", "////"))):
            stats = [(p[group]["success_rate"], p[group].get("ci")) for p in (data[n]["phenomena"][k] for k in phen)]
            _bars(ax, -0.4 + width * (2 * a + g + 0.5), width, stats, agent_color(a), f"{n} {group}", hatch)
    counts = [data[names[0]]["phenomena"][k]["with"]["episodes"] for k in phen]
    ax.set_xticks(range(len(phen)), [f"{k.replace('_', chr(10))}\n({c})" for k, c in zip(phen, counts)])
    ax.set_ylabel("success rate (%)")
    ax.set_ylim(0, 100)
    ax.set_title("Success per phenomenon of the instruction (episodes with it)")
    ax.legend(loc="upper left", bbox_to_anchor=(1, 1))
    return fig


@styled
def draw_cycle_consistency(data: Mapping, ax=None) -> Figure:
    """SR of every follower walking each speaker's words (whole routes, its own rollouts) and the human
    instructions (the ceiling)."""
    followers = list(data.get("followers", []))
    groups = [("human instructions", {f: data["human_references"][f] for f in followers})]
    for n, row in data.get("agents", {}).items():
        groups.append((f"{n}'s words,\nwhole routes", row["whole_routes"]["followers"]))
        if row["own_rollouts"].get("rollouts"):
            groups.append((f"{n}'s words,\nits rollouts", row["own_rollouts"]["followers"]))
    fig, ax = _axes(ax)
    width = 0.8 / (len(followers) or 1)
    for i, f in enumerate(followers):
        stats = [(g[f]["success_rate"], g[f]["success_rate_ci"]) for _, g in groups]
        _bars(ax, -0.4 + width * (i + 0.5), width, stats, agent_color(i), f"{f} follows")
    ax.set_xticks(range(len(groups)), [g for g, _ in groups])
    ax.set_ylabel("success rate (%)")
    ax.set_ylim(0, 100)
    ax.set_title("Cycle consistency: can a follower walk the route from the words?")
    ax.legend(loc="upper left", bbox_to_anchor=(1, 1))
    return fig


DIAGNOSTIC_FIGURES = {"token_ablations": draw_token_ablations, "skill_probes": draw_skill_probes,
                      "skill_success": draw_skill_success, "cycle_consistency": draw_cycle_consistency}


def save_diagnostic_figures(result: Mapping, out_dir: str | os.PathLike) -> list[Path]:
    """DIR/diagnostics_SECTION.{pdf,svg,png} for every section present in `result`."""
    written = []
    for section, draw in DIAGNOSTIC_FIGURES.items():
        if section in result:
            written += save_all(draw(result[section]), Path(out_dir) / f"diagnostics_{section}")
    return written
