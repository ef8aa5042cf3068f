"""LANA network (lana_explain.model.lana): shapes, STOP, masking, cache, attention capture, sizes."""
from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from lana_explain.errors import ConfigError
from lana_explain.model import (ActionOutput, LanaConfig, LanaModel, WordOutput, action_loss, count_parameters,
                                word_loss)

V, DV, B, L, K, T = 50, 24, 3, 9, 7, 4


@pytest.fixture(scope="module")
def model() -> LanaModel:
    torch.manual_seed(0)
    cfg = LanaConfig.tiny(V, view_dim=DV, d_model=32, n_heads=4, d_ff=64, max_words=24, max_steps=16)
    return LanaModel(cfg).eval()


def _instruction(seed: int = 0):
    g = torch.Generator().manual_seed(seed)
    tokens = torch.randint(4, V, (B, L), generator=g)
    tokens[:, 0] = 2
    lengths = torch.tensor([L, L - 3, 4])
    for b, n in enumerate(lengths):
        tokens[b, n:] = 0
    return tokens, tokens != 0


def _observation(model: LanaModel, step: int, seed: int = 0):
    g = torch.Generator().manual_seed(100 + seed + step)
    views = torch.randn(B, K, DV, generator=g)
    heading = torch.rand(B, K, generator=g) * 2 * math.pi
    elev = torch.rand(B, K, generator=g) - 0.5
    angles = torch.stack([heading.cos(), heading.sin(), elev.cos(), elev.sin()], -1)
    obs_mask = torch.ones(B, K, dtype=torch.bool)
    obs_mask[2, -2:] = False  # a row with padded views
    cand = torch.zeros(B, K, dtype=torch.bool)
    cand[0, [1, 3]] = True
    cand[1, [0]] = True
    cand[2, [2, 4, K - 1]] = True  # K-1 is padded in row 2: must stay masked
    tokens = model.embed_observation(views, angles, torch.full((B,), step))
    return views, angles, tokens, obs_mask, cand


def _route(model: LanaModel, n: int = T, seed: int = 0):
    states = []
    for t in range(n):
        views, angles, obs, obs_mask, _ = _observation(model, t, seed)
        r = model.route_state(views[:, 0], angles[:, 0], torch.full((B,), t), obs, obs_mask).state
        states.append(r)
    states = torch.stack(states, 1)
    mask = torch.ones(B, n, dtype=torch.bool)
    mask[1, n - 1:] = False  # a shorter route
    return states, mask


# --------------------------------------------------------------------------------------------- config

def test_config_json_round_trip_and_validation():
    cfg = LanaConfig.tiny(123)
    assert LanaConfig.from_dict(cfg.to_dict()) == cfg
    with pytest.raises(ConfigError, match="n_heads"):
        LanaConfig.tiny(123, d_model=130)
    with pytest.raises(ConfigError, match="'dropout'"):
        LanaConfig.tiny(123, dropout=1.5)
    with pytest.raises(ConfigError, match="'colour'"):
        LanaConfig.from_dict({**cfg.to_dict(), "colour": 1}, source="x.json")
    with pytest.raises(ConfigError, match="x.json.*'d_model'"):
        LanaConfig.from_dict({**cfg.to_dict(), "d_model": "big"}, source="x.json")
    with pytest.raises(ConfigError, match="vocab_size"):
        LanaConfig.from_dict({"d_model": 64})


def test_paper_preset_parameter_count_near_143M():
    # R2R's train vocabulary at min count 1 has a few thousand words; check the whole plausible range.
    for vocab_size in (3000, 3500, 4000):
        with torch.device("meta"):
            m = LanaModel(LanaConfig.paper(vocab_size))
        n = count_parameters(m)
        assert abs(n - 143e6) / 143e6 < 0.15, (vocab_size, n)
    cfg = LanaConfig.paper(3500)
    assert (cfg.d_model, cfg.n_heads, cfg.n_language_encoder_layers, cfg.n_route_encoder_layers,
            cfg.n_route_decoder_layers, cfg.n_language_decoder_layers, cfg.d_ff) == (768, 12, 9, 1, 4, 4, 3072)


def test_tiny_preset_is_small():
    m = LanaModel(LanaConfig.tiny(400))
    assert 1e6 < count_parameters(m) < 5e6


