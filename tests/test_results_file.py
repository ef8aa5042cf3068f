"""Scoring R2R results files: validation errors and means over instructions.

Same L-shaped graph as tests/test_metrics_navigation.py (A-B-C 2 m apart, C-D-E going up 2 m apart,
F 1.5 m off B, G 3 m past E). Two episodes share the reference A B C D E.
"""
from __future__ import annotations

import json
import math

import pytest

from lana_explain.data.episodes import Episode
from lana_explain.errors import DataError
from lana_explain.metrics import load_results_file, score_results
from lana_explain.world.graph import NavGraph


@pytest.fixture(scope="module")
def graphs():
    pos = {"A": (0, 0, 0), "B": (2, 0, 0), "C": (4, 0, 0), "D": (4, 2, 0), "E": (4, 4, 0),
           "F": (2, -1.5, 0), "G": (4, 7, 0)}
    g = NavGraph("L", pos, [("A", "B"), ("B", "C"), ("C", "D"), ("D", "E"), ("B", "F"), ("E", "G")])
    return {"L": g}


@pytest.fixture()
def episodes():
    return [
        Episode(instr_id="7_0", path_id=7, scan="L", path=list("ABCDE"), heading=0.0, instruction="go up"),
        Episode(instr_id="7_1", path_id=7, scan="L", path=list("ABCDE"), heading=0.0, instruction="walk on"),
    ]


def traj(vps):
    return [[vp, 0.0, 0.0] for vp in vps]


def test_means_over_instructions(graphs, episodes):
    results = [{"instr_id": "7_0", "trajectory": traj("AABCDE")},  # perfect, with an in-place rotation
               {"instr_id": "7_1", "trajectory": traj("ABC")}]     # stops 4 m short
    out = score_results(results, episodes, graphs)
    assert out["episodes"] == 2
    # episode 1: NE 0, TL 8, success, SPL 1, nDTW 1, CLS 1
    # episode 2: NE 4, TL 4, failure, OE 4, nDTW exp(-0.4), CLS 0.564533 (worked in the navigation tests)
    assert out["nav_error"] == 2.0 and out["oracle_error"] == 2.0
    assert out["success_rate"] == 0.5 and out["oracle_success_rate"] == 0.5
    assert out["spl"] == 0.5 and out["trajectory_length"] == 6.0
    assert out["ndtw"] == pytest.approx((1 + math.exp(-0.4)) / 2)
    assert out["sdtw"] == pytest.approx(0.5)
    assert out["cls"] == pytest.approx((1 + 0.5645333) / 2, abs=1e-6)


def test_graph_callable_per_episode_and_r4r(graphs, episodes):
    results = [{"instr_id": "7_0", "trajectory": traj("ABFBFBCDE")}, {"instr_id": "7_1", "trajectory": traj("ABCDE")}]
    out = score_results(results, episodes, graphs.__getitem__, per_episode=True)
    assert out["per_episode"]["7_0"]["trajectory_length"] == pytest.approx(14.0)
    assert out["per_episode"]["7_0"]["spl"] == pytest.approx(8 / 14)
    # R2R references are shortest paths, so r4r=True changes nothing here
    assert score_results(results, episodes, graphs, r4r=True)["spl"] == pytest.approx(out["spl"])


def test_instr_id_as_int_matches(graphs):
    eps = [Episode(instr_id="12", path_id=12, scan="L", path=list("AB"), heading=0.0, instruction="x")]
    assert score_results([{"instr_id": 12, "trajectory": traj("AB")}], eps, graphs)["success_rate"] == 1.0


def test_unknown_missing_duplicate(graphs, episodes):
    ok = {"instr_id": "7_0", "trajectory": traj("ABCDE")}
    with pytest.raises(DataError, match="'9_0'.*matches no episode"):
        score_results([ok, {"instr_id": "7_1", "trajectory": traj("AB")}, {"instr_id": "9_0", "trajectory": traj("A")}],
                      episodes, graphs)
    with pytest.raises(DataError, match="no trajectory for instr_id '7_1'"):
        score_results([ok], episodes, graphs)
    assert score_results([ok], episodes, graphs, allow_missing=True)["episodes"] == 1
    with pytest.raises(DataError, match="'7_0' appears more than once"):
        score_results([ok, ok, {"instr_id": "7_1", "trajectory": traj("AB")}], episodes, graphs)


