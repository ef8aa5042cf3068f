"""What counts as unusual for one agent: the hesitation thresholds, from its own decisions on val_seen.

A step of an agent is hesitant (`explain.failures`) when its normalised entropy H/log(n) is above the
(1 - q) quantile of that agent's steps on val_seen, or its top-2 margin p_1 - p_2 below the q quantile
(q = `HESITATION_QUANTILE`), over the steps with at least two options of its greedy rollouts. The
thresholds are stored with the agent (metadata field ``hesitation``), so a tag means "unusual for this
agent", whatever its overall confidence.
"""
from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Sequence

import numpy as np

from ..errors import CheckpointError, DataError
from ..world.world import World

__all__ = ["HESITATION_QUANTILE", "step_uncertainty", "hesitation_thresholds", "store_hesitation"]

#: the share of an agent's val_seen steps that each rule marks
HESITATION_QUANTILE = 0.05


def step_uncertainty(probs: Sequence[float]) -> tuple[float, float] | None:
    """(H / log n, p_1 - p_2) of one step's distribution over its n options with p > 0; None if n < 2."""
    p = np.asarray(probs, np.float64)
    p = p[p > 0]
    if len(p) < 2:
        return None
    h = float(-(p * np.log(p)).sum())
    top = np.sort(p)[::-1]
    return h / math.log(len(p)), float(top[0] - top[1])


def hesitation_thresholds(agent, world: World, split: str = "val_seen", quantile: float = HESITATION_QUANTILE,
                          episodes=None, progress: bool = False) -> dict:
    """The agent's hesitation thresholds from its greedy rollouts on `split` (module docstring)."""
    if not 0 < quantile < 0.5:
        raise DataError(f"hesitation quantile must be in (0, 0.5), got {quantile!r}")
    eps = list(world.episodes(split) if episodes is None else episodes)
    results = agent.follow(world, eps, progress=progress)
    values = [u for r in results for s in r.steps if not s.forced for u in [step_uncertainty(s.probs)] if u]
    if not values:
        raise DataError(f"split {split!r}: no step with two options to calibrate hesitation on")
    h = np.array([v[0] for v in values])
    m = np.array([v[1] for v in values])
    return {"normalised_entropy": round(float(np.quantile(h, 1 - quantile)), 4),
            "margin": round(float(np.quantile(m, quantile)), 4), "quantile": quantile, "split": split,
            "world": world.name, "episodes": len(eps), "steps": len(values)}


def store_hesitation(agent_dir: str | Path, thresholds: dict) -> None:
    """Write `thresholds` into the agent's metadata.json (field ``hesitation``), atomically."""
    from ..files import atomic_write_json

    path = Path(agent_dir) / "metadata.json"
    try:
        meta = json.loads(path.read_text())
    except (OSError, ValueError) as exc:
        raise CheckpointError(f"{path}: cannot read the agent's metadata ({exc})") from None
    meta["hesitation"] = thresholds
    atomic_write_json(path, dict(sorted(meta.items())), indent=2)