def test_named_submodules_exist(model):
    for name in ("word_embedding", "view_projection", "angle_projection", "step_embedding", "type_embedding",
                 "language_encoder", "route_encoder", "route_decoder", "language_decoder", "action_head",
                 "word_head"):
        assert isinstance(getattr(model, name), torch.nn.Module), name
    tokens, _ = _instruction()
    assert model.word_embedding(tokens).shape == (B, L, model.config.d_model)
    assert model.view_projection(torch.randn(2, 5, DV)).shape == (2, 5, model.config.d_model)


# --------------------------------------------------------------------------------------------- following

def test_follow_step_shapes_stop_last_and_masking(model):
    tokens, mask = _instruction()
    instr = model.encode_instruction(tokens, mask)
    assert instr.hidden.shape == (B, L, model.config.d_model)
    d = model.config.d_model
    for h in (0, 2):
        history = torch.randn(B, h, d)
        history_mask = torch.ones(B, h, dtype=torch.bool)
        _, _, obs, obs_mask, cand = _observation(model, h)
        out = model.follow_step(instr.hidden, instr.mask, history, history_mask, obs, obs_mask, cand)
        assert isinstance(out, ActionOutput)
        assert out.logits.shape == (B, K + 1) and out.stop_index == K
        valid = torch.cat([cand & obs_mask, torch.ones(B, 1, dtype=torch.bool)], 1)
        assert torch.isneginf(out.logits[~valid]).all()
        assert torch.isfinite(out.logits[valid]).all()
        assert torch.isfinite(out.logits[:, -1]).all()  # STOP always available
        probs = out.logits.softmax(-1)
        assert torch.allclose(probs.sum(-1), torch.ones(B))
        assert out.hidden.shape == (B, K + 1, d)


def test_follow_step_skips_view_queries_in_the_last_layer_with_the_same_logits_and_gradients(model):
    """D^r's last layer computes only the candidate and STOP rows; logits and parameter gradients equal the
    full layer's, and hidden covers the tokens from the first candidate on."""
    tokens, mask = _instruction()
    d = model.config.d_model
    cand = torch.zeros(B, K, dtype=torch.bool)
    cand[0, [3, 5]] = True
    cand[1, [4]] = True
    cand[2, [6]] = True
    hist, hist_mask = torch.randn(B, 2, d), torch.tensor([[True, True], [True, False], [True, True]])
    results = []
    for all_tokens in (True, False):
        model.zero_grad(set_to_none=True)
        _, _, obs, obs_mask, _ = _observation(model, 2)
        out = model.follow_step(model.encode_instruction(tokens, mask).hidden, mask, hist, hist_mask, obs, obs_mask,
                                cand, all_tokens=all_tokens)
        out.logits[torch.isfinite(out.logits)].square().sum().backward()
        grads = {n: p.grad.clone() for n, p in model.named_parameters() if p.grad is not None}
        results.append((out, grads))
    model.zero_grad(set_to_none=True)
    (full, g_full), (trim, g_trim) = results
    assert full.hidden_from == 0 and full.hidden.shape == (B, K + 1, d)
    assert trim.hidden_from == 3 and trim.hidden.shape == (B, K + 1 - 3, d)
    assert torch.equal(torch.isneginf(trim.logits), torch.isneginf(full.logits))
    assert torch.isneginf(trim.logits[:, :3]).all()
    assert torch.allclose(trim.logits, full.logits, atol=1e-5)
    assert torch.allclose(trim.hidden, full.hidden[:, 3:], atol=1e-5)
    assert set(g_trim) == set(g_full)
    for name in g_full:
        assert torch.allclose(g_trim[name], g_full[name], atol=1e-5, rtol=1e-4), name
    # attention maps need every token: return_attention runs the full layer
    att = model.follow_step(model.encode_instruction(tokens, mask).hidden, mask, hist, hist_mask, obs, obs_mask,
                            cand, return_attention=True)
    assert att.hidden_from == 0 and att.attentions["route_decoder.1.self"].shape[-2] == 2 + K + 1


