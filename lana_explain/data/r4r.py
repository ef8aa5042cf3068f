"""R4R-style episodes built from R2R-style ones (Jain et al. 2019).

Two paths of one scan are joined when the geodesic distance from the first's goal to the second's
start is at most `distance_threshold` (3 m): path = first[:-1] + shortest_path(first goal, second
start) + second[1:], instructions = every first instruction followed by every second instruction
(3 x 3 = 9 per joined path), heading = the first's. As in the R4R generation script.
"""
from __future__ import annotations

import random
from typing import Callable, Sequence

from .episodes import Episode, SubInstruction

__all__ = ["build_r4r"]


def _paths(episodes: Sequence[Episode]) -> dict[tuple[str, object], list[Episode]]:
    groups: dict[tuple[str, object], list[Episode]] = {}
    for e in episodes:
        groups.setdefault((e.scan, e.path_id), []).append(e)
    for v in groups.values():
        v.sort(key=lambda e: e.instr_id)
    return groups


def build_r4r(episodes: Sequence[Episode], graph_for_scan: Callable, distance_threshold: float = 3.0,
              max_paths: int | None = None, seed: int = 0) -> list[Episode]:
    """Join R2R-style paths into R4R-style episodes; `max_paths` keeps a seeded random subset."""
    groups = _paths(episodes)
    by_scan: dict[str, list[list[Episode]]] = {}
    for (scan, _), eps in groups.items():
        by_scan.setdefault(scan, []).append(eps)
    pairs = []
    for scan in sorted(by_scan):
        graph = graph_for_scan(scan)
        items = by_scan[scan]
        for first in items:
            for second in items:
                a, b = first[0], second[0]
                if a.path_id == b.path_id:
                    continue
                if graph.distance(a.goal, b.start) <= distance_threshold:
                    pairs.append((scan, first, second))
    if max_paths is not None and len(pairs) > max_paths:
        pairs = random.Random(seed).sample(pairs, max_paths)
    out: list[Episode] = []
    for new_id, (scan, first, second) in enumerate(pairs):
        graph = graph_for_scan(scan)
        a, b = first[0], second[0]
        link = graph.shortest_path(a.goal, b.start)
        path = a.path[:-1] + link + b.path[1:]
        offset = len(a.path) - 1 + len(link) - 1
        k = 0
        for ea in first:
            for eb in second:
                subs = None
                if ea.sub_instructions is not None and eb.sub_instructions is not None:
                    subs = list(ea.sub_instructions) + [
                        SubInstruction(s.text, s.start + offset, s.end + offset) for s in eb.sub_instructions]
                out.append(Episode(
                    instr_id=f"{new_id}_{k}", path_id=new_id, scan=scan, path=list(path), heading=a.heading,
                    instruction=f"{ea.instruction.strip()} {eb.instruction.strip()}",
                    distance=round(graph.path_length(path), 4), sub_instructions=subs,
                    extra={"joined_from": [a.path_id, b.path_id]},
                ))
                k += 1
    return out
