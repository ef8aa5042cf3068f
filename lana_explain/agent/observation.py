"""O_t: what the agent observes at a step, as arrays ready for the model.

Tokens of O_t: the 36 panorama views (feature v_{t,k}, angle θ_{t,k} relative to the agent's heading)
followed by one token per navigable candidate (the feature of its nearest view, its exact relative
angle). Only candidate tokens are actions; STOP is appended by the model. Every one of the 36 views
is an observation token, and two candidates in one 30° sector remain distinct actions.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Sequence

import numpy as np
import torch

from ..errors import WorldError
from ..world.panorama import N_VIEWS, Candidate, Panorama, angle_feature
from ..world.world import World

__all__ = ["Observation", "observe", "ObservationBatch", "collate", "action_features", "N_VIEWS"]


@dataclass(frozen=True)
class Observation:
    """O_t of one agent: tokens = 36 views then candidates."""

    panorama: Panorama
    features: np.ndarray        # (K, D): 36 view features, then each candidate's nearest-view feature
    angles: np.ndarray          # (K, 4)
    token_views: np.ndarray     # (K,) view index each token shows

    @property
    def candidates(self) -> tuple[Candidate, ...]:
        return self.panorama.candidates

    @property
    def n_tokens(self) -> int:
        return self.features.shape[0]

    def candidate_token(self, i: int) -> int:
        """Token index of candidate i."""
        return N_VIEWS + i

    def token_of(self, viewpoint: str) -> int:
        for i, c in enumerate(self.candidates):
            if c.viewpoint == viewpoint:
                return N_VIEWS + i
        raise WorldError(f"scan {self.panorama.scan}: {viewpoint} is not a candidate from {self.panorama.viewpoint}")


def observe(world: World, scan: str, viewpoint: str, heading: float, elevation: float = 0.0) -> Observation:
    pano = world.panorama(scan, viewpoint, heading, elevation)
    views = world.view_features(scan, viewpoint)
    idx = np.array([c.view_index for c in pano.candidates], dtype=np.int64)
    feats = np.concatenate([views, views[idx]], axis=0) if len(idx) else views
    cand_angles = angle_feature([c.rel_heading for c in pano.candidates], [c.rel_elevation for c in pano.candidates]) \
        if len(idx) else np.zeros((0, 4), np.float32)
    angles = np.concatenate([pano.angle_features, cand_angles], axis=0)
    token_views = np.concatenate([np.arange(N_VIEWS), idx])
    return Observation(pano, feats, angles, token_views)


@dataclass
class ObservationBatch:
    """Padded tensors of B observations: features (B,K,D), angles (B,K,4), masks (B,K)."""

    features: torch.Tensor
    angles: torch.Tensor
    obs_mask: torch.Tensor
    candidate_mask: torch.Tensor
    observations: list[Observation]


def collate(observations: Sequence[Observation], device: torch.device | str | None = None) -> ObservationBatch:
    """Pad B observations into tensors (on `device`, default CPU)."""
    k = max(o.n_tokens for o in observations)
    d = observations[0].features.shape[1]
    b = len(observations)
    feats = np.zeros((b, k, d), np.float32)
    angles = np.zeros((b, k, 4), np.float32)
    obs_mask = np.zeros((b, k), bool)
    cand_mask = np.zeros((b, k), bool)
    for i, o in enumerate(observations):
        n = o.n_tokens
        feats[i, :n] = o.features
        angles[i, :n] = o.angles
        obs_mask[i, :n] = True
        cand_mask[i, N_VIEWS:n] = True
    t = lambda x: torch.from_numpy(x).to(device) if device is not None else torch.from_numpy(x)  # noqa: E731
    return ObservationBatch(t(feats), t(angles), t(obs_mask), t(cand_mask), list(observations))


def action_features(batch: ObservationBatch, actions: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """v_{t,a_t} (B, D_v) and θ_{t,a_t} (B, 4) of each row's action token; action -1 (STOP) gives zeros."""
    b = batch.features.shape[0]
    feat = batch.features.new_zeros(b, batch.features.shape[-1])
    angle = batch.angles.new_zeros(b, batch.angles.shape[-1])
    rows = torch.nonzero(actions >= 0).squeeze(-1)
    if len(rows):
        feat[rows] = batch.features[rows, actions[rows]]
        angle[rows] = batch.angles[rows, actions[rows]]
    return feat, angle