def test_follow_step_with_a_shared_encode_step_equals_the_plain_step(model):
    """E^r's part of a step (encode_step), computed once at batch 1 and broadcast over several
    instructions, gives the logits of the plain step; with return_attention its maps are recorded."""
    tokens, mask = _instruction()
    d = model.config.d_model
    _, _, obs, obs_mask, cand = _observation(model, 2)
    hist = torch.randn(1, 2, d)
    one = lambda x: x[:1]
    plain = model.follow_step(model.encode_instruction(tokens, mask).hidden, mask, hist.expand(B, -1, -1),
                              torch.ones(B, 2, dtype=torch.bool), one(obs).expand(B, -1, -1),
                              one(obs_mask).expand(B, -1), one(cand).expand(B, -1))
    shared = model.encode_step(hist, torch.ones(1, 2, dtype=torch.bool), one(obs), one(obs_mask))
    assert shared.hidden.shape == (1, 2 + K + 1, d)
    out = model.follow_step(model.encode_instruction(tokens, mask).hidden, mask, hist, torch.ones(1, 2, dtype=torch.bool),
                            one(obs), one(obs_mask), one(cand).expand(B, -1), encoded=shared)
    assert torch.allclose(out.logits, plain.logits, atol=1e-5)
    assert len({tuple(r) for r in plain.logits.tolist()}) == B      # the instructions do differ
    att = model.follow_step(model.encode_instruction(tokens, mask).hidden, mask, hist.expand(B, -1, -1),
                            torch.ones(B, 2, dtype=torch.bool), one(obs).expand(B, -1, -1),
                            one(obs_mask).expand(B, -1), one(cand).expand(B, -1), return_attention=True)
    assert {"route_encoder.0.self", "route_decoder.0.cross"} <= set(att.attentions)


def test_follow_step_with_projected_instruction_kv_gives_the_same_logits_and_gradients(model):
    """D^r's cross-attention keys/values over x̄ projected once (`route_decoder.instruction_kv`, what a
    rollout does) give the plain step's logits and the same gradients into E^l; the plain step reads x̄."""
    tokens, mask = _instruction()
    _, _, obs, obs_mask, cand = _observation(model, 2)
    obs = obs.detach()
    hist, hist_mask = torch.randn(B, 2, model.config.d_model), torch.ones(B, 2, dtype=torch.bool)
    runs = []
    for cached in (False, True):
        model.zero_grad()
        instr = model.encode_instruction(tokens, mask).hidden
        kv = model.route_decoder.instruction_kv(instr) if cached else None
        out = model.follow_step(instr, mask, hist, hist_mask, obs, obs_mask, cand, instr_kv=kv)
        out.logits[torch.isfinite(out.logits)].sum().backward()
        runs.append((out.logits.detach(), model.language_encoder.layers[0].ffn[0].weight.grad.clone()))
    (plain, g_plain), (cached, g_cached) = runs
    assert len(model.route_decoder.instruction_kv(instr)) == model.config.n_route_decoder_layers
    assert torch.allclose(cached, plain, atol=1e-6) and torch.equal(torch.isinf(cached), torch.isinf(plain))
    assert torch.allclose(g_cached, g_plain, atol=1e-6) and float(g_plain.abs().sum()) > 0
    other = model.route_decoder.instruction_kv(torch.randn_like(instr))   # the K/V are what is read
    moved = model.follow_step(instr, mask, hist, hist_mask, obs, obs_mask, cand, instr_kv=other).logits
    assert not torch.allclose(moved[torch.isfinite(moved)], plain[torch.isfinite(plain)], rtol=0, atol=1e-5)
    model.zero_grad()


def test_following_ignores_padding(model):
    """Padded instruction words, padded views and padded history entries do not change the logits."""
    tokens, mask = _instruction()
    d = model.config.d_model
    _, _, obs, obs_mask, cand = _observation(model, 1)
    hist = torch.randn(B, 2, d)
    hist_mask = torch.tensor([[True, True], [True, False], [True, True]])
    ref = model.follow_step(model.encode_instruction(tokens, mask).hidden, mask, hist, hist_mask, obs, obs_mask,
                            cand).logits
    tokens2 = tokens.clone()
    tokens2[~mask] = 7  # garbage under the mask
    obs2, hist2 = obs.clone(), hist.clone()
    obs2[~obs_mask] = 123.0
    hist2[~hist_mask] = -55.0
    out = model.follow_step(model.encode_instruction(tokens2, mask).hidden, mask, hist2, hist_mask, obs2, obs_mask,
                            cand).logits
    assert torch.allclose(out, ref, atol=1e-5)


