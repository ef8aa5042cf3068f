"""Instruction generation: route -> words with LANA's language side (E^r, E^l causal, D^l, F^l).

A route is a list of route states r_1..r_T. From a path (scan, viewpoints, start heading) they are
computed in one batch, since r_t depends only on a_t, O_t and t: at viewpoint i < T the action is the
move to viewpoint i+1, at the last one STOP. During following, the rollout's r_1..r_t are reused as
they are (partial routes). Generation is greedy or beam search with the key/value cache; each word
comes with its log-probability and its attention over route steps (D^l cross-attention, mean over
heads and layers).
"""
from __future__ import annotations

from dataclasses import dataclass, replace
from typing import Sequence

import numpy as np
import torch

from ..data.vocab import detokenize
from ..world.world import World
from .observation import N_VIEWS, Observation, action_features, collate, observe

__all__ = ["Description", "PhraseBans", "path_observations", "route_states", "routes_states", "describe_states",
           "beam_search"]


@dataclass
class Description:
    """A generated instruction for one route."""

    words: list[str]
    token_ids: list[int]
    log_probs: np.ndarray             # (L,) log q_l(w_l) of each word (EOS excluded)
    route_attention: np.ndarray       # (L, T) attention of each word over route steps, rows sum to 1
    eos_log_prob: float | None = None
    route_attention_heads: np.ndarray | None = None   # (L, layers, heads, T): D^l cross-attention per layer/head

    @property
    def text(self) -> str:
        return detokenize(self.words)

    @property
    def mean_log_prob(self) -> float:
        return float(self.log_probs.mean()) if len(self.log_probs) else 0.0


def path_observations(world: World, scan: str, path: Sequence[str], heading: float, stop: bool = True
                      ) -> tuple[list[Observation], list[int]]:
    """O_t along a path and the token index of each action (the move to the next viewpoint; STOP = -1).

    With `stop=False` the route ends with its last move, as a rollout's route so far after
    len(path) - 1 moves: O_t at path[0..-2] with the moves to path[1..], no STOP state at path[-1].
    """
    obs, actions = [], []
    h = float(heading)
    for i, vp in enumerate(path if stop else path[:-1]):
        o = observe(world, scan, vp, h)
        obs.append(o)
        if i + 1 < len(path):
            tok = o.token_of(path[i + 1])
            actions.append(tok)
            h = o.candidates[tok - N_VIEWS].abs_heading
        else:
            actions.append(-1)
    return obs, actions


def routes_states(model, routes: Sequence[tuple[Sequence[Observation], Sequence[int]]],
                  feature_scale: Sequence[torch.Tensor] | None = None) -> list[torch.Tensor]:
    """r_1..r_T for several routes at once: every step of every route in one batch.

    Each route is (observations, actions) from `path_observations`; action -1 is STOP (zero
    feature and angle). `feature_scale`, one (D,) tensor per route, multiplies every view feature
    of that route (environmental dropout in training). Returns one (T_i, d) tensor per route.
    """
    device = next(model.parameters()).device
    obs = [o for r in routes for o in r[0]]
    acts = torch.tensor([a for r in routes for a in r[1]], dtype=torch.long, device=device)
    step = torch.cat([torch.arange(len(r[0])) for r in routes]).to(device)
    batch = collate(obs, device)
    if feature_scale is not None:
        scale = torch.cat([s.to(device).expand(len(r[0]), -1) for r, s in zip(routes, feature_scale)])
        batch = replace(batch, features=batch.features * scale[:, None, :])
    tokens = model.embed_observation(batch.features, batch.angles, step, navigable=batch.candidate_mask)
    feat, angle = action_features(batch, acts)
    states = model.route_state(feat, angle, step, tokens, batch.obs_mask).state
    return list(torch.split(states, [len(r[0]) for r in routes]))


def route_states(model, observations: Sequence[Observation], actions: Sequence[int]) -> torch.Tensor:
    """r_1..r_T (T, d) of one route."""
    return routes_states(model, [(observations, actions)])[0]


def _pad_routes(states: Sequence[torch.Tensor]) -> tuple[torch.Tensor, torch.Tensor]:
    b, t = len(states), max(max(s.shape[0] for s in states), 1)
    d, device = states[0].shape[-1], states[0].device
    out = torch.zeros(b, t, d, device=device)
    mask = torch.zeros(b, t, dtype=torch.bool, device=device)
    for i, s in enumerate(states):
        out[i, : s.shape[0]] = s
        mask[i, : s.shape[0]] = True
    return out, mask


