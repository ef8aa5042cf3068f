"""Charts over many episodes: the faithfulness table and failure-tag histograms.

- `draw_faithfulness(table)`: the dict of `explain.faithfulness.faithfulness_table` (method ->
  {"aopc", "aligned_mass", "pointing_game", ...}) as grouped bars, one group per metric, one bar per
  method (gid ``faith-METRIC-METHOD``); a missing value (None) is left out and said so.
- `draw_deletion_curves(curves)`: method -> p(chosen action) after deleting the top-k words (k = 0..K;
  one curve or a stack of curves, averaged), as `explain.faithfulness.deletion_curve` returns them.
- `draw_failure_histogram(source)`: episodes per failure tag over a split, for one agent or several side
  by side. `source` is a `summary.json` dict (`explain.batch.summarize`: its "agents" or its top-level
  "failure_modes"), a histogram {kind: count}, or {agent: histogram}.
- `draw_paired(pair, stats)`: one paired comparison of `explain.compare.split_comparison` ("paired"):
  each metric's difference with its bootstrap interval, McNemar's test and the caveats in the title.
"""
from __future__ import annotations

from typing import Mapping, Sequence

import numpy as np
from matplotlib.figure import Figure

from ..errors import DataError
from ..explain.failures import TAG_KINDS
from .style import COLUMN_WIDTH, PALETTE, TEXT_WIDTH, agent_color, new_figure, styled

__all__ = ["draw_faithfulness", "draw_deletion_curves", "draw_failure_histogram", "draw_paired", "histograms_of",
           "FAITHFULNESS_METRICS"]

FAITHFULNESS_METRICS = {"aopc": "AOPC (deletion)", "aligned_mass": "aligned mass", "pointing_game": "pointing game"}
_METHOD_COLORS = {"attention": PALETTE["sky_blue"], "integrated_gradients": PALETTE["vermillion"],
                  "saliency": PALETTE["orange"], "input_x_gradient": PALETTE["reddish_purple"],
                  "occlusion": PALETTE["blue"], "random": PALETTE["grey"]}


def _method_color(m: str, i: int) -> str:
    return _METHOD_COLORS.get(m, agent_color(i))


@styled
def draw_faithfulness(table: Mapping[str, Mapping], ax=None,
                      metrics: Sequence[str] = tuple(FAITHFULNESS_METRICS)) -> Figure:
    """Grouped bars of the faithfulness / plausibility table (see the module docstring)."""
    if not isinstance(table, Mapping) or not table:
        raise DataError("draw_faithfulness takes the faithfulness_table dict (method -> metrics), got nothing")
    methods = list(table)
    for m in methods:
        if not isinstance(table[m], Mapping):
            raise DataError(f"faithfulness table: method {m!r} has no metrics dict")
    if ax is None:
        fig = new_figure(COLUMN_WIDTH, 2.5)
        ax = fig.add_subplot()
    width = 0.8 / len(methods)
    missing = []
    for i, m in enumerate(methods):
        for j, key in enumerate(metrics):
            v = table[m].get(key)
            if v is None:
                missing.append(f"{m} {key}")
                continue
            (bar,) = ax.bar([j - 0.4 + width * (i + 0.5)], [v], width=width * 0.95, color=_method_color(m, i),
                            label=m)
            bar.set_gid(f"faith-{key}-{m}")
    handles, labels = ax.get_legend_handles_labels()
    seen = {}
    for h, lab in zip(handles, labels):
        seen.setdefault(lab, h)
    ax.legend(seen.values(), seen.keys(), fontsize=6, ncol=3, loc="upper center", bbox_to_anchor=(0.5, -0.12))
    ax.set_xticks(range(len(metrics)))
    ax.set_xticklabels([FAITHFULNESS_METRICS.get(k, k) for k in metrics])
    ax.axhline(0, color="k", lw=0.5)
    steps = max((int(table[m].get("steps") or 0) for m in methods), default=0)
    ax.set_title(f"faithfulness and plausibility ({steps} steps)" + (f"; n/a: {', '.join(missing)}" if missing else ""),
                 loc="left")
    return ax.figure


@styled
def draw_deletion_curves(curves: Mapping[str, np.ndarray | Sequence], ax=None) -> Figure:
    """p(chosen) after removing the k top-ranked words, per method (mean over steps where 2-D)."""
    if ax is None:
        fig = new_figure(COLUMN_WIDTH, 2.2)
        ax = fig.add_subplot()
    for i, (m, c) in enumerate(curves.items()):
        arr = np.asarray(c, np.float64)
        mean = arr.mean(0) if arr.ndim == 2 else arr
        (line,) = ax.plot(np.arange(len(mean)), mean, marker="o", ms=2.5, color=_method_color(m, i), label=m)
        line.set_gid(f"deletion-{m}")
    ax.set_xlabel("words removed (k)")
    ax.set_ylabel("p(chosen action)")
    ax.legend(fontsize=6)
    ax.set_title("deletion curves", loc="left")
    return ax.figure


