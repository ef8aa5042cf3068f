"""Training of LANA (instruction following IF + instruction generation IG), as in the paper (§3.2, §4).

One task per mini-batch, drawn from the stage's IG:IF ratio. Recipes (`RECIPES`):

- `pretrain`: the shared joint pre-training, IG:IF 4:1, teacher forcing; trained once, saved with its
  optimizer state.
- `mt` (LANA_mt): fine-tunes jointly from `pretrain` (IG:IF 1:4, a quarter of the IF batches
  student-forced), then polishes its speaker alone by self-critical training (stage `polish`, objective
  "cider": CIDEr-D rewards of sampled descriptions, D^l and F^l only, `self_critical`).
- `st-follower`, `st-speaker` (LANA_st, §4: "jointly pre-train on the two tasks, but fine-tune on each
  task individually"): fine-tune from the same `pretrain` checkpoint on one task, with exactly as many
  updates of it as `mt` draws in its fine-tuning (st-speaker's include the `polish` stage).
- `scratch-follower`, `scratch-speaker`: one task from a fresh model in both stages, with as many
  updates of it as `mt` draws per stage (the paper's single-task baselines; not LANA_st).

IF loss: imitation of the expert (the next viewpoint on the reference path, else on the shortest path
to the goal, STOP at the goal) under teacher or student forcing (actions sampled from p_t). IG loss:
teacher-forced language-model loss of q_l with BOS/EOS (Eq. 12-13) for D^l given r̄ = E^r(r_1..r_T):
a share `prefix_share` of the routes are prefixes (see `ig_examples`), so that a report of the route
so far describes what happened and claims no stop. On toy worlds `train_recipes` adds
`DEFAULT_AUGMENT_PATHS` generated paths per train house to the data (`augment_paths`; EnvDrop-style
augmentation, written by the toy generator; never a train or val_seen (start, goal) pair).

Every step draws its randomness from (seed, step), so a run resumed from a checkpoint, and a fine-tuning
started from the pre-trained checkpoint, draw the same batches, tasks and samples as one uninterrupted
run (weights agree to float round-off).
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

from ..data.episodes import Episode
from ..data.vocab import Vocabulary
from ..errors import CheckpointError, ConfigError
from ..outdir import OutputDir
from ..progress import progress_bar, status
from ..world.world import World
from .agent import RECIPES, SHIPPED_AGENTS, LanaAgent
from .describe import _pad_routes, path_observations, routes_states
from .follow import FollowRollout, action_targets, instruction_tensors, teacher_actions
from .observation import Observation
from . import self_critical as sc
from .self_critical import TrainingPaths, TruthRoutes, self_critical_loss, speaker_only, truth_loss

__all__ = ["Stage", "parse_stages", "DEFAULT_STAGES", "TRUTH_STAGE", "DEFAULT_AUGMENT_PATHS", "FINETUNED", "recipe_stages",
           "TrainConfig", "train", "train_recipes", "if_loss", "ig_loss", "ig_examples", "prefix_reference",
           "quick_eval", "expand_recipes", "recipe_config", "scaled_stages", "seed_continuation",
           "continued_agent_dir"]

PRETRAIN = "pretrain"
#: recipes that fine-tune from the shared pre-trained checkpoint
FINETUNED = ("mt", "st-follower", "st-speaker")
_SINGLE = {"st-follower": "follow", "st-speaker": "describe", "scratch-follower": "follow",
           "scratch-speaker": "describe"}
_ONLY = {"follow": (0, 1), "describe": (1, 0)}      # IG:IF ratio of a single-task stage


#: IG objectives of a stage; the self-critical ones train the speaker alone
OBJECTIVES = ("xe", "cider", "truth")
SPEAKER_OBJECTIVES = ("cider", "truth")


@dataclass
class Stage:
    """One stage of a schedule: its steps, IG:IF mini-batch ratio, teacher forcing, learning-rate shape,
    IG objective and learning rate.

    ``objective``: "xe" (IG batches: teacher-forced cross-entropy, every module), "cider" (IG batches:
    self-critical CIDEr-D of sampled descriptions, D^l and F^l only, `agent.self_critical`; the stage
    must be IG only, its optimizer state starts fresh and its lr warms up over its first
    `self_critical.WARMUP` steps) or "truth" (the same, rewarded by the claim checker's verdicts and
    CIDEr-D on whole routes, reference prefixes and a follower's routes: `self_critical.truth_loss`).
    ``lr``: the stage's peak learning rate (None: the run's).
    """

    name: str
    steps: int
    ig_if_ratio: tuple[int, int]      # IG : IF mini-batches; (0, 1) = IF only, (1, 0) = IG only
    teacher_forcing: float = 0.5      # share of IF batches that are teacher-forced (else sampled)
    lr_schedule: str = "cosine"       # "constant" (after warm-up) or "cosine" (from lr to 0.05 lr over the stage)
    objective: str = "xe"             # IG objective: "xe", or "cider" / "truth" (self-critical, speaker only)
    lr: float | None = None           # peak learning rate of the stage (None: TrainConfig.lr)

    def __post_init__(self) -> None:
        self.ig_if_ratio = tuple(int(x) for x in self.ig_if_ratio)
        if len(self.ig_if_ratio) != 2 or min(self.ig_if_ratio) < 0 or sum(self.ig_if_ratio) == 0:
            raise ConfigError(f"stage {self.name!r}: field 'ig_if_ratio' must be two non-negative integers, "
                              f"not both 0 (got {self.ig_if_ratio})")
        if self.steps < 1:
            raise ConfigError(f"stage {self.name!r}: field 'steps' must be >= 1 (got {self.steps})")
        if self.lr_schedule not in ("constant", "cosine"):
            raise ConfigError(f"stage {self.name!r}: field 'lr_schedule' must be 'constant' or 'cosine' "
                              f"(got {self.lr_schedule!r})")
        if self.objective not in OBJECTIVES:
            raise ConfigError(f"stage {self.name!r}: field 'objective' must be one of {', '.join(OBJECTIVES)} "
                              f"(got {self.objective!r})")
        if self.objective in SPEAKER_OBJECTIVES and self.ig_if_ratio[1]:
            raise ConfigError(f"stage {self.name!r}: a {self.objective!r} stage trains the speaker alone, its IG:IF ratio must "
                              f"be n:0 (got {self.ig_if_ratio[0]}:{self.ig_if_ratio[1]})")
        if self.lr is not None and (isinstance(self.lr, bool) or not isinstance(self.lr, (int, float))
                                    or not 0.0 < self.lr < 1.0):
            raise ConfigError(f"stage {self.name!r}: field 'lr' must be a number in (0, 1) (got {self.lr!r})")

    #: the text form of a stage
    SPEC = "NAME:STEPS:IG:IF[:TEACHER_FORCING[:LR_SCHEDULE[:OBJECTIVE[:LR]]]]"

    @classmethod
    def parse(cls, spec: str) -> "Stage":
        """A stage from its text form, e.g. ``finetune:4200:1:4:0.75:cosine`` or
        ``polish:600:1:0:1.0:constant:cider:0.0001`` (teacher forcing 0.5, cosine, xe, the run's lr by
        default); ConfigError naming the part that is wrong."""
        parts = spec.split(":")
        if not 4 <= len(parts) <= 8 or not parts[0]:
            raise ConfigError(f"stage {spec!r}: expected {cls.SPEC}, e.g. finetune:4200:1:4:0.75:cosine")
        fields = ("steps", "IG", "IF", "teacher_forcing")
        values = []
        for name, text in zip(fields, parts[1:5]):
            try:
                values.append(float(text) if name == "teacher_forcing" else int(text))
            except ValueError:
                kind = "a number in [0, 1]" if name == "teacher_forcing" else "an integer"
                raise ConfigError(f"stage {spec!r}: {name} must be {kind} (got {text!r})") from None
        if len(values) == 4 and not 0.0 <= values[3] <= 1.0:
            raise ConfigError(f"stage {spec!r}: teacher_forcing must be in [0, 1] (got {values[3]})")
        extra = list(parts[5:7])
        if len(parts) == 8:
            try:
                extra.append(float(parts[7]))
            except ValueError:
                raise ConfigError(f"stage {spec!r}: lr must be a number (got {parts[7]!r})") from None
        return cls(parts[0], values[0], (values[1], values[2]), *values[3:], *extra)

    def spec(self) -> str:
        """The text form `parse` reads back (objective and lr written where they are not the defaults)."""
        ig, if_ = self.ig_if_ratio
        text = f"{self.name}:{self.steps}:{ig}:{if_}:{float(self.teacher_forcing)!r}:{self.lr_schedule}"
        if self.objective != "xe" or self.lr is not None:
            text += f":{self.objective}"
        if self.lr is not None:
            text += f":{float(self.lr)!r}"
        return text


def parse_stages(specs: Sequence[str]) -> list[Stage]:
    """Stages from their text forms (`Stage.parse`); stage 0 is the shared pre-training. Names must differ."""
    stages = [Stage.parse(s) for s in specs]
    names = [s.name for s in stages]
    repeated = sorted({n for n in names if names.count(n) > 1})
    if repeated:
        raise ConfigError(f"stages {specs!r}: each stage needs its own name ({', '.join(repeated)} repeated)")
    return stages


#: generated paths per train house added to the training data by `train_recipes` on toy worlds
DEFAULT_AUGMENT_PATHS = 250

#: the multi-task schedule: stage 0 is the shared pre-training, the rest mt's fine-tuning: IF-heavy, then two
#: 1:1 stages (each restarts the cosine lr; they lift CIDEr with SR kept, docs/history/reship.md, 2026-12-18 15:33), the
#: last self-critical training of the speaker alone (D^l, F^l; lr 5e-5: 1e-4 was no better at 450 steps, unstable
#: by 500). 6,600 steps: about 74 minutes of `train --recipe all --jobs 2` by benchmarks/bench_train.py on AMD EPYC
DEFAULT_STAGES = (Stage("pretrain", 600, (4, 1), 1.0, "constant"), Stage("finetune", 3000, (1, 4), 0.75),
                  Stage("refine1", 1200, (1, 1), 0.75), Stage("refine2", 1200, (1, 1), 0.75),
                  Stage("polish", 600, (1, 0), 1.0, "constant", "cider", 5e-5))


def _draw_task(seed: int, step: int, ratio: tuple[int, int]) -> str:
    ig, if_ = ratio
    if ig == 0 or if_ == 0:
        return "describe" if if_ == 0 else "follow"
    u = np.random.default_rng([seed, step, 1]).random()
    return "describe" if u < ig / (ig + if_) else "follow"


#: the stage the shipped mt continued the default schedule with (docs/agents.md): the speaker alone, rewarded
#: for true claims (self_critical.truth_loss); `train --recipe mt --continue-from shipped --stage ...
#: --stage truth:900:1:0:1.0:constant:truth:5e-05`
TRUTH_STAGE = Stage("truth", 900, (1, 0), 1.0, "constant", "truth", 5e-5)


def recipe_stages(recipe: str, stages: Sequence[Stage] = DEFAULT_STAGES, seed: int = 0) -> list[Stage]:
    """The stage list of a recipe, from mt's `stages` (stage 0 = the shared pre-training).

    `pretrain`: stage 0. `mt`: all. `st-*`: stage 0, then each fine-tuning stage with as many steps
    as mt draws of the task there (same seed), one task only. `scratch-*`: every stage cut that way.
    """
    if recipe not in RECIPES:
        raise ConfigError(f"unknown recipe {recipe!r} (one of {', '.join(RECIPES)})")
    stages = [Stage(**asdict(s)) for s in stages]
    if recipe == PRETRAIN:
        return stages[:1]
    if recipe == "mt":
        return stages
    task, out, offset = _SINGLE[recipe], [], 0
    for j, s in enumerate(stages):
        n = sum(_draw_task(seed, offset + i, s.ig_if_ratio) == task for i in range(s.steps))
        offset += s.steps
        if j == 0 and recipe in FINETUNED:
            out.append(s)
        elif n or j == 0:       # a stage that draws none of this task (e.g. a speaker-only one) is left out
            out.append(Stage(s.name, max(1, n), _ONLY[task], s.teacher_forcing, s.lr_schedule, s.objective, s.lr))
    return out


@dataclass
class TrainConfig:
    """Everything that decides a training run (saved with every checkpoint; a resume must match it)."""

    recipe: str = "mt"
    world: str = "toy"
    features: str | None = None       # HDF5 view features of an r2r world (default: DIR/features.hdf5)
    split: str = "train"
    augment_paths: int = 0            # toy worlds: further paths per train house (toy2_augmented_episodes)
    preset: str = "tiny"
    stages: list[Stage] | None = None   # default: recipe_stages(recipe, seed=seed)
    pretrained: str | None = None     # fine-tuning: the `pretrain` checkpoint to start from
    prefix_share: float = 0.5         # IG routes that are prefixes (episodes with sub-instructions only)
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
            self.stages = recipe_stages(self.recipe, seed=self.seed)
        self.stages = [s if isinstance(s, Stage) else Stage(**{**s, "steps": int(s["steps"])}) for s in self.stages]
        if self.preset not in ("tiny", "paper"):
            raise ConfigError(f"unknown model preset {self.preset!r} (tiny or paper)")
        if int(self.augment_paths) != self.augment_paths or not 0 <= self.augment_paths <= 999:
            raise ConfigError(f"TrainConfig field 'augment_paths' must be an integer in [0, 999], "
                              f"got {self.augment_paths!r}")
        if not 0.0 <= self.prefix_share <= 1.0:
            raise ConfigError(f"TrainConfig field 'prefix_share' must be in [0, 1], got {self.prefix_share!r}")

    @property
    def total_steps(self) -> int:
        return sum(s.steps for s in self.stages)

    def stage_bounds(self, step: int) -> tuple[Stage, int, int]:
        """The stage of `step` with its first and one-past-last step."""
        n = 0
        for s in self.stages:
            if step < n + s.steps:
                return s, n, n + s.steps
            n += s.steps
        s = self.stages[-1]
        return s, n - s.steps, n

    def stage_at(self, step: int) -> Stage:
        return self.stage_bounds(step)[0]

    def task_at(self, step: int) -> str:
        """The task of mini-batch `step`: drawn from its stage's IG:IF ratio (seeded by step)."""
        return _draw_task(self.seed, step, self.stage_at(step).ig_if_ratio)

    def to_dict(self) -> dict:
        d = asdict(self)
        d["stages"] = [asdict(s) for s in self.stages]
        for s in d["stages"]:
            s["ig_if_ratio"] = list(s["ig_if_ratio"])
        return d

    @classmethod
    def from_dict(cls, d: dict) -> "TrainConfig":
        return cls(**d)


