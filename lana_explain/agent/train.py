"""Joint training of LANA (instruction following IF + instruction generation IG), as in the paper.

One task is sampled per mini-batch with a stage-dependent IG:IF ratio (the paper's 4:1 for the
pre-training-like stage, 2:5 for the fine-tuning-like stage). IF loss: imitation of the expert (the
next viewpoint on the shortest path to the goal, STOP at the goal) under a mixture of teacher forcing
and student forcing (actions sampled from p_t). IG loss: teacher-forced language-model loss of q_l
with BOS/EOS (Eq. 12-13). Recipes: `mt` (both tasks, one model), `st-follower`, `st-speaker`.

Every step draws its randomness from (seed, step), so a run resumed from a checkpoint draws the same
batches, tasks and samples as the uninterrupted run (weights agree to float round-off).
"""
from __future__ import annotations

import json
import math
import os
import shutil
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Callable, Sequence

import numpy as np
import torch
from tqdm.auto import tqdm

from ..data.episodes import Episode
from ..data.vocab import Vocabulary
from ..errors import CheckpointError, ConfigError
from ..world.world import World
from .agent import RECIPES, LanaAgent
from .describe import _pad_routes, path_observations, routes_states
from .follow import FollowRollout, action_targets, teacher_actions

__all__ = ["Stage", "DEFAULT_STAGES", "recipe_stages", "TrainConfig", "train", "train_recipes", "if_loss", "ig_loss", "quick_eval"]


@dataclass
class Stage:
    name: str
    steps: int
    ig_if_ratio: tuple[int, int]      # IG : IF mini-batches (of the multi-task recipe)
    teacher_forcing: float = 0.5      # share of IF batches that are teacher-forced (else sampled)


#: the multi-task schedule; single-task recipes get, per stage, as many batches of their own task as
#: `mt` gets of that task in expectation, so every recipe sees the same number of updates per task
DEFAULT_STAGES = (Stage("pretrain", 600, (4, 1), 1.0), Stage("finetune", 2700, (2, 5), 0.5))


def recipe_stages(recipe: str, stages=DEFAULT_STAGES) -> list[Stage]:
    """The stage list of a recipe: mt as given; st-* with each stage cut to its task's share."""
    if recipe == "mt":
        return [Stage(s.name, s.steps, tuple(s.ig_if_ratio), s.teacher_forcing) for s in stages]
    out = []
    for s in stages:
        ig, if_ = s.ig_if_ratio
        share = (if_ if recipe == "st-follower" else ig) / (ig + if_)
        out.append(Stage(s.name, max(1, round(s.steps * share)), tuple(s.ig_if_ratio), s.teacher_forcing))
    return out


@dataclass
class TrainConfig:
    recipe: str = "mt"
    world: str = "toy"
    split: str = "train"
    preset: str = "tiny"
    stages: list[Stage] | None = None   # default: recipe_stages(recipe)
    batch_size: int = 32
    lr: float = 1e-3
    weight_decay: float = 0.01
    warmup_steps: int = 200
    label_smoothing: float = 0.1
    grad_clip: float = 1.0
    seed: int = 0
    eval_every: int = 600
    eval_episodes: int = 200
    checkpoint_every: int = 600
    log_every: int = 50
    max_actions: int = 15
    extra_actions: int | None = 4     # sampled training episodes: reference length + this many actions
    model_overrides: dict = field(default_factory=lambda: {"dropout": 0.0})

    def __post_init__(self) -> None:
        if self.recipe not in RECIPES:
            raise ConfigError(f"unknown recipe {self.recipe!r} (one of {', '.join(RECIPES)})")
        if self.stages is None:
            self.stages = recipe_stages(self.recipe)
        self.stages = [s if isinstance(s, Stage) else Stage(s["name"], int(s["steps"]), tuple(s["ig_if_ratio"]),
                                                            float(s.get("teacher_forcing", 0.5)))
                       for s in self.stages]
        if self.preset not in ("tiny", "paper"):
            raise ConfigError(f"unknown model preset {self.preset!r} (tiny or paper)")

    @property
    def total_steps(self) -> int:
        return sum(s.steps for s in self.stages)

    def stage_at(self, step: int) -> Stage:
        n = 0
        for s in self.stages:
            n += s.steps
            if step < n:
                return s
        return self.stages[-1]

    def task_at(self, step: int) -> str:
        """The task of mini-batch `step`: drawn from the stage's IG:IF ratio (seeded by step)."""
        tasks = RECIPES[self.recipe]
        if len(tasks) == 1:
            return tasks[0]
        ig, if_ = self.stage_at(step).ig_if_ratio
        u = np.random.default_rng([self.seed, step, 1]).random()
        return "describe" if u < ig / (ig + if_) else "follow"

    def to_dict(self) -> dict:
        d = asdict(self)
        d["stages"] = [asdict(s) for s in self.stages]
        return d

    @classmethod
    def from_dict(cls, d: dict) -> "TrainConfig":
        return cls(**d)


