"""Benchmark: seconds per training step by kind (IF teacher-forced, IF student-forced, IG with prefixes)
and per quick evaluation, for model sizes, and the wall time of `train --recipe all --jobs 2` they imply.

Steps are the training code's own (`if_loss`, `ig_loss`, `self_critical_loss`, AdamW, batch 32) on the toy
train split, from a fresh model (student-forced IF then wanders to its budget: an upper bound); the
self-critical steps of a 'cider' stage on the shipped LANA_mt where it has the size (a fresh model would
sample to the word limit). The estimate adds, with
the schedule's exact task draws (the default, or `--stage` as `train --stage` takes it; `recipe_config`)
and each stage's teacher-forced share: the shared pre-training alone, then the longer of mt and
st-follower + st-speaker (two processes), plus their quick evaluations.

With `--last-layer`, the IF steps of each size are also timed with D^r's last layer run for every token
(`follow_step(all_tokens=True)`, the cost before it computed only the scored ones), side by side.

Usage: OMP_NUM_THREADS=1 .venv/bin/python benchmarks/bench_train.py [--sizes 128,192,256] [--steps 12]
       [--world toy] [--last-layer] [--stage NAME:STEPS:IG:IF[:TF[:SCHEDULE[:OBJECTIVE[:LR]]]] ...] [--out benchmarks/results/train.json]
"""
from __future__ import annotations

import argparse
import json
import time
from functools import partialmethod
from pathlib import Path
from unittest import mock

import numpy as np
import torch

from lana_explain.agent import RECIPES, LanaAgent, load_agent
from lana_explain.agent.self_critical import TrainingPaths, self_critical_loss, speaker_only
from lana_explain.agent.train import (TrainConfig, _build_model, _eval_subset, if_loss, ig_loss, parse_stages,
                                     quick_eval, recipe_config)
from lana_explain.data.vocab import Vocabulary
from lana_explain.model import LanaModel
from lana_explain.world import load_world


