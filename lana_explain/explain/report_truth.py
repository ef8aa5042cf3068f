"""How true the reports are: `report_truth` over explained episodes (the numbers of `summary.json`'s
``report_truth``, of `lana-explain reports` and of the notebooks; one implementation).

Over every step report of the episodes (the model's own words, `Report.claims`):

- ``true_rate``: the share of reports with no false claim (a report with no checkable claim counts as
  true: ``empty_rate`` says how many said nothing checkable, against hedging);
- ``claim_precision``: true claims / (true + false) claims; ``claims_per_report``;
- ``stale_rate``: the share of region-entering steps (the move of step t >= 1 ends in another region
  than it started) whose report is word for word the previous step's;
- ``disfluent_rate``: the share of reports with a word repeated back to back;
- ``by_kind``: claims per kind and verdict; ``episodes``, ``scans``, ``reports``.

Where the reports carry a constrained decoding (the guard), the same numbers of its words go under
``constrained`` with ``changed_reports`` (the share of reports it changed).
"""
from __future__ import annotations

from typing import Iterable, Sequence

from ..metrics.claims import VERDICTS
from .episode import ExplainedEpisode

__all__ = ["report_truth", "truth_of_rows", "truth_rows", "is_disfluent"]

_PUNCT = set(".,;:!?-")


def is_disfluent(words: Sequence[str]) -> bool:
    """A word repeated back to back ("the the", "dining dining")."""
    return any(a == b and a not in _PUNCT for a, b in zip(words, words[1:]))


def truth_rows(ep: ExplainedEpisode, constrained: bool = False) -> list[dict]:
    """One row per step report: its verdict counts, whether it is disfluent, whether its step enters
    a new region and whether its words equal the previous step's."""
    rows, prev = [], None
    path = ep.path
    regions = ep.episode.regions
    for s in ep.steps:
        r = s.report
        if r is None:
            prev = None
            continue
        if constrained:
            if r.constrained is None:
                prev = None
                continue
            words = r.constrained["words"]
            claims = r.constrained.get("claims") or []
            verdicts = [c["verdict"] for c in claims]
            kinds = [c["kind"] for c in claims]
        else:
            words = r.words
            verdicts = [c.verdict for c in r.claims]
            kinds = [c.kind for c in r.claims]
        entering = None
        if not s.stopped and s.t >= 1 and s.t + 1 < len(path):
            a, b = regions.get(path[s.t]), regions.get(path[s.t + 1])
            entering = a is not None and b is not None and a != b
        rows.append({"scan": ep.episode.scan, "instr_id": ep.instr_id, "t": s.t, "words": len(words),
                     "verdicts": verdicts, "kinds": kinds, "disfluent": is_disfluent(words),
                     "entering": entering, "same_as_previous": prev is not None and list(words) == list(prev),
                     "changed": bool(r.constrained and r.constrained.get("changed_words"))})
        prev = words
    return rows


def _aggregate(rows: list[dict], n_episodes: int) -> dict:
    n = len(rows)
    verdicts = [v for r in rows for v in r["verdicts"]]
    t, f = verdicts.count("true"), verdicts.count("false")
    entering = [r for r in rows if r["entering"]]
    by_kind: dict[str, dict[str, int]] = {}
    for r in rows:
        for k, v in zip(r["kinds"], r["verdicts"]):
            by_kind.setdefault(k, {x: 0 for x in VERDICTS})[v] += 1
    share = lambda xs: (sum(xs) / len(xs)) if xs else None  # noqa: E731
    return {"episodes": n_episodes, "scans": len({r["scan"] for r in rows}), "reports": n,
            "true_rate": share([("false" not in r["verdicts"]) for r in rows]),
            "claim_precision": (t / (t + f)) if t + f else None,
            "claims_per_report": (len(verdicts) / n) if n else None,
            "empty_rate": share([not any(v != "unverifiable" for v in r["verdicts"]) for r in rows]),
            "unverifiable_share": (verdicts.count("unverifiable") / len(verdicts)) if verdicts else None,
            "stale_rate": share([r["same_as_previous"] for r in entering]), "region_entering_steps": len(entering),
            "disfluent_rate": share([r["disfluent"] for r in rows]),
            "by_kind": dict(sorted(by_kind.items()))}


def report_truth(episodes: Iterable[ExplainedEpisode]) -> dict:
    """The report-truth numbers of explained episodes (see the module docstring)."""
    eps = list(episodes)
    return truth_of_rows([row for ep in eps for row in truth_rows(ep)],
                         [row for ep in eps for row in truth_rows(ep, constrained=True)], len(eps))


def truth_of_rows(rows: list[dict], constrained_rows: list[dict], n_episodes: int) -> dict:
    """`report_truth` from the `truth_rows` of the episodes (their own words, and the constrained
    decoding's), gathered one episode at a time by a streaming summary."""
    out = _aggregate(rows, n_episodes)
    if constrained_rows:
        out["constrained"] = {**_aggregate(constrained_rows, n_episodes),
                              "changed_reports": sum(r["changed"] for r in constrained_rows) / len(constrained_rows)}
    return out
