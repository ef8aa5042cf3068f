"""`lana-explain train` on a real `r2r:DIR` world with HDF5 features: a few real scans of ../shared
with synthetic (36, 24) features in a tmp dir; it runs, checkpoints, and the agent loads, follows and
describes. Also `train` through the CLI: a finished pre-training is reused, not retrained."""
from __future__ import annotations

import json
import shutil

import numpy as np
import pytest

from lana_explain.agent import load_agent
from lana_explain.agent.train import Stage, parse_stages, recipe_stages
from lana_explain.cli import main
from lana_explain.data.vocab import tokenize
from lana_explain.world import load_connectivity, load_world, write_hdf5_features

TRAIN_SCANS = ("gZ6f7yhEvPG", "YmJkqBEsHnH", "GdvgFV5R1Z5")
VAL_SCANS = ("8194nk5LbLH",)
VIEW_DIM = 24


@pytest.fixture(scope="module")
def small_r2r(r2r_dir, tmp_path_factory):
    root = tmp_path_factory.mktemp("r2r_small")
    (root / "connectivity").mkdir()
    rng = np.random.default_rng(0)
    items = []
    for scan in TRAIN_SCANS + VAL_SCANS:
        src = r2r_dir / "connectivity" / f"{scan}_connectivity.json"
        shutil.copy(src, root / "connectivity" / src.name)
        for vp in load_connectivity(src).viewpoints:
            items.append((scan, vp, rng.standard_normal((36, VIEW_DIM)).astype(np.float32)))
    write_hdf5_features(root / "features.hdf5", items)
    for split, scans in (("train", TRAIN_SCANS), ("val_unseen", VAL_SCANS)):
        data = json.loads((r2r_dir / f"R2R_{split}.json").read_text())
        (root / f"R2R_{split}.json").write_text(json.dumps([e for e in data if e["scan"] in scans]))
    return root


def test_train_on_r2r_with_hdf5_features(small_r2r, tmp_path, capsys):
    out = tmp_path / "out"
    args = ["train", "--world", f"r2r:{small_r2r}", "--preset", "tiny", "--model", "d_model=64",
            "--model", "d_ff=128", "--device", "cpu", "--steps", "11", "--recipe", "mt", "--out", str(out),
            "--jobs", "1", "--threads", "1", "--no-progress"]
    assert main(args) == 0
    text = capsys.readouterr().out
    assert "pretrain: shared pre-trained checkpoint" in text and "mt: final agent in" in text
    pre, mt = load_agent(out / "pretrain" / "final"), load_agent(out / "mt" / "final")
    assert mt.metadata["pretrained"]["digest"] == pre.digest
    assert mt.metadata["world"] == f"r2r:{small_r2r}" and mt.metadata["training_steps"] == 11   # 1 + 5 + 2 + 2 + 1 (self-critical)
    cfg = mt.model.config
    assert (cfg.view_dim, cfg.d_model, cfg.d_ff) == (VIEW_DIM, 64, 128)
    world = load_world(f"r2r:{small_r2r}")
    train_words = {w for e in world.episodes("train") for w in tokenize(e.instruction)}
    assert set(mt.vocab.itos[4:]) == train_words                     # vocabulary of the world's train split
    ep = world.episodes("val_unseen")[0]
    res = mt.follow(world, [ep])[0]
    assert res.path[0] == ep.path[0] and len(res.steps) >= 1
    assert all(world.graph(ep.scan).has_edge(a, b) for a, b in zip(res.path[:-1], res.path[1:]))
    desc = mt.describe(world, [ep])[0]
    assert desc.route_attention.shape == (len(desc.words), len(ep.path))
    # the same command again: both runs are finished, nothing is retrained
    log = (out / "pretrain" / "train_log.jsonl").read_text()
    assert main(args) == 0
    assert load_agent(out / "mt" / "final").digest == mt.digest
    assert (out / "pretrain" / "train_log.jsonl").read_text() == log


def test_train_refuses_a_world_without_features(r2r_dir, tmp_path, capsys):
    root = tmp_path / "nofeat"
    (root / "connectivity").mkdir(parents=True)
    shutil.copy(r2r_dir / "connectivity" / f"{TRAIN_SCANS[0]}_connectivity.json", root / "connectivity")
    data = json.loads((r2r_dir / "R2R_train.json").read_text())
    (root / "R2R_train.json").write_text(json.dumps([e for e in data if e["scan"] == TRAIN_SCANS[0]]))
    assert main(["train", "--world", f"r2r:{root}", "--recipe", "scratch-speaker", "--steps", "2",
                 "--out", str(tmp_path / "o"), "--jobs", "1", "--no-progress"]) == 2
    assert "no view features to train on" in capsys.readouterr().err


def test_unknown_recipe_and_device_are_named(capsys):
    assert main(["train", "--recipe", "st", "--steps", "2"]) == 2
    assert "unknown recipe 'st'" in capsys.readouterr().err
    assert main(["train", "--device", "tpu", "--steps", "2"]) == 2
    assert "--device: device 'tpu': expected cpu, cuda or cuda:N" in capsys.readouterr().err


def test_all_trains_the_pretraining_once_then_three_finetunings_in_parallel(small_r2r, tmp_path, capsys):
    """With a schedule of three stages given by `--stage` (which the subprocesses receive as text)."""
    out = tmp_path / "all"
    stages = ["pretrain:2:4:1:1:constant", "finetune:3:1:4:0.5:cosine", "polish:1:1:1:0.75:constant"]
    assert main(["train", "--world", f"r2r:{small_r2r}", "--model", "d_model=64", "--model", "d_ff=128",
                 "--steps", "6", "--recipe", "all", "--out", str(out), "--jobs", "2", "--no-progress"]
                + [a for s in stages for a in ("--stage", s)]) == 0
    text = capsys.readouterr().out
    assert text.count("pretrain: shared pre-trained checkpoint") == 1
    assert all(f"training {r} in a subprocess" in text and f"{r}: done" in text
               for r in ("mt", "st-follower", "st-speaker"))
    pre = load_agent(out / "pretrain" / "final")
    for r, tasks in (("mt", ("follow", "describe")), ("st-follower", ("follow",)), ("st-speaker", ("describe",))):
        agent = load_agent(out / r / "final")
        assert agent.recipe == r and agent.tasks == tasks
        assert agent.metadata["pretrained"]["digest"] == pre.digest, r
        assert agent.metadata["train_config"]["pretrained"] == str(out / "pretrain" / "final")
        got = [Stage(**{**st, "ig_if_ratio": tuple(st["ig_if_ratio"])})
               for st in agent.metadata["train_config"]["stages"]]
        assert got == recipe_stages(r, parse_stages(stages)), r
        names = [st.name for st in got]       # an st recipe leaves out a stage that draws none of its task
        assert names == ["pretrain", "finetune", "polish"] if r == "mt" else names[:2] == ["pretrain", "finetune"], r
