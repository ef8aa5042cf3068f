"""Training is reproducible from its seed and resumes where it stopped."""
from __future__ import annotations

import json
import math

import pytest
import torch

from lana_explain.agent.train import (DEFAULT_STAGES, FINETUNED, Stage, TrainConfig, _lr_at, parse_stages,
                                     recipe_stages, train, train_recipes)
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
    pre, fol, spk = recipe_stages("pretrain"), recipe_stages("st-follower"), recipe_stages("st-speaker")
    # LANA_st: the same joint pre-training stage as mt (IG:IF 4:1), then one task only
    assert pre == mt[:1] == fol[:1] == spk[:1] and pre[0].ig_if_ratio == (4, 1)
    assert fol[1].ig_if_ratio == (0, 1) and spk[1].ig_if_ratio == (1, 0)
    # exactly mt's fine-tuning updates of each task, stage by stage: mt's draws there, counted by hand
    cfg = TrainConfig(recipe="mt")
    start = mt[0].steps
    for j in range(1, len(mt) - 1):
        drawn = [cfg.task_at(i) for i in range(start, start + mt[j].steps)]
        start += mt[j].steps
        assert fol[j].name == spk[j].name == mt[j].name
        assert fol[j].steps == drawn.count("follow") and spk[j].steps == drawn.count("describe")
        assert fol[j].steps + spk[j].steps == mt[j].steps
    assert 0.7 < fol[1].steps / mt[1].steps < 0.9 and 0.4 < fol[2].steps / mt[2].steps < 0.6   # 1:4, then 1:1
    # the speaker-only self-critical stage: st-speaker gets all of its steps, st-follower none
    assert mt[-1].objective == "cider" and mt[-1].ig_if_ratio == (1, 0)
    assert spk[-1] == mt[-1] and len(fol) == len(mt) - 1 and len(spk) == len(mt)
    first = [cfg.task_at(i) for i in range(mt[0].steps)]
    assert 0.7 < first.count("describe") / len(first) < 0.9                   # 4:1 in the first stage
    st = TrainConfig(recipe="st-speaker")
    assert [st.task_at(i) for i in range(mt[0].steps)] == first               # pre-trained jointly ...
    assert {st.task_at(i) for i in range(mt[0].steps, st.total_steps)} == {"describe"}   # ... fine-tuned alone
    # the from-scratch ablations: one task in every stage, mt's count of it per stage
    scratch = recipe_stages("scratch-follower")
    assert [s.ig_if_ratio for s in scratch] == [(0, 1)] * len(fol)
    assert scratch[0].steps == first.count("follow") and [s.steps for s in scratch[1:]] == [s.steps for s in fol[1:]]
    with pytest.raises(ConfigError, match="unknown recipe 'both'"):
        TrainConfig(recipe="both")
    with pytest.raises(ConfigError, match="ig_if_ratio"):
        Stage("x", 3, (0, 0))


def test_a_stage_reads_back_from_its_text_form_and_a_wrong_part_is_named(tmp_path):
    assert Stage.parse("finetune:3000:1:4:0.75:cosine") == DEFAULT_STAGES[1]
    assert Stage.parse("polish:300:1:1") == Stage("polish", 300, (1, 1), 0.5, "cosine")
    assert parse_stages([s.spec() for s in DEFAULT_STAGES]) == list(DEFAULT_STAGES)
    odd = Stage("odd", 7, (3, 2), 0.1 + 0.2, "constant")      # exact: the subprocesses of `train` read it back
    assert Stage.parse(odd.spec()) == odd and odd.spec() == "odd:7:3:2:0.30000000000000004:constant"
    for spec, needle in [("finetune:4200", "expected NAME:STEPS:IG:IF"), (":10:1:1", "expected NAME:STEPS:IG:IF"),
                         ("a:ten:1:4", r"steps must be an integer \(got 'ten'\)"),
                         ("a:10:1:x", r"IF must be an integer \(got 'x'\)"),
                         ("a:10:1:4:1.5", r"teacher_forcing must be in \[0, 1\] \(got 1.5\)"),
                         ("a:10:0:0", "field 'ig_if_ratio' must be two non-negative integers"),
                         ("a:0:1:1", "field 'steps' must be >= 1"),
                         ("a:10:1:1:0.5:linear", "field 'lr_schedule' must be 'constant' or 'cosine'"),
                         ("a:10:1:1:0.5:cosine:xe:0.001:extra", "expected NAME:STEPS:IG:IF")]:
        with pytest.raises(ConfigError, match=needle):
            Stage.parse(spec)
    with pytest.raises(ConfigError, match="each stage needs its own name .pretrain repeated"):
        parse_stages(["pretrain:10:4:1", "pretrain:10:1:4"])
    # the fine-tuned recipes need a stage after the shared pre-training; refused before any work
    with pytest.raises(ConfigError, match="need at least one stage after it"):
        train_recipes(["mt"], out_dir=tmp_path / "never", stages=parse_stages(["pretrain:10:4:1"]))
    assert not (tmp_path / "never").exists()


