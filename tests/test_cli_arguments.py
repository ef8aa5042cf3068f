"""Bad command-line values are refused by name before any work, and outputs land where they say."""
from __future__ import annotations

import os

import pytest

from lana_explain.cli import main


@pytest.mark.parametrize("argv, needle", [
    (["evaluate", "--agent", "mt", "--limit", "-1"], "--limit: -1 is outside 1..any"),
    (["evaluate", "--agent", "mt", "--limit", "0"], "--limit: 0 is outside 1..any"),
    (["evaluate", "--agent", "mt", "--beam", "0"], "--beam: 0 is outside 1..50"),
    (["train", "--recipe", "mt", "--steps", "0"], "--steps: 0 is outside 1..any"),
    (["train", "--recipe", "mt", "--prefix-share", "1.5"], "--prefix-share: 1.5 is outside 0..1"),
    (["train", "--recipe", "mt", "--augment-paths", "1000"], "--augment-paths: 1000 is outside 0..999"),
    (["map", "--scan", "toyhouse000", "--out", "x.png", "--dpi", "0"], "--dpi: 0 is outside 10..1200"),
    (["map", "--scan", "toyhouse000", "--out", "x.png", "--dpi", "100000"], "--dpi: 100000 is outside 10..1200"),
    (["demo", "--index", "-3"], "--index: -3 is outside 0..any"),
    (["explain", "--out", "d", "--batch-size", "abc"], "--batch-size: 'abc' is not an integer"),
    (["faithfulness", "--k", "0"], "--k: 0 is outside 1..500"),
])
def test_out_of_range_values_are_refused_by_argparse(argv, needle, capsys):
    with pytest.raises(SystemExit) as exc:
        main(argv)
    assert exc.value.code == 2 and needle in capsys.readouterr().err


def test_features_on_a_toy_world_are_refused(capsys):
    assert main(["world", "--world", "toy", "--features", "f.h5"]) == 2
    assert "applies to r2r:DIR worlds only" in capsys.readouterr().err


def test_augmented_paths_on_an_r2r_world_are_refused_before_any_work(capsys, tmp_path):
    out = tmp_path / "never-written"
    assert main(["train", "--world", "r2r:somewhere", "--augment-paths", "5", "--out", str(out)]) == 2
    assert "--augment-paths 5: generated training paths exist for toy worlds only" in capsys.readouterr().err
    assert not out.exists()


def test_map_into_a_directory_is_refused_and_a_file_is_written_atomically(tmp_path, capsys):
    assert main(["map", "--scan", "toyhouse000", "--out", str(tmp_path)]) == 2
    assert "names a directory" in capsys.readouterr().err
    out = tmp_path / "m.png"
    out.write_bytes(b"old")
    os.umask(0o022)
    assert main(["map", "--scan", "toyhouse000", "--out", str(out)]) == 0
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and oct(out.stat().st_mode & 0o777) == "0o644"
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".")]        # no temporary left behind


def test_table_readme_missing_is_refused_before_the_work(tmp_path, capsys):
    assert main(["table", "--readme", str(tmp_path / "nope.md")]) == 2
    assert "README not found" in capsys.readouterr().err



def test_a_speaker_is_not_scored_on_following(capsys):
    assert main(["evaluate", "--agent", "st-speaker", "--task", "follow", "--limit", "2"]) == 2
    assert "trained for describe, not to follow" in capsys.readouterr().err
    from lana_explain.agent import load_agent
    from lana_explain.agent.evaluate import evaluate_agent
    from lana_explain.world import load_world

    out = evaluate_agent(load_agent("st-speaker"), load_world("toy"), "val_unseen", limit=2)   # task "both"
    assert out["success_rate"] is None and out["bleu_4"] is not None


@pytest.mark.outcome("warned")
def test_a_local_directory_named_like_a_shipped_agent_is_named_in_a_warning(tmp_path, monkeypatch):
    from lana_explain.agent import load_agent

    (tmp_path / "mt").mkdir()
    monkeypatch.chdir(tmp_path)
    with pytest.warns(UserWarning, match="pass ./mt to load it"):
        agent = load_agent("mt")
    assert agent.name == "LANA_mt"


@pytest.mark.parametrize("argv", [["evaluate", "--agent", "mt", "--limit", "1"], ["bench", "--quick"],
                                  ["explain", "--out", "never-written", "--limit", "1"],
                                  ["train", "--recipe", "mt", "--steps", "1", "--out", "never-written"]])
@pytest.mark.parametrize("device, needle", [("tpu", "expected cpu, cuda or cuda:N"),
                                            ("cuda:x", "expected cpu, cuda or cuda:N")]
                         + ([("cuda", "CUDA is not available to this torch")]
                            if not __import__("torch").cuda.is_available() else []))
def test_a_device_that_cannot_run_is_refused_before_any_work(argv, device, needle, capsys, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    assert main([*argv, "--device", device]) == 2
    err = capsys.readouterr().err
    assert "--device: device " in err and device in err and needle in err
    assert not (tmp_path / "never-written").exists()


@pytest.mark.outcome("accepted")
def test_device_cpu_runs_and_moves_the_agent(capsys):
    import json

    from lana_explain.agent import load_agent

    assert main(["evaluate", "--agent", "mt", "--limit", "2", "--task", "follow", "--device", "cpu", "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["episodes"] == 2
    agent = load_agent("mt").to("cpu")
    assert str(agent.device) == "cpu"


def test_a_bad_stage_is_named_before_any_work(capsys, tmp_path):
    out = tmp_path / "never-written"
    assert main(["train", "--stage", "pretrain:600:4:1", "--stage", "finetune:many:1:4", "--out", str(out)]) == 2
    assert "stage 'finetune:many:1:4': steps must be an integer (got 'many')" in capsys.readouterr().err
    assert not out.exists()


def test_an_unreachable_scheduler_is_said_before_any_loading(monkeypatch, capsys):
    """--scheduler is reached first (within cli.SCHEDULER_TIMEOUT seconds), before the world or the agents load."""
    import lana_explain.cli as cli
    import lana_explain.world as world_module
    from lana_explain.cli import main

    monkeypatch.setattr(cli, "SCHEDULER_TIMEOUT", 2)
    monkeypatch.setattr(world_module, "load_world", lambda *a, **k: (_ for _ in ()).throw(AssertionError("loaded")))
    code = main(["explain", "--limit", "1", "--out", "/tmp/never-written", "--scheduler", "tcp://127.0.0.1:9"])
    err = capsys.readouterr().err
    assert code == 2 and "--scheduler 'tcp://127.0.0.1:9': no Dask scheduler reached within 2 s" in err
    assert "Traceback" not in err


@pytest.mark.outcome("accepted")
def test_workers_are_capped_at_the_cores_here(monkeypatch, capsys, tmp_path):
    import os

    import dask.distributed

    from lana_explain.cli import main

    asked = {}

    class Stop(Exception):
        pass

    def cluster(**kw):
        asked.update(kw)
        raise Stop

    monkeypatch.setattr(dask.distributed, "LocalCluster", cluster)
    with __import__("pytest").raises(Stop):
        main(["explain", "--limit", "1", "--report", "none", "--no-attention", "--out", str(tmp_path / "o"),
              "--workers", "64"])
    cores = len(os.sched_getaffinity(0))
    assert asked["n_workers"] == cores and f"--workers 64 is more than the {cores} cores" in capsys.readouterr().err
