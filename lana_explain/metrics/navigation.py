"""Navigation metrics on geodesic distances: NE, SR, OSR, SPL, TL, nDTW, SDTW, CLS.

Definitions come from Anderson et al. 2018 (NE, SR, OSR, SPL, TL), Ilharco et al. 2019 (nDTW, SDTW) and
Jain et al. 2019 (CLS). Where implementations in the wild disagree, the default here is the choice made by
the LANA-VLN evaluator (wxh1996/LANA-VLN, ``finetune_src/r2r/env.py`` ``R2RBatch._eval_item``, which
imports ``cal_dtw`` / ``cal_cls`` from ``r2r/eval_utils.py``; that file descends from HAMT / VLN-DUET,
whose ``cal_dtw`` / ``cal_cls`` are Google's reference ``dtw.py`` / ``cls.py`` rewritten over a
shortest-distance table). LANA runs that same evaluator for R2R *and* R4R: ``main.py`` builds
``R2RBatch`` for ``--dataset r4r``. The conventions:

1. **Distances are geodesic.** Every distance, including the length of a trajectory or of the reference
   path, is the shortest-path distance along navigable edges (LANA: ``shortest_distances[a][b]`` from
   ``nx.all_pairs_dijkstra_path_length`` with Euclidean edge weights). For consecutive neighbours this is
   the edge length, so TL equals the Euclidean length of a valid trajectory.
2. **Success is strict: final geodesic distance ``< 3 m``** (LANA: ``nav_error < ERROR_MARGIN`` with
   ``ERROR_MARGIN = 3.0``). Exactly 3 m is a failure. OSR uses the same strict test on the oracle error.
   (Google's reference ``dtw.py`` and LANA's R2R-Back evaluator use ``<=``; we don't.)
3. **SPL** = ``success * L / max(TL, L, 0.01)`` with ``L`` the length of the *reference path* (LANA, on R2R
   and R4R alike). On R2R the reference is a shortest path, so ``L`` equals the start-goal geodesic. With
   ``r4r=True``, ``L`` is the shortest start-goal geodesic instead, which is Anderson et al. 2018's
   definition (ℓ_i = shortest-path distance). R4R reference paths are not shortest paths, so the two
   differ there. The 0.01 floor is LANA's and only matters when both lengths are zero.
4. **Consecutive repeated viewpoints** (in-place rotations) are kept as given, as in LANA's evaluator,
   which scores ``[x[0] for x in item['trajectory']]`` with no de-duplication. They add nothing to TL, NE,
   OSR, SPL or CLS (``d(a, a) = 0`` and CLS uses a min over the prediction), but each repeat is one more
   DTW step, so repeats at an off-reference viewpoint lower nDTW/SDTW. Pass ``collapse_repeats=True`` to
   drop them before scoring.
5. **nDTW** = ``exp(-DTW / (d_th * |R|))`` with ``d_th = 3 m`` and ``|R|`` the number of reference
   viewpoints. DTW is the standard O(|P||R|) recursion with match / insert / delete steps, each costing the
   geodesic distance of the matched pair (Ilharco et al. 2019; LANA ``cal_dtw`` = Google's ``dtw.py``).
   **SDTW** = ``success * nDTW`` using the strict ``< 3 m`` success of item 2 (LANA passes its own success
   into ``cal_dtw``).
6. **CLS** = ``PC * LS`` with ``PC = mean_{r in R} exp(-min_{p in P} d(r, p) / d_th)``, ``d_th = 3 m``,
   ``EPL = PC * PL(R)`` and ``LS = EPL / (EPL + |EPL - PL(P)|)`` (Jain et al. 2019; LANA ``cal_cls`` =
   Google's ``cls.py``). Path lengths use geodesic distances between consecutive viewpoints, so repeats
   are harmless. One deviation: when ``EPL = PL(P) = 0`` (a one-viewpoint reference and a trajectory that
   never moves) LANA's formula is 0/0 = NaN. We set ``LS = 1`` there: both lengths are zero, so they match.
7. **Oracle error** is the smallest geodesic distance to the goal of any viewpoint on the trajectory
   (LANA ``_get_nearest``).

All metrics are fractions in [0, 1], not percentages. LANA prints SR/SPL/nDTW/SDTW/CLS multiplied by 100.
"""
from __future__ import annotations

import math
from dataclasses import asdict, dataclass
from typing import Any, Callable, Iterable, Mapping, Sequence, Union

import numpy as np

from ..errors import DataError

__all__ = [
    "SUCCESS_DISTANCE",
    "NavScores",
    "navigation_metrics",
    "aggregate_navigation",
    "trajectory_length",
    "path_length",
    "nav_error",
    "oracle_error",
    "spl",
    "dtw",
    "ndtw",
    "sdtw",
    "cls",
    "collapse_repeats",
]