def test_route_state_and_losses(model):
    views, angles, obs, obs_mask, cand = _observation(model, 0)
    r = model.route_state(torch.zeros(B, DV), torch.zeros(B, 4), torch.zeros(B, dtype=torch.long), obs, obs_mask)
    assert r.state.shape == (B, model.config.d_model)
    # steps beyond max_steps saturate instead of failing
    far = model.route_state(views[:, 0], angles[:, 0], torch.full((B,), 99), obs, obs_mask).state
    last = model.route_state(views[:, 0], angles[:, 0], torch.full((B,), 15), obs, obs_mask).state
    assert torch.equal(far, last)
    # the loss over masked logits is finite and differentiable
    model.train()
    try:
        tokens, mask = _instruction()
        instr = model.encode_instruction(tokens, mask)
        out = model.follow_step(instr.hidden, instr.mask, r.state[:, None], torch.ones(B, 1, dtype=torch.bool),
                                obs, obs_mask, cand)
        loss = action_loss(out.logits, torch.tensor([3, K, 4]))
        assert torch.isfinite(loss)
        loss.backward()
        grads = [p.grad for p in model.parameters() if p.grad is not None]
        assert grads and all(torch.isfinite(g).all() for g in grads)
        assert model.view_projection.linear.weight.grad.abs().sum() > 0
    finally:
        model.zero_grad(set_to_none=True)
        model.eval()


# --------------------------------------------------------------------------------------------- generation

def test_decode_words_shapes_and_word_embeds(model):
    tokens, _ = _instruction()
    route, route_mask = _route(model)
    rbar = model.encode_route(route, route_mask)
    assert rbar.hidden.shape == (B, T, model.config.d_model)
    out = model.decode_words(tokens, rbar.hidden, rbar.mask)
    assert isinstance(out, WordOutput) and out.logits.shape == (B, L, V)
    assert out.cache.length == L
    same = model.decode_words(word_embeds=model.word_embedding(tokens), route=rbar.hidden, route_mask=rbar.mask)
    assert torch.equal(same.logits, out.logits)
    assert torch.isfinite(word_loss(out.logits[:, :-1], tokens[:, 1:]))
    with pytest.raises(ConfigError, match="max_words"):
        model.decode_words(torch.full((1, model.config.max_words + 1), 5), rbar.hidden[:1], rbar.mask[:1])


def test_causal_mask_future_word_does_not_change_earlier_logits(model):
    tokens, _ = _instruction()
    route, route_mask = _route(model)
    rbar = model.encode_route(route, route_mask).hidden
    ref = model.decode_words(tokens, rbar, route_mask).logits
    j = 5
    changed = tokens.clone()
    changed[:, j] = (changed[:, j] + 11) % (V - 4) + 4
    out = model.decode_words(changed, rbar, route_mask).logits
    assert torch.equal(out[:, :j], ref[:, :j])
    assert not torch.allclose(out[:, j:], ref[:, j:])


def test_route_padding_is_ignored_when_describing(model):
    route, route_mask = _route(model)
    tokens, _ = _instruction()
    ref = model.decode_words(tokens, model.encode_route(route, route_mask).hidden, route_mask).logits
    route2 = route.clone()
    route2[~route_mask] = 9.0
    out = model.decode_words(tokens, model.encode_route(route2, route_mask).hidden, route_mask).logits
    assert torch.allclose(out, ref, atol=1e-5)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_kv_cache_greedy_generation_matches_full_recompute(model, seed):
    from lana_explain.agent.describe import describe_states
    from lana_explain.data.vocab import Vocabulary

    vocab = Vocabulary([f"w{i}" for i in range(V - 4)])
    route, route_mask = _route(model, n=3 + seed, seed=seed)
    states = [route[i, route_mask[i]] for i in range(B)]
    fast = describe_states(model, vocab, states, max_len=16, decode="cached")
    slow = describe_states(model, vocab, states, max_len=16, decode="full")
    for f, s in zip(fast, slow):
        assert f.token_ids == s.token_ids and len(f.token_ids) > 0
        assert np.allclose(f.log_probs, s.log_probs, atol=1e-5)
        assert np.allclose(f.route_attention_heads, s.route_attention_heads, atol=1e-5)


