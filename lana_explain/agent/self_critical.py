"""Self-critical training of the speaker (Rennie et al. 2017): CIDEr-D as the reward of sampled descriptions.

A training stage with ``objective="cider"`` (see `train.Stage`) replaces IG's teacher-forced
cross-entropy by REINFORCE on whole descriptions: for each of a batch of training paths, `SAMPLES`
descriptions are sampled from softmax(q_l / `TEMPERATURE`) given r̄ of the whole route; each is rewarded
with its CIDEr-D against the path's references (`metrics.cider.CiderD`, document frequencies of the
training references), and the baseline of a sample is the mean reward of the path's other samples. Only
the speaker's own modules (`SPEAKER_MODULES`: D^l and F^l) are updated, so the follower (E^l, E^r, D^r,
F^r) and every route state r_t are untouched: SR cannot move. It is the decoding-time objective itself:
greedy decoding of the shipped LANA_mt had CIDEr 0.334 on the first 900 toy val_unseen episodes, and
neither beam search, n-gram blocking, MBR nor re-ranking by the agent's own follower lifted it by more
than 1.5 points (notes/reship_plan.md).
"""
from __future__ import annotations

from contextlib import contextmanager
from typing import Hashable, Sequence

import numpy as np
import torch

from ..data.episodes import Episode
from ..metrics.cider import CiderD, cider_tokens
from ..world.world import World
from .describe import _pad_routes, _word_log_probs, path_observations, routes_states

__all__ = ["SPEAKER_MODULES", "SAMPLES", "TEMPERATURE", "WARMUP", "TrainingPaths", "speaker_only",
           "self_critical_loss"]

#: the modules a self-critical step updates: D^l (language_decoder) and F^l (word_head)
SPEAKER_MODULES = ("language_decoder", "word_head")
#: sampled descriptions per route
SAMPLES = 5
#: sampling temperature (the policy is softmax(q_l / T); at T = 1 the label-smoothed q_l samples poorly)
TEMPERATURE = 0.5
#: linear learning-rate warm-up over a self-critical stage's first steps (its optimizer state starts fresh)
WARMUP = 20


class TrainingPaths:
    """The distinct paths of a split with all their reference instructions, and their CIDEr-D reward."""

    def __init__(self, world: World, episodes: Sequence[Episode]) -> None:
        self.world = world
        self.episodes: dict[Hashable, Episode] = {}
        refs: dict[Hashable, list[list[str]]] = {}
        for e in episodes:
            key = (e.scan, e.path_id)
            self.episodes.setdefault(key, e)
            refs.setdefault(key, []).append(cider_tokens(e.instruction))
        self.keys = list(self.episodes)
        self.reward = CiderD(refs)
        self._routes: dict[Hashable, tuple] = {}

    def __len__(self) -> int:
        return len(self.keys)

    def route(self, key: Hashable) -> tuple:
        """(O_t, action tokens) of the whole path, STOP last (`path_observations`), computed once."""
        if key not in self._routes:
            e = self.episodes[key]
            self._routes[key] = path_observations(self.world, e.scan, e.path, e.heading)
        return self._routes[key]


@contextmanager
def speaker_only(model):
    """Within the block only D^l and F^l require gradients (the graph built there reaches no other parameter)."""
    saved = {n: p.requires_grad for n, p in model.named_parameters()}
    try:
        for n, p in model.named_parameters():
            p.requires_grad_(saved[n] and n.startswith(SPEAKER_MODULES))
        yield
    finally:
        for n, p in model.named_parameters():
            p.requires_grad_(saved[n])


@torch.no_grad()
def _sample(model, hidden: torch.Tensor, mask: torch.Tensor, temperature: float,
            generator: torch.Generator) -> list[list[int]]:
    """One sampled word sequence per row of r̄ (EOS included where it was drawn), with the key/value cache."""
    cfg = model.config
    n = hidden.shape[0]
    inp = torch.full((n, 1), cfg.bos_id, dtype=torch.long, device=hidden.device)
    cache, seqs, done = None, [[] for _ in range(n)], [False] * n
    for _ in range(cfg.max_words - 1):
        out = model.decode_words(inp, hidden, mask, cache=cache)
        cache = out.cache
        probs = torch.softmax(_word_log_probs(out.logits[:, -1] / temperature, cfg), -1)
        nxt = torch.multinomial(probs.cpu(), 1, generator=generator)[:, 0]
        for i, t in enumerate(nxt.tolist()):
            if not done[i]:
                seqs[i].append(t)
                done[i] = t == cfg.eos_id
        if all(done):
            break
        inp = nxt[:, None].to(hidden.device)
    return seqs


def self_critical_loss(model, vocab, paths: TrainingPaths, keys: Sequence[Hashable], generator: torch.Generator,
                       samples: int = SAMPLES, temperature: float = TEMPERATURE) -> tuple[torch.Tensor, dict]:
    """REINFORCE loss of `samples` descriptions per path in `keys`, mean-of-the-others baseline.

    Returns (loss over D^l and F^l only — call inside `speaker_only`, or the graph reaches E^l —, stats:
    the mean sample reward `scst_reward` and the mean sampled length `scst_words`).
    """
    if samples < 2:
        raise ValueError(f"self-critical training needs >= 2 samples per route (got {samples})")
    cfg = model.config
    with torch.no_grad():
        states = routes_states(model, [paths.route(k) for k in keys])
        route, mask = _pad_routes([s for s in states for _ in range(samples)])
        enc = model.encode_route(route, mask)
    seqs = _sample(model, enc.hidden, enc.mask, temperature, generator)
    words = [[vocab.itos[t] for t in s if t != cfg.eos_id] for s in seqs]
    rewards = np.array([paths.reward.score(keys[i // samples], cider_tokens(" ".join(w)))
                        for i, w in enumerate(words)]).reshape(len(keys), samples)
    baseline = (rewards.sum(1, keepdims=True) - rewards) / (samples - 1)
    advantage = torch.tensor((rewards - baseline).reshape(-1), dtype=torch.float32, device=route.device)
    length = max(len(s) for s in seqs)
    inp = torch.full((len(seqs), length), cfg.pad_id, dtype=torch.long)
    tgt = torch.full((len(seqs), length), cfg.pad_id, dtype=torch.long)
    for i, s in enumerate(seqs):
        inp[i, 0] = cfg.bos_id
        inp[i, 1:len(s)] = torch.tensor(s[:-1], dtype=torch.long)
        tgt[i, :len(s)] = torch.tensor(s, dtype=torch.long)
    inp, tgt = inp.to(route.device), tgt.to(route.device)
    out = model.decode_words(inp, enc.hidden, enc.mask)
    logp = _word_log_probs(out.logits / temperature, cfg).gather(2, tgt[..., None])[..., 0]
    valid = tgt != cfg.pad_id
    loss = -(advantage[:, None] * logp * valid).sum() / valid.sum()
    return loss, {"scst_reward": float(rewards.mean()), "scst_words": float(np.mean([len(w) for w in words]))}
