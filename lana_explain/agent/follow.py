"""Instruction following: a steppable, batched rollout of LANA's route side (E^l, E^r, D^r, F^r).

`FollowRollout` advances B agents one action at a time; between steps its state (positions,
headings, trajectories, route states r_1..r_t) can be inspected and the route so far described.
At step t the model scores the candidate tokens of O_t and STOP given x̄ and [r_1..r_{t-1}, O_t];
after the action a_t, r_t = a_t + cross_att(a_t, O_t) is computed once and kept.
"""
from __future__ import annotations

import warnings
from dataclasses import dataclass, field
from typing import Callable, Sequence

import numpy as np
import torch

from ..data.episodes import Episode
from ..data.vocab import TruncationWarning
from ..errors import DataError, RolloutError
from ..world.world import World
from .observation import N_VIEWS, Observation, action_features, collate, observe

__all__ = ["StepOutput", "FollowResult", "FollowRollout", "STOP", "teacher_actions", "action_targets",
           "instruction_tensors"]

STOP = "STOP"


@dataclass
class StepOutput:
    """One agent's decision at step t (0-based): probabilities over its candidates then STOP."""

    t: int
    viewpoint: str
    heading: float
    elevation: float
    candidates: list[str]            # candidate viewpoints, in token order (tokens 36..)
    candidate_views: list[int]       # nearest panorama view of each candidate
    logits: np.ndarray               # (n_candidates + 1,), STOP last
    probs: np.ndarray                # (n_candidates + 1,)
    chosen: int                      # index into candidates, n_candidates = STOP
    entropy: float                   # of probs, nats
    attentions: dict[str, np.ndarray] | None = None   # name -> (heads, Lq, Lk) for this agent
    forced: bool = False             # STOP imposed by the action budget, whatever the policy chose

    @property
    def stop_prob(self) -> float:
        return float(self.probs[-1])

    @property
    def chosen_viewpoint(self) -> str | None:
        return None if self.chosen == len(self.candidates) else self.candidates[self.chosen]


@dataclass
class FollowResult:
    episode: Episode
    trajectory: list[list]           # [[viewpoint, heading, elevation], ...] (R2R submission format)
    steps: list[StepOutput] = field(default_factory=list)
    stopped: bool = True             # False when the action budget ran out

    @property
    def path(self) -> list[str]:
        return [p[0] for p in self.trajectory]

    def to_submission(self) -> dict:
        return {"instr_id": self.episode.instr_id, "trajectory": self.trajectory}


