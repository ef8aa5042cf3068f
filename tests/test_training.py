"""Training is reproducible from its seed and resumes where it stopped."""
from __future__ import annotations

import json

import pytest
import torch

from lana_explain.agent.train import Stage, TrainConfig, recipe_stages, train
from lana_explain.errors import CheckpointError, ConfigError
from lana_explain.world import load_world


def _cfg(**kw):
    base = dict(recipe="mt", stages=[Stage("pretrain", 2, (4, 1), 1.0), Stage("finetune", 4, (2, 5), 0.5)],
                batch_size=4, warmup_steps=2, eval_every=10_000, eval_episodes=4, checkpoint_every=3, log_every=1)
    base.update(kw)
    return TrainConfig(**base)


def _weights(agent):
    return {k: v.clone() for k, v in agent.model.state_dict().items()}


@pytest.fixture(scope="module")
def world():
    return load_world("toy")


def test_recipe_schedules_share_per_task_updates():
    mt = recipe_stages("mt")
    fol, spk = recipe_stages("st-follower"), recipe_stages("st-speaker")
    for m, f, s in zip(mt, fol, spk):
        ig, if_ = m.ig_if_ratio
        assert f.steps == round(m.steps * if_ / (ig + if_)) and s.steps == round(m.steps * ig / (ig + if_))
    cfg = TrainConfig(recipe="mt")
    tasks = [cfg.task_at(i) for i in range(cfg.total_steps)]
    assert tasks == [cfg.task_at(i) for i in range(cfg.total_steps)]          # seeded, not stateful
    first = tasks[: mt[0].steps]
    assert 0.7 < first.count("describe") / len(first) < 0.9                   # 4:1 in the first stage
    assert set(TrainConfig(recipe="st-speaker").task_at(i) for i in range(50)) == {"describe"}
    with pytest.raises(ConfigError, match="unknown recipe 'both'"):
        TrainConfig(recipe="both")


def test_same_seed_same_weights_and_resume_is_exact(world, tmp_path):
    straight = train(_cfg(), tmp_path / "a", world=world, progress=False, eval_splits=())
    again = train(_cfg(), tmp_path / "b", world=world, progress=False, eval_splits=())
    for k, v in _weights(straight).items():
        assert torch.equal(v, _weights(again)[k]), k
    # interrupt the same run right after its step-3 checkpoint, then resume it
    class Interrupt(Exception):
        pass

    def stop_at_4(rec):
        if rec.get("step") == 4:
            raise Interrupt

    part = tmp_path / "c"
    with pytest.raises(Interrupt):
        train(_cfg(), part, world=world, progress=False, eval_splits=(), log=stop_at_4)
    assert [p.name for p in part.glob("checkpoint-*")] == ["checkpoint-3"]
    resumed = train(_cfg(), part, world=world, progress=False, eval_splits=())
    # the resumed run draws the same batches, tasks and samples: the same losses step by step; its
    # weights agree to float round-off (the optimizer state goes through a file)
    logs = {d: [json.loads(x) for x in (tmp_path / d / "train_log.jsonl").read_text().splitlines()]
            for d in ("a", "c")}
    by_step = {d: {r["step"]: r for r in recs if "eval" not in r} for d, recs in logs.items()}
    assert by_step["a"] == {k: {**v, "elapsed_s": by_step["a"][k]["elapsed_s"]} for k, v in by_step["c"].items()}
    for k, v in _weights(straight).items():
        torch.testing.assert_close(v, _weights(resumed)[k], atol=1e-3, rtol=0), k
    assert resumed.metadata["training_steps"] == 6 and resumed.metadata["recipe"] == "mt"
    assert not list(part.glob("checkpoint-*"))


def test_resume_refuses_a_different_config(world, tmp_path):
    cfg = _cfg(stages=[Stage("pretrain", 3, (4, 1), 1.0)])
    train(cfg, tmp_path, world=world, progress=False, eval_splits=())
    (tmp_path / "final").rename(tmp_path / "checkpoint-2")   # a checkpoint of that run
    with pytest.raises(CheckpointError, match="saved training config differs"):
        train(_cfg(seed=5, stages=[Stage("pretrain", 3, (4, 1), 1.0)]), tmp_path, world=world, progress=False,
              eval_splits=())