# ---------------------------------------------------------------------------------------------- losses
def if_loss(model, vocab, world: World, episodes: Sequence[Episode], teacher_forcing: bool,
            generator: torch.Generator | None = None, max_actions: int = 15, extra_actions: int | None = None
            ) -> tuple[torch.Tensor, dict]:
    """Imitation of the expert's next action; teacher-forced or with sampled (student) actions.

    `extra_actions` caps each sampled episode at its reference length + that many actions (at most
    `max_actions`): a lost agent's later steps cost compute and teach little.
    """
    targets_per_step: list[torch.Tensor] = []

    def policy(logits: torch.Tensor, rollout: FollowRollout) -> torch.Tensor:
        tgt = action_targets(rollout.current_observations, teacher_actions(world, rollout), logits.shape[-1] - 1)
        targets_per_step.append(tgt)
        if teacher_forcing:
            return tgt
        probs = torch.softmax(logits.detach().float(), -1)
        return torch.multinomial(probs, 1, generator=generator).squeeze(-1)

    budgets = max_actions if extra_actions is None else \
        [min(max_actions, len(e.path) - 1 + extra_actions) for e in episodes]
    r = FollowRollout(model, vocab, world, episodes, max_actions=budgets, policy=policy, keep_steps=False)
    total, count, correct = 0.0, 0, 0
    while not r.finished:
        logits = r.step()                # rows: the agents active at this step
        free = ~r.forced                 # a forced STOP is no decision to learn from
        if bool(free.any()):
            lg, tg = logits[free], targets_per_step[-1][free]
            total = total + torch.nn.functional.cross_entropy(lg, tg, reduction="sum")
            count += len(tg)
            correct += int((lg.argmax(-1) == tg).sum())
    loss = total / max(count, 1)
    return loss, {"if_loss": float(loss.detach()) if count else 0.0, "if_acc": correct / max(count, 1)}


def _instruction_tensors(vocab: Vocabulary, texts: Sequence[str], max_words: int, pad_id: int):
    ids = [vocab.encode(t, max_len=max_words - 1) for t in texts]
    n = max(len(x) for x in ids) + 1
    inp = torch.full((len(ids), n), pad_id, dtype=torch.long)
    tgt = torch.full((len(ids), n), pad_id, dtype=torch.long)
    for i, x in enumerate(ids):
        inp[i, : len(x) + 1] = torch.tensor([vocab.bos_id] + x)
        tgt[i, : len(x) + 1] = torch.tensor(x + [vocab.eos_id])
    return inp, tgt


def ig_loss(model, vocab, world: World, episodes: Sequence[Episode], label_smoothing: float = 0.0
            ) -> tuple[torch.Tensor, dict]:
    """Teacher-forced language-model loss of the instruction given the expert route (BOS ... EOS)."""
    from ..model.lana import word_loss

    states = routes_states(model, [path_observations(world, e.scan, e.path, e.heading) for e in episodes])
    route, mask = _pad_routes(states)
    enc = model.encode_route(route, mask)
    cfg = model.config
    inp, tgt = _instruction_tensors(vocab, [e.instruction for e in episodes], cfg.max_words, cfg.pad_id)
    out = model.decode_words(inp, enc.hidden, enc.mask)
    loss = word_loss(out.logits, tgt, pad_id=cfg.pad_id, label_smoothing=label_smoothing)
    with torch.no_grad():
        valid = tgt != cfg.pad_id
        acc = float((out.logits.argmax(-1)[valid] == tgt[valid]).float().mean())
    return loss, {"ig_loss": float(loss.detach()), "ig_acc": acc}


