"""The LANA network (Wang et al., "LANA: A Language-Capable Navigator for Instruction Following and
Generation", CVPR 2023, §3.1) in one readable file.

One model instance does both tasks with shared weights:

- instruction following:  x̄ = E^l(X)  (bidirectional);  [r̄_{1:t-1}, Ō_t] = E^r([r_1..r_{t-1}, O_t, STOP]);
  D^r(· → x̄);  p_t = softmax(F^r(Ō_t, STOP))
- instruction generation: r̄ = E^r([r_1..r_T]);  E^l(words, causal);  D^l(· → r̄, causal);
  q_l = softmax(F^l(·))

Symbols (as in the paper):
    v_{t,k}   view feature of view k at step t (D_v);    θ_{t,k}  (cos h, sin h, cos e, sin e)
    F^v, F^θ  view / angle projections;                τ^t step embedding; τ^O, τ^A type embeddings
    o_{t,k} = F^v(v_{t,k}) + F^θ(θ_{t,k}) + τ^t + τ^O          observation token, O_t = {o_{t,k}}_k
    a_t     = F^v(v_{t,a_t}) + F^θ(θ_{t,a_t}) + τ^t + τ^A      action token
    r_t     = a_t + cross_att(a_t, O_t)                         action-attentive route state

Conventions:
- Every mask is boolean with True = "real token, may be attended to".
- Layers are pre-LN (LayerNorm before each attention / FFN, one final LayerNorm per stack): it trains
  stably from scratch on small data without learning-rate warm-up tricks.
- Attention is computed with an explicit softmax; with ``return_attention=True`` every forward also
  returns ``attentions: dict[name, Tensor (B, heads, Lq, Lk)]`` (after masking and softmax; masked
  keys are exactly 0). The computation is the same with the switch on or off, so outputs are
  bit-identical. Attention is collected into a dict that lives for one call: there are no hooks.
- Stacks (``language_encoder``, ``route_encoder``, ...) return plain tensors from ``forward`` so that
  Captum layer methods can attach to them; the model's methods take embeddings as inputs
  (``word_embeds``, ``view_embeds``) for attribution without surgery.
"""
from __future__ import annotations

import dataclasses
import math
from typing import Optional

import torch
import torch.nn as nn
import torch.nn.functional as F
from torch import Tensor

from ..errors import ConfigError
from .config import LanaConfig
from .outputs import KV, ActionOutput, Attentions, EncoderOutput, RouteStateOutput, WordCache, WordOutput

__all__ = [
    "LanaConfig", "LanaModel", "EncoderOutput", "RouteStateOutput", "ActionOutput", "WordOutput",
    "WordCache", "count_parameters", "word_loss", "action_loss",
]

OBSERVATION_TYPE, ACTION_TYPE = 0, 1  # rows of type_embedding: τ^O, τ^A


# ----------------------------------------------------------------------------------------------------
# Building blocks
# ----------------------------------------------------------------------------------------------------

def _key_mask(mask: Tensor) -> Tensor:
    """(B, Lk) bool -> (B, 1, 1, Lk), broadcastable over heads and queries."""
    return mask[:, None, None, :]


def _causal_mask(n_query: int, offset: int, device: torch.device) -> Tensor:
    """(1, 1, Lq, offset+Lq): query i (absolute position offset+i) may see keys j <= offset+i."""
    keys = torch.arange(offset + n_query, device=device)
    queries = torch.arange(offset, offset + n_query, device=device)
    return (keys[None, :] <= queries[:, None])[None, None]