def test_kv_cache_incremental_logits_and_cost(model):
    tokens, _ = _instruction()
    tokens = tokens[:, :6].clone()
    tokens[tokens == 0] = 5
    route, route_mask = _route(model)
    rbar = model.encode_route(route, route_mask).hidden
    full = model.decode_words(tokens, rbar, route_mask).logits
    out = model.decode_words(tokens[:, :2], rbar, route_mask)
    pieces = [out.logits]
    cache = out.cache
    for i in range(2, 6):
        out = model.decode_words(tokens[:, i:i + 1], cache=cache)  # route comes from the cache
        assert out.logits.shape == (B, 1, V)
        cache = out.cache
        pieces.append(out.logits)
    assert cache.length == 6
    assert torch.allclose(torch.cat(pieces, 1), full, atol=1e-5, rtol=0)
    # one token's work: the query length is 1 in every cached attention
    out = model.decode_words(tokens[:, :1], cache=cache, return_attention=True)
    for name, w in out.attentions.items():
        assert w.shape[2] == 1, name
    # beam-style reordering keeps the cache consistent
    idx = torch.tensor([2, 0, 1])
    re = model.decode_words(tokens[idx, :1], cache=cache.reorder(idx)).logits
    assert torch.allclose(re, out.logits[idx], atol=1e-6)


# --------------------------------------------------------------------------------------------- attention

def _check_attentions(att: dict, expected: set[str]):
    assert set(att) == expected
    for name, w in att.items():
        assert w.dim() == 4, name
        assert (w >= 0).all(), name
        assert torch.allclose(w.sum(-1), torch.ones(w.shape[:-1]), atol=1e-5), name


def test_attention_capture_is_exact_and_complete(model):
    cfg = model.config
    tokens, mask = _instruction()
    a0 = model.encode_instruction(tokens, mask)
    a1 = model.encode_instruction(tokens, mask, return_attention=True)
    assert a0.attentions is None and torch.equal(a0.hidden, a1.hidden)
    _check_attentions(a1.attentions, {f"language_encoder.{i}.self" for i in range(cfg.n_language_encoder_layers)})
    w = a1.attentions["language_encoder.0.self"]
    assert w.shape == (B, cfg.n_heads, L, L)
    assert (w[~mask[:, None, None, :].expand_as(w)] == 0).all()  # padded words get exactly 0

    views, angles, obs, obs_mask, cand = _observation(model, 1)
    s0 = model.route_state(views[:, 0], angles[:, 0], torch.ones(B, dtype=torch.long), obs, obs_mask)
    s1 = model.route_state(views[:, 0], angles[:, 0], torch.ones(B, dtype=torch.long), obs, obs_mask,
                           return_attention=True)
    assert torch.equal(s0.state, s1.state)
    _check_attentions(s1.attentions, {"route_state.cross"})
    w = s1.attentions["route_state.cross"]
    assert w.shape == (B, cfg.n_heads, 1, K) and (w[2, :, :, -2:] == 0).all()

    history = s1.state[:, None]
    hmask = torch.ones(B, 1, dtype=torch.bool)
    f0 = model.follow_step(a0.hidden, mask, history, hmask, obs, obs_mask, cand)
    f1 = model.follow_step(a0.hidden, mask, history, hmask, obs, obs_mask, cand, return_attention=True)
    assert torch.equal(f0.logits, f1.logits) and f0.attentions is None
    expected = {f"route_encoder.{i}.self" for i in range(cfg.n_route_encoder_layers)}
    expected |= {f"route_decoder.{i}.{k}" for i in range(cfg.n_route_decoder_layers) for k in ("cross", "self")}
    _check_attentions(f1.attentions, expected)
    cross = f1.attentions["route_decoder.1.cross"]
    assert cross.shape == (B, cfg.n_heads, 1 + K + 1, L)
    assert (cross[~mask[:, None, None, :].expand_as(cross)] == 0).all()
    selfw = f1.attentions["route_decoder.0.self"]
    assert (selfw[2, :, :, 1 + K - 2:1 + K] == 0).all()  # padded views of row 2

    route, route_mask = _route(model)
    r0 = model.encode_route(route, route_mask)
    r1 = model.encode_route(route, route_mask, return_attention=True)
    assert torch.equal(r0.hidden, r1.hidden)
    _check_attentions(r1.attentions, {f"route_encoder.{i}.self" for i in range(cfg.n_route_encoder_layers)})
    assert (r1.attentions["route_encoder.0.self"][1, :, :, T - 1] == 0).all()

    d0 = model.decode_words(tokens, r0.hidden, route_mask)
    d1 = model.decode_words(tokens, r0.hidden, route_mask, return_attention=True)
    assert torch.equal(d0.logits, d1.logits)
    expected = {f"language_encoder.{i}.self" for i in range(cfg.n_language_encoder_layers)}
    expected |= {f"language_decoder.{i}.{k}" for i in range(cfg.n_language_decoder_layers) for k in ("cross", "self")}
    _check_attentions(d1.attentions, expected)
    causal = d1.attentions["language_decoder.0.self"]
    assert causal.shape == (B, cfg.n_heads, L, L)
    assert (causal.triu(1) == 0).all()  # no attention to future words
    lcross = d1.attentions["language_decoder.1.cross"]
    assert lcross.shape == (B, cfg.n_heads, L, T) and (lcross[1, :, :, T - 1] == 0).all()