# ------------------------------------------------------------------------------------------ evaluation
def quick_eval(agent: LanaAgent, world: World, split: str, episodes: Sequence[Episode], tasks: Sequence[str]) -> dict:
    """Fast numbers for the training log: SR / NE (follow) and BLEU-4 on our tokenizer (describe)."""
    from pycocoevalcap.bleu.bleu import Bleu

    from ..data.vocab import tokenize

    out: dict = {}
    if "follow" in tasks:
        res = agent.follow(world, episodes, batch_size=100)
        ne = [world.graph(r.episode.scan).distance(r.path[-1], r.episode.goal) for r in res]
        out["sr"] = float(np.mean([d < 3.0 for d in ne]))
        out["ne"] = float(np.mean(ne))
    if "describe" in tasks:
        paths: dict = {}
        for e in episodes:
            paths.setdefault((e.scan, e.path_id), e)
        refs: dict = {}
        for e in world.episodes(split):
            if (e.scan, e.path_id) in paths:
                refs.setdefault((e.scan, e.path_id), []).append(" ".join(tokenize(e.instruction)))
        keys = list(paths)
        descs = agent.describe(world, [paths[k] for k in keys], batch_size=100)
        gts = {i: refs[k] for i, k in enumerate(keys)}
        res = {i: [" ".join(d.words) or "."] for i, d in enumerate(descs)}
        bleu, _ = Bleu(4).compute_score(gts, res, verbose=0)
        out["bleu_4"] = float(bleu[3])
    return out


# ------------------------------------------------------------------------------------------ the loop
def _lr_at(cfg: TrainConfig, step: int) -> float:
    if step < cfg.warmup_steps:
        return cfg.lr * (step + 1) / cfg.warmup_steps
    p = (step - cfg.warmup_steps) / max(cfg.total_steps - cfg.warmup_steps, 1)
    return cfg.lr * (0.05 + 0.95 * 0.5 * (1 + math.cos(math.pi * min(p, 1.0))))


def _build_model(cfg: TrainConfig, vocab: Vocabulary, view_dim: int):
    from ..model.lana import LanaConfig, LanaModel

    make = LanaConfig.tiny if cfg.preset == "tiny" else LanaConfig.paper
    mcfg = make(len(vocab), view_dim=view_dim, **cfg.model_overrides)
    return LanaModel(mcfg)


