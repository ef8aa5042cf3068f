"""The numbers of `lana-explain reports`: how true and how good a speaker's route reports are on a split.

Two sources of reports, both the speaker's own words (greedy, never constrained unless `guard` asks
for the constrained decoding beside them):

- ``own``: the agent's own rollouts explained step by step by the Explainer, every step's report of
  the route so far: `report_truth` (true_rate, claim_precision, stale_rate, disfluent_rate, ...), the
  keys of summary.json's ``report_truth`` (they are the top-level keys too);
- ``reference``: every proper prefix of each reference path (no STOP) and the whole path (with STOP),
  their claims judged the same way; prefixes ending at a sub-instruction boundary are scored with
  BLEU-4 / CIDEr against the sub-instructions they complete (`reports.prefix_references`), whole
  routes against their instructions (``full_*``).
"""
from __future__ import annotations

from typing import Sequence

from ..progress import progress_bar, status
from ..world.world import World
from .report_truth import _aggregate, is_disfluent, report_truth
from .reports import describe_routes, judge, prefix_references

__all__ = ["report_quality", "TRUTH_KEYS"]

#: the keys `lana-explain reports --json` shares with summary.json's report_truth
TRUTH_KEYS = ("true_rate", "claim_precision", "stale_rate", "disfluent_rate", "claims_per_report", "empty_rate",
              "reports", "episodes", "scans")


def report_quality(agent, world: World, episodes: Sequence, *, speaker=None, batch_size: int = 32,
                   progress: bool = False, spice: bool = False, guard: bool = False) -> dict:
    """`own` and `reference` report truth and the prefix / whole-route language scores over `episodes`."""
    from ..metrics.language import language_metrics
    from .explainer import Explainer

    speaker = speaker or agent
    episodes = list(episodes)
    out: dict = {"agent": agent.name, "speaker": speaker.name, "guard": guard}
    if "follow" in agent.tasks:
        ex = Explainer(agent, world, speaker=speaker, attention=False, report_guard=guard)
        explained = []
        with progress_bar(total=len(episodes), desc="reports: own rollouts", unit="episode", disable=not progress,
                          leave=False) as bar:
            for i in range(0, len(episodes), batch_size):
                explained += ex.run_batch(episodes[i:i + batch_size], batch_size=batch_size, progress=status(bar))
                bar.update(len(episodes[i:i + batch_size]))
        own = report_truth(explained)
        out.update({k: own[k] for k in TRUTH_KEYS})
        out["own"] = own
    by_path: dict = {}
    for e in episodes:
        by_path.setdefault((e.scan, e.path_id), []).append(e)
    jobs, keys = [], []
    for (scan, pid), eps in by_path.items():
        path, heading = eps[0].path, eps[0].heading
        for j in range(1, len(path) - 1):
            jobs.append((scan, path[: j + 1], heading, False))
            keys.append(("prefix", scan, pid, j))
        jobs.append((scan, path, heading, True))
        keys.append(("full", scan, pid, len(path) - 1))
    rows, prefix_hyp, prefix_refs, full_hyp, full_refs = [], {}, {}, {}, {}
    with progress_bar(total=len(jobs), desc="reports: reference paths", unit="route", disable=not progress,
                      leave=False) as bar:
        _reference_reports(speaker, world, jobs, keys, by_path, batch_size, bar, rows, prefix_hyp, prefix_refs,
                           full_hyp, full_refs)
    ref = _aggregate(rows, len(episodes))
    ref.pop("stale_rate"), ref.pop("region_entering_steps")
    out["reference"] = ref
    kept = ("bleu_4", "cider", "spice") if spice else ("bleu_4", "cider")      # only what the result keeps
    pre = language_metrics(prefix_hyp, prefix_refs, spice=spice, metrics=kept) if prefix_hyp else {}
    full = language_metrics(full_hyp, full_refs, spice=spice, metrics=kept) if full_hyp else {}
    out.update({"prefix_reports_scored": len(prefix_hyp), "prefix_bleu_4": pre.get("bleu_4"),
                "prefix_cider": pre.get("cider"), "full_routes": len(full_hyp), "full_bleu_4": full.get("bleu_4"),
                "full_cider": full.get("cider")})
    return out


def _reference_reports(speaker, world, jobs, keys, by_path, batch_size, bar, rows, prefix_hyp, prefix_refs, full_hyp,
                       full_refs) -> None:
    """The speaker's description of every reference route and prefix in `jobs`, judged claim by claim, into
    `rows` and the hypothesis / reference maps of the prefix and whole-route language scores."""
    for i in range(0, len(jobs), batch_size):
        for (kind, scan, pid, j), d, (_, path, heading, ended) in zip(keys[i:i + batch_size],
                                                                      describe_routes(speaker, world, jobs[i:i + batch_size]),
                                                                      jobs[i:i + batch_size]):
            claims = judge(world, scan, d.words, path, heading, ended)
            rows.append({"scan": scan, "verdicts": [c.verdict for c in claims], "kinds": [c.kind for c in claims],
                         "disfluent": is_disfluent(d.words), "entering": None, "same_as_previous": False})
            key = f"{kind}/{scan}/{pid}/{j}"
            if kind == "full":
                full_hyp[key], full_refs[key] = d.text or ".", [e.instruction for e in by_path[(scan, pid)]]
            elif refs := prefix_references(by_path[(scan, pid)], j):
                prefix_hyp[key], prefix_refs[key] = d.text or ".", refs
        bar.update(len(jobs[i:i + batch_size]))