#: fields a fine-tuning must share with the pre-training it starts from
_SHARED_FIELDS = ("world", "features", "split", "augment_paths", "preset", "prefix_share", "batch_size", "lr",
                  "weight_decay", "warmup_steps", "label_smoothing", "grad_clip", "seed", "max_actions", "extra_actions",
                  "model_overrides")


# ---------------------------------------------------------------------------------------------- losses
def if_loss(model, vocab, world: World, episodes: Sequence[Episode], teacher_forcing: bool,
            generator: torch.Generator | None = None, max_actions: int = 15, extra_actions: int | None = None
            ) -> tuple[torch.Tensor, dict]:
    """Imitation of the expert's next action; teacher-forced or with sampled (student) actions.

    `extra_actions` caps each sampled episode at its reference length + that many actions (at most
    `max_actions`): a lost agent's later steps cost compute and teach little.
    """
    from ..model.lana import action_loss

    targets_per_step: list[torch.Tensor] = []

    def policy(logits: torch.Tensor, rollout: FollowRollout) -> torch.Tensor:
        tgt = action_targets(rollout.current_observations, teacher_actions(world, rollout),
                             logits.shape[-1] - 1).to(logits.device)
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
            total = total + action_loss(lg, tg, reduction="sum")
            count += len(tg)
            correct += int((lg.argmax(-1) == tg).sum())
    loss = total / max(count, 1)
    return loss, {"if_loss": float(loss.detach()) if count else 0.0, "if_acc": correct / max(count, 1)}