def train(cfg: TrainConfig, out_dir: str | os.PathLike, world: World | None = None, resume: bool = True,
          progress: bool = True, eval_splits: Sequence[str] = ("val_seen", "val_unseen"),
          log: Callable[[dict], None] | None = None) -> LanaAgent:
    """Train one recipe; checkpoints go to `out_dir/checkpoint-{step}`, the final agent to `out_dir/final`.

    With `resume`, the latest checkpoint in `out_dir` is continued (weights, optimizer, step).
    """
    from ..model.checkpoint import load_checkpoint
    from ..world import load_world

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    world = world or load_world(cfg.world)
    train_eps = world.episodes(cfg.split)
    if hasattr(world.features, "cache_all"):
        world.features.cache_all()      # lazily computed features (toy houses): keep them for the run
    torch.manual_seed(cfg.seed)
    start = 0
    latest = _latest_checkpoint(out) if resume else None
    if latest is not None:
        model, vocab, meta = load_checkpoint(latest)
        saved = TrainConfig.from_dict(meta["train_config"])
        if saved.to_dict() != cfg.to_dict():
            raise CheckpointError(f"{latest}: saved training config differs from the requested one; "
                                  "use another out_dir or resume=False")
        start = int(meta["training_steps"])
        model.train()
    else:
        vocab = Vocabulary.build(e.instruction for e in train_eps)
        model = _build_model(cfg, vocab, world.features.dim)
    opt = torch.optim.AdamW(model.parameters(), lr=cfg.lr, weight_decay=cfg.weight_decay)
    if latest is not None and (latest / "optimizer.pt").is_file():
        opt.load_state_dict(torch.load(latest / "optimizer.pt", weights_only=True))
    agent = LanaAgent(model, vocab, name=f"LANA_{cfg.recipe}", recipe=cfg.recipe)
    tasks = RECIPES[cfg.recipe]
    log_path = out / "train_log.jsonl"
    evals = {s: _eval_subset(world, s, cfg) for s in eval_splits if s in world.splits}
    bar = tqdm(total=cfg.total_steps, initial=start, desc=f"train {cfg.recipe}", disable=not progress)
    t0 = time.time()
    running: dict[str, list[float]] = {}
    model.train()
    for step in range(start, cfg.total_steps):
        torch.manual_seed(cfg.seed * 1_000_003 + step)
        rng = np.random.default_rng([cfg.seed, step, 0])
        batch = [train_eps[i] for i in rng.choice(len(train_eps), size=cfg.batch_size, replace=False)]
        task = cfg.task_at(step)
        for g in opt.param_groups:
            g["lr"] = _lr_at(cfg, step)
        if task == "follow":
            tf = bool(rng.random() < cfg.stage_at(step).teacher_forcing)
            gen = torch.Generator().manual_seed(int(rng.integers(2**31)))
            loss, stats = if_loss(model, vocab, world, batch, tf, gen, cfg.max_actions, cfg.extra_actions)
        else:
            loss, stats = ig_loss(model, vocab, world, batch, cfg.label_smoothing)
        opt.zero_grad(set_to_none=True)
        loss.backward()
        torch.nn.utils.clip_grad_norm_(model.parameters(), cfg.grad_clip)
        opt.step()
        for k, v in stats.items():
            running.setdefault(k, []).append(v)
        bar.update(1)
        done = step + 1
        if done % cfg.log_every == 0 or done == cfg.total_steps:
            rec = {"step": done, "stage": cfg.stage_at(step).name, "lr": _lr_at(cfg, step),
                   "elapsed_s": round(time.time() - t0, 1), **{k: round(float(np.mean(v)), 4) for k, v in running.items()}}
            running = {}
            _append_log(log_path, rec, log)
            bar.set_postfix({k: v for k, v in rec.items() if k.endswith(("loss", "acc"))})
        if done % cfg.eval_every == 0 or done == cfg.total_steps:
            model.eval()
            rec = {"step": done, "eval": {s: quick_eval(agent, world, s, eps, tasks) for s, eps in evals.items()}}
            model.train()
            _append_log(log_path, rec, log)
            final_eval = rec["eval"]
        if done % cfg.checkpoint_every == 0 and done < cfg.total_steps:
            _save_training_checkpoint(out / f"checkpoint-{done}", agent, opt, cfg, done)
    bar.close()
    model.eval()
    if start >= cfg.total_steps:     # resumed a finished run: measure it now
        final_eval = {s: quick_eval(agent, world, s, eps, tasks) for s, eps in evals.items()}
    agent.metadata.update(_metadata(cfg, cfg.total_steps, world, final_eval))
    final = out / "final"
    agent.save(final, overwrite=True)
    for old in out.glob("checkpoint-*"):
        shutil.rmtree(old)
    return LanaAgent.load(final, name=agent.name)


def _eval_subset(world: World, split: str, cfg: TrainConfig) -> list[Episode]:
    eps = world.episodes(split)
    idx = np.random.default_rng([cfg.seed, 7]).permutation(len(eps))[: cfg.eval_episodes]
    return [eps[i] for i in sorted(idx)]


def _metadata(cfg: TrainConfig, steps: int, world: World, metrics: dict | None = None) -> dict:
    from .. import __version__

    return {"recipe": cfg.recipe, "world": world.name, "seed": cfg.seed, "training_steps": steps,
            "train_config": cfg.to_dict(), "metrics": metrics or {}, "package_version": __version__,
            "torch_version": torch.__version__}


