"""Navigation metrics against numbers worked out by hand on tiny graphs.

The L-shaped graph used throughout (metres, z = 0):

        G (4, 7)
        |  3
        E (4, 4)
        |  2
        D (4, 2)
        |  2
    A---B---C (4, 0)          A (0, 0), B (2, 0), C (4, 0)
        |  1.5
        F (2, -1.5)

Edges A-B, B-C, C-D, D-E (2 m each), B-F (1.5 m), E-G (3 m). It is a tree, so the geodesic between two
viewpoints is the sum of the edge lengths on the unique path between them, e.g. d(A, E) = 8 and
d(F, E) = 1.5 + 6 = 7.5. The reference path is R = A B C D E (|R| = 5, length 8, goal E).
"""
from __future__ import annotations

import math

import pytest

from lana_explain.errors import DataError
from lana_explain.metrics import navigation as nav
from lana_explain.metrics.navigation import (
    aggregate_navigation, cls, collapse_repeats, dtw, navigation_metrics, ndtw, sdtw,
)
from lana_explain.world.graph import NavGraph

R = list("ABCDE")


@pytest.fixture(scope="module")
def g() -> NavGraph:
    pos = {"A": (0, 0, 0), "B": (2, 0, 0), "C": (4, 0, 0), "D": (4, 2, 0), "E": (4, 4, 0),
           "F": (2, -1.5, 0), "G": (4, 7, 0)}
    return NavGraph("L", pos, [("A", "B"), ("B", "C"), ("C", "D"), ("D", "E"), ("B", "F"), ("E", "G")])


@pytest.fixture(scope="module")
def grid() -> NavGraph:
    """Google's doctest graph nx.grid_graph([3, 4]): nodes (x, y), 0<=x<4, 0<=y<3, unit 4-neighbour edges."""
    pos = {f"{x},{y}": (x, y, 0) for x in range(4) for y in range(3)}
    edges = [(f"{x},{y}", f"{x + 1},{y}") for x in range(3) for y in range(3)]
    edges += [(f"{x},{y}", f"{x},{y + 1}") for x in range(4) for y in range(2)]
    return NavGraph("grid", pos, edges)


def ids(*pts):
    return [f"{x},{y}" for x, y in pts]


def test_perfect_trajectory(g):
    s = navigation_metrics(R, R, g)
    assert (s.nav_error, s.oracle_error, s.trajectory_length) == (0.0, 0.0, 8.0)
    assert (s.success, s.oracle_success, s.spl, s.ndtw, s.sdtw, s.cls) == (1.0, 1.0, 1.0, 1.0, 1.0, 1.0)


def test_stops_early_fully_by_hand(g):
    # P = A B C, stops 4 m short of E.
    s = navigation_metrics(list("ABC"), R, g)
    # NE = d(C, E) = 4 >= 3: failure. OE = min(d(A,E)=8, d(B,E)=6, d(C,E)=4) = 4: no oracle success.
    assert s.nav_error == 4.0 and s.oracle_error == 4.0
    assert s.success == 0.0 and s.oracle_success == 0.0
    # TL = 2 + 2 = 4; SPL = 0 because it failed.
    assert s.trajectory_length == 4.0 and s.spl == 0.0
    # nDTW by hand. Cost matrix d(p_i, r_j), rows P = A B C, columns R = A B C D E:
    #     A: 0 2 4 6 8
    #     B: 2 0 2 4 6
    #     C: 4 2 0 2 4
    # Accumulated D[i][j] = cost + min(up, left, diag), D[0][0] = 0:
    #     A: 0  2  6 12 20
    #     B: 2  0  2  6 12
    #     C: 6  2  0  2  6
    # DTW = 6 (A-A, B-B, C-C, C-D, C-E), nDTW = exp(-6 / (3 * 5)) = exp(-0.4) = 0.670320.
    assert s.dtw == 6.0
    assert s.ndtw == pytest.approx(0.670320046, abs=1e-9)
    assert s.sdtw == 0.0  # failed
    # CLS by hand. Nearest trajectory point for each r in R: A 0, B 0, C 0, D 2 (C), E 4 (C).
    # PC = (1 + 1 + 1 + e^(-2/3) + e^(-4/3)) / 5 = (3 + 0.513417 + 0.263597) / 5 = 0.755403
    # EPL = PC * PL(R) = 0.755403 * 8 = 6.043222;  PL(P) = 4
    # LS = EPL / (EPL + |EPL - PL(P)|) = 6.043222 / (6.043222 + 2.043222) = 0.747330
    # CLS = PC * LS = 0.755403 * 0.747330 = 0.564533
    assert s.cls == pytest.approx(0.5645333, abs=1e-6)