def _word_log_probs(logits: torch.Tensor, cfg) -> torch.Tensor:
    """log q_l over the vocabulary (the last axis) with PAD and BOS excluded (they are never generated)."""
    logits = logits.float().clone()
    logits[..., [cfg.pad_id, cfg.bos_id]] = float("-inf")
    return torch.log_softmax(logits, -1)


def _route_attention(attentions: dict, n_layers: int) -> torch.Tensor:
    """D^l cross-attention of the new word over the route steps, per layer and head: (B, layers, heads, T)."""
    return torch.stack([attentions[f"language_decoder.{i}.cross"][:, :, -1, :] for i in range(n_layers)], 1)


class PhraseBans(tuple):
    """A row's banned word-id phrases, with the longer phrases that stay allowed where one of them
    ends with a banned one ("coffee table" reached, "table" not): the longest name wins."""

    allowed: tuple = ()

    def __new__(cls, phrases=(), allowed=()):
        out = super().__new__(cls, (tuple(p) for p in phrases))
        out.allowed = tuple(tuple(q) for q in allowed)
        return out

    def split(self) -> tuple[list[int], list[tuple[int, ...]]]:
        """(ids masked after any words: one-word bans no allowed phrase ends with, the phrases to check)."""
        if not hasattr(self, "_split"):
            ends = {q[-1] for q in self.allowed}
            always = sorted({p[0] for p in self if len(p) == 1 and p[0] not in ends})
            self._split = (always, [p for p in self if len(p) > 1 or p[0] in ends])
        return self._split


def _ends_with(hist: Sequence[int], prefix: Sequence[int]) -> bool:
    return len(hist) >= len(prefix) and tuple(hist[len(hist) - len(prefix):]) == tuple(prefix)


def _banned_here(hist: Sequence[int], ph: tuple[int, ...], allowed: tuple) -> bool:
    """Whether the next word ph[-1] would complete the banned phrase `ph` (and no longer allowed one)."""
    if not _ends_with(hist, ph[:-1]):
        return False
    return not any(len(q) > len(ph) and q[-len(ph):] == ph and _ends_with(hist, q[:-1]) for q in allowed)


def _apply_bans(logp: torch.Tensor, histories: Sequence[Sequence[int]], bans,
                detours: Sequence[Sequence[tuple[tuple[int, ...], tuple[int, ...]]]] | None = None) -> torch.Tensor:
    """Word sequences a row may not produce (as Hugging Face's bad_words_ids): the last id of a banned
    phrase is masked where the words so far end with the rest of it (unless they end a longer allowed
    phrase, `PhraseBans.allowed`). `detours`: per row, (exact words so far, ids) pairs: the ids are
    masked only after exactly those words. Log-probs stay the model's own."""
    if bans is None and not detours:
        return logp
    masked = logp.clone()
    for r, hist in enumerate(histories):
        row = (bans[r] if bans is not None else None) or ()
        if not isinstance(row, PhraseBans):
            row = PhraseBans(row)
        always, check = row.split()
        if always:
            masked[r, always] = float("-inf")
        for ph in check:
            if _banned_here(hist, ph, row.allowed):
                masked[r, ph[-1]] = float("-inf")
        for words_so_far, ids in (detours[r] if detours else ()):
            if len(hist) == len(words_so_far) and tuple(hist) == words_so_far:
                masked[r, list(ids)] = float("-inf")
    return masked


def _dead_end(hist: Sequence[int], wanted: int, phrases) -> tuple[int, tuple[int, ...]] | None:
    """If `wanted` (the model's own next word) would complete a banned multi-word phrase: where that
    phrase began, and the first words of every banned phrase with the same rest ("dining", "living"
    ... for "room"), none of which the row may say there."""
    allowed = getattr(phrases, "allowed", ())
    for ph in phrases or ():
        if len(ph) > 1 and ph[-1] == wanted and _banned_here(hist, ph, allowed):
            firsts = sorted({q[0] for q in phrases if len(q) == len(ph) and q[1:] == ph[1:]})
            return len(hist) - len(ph) + 1, tuple(firsts)
    return None


#: how many times a guarded greedy report may back off to the start of a banned phrase it walked into
MAX_BACKOFFS = 4


