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
