"""Every notebook in notebooks/ runs top to bottom on a fresh kernel (nbclient), and its outputs are checked:
figures produced (image/png), widget models created (widget-view outputs whose models are in the saved
widget state), and the numbers of the summary line each notebook prints as its last output.

The notebooks run from a copy in tmp_path (cwd = the copy's notebooks/), so nothing is written into the
repository; the kernel is this interpreter, through a kernelspec installed into a temporary JUPYTER_PATH.
"""
from __future__ import annotations

import json
import math
import shutil
import sys
import time
from pathlib import Path

import nbformat
import pytest

from conftest import REPO, SHARED_R2R

NOTEBOOKS = REPO / "notebooks"
EXPECTED = ["01_quickstart", "02_attention_and_attribution", "03_failure_modes", "04_mt_vs_st",
            "05_paper_figures", "06_bring_your_own_r2r", "07_teaching_vln", "08_diagnostics"]
WIDGET_VIEW = "application/vnd.jupyter.widget-view+json"
WIDGET_STATE = "application/vnd.jupyter.widget-state+json"
CELL_TIMEOUT = 600


# ---------------------------------------------------------------------------- committed state
def test_the_notebooks_are_the_eight_of_the_plan():
    assert sorted(p.stem for p in NOTEBOOKS.glob("*.ipynb")) == EXPECTED


@pytest.mark.parametrize("name", EXPECTED)
def test_committed_notebooks_carry_no_outputs(name):
    nb = nbformat.read(NOTEBOOKS / f"{name}.ipynb", as_version=4)
    nbformat.validate(nb)
    assert nb.cells[0].cell_type == "markdown" and nb.cells[0].source.startswith("# ")
    for i, cell in enumerate(nb.cells):
        if cell.cell_type == "code":
            assert cell.outputs == [] and cell.execution_count is None, f"{name} cell {i} carries outputs"
            assert cell.source.strip(), f"{name} cell {i} is empty"
    assert WIDGET_STATE not in nb.metadata.get("widgets", {}), f"{name} carries saved widget state"


# ---------------------------------------------------------------------------- running them
def install_kernel(prefix: Path) -> Path:
    """A `python3` kernelspec for this interpreter under `prefix`; returns the directory to put first on
    JUPYTER_PATH (so no other `python3` kernelspec on the machine is used)."""
    from ipykernel.kernelspec import install

    install(kernel_name="python3", display_name="Python 3 (lana_explain tests)", prefix=str(prefix))
    spec = json.loads((prefix / "share" / "jupyter" / "kernels" / "python3" / "kernel.json").read_text())
    assert spec["argv"][0] == sys.executable
    return prefix / "share" / "jupyter"


@pytest.fixture(scope="module")
def kernel_path(tmp_path_factory):
    return install_kernel(tmp_path_factory.mktemp("kernel"))


class Run:
    """An executed notebook: its outputs by kind and the summary line it printed."""

    def __init__(self, nb, seconds: float) -> None:
        self.nb, self.seconds = nb, seconds
        self.outputs = [o for c in nb.cells if c.cell_type == "code" for o in c.outputs]
        self.errors = [o for o in self.outputs if o.output_type == "error"]
        self.state = nb.metadata.get("widgets", {}).get(WIDGET_STATE, {}).get("state", {})
        lines = [line for o in self.outputs if o.output_type == "stream" and o.name == "stdout"
                 for line in o.text.splitlines() if line.startswith('{"notebook"')]
        self.summary = json.loads(lines[-1]) if lines else None

    def data(self, mime: str) -> list:
        return [o.data[mime] for o in self.outputs if o.output_type in ("display_data", "execute_result")
                and mime in o.data]

    def pngs(self) -> list[bytes]:
        import base64

        return [base64.b64decode(d) for d in self.data("image/png")]

    def widget_models(self) -> list[dict]:
        """The state of each widget shown as an output (its model must be in the saved state)."""
        models = []
        for view in self.data(WIDGET_VIEW):
            model_id = view["model_id"]
            assert model_id in self.state, f"widget output {model_id} has no model in the saved widget state"
            models.append(self.state[model_id])
        return models

    def descendants(self, model: dict) -> list[dict]:
        """Every model below `model` (children, recursively)."""
        out, todo = [], [model]
        while todo:
            m = todo.pop()
            for ref in m["state"].get("children", []):
                child = self.state[ref.removeprefix("IPY_MODEL_")]
                out.append(child)
                todo.append(child)
        return out

    def images_with_data(self, model: dict) -> int:
        """Image models below `model` whose PNG value is non-empty (saved as a buffer)."""
        n = 0
        for m in self.descendants(model):
            if m["model_name"] == "ImageModel":
                n += any(b.get("path") == ["value"] and b.get("data") for b in m.get("buffers", []))
        return n