@torch.no_grad()
def describe_states(model, vocab, states: Sequence[torch.Tensor], beam_size: int = 1,
                    max_len: int | None = None, length_penalty: float = 1.0,
                    bans: Sequence[Sequence[tuple[int, ...]]] | None = None,
                    decode: str = "cached") -> list[Description]:
    """Describe B routes given as (T_i, d) route-state tensors (greedy when beam_size == 1).

    `bans`: per route, word-id phrases it may not say (e.g. a stop claim on a route that has not ended).
    Greedy decoding backs off from a banned phrase it has begun: where the model's own next word would
    complete one ("the dining" -> "room"), the row is decoded again with that phrase's first word (and
    those of the banned phrases ending alike) excluded where it began, after exactly the words before
    it; at most `MAX_BACKOFFS` times;
    a beam keeps other hypotheses instead.
    `decode`: "cached" (one new token per word through the key/value cache) or "full" (the reference:
    E^l and D^l re-run over the whole prefix for every word, as LANA's code does); same words."""
    if decode not in ("cached", "full"):
        raise ValueError(f"decode must be 'cached' or 'full', not {decode!r}")
    if bans is not None and len(bans) != len(states):
        raise ValueError(f"bans has {len(bans)} entries for {len(states)} routes")
    if beam_size > 1:
        return [beam_search(model, vocab, s, beam_size, max_len, length_penalty, None if bans is None else bans[i])
                for i, s in enumerate(states)]
    out, ends = _greedy(model, vocab, states, max_len, bans, None, decode)
    if bans is None:
        return out
    detours: list[list[tuple[tuple[int, ...], tuple[int, ...]]]] = [[] for _ in states]
    for _ in range(MAX_BACKOFFS):
        rows = [i for i, e in enumerate(ends) if e is not None]
        if not rows:
            break
        for i in rows:
            at, firsts = ends[i]
            detours[i].append((tuple(out[i].token_ids[:at]), firsts))
        again, again_ends = _greedy(model, vocab, [states[i] for i in rows], max_len, [bans[i] for i in rows],
                                    [detours[i] for i in rows], decode)
        ends = [None] * len(states)
        for i, d, e in zip(rows, again, again_ends):
            out[i], ends[i] = d, e
    return out


def _greedy(model, vocab, states, max_len, bans, detours, decode) -> tuple[list[Description], list]:
    """Batched greedy decoding under `bans` / `detours`; also, per row, where its first dead end began
    (`_dead_end`: a banned phrase it had begun and the model wanted to finish), or None."""
    cfg = model.config
    max_len = min(max_len or cfg.max_words - 1, cfg.max_words - 1)
    route, mask = _pad_routes(states)
    enc = model.encode_route(route, mask)
    b = route.shape[0]
    inp = torch.full((b, 1), cfg.bos_id, dtype=torch.long, device=route.device)
    cache = None
    finished = torch.zeros(b, dtype=torch.bool, device=route.device)
    words: list[list[int]] = [[] for _ in range(b)]
    lps: list[list[float]] = [[] for _ in range(b)]
    atts: list[list[np.ndarray]] = [[] for _ in range(b)]
    eos_lp: list[float | None] = [None] * b
    ends: list = [None] * b
    prefix = inp
    for _ in range(max_len):
        if decode == "cached":
            out = model.decode_words(inp, enc.hidden, enc.mask, cache=cache, return_attention=True)
            cache = out.cache
        else:
            out = model.decode_words(prefix, enc.hidden, enc.mask, return_attention=True)
        logp = _word_log_probs(out.logits[:, -1], cfg)
        allowed = _apply_bans(logp, words, bans, detours)
        nxt = allowed.argmax(-1)
        if bans is not None:
            wanted = logp.argmax(-1)
            for i in (wanted != nxt).nonzero().flatten().tolist():
                if ends[i] is None and not finished[i]:
                    ends[i] = _dead_end(words[i], int(wanted[i]), bans[i])
        att = _route_attention(out.attentions, cfg.n_language_decoder_layers)
        for i in range(b):
            if finished[i]:
                continue
            tok = int(nxt[i])
            if tok == cfg.eos_id:
                finished[i] = True
                eos_lp[i] = float(logp[i, tok])
                continue
            words[i].append(tok)
            lps[i].append(float(logp[i, tok]))
            atts[i].append(att[i, ..., : states[i].shape[0]].cpu().numpy().copy())
        if bool(finished.all()):
            break
        inp = nxt[:, None]
        prefix = torch.cat([prefix, inp], dim=1)
    return [_description(vocab, words[i], lps[i], atts[i], states[i].shape[0], eos_lp[i]) for i in range(b)], ends


