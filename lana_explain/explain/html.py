"""Plain HTML views of explained episodes for notebooks (`_repr_html_`): no scripts, nothing fetched."""
from __future__ import annotations

import html

__all__ = ["episode_html", "comparison_html"]


def _tags(ep) -> str:
    return " ".join(f'<span title="{html.escape(t.message)}" style="border:1px solid #888;border-radius:3px;'
                    f'padding:0 3px">{html.escape(t.kind)}</span>' for t in ep.failure_tags) or "–"


def episode_html(ep) -> str:
    """A step table: where, what it chose with which probability, and the report of the route so far."""
    m = ep.metrics
    rows = []
    for s in ep.steps:
        p = s.stop_prob if s.stopped else s.candidates[s.chosen].prob
        report = html.escape(s.report.text) if s.report else ""
        rows.append(f"<tr><td>{s.t}</td><td>{html.escape(s.viewpoint)} ({html.escape(s.region or '?')})</td>"
                    f"<td>{html.escape(s.action)}</td><td>{p:.2f}</td><td>{s.entropy:.2f}</td><td>{report}</td></tr>")
    return (f"<div><b>{html.escape(ep.agent.name)}</b> on <code>{html.escape(ep.instr_id)}</code> "
            f"(scan {html.escape(ep.episode.scan)}): NE {m.get('nav_error', float('nan')):.2f} m, "
            f"{'success' if ep.success else 'failure'}; tags {_tags(ep)}"
            f"<p><i>{html.escape(ep.episode.instruction)}</i></p>"
            "<table><tr><th>t</th><th>at</th><th>action</th><th>p</th><th>H</th><th>report of the route so far</th></tr>"
            + "".join(rows) + "</table></div>")


def comparison_html(cmp) -> str:
    parts = [f"<p>divergence at step {cmp.divergence}</p>" if cmp.divergence is not None else "<p>identical trajectories</p>"]
    parts += [episode_html(e) for e in cmp.episodes.values()]
    return "<div>" + "".join(parts) + "</div>"