class FollowRollout:
    """B agents following B instructions, one action per `step()`.

    `policy` picks actions from the masked logits (B, K+1): "greedy", "sample", or a callable
    (logits, rollout) -> token indices (B,): a candidate token (36 .. 36 + n_candidates - 1) or K
    (STOP); anything else raises RolloutError. The action budget is a hard bound outside the logits:
    an agent at its budget stops whatever the policy returns. NaN or +inf logits raise RolloutError.
    Gradients flow when enabled by the caller (training); `keep_steps` builds per-step records.
    `instruction_tokens` (B, L) replaces the tokenised instructions (an ablation: PAD masks a word).
    """

    def __init__(self, model, vocab, world: World, episodes: Sequence[Episode], max_actions: int | Sequence[int] = 15,
                 policy: str | Callable = "greedy", generator: torch.Generator | None = None,
                 return_attention: bool = False, keep_steps: bool = True,
                 instruction_tokens: torch.Tensor | None = None) -> None:
        self.model, self.vocab, self.world = model, vocab, world
        self.episodes = list(episodes)
        if not self.episodes:
            raise DataError("a rollout needs at least one episode (got none)")
        self.max_actions = max_actions
        # per-agent action budget: after it only STOP remains
        self.budgets = [int(max_actions)] * len(self.episodes) if isinstance(max_actions, int) else \
            [int(x) for x in max_actions]
        self.policy = policy
        self.generator = generator
        self.return_attention = return_attention
        self.keep_steps = keep_steps
        b = len(self.episodes)
        self.t = 0
        self.active: list[int] = list(range(b))
        self.viewpoints = [e.path[0] for e in self.episodes]
        self.headings = [float(e.heading) for e in self.episodes]
        self.elevations = [0.0] * b
        self.done = [False] * b
        self.stopped = [False] * b
        self.trajectories = [[[e.path[0], float(e.heading), 0.0]] for e in self.episodes]
        self.steps: list[list[StepOutput]] = [[] for _ in range(b)]
        self.route_states: list[list[torch.Tensor]] = [[] for _ in range(b)]   # r_t per agent, (d,)
        cfg = model.config
        self.device = next(model.parameters()).device
        if instruction_tokens is None:
            tokens = instruction_tensors(vocab, [e.instruction for e in self.episodes], cfg.max_words, cfg.pad_id,
                                         device=self.device)
        else:                       # word ids given (B, L), PAD where a word is masked out of x̄
            tokens = instruction_tokens.to(self.device)
            if tokens.dim() != 2 or tokens.shape[0] != b or tokens.shape[1] > cfg.max_words:
                raise DataError(f"instruction_tokens must be ({b}, <= {cfg.max_words}) word ids, "
                                f"got {tuple(tokens.shape)}")
        self.instruction_tokens = tokens
        enc = model.encode_instruction(tokens, return_attention=return_attention)
        self.instruction = enc.hidden
        self.instruction_mask = enc.mask
        self.instruction_attentions = enc.attentions
        self._instruction_kv = model.route_decoder.instruction_kv(self.instruction)   # D^r's, once per rollout
        self._history = torch.zeros(b, 0, cfg.d_model, device=self.device)

    # ------------------------------------------------------------------ state
    @property
    def finished(self) -> bool:
        return all(self.done)

    def route_so_far(self, i: int) -> torch.Tensor:
        """r_1..r_t of agent i as a (t, d) tensor."""
        states = self.route_states[i]
        return torch.stack(states) if states else torch.zeros(0, self.model.config.d_model, device=self.device)

    # ------------------------------------------------------------------- step
    def _choose(self, logits: torch.Tensor) -> torch.Tensor:
        if callable(self.policy):
            return self.policy(logits, self)
        if self.policy == "greedy":
            return logits.argmax(-1)
        if self.policy == "sample":
            probs = torch.softmax(logits.detach().float(), -1)
            return torch.multinomial(probs, 1, generator=self.generator).squeeze(-1)
        raise ValueError(f"unknown policy {self.policy!r}")

    def _checked(self, choice, obs: Sequence[Observation], k: int) -> torch.Tensor:
        """The policy's choice as (A,) long on the model's device; RolloutError if a row is no action."""
        choice = torch.as_tensor(choice)
        if choice.shape != (len(obs),) or choice.dtype.is_floating_point or choice.dtype == torch.bool:
            raise RolloutError(f"step {self.t}: the policy returned {tuple(choice.shape)} {choice.dtype}, "
                               f"expected ({len(obs)},) integer token indices")
        for j, c in enumerate(choice.tolist()):
            n = len(obs[j].candidates)
            if c == k or N_VIEWS <= c < N_VIEWS + n:
                continue
            kind = ("a view token (indices < 36 are observations, not actions)" if 0 <= c < N_VIEWS else
                    "a padding index" if N_VIEWS + n <= c < k else "out of range")
            e = self.episodes[self.active[j]]
            raise RolloutError(f"episode {e.instr_id} (scan {e.scan}, viewpoint {obs[j].panorama.viewpoint}), step "
                               f"{self.t}: the policy chose token {c}, {kind}; actions are the candidate tokens "
                               f"{N_VIEWS}..{N_VIEWS + n - 1} and STOP = {k}")
        return choice.to(device=self.device, dtype=torch.long)

    def _check_logits(self, logits: torch.Tensor) -> None:
        bad = torch.isnan(logits) | (logits == float("inf"))
        if bool(bad.any()):
            rows = sorted({int(r) for r in torch.nonzero(bad)[:, 0]})
            where = ", ".join(f"{self.episodes[self.active[j]].instr_id} (scan {self.episodes[self.active[j]].scan}, "
                              f"viewpoint {self.viewpoints[self.active[j]]})" for j in rows[:3])
            raise RolloutError(f"step {self.t}: the model's action logits are NaN or +inf for {len(rows)} "
                               f"agent(s): {where}")

    def step(self) -> torch.Tensor:
        """Advance every unfinished agent by one action.

        Only the unfinished agents are computed: `self.active` lists them (indices into the batch) and
        the returned logits (A, K+1) have one row per active agent, STOP last.
        """
        model = self.model
        active = [i for i, d in enumerate(self.done) if not d]
        if not active:
            raise RuntimeError("every agent of this rollout has stopped")
        self.active = active
        rows_all = torch.tensor(active, dtype=torch.long, device=self.device)
        a = len(active)
        obs = [observe(self.world, self.episodes[i].scan, self.viewpoints[i], self.headings[i], self.elevations[i])
               for i in active]
        batch = collate(obs, self.device)
        t = self.t
        step = torch.full((a,), t, dtype=torch.long, device=self.device)
        tokens = model.embed_observation(batch.features, batch.angles, step, navigable=batch.candidate_mask)
        history = self._history.index_select(0, rows_all)
        hist_mask = torch.ones(a, history.shape[1], dtype=torch.bool, device=self.device)
        instr_kv = [(k_.index_select(0, rows_all), v_.index_select(0, rows_all)) for k_, v_ in self._instruction_kv]
        out = model.follow_step(self.instruction.index_select(0, rows_all),
                                self.instruction_mask.index_select(0, rows_all), history, hist_mask, tokens,
                                batch.obs_mask, batch.candidate_mask, return_attention=self.return_attention,
                                instr_kv=instr_kv)
        logits = out.logits
        k = tokens.shape[1]
        self._check_logits(logits)
        # budget spent: STOP, whatever the policy returns (a hard bound, not a logit mask)
        self.forced = torch.tensor([t >= self.budgets[i] for i in active], device=self.device)
        self.current_observations = obs
        choice = self._checked(self._choose(logits), obs, k)
        choice = torch.where(self.forced, torch.full_like(choice, k), choice)
        act_feat, act_angle = action_features(batch, torch.where(choice == k, torch.full_like(choice, -1), choice))
        rs_out = model.route_state(act_feat, act_angle, step, tokens, batch.obs_mask,
                                   return_attention=self.return_attention)   # E^r cross-attention of a_t over O_t
        rs = rs_out.state
        full = torch.zeros(len(self.episodes), rs.shape[-1], dtype=rs.dtype, device=self.device
                           ).index_copy(0, rows_all, rs)
        self._history = torch.cat([self._history, full[:, None]], dim=1)
        forced = self.forced.tolist()
        for j, (i, o, c) in enumerate(zip(active, obs, choice.tolist())):
            self.route_states[i].append(rs[j])
            if self.keep_steps:
                self.steps[i].append(self._record(j, o, out, logits, c, k, forced[j]))
                if rs_out.attentions:
                    self.steps[i][-1].attentions.update(
                        {name: a[j].detach().cpu().numpy() for name, a in rs_out.attentions.items()})
            if c == k:
                self.done[i] = True
                self.stopped[i] = not forced[j]
            else:
                cand = o.candidates[c - N_VIEWS]
                self.viewpoints[i] = cand.viewpoint
                self.headings[i] = cand.abs_heading
                self.elevations[i] = 0.0
                self.trajectories[i].append([cand.viewpoint, cand.abs_heading, 0.0])
        self.t += 1
        return logits

    def _record(self, j: int, o: Observation, out, logits: torch.Tensor, c: int, k: int, forced: bool) -> StepOutput:
        """StepOutput of row j of this step's batch."""
        n_cand = len(o.candidates)
        row = logits[j].detach().float().cpu()
        sel = torch.cat([row[N_VIEWS:N_VIEWS + n_cand], row[k:k + 1]])
        probs = torch.softmax(sel, -1)
        p = probs[probs > 0]
        entropy = float(-(p * p.log()).sum())
        chosen = n_cand if c == k else c - N_VIEWS
        att = None
        if out.attentions is not None:
            att = {name: a[j].detach().cpu().numpy() for name, a in out.attentions.items()}
        return StepOutput(t=self.t, viewpoint=o.panorama.viewpoint, heading=o.panorama.heading,
                          elevation=o.panorama.elevation, candidates=[x.viewpoint for x in o.candidates],
                          candidate_views=[x.view_index for x in o.candidates], logits=sel.numpy().copy(),
                          probs=probs.numpy().copy(), chosen=chosen, entropy=entropy, attentions=att, forced=forced)

    def run(self) -> list[FollowResult]:
        while not self.finished:
            self.step()
        return self.results()

    def results(self) -> list[FollowResult]:
        return [FollowResult(e, self.trajectories[i], self.steps[i], self.stopped[i])
                for i, e in enumerate(self.episodes)]