@styled
def draw_paired(pair: str, st: Mapping, ax=None) -> Figure:
    """A paired comparison (`split_comparison(...)["paired"][pair]`): per metric the difference A - B
    (points; nav error in metres) with its 95% bootstrap interval by path (gid ``paired-METRIC``); the
    title carries McNemar's p and the caveats."""
    metrics = list(st["metrics"])
    if ax is None:
        fig = new_figure(COLUMN_WIDTH, 0.45 * len(metrics) + 1.0)
        ax = fig.add_subplot()
    for i, k in enumerate(metrics):
        m = st["metrics"][k]
        scale = 1 if k == "nav_error" else 100
        lo, hi = m["ci"][0] * scale, m["ci"][1] * scale
        line = ax.errorbar([m["diff"] * scale], [i], xerr=[[m["diff"] * scale - lo], [hi - m["diff"] * scale]],
                           fmt="o", color=agent_color(0), capsize=3)
        line[0].set_gid(f"paired-{k}")
        ax.annotate(f"{m['diff'] * scale:+.1f} [{lo:+.1f}, {hi:+.1f}]", (hi, i), xytext=(4, 0),
                    textcoords="offset points", va="center", fontsize=6)
    ax.axvline(0, color="#888", lw=0.8)
    ax.set_yticks(range(len(metrics)))
    ax.set_yticklabels([k.replace("_", " ") + (" (m)" if k == "nav_error" else " (points)") for k in metrics])
    ax.invert_yaxis()
    a, _, b = pair.partition(" vs ")
    ax.set_xlabel(f"{a} − {b}\n(95% bootstrap interval by path)")
    mc = st["mcnemar"]
    plural = lambda n, w: f"{n} {w}" + ("" if n == 1 else "s")  # noqa: E731
    title = (f"{plural(st['episodes'], 'episode')}, {plural(st['paths'], 'path')}, {plural(st['scans'], 'scan')}\n"
             f"McNemar (SR): {mc['a_only']} vs {mc['b_only']} solved by one only, p = {mc['p_value']:.2g}")
    ax.set_title(title + "".join(f"\n{c}" for c in st.get("caveats", [])), fontsize=6.5)
    ax.margins(x=0.35)
    return ax.figure


def histograms_of(source: Mapping) -> dict[str, dict[str, int]]:
    """{agent: {kind: episodes}} from a summary.json dict, {agent: histogram} or one histogram."""
    if not isinstance(source, Mapping) or not source:
        raise DataError("a failure histogram needs a summary.json dict or a {tag: count} histogram")
    if "agents" in source and isinstance(source["agents"], Mapping):
        return {n: dict(a["failure_modes"]) for n, a in source["agents"].items()}
    if "failure_modes" in source:
        return {str(source.get("agent", "agent")): dict(source["failure_modes"])}
    if all(isinstance(v, (int, np.integer)) for v in source.values()):
        return {"agent": dict(source)}
    if all(isinstance(v, Mapping) for v in source.values()):
        return {n: dict(h) for n, h in source.items()}
    raise DataError("a failure histogram needs a summary.json dict, {agent: {tag: count}} or {tag: count}")


@styled
def draw_failure_histogram(source: Mapping, ax=None, episodes: Mapping[str, int] | int | None = None,
                           kinds: Sequence[str] | None = None) -> Figure:
    """Episodes per failure tag (bars, gid ``tag-KIND-AGENT``), agents side by side. With `episodes`
    (per agent, or read from a summary's "agents") the bars are shares of the episodes."""
    hists = histograms_of(source)
    if episodes is None and isinstance(source, Mapping) and isinstance(source.get("agents"), Mapping):
        episodes = {n: a["episodes"] for n, a in source["agents"].items()}
    if isinstance(episodes, (int, np.integer)):
        episodes = {n: int(episodes) for n in hists}
    if kinds is None:
        present = {k for h in hists.values() for k, v in h.items() if v}
        kinds = [k for k in TAG_KINDS if k in present] + sorted(present - set(TAG_KINDS)) or list(TAG_KINDS)
    kinds = list(kinds)
    if ax is None:
        fig = new_figure(COLUMN_WIDTH if len(kinds) * len(hists) <= 14 else TEXT_WIDTH, 2.2)
        ax = fig.add_subplot()
    width = 0.8 / len(hists)
    for i, (name, h) in enumerate(hists.items()):
        total = (episodes or {}).get(name)
        vals = [(h.get(k) or 0) / total if total else (h.get(k) or 0) for k in kinds]   # None: not computed
        bars = ax.bar(np.arange(len(kinds)) - 0.4 + width * (i + 0.5), vals, width=width * 0.95,
                      color=agent_color(i), label=name + (f" ({total} episodes)" if total else ""))
        for k, b in zip(kinds, bars):
            b.set_gid(f"tag-{k}-{name}")
    ax.set_xticks(range(len(kinds)))
    ax.set_xticklabels([k.replace("_", " ") for k in kinds], rotation=35, ha="right")
    ax.set_ylabel("share of episodes" if episodes else "episodes")
    ax.legend(fontsize=6)
    ax.set_title("failure tags over the split", loc="left")
    return ax.figure