def test_wrong_start_and_jumps(graphs, episodes):
    second = {"instr_id": "7_1", "trajectory": traj("AB")}
    with pytest.raises(DataError, match=r"instr_id 7_0: trajectory starts at B but the episode starts at A"):
        score_results([{"instr_id": "7_0", "trajectory": traj("BCDE")}, second], episodes, graphs)
    with pytest.raises(DataError, match=r"instr_id 7_0: trajectory jumps from B to D"):
        score_results([{"instr_id": "7_0", "trajectory": traj("ABDE")}, second], episodes, graphs)
    with pytest.raises(DataError, match=r"instr_id 7_0: trajectory step 2 viewpoint Z is not in scan L"):
        score_results([{"instr_id": "7_0", "trajectory": traj("ABZ")}, second], episodes, graphs)
    # consecutive equal viewpoints are fine
    score_results([{"instr_id": "7_0", "trajectory": traj("AAABBB")}, second], episodes, graphs)


def test_unknown_scan(episodes):
    with pytest.raises(DataError, match="instr_id 7_0: no navigation graph for scan L"):
        score_results([{"instr_id": "7_0", "trajectory": traj("A")}, {"instr_id": "7_1", "trajectory": traj("A")}],
                      episodes, {})


def test_malformed_entries(graphs, episodes):
    with pytest.raises(DataError, match="entry 0 has no field 'instr_id'"):
        score_results([{"trajectory": traj("A")}], episodes, graphs)
    with pytest.raises(DataError, match=r"entry 1 \(instr_id '7_1'\) has no field 'trajectory'"):
        score_results([{"instr_id": "7_0", "trajectory": traj("A")}, {"instr_id": "7_1"}], episodes, graphs)
    with pytest.raises(DataError, match="'trajectory' is empty"):
        score_results([{"instr_id": "7_0", "trajectory": []}], episodes, graphs)
    with pytest.raises(DataError, match=r"trajectory step 1 must be \[viewpoint, heading, elevation\]"):
        score_results([{"instr_id": "7_0", "trajectory": [["A", 0, 0], "B"]}], episodes, graphs)
    with pytest.raises(DataError, match="step 0 has heading 'x'"):
        score_results([{"instr_id": "7_0", "trajectory": [["A", "x", 0]]}], episodes, graphs)
    with pytest.raises(DataError, match="expected a list of result entries"):
        score_results({"7_0": traj("A")}, episodes, graphs)


def test_load_results_file(tmp_path, graphs, episodes):
    good = tmp_path / "submit_val.json"
    good.write_text(json.dumps([{"instr_id": "7_0", "trajectory": traj("ABCDE")},
                                {"instr_id": "7_1", "trajectory": traj("ABCD")}]))
    assert len(load_results_file(good)) == 2
    assert score_results(good, episodes, graphs)["success_rate"] == 1.0
    assert score_results(str(good), episodes, graphs)["episodes"] == 2

    bad = tmp_path / "broken.json"
    bad.write_text('[{"instr_id": "7_0", "trajectory": [["A", 0, 0]]},\n {"instr_id": ')
    with pytest.raises(DataError, match=r"broken\.json: malformed JSON at line 2"):
        load_results_file(bad)
    missing = tmp_path / "missing_field.json"
    missing.write_text(json.dumps([{"instr_id": "7_0", "trajectory": traj("A")}, {"instr_id": "7_1"}]))
    with pytest.raises(DataError, match=r"missing_field\.json: entry 1 \(instr_id '7_1'\) has no field 'trajectory'"):
        load_results_file(missing)
    notlist = tmp_path / "obj.json"
    notlist.write_text("{}")
    with pytest.raises(DataError, match=r"obj\.json: expected a list"):
        load_results_file(notlist)
    with pytest.raises(DataError, match="results file not found"):
        load_results_file(tmp_path / "nope.json")
    # errors found while scoring a file name the file too
    with pytest.raises(DataError, match=r"submit_val\.json: no trajectory for instr_id '7_1'"):
        good.write_text(json.dumps([{"instr_id": "7_0", "trajectory": traj("ABCDE")}]))
        score_results(good, episodes, graphs)