#: Success radius d_th in metres (R2R; LANA's ERROR_MARGIN). Also the nDTW/CLS normaliser.
SUCCESS_DISTANCE = 3.0
_SPL_FLOOR = 0.01  # LANA: max(trajectory_lengths, gt_lengths, 0.01)

DistanceFn = Callable[[str, str], float]
DistanceLike = Union[DistanceFn, Any]  # a callable or anything with a .distance(u, v) method (NavGraph)


def _as_distance(distance: DistanceLike) -> DistanceFn:
    """Return a memoised ``d(u, v)`` from a callable or an object with a ``distance`` method."""
    fn = getattr(distance, "distance", None)
    if not callable(fn):
        fn = distance
    if not callable(fn):
        raise TypeError("distance must be a callable d(u, v) -> float or an object with a .distance method "
                        f"(such as a NavGraph), not {type(distance).__name__}")
    cache: dict[tuple[str, str], float] = {}

    def d(u: str, v: str) -> float:
        if u == v:
            return 0.0
        key = (u, v)
        val = cache.get(key)
        if val is None:
            val = float(fn(u, v))
            cache[key] = val
        return val

    d.__wrapped__ = fn  # type: ignore[attr-defined]
    return d


def _check_path(path: Sequence[str], what: str) -> list[str]:
    if isinstance(path, str):
        raise DataError(f"{what} must be a sequence of viewpoint ids, not a single string {path!r}")
    out = list(path)
    if not out:
        raise DataError(f"{what} is empty")
    return out


def collapse_repeats(path: Sequence[str]) -> list[str]:
    """Drop consecutive repeated viewpoints: ``[a, a, b, b, a] -> [a, b, a]``."""
    out: list[str] = []
    for vp in path:
        if not out or out[-1] != vp:
            out.append(vp)
    return out


# ----------------------------------------------------------------------------------- single metrics
def path_length(path: Sequence[str], distance: DistanceLike) -> float:
    """Sum of geodesic distances between consecutive viewpoints (0 for one viewpoint; repeats add 0)."""
    d = _as_distance(distance)
    path = list(path)
    return float(sum(d(a, b) for a, b in zip(path[:-1], path[1:])))


trajectory_length = path_length  # TL is the path length of the trajectory


def nav_error(trajectory: Sequence[str], goal: str, distance: DistanceLike) -> float:
    """NE: geodesic distance from the last viewpoint of the trajectory to the goal."""
    traj = _check_path(trajectory, "trajectory")
    return _as_distance(distance)(traj[-1], goal)


def oracle_error(trajectory: Sequence[str], goal: str, distance: DistanceLike) -> float:
    """Smallest geodesic distance to the goal over every viewpoint of the trajectory."""
    traj = _check_path(trajectory, "trajectory")
    d = _as_distance(distance)
    return min(d(vp, goal) for vp in traj)


def spl(success: float, trajectory_len: float, reference_len: float) -> float:
    """SPL of one episode: ``success * L / max(TL, L, 0.01)`` (Anderson et al. 2018; LANA's floor)."""
    return float(success) * reference_len / max(trajectory_len, reference_len, _SPL_FLOOR)


def dtw(prediction: Sequence[str], reference: Sequence[str], distance: DistanceLike) -> float:
    """Dynamic-time-warping cost between two viewpoint sequences under geodesic distance.

    ``D[0][0] = 0``, ``D[i][j] = d(p_i, r_j) + min(D[i-1][j], D[i][j-1], D[i-1][j-1])``; returns
    ``D[|P|][|R|]`` (Ilharco et al. 2019; Google's ``dtw.py``; LANA ``cal_dtw``).
    """
    pred = _check_path(prediction, "prediction")
    ref = _check_path(reference, "reference")
    d = _as_distance(distance)
    n, m = len(pred), len(ref)
    cost = np.array([[d(p, r) for r in ref] for p in pred], dtype=np.float64)
    acc = np.full((n + 1, m + 1), np.inf)
    acc[0, 0] = 0.0
    for i in range(1, n + 1):
        for j in range(1, m + 1):
            acc[i, j] = cost[i - 1, j - 1] + min(acc[i - 1, j], acc[i, j - 1], acc[i - 1, j - 1])
    return float(acc[n, m])


def ndtw(prediction: Sequence[str], reference: Sequence[str], distance: DistanceLike,
         threshold: float = SUCCESS_DISTANCE) -> float:
    """nDTW = ``exp(-DTW / (threshold * |R|))`` (Ilharco et al. 2019; LANA ``cal_dtw``)."""
    ref = _check_path(reference, "reference")
    return float(math.exp(-dtw(prediction, ref, distance) / (threshold * len(ref))))


def sdtw(prediction: Sequence[str], reference: Sequence[str], distance: DistanceLike,
         threshold: float = SUCCESS_DISTANCE) -> float:
    """SDTW = ``success * nDTW`` with success = final distance to the last reference viewpoint ``< threshold``."""
    pred = _check_path(prediction, "prediction")
    ref = _check_path(reference, "reference")
    success = float(_as_distance(distance)(pred[-1], ref[-1]) < threshold)
    return success * ndtw(pred, ref, distance, threshold)


