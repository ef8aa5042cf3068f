"""Scoring an R2R results file: ``[{"instr_id": ..., "trajectory": [[viewpoint, heading, elevation], ...]}]``.

`score_results` checks the submission against the episodes strictly, which LANA's evaluator does not:

- every result's instr_id must name an episode, each episode needs exactly one result (pass
  ``allow_missing=True`` to score only the episodes that have one), and no instr_id may appear twice;
- a trajectory must start at the episode's start viewpoint (LANA asserts the same);
- consecutive viewpoints must be equal (an in-place rotation) or navigable neighbours.

Every error is a `DataError` that names the instr_id(s), plus the viewpoints for a jump. Metrics follow
`lana_explain.metrics.navigation` (LANA's conventions; ``r4r=True`` for the R4R SPL denominator).
"""
from __future__ import annotations

import math
import os
from numbers import Real
from typing import Any, Callable, Iterable, Mapping, Sequence, Union

from ..schema import describe_type
from ..data.episodes import Episode
from ..files import as_path, gc_paused, read_json
from ..errors import DataError, LanaExplainError
from .navigation import NavScores, aggregate_navigation, navigation_metrics

__all__ = ["load_results_file", "parse_results", "score_results"]

GraphSource = Union[Callable[[str], Any], Mapping[str, Any]]


def _fmt_ids(ids: Sequence[str], limit: int = 5) -> str:
    shown = ", ".join(repr(i) for i in ids[:limit])
    more = f" and {len(ids) - limit} more" if len(ids) > limit else ""
    return shown + more


def _parse_step(step: Any, k: int, where: str) -> str:
    """One trajectory step ``[viewpoint, heading, elevation]`` → the viewpoint id."""
    if not isinstance(step, (list, tuple)) or len(step) != 3:
        raise DataError(f"{where}: trajectory step {k} must be [viewpoint, heading, elevation], got {step!r}")
    vp, heading, elevation = step
    if not isinstance(vp, str) or not vp:
        raise DataError(f"{where}: trajectory step {k} has viewpoint {vp!r}, expected a non-empty string")
    for name, val in (("heading", heading), ("elevation", elevation)):
        if not isinstance(val, Real) or isinstance(val, bool):
            raise DataError(f"{where}: trajectory step {k} has {name} {val!r}, expected a number")
        if not math.isfinite(val):
            raise DataError(f"{where}: trajectory step {k} has {name} {val!r}, expected a finite number")
    return vp


def parse_results(results: Iterable[Any], source: str = "results") -> list[tuple[str, list[str]]]:
    """Validate R2R-format results and return ``[(instr_id, [viewpoint, ...]), ...]`` in order.

    Checks the format only (fields, types, non-empty trajectories), not the episodes. `source` names the
    file or object in error messages.
    """
    if isinstance(results, (str, bytes, Mapping)) or not isinstance(results, Iterable):
        raise DataError(f"{source}: expected a list of result entries, found {describe_type(results)}")
    out = []
    for i, entry in enumerate(results):
        if not isinstance(entry, Mapping):
            raise DataError(f"{source}: entry {i} is a {type(entry).__name__}, expected an object")
        if "instr_id" not in entry:
            raise DataError(f"{source}: entry {i} has no field 'instr_id'")
        iid = entry["instr_id"]
        if isinstance(iid, bool) or not isinstance(iid, (str, int)):
            raise DataError(f"{source}: entry {i} field 'instr_id' is a {type(iid).__name__}, expected a string")
        iid = str(iid)
        where = f"{source}: entry {i} (instr_id {iid!r})"
        if "trajectory" not in entry:
            raise DataError(f"{where} has no field 'trajectory'")
        traj = entry["trajectory"]
        if not isinstance(traj, (list, tuple)):
            raise DataError(f"{where}: field 'trajectory' is a {type(traj).__name__}, expected a list")
        if not traj:
            raise DataError(f"{where}: field 'trajectory' is empty (it must include the start viewpoint)")
        out.append((iid, [_parse_step(step, k, where) for k, step in enumerate(traj)]))
    return out


def load_results_file(path: str | os.PathLike) -> list[dict]:
    """Read and validate an R2R results JSON file; returns its entries (instr_id as a string)."""
    path = as_path(path, "results file", DataError)
    with gc_paused():
        data = read_json(path, "results file", DataError)
        parse_results(data, str(path))
    for entry in data:
        entry["instr_id"] = str(entry["instr_id"])
    return data


def _graph_getter(graph_for_scan: GraphSource) -> Callable[[str], Any]:
    if isinstance(graph_for_scan, Mapping):
        return graph_for_scan.__getitem__
    if callable(graph_for_scan):
        return graph_for_scan
    raise DataError(f"graph_for_scan must be a callable scan -> NavGraph or a mapping scan -> NavGraph, "
                    f"got a {type(graph_for_scan).__name__}")


