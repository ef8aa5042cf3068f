"""What the LANA network's forward functions return: one small named result each (no tuples)."""
from __future__ import annotations

from dataclasses import dataclass
from typing import Optional

from torch import Tensor

__all__ = ["EncoderOutput", "RouteStateOutput", "ActionOutput", "WordCache", "WordOutput",
           "Attentions", "KV"]

Attentions = dict[str, Tensor]
KV = tuple[Tensor, Tensor]


@dataclass
class EncoderOutput:
    """x̄ (from E^l) or r̄ (from E^r): hidden (B, L, d), mask (B, L) bool."""

    hidden: Tensor
    mask: Tensor
    attentions: Optional[Attentions] = None


@dataclass
class RouteStateOutput:
    """r_t = a_t + cross_att(a_t, O_t): state (B, d)."""

    state: Tensor
    attentions: Optional[Attentions] = None


@dataclass
class ActionOutput:
    """One following step: logits (B, K+1) over O_t's tokens then STOP (last); non-candidates -inf.

    hidden (B, K+1-hidden_from, d) is D^r's output for tokens hidden_from..K of Ō_t and STOP (what F^r
    scored; `follow_step` computes it from the first candidate token on unless asked for all).
    """

    logits: Tensor
    hidden: Tensor
    attentions: Optional[Attentions] = None
    hidden_from: int = 0

    @property
    def stop_index(self) -> int:
        return self.logits.shape[-1] - 1


@dataclass
class WordCache:
    """Key/value cache of one generation: E^l's and D^l's causal self-attention, D^l's cross K/V over r̄.

    Each list has one (key, value) pair per layer, tensors (B, heads, length, d_head); the cross K/V
    cover r̄ (B, heads, T, d_head) and are computed once.
    """

    encoder: list[KV]
    decoder_self: list[KV]
    decoder_cross: list[KV]
    route_mask: Tensor
    length: int

    def reorder(self, index: Tensor) -> "WordCache":
        """Select/reorder batch rows (beam search)."""
        sel = lambda kvs: [(k.index_select(0, index), v.index_select(0, index)) for k, v in kvs]  # noqa: E731
        return WordCache(sel(self.encoder), sel(self.decoder_self), sel(self.decoder_cross),
                         self.route_mask.index_select(0, index), self.length)


@dataclass
class WordOutput:
    """logits (B, L, V) for the next word after each input position, and the cache to continue with."""

    logits: Tensor
    cache: WordCache
    hidden: Tensor
    attentions: Optional[Attentions] = None