class MultiHeadAttention(nn.Module):
    """Scaled dot-product attention with an explicit softmax, so weights can be returned and
    gradients (Captum) flow through them. Masked keys get probability exactly 0; a query whose keys
    are all masked gets an all-zero row (and output = the output projection's bias)."""

    def __init__(self, d_model: int, n_heads: int, dropout: float) -> None:
        super().__init__()
        self.n_heads, self.d_head = n_heads, d_model // n_heads
        self.query = nn.Linear(d_model, d_model)
        self.key = nn.Linear(d_model, d_model)
        self.value = nn.Linear(d_model, d_model)
        self.out = nn.Linear(d_model, d_model)
        self.dropout = nn.Dropout(dropout)

    def _split(self, x: Tensor) -> Tensor:  # (B, L, d) -> (B, h, L, d_head)
        b, n, _ = x.shape
        return x.view(b, n, self.n_heads, self.d_head).transpose(1, 2)

    def project_kv(self, memory: Tensor) -> KV:
        return self._split(self.key(memory)), self._split(self.value(memory))

    def forward(self, x: Tensor, memory: Optional[Tensor] = None, mask: Optional[Tensor] = None,
                kv: Optional[KV] = None, past: Optional[KV] = None) -> tuple[Tensor, Tensor, KV]:
        """x (B, Lq, d) attends to memory (default: x itself) or to precomputed ``kv``; ``past`` K/V are
        prepended (self-attention cache). Returns output (B, Lq, d), weights (B, h, Lq, Lk), (K, V)."""
        q = self._split(self.query(x))
        if kv is None:
            k, v = self.project_kv(x if memory is None else memory)
            if past is not None:
                k, v = torch.cat([past[0], k], dim=2), torch.cat([past[1], v], dim=2)
        else:
            k, v = kv
        scores = (q @ k.transpose(-1, -2)) / math.sqrt(self.d_head)
        if mask is not None:
            scores = scores.masked_fill(~mask, torch.finfo(scores.dtype).min)
        weights = scores.softmax(dim=-1)
        if mask is not None and not bool(mask.any(-1).all()):
            # a query with no key left: its row is 0, not uniform (elsewhere exp(finfo.min - max) is already 0)
            weights = weights.masked_fill(~mask, 0.0)
        out = self.dropout(weights) @ v
        b, _, n, _ = out.shape
        out = out.transpose(1, 2).reshape(b, n, self.n_heads * self.d_head)
        return self.out(out), weights, (k, v)


class FeedForward(nn.Sequential):
    """Linear(d, d_ff) - GELU - Linear(d_ff, d); dropout is applied on the residual branch by the layer."""

    def __init__(self, d_model: int, d_ff: int) -> None:
        super().__init__(nn.Linear(d_model, d_ff), nn.GELU(), nn.Linear(d_ff, d_model))


class EncoderLayer(nn.Module):
    """Pre-LN Transformer layer: x += self_att(LN x); x += FFN(LN x)."""

    def __init__(self, cfg: LanaConfig) -> None:
        super().__init__()
        self.self_norm = nn.LayerNorm(cfg.d_model)
        self.self_attention = MultiHeadAttention(cfg.d_model, cfg.n_heads, cfg.attention_dropout)
        self.ffn_norm = nn.LayerNorm(cfg.d_model)
        self.ffn = FeedForward(cfg.d_model, cfg.d_ff)
        self.dropout = nn.Dropout(cfg.dropout)

    def forward(self, x: Tensor, mask: Tensor, past: Optional[KV] = None) -> tuple[Tensor, Tensor, KV]:
        h, weights, kv = self.self_attention(self.self_norm(x), mask=mask, past=past)
        x = x + self.dropout(h)
        x = x + self.dropout(self.ffn(self.ffn_norm(x)))
        return x, weights, kv


class DecoderLayer(nn.Module):
    """Pre-LN decoder layer as in §3.1: x += cross_att(LN x → memory); x += self_att(LN x); x += FFN."""

    def __init__(self, cfg: LanaConfig) -> None:
        super().__init__()
        self.cross_norm = nn.LayerNorm(cfg.d_model)
        self.cross_attention = MultiHeadAttention(cfg.d_model, cfg.n_heads, cfg.attention_dropout)
        self.self_norm = nn.LayerNorm(cfg.d_model)
        self.self_attention = MultiHeadAttention(cfg.d_model, cfg.n_heads, cfg.attention_dropout)
        self.ffn_norm = nn.LayerNorm(cfg.d_model)
        self.ffn = FeedForward(cfg.d_model, cfg.d_ff)
        self.dropout = nn.Dropout(cfg.dropout)

    def forward(self, x: Tensor, memory: Optional[Tensor], memory_mask: Tensor, self_mask: Tensor,
                past: Optional[KV] = None, memory_kv: Optional[KV] = None, query_from: int = 0
                ) -> tuple[Tensor, Tensor, Tensor, KV, KV]:
        """With ``query_from`` > 0 only positions query_from.. leave the layer (their self-attention still
        sees every position, so they equal the full layer's rows); the last layer of a stack whose
        earlier outputs nobody reads skips their self-attention queries and FFN."""
        h, cross_w, cross_kv = self.cross_attention(self.cross_norm(x), memory=memory, mask=memory_mask,
                                                    kv=memory_kv)
        x = x + self.dropout(h)
        normed = self.self_norm(x)
        if query_from:
            # the kept rows as contiguous copies (dense inputs for the matmuls that follow)
            h, self_w, self_kv = self.self_attention(normed[:, query_from:].contiguous(), memory=normed,
                                                     mask=self_mask)
            x = x[:, query_from:].contiguous()
        else:
            h, self_w, self_kv = self.self_attention(normed, mask=self_mask, past=past)
        x = x + self.dropout(h)
        x = x + self.dropout(self.ffn(self.ffn_norm(x)))
        return x, cross_w, self_w, cross_kv, self_kv