def execute(name: str, tmp_path: Path, kernel_path: Path, monkeypatch, **env) -> Run:
    from nbclient import NotebookClient

    work = tmp_path / "notebooks"
    shutil.copytree(NOTEBOOKS, work)
    monkeypatch.setenv("JUPYTER_PATH", str(kernel_path))
    monkeypatch.setenv("MPLBACKEND", "module://matplotlib_inline.backend_inline")
    (tmp_path / "tmp").mkdir()
    monkeypatch.setenv("TMPDIR", str(tmp_path / "tmp"))      # the notebooks' temporary files stay in tmp_path
    for k, v in env.items():
        monkeypatch.setenv(k, str(v))
    nb = nbformat.read(work / f"{name}.ipynb", as_version=4)
    client = NotebookClient(nb, timeout=CELL_TIMEOUT, kernel_name="python3", allow_errors=False,
                            store_widget_state=True, resources={"metadata": {"path": str(work)}})
    before = _snapshot(NOTEBOOKS)
    t0 = time.time()
    client.execute()
    run = Run(nb, time.time() - t0)
    print(f"{name}: {run.seconds:.1f} s")
    assert not run.errors
    assert run.summary is not None and run.summary["notebook"] == name, "no summary line printed"
    assert _snapshot(NOTEBOOKS) == before, "a notebook wrote into the repository's notebooks/"
    return run


def _snapshot(folder: Path) -> dict[str, int]:
    return {str(p.relative_to(folder)): p.stat().st_mtime_ns for p in folder.rglob("*") if p.is_file()}


def finite(x) -> bool:
    return isinstance(x, (int, float)) and math.isfinite(x)


# ---------------------------------------------------------------------------- each notebook
def test_01_quickstart(tmp_path, kernel_path, monkeypatch):
    run = execute("01_quickstart", tmp_path, kernel_path, monkeypatch)
    s = run.summary
    assert 1 <= s["steps"] <= 16 and finite(s["nav_error"]) and s["nav_error"] >= 0
    assert s["reports"] == s["steps"]                       # a report at every step
    assert any(o.output_type == "stream" and "map changed: True | report changed: True" in o.text
               for o in run.outputs)
    assert run.pngs() and all(p.startswith(b"\x89PNG") for p in run.pngs())
    explorers = [m for m in run.widget_models() if m["model_name"] == "VBoxModel"]
    assert explorers, "the StepExplorer was not shown"
    names = {m["model_name"] for m in run.descendants(explorers[0])}
    assert {"IntSliderModel", "PlayModel", "ImageModel", "HTMLModel", "DropdownModel"} <= names
    assert run.images_with_data(explorers[0]) >= 3          # map, candidates, instruction, ...
    assert len(explorers) == 2                               # explore("st-follower", episode) too
    headers = [m["state"]["value"] for m in run.descendants(explorers[1]) if m["model_name"] == "HTMLModel"]
    assert any("LANA_st-follower" in h for h in headers)
    slider = next(m for m in run.descendants(explorers[0]) if m["model_name"] == "IntSliderModel")
    assert slider["state"]["max"] == s["steps"] - 1
    page = Path(s["page_3d"])
    from lana_explain.viz.scene3d import external_scripts

    html = page.read_text()
    assert "meshcat" in html.lower() and external_scripts(html) == []    # viewer inlined, nothing fetched