def test_success_inside_radius_and_spl_capped(g):
    # P = A B C D: NE = d(D, E) = 2 < 3 -> success. TL = 6 < L = 8, so SPL = 8 / max(6, 8) = 1.
    s = navigation_metrics(list("ABCD"), R, g)
    assert s.nav_error == 2.0 and s.success == 1.0 and s.spl == 1.0
    # DTW: D also takes E at cost 2 -> DTW = 2, nDTW = exp(-2/15) = 0.875173 = SDTW (success).
    assert s.ndtw == pytest.approx(math.exp(-2 / 15)) and s.sdtw == s.ndtw
    assert s.ndtw == pytest.approx(0.8751733, abs=1e-6)
    # CLS: PC = (4 + e^(-2/3)) / 5 = 0.902683, EPL = 7.221467, PL(P) = 6,
    # LS = 7.221467 / (7.221467 + 1.221467) = 0.855330, CLS = 0.772089.
    assert s.cls == pytest.approx(0.7720892, abs=1e-6)


def test_exactly_three_metres_is_a_failure(g):
    # P = A B C D E G overshoots to G, exactly 3 m past the goal: NE = 3, not < 3 -> failure (LANA: < 3).
    s = navigation_metrics(list("ABCDEG"), R, g)
    assert s.nav_error == 3.0 and s.success == 0.0 and s.spl == 0.0 and s.sdtw == 0.0
    # It passed through E, so the oracle error is 0 and the oracle succeeds.
    assert s.oracle_error == 0.0 and s.oracle_success == 1.0
    # TL = 8 + 3 = 11. DTW = d(G, E) = 3 -> nDTW = exp(-3/15) = exp(-0.2) = 0.818731.
    assert s.trajectory_length == 11.0 and s.ndtw == pytest.approx(0.8187308, abs=1e-6)
    # CLS by hand: every reference point is visited, PC = 1; EPL = 8; PL(P) = 11;
    # LS = 8 / (8 + 3) = 0.727273 = CLS.
    assert s.cls == pytest.approx(8 / 11)
    # the same distance is a success with a wider radius
    assert navigation_metrics(list("ABCDEG"), R, g, threshold=3.0 + 1e-9).success == 1.0


def test_trajectory_of_length_one(g):
    # The agent stops at once at A.
    s = navigation_metrics(["A"], R, g)
    assert s.nav_error == 8.0 and s.oracle_error == 8.0 and s.trajectory_length == 0.0
    assert s.spl == 0.0 and s.steps == 0
    # DTW: A is matched to all of R: 0 + 2 + 4 + 6 + 8 = 20 -> nDTW = exp(-20/15) = 0.263597.
    assert s.dtw == 20.0 and s.ndtw == pytest.approx(0.2635971, abs=1e-6)
    # CLS: PC = (1 + e^(-2/3) + e^(-4/3) + e^(-2) + e^(-8/3)) / 5 = 0.396366; PL(P) = 0, so
    # LS = EPL / (EPL + EPL) = 1/2 and CLS = 0.198183.
    assert s.cls == pytest.approx(0.1981833, abs=1e-6)


def test_one_viewpoint_reference(g):
    # start == goal: L = 0. Standing still: NE 0, success; SPL = 1 * 0 / max(0, 0, 0.01) = 0 (LANA's floor);
    # CLS: EPL = PL(P) = 0, 0/0 in LANA; we define LS = 1 there, so CLS = PC = 1.
    s = navigation_metrics(["C"], ["C"], g)
    assert s.success == 1.0 and s.spl == 0.0 and s.ndtw == 1.0 and s.cls == 1.0


def test_consecutive_repeats(g):
    # In-place rotations on the reference change nothing.
    s = navigation_metrics(list("AABBCDEE"), R, g)
    assert (s.trajectory_length, s.spl, s.ndtw, s.cls) == (8.0, 1.0, 1.0, 1.0)
    # A detour to F. Once: DTW = d(F, B) = 1.5 -> nDTW = exp(-1.5/15) = exp(-0.1) = 0.904837.
    once = navigation_metrics(list("ABFBCDE"), R, g)
    assert once.dtw == 1.5 and once.ndtw == pytest.approx(0.9048374, abs=1e-6)
    # Rotating twice more at F (LANA keeps repeats): each F costs 1.5, DTW = 4.5, nDTW = exp(-0.3) = 0.740818.
    thrice = navigation_metrics(list("ABFFFBCDE"), R, g)
    assert thrice.dtw == 4.5 and thrice.ndtw == pytest.approx(0.7408182, abs=1e-6)
    # TL (2 + 1.5 + 1.5 + 6 = 11), SPL (8/11), NE, CLS are unaffected by the repeats.
    for a, b in [(once.trajectory_length, 11.0), (thrice.trajectory_length, 11.0), (thrice.spl, 8 / 11),
                 (thrice.cls, once.cls), (thrice.nav_error, 0.0)]:
        assert a == pytest.approx(b)
    # collapse_repeats=True scores A B F B C D E instead.
    assert navigation_metrics(list("ABFFFBCDE"), R, g, collapse_repeats=True).ndtw == pytest.approx(once.ndtw)
    assert collapse_repeats(list("AABFFA")) == list("ABFA")