def prefix_reference(episode: Episode, moves: int) -> str | None:
    """The reference of the route's first `moves` moves: the sub-instructions it has completed.

    A sub-instruction (path indices start..end) is completed after `end` moves. Inside a leg the
    prefix is described up to its last completed sub-instruction; the partial leg is left out (it
    would otherwise have to be described by words of a leg not yet walked). None where no
    sub-instruction is completed, where the episode has no alignment (real R2R), or for the whole
    route (`moves` = len(path) - 1: its reference is the full instruction, stop clause included).
    """
    subs = episode.sub_instructions
    if not subs or not 1 <= moves < len(episode.path) - 1:
        return None
    done = [s.text for s in subs if s.end <= moves]
    return " ".join(done) if done else None


@dataclass
class IGExample:
    """One IG training pair: a route (O_t and action tokens, as `path_observations`) and its words."""

    observations: list[Observation]
    actions: list[int]
    text: str
    prefix: bool

    @property
    def moves(self) -> int:
        return sum(a >= 0 for a in self.actions)


def ig_examples(world: World, episodes: Sequence[Episode], prefix_share: float = 0.0,
                rng: np.random.Generator | None = None) -> list[IGExample]:
    """IG routes and targets: with probability `prefix_share` (per episode with a sub-instruction
    alignment) a prefix of t moves, t uniform over the moves that complete at least one
    sub-instruction and stop short of the goal, as a rollout's route so far (r_1..r_t of the moves, no
    STOP state) with `prefix_reference` as target; else the whole route (STOP state last) and the full
    instruction."""
    rng = rng if rng is not None else np.random.default_rng(0)
    out = []
    for e in episodes:
        n = len(e.path) - 1
        ends = [s.end for s in e.sub_instructions or () if 1 <= s.end < n]
        if ends and prefix_share > 0 and rng.random() < prefix_share:
            t = int(rng.integers(min(ends), n))
            obs, acts = path_observations(world, e.scan, e.path[: t + 1], e.heading, stop=False)
            out.append(IGExample(obs, acts, prefix_reference(e, t), True))
        else:
            obs, acts = path_observations(world, e.scan, e.path, e.heading)
            out.append(IGExample(obs, acts, e.instruction, False))
    return out