# ------------------------------------------------------------------ every message by its exact text

def _raises(fn, msg):
    with pytest.raises(DataError) as e:
        fn()
    assert str(e.value) == msg


def test_parse_results_returns_ids_as_strings_and_viewpoints():
    from lana_explain.metrics.results import parse_results

    assert parse_results([{"instr_id": "7_0", "trajectory": [["A", 0, 0.5], ("B", 1.5, -0.25)]},
                          {"instr_id": 12, "trajectory": ([["C", 0.0, 0.0]])}]) == [("7_0", ["A", "B"]), ("12", ["C"])]
    assert parse_results(iter([{"instr_id": "x", "trajectory": (["A", 0, 0],)}])) == [("x", ["A"])]
    assert parse_results([]) == []


@pytest.mark.parametrize("results, msg", [
    ("abc", "results: expected a list of result entries, found a str"),
    (b"abc", "results: expected a list of result entries, found a bytes"),
    ({"7_0": []}, "results: expected a list of result entries, found a dict"),
    (5, "results: expected a list of result entries, found an int"),
    ([{"instr_id": "a", "trajectory": [["A", 0, 0]]}, ["x"]], "results: entry 1 is a list, expected an object"),
    ([{"trajectory": []}], "results: entry 0 has no field 'instr_id'"),
    ([{"instr_id": True, "trajectory": []}], "results: entry 0 field 'instr_id' is a bool, expected a string"),
    ([{"instr_id": 1.5, "trajectory": []}], "results: entry 0 field 'instr_id' is a float, expected a string"),
    ([{"instr_id": None}], "results: entry 0 field 'instr_id' is a NoneType, expected a string"),
    ([{"instr_id": 3}], "results: entry 0 (instr_id '3') has no field 'trajectory'"),
    ([{"instr_id": "a", "trajectory": {"A": 1}}], "results: entry 0 (instr_id 'a'): field 'trajectory' is a dict, "
                                                  "expected a list"),
    ([{"instr_id": "a", "trajectory": "AB"}], "results: entry 0 (instr_id 'a'): field 'trajectory' is a str, "
                                              "expected a list"),
    ([{"instr_id": "a", "trajectory": ()}], "results: entry 0 (instr_id 'a'): field 'trajectory' is empty (it must "
                                            "include the start viewpoint)"),
    ([{"instr_id": "a", "trajectory": [["A", 0, 0], "B"]}], "results: entry 0 (instr_id 'a'): trajectory step 1 must "
                                                            "be [viewpoint, heading, elevation], got 'B'"),
    ([{"instr_id": "a", "trajectory": [["A", 0]]}], "results: entry 0 (instr_id 'a'): trajectory step 0 must be "
                                                    "[viewpoint, heading, elevation], got ['A', 0]"),
    ([{"instr_id": "a", "trajectory": [["A", 0, 0, 0]]}], "results: entry 0 (instr_id 'a'): trajectory step 0 must be "
                                                          "[viewpoint, heading, elevation], got ['A', 0, 0, 0]"),
    ([{"instr_id": "a", "trajectory": [["", 0, 0]]}], "results: entry 0 (instr_id 'a'): trajectory step 0 has "
                                                      "viewpoint '', expected a non-empty string"),
    ([{"instr_id": "a", "trajectory": [[5, 0, 0]]}], "results: entry 0 (instr_id 'a'): trajectory step 0 has "
                                                     "viewpoint 5, expected a non-empty string"),
    ([{"instr_id": "a", "trajectory": [["A", "x", 0]]}], "results: entry 0 (instr_id 'a'): trajectory step 0 has "
                                                         "heading 'x', expected a number"),
    ([{"instr_id": "a", "trajectory": [["A", 0, True]]}], "results: entry 0 (instr_id 'a'): trajectory step 0 has "
                                                          "elevation True, expected a number"),
    ([{"instr_id": "a", "trajectory": [["A", 0, 0], ["B", float("nan"), 0]]}],
     "results: entry 0 (instr_id 'a'): trajectory step 1 has heading nan, expected a finite number"),
    ([{"instr_id": "a", "trajectory": [["A", 0, float("-inf")]]}],
     "results: entry 0 (instr_id 'a'): trajectory step 0 has elevation -inf, expected a finite number"),
])
def test_parse_results_messages(results, msg):
    from lana_explain.metrics.results import parse_results

    _raises(lambda: parse_results(results), msg)