def test_r4r_spl_denominator(g):
    # Reference A B F B C D E (a detour: length 2+1.5+1.5+2+2+2 = 11, shortest A-E = 8).
    # Trajectory A B F B F B C D E: TL = 2 + 4*1.5 + 6 = 14, success.
    ref, traj = list("ABFBCDE"), list("ABFBFBCDE")
    lana = navigation_metrics(traj, ref, g)
    r4r = navigation_metrics(traj, ref, g, r4r=True)
    assert lana.reference_length == 11.0 and lana.shortest_distance == 8.0
    assert lana.spl == pytest.approx(11 / 14)  # LANA: reference-path length
    assert r4r.spl == pytest.approx(8 / 14)    # Anderson et al.: shortest start-goal distance
    # nothing else changes
    assert (r4r.ndtw, r4r.cls, r4r.success) == (lana.ndtw, lana.cls, lana.success)


def test_distance_callable_and_graph_agree(g):
    a = navigation_metrics(list("ABCD"), R, g)
    b = navigation_metrics(list("ABCD"), R, g.distance)
    assert a == b


def test_google_reference_doctests(grid):
    # google-research r4r dtw.py doctest on nx.grid_graph([3, 4]).
    pred = ids((0, 0), (1, 0), (2, 0), (3, 0))
    ref = ids((0, 0), (1, 0), (2, 1), (3, 2))
    assert dtw(pred, ref, grid) == pytest.approx(3.0)
    assert ndtw(pred, ref, grid) == pytest.approx(0.77880078307140488)
    assert sdtw(pred, ref, grid) == pytest.approx(0.77880078307140488)  # d((3,0),(3,2)) = 2 < 3
    assert sdtw(pred[:2], ref, grid) == 0.0
    # cls.py doctest (it passes (reference, prediction) positionally to __call__(prediction, reference)).
    r = ids((0, 0), (1, 0), (1, 1), (2, 1), (2, 2), (3, 2))
    assert cls(r, r, grid) == pytest.approx(1.0)
    assert cls(r, ids((0, 0), (0, 1), (1, 1), (2, 1), (3, 1), (3, 2)), grid) == pytest.approx(0.81994915125863865)
    assert cls(r, ids((0, 1), (1, 1), (2, 1), (3, 1)), grid) == pytest.approx(0.44197196102702557)


def test_aggregate(g):
    rows = [navigation_metrics(R, R, g), navigation_metrics(list("ABC"), R, g)]
    agg = aggregate_navigation(rows)
    assert agg["episodes"] == 2
    assert agg["success_rate"] == 0.5 and agg["oracle_success_rate"] == 0.5
    assert agg["nav_error"] == 2.0 and agg["trajectory_length"] == 6.0 and agg["spl"] == 0.5
    assert agg["ndtw"] == pytest.approx((1 + math.exp(-0.4)) / 2)
    assert set(agg) == {"nav_error", "oracle_error", "success_rate", "oracle_success_rate", "spl",
                        "trajectory_length", "ndtw", "sdtw", "cls", "episodes"}
    assert aggregate_navigation([r.to_dict() for r in rows]) == agg
    with pytest.raises(DataError):
        aggregate_navigation([])


def test_bad_inputs(g):
    with pytest.raises(DataError, match="trajectory is empty"):
        navigation_metrics([], R, g)
    with pytest.raises(DataError, match="reference is empty"):
        navigation_metrics(["A"], [], g)
    with pytest.raises(DataError, match="single string"):
        navigation_metrics("ABC", R, g)
    with pytest.raises(TypeError):
        navigation_metrics(["A"], R, 3.0)


def test_success_radius_constant():
    assert nav.SUCCESS_DISTANCE == 3.0


def test_aggregate_takes_each_mean_from_its_own_field():
    """Rows whose every field differs (and differs between rows): each aggregate is the mean of its field."""
    keys = ("nav_error", "oracle_error", "success", "oracle_success", "spl", "trajectory_length", "ndtw", "sdtw", "cls")
    rows = [{k: 10.0 * (i + 1) + j for i, k in enumerate(keys)} for j in (0.0, 1.0, 5.0)]
    agg = aggregate_navigation(rows)
    expected = {"nav_error": 12.0, "oracle_error": 22.0, "success_rate": 32.0, "oracle_success_rate": 42.0,
                "spl": 52.0, "trajectory_length": 62.0, "ndtw": 72.0, "sdtw": 82.0, "cls": 92.0}
    assert {k: agg[k] for k in expected} == pytest.approx(expected) and agg["episodes"] == 3