def ig_loss(model, vocab, world: World, episodes: Sequence[Episode], label_smoothing: float = 0.0,
            prefix_share: float = 0.0, rng: np.random.Generator | None = None) -> tuple[torch.Tensor, dict]:
    """Teacher-forced language-model loss of D^l (BOS ... EOS) given r̄ of each route (`ig_examples`)."""
    examples = ig_examples(world, episodes, prefix_share, rng)
    states = routes_states(model, [(x.observations, x.actions) for x in examples])
    loss, acc = teacher_forced_loss(model, vocab, states, [x.text for x in examples], label_smoothing)
    return loss, {"ig_loss": float(loss.detach()), "ig_acc": acc,
                  "ig_prefix": sum(x.prefix for x in examples) / max(len(examples), 1)}


def teacher_forced_loss(model, vocab, states: Sequence[torch.Tensor], texts: Sequence[str],
                        label_smoothing: float = 0.0) -> tuple[torch.Tensor, float]:
    """D^l's cross-entropy of `texts` (BOS ... EOS) given r̄ of each route (`states`: (T_i, d) each), and
    the next-word accuracy."""
    from ..model.lana import word_loss

    route, mask = _pad_routes(states)
    enc = model.encode_route(route, mask)
    cfg = model.config
    inp, tgt = instruction_tensors(vocab, list(texts), cfg.max_words, cfg.pad_id, decoder=True, device=route.device)
    out = model.decode_words(inp, enc.hidden, enc.mask)
    loss = word_loss(out.logits, tgt, pad_id=cfg.pad_id, label_smoothing=label_smoothing)
    with torch.no_grad():
        valid = tgt != cfg.pad_id
        acc = float((out.logits.argmax(-1)[valid] == tgt[valid]).float().mean())
    return loss, acc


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
    """Linear warm-up over the first `warmup_steps` steps of the run (and over the first
    `self_critical.WARMUP` of a 'cider' stage, whose optimizer state starts fresh), then per stage:
    constant, or a cosine from the peak to 0.05 of it over the stage (what is left of it after the warm-up).
    The peak is the stage's `lr`, else the run's."""
    from .self_critical import WARMUP

    stage, first, end = cfg.stage_bounds(step)
    peak = cfg.lr if stage.lr is None else stage.lr
    warm_from, warm = (first, WARMUP) if stage.objective in SPEAKER_OBJECTIVES else (0, cfg.warmup_steps)
    if step - warm_from < warm:
        return peak * (step - warm_from + 1) / warm
    if stage.lr_schedule == "constant":
        return peak
    first = max(first, warm_from + warm)
    p = (step - first) / max(end - first, 1)
    return peak * (0.05 + 0.95 * 0.5 * (1 + math.cos(math.pi * min(p, 1.0))))


def _build_model(cfg: TrainConfig, vocab: Vocabulary, view_dim: int):
    from ..model.lana import LanaConfig, LanaModel

    make = LanaConfig.tiny if cfg.preset == "tiny" else LanaConfig.paper
    mcfg = make(len(vocab), view_dim=view_dim, **cfg.model_overrides)
    return LanaModel(mcfg)


def _optimizer(model, cfg: TrainConfig, opt_file: Path | None, device) -> torch.optim.AdamW:
    """AdamW over the model with its saved state; D^l's route-end embedding ε (if any) in a group of its own at
    `self_critical.ROUTE_END_LR_SCALE` times the lr (a state saved before ε existed has one group: ε joins it
    after the load, with fresh moments)."""
    route_end = model.language_decoder.route_end_embedding
    own = [] if route_end is None else list(route_end.parameters())
    rest = [p for p in model.parameters() if all(p is not q for q in own)]
    opt = torch.optim.AdamW(rest, lr=cfg.lr, weight_decay=cfg.weight_decay)
    state = torch.load(opt_file, map_location=device, weights_only=True) \
        if opt_file is not None and opt_file.is_file() else None
    if own and (state is None or len(state["param_groups"]) == 2):
        _add_route_end_group(opt, route_end)
        own = []
    if state is not None:
        opt.load_state_dict(state)
    if own:
        _add_route_end_group(opt, route_end)
    return opt


def _add_route_end_group(opt, route_end) -> None:
    """ε's own group: the lr of every step after it exists times `self_critical.ROUTE_END_LR_SCALE` (it
    starts at zero), no weight decay."""
    opt.add_param_group({"params": list(route_end.parameters()), "lr_scale": sc.ROUTE_END_LR_SCALE,
                         "lr": opt.param_groups[0]["lr"] * sc.ROUTE_END_LR_SCALE, "weight_decay": 0.0})


def _pretrained_start(cfg: TrainConfig, device):
    """Model, vocabulary, optimizer-state file, start step and identity of `cfg.pretrained`."""
    from ..model.checkpoint import checkpoint_digest, load_checkpoint

    pre = Path(cfg.pretrained)
    model, vocab, meta = load_checkpoint(pre, device=device)
    saved = meta.get("train_config")
    if not isinstance(saved, dict):
        raise CheckpointError(f"{pre}: metadata has no field 'train_config' (not a training checkpoint)")
    saved = TrainConfig.from_dict(saved)
    for name in _SHARED_FIELDS:
        if getattr(saved, name) != getattr(cfg, name):
            raise CheckpointError(f"{pre}: pre-trained with {name} = {getattr(saved, name)!r}, the fine-tuning "
                                  f"asks for {getattr(cfg, name)!r}")
    n = len(saved.stages)
    mine = cfg.to_dict()["stages"]
    if saved.to_dict()["stages"] != mine[:n] or n >= len(mine):
        raise CheckpointError(f"{pre}: its stages {[s.name for s in saved.stages]} are not the first stages of "
                              f"recipe {cfg.recipe}'s {[s.name for s in cfg.stages]}")
    start = int(meta.get("training_steps", -1))
    if start != saved.total_steps:
        raise CheckpointError(f"{pre}: field 'training_steps' is {start}, its stages have {saved.total_steps} "
                              "(an unfinished pre-training)")
    info = {"path": str(pre), "digest": checkpoint_digest(pre), "recipe": meta.get("recipe"),
            "training_steps": start}
    return model, vocab, pre / "optimizer.pt", start, info