def test_gradients_reach_word_and_view_embeddings(model):
    """Attribution path: gradients flow from an action logit to word embeddings and F^v outputs."""
    tokens, mask = _instruction()
    embeds = model.word_embedding(tokens).detach().requires_grad_(True)
    instr = model.encode_instruction(word_embeds=embeds, mask=mask)
    views, angles, _, obs_mask, cand = _observation(model, 0)
    v = model.view_projection(views).detach().requires_grad_(True)
    obs = model.embed_observation(angle_feats=angles, step=torch.zeros(B, dtype=torch.long), view_embeds=v)
    out = model.follow_step(instr.hidden, mask, torch.zeros(B, 0, model.config.d_model),
                            torch.zeros(B, 0, dtype=torch.bool), obs, obs_mask, cand)
    out.logits[:, -1].sum().backward()
    assert embeds.grad.abs().sum() > 0 and v.grad.abs().sum() > 0
    assert (embeds.grad[~mask] == 0).all()  # padded words carry no gradient


def test_navigable_embedding_marks_candidate_tokens(model):
    """τ^N adds the candidate row to navigable tokens and the view row elsewhere (default: all views)."""
    views, angles, default, _, cand = _observation(model, 2)
    marked = model.embed_observation(views, angles, torch.full((B,), 2), navigable=cand)
    rows = model.navigable_embedding.weight
    diff = marked - default
    torch.testing.assert_close(diff[cand], (rows[1] - rows[0]).expand(int(cand.sum()), -1))
    assert torch.count_nonzero(diff[~cand]) == 0


def test_embeddings_start_on_the_scale_of_the_projections():
    """τ^t, τ^{O,A}, τ^N and STOP start at unit scale beside the LayerNorm'd F^v, F^θ; words are
    LayerNorm'd, so E^l's word states start distinct (at std 0.02 they collapsed to one vector)."""
    torch.manual_seed(0)
    m = LanaModel(LanaConfig.tiny(400, dropout=0.0)).eval()
    for emb in (m.step_embedding, m.type_embedding, m.navigable_embedding):
        assert 0.9 < float(emb.weight.std()) < 1.1
    assert 0.8 < float(m.stop_token.std()) < 1.2
    tokens = torch.randint(5, 400, (1, 40))
    with torch.no_grad():
        x = m.embed_words(tokens)[0]
        h = torch.nn.functional.normalize(m.encode_instruction(tokens).hidden[0], dim=-1)
    assert torch.allclose(x.norm(dim=-1), torch.full((40,), 128 ** 0.5), rtol=0.01)
    assert float(((h @ h.T).sum() - 40) / (40 * 39)) < 0.2