def test_a_source_names_the_object_in_messages():
    from lana_explain.metrics.results import parse_results

    _raises(lambda: parse_results([{"trajectory": []}], source="sub.json"), "sub.json: entry 0 has no field 'instr_id'")


def test_load_results_file_returns_entries_with_string_ids(tmp_path):
    p = tmp_path / "r.json"
    p.write_text(json.dumps([{"instr_id": 12, "trajectory": traj("AB")}, {"instr_id": "7_0", "trajectory": traj("A")}]))
    assert load_results_file(p) == [{"instr_id": "12", "trajectory": traj("AB")},
                                    {"instr_id": "7_0", "trajectory": traj("A")}]
    p.write_text(json.dumps([{"instr_id": 12}]))
    _raises(lambda: load_results_file(str(p)), f"{p}: entry 0 (instr_id '12') has no field 'trajectory'")


def test_score_results_messages(graphs, episodes):
    ok = [{"instr_id": "7_0", "trajectory": traj("AB")}, {"instr_id": "7_1", "trajectory": traj("AB")}]
    _raises(lambda: score_results(ok, {"7_0": episodes[0]}, graphs),
            "episodes must be a list of Episode objects, got a dict")
    _raises(lambda: score_results(ok, "7_0", graphs), "episodes must be a list of Episode objects, got a str")
    _raises(lambda: score_results(ok, 7, graphs), "episodes must be a list of Episode objects, got a int")
    _raises(lambda: score_results(ok, [episodes[0], {"instr_id": "7_1"}], graphs),
            "episodes must be Episode objects, got a dict")
    _raises(lambda: score_results(ok, episodes + episodes[:1] + episodes + [episodes[0]], graphs),
            "episodes list instr_id '7_0', '7_1' more than once")
    _raises(lambda: score_results(ok + ok[1:] + ok[1:], episodes, graphs),
            "results: instr_id '7_1' appears more than once")
    many = [{"instr_id": f"9_{k}", "trajectory": traj("A")} for k in range(7)]
    _raises(lambda: score_results(ok + many, episodes, graphs),
            "results: instr_id '9_0', '9_1', '9_2', '9_3', '9_4' and 2 more matches no episode")
    _raises(lambda: score_results(ok + many[:5], episodes, graphs),
            "results: instr_id '9_0', '9_1', '9_2', '9_3', '9_4' matches no episode")
    eps = [Episode(instr_id=f"8_{k}", path_id=8, scan="L", path=list("AB"), heading=0.0, instruction="x")
           for k in range(6)]
    _raises(lambda: score_results(ok, episodes + eps, graphs),
            "results: no trajectory for instr_id '8_0', '8_1', '8_2', '8_3', '8_4' and 1 more "
            "(6 of 8 episodes have no trajectory)")
    _raises(lambda: score_results([], episodes, graphs, allow_missing=True), "results: no trajectories to score")
    _raises(lambda: score_results(ok, episodes, 5),
            "graph_for_scan must be a callable scan -> NavGraph or a mapping scan -> NavGraph, got a int")
    _raises(lambda: score_results([{"instr_id": "7_0", "trajectory": traj("BC")}, ok[1]], episodes, graphs),
            "instr_id 7_0: trajectory starts at B but the episode starts at A (scan L); results trajectories must "
            "include the start viewpoint")
    _raises(lambda: score_results([{"instr_id": "7_0", "trajectory": traj("AZ")}, ok[1]], episodes, graphs),
            "instr_id 7_0: trajectory step 1 viewpoint Z is not in scan L")
    _raises(lambda: score_results([{"instr_id": "7_0", "trajectory": traj("ABBDE")}, ok[1]], episodes, graphs),
            "instr_id 7_0: trajectory jumps from B to D (steps 2->3), which are not navigable neighbours in scan L")
    bad_ref = [Episode(instr_id="7_0", path_id=7, scan="L", path=list("ABZ"), heading=0.0, instruction="x")]
    _raises(lambda: score_results(ok[:1], bad_ref, graphs),
            "instr_id 7_0: reference path viewpoint Z (step 2) is not in scan L")


