"""`lana-explain world / map / demo` on both worlds, through the console entry point."""
from __future__ import annotations

import json

import pytest

from lana_explain.cli import main

KEYS = ["scans", "viewpoints", "edges", "mean_degree", "episodes", "instructions", "mean_path_length_m",
        "mean_path_viewpoints"]
LANGUAGE_KEYS = ["vocabulary", "top30_trigram_share", "sentences_seen_in_train", "share_ordinal",
                 "share_first_last", "share_counting", "share_until", "share_relative_side",
                 "share_attribute_landmark"]


def test_world_json_r2r(r2r_dir, capsys):
    assert main(["world", "--world", f"r2r:{r2r_dir}", "--split", "val_unseen", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert list(out) == KEYS + LANGUAGE_KEYS
    assert out["scans"] == 11 and out["episodes"] == 783 and out["instructions"] == 2349
    assert out["mean_path_viewpoints"] == pytest.approx(5.97, abs=0.005)
    assert out["mean_path_length_m"] == pytest.approx(9.50, abs=0.005)
    assert out["sentences_seen_in_train"] == pytest.approx(0.192, abs=0.001)   # the R2R number


def test_world_json_toy(capsys):
    assert main(["world", "--world", "toy", "--split", "val_unseen", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert list(out) == KEYS + LANGUAGE_KEYS
    assert out["scans"] == 10 and out["instructions"] == 3 * out["episodes"]
    # in R2R's range
    assert 3.0 <= out["mean_degree"] <= 5.0 and 5.0 <= out["mean_path_viewpoints"] <= 7.0
    assert 7.0 <= out["mean_path_length_m"] <= 14.0


def test_map_writes_png(tmp_path, capsys):
    from lana_explain.world import load_world

    ep = load_world("toy").episodes("val_unseen")[0]
    out = tmp_path / "m.png"
    assert main(["map", "--world", "toy", "--scan", ep.scan, "--episode", ep.instr_id, "--out", str(out)]) == 0
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and out.stat().st_size > 20_000


def test_errors_are_one_line_and_named(tmp_path, capsys):
    assert main(["map", "--world", "toy", "--scan", "nohouse", "--out", str(tmp_path / "x.png")]) == 2
    err = capsys.readouterr().err
    assert "unknown scan 'nohouse'" in err and "Traceback" not in err
    assert not (tmp_path / "x.png").exists()
    assert main(["world", "--world", "r2r:/does/not/exist", "--split", "val_unseen"]) == 2
    assert "/does/not/exist: R2R directory not found" in capsys.readouterr().err
    assert main(["world", "--world", "mars"]) == 2
    assert "unknown world 'mars'" in capsys.readouterr().err