def cls(prediction: Sequence[str], reference: Sequence[str], distance: DistanceLike,
        threshold: float = SUCCESS_DISTANCE) -> float:
    """Coverage weighted by Length Score (Jain et al. 2019; LANA ``cal_cls``), see the module docstring."""
    pred = _check_path(prediction, "prediction")
    ref = _check_path(reference, "reference")
    d = _as_distance(distance)
    coverage = float(np.mean([math.exp(-min(d(r, p) for p in pred) / threshold) for r in ref]))
    expected = coverage * path_length(ref, d)
    pred_len = path_length(pred, d)
    denom = expected + abs(expected - pred_len)
    score = expected / denom if denom > 0 else 1.0  # 0/0 when both lengths are 0: documented deviation
    return coverage * score


# ------------------------------------------------------------------------------------ per episode
@dataclass(frozen=True)
class NavScores:
    """Navigation metrics of one episode (distances in metres, rates as 0/1, scores in [0, 1])."""

    nav_error: float
    oracle_error: float
    success: float
    oracle_success: float
    spl: float
    trajectory_length: float
    reference_length: float
    shortest_distance: float
    ndtw: float
    sdtw: float
    cls: float
    dtw: float
    steps: int

    def to_dict(self) -> dict:
        return asdict(self)


def navigation_metrics(
    trajectory: Sequence[str],
    reference: Sequence[str],
    distance: DistanceLike,
    *,
    r4r: bool = False,
    threshold: float = SUCCESS_DISTANCE,
    collapse_repeats: bool = False,
) -> NavScores:
    """All navigation metrics of one episode.

    `trajectory`: the viewpoints the agent visited, starting at the start viewpoint (consecutive repeats
    allowed). `reference`: the reference path; its last viewpoint is the goal. `distance`: a geodesic
    ``d(u, v)`` callable or a NavGraph. `r4r=True` switches SPL's denominator from the reference-path
    length (LANA, default) to the shortest start-goal geodesic (Anderson et al. 2018), the only place
    where the two conventions differ. `threshold` is d_th (3 m) for success, nDTW and CLS.
    `collapse_repeats=True` drops consecutive repeated viewpoints first (LANA does not). See the module
    docstring for every convention and its source.
    """
    traj = _check_path(trajectory, "trajectory")
    ref = _check_path(reference, "reference")
    if collapse_repeats:
        traj = _collapse(traj)
    d = _as_distance(distance)
    goal = ref[-1]
    ne = d(traj[-1], goal)
    oe = min(d(vp, goal) for vp in traj)
    tl = path_length(traj, d)
    ref_len = path_length(ref, d)
    shortest = d(ref[0], goal)
    success = float(ne < threshold)
    oracle_success = float(oe < threshold)
    spl_len = shortest if r4r else ref_len
    dtw_cost = dtw(traj, ref, d)
    nd = float(math.exp(-dtw_cost / (threshold * len(ref))))
    return NavScores(
        nav_error=ne,
        oracle_error=oe,
        success=success,
        oracle_success=oracle_success,
        spl=spl(success, tl, spl_len),
        trajectory_length=tl,
        reference_length=ref_len,
        shortest_distance=shortest,
        ndtw=nd,
        sdtw=success * nd,
        cls=cls(traj, ref, d, threshold),
        dtw=dtw_cost,
        steps=len(traj) - 1,
    )


_collapse = collapse_repeats  # the keyword argument of navigation_metrics shadows the function name

#: aggregate key -> per-episode field
AGGREGATE_KEYS = {
    "nav_error": "nav_error",
    "oracle_error": "oracle_error",
    "success_rate": "success",
    "oracle_success_rate": "oracle_success",
    "spl": "spl",
    "trajectory_length": "trajectory_length",
    "ndtw": "ndtw",
    "sdtw": "sdtw",
    "cls": "cls",
}


def aggregate_navigation(scores: Iterable[NavScores | Mapping[str, float]]) -> dict:
    """Means over episodes (each episode weighs the same, as in LANA's ``eval_metrics``).

    Returns nav_error, oracle_error, success_rate, oracle_success_rate, spl, trajectory_length, ndtw,
    sdtw, cls (fractions, not percentages) and `episodes` (the count).
    """
    rows = [s.to_dict() if isinstance(s, NavScores) else dict(s) for s in scores]
    if not rows:
        raise DataError("no episodes to aggregate navigation metrics over")
    out: dict[str, Any] = {}
    for key, field in AGGREGATE_KEYS.items():
        try:
            out[key] = float(np.mean([r[field] for r in rows]))
        except KeyError:
            raise DataError(f"an episode's scores have no field {field!r}") from None
    out["episodes"] = len(rows)
    return out
