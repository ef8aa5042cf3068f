"""`lana-explain figures` (the paper-figure set) and the demo's step strip and 3D page, through the CLI."""
from __future__ import annotations

import json

from lana_explain.cli import main
from lana_explain.paper_figures import FIGURES
from lana_explain.viz.scene3d import external_scripts


def test_figures_writes_every_figure_in_three_formats_and_a_manifest(tmp_path, capsys):
    out = tmp_path / "figs"
    assert main(["figures", "--out", str(out), "--batch", "3", "--faith", "1"]) == 0
    manifest = json.loads((out / "manifest.json").read_text())
    assert set(manifest["figures"]) <= set(FIGURES)
    assert {"step_strip", "map_trajectory", "step_panel", "attention_matrix", "attribution", "mt_vs_st",
            "failure_histogram", "faithfulness"} <= set(manifest["figures"])
    for stem, entry in manifest["figures"].items():
        assert entry["files"] == [f"{stem}.pdf", f"{stem}.svg", f"{stem}.png"]
        for name in entry["files"]:
            assert (out / name).stat().st_size > 1000
    assert (out / "step_strip.pdf").read_bytes().startswith(b"%PDF")
    assert manifest["faithfulness"]["random"]["steps"] >= 1
    assert manifest["main_episode"] in (out / "mt_vs_st.svg").read_text()
    assert "wrote" in capsys.readouterr().out
    assert main(["figures", "--out", str(out / "manifest.json")]) == 2          # a file, not a directory


def test_demo_writes_the_step_strip_and_a_standalone_3d_page(tmp_path, capsys):
    assert main(["demo", "--out", str(tmp_path)]) == 0
    (strip,) = tmp_path.glob("demo_*_strip.png")
    (page,) = tmp_path.glob("demo_*_3d.html")
    assert strip.read_bytes().startswith(b"\x89PNG")
    html = page.read_text()
    assert "MeshCat.Viewer" in html and external_scripts(html) == []
    assert "3D scene" in capsys.readouterr().out