def test_02_attention_and_attribution(tmp_path, kernel_path, monkeypatch):
    run = execute("02_attention_and_attribution", tmp_path, kernel_path, monkeypatch)
    s = run.summary
    assert {"integrated_gradients", "saliency", "occlusion"} <= set(s["methods"])
    assert {"instruction", "views"} <= set(s["attention_views"])
    assert s["word_attributions"] == len(s["methods_run"]) >= 3
    assert s["views_scores"] == 36 and s["route_scores"] >= 1
    assert {o: o for o in ("logit", "prob", "contrast:runner_up")}.items() <= s["targets"].items()   # each target
    table = s["faithfulness"]
    assert {"attention", "integrated_gradients", "random"} <= set(table)
    for m, row in table.items():
        assert 0.0 <= row["aligned_mass"] <= 1.0 and 0.0 <= row["pointing_game"] <= 1.0, m
        assert finite(row["aopc"]) and -1.0 <= row["aopc"] <= 1.0, m
        assert row["steps"] == s["faithfulness_steps"] > 0
    assert table["integrated_gradients"]["aopc"] > table["random"]["aopc"]     # better than chance
    views = s["views_faithfulness"]                                             # over the 36 views
    assert views["integrated_gradients"]["aopc"] > views["random"]["aopc"] and views["random"]["aligned_mass"] is None
    reports = s["reports"]                  # beside it: how true the reports of the same episodes are
    assert reports["reports"] > 0 and reports["scans"] == 3 and reports["guard"] is False
    assert 0.0 <= reports["true_rate"] <= 1.0 and 0 < reports["full_bleu_4"] < 1
    own = reports["own"]
    assert sum(sum(v.values()) for v in own["by_kind"].values()) == round(own["claims_per_report"] * own["reports"])
    assert len(run.pngs()) >= 6


def test_03_failure_modes(tmp_path, kernel_path, monkeypatch):
    run = execute("03_failure_modes", tmp_path, kernel_path, monkeypatch)
    s = run.summary
    assert s["episodes"] == s["records"] >= 8
    assert 0.0 <= s["success_rate"] <= 1.0 and s["scans"] == 10          # drawn across the 10 houses
    hist = s["failure_modes"]
    assert hist["success"] == round(s["success_rate"] * s["episodes"])
    assert all(0 <= v <= s["episodes"] for v in hist.values())
    assert s["filtered"] == hist[s["filter_tag"]]            # the browser's filter agrees with the histogram
    assert Path(s["batch_dir"]).resolve().is_relative_to((tmp_path / "tmp").resolve())   # a temporary directory
    models = run.widget_models()
    assert any(m["model_name"] == "VBoxModel" and run.images_with_data(m) >= 2 for m in models)
    assert run.pngs()


