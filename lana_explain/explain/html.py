"""Plain HTML views of explained episodes for notebooks (`_repr_html_`): no scripts, nothing fetched."""
from __future__ import annotations

import html

__all__ = ["episode_html", "comparison_html", "claims_html", "warnings_html", "paired_html", "VERDICT_CSS"]

#: a claim's verdict as a text colour (as viz.style.VERDICT_COLORS)
VERDICT_CSS = {"true": "#009E73", "false": "#D55E00", "unverifiable": "#6e6e6e"}


def _claim_get(c, k):
    return c[k] if isinstance(c, dict) else getattr(c, k)


def claims_html(words, claims, changed=()) -> str:
    """The words with every claim coloured by its verdict; hovering a claim shows its kind, verdict and
    evidence (`title`); `changed` word indices (a constrained decoding's) are framed. Everything escaped."""
    spans: list[tuple[int, int, object]] = sorted(((int(_claim_get(c, "words")[0]), int(_claim_get(c, "words")[1]), c)
                                                   for c in claims), key=lambda x: (x[0], -x[1]))
    out, i, n, changed = [], 0, len(words), set(int(j) for j in changed)

    def word(j):
        w = html.escape(str(words[j]))
        return f'<span style="outline:1px solid #000">{w}</span>' if j in changed else w

    for a, b, c in spans:
        a, b = max(a, i), min(b, n)
        if a >= b:
            continue
        out += [word(j) for j in range(i, a)]
        v = str(_claim_get(c, "verdict"))
        ev = _claim_get(c, "evidence") or {}
        tip = f"{_claim_get(c, 'kind')}: {v}" + "".join(f"; {k} {ev[k]}" for k in sorted(ev))
        out.append(f'<span style="color:{VERDICT_CSS.get(v, "#000")};border-bottom:1px dotted" '
                   f'title="{html.escape(tip, quote=True)}">' + " ".join(word(j) for j in range(a, b)) + "</span>")
        i = b
    out += [word(j) for j in range(i, n)]
    return " ".join(out)


def warnings_html(warnings) -> str:
    """A visible banner for what makes an explanation unlike other results (synthetic features, another world)."""
    if not warnings:
        return ""
    return ('<div style="border:2px solid #D55E00;padding:4px;margin:4px 0"><b>⚠ read with care:</b><ul>'
            + "".join(f"<li>{html.escape(str(w))}</li>" for w in warnings) + "</ul></div>")


def _tags(ep) -> str:
    return " ".join(f'<span title="{html.escape(t.message)}" style="border:1px solid #888;border-radius:3px;'
                    f'padding:0 3px">{html.escape(t.kind)}</span>' for t in ep.failure_tags) or "–"


def episode_html(ep) -> str:
    """A step table: where, what it chose with which probability, and the report of the route so far."""
    m = ep.metrics
    rows = []
    for s in ep.steps:
        p = s.stop_prob if s.stopped else s.candidates[s.chosen].prob
        report = claims_html(s.report.words, s.report.claims) if s.report else ""
        rows.append(f"<tr><td>{s.t}</td><td>{html.escape(s.viewpoint)} ({html.escape(s.region or '?')})</td>"
                    f"<td>{html.escape(s.action)}</td><td>{p:.2f}</td><td>{s.entropy:.2f}</td><td>{report}</td></tr>")
    return (f"<div>{warnings_html(ep.warnings)}<b>{html.escape(ep.agent.name)}</b> on <code>{html.escape(ep.instr_id)}</code> "
            f"(scan {html.escape(ep.episode.scan)}): NE {m.get('nav_error', float('nan')):.2f} m, "
            f"{'success' if ep.success else 'failure'}; tags {_tags(ep)}"
            f"<p><i>{html.escape(ep.episode.instruction)}</i></p>"
            "<table><tr><th>t</th><th>at</th><th>action</th><th>p</th><th>H</th><th>report of the route so far (its own "
            "words; claims coloured <span style='color:#009E73'>true</span> / <span style='color:#D55E00'>false</span>"
            " / <span style='color:#6e6e6e'>unverifiable</span>, hover for the evidence)</th></tr>"
            + "".join(rows) + "</table></div>")


def comparison_html(cmp) -> str:
    parts = [f"<p>divergence at step {cmp.divergence}</p>" if cmp.divergence is not None else "<p>identical trajectories</p>"]
    parts += [episode_html(e) for e in cmp.episodes.values()]
    return "<div>" + "".join(parts) + "</div>"


def paired_html(pair: str, st: dict) -> str:
    """One paired comparison of `split_comparison(...)["paired"]` as a table: per metric A, B, A - B with
    its 95% bootstrap interval by path; McNemar's exact test; the caveats. Everything escaped."""
    e = lambda x: html.escape(str(x))  # noqa: E731
    a, _, b = pair.partition(" vs ")
    rows = []
    for k, m in st["metrics"].items():
        scale, unit = (1, " m") if k == "nav_error" else (100, "")
        rows.append(f"<tr><td>{e(k)}</td><td>{m['a'] * scale:.1f}</td><td>{m['b'] * scale:.1f}</td>"
                    f"<td>{m['diff'] * scale:+.1f}{unit} [{m['ci'][0] * scale:+.1f}, {m['ci'][1] * scale:+.1f}]</td></tr>")
    mc, only = st["mcnemar"], st["only"]
    caveats = "".join(f'<div style="color:#D55E00">&#9888; {e(c)}</div>' for c in st.get("caveats", []))
    return (f"<div><b>{e(pair)}</b> over {int(st['episodes'])} episodes ({int(st['paths'])} paths, "
            f"{int(st['scans'])} scans){caveats}<table><tr><th>metric</th><th>{e(a)}</th><th>{e(b)}</th>"
            f"<th>{e(a)} &minus; {e(b)} [95% CI by path]</th></tr>{''.join(rows)}</table>"
            f"McNemar (SR): {int(mc['a_only'])} solved by {e(a)} only ({int(only['a_borderline'])} borderline), "
            f"{int(mc['b_only'])} by {e(b)} only ({int(only['b_borderline'])} borderline), exact p = "
            f"{float(mc['p_value']):.3g}</div>")