def test_lr_schedule_constant_in_pretraining_cosine_in_finetuning():
    cfg = TrainConfig(recipe="mt", warmup_steps=10,
                      stages=[Stage("pretrain", 20, (4, 1), 1.0, "constant"), Stage("finetune", 40, (2, 5))])
    lr = [_lr_at(cfg, i) for i in range(cfg.total_steps)]
    assert lr[0] == pytest.approx(1e-4) and lr[9] == pytest.approx(1e-3)   # linear warm-up
    assert lr[10:21] == [1e-3] * 11                                         # constant to the end of pretrain
    assert lr[21] < 1e-3 and lr[-1] == pytest.approx(1e-3 * (0.05 + 0.95 * 0.5 * (1 + math.cos(math.pi * 39 / 40))))
    assert all(a >= b for a, b in zip(lr[20:], lr[21:]))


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


SMALL = [Stage("pretrain", 3, (4, 1), 1.0, "constant"), Stage("finetune", 4, (2, 5), 0.5)]


def _recipe_cfg(recipe, **kw):
    return _cfg(recipe=recipe, stages=recipe_stages(recipe, SMALL), **kw)


def test_mt_and_both_st_agents_start_from_the_shared_pretraining(world, tmp_path):
    pre = train(_recipe_cfg("pretrain"), tmp_path / "pretrain", world=world, progress=False, eval_splits=())
    assert (tmp_path / "pretrain" / "final" / "optimizer.pt").is_file()
    path = str(tmp_path / "pretrain" / "final")
    agents = {r: train(_recipe_cfg(r, pretrained=path), tmp_path / r, world=world, progress=False, eval_splits=())
              for r in FINETUNED}
    w0 = _weights(pre)
    for r, agent in agents.items():
        assert agent.metadata["pretrained"] == {"path": path, "digest": pre.digest, "recipe": "pretrain",
                                                "training_steps": 3}, r
        assert agent.metadata["training_steps"] == 3 + agent.metadata["train_config"]["stages"][1]["steps"]
    # st-follower never updated D^l / F^l, st-speaker never D^r / F^r: they hold the pre-trained weights
    # exactly, while the part each one fine-tuned moved away from them
    fol, spk = _weights(agents["st-follower"]), _weights(agents["st-speaker"])
    for k in w0:
        if k.startswith(("language_decoder.", "word_head.")):
            assert torch.equal(fol[k], w0[k]), k
        if k.startswith(("route_decoder.", "action_head.")):
            assert torch.equal(spk[k], w0[k]), k
    assert not torch.equal(fol["action_head.2.weight"], w0["action_head.2.weight"])
    assert not torch.equal(spk["word_head.2.weight"], w0["word_head.2.weight"])
    # mt fine-tuned from the checkpoint is mt trained in one go (same batches, optimizer state carried over)
    straight = train(_cfg(stages=SMALL), tmp_path / "straight", world=world, progress=False, eval_splits=())
    for k, v in _weights(straight).items():
        torch.testing.assert_close(v, _weights(agents["mt"])[k], atol=1e-5, rtol=0, msg=k)
    # a fine-tuning refuses a pre-training of another configuration
    with pytest.raises(CheckpointError, match="pre-trained with seed = 0"):
        train(_recipe_cfg("mt", pretrained=path, seed=3), tmp_path / "other", world=world, progress=False,
              eval_splits=())
    with pytest.raises(CheckpointError, match="pre-trained with augment_paths = 0"):
        train(_recipe_cfg("mt", pretrained=path, augment_paths=2), tmp_path / "aug", world=world, progress=False,
              eval_splits=())


def test_augmented_paths_join_the_training_data(world, tmp_path):
    agent = train(_cfg(stages=[Stage("pretrain", 1, (4, 1), 1.0)], augment_paths=2), tmp_path / "aug",
                  world=world, progress=False, eval_splits=())
    n_train = len(world.episodes("train"))
    assert agent.metadata["training_episodes"] == n_train + len(world.split_scans("train")) * 2 * 3
    assert agent.metadata["train_config"]["augment_paths"] == 2
    with pytest.raises(ConfigError, match="augment_paths"):
        _cfg(augment_paths=-1)