def _time_steps(model, vocab, world, eps, kind: str, steps: int, cfg: TrainConfig, paths=None) -> float:
    opt = torch.optim.AdamW(model.parameters(), lr=1e-4)
    times = []
    for step in range(steps + 2):
        rng = np.random.default_rng([0, step, 0])
        batch = [eps[i] for i in rng.choice(len(eps), size=cfg.batch_size, replace=False)]
        t0 = time.perf_counter()
        if kind == "ig_cider":
            keys = [paths.keys[i] for i in rng.choice(len(paths), size=cfg.batch_size // 2, replace=False)]
            with speaker_only(model):
                loss, _ = self_critical_loss(model, vocab, paths, keys, torch.Generator().manual_seed(step))
        elif kind == "ig":
            loss, _ = ig_loss(model, vocab, world, batch, cfg.label_smoothing, cfg.prefix_share,
                              np.random.default_rng([0, step, 2]))
        else:
            gen = torch.Generator().manual_seed(step)
            loss, _ = if_loss(model, vocab, world, batch, kind == "if_tf", gen, cfg.max_actions, cfg.extra_actions)
        opt.zero_grad(set_to_none=True)
        loss.backward()
        opt.step()
        times.append(time.perf_counter() - t0)
    return float(np.mean(times[2:]))       # the first two steps warm caches up


def _counts(stages=None, seed: int = 0) -> dict:
    """Per recipe of `train --recipe all` (mt's schedule `stages`, default DEFAULT_STAGES): its IG steps,
    its IF steps split by the expected teacher-forced share of their stage, and its quick evaluations."""
    out = {}
    start = 0
    for recipe in ("pretrain", "mt", "st-follower", "st-speaker"):
        cfg = recipe_config(recipe, "out", stages=stages, seed=seed)
        first = 0 if recipe == "pretrain" else start
        c = {"ig": 0, "ig_cider": 0, "if_tf": 0.0, "if_sf": 0.0}
        for step in range(first, cfg.total_steps):
            if cfg.task_at(step) == "describe":
                c["ig_cider" if cfg.stage_at(step).objective == "cider" else "ig"] += 1
            else:
                tf = cfg.stage_at(step).teacher_forcing
                c["if_tf"] += tf
                c["if_sf"] += 1 - tf
        c["evals"] = sum(1 for done in range(first + 1, cfg.total_steps + 1)
                         if done % cfg.eval_every == 0 or done == cfg.total_steps)
        c["eval_tasks"] = list(RECIPES[recipe])
        if recipe == "pretrain":
            start = cfg.total_steps
        out[recipe] = c
    return out


def _minutes(c: dict, s: dict, evals: dict) -> float:
    """Minutes of one recipe's steps and evaluations, from seconds per step kind and per evaluation task."""
    return (c["ig"] * s["ig"] + c["ig_cider"] * s.get("ig_cider", 0.0) + c["if_tf"] * s["if_tf"] + c["if_sf"] * s["if_sf"]
            + c["evals"] * sum(evals[t] for t in c["eval_tasks"])) / 60


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--sizes", default="128,192,256", help="d_model values (d_ff = 4 d, 4 heads)")
    ap.add_argument("--steps", type=int, default=12, help="timed steps per kind")
    ap.add_argument("--world", default="toy")
    ap.add_argument("--last-layer", action="store_true",
                    help="also time IF steps with D^r's last layer over every token (all_tokens=True)")
    ap.add_argument("--stage", action="append", default=[], metavar="NAME:STEPS:IG:IF[:TF[:SCHEDULE[:OBJECTIVE[:LR]]]]",
                    help="estimate this schedule (as `train --stage`, repeated in order) instead of the default")
    ap.add_argument("--out", default=None)
    args = ap.parse_args()
    torch.set_num_threads(1)
    world = load_world(args.world)
    if hasattr(world.features, "cache_all"):
        world.features.cache_all()
    eps = world.episodes("train")
    vocab = Vocabulary.build(e.instruction for e in eps)
    stages = parse_stages(args.stage) if args.stage else None
    c = _counts(stages)
    out = {"world": world.name, "torch_threads": 1, "task_counts": c, "sizes": {}}
    for d in (int(x) for x in args.sizes.split(",")):
        cfg = TrainConfig(recipe="mt", model_overrides={"dropout": 0.0, "d_model": d, "d_ff": 4 * d})
        torch.manual_seed(0)
        model = _build_model(cfg, vocab, world.features.dim).train()
        s = {k: _time_steps(model, vocab, world, eps, k, args.steps, cfg) for k in ("if_tf", "if_sf", "ig")}
        if any(r["ig_cider"] for r in c.values()):
            # a fresh model samples until max_words: time self-critical steps on the shipped LANA_mt where it
            # has this size (its descriptions are as long as the ones the stage trains on), else an upper bound
            shipped = load_agent("mt")
            sized = shipped.model.config.d_model == d and shipped.model.config.d_ff == 4 * d
            speaker, words = (shipped.model.train(), shipped.vocab) if sized else (model, vocab)
            paths = TrainingPaths(world, eps)
            s["ig_cider"] = _time_steps(speaker, words, world, eps, "ig_cider", args.steps, cfg, paths)
            out.setdefault("ig_cider_timed_on", {})[str(d)] = "shipped mt" if sized else "fresh model (upper bound)"
        if args.last_layer:
            with mock.patch.object(LanaModel, "follow_step", partialmethod(LanaModel.follow_step, all_tokens=True)):
                full = {k: _time_steps(model, vocab, world, eps, k, args.steps, cfg) for k in ("if_tf", "if_sf")}
            out.setdefault("last_layer", {})[str(d)] = {
                k: {"all_tokens_s": round(full[k], 3), "scored_tokens_s": round(s[k], 3),
                    "speedup": round(full[k] / s[k], 2)} for k in full}
            print(json.dumps({"last_layer": {d: out["last_layer"][str(d)]}}), flush=True)
        model.eval()
        agent = LanaAgent(model, vocab, recipe="mt")
        evals = {}
        for task in ("follow", "describe"):
            t0 = time.perf_counter()
            for split in ("val_seen", "val_unseen"):
                quick_eval(agent, world, split, _eval_subset(world, split, cfg), (task,))
            evals[task] = time.perf_counter() - t0
        pre, mt = _minutes(c["pretrain"], s, evals), _minutes(c["mt"], s, evals)
        st = _minutes(c["st-follower"], s, evals) + _minutes(c["st-speaker"], s, evals)
        n_params = sum(p.numel() for p in model.parameters())
        out["sizes"][str(d)] = {"parameters": n_params, "s_per_step": {k: round(v, 3) for k, v in s.items()},
                                "quick_eval_s": {k: round(v, 1) for k, v in evals.items()},
                                "estimate_all_jobs2_min": round(pre + max(mt, st), 1),
                                "estimate_parts_min": {"pretrain": round(pre, 1), "mt": round(mt, 1),
                                                       "st_follower_then_speaker": round(st, 1)}}
        print(json.dumps({d: out["sizes"][str(d)]}), flush=True)
    if args.out:
        Path(args.out).write_text(json.dumps(out, indent=2) + "\n")


if __name__ == "__main__":
    main()