def teacher_actions(world: World, rollout: FollowRollout) -> list[str]:
    """The expert's next viewpoint for each active agent (STOP at the goal).

    On the reference path the expert follows it (the occurrence nearest to step t when the path
    revisits a viewpoint); off it, the first step of the shortest path to the goal.
    """
    out = []
    for i in rollout.active:
        e, vp = rollout.episodes[i], rollout.viewpoints[i]
        on_path = [i for i, p in enumerate(e.path) if p == vp]
        if on_path:
            i = min(on_path, key=lambda j: abs(j - rollout.t))
            out.append(STOP if i == len(e.path) - 1 else e.path[i + 1])
        elif vp == e.goal:
            out.append(STOP)
        else:
            out.append(world.graph(e.scan).shortest_path(vp, e.goal)[1])
    return out


def instruction_tensors(vocab, texts: Sequence[str], max_words: int, pad_id: int, decoder: bool = False,
                        device: torch.device | str | None = None):
    """Instructions as padded token ids, the one tensoriser of E^l's input and of D^l's targets.

    `decoder=False`: (B, L) word ids (at most `max_words`) for x̄ = E^l(X). `decoder=True`: (input,
    target) pair (B, L+1) each for teacher-forced generation, [BOS] + words and words + [EOS] (words
    cut to `max_words - 1`).
    """
    cut = max_words - 1 if decoder else max_words
    full = [vocab.encode(t) for t in texts]
    long = [len(x) for x in full if len(x) > cut]
    if long:                  # one warning for the batch, not one per text
        warnings.warn(f"{len(long)} of {len(texts)} instructions cut to the first {cut} words "
                      f"(the longest has {max(long)})", TruncationWarning, stacklevel=2)
    ids = [x[:cut] or ([] if decoder else [vocab.unk_id]) for x in full]
    rows = [([vocab.bos_id] + x, x + [vocab.eos_id]) if decoder else (x,) for x in ids]
    n = max(len(r[0]) for r in rows)
    out = []
    for part in range(len(rows[0])):
        t = torch.full((len(rows), n), pad_id, dtype=torch.long)
        for i, r in enumerate(rows):
            t[i, : len(r[part])] = torch.tensor(r[part], dtype=torch.long)
        out.append(t.to(device) if device is not None else t)
    return tuple(out) if decoder else out[0]


def action_targets(obs: Sequence[Observation], targets: Sequence[str], k: int) -> torch.Tensor:
    """Token indices (B,) of target viewpoints in O_t (STOP -> k)."""
    idx = []
    for o, tgt in zip(obs, targets):
        idx.append(k if tgt == STOP else o.token_of(tgt))
    return torch.tensor(idx, dtype=torch.long)