def test_attention_gives_masked_keys_exactly_zero_and_a_keyless_query_a_zero_row():
    """Masked keys get probability exactly 0 (whether or not some query has no key left, which takes
    the explicit zeroing path); a query with no key gets an all-zero row and the output projection's bias."""
    from lana_explain.model.lana import MultiHeadAttention

    torch.manual_seed(0)
    att = MultiHeadAttention(16, 4, 0.0).eval()
    bias = att.out.bias.detach()
    x = torch.randn(2, 5, 16) * 3
    keys = torch.tensor([[True, True, False, True, False], [True, False, False, False, False]])
    every_query = keys[:, None, None, :].expand(2, 1, 5, 5)             # every query keeps a key
    _, w, _ = att(x, mask=every_query)
    assert torch.equal(w[~every_query.expand_as(w)], torch.zeros(int((~every_query.expand_as(w)).sum())))
    torch.testing.assert_close(w.sum(-1), torch.ones(2, 4, 5))
    keyless = every_query.clone()
    keyless[1, 0, 3] = False                                           # query 3 of row 1 sees nothing
    out, w2, _ = att(x, mask=keyless)
    assert torch.equal(w2[1, :, 3], torch.zeros(4, 5))
    torch.testing.assert_close(out[1, 3], bias)
    torch.testing.assert_close(w2[0], w[0])
    torch.testing.assert_close(w2[1, :, :3], w[1, :, :3])


# --------------------------------------------------------------------------------- D^l's route-end embedding ε

def _copy(model: LanaModel) -> LanaModel:
    other = LanaModel(model.config).eval()
    other.load_state_dict(model.state_dict())
    return other


def test_route_end_embedding_marks_each_state_by_its_distance_from_the_newest(model):
    m = _copy(model)
    m.add_route_end_embedding(2)
    d = m.config.d_model
    with torch.no_grad():          # ε_0 = 1 on feature 0, ε_1 = 1 on feature 1
        m.language_decoder.route_end_embedding.weight.copy_(torch.eye(2, d))
    route = torch.zeros(2, 4, d)
    mask = torch.tensor([[True, True, True, False], [True, False, False, False]])
    marked = m.language_decoder.mark_route_ends(route, mask)
    # row 0 (3 states): distances 2, 1, 0 (the last, a pad, clamps to 0) -> ε_1, ε_1, ε_0, ε_0
    assert marked[0, :, :2].tolist() == [[0, 1], [0, 1], [1, 0], [1, 0]]
    # row 1 (1 state): its only state is the newest -> ε_0; pads (distance < 0) clamp to 0
    assert marked[1, :, :2].tolist() == [[1, 0], [1, 0], [1, 0], [1, 0]]
    assert not marked[:, :, 2:].any()


def test_a_zero_route_end_embedding_decodes_as_before_and_a_trained_one_reads_the_route_length(model):
    tokens, _ = _instruction()
    route, route_mask = _route(model)
    rbar = model.encode_route(route, route_mask)
    ref = model.decode_words(tokens, rbar.hidden, rbar.mask).logits
    m = _copy(model)
    emb = m.add_route_end_embedding(3)
    assert m.config.route_end_positions == 3 and m.language_decoder.route_end_embedding is emb
    assert torch.equal(m.decode_words(tokens, rbar.hidden, rbar.mask).logits, ref)
    with torch.no_grad():
        emb.weight.normal_(0, 1.0, generator=torch.Generator().manual_seed(0))
    out = m.decode_words(tokens, rbar.hidden, rbar.mask).logits
    assert not torch.allclose(out, ref)
    # the cached path projects the marked route once: step by step equals the whole sequence
    step, cache = [], None
    for j in range(tokens.shape[1]):
        o = m.decode_words(tokens[:, j:j + 1], rbar.hidden, rbar.mask, cache=cache)
        cache = o.cache
        step.append(o.logits)
    assert torch.allclose(torch.cat(step, 1), out, atol=1e-5)
    with pytest.raises(ConfigError, match="already has a route-end embedding of 3"):
        m.add_route_end_embedding(2)
    # the config records it: a model built from it has ε, and the state dict loads strictly
    again = LanaModel(LanaConfig.from_dict(m.config.to_dict())).eval()
    again.load_state_dict(m.state_dict(), strict=True)
    assert torch.equal(again.decode_words(tokens, rbar.hidden, rbar.mask).logits, out)
    assert LanaConfig.from_dict({k: v for k, v in m.config.to_dict().items()
                                 if k != "route_end_positions"}).route_end_positions == 0
    with pytest.raises(ConfigError, match="route_end_positions"):
        LanaConfig.tiny(V, route_end_positions=-1)
