"""Agents side by side: LANA_mt against LANA_st (a follower with its own speaker) or any others.

`compare(explainers, episode)` runs every agent on one episode (trajectories, the first step where they
diverge, reports, metrics and tags); `split_comparison(results)` turns explained episodes of several
agents over a split into a paired table, the episodes one solves and another does not, and the
failure-tag histograms side by side; `paired_statistics` (in it, under "paired") gives each metric's
paired difference with a bootstrap interval by path, McNemar's exact test of SR, the episodes only one
agent solves and how many of them lie within `BORDERLINE_M` of the 3 m threshold, and caveats where a
comparison is small (fewer than `MIN_EPISODES` episodes, `MIN_SCANS` scans, or `MIN_PATHS` paths behind
a language metric).
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Mapping, Sequence

import numpy as np

from ..data.episodes import Episode
from ..errors import ConfigError
from ..metrics.navigation import SUCCESS_DISTANCE, aggregate_navigation
from ..metrics.paired import mcnemar_exact, paired_bootstrap
from .episode import ExplainedEpisode
from .failures import histogram

__all__ = ["AgentComparison", "compare", "divergence_step", "split_comparison", "paired_statistics", "PAIRED_METRICS",
           "MIN_EPISODES", "MIN_SCANS", "MIN_PATHS", "BORDERLINE_M"]

#: table key -> per-episode metric, for the paired differences
PAIRED_METRICS = {"success_rate": "success", "spl": "spl", "ndtw": "ndtw", "nav_error": "nav_error"}
#: below these a comparison says it is small, beside its numbers
MIN_EPISODES, MIN_SCANS, MIN_PATHS = 100, 3, 50
#: an episode one agent solves is borderline when either agent stopped within this of the 3 m threshold
BORDERLINE_M = 0.5


def divergence_step(paths: Sequence[Sequence[str]]) -> int | None:
    """The first step t at which the agents' decisions differ (they were at the same viewpoint p_t and
    went to different places, or one stopped); None if all trajectories are identical."""
    n = min(len(p) for p in paths)
    for t in range(n):
        if len({p[t] for p in paths}) > 1:
            return t - 1
    if len({len(p) for p in paths}) > 1:
        return n - 1
    return None


@dataclass
class AgentComparison:
    """Several agents on one episode."""

    instr_id: str
    episodes: dict[str, ExplainedEpisode]
    divergence: int | None
    metrics: dict[str, dict] = field(default_factory=dict)

    def to_dict(self) -> dict:
        return {"instr_id": self.instr_id, "divergence_step": self.divergence, "metrics": self.metrics,
                "tags": {k: [t.kind for t in e.failure_tags] for k, e in self.episodes.items()},
                "reports": {k: [s.report.text if s.report else None for s in e.steps] for k, e in self.episodes.items()}}

    def _repr_html_(self) -> str:
        from .html import comparison_html

        return comparison_html(self)


def compare(explainers: Mapping[str, object] | Sequence[object], episode: Episode) -> AgentComparison:
    """Run each Explainer (name -> Explainer, or a list keyed by agent name) on `episode`."""
    if not isinstance(explainers, Mapping):
        explainers = {ex.agent.name: ex for ex in explainers}
    if len(explainers) < 2:
        raise ConfigError("compare needs at least two agents")
    eps = {name: ex.run(episode) for name, ex in explainers.items()}
    return AgentComparison(episode.instr_id, eps, divergence_step([e.path for e in eps.values()]),
                           {k: e.metrics for k, e in eps.items()})


def split_comparison(results: Mapping[str, Sequence[ExplainedEpisode]],
                     generation: Mapping[str, Mapping] | None = None) -> dict:
    """Paired table over the episodes every agent explained: navigation means, optional generation
    scores (name -> {bleu_4, cider, ...}), solved-by-one-only ids and tag histograms."""
    names = list(results)
    by_id = {n: {e.instr_id: e for e in results[n]} for n in names}
    common = sorted(set.intersection(*(set(v) for v in by_id.values())))
    table = {}
    for n in names:
        eps = [by_id[n][i] for i in common]
        nav = aggregate_navigation([e.metrics for e in eps]) if eps else {"episodes": 0}
        row = {k: nav[k] for k in ("success_rate", "spl", "ndtw", "nav_error", "episodes") if k in nav}
        if generation and n in generation:
            row.update({k: generation[n].get(k) for k in ("bleu_4", "cider")})
        table[n] = row
    for n, row in table.items():
        paths = (generation or {}).get(n, {}).get("paths")
        if paths is not None:
            row["language_paths"] = paths
            if paths < MIN_PATHS:
                row["language_note"] = f"BLEU-4 / CIDEr over {paths} paths (< {MIN_PATHS}): too few to compare"
    solved = {n: {i for i in common if by_id[n][i].success} for n in names}
    only = {}
    for a in names:
        for b in names:
            if a != b:
                only[f"{a} not {b}"] = sorted(solved[a] - solved[b])
    agree = [i for i in common if len({by_id[n][i].success for n in names}) == 1]
    return {"episodes": len(common), "table": table, "solved_by_one_only": only,
            "agreement": float(len(agree) / len(common)) if common else None,
            "failure_modes": {n: histogram([by_id[n][i].failure_tags for i in common]) for n in names},
            "mean_divergence_step": _mean([divergence_step([by_id[n][i].path for n in names]) for i in common]),
            "paired": {f"{names[0]} vs {b}": paired_statistics([by_id[names[0]][i] for i in common],
                                                               [by_id[b][i] for i in common])
                       for b in names[1:]} if common else {}}


def paired_statistics(a: Sequence[ExplainedEpisode], b: Sequence[ExplainedEpisode], seed: int = 0) -> dict:
    """A against B on the same episodes (in the same order; module docstring): per metric the paired
    difference a - b with its 95% bootstrap interval by path, McNemar's exact test of success, the
    episodes only one solves (and the borderline ones among them), and caveats."""
    if [e.instr_id for e in a] != [e.instr_id for e in b]:
        raise ConfigError("paired statistics need the same episodes in the same order for both agents")
    paths = [f"{e.episode.scan}/{e.instr_id.rsplit('_', 1)[0]}" for e in a]
    scans = {e.episode.scan for e in a}
    metrics = {k: paired_bootstrap([e.metrics[f] for e in a], [e.metrics[f] for e in b], paths, seed=seed)
               for k, f in PAIRED_METRICS.items()}
    a_only = [i for i, (x, y) in enumerate(zip(a, b)) if x.success and not y.success]
    b_only = [i for i, (x, y) in enumerate(zip(a, b)) if y.success and not x.success]

    def borderline(i):
        return any(abs(e.metrics["nav_error"] - SUCCESS_DISTANCE) <= BORDERLINE_M for e in (a[i], b[i]))

    caveats = []
    if len(a) < MIN_EPISODES:
        caveats.append(f"only {len(a)} episodes (< {MIN_EPISODES}): the intervals are wide")
    if len(scans) < MIN_SCANS:
        caveats.append(f"only {len(scans)} scan{'s' if len(scans) != 1 else ''} (< {MIN_SCANS}): one house's "
                       "layout can decide it")
    return {"episodes": len(a), "paths": len(set(paths)), "scans": len(scans), "metrics": metrics,
            "mcnemar": mcnemar_exact(len(a_only), len(b_only)),
            "only": {"a": len(a_only), "b": len(b_only), "a_borderline": sum(map(borderline, a_only)),
                     "b_borderline": sum(map(borderline, b_only))},
            "caveats": caveats}


def _mean(xs):
    xs = [x for x in xs if x is not None]
    return float(np.mean(xs)) if xs else None
