"""Choosing episodes of a split: the first N, N drawn across its scans, or a list of ids.

`sample_episodes` is stratified by scan: every scan's episodes are shuffled by the seed and taken in
turn, one per scan per round, the scans in a seeded order, so 30 episodes of a 10-house split hold 3 of
each house, and the same (N, seed) always gives the same episodes in the same order.
"""
from __future__ import annotations

import os
from pathlib import Path
from typing import Sequence

import numpy as np

from ..errors import ConfigError, DataError
from .episodes import Episode

__all__ = ["sample_episodes", "select_episodes", "parse_episode_ids"]


def sample_episodes(episodes: Sequence[Episode], n: int, seed: int = 0) -> list[Episode]:
    """`n` episodes drawn across the scans of `episodes` (stratified, reproducible; all if fewer)."""
    if isinstance(n, bool) or not isinstance(n, int) or n < 1:
        raise ConfigError(f"sample size must be a positive integer, not {n!r}")
    rng = np.random.default_rng([int(seed), 20221])
    by_scan: dict[str, list[Episode]] = {}
    for e in episodes:
        by_scan.setdefault(e.scan, []).append(e)
    scans = sorted(by_scan)
    order = [scans[i] for i in rng.permutation(len(scans))]
    queues = {s: [by_scan[s][i] for i in rng.permutation(len(by_scan[s]))] for s in order}
    out: list[Episode] = []
    while len(out) < n and any(queues.values()):
        for s in order:
            if queues[s] and len(out) < n:
                out.append(queues[s].pop(0))
    return out


def parse_episode_ids(spec: str | os.PathLike) -> list[str]:
    """"ID,ID,..." or a file of ids (one per line or comma-separated; '#' starts a comment)."""
    text = str(spec)
    path = Path(text)
    if path.is_file():
        from ..files import read_text

        text = " ".join(line.split("#", 1)[0] for line in read_text(path, "episode list", DataError).splitlines())
    ids = [i for part in text.replace(",", " ").split() if (i := part.strip())]
    if not ids:
        raise ConfigError(f"--episodes {spec!r}: no episode ids (give ID[,ID...] or a file of ids)")
    return ids


def select_episodes(episodes: Sequence[Episode], *, limit: int | None = None, sample: int | None = None,
                    seed: int = 0, ids: Sequence[str] | None = None, source: str = "split") -> list[Episode]:
    """The episodes asked for: `ids` (in that order; an unknown id is an error naming it), else `sample`
    drawn across the scans, else the first `limit`, else all."""
    given = [x for x in (limit, sample, ids) if x is not None]
    if len(given) > 1:
        raise ConfigError("choose episodes one way: --limit N, --sample N [--seed S] or --episodes IDS")
    episodes = list(episodes)
    if ids is not None:
        by_id = {e.instr_id: e for e in episodes}
        missing = [i for i in ids if i not in by_id]
        if missing:
            raise DataError(f"{source}: no episode {missing[0]!r}"
                            + (f" (and {len(missing) - 1} more unknown ids)" if len(missing) > 1 else ""))
        return [by_id[i] for i in ids]
    if sample is not None:
        return sample_episodes(episodes, sample, seed)
    if limit is not None:
        if isinstance(limit, bool) or not isinstance(limit, int) or limit < 1:
            raise ConfigError(f"--limit must be a positive number of episodes, not {limit!r}")
        return episodes[:limit]
    return episodes