class FeatureProjection(nn.Module):
    """Linear + LayerNorm: F^v over view features (…, D_v) or F^θ over angle features (…, 4)."""

    def __init__(self, in_dim: int, d_model: int) -> None:
        super().__init__()
        self.linear = nn.Linear(in_dim, d_model)
        self.norm = nn.LayerNorm(d_model)

    def forward(self, x: Tensor) -> Tensor:
        return self.norm(self.linear(x))


class LanguageEncoder(nn.Module):
    """E^l: Transformer encoder over (word + position) embeddings. Bidirectional when encoding an
    instruction (key-padding mask), causal when generating (future mask, K/V cache)."""

    def __init__(self, cfg: LanaConfig) -> None:
        super().__init__()
        self.layers = nn.ModuleList(EncoderLayer(cfg) for _ in range(cfg.n_language_encoder_layers))
        self.norm = nn.LayerNorm(cfg.d_model)

    def forward(self, x: Tensor, mask: Tensor, past: Optional[list[KV]] = None,
                presents: Optional[list[KV]] = None, attentions: Optional[Attentions] = None) -> Tensor:
        for i, layer in enumerate(self.layers):
            x, w, kv = layer(x, mask, past=None if past is None else past[i])
            if presents is not None:
                presents.append(kv)
            if attentions is not None:
                attentions[f"language_encoder.{i}.self"] = w
        return self.norm(x)


class RouteEncoder(nn.Module):
    """E^r: the action-attentive route state r_t = a_t + cross_att(a_t, O_t) (``state``), and
    self-attention layers (``forward``) over [r_1..r_{t-1}, O_t, STOP] (following) or [r_1..r_T]
    (describing)."""

    def __init__(self, cfg: LanaConfig) -> None:
        super().__init__()
        self.action_norm = nn.LayerNorm(cfg.d_model)
        self.observation_norm = nn.LayerNorm(cfg.d_model)
        self.action_attention = MultiHeadAttention(cfg.d_model, cfg.n_heads, cfg.attention_dropout)
        self.dropout = nn.Dropout(cfg.dropout)
        self.layers = nn.ModuleList(EncoderLayer(cfg) for _ in range(cfg.n_route_encoder_layers))
        self.norm = nn.LayerNorm(cfg.d_model)

    def state(self, action: Tensor, obs: Tensor, obs_mask: Tensor,
              attentions: Optional[Attentions] = None) -> Tensor:
        """action a_t (B, d), obs O_t (B, K, d), obs_mask (B, K) -> r_t (B, d)."""
        a = action[:, None, :]
        h, w, _ = self.action_attention(self.action_norm(a), memory=self.observation_norm(obs),
                                        mask=_key_mask(obs_mask))
        if attentions is not None:
            attentions["route_state.cross"] = w
        return (a + self.dropout(h))[:, 0]

    def forward(self, x: Tensor, mask: Tensor, attentions: Optional[Attentions] = None) -> Tensor:
        for i, layer in enumerate(self.layers):
            x, w, _ = layer(x, mask)
            if attentions is not None:
                attentions[f"route_encoder.{i}.self"] = w
        return self.norm(x)