def test_04_mt_vs_st(tmp_path, kernel_path, monkeypatch):
    run = execute("04_mt_vs_st", tmp_path, kernel_path, monkeypatch)
    s = run.summary
    assert set(s["agents"]) == {"LANA_mt", "LANA_st"}
    d = s["divergence_step"]
    assert d is None or 0 <= d < s["steps_max"]
    table = s["table"]
    for name in s["agents"]:
        assert 0.0 <= table[name]["success_rate"] <= 1.0 and table[name]["episodes"] == s["split_episodes"]
    assert 0.0 <= s["agreement"] <= 1.0
    from lana_explain.agent import load_agent
    from lana_explain.agent.evaluate import evaluate_follow
    from lana_explain.world import load_world

    from lana_explain.data.selection import sample_episodes

    world = load_world("toy")
    episodes = sample_episodes(world.episodes("val_unseen"), s["split_episodes"], seed=0)
    for name, follower in (("LANA_mt", "mt"), ("LANA_st", "st-follower")):   # the notebook's numbers are right
        nav, _ = evaluate_follow(load_agent(follower), world, episodes)
        assert table[name]["success_rate"] == pytest.approx(nav["success_rate"]), name
        assert table[name]["nav_error"] == pytest.approx(nav["nav_error"]), name
    assert any(m["model_name"] == "VBoxModel" and run.images_with_data(m) >= 3 for m in run.widget_models())
    assert len(run.pngs()) >= 3                       # tags, the paired intervals, the mt-vs-st map
    p = s["paired"]                                   # the paired statistics of the same slice
    sr = p["metrics"]["success_rate"]
    assert sr["diff"] == pytest.approx(table["LANA_mt"]["success_rate"] - table["LANA_st"]["success_rate"])
    assert sr["ci"][0] <= sr["diff"] <= sr["ci"][1] and p["episodes"] == s["split_episodes"] == 24
    assert any("only 24 episodes" in c for c in p["caveats"]) and "only 24 episodes" in s["widget_split"]
    assert f"exact p = {p['mcnemar']['p_value']:.3g}" in s["widget_split"]


def test_05_paper_figures(tmp_path, kernel_path, monkeypatch):
    from lana_explain.paper_figures import FIGURES

    run = execute("05_paper_figures", tmp_path, kernel_path, monkeypatch,
                  LANA_FIGURES_BATCH=8, LANA_FIGURES_FAITH=2)
    s = run.summary
    out = Path(s["out_dir"])
    assert out.resolve().is_relative_to((tmp_path / "tmp").resolve())      # a new temporary folder by default
    manifest = json.loads((out / "manifest.json").read_text())
    assert set(manifest["figures"]) == set(FIGURES) == set(s["figures"])
    for stem, entry in manifest["figures"].items():
        assert sorted(entry["files"]) == sorted(f"{stem}.{x}" for x in ("pdf", "png", "svg"))
        for f in entry["files"]:
            assert (out / f).stat().st_size > 1000, f
    assert manifest["batch_episodes"] == 8 and manifest["faithfulness_episodes"] == 2
    committed = {p.name for p in (REPO / "figures").iterdir()}
    assert "toy_house_map.png" in committed and committed <= set(s["files"])   # every file in figures/
    assert len(run.pngs()) >= 3


def test_06_bring_your_own_r2r(tmp_path, kernel_path, monkeypatch, r2r_dir):
    run = execute("06_bring_your_own_r2r", tmp_path, kernel_path, monkeypatch, LANA_R2R_DIR=r2r_dir)
    s = run.summary
    assert s["scans"] == 90
    ref, pert = s["reference_scores"], s["perturbed_scores"]
    assert ref["success_rate"] == 1.0 and ref["nav_error"] == 0.0 and abs(ref["ndtw"] - 1.0) < 1e-9
    assert ref["episodes"] == pert["episodes"] == s["results"]
    assert pert["success_rate"] < 1.0 and pert["nav_error"] > 0.0 and pert["ndtw"] < 1.0
    hist = s["tag_histogram"]
    assert hist["success"] == round(pert["success_rate"] * pert["episodes"])
    # the perturbed copy is built in four equal parts: unchanged, halfway stop, past the goal, first move to the
    # neighbour farthest from the goal; that move is a wrong turn where it costs over 1 m of progress
    # (|uv| + d(v, g) - d(u, g), computed here), else the episode is a stop on a shortest way
    from lana_explain.world import r2r_world

    world = r2r_world(r2r_dir)
    costly = 0
    for e in world.episodes("val_unseen")[: s["results"]][2::4]:
        g, goal, u = world.graph(e.scan), e.path[-1], e.path[0]
        v = max(g.neighbors(u), key=lambda x: (g.distance(x, goal), x))
        costly += g.edge_length(u, v) + g.distance(v, goal) - g.distance(u, goal) > 1.0
    quarter = s["results"] // 4
    assert hist["success"] == hist["overshoot"] == quarter and 0 < costly <= quarter
    assert hist["wrong_turn"] == costly and hist["early_stop"] == quarter + (quarter - costly)
    assert s["synthetic_features"] is True and s["feature_dim"] == 512
    # flagged, never presented like any other result: synthetic features, and an agent of another world
    assert any("synthetic" in w for w in s["warnings"]) and any("trained on world toy" in w for w in s["warnings"])
    assert s["room_claim_verdicts"] in ([], ["unverifiable"])          # no region labels: rooms are never "true"
    explorer = next(m for m in run.widget_models() if m["model_name"] == "VBoxModel")
    assert any("read with care" in m["state"].get("value", "") for m in run.descendants(explorer)
               if m["model_name"] == "HTMLModel")                     # the warning shows in the widget
    assert 1 <= s["explained_steps"] <= 16
    assert s["explained_scan"] in s["feature_scans"]
    assert len(run.pngs()) >= 2


