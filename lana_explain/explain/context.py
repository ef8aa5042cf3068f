"""The model's inputs at step t of a trajectory, rebuilt from the trajectory alone (replay).

At step t the follower sees the instruction X, the route history r_1..r_{t-1} and O_t. The route
states depend only on (a_t, O_t, t), so replaying the trajectory's moves reproduces them exactly; the
same context therefore serves attributions during a run and on demand later from a saved
ExplainedEpisode (viz never needs the model; widgets ask the Explainer).
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Sequence

import torch

from ..agent.describe import path_observations, routes_states
from ..agent.follow import instruction_tensors
from ..agent.observation import N_VIEWS, Observation, collate
from ..data.episodes import Episode
from ..errors import DataError
from ..world.world import World

__all__ = ["StepContext", "step_context"]


@dataclass
class StepContext:
    """Inputs of D^r/F^r at step t for one agent (batch of 1)."""

    t: int
    tokens: torch.Tensor            # (1, L) instruction ids
    instruction_mask: torch.Tensor  # (1, L)
    history: torch.Tensor           # (1, t, d): r_1..r_{t-1}
    history_mask: torch.Tensor      # (1, t)
    observation: Observation        # O_t (36 views + candidates)
    features: torch.Tensor          # (1, K, D_v)
    angles: torch.Tensor            # (1, K, 4)
    obs_mask: torch.Tensor          # (1, K)
    candidate_mask: torch.Tensor    # (1, K)
    step: torch.Tensor              # (1,) = t

    @property
    def n_tokens(self) -> int:
        return self.features.shape[1]

    def logits(self, model) -> torch.Tensor:
        """(1, K+1) action logits, STOP last (what the rollout scored)."""
        enc = model.encode_instruction(self.tokens, mask=self.instruction_mask)
        obs = model.embed_observation(self.features, self.angles, self.step, navigable=self.candidate_mask)
        return model.follow_step(enc.hidden, self.instruction_mask, self.history, self.history_mask, obs,
                                 self.obs_mask, self.candidate_mask).logits


def step_context(model, vocab, world: World, episode: Episode, trajectory: Sequence[Sequence], t: int) -> StepContext:
    """Context of step t (0-based) of `trajectory` ([[viewpoint, heading, elevation], ...])."""
    if not 0 <= t < len(trajectory):
        raise DataError(f"episode {episode.instr_id}: step {t} is outside its trajectory of "
                        f"{len(trajectory)} viewpoints")
    device = next(model.parameters()).device
    cfg = model.config
    path = [p[0] for p in trajectory[: t + 1]]
    obs, acts = path_observations(world, episode.scan, path, float(episode.heading))
    tokens = instruction_tensors(vocab, [episode.instruction], cfg.max_words, cfg.pad_id, device=device)
    if t > 0:
        history = routes_states(model, [(obs[:-1], acts[:-1])])[0][None]
    else:
        history = torch.zeros(1, 0, cfg.d_model, device=device)
    batch = collate([obs[-1]], device)
    return StepContext(t=t, tokens=tokens, instruction_mask=tokens != cfg.pad_id, history=history,
                       history_mask=torch.ones(1, history.shape[1], dtype=torch.bool, device=device),
                       observation=obs[-1], features=batch.features, angles=batch.angles, obs_mask=batch.obs_mask,
                       candidate_mask=batch.candidate_mask, step=torch.full((1,), t, dtype=torch.long, device=device))


def candidate_token(ctx: StepContext, chosen: int) -> int:
    """Token index in O_t + STOP of candidate `chosen` (len(candidates) = STOP)."""
    n = len(ctx.observation.candidates)
    if not 0 <= chosen <= n:
        raise DataError(f"step {ctx.t}: action {chosen} is not a candidate (0..{n - 1}) or STOP ({n})")
    return ctx.n_tokens if chosen == n else N_VIEWS + chosen