def test_a_finished_run_is_returned_not_retrained(world, tmp_path):
    cfg = _recipe_cfg("pretrain")
    first = train(cfg, tmp_path, world=world, progress=False, eval_splits=())
    log = (tmp_path / "train_log.jsonl").read_text()
    again = train(cfg, tmp_path, world=world, progress=False, eval_splits=())
    assert again.digest == first.digest and (tmp_path / "train_log.jsonl").read_text() == log
    with pytest.raises(CheckpointError, match="a finished run with another training config"):
        train(_recipe_cfg("pretrain", seed=4), tmp_path, world=world, progress=False, eval_splits=())


def test_an_interrupted_finetuning_resumes_from_its_own_checkpoint(world, tmp_path):
    pre = train(_recipe_cfg("pretrain"), tmp_path / "pretrain", world=world, progress=False, eval_splits=())
    path = str(tmp_path / "pretrain" / "final")
    straight = train(_recipe_cfg("mt", pretrained=path), tmp_path / "a", world=world, progress=False, eval_splits=())

    class Interrupt(Exception):
        pass

    def stop_at_7(rec):
        if rec.get("step") == 7:
            raise Interrupt

    with pytest.raises(Interrupt):
        train(_recipe_cfg("mt", pretrained=path), tmp_path / "b", world=world, progress=False, eval_splits=(),
              log=stop_at_7)
    assert [p.name for p in (tmp_path / "b").glob("checkpoint-*")] == ["checkpoint-6"]
    resumed = train(_recipe_cfg("mt", pretrained=path), tmp_path / "b", world=world, progress=False, eval_splits=())
    assert resumed.metadata["pretrained"]["digest"] == pre.digest and resumed.metadata["training_steps"] == 7
    for k, v in _weights(straight).items():
        torch.testing.assert_close(v, _weights(resumed)[k], atol=1e-5, rtol=0), k


def test_a_trained_follower_carries_its_own_hesitation_thresholds(world, tmp_path):
    """train ends by calibrating hesitation on the agent's val_seen eval episodes (agent.calibration)."""
    from lana_explain.agent.calibration import hesitation_thresholds

    agent = train(_cfg(eval_episodes=6), tmp_path / "mt", world=world, progress=False, eval_splits=("val_seen",))
    h = agent.metadata["hesitation"]
    assert h["episodes"] == 6 and h["split"] == "val_seen" and h["steps"] >= 6
    again = hesitation_thresholds(agent, world, episodes=[e for e in world.episodes("val_seen")
                                                         if e.instr_id in _eval_ids(world, 6)])
    assert again == h


def _eval_ids(world, n):
    from lana_explain.agent.train import _eval_subset

    return {e.instr_id for e in _eval_subset(world, "val_seen", _cfg(eval_episodes=n))}


def test_every_phase_of_a_run_says_what_runs(world, tmp_path, capsys):
    """No silent phase (issue 26 §4): the bar's status names the quick evaluation, the calibration and the
    saving after the steps, and the preparation (generated paths, view features) before them."""
    cfg = _cfg(stages=[Stage("pretrain", 1, (4, 1), 1.0), Stage("finetune", 1, (0, 1), 1.0)], eval_episodes=2,
               augment_paths=1)
    train(cfg, tmp_path / "mt", world=world, progress=True, eval_splits=("val_seen",))
    err = capsys.readouterr().err
    for phase in ("train mt: preparing", "generating 1 paths per train house", "building the model and its optimizer",
                  "choosing the evaluation episodes", "quick evaluation on 2 val_seen episodes",
                  "calibrating hesitation on 2 val_seen episodes", f"saving {tmp_path / 'mt' / 'final'}", "done"):
        assert phase in err, phase
    assert err.index("generating") < err.index("building the model") < err.index("choosing the evaluation") < err.index(
        "train mt:   0%") < err.index("quick evaluation") < err.index("calibrating") < err.index("saving")


def test_the_parent_reads_a_subprocess_step_from_its_log(tmp_path):
    from lana_explain.agent.train import _logged_step

    log = tmp_path / "mt.stdout.log"
    assert _logged_step(log) == 0                                       # not written yet
    log.write_text('{"step": 50, "loss": 1.0}\n{"step": 100, "eval": {}}\nsome warning\n{"step": 1')
    assert _logged_step(log) == 100                                     # a torn last line and a warning skipped
    log.write_text("starting\n")
    assert _logged_step(log) == 0