class RouteDecoder(nn.Module):
    """D^r: blocks of cross_att([r̄, Ō_t] → x̄), self_att, FFN."""

    def __init__(self, cfg: LanaConfig) -> None:
        super().__init__()
        self.layers = nn.ModuleList(DecoderLayer(cfg) for _ in range(cfg.n_route_decoder_layers))
        self.norm = nn.LayerNorm(cfg.d_model)

    def instruction_kv(self, instr: Tensor) -> list[KV]:
        """Each layer's cross-attention keys/values over x̄ (B, L, d): they do not change during a rollout,
        so a rollout projects them once and passes them to every step (``forward(instr_kv=...)``)."""
        return [layer.cross_attention.project_kv(instr) for layer in self.layers]

    def forward(self, x: Tensor, instr: Tensor, instr_mask: Tensor, mask: Tensor,
                attentions: Optional[Attentions] = None, output_from: int = 0,
                instr_kv: Optional[list[KV]] = None) -> Tensor:
        """D^r over x (B, L, d); returns positions output_from.. (the last layer computes only those).
        ``instr_kv``: ``instruction_kv(instr)`` computed beforehand (then ``instr`` is not re-projected)."""
        last = len(self.layers) - 1
        for i, layer in enumerate(self.layers):
            x, cw, sw, _, _ = layer(x, instr, instr_mask, mask, memory_kv=None if instr_kv is None else instr_kv[i],
                                    query_from=output_from if i == last else 0)
            if attentions is not None:
                attentions[f"route_decoder.{i}.cross"] = cw
                attentions[f"route_decoder.{i}.self"] = sw
        return self.norm(x)


class LanguageDecoder(nn.Module):
    """D^l: blocks of cross_att(x̄ → r̄_{1:T}), causal self_att, FFN. With ``cfg.route_end_positions`` = n > 0,
    D^l's memory is r̄_i + ε_{min(T-i, n-1)}: a learned embedding of each state's distance from the newest
    (``route_end_embedding``; the route's length is the speaker's own input), so that what the newest
    state adds can be told from the rest."""

    def __init__(self, cfg: LanaConfig) -> None:
        super().__init__()
        self.layers = nn.ModuleList(DecoderLayer(cfg) for _ in range(cfg.n_language_decoder_layers))
        self.norm = nn.LayerNorm(cfg.d_model)
        self.route_end_embedding = self.new_route_end_embedding(cfg) if cfg.route_end_positions else None

    @staticmethod
    def new_route_end_embedding(cfg: LanaConfig) -> nn.Embedding:
        """ε, zero at first: a D^l given it decodes as it did without it until training moves it."""
        emb = nn.Embedding(cfg.route_end_positions, cfg.d_model)
        nn.init.zeros_(emb.weight)
        return emb

    def mark_route_ends(self, route: Tensor, route_mask: Tensor) -> Tensor:
        """r̄ (B, T, d) with ε of each state's distance from the row's newest state (route_mask (B, T), states
        first); r̄ itself without ``route_end_embedding``."""
        if self.route_end_embedding is None:
            return route
        n = self.route_end_embedding.num_embeddings
        newest = route_mask.long().sum(1, keepdim=True) - 1
        back = (newest - torch.arange(route.shape[1], device=route.device)[None]).clamp(0, n - 1)
        return route + self.route_end_embedding(back)

    def forward(self, x: Tensor, route: Optional[Tensor], route_mask: Tensor, mask: Tensor,
                past: Optional[list[KV]] = None, route_kv: Optional[list[KV]] = None,
                presents: Optional[list[KV]] = None, route_presents: Optional[list[KV]] = None,
                attentions: Optional[Attentions] = None) -> Tensor:
        for i, layer in enumerate(self.layers):
            x, cw, sw, ckv, skv = layer(x, route, route_mask, mask,
                                        past=None if past is None else past[i],
                                        memory_kv=None if route_kv is None else route_kv[i])
            if presents is not None:
                presents.append(skv)
            if route_presents is not None:
                route_presents.append(ckv)
            if attentions is not None:
                attentions[f"language_decoder.{i}.cross"] = cw
                attentions[f"language_decoder.{i}.self"] = sw
        return self.norm(x)


class WordEmbedding(nn.Module):
    """Token ids (B, L) -> word embeddings (B, L, d), no positions (Captum attaches here)."""

    def __init__(self, vocab_size: int, d_model: int, pad_id: int) -> None:
        super().__init__()
        self.embedding = nn.Embedding(vocab_size, d_model, padding_idx=pad_id)

    def forward(self, tokens: Tensor) -> Tensor:
        return self.embedding(tokens)