def _save_training_checkpoint(path: Path, agent: LanaAgent, opt, cfg: TrainConfig, step: int) -> None:
    agent.metadata.update({"recipe": cfg.recipe, "world": cfg.world, "seed": cfg.seed, "training_steps": step,
                           "train_config": cfg.to_dict()})
    agent.save(path)
    tmp = path / "optimizer.pt.tmp"
    torch.save(opt.state_dict(), tmp)
    os.replace(tmp, path / "optimizer.pt")
    for old in path.parent.glob("checkpoint-*"):
        if old != path:
            shutil.rmtree(old)


def _latest_checkpoint(out: Path) -> Path | None:
    cks = sorted(out.glob("checkpoint-*"), key=lambda p: int(p.name.split("-")[1]) if p.name.split("-")[1].isdigit() else -1)
    return cks[-1] if cks else None


def _append_log(path: Path, rec: dict, log: Callable[[dict], None] | None) -> None:
    with open(path, "a") as f:
        f.write(json.dumps(rec) + "\n")
    if log is not None:
        log(rec)



def _scaled(cfg: TrainConfig, steps: int | None) -> TrainConfig:
    if steps:
        scale = steps / cfg.total_steps
        cfg.stages = [Stage(s.name, max(1, round(s.steps * scale)), s.ig_if_ratio, s.teacher_forcing)
                      for s in cfg.stages]
    return cfg


def train_recipes(recipes: Sequence[str], world: str = "toy", out_dir: str | os.PathLike = "out/train",
                  seed: int = 0, steps: int | None = None, jobs: int = 1, threads: int | None = None,
                  ship: bool = False, restart: bool = False, progress: bool = True,
                  echo: Callable[[str], None] = print) -> dict[str, bool]:
    """Train several recipes (in `jobs` parallel processes, one torch thread each) and optionally ship
    the final agents into the package (`lana_explain/agents/{recipe}`). Returns {recipe: succeeded}."""
    import subprocess
    import sys

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    if len(recipes) > 1 and jobs > 1:
        cmd = [sys.executable, "-m", "lana_explain.cli", "train", "--world", world, "--out", str(out),
               "--seed", str(seed), "--threads", "1", "--jobs", "1", "--no-progress"]
        cmd += (["--ship"] if ship else []) + (["--restart"] if restart else []) + \
            (["--steps", str(steps)] if steps else [])
        pending, running, status = list(recipes), [], {}
        while pending or running:
            while pending and len(running) < jobs:
                r = pending.pop(0)
                log = open(out / f"{r}.stdout.log", "w")
                echo(f"training {r} in a subprocess (log: {out / (r + '.stdout.log')})")
                running.append((r, subprocess.Popen(cmd + ["--recipe", r], stdout=log, stderr=subprocess.STDOUT), log))
            for item in list(running):
                r, proc, log = item
                if proc.poll() is None:
                    continue
                running.remove(item)
                log.close()
                status[r] = proc.returncode == 0
                echo(f"{r}: {'done' if status[r] else f'FAILED (exit {proc.returncode}), see the log'}")
            time.sleep(1.0)
        return status
    if threads:
        torch.set_num_threads(threads)
    status = {}
    for r in recipes:
        cfg = _scaled(TrainConfig(recipe=r, world=world, seed=seed), steps)
        agent = train(cfg, out / r, resume=not restart, progress=progress,
                      log=None if progress else (lambda rec: echo(json.dumps(rec))))
        echo(f"{r}: final agent in {out / r / 'final'}; metrics {json.dumps(agent.metadata.get('metrics'))}")
        if ship:
            from .agent import shipped_agent_dir

            dest = shipped_agent_dir(r)
            tmp = dest.with_name(dest.name + ".tmp")
            if tmp.exists():
                shutil.rmtree(tmp)
            shutil.copytree(out / r / "final", tmp)
            if dest.exists():
                shutil.rmtree(dest)
            os.replace(tmp, dest)
            echo(f"{r}: shipped to {dest}")
        status[r] = True
    return status