def test_07_teaching_vln(tmp_path, kernel_path, monkeypatch):
    run = execute("07_teaching_vln", tmp_path, kernel_path, monkeypatch)
    s = run.summary
    assert s["views"] == 36 and s["feature_shape"][0] == 36
    assert s["candidates"] >= 1
    assert abs(s["prob_sum"] - 1.0) < 1e-4                  # candidates + STOP are one distribution
    assert 0.0 <= s["stop_prob_first"] <= 1.0 and 0.0 <= s["stop_prob_last"] <= 1.0
    assert s["stop_prob_last"] > s["stop_prob_first"]        # the agent grows sure it has arrived
    assert s["reports"] >= 1 and s["words_last_report"] >= 3
    assert len(run.pngs()) >= 3
    assert s["playground_steps"] >= 1                        # Follow made a live explorer with a step
    assert s["claims"] >= s["reports"]                       # every report's claims checked
    assert f"walk out of the {s['start_room']}" in s["preset"]   # the preset names the room it starts in
    playground = [m for m in run.widget_models() if m["model_name"] == "VBoxModel"]
    assert playground and run.images_with_data(playground[-1]) >= 1    # ... whose map is in the widget


def test_08_diagnostics(tmp_path, kernel_path, monkeypatch):
    out = tmp_path / "diag"
    run = execute("08_diagnostics", tmp_path, kernel_path, monkeypatch, LANA_DIAGNOSTICS_DIR=out)
    s = run.summary
    assert s["episodes"] == 8 and s["agents"] == ["LANA_mt", "LANA_st"]
    assert s["sections"] == ["token_ablations", "skill_probes", "skill_success", "cycle_consistency"]
    assert len(run.pngs()) >= 4                                   # one figure per section
    data = json.loads((out / "diagnostics.json").read_text())
    assert s["probes"] == data["skill_probes"]["LANA_mt"]["probes"] > 0
    assert {k: round(v, 6) for k, v in s["unmasked_sr"].items()} == \
        {n: round(r["unmasked"]["success_rate"], 6) for n, r in data["token_ablations"].items()}
    listed = [p for p in data["skill_probes"]["LANA_mt"]["list"] if p["instr_id"] == s["probe"]["instr_id"]
              and p["cut"] == s["probe"]["cut"] and p["skill"] == s["probe"]["skill"]]
    assert len(listed) == 1                                       # the probe opened is one of the listed ones
    assert s["probe_steps"] >= 1 and len(run.widget_models()) >= 1
    assert {f"diagnostics_{sec}.{ext}" for sec in s["sections"] for ext in ("pdf", "svg", "png")} <= set(s["files"])