class TwoLayerHead(nn.Sequential):
    """F^r / F^l: Linear(d, d) - GELU - Linear(d, out)."""

    def __init__(self, d_model: int, out_dim: int) -> None:
        super().__init__(nn.Linear(d_model, d_model), nn.GELU(), nn.Linear(d_model, out_dim))


# ----------------------------------------------------------------------------------------------------
# The model
# ----------------------------------------------------------------------------------------------------

class LanaModel(nn.Module):
    """LANA (§3.1): E^r, E^l, D^r, D^l with F^v, F^θ, τ^t, τ^{O,A}, F^r, F^l and a learned STOP token.

    Named submodules (Captum layer methods attach to them): ``word_embedding``, ``position_embedding``,
    ``view_projection`` (F^v), ``angle_projection`` (F^θ), ``step_embedding`` (τ^t), ``type_embedding``
    (τ^O row 0, τ^A row 1), ``navigable_embedding`` (τ^N: view 0, candidate 1), ``language_encoder``, ``route_encoder``, ``route_decoder``,
    ``language_decoder``, ``action_head`` (F^r), ``word_head`` (F^l); parameter ``stop_token``.
    """

    def __init__(self, config: LanaConfig) -> None:
        super().__init__()
        self.config = cfg = config
        d = cfg.d_model
        self.word_embedding = WordEmbedding(cfg.vocab_size, d, cfg.pad_id)
        self.position_embedding = nn.Embedding(cfg.max_words, d)
        self.word_norm = nn.LayerNorm(d)
        self.view_projection = FeatureProjection(cfg.view_dim, d)
        self.angle_projection = FeatureProjection(cfg.angle_dim, d)
        self.step_embedding = nn.Embedding(cfg.max_steps, d)
        self.type_embedding = nn.Embedding(2, d)
        self.navigable_embedding = nn.Embedding(2, d)
        self.stop_token = nn.Parameter(torch.zeros(d))
        self.embedding_dropout = nn.Dropout(cfg.dropout)
        self.language_encoder = LanguageEncoder(cfg)
        self.route_encoder = RouteEncoder(cfg)
        self.route_decoder = RouteDecoder(cfg)
        self.language_decoder = LanguageDecoder(cfg)
        self.action_head = TwoLayerHead(d, 1)
        # F^r's output bias adds the same number to every logit of a step, which the softmax ignores: its
        # exact gradient is 0, so it is frozen (Adam would turn round-off into lr-sized random steps)
        self.action_head[2].bias.requires_grad_(False)
        self.word_head = TwoLayerHead(d, cfg.vocab_size)
        self.apply(self._init_weights)
        # τ^t, τ^{O,A}, τ^N and STOP sit beside the LayerNorm'd F^v(v), F^θ(θ) (unit scale per feature):
        # at std 0.02 they are invisible until Adam has grown them (~1/lr steps), and words at 0.02 beside
        # the layers' biases collapse E^l's output to one vector (measured on toy2: docs/history/agents_v2.md)
        for emb in (self.step_embedding, self.type_embedding, self.navigable_embedding):
            nn.init.normal_(emb.weight, std=1.0)
        nn.init.normal_(self.stop_token, std=1.0)
        if self.language_decoder.route_end_embedding is not None:
            nn.init.zeros_(self.language_decoder.route_end_embedding.weight)

    def add_route_end_embedding(self, positions: int) -> nn.Embedding:
        """Give D^l a route-end embedding ε of `positions` rows (zero: the words decoded do not change until
        it is trained); the config records it, so the checkpoint saved after loads with it."""
        if self.config.route_end_positions:
            raise ConfigError(f"D^l already has a route-end embedding of {self.config.route_end_positions} positions")
        self.config = dataclasses.replace(self.config, route_end_positions=positions)
        emb = LanguageDecoder.new_route_end_embedding(self.config).to(self.stop_token.device)
        self.language_decoder.route_end_embedding = emb
        return emb

    @staticmethod
    def _init_weights(module: nn.Module) -> None:
        if isinstance(module, nn.Linear):
            nn.init.normal_(module.weight, std=0.02)
            if module.bias is not None:
                nn.init.zeros_(module.bias)
        elif isinstance(module, nn.Embedding):
            nn.init.normal_(module.weight, std=0.02)
            if module.padding_idx is not None:
                with torch.no_grad():
                    module.weight[module.padding_idx].zero_()

    # -- embeddings ------------------------------------------------------------------------------

    def embed_words(self, tokens: Optional[Tensor] = None, word_embeds: Optional[Tensor] = None,
                    offset: int = 0) -> Tensor:
        """LayerNorm(word embedding (or given ``word_embeds`` (B, L, d)) + position embedding of
        offset..offset+L-1), as BERT's embedding layer."""
        if (tokens is None) == (word_embeds is None):
            raise ValueError("pass exactly one of tokens or word_embeds")
        x = self.word_embedding(tokens) if word_embeds is None else word_embeds
        n = x.shape[1]
        if offset + n > self.config.max_words:
            raise ConfigError(f"word position {offset + n - 1} is beyond LanaConfig field 'max_words' "
                              f"({self.config.max_words})")
        x = x + self.position_embedding(torch.arange(offset, offset + n, device=x.device))
        return self.embedding_dropout(self.word_norm(x))

    def _step(self, step: Tensor) -> Tensor:
        """τ^t; steps at or beyond max_steps share the last embedding (saturating elapsed-step count)."""
        return self.step_embedding(step.long().clamp(0, self.config.max_steps - 1))

    def embed_observation(self, view_feats: Optional[Tensor] = None, angle_feats: Optional[Tensor] = None,
                          step: Optional[Tensor] = None, *, view_embeds: Optional[Tensor] = None,
                          navigable: Optional[Tensor] = None) -> Tensor:
        """O_t: o_{t,k} = F^v(v_{t,k}) + F^θ(θ_{t,k}) + τ^t + τ^O + τ^N_{k}.

        view_feats (B, K, D_v) or ``view_embeds`` = F^v(view_feats) (B, K, d) (attribution);
        angle_feats (B, K, 4); step (B,) long; ``navigable`` (B, K) bool marks the candidate tokens
        (τ^N, the navigation-type embedding of LANA's and HAMT's code; default: none navigable).
        Returns (B, K, d).
        """
        if (view_feats is None) == (view_embeds is None):
            raise ValueError("pass exactly one of view_feats or view_embeds")
        if angle_feats is None or step is None:
            raise ValueError("angle_feats and step are required")
        v = self.view_projection(view_feats) if view_embeds is None else view_embeds
        o = v + self.angle_projection(angle_feats) + self._step(step)[:, None, :] \
            + self.type_embedding.weight[OBSERVATION_TYPE]
        if navigable is None:
            o = o + self.navigable_embedding.weight[0]
        else:
            o = o + self.navigable_embedding(navigable.long())
        return self.embedding_dropout(o)

    def embed_action(self, action_feat: Optional[Tensor], action_angle: Tensor, step: Tensor, *,
                     action_view_embed: Optional[Tensor] = None) -> Tensor:
        """a_t = F^v(v_{t,a_t}) + F^θ(θ_{t,a_t}) + τ^t + τ^A: (B, D_v), (B, 4), (B,) -> (B, d)."""
        if (action_feat is None) == (action_view_embed is None):
            raise ValueError("pass exactly one of action_feat or action_view_embed")
        v = self.view_projection(action_feat) if action_view_embed is None else action_view_embed
        a = v + self.angle_projection(action_angle) + self._step(step) + self.type_embedding.weight[ACTION_TYPE]
        return self.embedding_dropout(a)

    # -- E^l: instruction ------------------------------------------------------------------------

    def encode_instruction(self, tokens: Optional[Tensor] = None, mask: Optional[Tensor] = None, *,
                           word_embeds: Optional[Tensor] = None, return_attention: bool = False) -> EncoderOutput:
        """x̄ = E^l(X), bidirectional. tokens (B, L) long or word_embeds (B, L, d); mask (B, L) bool
        (default: tokens != pad, or all True with word_embeds). Returns hidden (B, L, d)."""
        x = self.embed_words(tokens, word_embeds)
        if mask is None:
            mask = tokens != self.config.pad_id if tokens is not None else \
                torch.ones(x.shape[:2], dtype=torch.bool, device=x.device)
        mask = mask.bool()
        attentions: Optional[Attentions] = {} if return_attention else None
        hidden = self.language_encoder(x, _key_mask(mask), attentions=attentions)
        return EncoderOutput(hidden, mask, attentions)

    # -- E^r: route ------------------------------------------------------------------------------

    def route_state(self, action_feat: Optional[Tensor], action_angle: Tensor, step: Tensor,
                    obs_tokens: Tensor, obs_mask: Tensor, return_attention: bool = False, *,
                    action_view_embed: Optional[Tensor] = None) -> RouteStateOutput:
        """r_t = a_t + cross_att(a_t, O_t).

        action_feat (B, D_v) / action_angle (B, 4): view feature and angle of the chosen action (for
        STOP pass zeros for both); step (B,) long; obs_tokens O_t (B, K, d) from ``embed_observation``;
        obs_mask (B, K) bool. r_t depends only on (a_t, O_t, t): compute it once and reuse it.
        """
        a = self.embed_action(action_feat, action_angle, step, action_view_embed=action_view_embed)
        attentions: Optional[Attentions] = {} if return_attention else None
        r = self.route_encoder.state(a, obs_tokens, obs_mask.bool(), attentions=attentions)
        return RouteStateOutput(r, attentions)

    def encode_route(self, route_states: Tensor, route_mask: Tensor,
                     return_attention: bool = False) -> EncoderOutput:
        """r̄ = E^r self-attention over [r_1..r_T]: route_states (B, T, d), route_mask (B, T) bool."""
        route_mask = route_mask.bool()
        attentions: Optional[Attentions] = {} if return_attention else None
        hidden = self.route_encoder(route_states, _key_mask(route_mask), attentions=attentions)
        return EncoderOutput(hidden, route_mask, attentions)

    # -- following: E^r + D^r + F^r --------------------------------------------------------------

    def encode_step(self, history: Tensor, history_mask: Tensor, obs_tokens: Tensor, obs_mask: Tensor,
                    return_attention: bool = False) -> EncoderOutput:
        """E^r self-attention over [r_1..r_{t-1}, O_t, STOP] (B, H+K+1, d): the part of a following step
        that does not read the instruction, so the points of a word attribution can share it."""
        b = history.shape[0]
        seq = torch.cat([history, obs_tokens, self.stop_token.expand(b, 1, -1)], dim=1)
        mask = torch.cat([history_mask.bool(), obs_mask.bool(), torch.ones(b, 1, dtype=torch.bool,
                                                                          device=seq.device)], dim=1)
        attentions: Optional[Attentions] = {} if return_attention else None
        return EncoderOutput(self.route_encoder(seq, _key_mask(mask), attentions=attentions), mask, attentions)

    def follow_step(self, instr: Tensor, instr_mask: Tensor, history: Tensor, history_mask: Tensor,
                    obs_tokens: Tensor, obs_mask: Tensor, candidate_mask: Tensor,
                    return_attention: bool = False, all_tokens: bool = False, *,
                    encoded: Optional[EncoderOutput] = None, instr_kv: Optional[list[KV]] = None) -> ActionOutput:
        """One instruction-following step.

        instr x̄ (B, L, d) and instr_mask (B, L) from ``encode_instruction``; history [r_1..r_{t-1}]
        (B, H, d) (H may be 0) with history_mask (B, H); obs_tokens O_t (B, K, d), obs_mask (B, K);
        candidate_mask (B, K) bool: which tokens of O_t are navigable actions. The STOP token is
        appended after O_t. Returns logits (B, K+1): STOP last (always allowed), tokens that are not
        (valid) candidates at -inf. ``encoded``: ``encode_step`` of these inputs computed beforehand
        (its batch may be 1 for any B: it is broadcast). ``instr_kv``: D^r's cross-attention keys/values
        over these rows of x̄ (``route_decoder.instruction_kv``), projected once per rollout.

        Only the candidate tokens and STOP are scored, so D^r's last layer computes queries and FFN for
        the tokens from the first candidate on (history and the 36 view tokens stay keys): the same logits at
        about 4/5 of the cost. ``all_tokens`` (implied by ``return_attention``, whose maps cover
        every token) runs it for all, and ``hidden`` then covers all of Ō_t.
        """
        b, h, k = instr.shape[0], history.shape[1], obs_tokens.shape[1]
        ones = torch.ones(b, 1, dtype=torch.bool, device=instr.device)
        valid = torch.cat([candidate_mask.bool() & obs_mask.bool(), ones], dim=1).expand(b, -1)
        full = all_tokens or return_attention
        first = 0 if full else int(valid.any(0).nonzero()[0])   # history and earlier tokens are never scored
        attentions: Optional[Attentions] = {} if return_attention else None
        if encoded is None:
            encoded = self.encode_step(history, history_mask, obs_tokens, obs_mask, return_attention)
            if return_attention:
                attentions.update(encoded.attentions)
        seq, mask = encoded.hidden.expand(b, -1, -1), encoded.mask.expand(b, -1)
        hidden = self.route_decoder(seq, instr, _key_mask(instr_mask.bool()), _key_mask(mask),
                                    attentions=attentions, output_from=0 if full else h + first, instr_kv=instr_kv)
        if full:
            hidden = hidden[:, h:]
        logits = self.action_head(hidden).squeeze(-1)
        if first:
            logits = torch.cat([logits.new_full((b, first), float("-inf")), logits], dim=1)
        logits = logits.masked_fill(~valid, float("-inf"))
        assert logits.shape == (b, k + 1)
        return ActionOutput(logits, hidden, attentions, hidden_from=first)

    # -- generation: E^l (causal) + D^l + F^l ----------------------------------------------------

    def decode_words(self, prev_tokens: Optional[Tensor] = None, route: Optional[Tensor] = None,
                     route_mask: Optional[Tensor] = None, cache: Optional[WordCache] = None,
                     return_attention: bool = False, *, word_embeds: Optional[Tensor] = None) -> WordOutput:
        """Next-word logits q_l given previous words and r̄.

        prev_tokens (B, L) long (starting with BOS; right padding is fine: the causal mask keeps real
        positions from seeing pads) or word_embeds (B, L, d); route r̄ (B, T, d) from ``encode_route``
        with route_mask (B, T). With ``cache`` (from a previous call) prev_tokens holds only the new
        token(s), route/route_mask may be omitted (the cached cross K/V over r̄ are used), and the cost
        is that of the new tokens only. Returns logits (B, L, V) and the cache covering all words so far.
        """
        offset = 0 if cache is None else cache.length
        x = self.embed_words(prev_tokens, word_embeds, offset=offset)
        causal = _causal_mask(x.shape[1], offset, x.device)
        if cache is None:
            if route is None or route_mask is None:
                raise ValueError("route and route_mask are required without a cache")
            route_mask = route_mask.bool()
            route = self.language_decoder.mark_route_ends(route, route_mask)
            route_kv = None
        else:
            route, route_mask, route_kv = None, cache.route_mask, cache.decoder_cross
        attentions: Optional[Attentions] = {} if return_attention else None
        enc_presents: list[KV] = []
        dec_presents: list[KV] = []
        cross_presents: list[KV] = []
        h = self.language_encoder(x, causal, past=None if cache is None else cache.encoder,
                                  presents=enc_presents, attentions=attentions)
        h = self.language_decoder(h, route, _key_mask(route_mask), causal,
                                  past=None if cache is None else cache.decoder_self, route_kv=route_kv,
                                  presents=dec_presents, route_presents=cross_presents, attentions=attentions)
        logits = self.word_head(h)
        new_cache = WordCache(enc_presents, dec_presents, cross_presents, route_mask, offset + x.shape[1])
        return WordOutput(logits, new_cache, h, attentions)


# ----------------------------------------------------------------------------------------------------
# Helpers
# ----------------------------------------------------------------------------------------------------

def count_parameters(model: nn.Module, trainable_only: bool = False) -> int:
    """Number of (unique) parameters; works on the meta device."""
    seen, total = set(), 0
    for p in model.parameters():
        if id(p) in seen or (trainable_only and not p.requires_grad):
            continue
        seen.add(id(p))
        total += p.numel()
    return total


def word_loss(logits: Tensor, targets: Tensor, pad_id: int = 0, label_smoothing: float = 0.0) -> Tensor:
    """Mean token cross-entropy of q_l against targets (B, L), ignoring pad positions."""
    return F.cross_entropy(logits.reshape(-1, logits.shape[-1]), targets.reshape(-1), ignore_index=pad_id,
                           label_smoothing=label_smoothing)


def action_loss(logits: Tensor, targets: Tensor, ignore_index: int = -100, reduction: str = "mean") -> Tensor:
    """Cross-entropy of p_t (B, K+1) against target indices (B,) (K = STOP); -100 = no target; mean or
    sum over rows. Targets must be candidates or STOP (masked logits are -inf)."""
    return F.cross_entropy(logits, targets, ignore_index=ignore_index, reduction=reduction)