def _check_trajectory(iid: str, traj: list[str], ep: Episode, graph: Any) -> None:
    if traj[0] != ep.start:
        raise DataError(f"instr_id {iid}: trajectory starts at {traj[0]} but the episode starts at {ep.start} "
                        f"(scan {ep.scan}); results trajectories must include the start viewpoint")
    for k, vp in enumerate(traj):
        if not graph.has_viewpoint(vp):
            raise DataError(f"instr_id {iid}: trajectory step {k} viewpoint {vp} is not in scan {ep.scan}")
    for k, (a, b) in enumerate(zip(traj[:-1], traj[1:])):
        if a != b and not graph.has_edge(a, b):
            raise DataError(f"instr_id {iid}: trajectory jumps from {a} to {b} (steps {k}->{k + 1}), "
                            f"which are not navigable neighbours in scan {ep.scan}")


def score_results(
    results: Iterable[Any] | str | os.PathLike,
    episodes: Iterable[Episode],
    graph_for_scan: GraphSource,
    r4r: bool = False,
    *,
    allow_missing: bool = False,
    per_episode: bool = False,
    collapse_repeats: bool = False,
) -> dict:
    """Score R2R-format results against episodes; means over instructions.

    `results`: the parsed list, or a path to the JSON file. `episodes`: the episodes being scored.
    `graph_for_scan`: a callable or mapping from scan id to its NavGraph. `r4r=True`: SPL against the
    shortest start-goal distance rather than the reference-path length (see `navigation`).

    Returns nav_error, oracle_error, success_rate, oracle_success_rate, spl, trajectory_length, ndtw,
    sdtw, cls (fractions, not percentages; LANA prints ×100) and `episodes` (the count). With
    ``per_episode=True`` it also returns ``per_episode: {instr_id: NavScores.to_dict()}``.
    """
    source = "results"
    if isinstance(results, (str, os.PathLike)):
        source = str(results)
        results = load_results_file(results)
    parsed = parse_results(results, source)
    by_id: dict[str, Episode] = {}
    dup_eps = []
    if isinstance(episodes, (str, bytes, Mapping)) or not isinstance(episodes, Iterable):
        raise DataError(f"episodes must be a list of Episode objects, got a {type(episodes).__name__}")
    for ep in episodes:
        if not isinstance(ep, Episode):
            raise DataError(f"episodes must be Episode objects, got a {type(ep).__name__}")
        if ep.instr_id in by_id:
            dup_eps.append(ep.instr_id)
        by_id[ep.instr_id] = ep
    if dup_eps:
        raise DataError(f"episodes list instr_id {_fmt_ids(sorted(set(dup_eps)))} more than once")

    seen: dict[str, list[str]] = {}
    dups = []
    for iid, traj in parsed:
        if iid in seen:
            dups.append(iid)
        seen[iid] = traj
    if dups:
        raise DataError(f"{source}: instr_id {_fmt_ids(sorted(set(dups)))} appears more than once")
    unknown = [iid for iid in seen if iid not in by_id]
    if unknown:
        raise DataError(f"{source}: instr_id {_fmt_ids(unknown)} matches no episode")
    missing = [iid for iid in by_id if iid not in seen]
    if missing and not allow_missing:
        raise DataError(f"{source}: no trajectory for instr_id {_fmt_ids(missing)} "
                        f"({len(missing)} of {len(by_id)} episodes have no trajectory)")
    if not seen:
        raise DataError(f"{source}: no trajectories to score")

    get_graph = _graph_getter(graph_for_scan)
    graphs: dict[str, Any] = {}
    scores: dict[str, NavScores] = {}
    for iid, traj in seen.items():
        ep = by_id[iid]
        if ep.scan not in graphs:
            try:
                graphs[ep.scan] = get_graph(ep.scan)
            except Exception as exc:  # the caller's lookup: whatever it raises, name the scan
                detail = f": {exc}" if isinstance(exc, LanaExplainError) else \
                    ("" if isinstance(exc, KeyError) else f" ({type(exc).__name__}: {exc})")
                raise DataError(f"instr_id {iid}: no navigation graph for scan {ep.scan}{detail}") from exc
            if not all(callable(getattr(graphs[ep.scan], m, None)) for m in ("has_viewpoint", "has_edge", "distance")):
                raise DataError(f"instr_id {iid}: the graph given for scan {ep.scan} is a "
                                f"{type(graphs[ep.scan]).__name__}, not a NavGraph")
        graph = graphs[ep.scan]
        _check_trajectory(iid, traj, ep, graph)
        for k, vp in enumerate(ep.path):
            if not graph.has_viewpoint(vp):
                raise DataError(f"instr_id {iid}: reference path viewpoint {vp} (step {k}) "
                                f"is not in scan {ep.scan}")
        scores[iid] = navigation_metrics(traj, ep.path, graph, r4r=r4r, collapse_repeats=collapse_repeats)

    out = aggregate_navigation(scores.values())
    if per_episode:
        out["per_episode"] = {iid: s.to_dict() for iid, s in scores.items()}
    return out
