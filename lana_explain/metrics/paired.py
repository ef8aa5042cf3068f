"""Paired statistics of two agents on the same episodes: bootstrap intervals by path, McNemar's exact test.

R2R gives each path three instructions, so episodes of one path are not independent: the bootstrap
resamples paths (clusters) with replacement, keeping all of a path's episodes together, and the
statistic is the mean over the resampled episodes of d_i = a_i - b_i (each episode weighs the same, as
in the metrics' means). The interval is the percentile interval of `BOOTSTRAP_SAMPLES` resamples.

McNemar's exact test compares two success indicators on the same episodes through the discordant
pairs only: n_10 episodes that A solves and B does not, n_01 the reverse; under H0 (equal success
rates) n_10 ~ Binomial(n_10 + n_01, 1/2), two-sided p = min(1, 2 P(X <= min(n_10, n_01))).
(It treats episodes as independent; the bootstrap interval of the SR difference is the one that
respects paths.)
"""
from __future__ import annotations

from typing import Hashable, Sequence

import numpy as np
from scipy.stats import binomtest

from ..errors import DataError

__all__ = ["BOOTSTRAP_SAMPLES", "paired_bootstrap", "bootstrap_mean", "mcnemar_exact"]

BOOTSTRAP_SAMPLES = 2000


def paired_bootstrap(a: Sequence[float], b: Sequence[float], clusters: Sequence[Hashable],
                     samples: int = BOOTSTRAP_SAMPLES, seed: int = 0, level: float = 0.95) -> dict:
    """mean(a), mean(b), the mean paired difference mean(a - b) and its `level` percentile interval over
    `samples` resamples of the clusters (paths) with replacement; n episodes, n clusters."""
    x, y = np.asarray(a, np.float64), np.asarray(b, np.float64)
    if x.shape != y.shape or x.ndim != 1 or len(clusters) != len(x):
        raise DataError(f"paired values need one a, one b and one cluster per episode "
                        f"(got {len(x)}, {len(y)}, {len(clusters)})")
    if not len(x):
        raise DataError("no paired episodes to compare")
    if not (np.isfinite(x).all() and np.isfinite(y).all()):
        raise DataError("paired values must be finite")
    keys = list(dict.fromkeys(clusters))
    index = {k: i for i, k in enumerate(keys)}
    c = np.array([index[k] for k in clusters])
    d = x - y
    sums = np.bincount(c, weights=d, minlength=len(keys))
    counts = np.bincount(c, minlength=len(keys)).astype(np.float64)
    rng = np.random.default_rng(seed)
    draws = rng.integers(0, len(keys), size=(samples, len(keys)))
    boot = sums[draws].sum(1) / counts[draws].sum(1)
    tail = (1 - level) / 2
    lo, hi = np.quantile(boot, [tail, 1 - tail])
    return {"a": float(x.mean()), "b": float(y.mean()), "diff": float(d.mean()), "ci": [float(lo), float(hi)],
            "level": level, "episodes": int(len(x)), "clusters": len(keys), "samples": samples}


def bootstrap_mean(values: Sequence[float], clusters: Sequence[Hashable], samples: int = BOOTSTRAP_SAMPLES,
                   seed: int = 0, level: float = 0.95) -> dict:
    """mean(values) and its `level` percentile interval over resamples of the clusters (paths), as
    `paired_bootstrap` with nothing to subtract: {mean, ci, level, episodes, clusters, samples}."""
    x = np.asarray(values, np.float64)
    out = paired_bootstrap(x, np.zeros_like(x), clusters, samples=samples, seed=seed, level=level)
    return {"mean": out["diff"], **{k: out[k] for k in ("ci", "level", "episodes", "clusters", "samples")}}


def mcnemar_exact(a_only: int, b_only: int) -> dict:
    """McNemar's exact test on the discordant counts (module docstring): {a_only, b_only, p_value}."""
    for name, v in (("a_only", a_only), ("b_only", b_only)):
        if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v < 0:
            raise DataError(f"McNemar's test: {name} must be a count, got {v!r}")
    n = int(a_only) + int(b_only)
    p = 1.0 if n == 0 else float(binomtest(int(a_only), n, 0.5).pvalue)
    return {"a_only": int(a_only), "b_only": int(b_only), "p_value": p}