def train(cfg: TrainConfig, out_dir: str | os.PathLike, world: World | None = None, resume: bool = True,
          progress: bool = True, eval_splits: Sequence[str] = ("val_seen", "val_unseen"),
          log: Callable[[dict], None] | None = None, device: str | torch.device = "cpu") -> LanaAgent:
    """Train one recipe; checkpoints go to `out_dir/checkpoint-{step}`, the final agent to `out_dir/final`.

    With `resume`, a finished run (`final` with this config) is returned as it is and the latest
    checkpoint in `out_dir` is continued (weights, optimizer, step). With `cfg.pretrained` a new run
    starts from that checkpoint (weights, vocabulary, optimizer state, step count); the agent's metadata
    field "pretrained" names it by path and digest. The model and every batch live on `device`.
    """
    from ..model.checkpoint import load_checkpoint
    from ..world import load_world

    out_dir = OutputDir(out_dir, "the training directory").create()
    out = out_dir.path
    final = out / "final"
    if resume and final.is_dir():
        done = LanaAgent.load(final)
        if TrainConfig.from_dict(done.metadata.get("train_config", {})).to_dict() != cfg.to_dict():
            raise CheckpointError(f"{final}: a finished run with another training config; use another out_dir "
                                  "or resume=False (train --restart)")
        done.model.to(device)
        return done
    with progress_bar(desc=f"train {cfg.recipe}: preparing", disable=not progress, bar_format="{desc} {elapsed}{postfix}") as prep:
        say = status(prep)
        if world is None:
            say(f"loading world {cfg.world}")
            world = load_world(cfg.world, features=cfg.features)
        if world.features is None:
            raise ConfigError(f"world {world.name}: no view features to train on (an r2r world needs DIR/features.hdf5 "
                              "or --features FILE)")
        train_eps = world.episodes(cfg.split)
        if cfg.augment_paths:
            from ..world.toy2.world import toy2_augmented_episodes
            say(f"generating {cfg.augment_paths} paths per train house")
            train_eps = train_eps + toy2_augmented_episodes(world, cfg.augment_paths)
        if hasattr(world.features, "cache_all"):
            say("computing the view features")
            world.features.cache_all()      # lazily computed features (toy houses): keep them for the run
        say("building the model and its optimizer")
        torch.manual_seed(cfg.seed)
        start, opt_file, carried = 0, None, {}
        latest = _latest_checkpoint(out) if resume else None
        if latest is not None:
            model, vocab, meta = load_checkpoint(latest, device=device)
            saved = TrainConfig.from_dict(meta["train_config"])
            if saved.to_dict() != cfg.to_dict():
                raise CheckpointError(f"{latest}: saved training config differs from the requested one; "
                                      "use another out_dir or resume=False")
            start, opt_file = int(meta["training_steps"]), latest / "optimizer.pt"
            carried = {k: meta[k] for k in ("pretrained", "continued_from") if meta.get(k)}
        elif cfg.pretrained:
            model, vocab, opt_file, start, pretrained = _pretrained_start(cfg, device)
            carried = {"pretrained": pretrained}
        else:       # a fresh model (a fine-tuned recipe without `pretrained` runs its own stage 0)
            vocab = Vocabulary.build(e.instruction for e in train_eps)
            model = _build_model(cfg, vocab, world.features.dim).to(device)
        if model.config.view_dim != world.features.dim:
            raise ConfigError(f"world {world.name}: features have view_dim {world.features.dim}, the model "
                              f"{model.config.view_dim}")
        opt = _optimizer(model, cfg, opt_file, device)
        agent = LanaAgent(model, vocab, name=f"LANA_{cfg.recipe}", recipe=cfg.recipe, metadata=carried or None)
        tasks = RECIPES[cfg.recipe]
        log_path = out_dir.file("train_log.jsonl")       # never appended through a symlink
        say("choosing the evaluation episodes")
        evals = {s: _eval_subset(world, s, cfg) for s in eval_splits if s in world.splits}
        prep.set_postfix_str("ready", refresh=True)
    with progress_bar(total=cfg.total_steps, initial=start, desc=f"train {cfg.recipe}", disable=not progress) as bar:
        return _train_steps(cfg, out, world, agent, opt, vocab, train_eps, evals, tasks, start, log_path, log, device,
                            bar, status(bar))