def test_a_graph_lookup_that_fails_names_the_scan(episodes, graphs):
    from lana_explain.errors import ConfigError

    ok = [{"instr_id": "7_0", "trajectory": traj("AB")}, {"instr_id": "7_1", "trajectory": traj("AB")}]

    def raising(exc):
        def get(scan):
            raise exc
        return get

    _raises(lambda: score_results(ok, episodes, {}), "instr_id 7_0: no navigation graph for scan L")
    _raises(lambda: score_results(ok, episodes, raising(KeyError("L"))), "instr_id 7_0: no navigation graph for scan L")
    _raises(lambda: score_results(ok, episodes, raising(ConfigError("no such house"))),
            "instr_id 7_0: no navigation graph for scan L: no such house")
    _raises(lambda: score_results(ok, episodes, raising(ValueError("boom"))),
            "instr_id 7_0: no navigation graph for scan L (ValueError: boom)")
    with pytest.raises(DataError) as e:
        score_results(ok, episodes, raising(ValueError("boom")))
    assert isinstance(e.value.__cause__, ValueError)
    _raises(lambda: score_results(ok, episodes, {"L": "a graph"}),
            "instr_id 7_0: the graph given for scan L is a str, not a NavGraph")

    class NoDistance:
        def has_viewpoint(self, v):
            return True

        def has_edge(self, a, b):
            return True

        distance = None

    _raises(lambda: score_results(ok, episodes, {"L": NoDistance()}),
            "instr_id 7_0: the graph given for scan L is a NoDistance, not a NavGraph")
    # the lookup runs once per scan
    calls = []
    out = score_results(ok, episodes, lambda s: calls.append(s) or graphs[s], per_episode=True)
    assert calls == ["L"] and sorted(out["per_episode"]) == ["7_0", "7_1"]


def test_r4r_collapse_repeats_and_per_episode_reach_the_metrics(graphs):
    from lana_explain.metrics.navigation import navigation_metrics

    # a reference A B F B C that is not a shortest path: length 2 + 1.5 + 1.5 + 2 = 7, shortest A-C 4
    eps = [Episode(instr_id="1", path_id=1, scan="L", path=list("ABFBC"), heading=0.0, instruction="x")]
    res = [{"instr_id": "1", "trajectory": traj("ABFBC")}]          # success, length 7
    assert score_results(res, eps, graphs)["spl"] == pytest.approx(1.0)          # 7 / max(7, 7)
    assert score_results(res, eps, graphs, r4r=True)["spl"] == pytest.approx(4 / 7)
    # repeats at the off-reference viewpoint F: nDTW lower without collapsing
    eps = [Episode(instr_id="2", path_id=2, scan="L", path=list("ABC"), heading=0.0, instruction="x")]
    res = [{"instr_id": "2", "trajectory": traj("ABFFFBC")}]
    plain = score_results(res, eps, graphs, per_episode=True)
    collapsed = score_results(res, eps, graphs, per_episode=True, collapse_repeats=True)
    want = navigation_metrics(list("ABFFFBC"), list("ABC"), graphs["L"], collapse_repeats=True).to_dict()
    assert collapsed["per_episode"] == {"2": want} and collapsed["ndtw"] == pytest.approx(want["ndtw"])
    assert plain["ndtw"] < collapsed["ndtw"]
    assert "per_episode" not in score_results(res, eps, graphs)


def test_a_jump_on_the_last_hop_and_messages_through_score_results(graphs, episodes):
    second = {"instr_id": "7_1", "trajectory": traj("AB")}
    _raises(lambda: score_results([{"instr_id": "7_0", "trajectory": traj("ABD")}, second], episodes, graphs),
            "instr_id 7_0: trajectory jumps from B to D (steps 1->2), which are not navigable neighbours in scan L")
    # an in-memory list is named "results" in the parser's messages too
    _raises(lambda: score_results([{"trajectory": traj("A")}], episodes, graphs),
            "results: entry 0 has no field 'instr_id'")


def test_load_results_file_refuses_a_non_path():
    _raises(lambda: load_results_file(None), "results file: expected a file path (str or os.PathLike), got NoneType None")
    _raises(lambda: load_results_file(b"r.json"), "results file: expected a file path (str or os.PathLike), got bytes "
                                                  "b'r.json'")