def _description(vocab, ids, lps, atts, t, eos_lp) -> Description:
    """`atts`: per word, (layers, heads, T) maps; the description keeps them and their mean (L, T)."""
    heads = np.asarray(atts, np.float32)
    heads = heads.reshape((len(ids),) + (heads.shape[1:] if heads.ndim == 4 else (0, 0, t)))
    mean = heads.mean(axis=(1, 2)) if heads.size else np.zeros((len(ids), t), np.float32)
    return Description(words=[vocab.itos[j] for j in ids], token_ids=list(ids), log_probs=np.asarray(lps, np.float32),
                       route_attention=mean.astype(np.float32), eos_log_prob=eos_lp, route_attention_heads=heads)


@torch.no_grad()
def beam_search(model, vocab, states: torch.Tensor, beam_size: int = 3, max_len: int | None = None,
                length_penalty: float = 1.0, bans: Sequence[tuple[int, ...]] | None = None) -> Description:
    """Beam search for one route (T, d); hypotheses ranked by sum log q / length**length_penalty."""
    cfg = model.config
    max_len = min(max_len or cfg.max_words - 1, cfg.max_words - 1)
    route, mask = _pad_routes([states])
    enc = model.encode_route(route, mask)
    k = beam_size
    hidden, rmask = enc.hidden.expand(k, -1, -1), enc.mask.expand(k, -1)
    dev = route.device
    inp = torch.full((k, 1), cfg.bos_id, dtype=torch.long, device=dev)
    scores = torch.zeros(k, device=dev)
    scores[1:] = float("-inf")          # all beams start identical: keep one
    seqs: list[list[int]] = [[] for _ in range(k)]
    lps: list[list[float]] = [[] for _ in range(k)]
    atts: list[list[np.ndarray]] = [[] for _ in range(k)]
    finished: list[tuple[float, list[int], list[float], list[np.ndarray], float]] = []
    cache = None
    t = states.shape[0]
    for _ in range(max_len):
        out = model.decode_words(inp, hidden, rmask, cache=cache, return_attention=True)
        logp = _word_log_probs(out.logits[:, -1], cfg)
        att = _route_attention(out.attentions, cfg.n_language_decoder_layers)
        allowed = _apply_bans(logp, seqs, None if bans is None else [bans] * len(seqs))
        total = (scores[:, None] + allowed).reshape(-1)
        top = torch.topk(total, 2 * k)
        new_rows, new_tok, new_scores = [], [], []
        for val, flat in zip(top.values.tolist(), top.indices.tolist()):
            if val == float("-inf"):
                break
            row, tok = divmod(flat, logp.shape[-1])
            if tok == cfg.eos_id:
                n = max(len(seqs[row]), 1)
                finished.append((val / n ** length_penalty, seqs[row], lps[row], atts[row], float(logp[row, tok])))
                continue
            new_rows.append(row)
            new_tok.append(tok)
            new_scores.append(val)
            if len(new_rows) == k:
                break
        best_done = max((f[0] for f in finished), default=float("-inf"))
        if not new_rows or (len(finished) >= k and
                            max(new_scores) / (len(seqs[0]) + 1) ** length_penalty < best_done):
            break
        index = torch.tensor(new_rows, device=dev)
        seqs = [seqs[r] + [tk] for r, tk in zip(new_rows, new_tok)]
        lps = [lps[r] + [float(logp[r, tk])] for r, tk in zip(new_rows, new_tok)]
        atts = [atts[r] + [att[r, ..., :t].cpu().numpy().copy()] for r in new_rows]
        scores = torch.tensor(new_scores, device=dev)
        cache = out.cache.reorder(index)
        inp = torch.tensor(new_tok, device=dev)[:, None]
        if len(new_rows) < k:      # keep the beam width constant by padding with dead hypotheses
            pad = k - len(new_rows)
            cache = cache.reorder(torch.cat([torch.arange(len(new_rows), device=dev), torch.zeros(pad, dtype=torch.long, device=dev)]))
            inp = torch.cat([inp, inp[:1].expand(pad, 1)])
            scores = torch.cat([scores, torch.full((pad,), float("-inf"), device=dev)])
            seqs += [seqs[0]] * pad
            lps += [lps[0]] * pad
            atts += [atts[0]] * pad
    if not finished:   # ran out of length: take the best open hypothesis
        i = int(scores.argmax())
        return _description(vocab, seqs[i], lps[i], atts[i], t, None)
    _, ids, lp, at, eos = max(finished, key=lambda f: f[0])
    return _description(vocab, ids, lp, at, t, eos)