def _train_steps(cfg: TrainConfig, out: Path, world: World, agent: LanaAgent, opt, vocab: Vocabulary,
                 train_eps: list[Episode], evals: dict, tasks, start: int, log_path: Path,
                 log: Callable[[dict], None] | None, device, bar, say: Callable[[str], None]) -> LanaAgent:
    """The steps of `train` from `start`, then the final evaluation, calibration and saving; `bar` (a
    ticking progress bar) and `say` (its status) show every phase."""
    model = agent.model
    t0 = time.time()
    running: dict[str, list[float]] = {}
    final_eval: dict = {}
    paths = None                     # the split's paths and CIDEr-D reward, built by the first 'cider' step
    truth_routes = None              # the truth stage's routes and reward, built by its first step
    model.train()
    for step in range(start, cfg.total_steps):
        torch.manual_seed(cfg.seed * 1_000_003 + step)
        rng = np.random.default_rng([cfg.seed, step, 0])
        batch = [train_eps[i] for i in rng.choice(len(train_eps), size=min(cfg.batch_size, len(train_eps)),
                                                  replace=False)]
        task = cfg.task_at(step)
        stage, stage_start, _ = cfg.stage_bounds(step)
        for g in opt.param_groups:
            g["lr"] = _lr_at(cfg, step) * g.get("lr_scale", 1.0)
        if task == "follow":
            tf = bool(rng.random() < stage.teacher_forcing)
            gen = torch.Generator(device=device).manual_seed(int(rng.integers(2**31)))
            loss, stats = if_loss(model, vocab, world, batch, tf, gen, cfg.max_actions, cfg.extra_actions)
        elif stage.objective == "cider":
            if step == stage_start:
                opt.state.clear()        # the stage's own optimizer state (a run continued here has none)
            if paths is None:
                say("building the training paths and their CIDEr-D references")
                paths = TrainingPaths(world, world.episodes(cfg.split))
            keys = [paths.keys[i] for i in rng.choice(len(paths), size=min(max(cfg.batch_size // 2, 1), len(paths)),
                                                      replace=False)]
            gen = torch.Generator().manual_seed(int(rng.integers(2**31)))
            with speaker_only(model):
                loss, stats = self_critical_loss(model, vocab, paths, keys, gen)
        elif stage.objective == "truth":
            if step == stage_start:
                opt.state.clear()
                if sc.ROUTE_END_POSITIONS and not model.config.route_end_positions:
                    _add_route_end_group(opt, model.add_route_end_embedding(sc.ROUTE_END_POSITIONS))
            if truth_routes is None:
                say("building the truth stage's routes (a follower's rollouts included)")
                truth_routes = TruthRoutes(world, world.episodes(cfg.split),
                                           follower=model if "follow" in tasks else None, vocab=vocab, seed=cfg.seed)
            gen = torch.Generator().manual_seed(int(rng.integers(2**31)))
            routes = truth_routes.draw(np.random.default_rng([cfg.seed, step, 3]), max(cfg.batch_size // 2, 1))
            with speaker_only(model):
                loss, stats = truth_loss(model, vocab, truth_routes, routes, gen, label_smoothing=cfg.label_smoothing,
                                         seed=(cfg.seed, step))
        else:
            loss, stats = ig_loss(model, vocab, world, batch, cfg.label_smoothing, cfg.prefix_share,
                                  np.random.default_rng([cfg.seed, step, 2]))
        opt.zero_grad(set_to_none=True)
        loss.backward()
        torch.nn.utils.clip_grad_norm_(model.parameters(), cfg.grad_clip)
        opt.step()
        for k, v in stats.items():
            running.setdefault(k, []).append(v)
        bar.update(1)
        done = step + 1
        if done % cfg.log_every == 0 or done == cfg.total_steps:
            rec = {"step": done, "stage": stage.name, "lr": _lr_at(cfg, step),
                   "elapsed_s": round(time.time() - t0, 1), **{k: round(float(np.mean(v)), 4) for k, v in running.items()}}
            running = {}
            _append_log(log_path, rec, log)
            bar.set_postfix({k: v for k, v in rec.items() if k.endswith(("loss", "acc"))})
        if done % cfg.eval_every == 0 or done == cfg.total_steps:
            say(f"quick evaluation on {', '.join(f'{len(e)} {s}' for s, e in evals.items())} episodes")
            model.eval()
            rec = {"step": done, "eval": {s: quick_eval(agent, world, s, eps, tasks) for s, eps in evals.items()}}
            model.train()
            _append_log(log_path, rec, log)
            final_eval = rec["eval"]
        if done % cfg.checkpoint_every == 0 and done < cfg.total_steps:
            say(f"saving checkpoint-{done}")
            _save_training_checkpoint(out / f"checkpoint-{done}", agent, opt, cfg, done)
    model.eval()
    if start >= cfg.total_steps:     # resumed a finished run: measure it now
        say("quick evaluation of the finished run")
        final_eval = {s: quick_eval(agent, world, s, eps, tasks) for s, eps in evals.items()}
    agent.metadata.update(_metadata(cfg, cfg.total_steps, world, final_eval), training_episodes=len(train_eps))
    agent.metadata.pop("hesitation", None)          # a continued agent's thresholds describe its old follower
    if "follow" in tasks and "val_seen" in evals:   # what is unusual for this agent (agent.calibration)
        from .calibration import hesitation_thresholds

        say(f"calibrating hesitation on {len(evals['val_seen'])} val_seen episodes")
        agent.metadata["hesitation"] = hesitation_thresholds(agent, world, episodes=evals["val_seen"])
    final = out / "final"
    say(f"saving {final}")
    agent.save(final, overwrite=True)
    if cfg.recipe == PRETRAIN:       # fine-tunings continue its optimizer state
        _save_optimizer(final / "optimizer.pt", opt)
    for old in out.glob("checkpoint-*"):
        shutil.rmtree(old)
    loaded = LanaAgent.load(final, name=agent.name)
    loaded.model.to(device)
    say("done")
    return loaded


def _eval_subset(world: World, split: str, cfg: TrainConfig) -> list[Episode]:
    eps = world.episodes(split)
    idx = np.random.default_rng([cfg.seed, 7]).permutation(len(eps))[: cfg.eval_episodes]
    return [eps[i] for i in sorted(idx)]


def _metadata(cfg: TrainConfig, steps: int, world: World, metrics: dict | None = None) -> dict:
    from .. import __version__

    return {"recipe": cfg.recipe, "world": world.name, "seed": cfg.seed, "training_steps": steps,
            "train_config": cfg.to_dict(), "metrics": metrics or {}, "package_version": __version__,
            "torch_version": torch.__version__}


def _save_optimizer(path: Path, opt) -> None:
    tmp = path.with_name(path.name + ".tmp")
    torch.save(opt.state_dict(), tmp)
    os.replace(tmp, path)


def _save_training_checkpoint(path: Path, agent: LanaAgent, opt, cfg: TrainConfig, step: int) -> None:
    agent.metadata.update({"recipe": cfg.recipe, "world": cfg.world, "seed": cfg.seed, "training_steps": step,
                           "train_config": cfg.to_dict()})
    agent.save(path)
    _save_optimizer(path / "optimizer.pt", opt)
    for old in path.parent.glob("checkpoint-*"):
        if old != path:
            shutil.rmtree(old)


def _latest_checkpoint(out: Path) -> Path | None:
    cks = sorted(out.glob("checkpoint-*"), key=lambda p: int(p.name.split("-")[1]) if p.name.split("-")[1].isdigit() else -1)
    return cks[-1] if cks else None


def _append_log(path: Path, rec: dict, log: Callable[[dict], None] | None) -> None:
    with OutputDir(path.parent, "the training directory").open_append(path.name) as f:
        f.write((json.dumps(rec) + "\n").encode())
    if log is not None:
        log(rec)


def scaled_stages(steps: int | None, stages: Sequence[Stage] | None = None) -> list[Stage]:
    """mt's stages (default DEFAULT_STAGES) with `steps` in all, in their proportions (at least 1 step per stage)."""
    stages = [Stage(**asdict(s)) for s in (DEFAULT_STAGES if stages is None else stages)]
    if steps:
        total = sum(s.steps for s in stages)
        for s in stages:
            s.steps = max(1, round(s.steps * steps / total))
    return stages


def recipe_config(recipe: str, out_dir: str | os.PathLike, steps: int | None = None,
                  stages: Sequence[Stage] | None = None, **fields) -> TrainConfig:
    """The TrainConfig of `recipe` as `train_recipes` runs it: mt's schedule (`stages`, default
    DEFAULT_STAGES) scaled to `steps`; the fine-tuned recipes start from `out_dir/pretrain/final`
    unless `pretrained` is given."""
    seed = fields.get("seed", 0)
    stages = recipe_stages(recipe, scaled_stages(steps, stages), seed=seed)
    if recipe in FINETUNED and not fields.get("pretrained"):
        fields["pretrained"] = str(Path(out_dir) / PRETRAIN / "final")
    if recipe not in FINETUNED:
        fields.pop("pretrained", None)
    return TrainConfig(recipe=recipe, stages=stages, **fields)


def expand_recipes(spec: str) -> list[str]:
    """`all` (pretrain, mt, st-follower, st-speaker), `ablations` (scratch-*) or a comma list."""
    out: list[str] = []
    for part in spec.split(","):
        part = part.strip()
        names = [PRETRAIN, *FINETUNED] if part == "all" else \
            [r for r in RECIPES if r.startswith("scratch-")] if part == "ablations" else [part]
        for r in names:
            if r not in RECIPES:
                raise ConfigError(f"unknown recipe {r!r} (one of {', '.join(RECIPES)}, all or ablations)")
            if r not in out:
                out.append(r)
    return out


def train_recipes(recipes: Sequence[str], world: str = "toy", out_dir: str | os.PathLike = "out/train",
                  seed: int = 0, steps: int | None = None, jobs: int = 1, threads: int | None = None,
                  ship: bool = False, restart: bool = False, progress: bool = True,
                  echo: Callable[[str], None] = print, device: str = "cpu", features: str | None = None,
                  preset: str = "tiny", pretrained: str | None = None, model_overrides: dict | None = None,
                  prefix_share: float | None = None, augment_paths: int | None = None,
                  stages: Sequence[Stage] | None = None, continue_from: str | None = None) -> dict[str, bool]:
    """Train several recipes and optionally ship mt / st-follower / st-speaker into the package
    (`lana_explain/agents/{recipe}`). Returns {recipe: succeeded}.

    The fine-tuned recipes need the shared pre-training: it is trained first, once, in this process
    (`out_dir/pretrain`; with `jobs` torch threads), unless `pretrained` names a checkpoint. The other
    recipes then train in `jobs` parallel processes (one torch thread each) or one after the other.
    `augment_paths` (default: DEFAULT_AUGMENT_PATHS on toy worlds, 0 elsewhere) adds generated paths
    of the train houses to the training data of every recipe. `stages`: mt's schedule (default
    DEFAULT_STAGES; stage 0 the shared pre-training), from which every recipe's is derived (`recipe_stages`).
    `continue_from` ("shipped" or an earlier run's `out_dir`): each fine-tuned recipe starts from that
    finished agent and runs only the stages it has not (`seed_continuation`); no pre-training runs.
    """
    import subprocess
    import sys

    from ..world import TOY_KINDS

    toy = world.split(":")[0] in TOY_KINDS
    if augment_paths is None:
        augment_paths = DEFAULT_AUGMENT_PATHS if toy else 0
    if augment_paths and not toy:
        raise ConfigError(f"--augment-paths {augment_paths}: generated training paths exist for toy worlds only, "
                          f"not {world!r}")
    recipes = list(recipes)
    if stages is not None and len(stages) < 2 and any(r in FINETUNED for r in recipes):
        raise ConfigError(f"stages {[s.spec() for s in stages]}: stage 0 is the shared pre-training, the fine-tuned "
                          f"recipes ({', '.join(FINETUNED)}) need at least one stage after it")
    out = OutputDir(out_dir).create().path
    fields = dict(world=world, features=features, preset=preset, seed=seed, augment_paths=augment_paths)
    if model_overrides:
        fields["model_overrides"] = {"dropout": 0.0, **model_overrides}
    if prefix_share is not None:
        fields["prefix_share"] = prefix_share
    status: dict[str, bool] = {}
    log_fn = None if progress else (lambda rec: echo(json.dumps(rec)))
    if continue_from is not None:
        recipes = [r for r in recipes if r != PRETRAIN]      # the agents hold it already
        others = [r for r in recipes if r not in FINETUNED]
        if others or restart:
            raise ConfigError(f"--continue-from continues finished {', '.join(FINETUNED)} agents"
                              + (f", not {', '.join(others)}" if others else "; it cannot be combined with --restart"))
        for r in recipes:
            cfg = recipe_config(r, out, steps, stages, pretrained=pretrained, **fields)
            seeded = seed_continuation(cfg, continued_agent_dir(continue_from, r), out / r)
            if seeded is not None:
                echo(f"{r}: continues {continued_agent_dir(continue_from, r)} from step {seeded.name.split('-')[1]}")
        pretrained = pretrained or str(out / PRETRAIN / "final")     # named in the configs, never read on resume
    if pretrained is None and (PRETRAIN in recipes or any(r in FINETUNED for r in recipes)):
        if threads or jobs > 1:
            torch.set_num_threads(threads or jobs)
        cfg = recipe_config(PRETRAIN, out, steps, stages, **fields)
        agent = train(cfg, out / PRETRAIN, resume=not restart, progress=progress, log=log_fn, device=device)
        echo(f"{PRETRAIN}: shared pre-trained checkpoint {out / PRETRAIN / 'final'} (digest {agent.digest[:12]})")
        status[PRETRAIN] = True
    rest = [r for r in recipes if r != PRETRAIN]
    if len(rest) > 1 and jobs > 1:
        pre = pretrained or str(out / PRETRAIN / "final")
        cmd = [sys.executable, "-m", "lana_explain.cli", "train", "--world", world, "--out", str(out),
               "--seed", str(seed), "--threads", "1", "--jobs", "1", "--no-progress", "--device", device,
               "--preset", preset, "--pretrained", pre, "--augment-paths", str(augment_paths)]
        cmd += (["--ship"] if ship else []) + (["--restart"] if restart else []) + \
            (["--steps", str(steps)] if steps else []) + (["--features", features] if features else []) + \
            (["--prefix-share", str(prefix_share)] if prefix_share is not None else [])
        for s in stages or ():
            cmd += ["--stage", s.spec()]
        for k, v in (model_overrides or {}).items():
            cmd += ["--model", f"{k}={v}"]
        totals = {r: recipe_config(r, out, steps, stages, pretrained=pre, **fields).total_steps for r in rest}
        pending, running = list(rest), []
        with progress_bar(total=sum(totals.values()), desc=f"train {', '.join(rest)}", disable=not progress,
                          unit="step") as bar:
            def tell(message: str) -> None:
                if progress:
                    bar.write(message)
                else:
                    echo(message)

            while pending or running:
                while pending and len(running) < jobs:
                    r = pending.pop(0)
                    log = open(OutputDir(out).file(f"{r}.stdout.log"), "w")
                    tell(f"training {r} in a subprocess (log: {out / (r + '.stdout.log')})")
                    running.append((r, subprocess.Popen(cmd + ["--recipe", r], stdout=log, stderr=subprocess.STDOUT), log))
                for item in list(running):
                    r, proc, log = item
                    if proc.poll() is None:
                        continue
                    running.remove(item)
                    log.close()
                    status[r] = proc.returncode == 0
                    tell(f"{r}: {'done' if status[r] else f'FAILED (exit {proc.returncode}), see the log'}")
                if progress:
                    done = {r: totals[r] if r in status else _logged_step(out / f"{r}.stdout.log") for r in rest}
                    bar.n = sum(done.values())
                    bar.set_postfix_str(", ".join(f"{r} {done[r]}/{totals[r]}" for r, _, _ in running), refresh=True)
                time.sleep(1.0)
        return status
    if threads:
        torch.set_num_threads(threads)
    for r in rest:
        cfg = recipe_config(r, out, steps, stages, pretrained=pretrained, **fields)
        agent = train(cfg, out / r, resume=not restart, progress=progress, log=log_fn, device=device)
        echo(f"{r}: final agent in {out / r / 'final'}; metrics {json.dumps(agent.metadata.get('metrics'))}")
        if ship and r in SHIPPED_AGENTS:
            _ship(out / r / "final", r, echo)
        status[r] = True
    return status


def _logged_step(log: Path) -> int:
    """The last training step a `--no-progress` subprocess logged (a JSON line with "step"), 0 before any."""
    try:
        lines = log.read_text(errors="replace").splitlines()
    except OSError:
        return 0
    for line in reversed(lines):
        if line.startswith("{"):
            try:
                return int(json.loads(line).get("step", 0))
            except (ValueError, TypeError, AttributeError):
                continue
    return 0


#: TrainConfig fields a continued run may change besides its stages (bookkeeping, not the training itself)
_CONTINUE_FREE = ("stages", "pretrained", "eval_every", "eval_episodes", "checkpoint_every", "log_every")


def continued_agent_dir(source: str | os.PathLike, recipe: str) -> Path:
    """The finished agent of `recipe` that `train --continue-from` continues: "shipped" (the package's
    agents) or the --out directory of an earlier `train` run (DIR/{recipe}/final)."""
    from .agent import shipped_agent_dir

    path = shipped_agent_dir(recipe) if str(source) == "shipped" else Path(source) / recipe / "final"
    if not (path / "metadata.json").is_file():
        raise CheckpointError(f"--continue-from {source}: no finished {recipe} agent at {path}")
    return path


def seed_continuation(cfg: TrainConfig, source: Path, out: Path) -> Path | None:
    """Start run `out` of `cfg` from the finished agent in `source`: its weights become `out`'s checkpoint
    at the step it finished, so `train(cfg, out)` runs only the stages that follow (a 'cider' stage
    starts its own optimizer state; an 'xe' stage after a continuation restarts Adam's moments, which
    agents do not ship). The agent's stages must be the first of `cfg`'s and every other training
    field the same. Returns the checkpoint, or None where `out` already holds a checkpoint or a final
    agent (then the run resumes or is done as usual)."""
    if _latest_checkpoint(out) is not None or (out / "final").is_dir():
        return None
    agent = LanaAgent.load(source)
    saved = agent.metadata.get("train_config")
    if not isinstance(saved, dict):
        raise CheckpointError(f"{source}: metadata has no field 'train_config' (not a trained agent)")
    saved_cfg = TrainConfig.from_dict(saved)
    mine, theirs = cfg.to_dict(), saved_cfg.to_dict()
    for name in mine:
        if name not in _CONTINUE_FREE and mine[name] != theirs[name]:
            raise CheckpointError(f"{source}: trained with {name} = {theirs[name]!r}, the continuation asks for "
                                  f"{mine[name]!r}")
    n = len(theirs["stages"])
    if theirs["stages"] != mine["stages"][:n]:
        raise CheckpointError(f"{source}: its stages {[s.spec() for s in saved_cfg.stages]} are not the first stages "
                              f"of recipe {cfg.recipe}'s {[s.spec() for s in cfg.stages]}")
    steps = int(agent.metadata.get("training_steps", -1))
    if steps != saved_cfg.total_steps:
        raise CheckpointError(f"{source}: field 'training_steps' is {steps}, its stages have {saved_cfg.total_steps}")
    agent.metadata["continued_from"] = {"path": str(source), "digest": agent.digest, "training_steps": steps}
    opt = _optimizer(agent.model, cfg, None, "cpu")
    path = out / f"checkpoint-{steps}"
    _save_training_checkpoint(path, agent, opt, cfg, steps)
    return path


def _ship(final: Path, recipe: str, echo: Callable[[str], None]) -> None:
    from .agent import shipped_agent_dir

    dest = shipped_agent_dir(recipe)
    tmp = dest.with_name(dest.name + ".tmp")
    if tmp.exists():
        shutil.rmtree(tmp)
    shutil.copytree(final, tmp)
    if dest.exists():
        shutil.rmtree(dest)
    os.replace(tmp, dest)
    echo(f"{recipe}: shipped to {dest}")
