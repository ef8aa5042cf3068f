"""LANA_mt against LANA_st (or any two or more agents) on one episode: their trajectories on one map,
the step where they diverge marked, and their reports side by side (at the divergence step and at the
end)."""
from __future__ import annotations

import textwrap
from typing import Sequence

from matplotlib.figure import Figure

from ..errors import ConfigError
from ..explain.compare import AgentComparison, divergence_step
from ..explain.episode import ExplainedEpisode
from .strip import detokenize
from .style import ROLE, TEXT_WIDTH, agent_color, new_figure, styled
from .topdown import draw_episode_map

__all__ = ["draw_comparison", "comparison_episodes"]


def comparison_episodes(source) -> tuple[list[ExplainedEpisode], int | None]:
    """(episodes, divergence step) from an AgentComparison or a sequence of ExplainedEpisodes of one
    instruction."""
    if isinstance(source, AgentComparison):
        return list(source.episodes.values()), source.divergence
    eps = list(source)
    if len(eps) < 2 or not all(isinstance(e, ExplainedEpisode) for e in eps):
        raise ConfigError("draw_comparison takes an AgentComparison or two or more ExplainedEpisodes")
    if len({e.instr_id for e in eps}) > 1:
        raise ConfigError(f"draw_comparison: the episodes are of different instructions "
                          f"({', '.join(sorted({e.instr_id for e in eps}))})")
    return eps, divergence_step([e.path for e in eps])


def _report_text(ep: ExplainedEpisode, t: int | None) -> str:
    r = ep.final_report if t is None else (ep.steps[t].report if t < len(ep.steps) else None)
    if r is None and t is None and ep.steps:
        r = ep.steps[-1].report
    return detokenize(r.words) if r is not None else "(no report)"


@styled
def draw_comparison(source: AgentComparison | Sequence[ExplainedEpisode], graph, scene=None, *,
                    axes: Sequence | None = None, width: float = TEXT_WIDTH) -> Figure:
    """Map with every agent's trajectory (the first in vermillion, the second blue, ...), the divergence
    viewpoint ringed (gid ``divergence``), and one text column per agent (gid ``report-AGENT``) with
    its metrics, tags, its report at the divergence step and its final report. `axes`: (map, text 1,
    text 2, ...) of your own."""
    eps, div = comparison_episodes(source)
    n = len(eps)
    if axes is None:
        fig = new_figure(width, 3.3)
        gs = fig.add_gridspec(1, 1 + n, width_ratios=[1.6] + [1.0] * n)
        axes = [fig.add_subplot(gs[0, 0])] + [fig.add_subplot(gs[0, i + 1]) for i in range(n)]
    axes = list(axes)
    if len(axes) < 1 + n:
        raise ConfigError(f"draw_comparison axes: a map and one text axes per agent ({1 + n})")
    at = eps[0].path[div] if div is not None else None
    draw_episode_map(eps[0], graph, scene, others=eps[1:], ax=axes[0], failures=False, legend=False,
                     title=f"{eps[0].instr_id}" + (f": diverge at step {div}" if div is not None else ": same route"))
    a = axes[0]
    if at is not None:
        p = graph.position(at)
        ring = a.scatter([p[0]], [p[1]], s=200, facecolor="none", edgecolor=ROLE["failure"], lw=1.6, ls="--",
                         zorder=9, label=f"divergence (step {div})")
        ring.set_gid("divergence")
    a.legend(loc="upper center", bbox_to_anchor=(0.5, -0.16), ncol=2, fontsize=6)      # below the map
    for k, (e, ax) in enumerate(zip(eps, axes[1:])):
        ax.set_axis_off()
        m = e.metrics
        tags = ", ".join(t.kind for t in e.failure_tags) or "–"
        parts = [f"{'success' if e.success else 'failure'}, NE {m.get('nav_error', float('nan')):.2f} m, "
                 f"SPL {m.get('spl', float('nan')):.2f}", f"tags: {tags}"]
        if div is not None and div < len(e.steps):
            s = e.steps[div]
            parts.append(f"step {div} → {s.action_label} (p {s.probs[s.chosen]:.2f}); report so far:")
            parts.append("“" + _report_text(e, div) + "”")
        parts.append("whole route:")
        parts.append("“" + _report_text(e, None) + "”")
        body = "\n".join(textwrap.fill(p, 34) for p in parts)
        ax.set_title(e.agent.name, loc="left", color=ROLE["agent"] if k == 0 else agent_color(k), fontweight="bold")
        t = ax.text(0, 1, body, transform=ax.transAxes, va="top", ha="left", fontsize=6.3, linespacing=1.25)
        t.set_gid(f"report-{e.agent.name}")
    return axes[0].figure
