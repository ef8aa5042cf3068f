"""Self-critical training of the speaker: the CIDEr-D reward, the 'cider' stage, continuing finished agents."""
from __future__ import annotations

import json
import math

import pytest
import torch

from lana_explain.agent.agent import LanaAgent
from lana_explain.agent.self_critical import SPEAKER_MODULES, WARMUP, TrainingPaths, self_critical_loss, speaker_only
from lana_explain.agent.train import (Stage, TrainConfig, _lr_at, continued_agent_dir, recipe_stages,
                                     seed_continuation, train, train_recipes)
from lana_explain.errors import CheckpointError, ConfigError
from lana_explain.metrics.cider import CiderD, cider_tokens
from lana_explain.world import load_world

BASE = [Stage("pretrain", 2, (4, 1), 1.0), Stage("finetune", 3, (2, 5), 0.5)]
POLISH = Stage("polish", 3, (1, 0), 1.0, "constant", "cider", 1e-4)


@pytest.fixture(scope="module")
def world():
    return load_world("toy")


def _cfg(stages, **kw):
    base = dict(recipe="mt", stages=stages, batch_size=4, warmup_steps=2, eval_every=10_000, eval_episodes=4,
                checkpoint_every=10_000, log_every=1)
    base.update(kw)
    return TrainConfig(**base)


def _weights(agent):
    return {k: v.clone() for k, v in agent.model.state_dict().items()}


def test_cider_d_equals_pycocoevalcap_sentence_scores(world):
    from pycocoevalcap.cider.cider import Cider

    refs, hyps = {}, {}
    eps = world.episodes("val_unseen")
    for e in eps[:90]:
        refs.setdefault(f"{e.scan}/{e.path_id}", []).append(" ".join(cider_tokens(e.instruction)))
    keys = list(refs)
    for i, k in enumerate(keys):      # another path's reference as the candidate: partial overlaps
        hyps[k] = [refs[keys[(i + 1) % len(keys)]][0] if i % 3 else refs[k][0]]
    hyps[keys[1]] = ["walk"]          # one word: no bigrams, pycocoevalcap's length 0
    mean, per = Cider().compute_score(refs, hyps)
    scorer = CiderD({k: [r.split() for r in v] for k, v in refs.items()})
    mine = [scorer.score(k, hyps[k][0].split()) for k in keys]
    assert mine == pytest.approx(list(per), rel=1e-9, abs=1e-12)
    assert sum(mine) / len(mine) == pytest.approx(mean) and max(mine) > 1.0 and min(mine) < 0.2
    with pytest.raises(Exception, match="no references for 'nowhere'"):
        scorer.score("nowhere", ["walk"])


def test_cider_tokens_match_the_ptb_tokenizer_on_toy_instructions(world):
    from lana_explain.metrics.language import ptb_tokenize

    texts = [e.instruction for e in world.episodes("val_unseen")[:60]]
    assert [" ".join(cider_tokens(t)) for t in texts] == ptb_tokenize(texts)


def test_a_cider_stage_reads_back_and_is_checked():
    assert Stage.parse("polish:3:1:0:1.0:constant:cider:0.0001") == POLISH
    assert Stage.parse(POLISH.spec()) == POLISH and Stage.parse(BASE[1].spec()) == BASE[1]
    assert BASE[1].spec() == "finetune:3:2:5:0.5:cosine"          # the defaults stay unwritten
    for spec, needle in [("p:3:1:1:1.0:constant:cider", "a 'cider' stage trains the speaker alone"),
                         ("p:3:1:0:1.0:constant:bleu", "field 'objective' must be one of xe, cider, truth"),
                         ("p:3:1:0:1.0:constant:cider:fast", r"lr must be a number \(got 'fast'\)"),
                         ("p:3:1:0:1.0:constant:cider:2", r"field 'lr' must be a number in \(0, 1\)")]:
        with pytest.raises(ConfigError, match=needle):
            Stage.parse(spec)
    # st-speaker gets the speaker-only stage with its objective and lr; st-follower has no step of it
    stages = [*BASE, POLISH]
    assert recipe_stages("st-speaker", stages)[-1] == POLISH
    assert [s.name for s in recipe_stages("st-follower", stages)] == ["pretrain", "finetune"]
    # its lr warms up from the stage's start (fresh optimizer state), then holds the stage's peak
    cfg = _cfg(stages)
    lr = [_lr_at(cfg, i) for i in range(cfg.total_steps)]
    assert lr[5] == pytest.approx(1e-4 / WARMUP) and lr[7] == pytest.approx(3e-4 / WARMUP)
    assert lr[2] == pytest.approx(1e-3)


def test_self_critical_loss_reaches_the_speaker_only_and_rewards_with_cider(world):
    agent = LanaAgent.load(continued_agent_dir("shipped", "mt"))
    paths = TrainingPaths(world, world.episodes("train")[:30])
    keys = paths.keys[:3]
    flags = [p.requires_grad for p in agent.model.parameters()]
    with speaker_only(agent.model):
        loss, stats = self_critical_loss(agent.model, agent.vocab, paths, keys, torch.Generator().manual_seed(0))
    loss.backward()
    got = {n for n, p in agent.model.named_parameters() if p.grad is not None and bool(p.grad.abs().sum() > 0)}
    assert got and all(n.startswith(SPEAKER_MODULES) for n in got)
    assert any(n.startswith("language_decoder") for n in got) and any(n.startswith("word_head") for n in got)
    assert [p.requires_grad for p in agent.model.parameters()] == flags and not all(flags)   # restored (F^r's bias stays frozen)
    assert 0.0 < stats["scst_reward"] < 10.0 and 5 < stats["scst_words"] < 80
    # a route's own reference earns its CIDEr-D against all of its references
    e = paths.episodes[keys[0]]
    assert paths.reward.score(keys[0], cider_tokens(e.instruction)) > 1.0


def test_a_cider_stage_moves_only_the_speaker_and_a_continuation_equals_a_straight_run(world, tmp_path):
    first = train(_cfg(BASE), tmp_path / "base", world=world, progress=False, eval_splits=())
    straight = train(_cfg([*BASE, POLISH]), tmp_path / "straight", world=world, progress=False, eval_splits=())
    w0, w1 = _weights(first), _weights(straight)
    moved = {k for k in w0 if not torch.equal(w0[k], w1[k])}
    assert moved and all(k.startswith(SPEAKER_MODULES) for k in moved)
    log = [json.loads(x) for x in (tmp_path / "straight" / "train_log.jsonl").read_text().splitlines()]
    polish = [r for r in log if r.get("stage") == "polish"]
    assert [r["step"] for r in polish] == [6, 7, 8] and all(r["scst_reward"] >= 0 and r["scst_words"] > 0 for r in polish)
    # continuing the finished 2-stage agent runs only the polish stage, with the same result
    cfg = _cfg([*BASE, POLISH])
    seeded = seed_continuation(cfg, tmp_path / "base" / "final", tmp_path / "cont")
    assert seeded.name == "checkpoint-5"
    cont = train(cfg, tmp_path / "cont", world=world, progress=False, eval_splits=())
    for k, v in w1.items():
        torch.testing.assert_close(_weights(cont)[k], v, atol=1e-6, rtol=0, msg=k)
    assert cont.metadata["continued_from"] == {"path": str(tmp_path / "base" / "final"), "digest": first.digest,
                                               "training_steps": 5}
    assert cont.metadata["training_steps"] == 8
    assert seed_continuation(cfg, tmp_path / "base" / "final", tmp_path / "cont") is None    # already done
    # refused: another training field, or stages that do not extend the agent's
    with pytest.raises(CheckpointError, match="trained with seed = 0, the continuation asks for 4"):
        seed_continuation(_cfg([*BASE, POLISH], seed=4), tmp_path / "base" / "final", tmp_path / "x")
    with pytest.raises(CheckpointError, match="are not the first stages"):
        seed_continuation(_cfg([BASE[0], POLISH]), tmp_path / "base" / "final", tmp_path / "y")
    assert not (tmp_path / "x").exists() and not (tmp_path / "y").exists()


def test_continue_from_is_refused_before_any_work(tmp_path):
    with pytest.raises(ConfigError, match="continues finished mt, st-follower, st-speaker agents, not scratch-speaker"):
        train_recipes(["pretrain", "mt", "scratch-speaker"], out_dir=tmp_path / "a", continue_from="shipped")
    with pytest.raises(ConfigError, match="cannot be combined with --restart"):
        train_recipes(["mt"], out_dir=tmp_path / "b", continue_from="shipped", restart=True)
    with pytest.raises(CheckpointError, match="no finished mt agent at"):
        train_recipes(["mt"], out_dir=tmp_path / "c", continue_from=str(tmp_path / "nowhere"))
    assert not any((tmp_path / d / "mt").exists() for d in "abc")


# ------------------------------------------------------------------ the truth stage
TRUTH = Stage("truth", 3, (1, 0), 1.0, "constant", "truth", 1e-4)


def test_truth_reward_by_hand(world):
    """C = [no false claim] + 0.25 min(true, 4) / 4 + [newest step] - [stale] on routes without references
    (the 30060013_0 route of toyhouse060: tests/test_claims.py gives its facts); its CIDEr-D alone on
    whole reference routes."""
    from lana_explain.agent.self_critical import TruthRoute, TruthRoutes, truth_reward
    from lana_explain.data.vocab import tokenize

    routes = TruthRoutes(world, world.episodes("val_unseen")[:40])
    path = ("v022", "v023", "v075", "v011")
    h = 0.7820626998879947
    r = TruthRoute("toyhouse060", path, h, False)
    # true exit (at v075) and pass (at v075): 2 true claims, none at the last viewpoint v011 ... but the pass
    # of the hallway holds at v075 first: newest only where a claim is matched at the last viewpoint
    w = tokenize("walk out of the bedroom and walk down the hallway .")
    assert truth_reward(routes, r, w) == pytest.approx(1.0 + 0.25 * 2 / 4)
    # a false claim: no truth term; the true turn at v022 still counts as informative
    w = tokenize("turn slightly left and walk into the kitchen .")
    assert truth_reward(routes, r, w) == pytest.approx(0.25 * 1 / 4)
    # the newest step: the last move (v075 -> v011) turns -34.3 deg, a slight left at v075 (index 2 = last - 1);
    # the first slight left is the one at the start (v022), the second one that of the last move
    w = tokenize("turn slightly left and walk out of the bedroom .")
    assert truth_reward(routes, r, w) == pytest.approx(1.0 + 0.25 * 2 / 4)
    w = tokenize("turn slightly left , walk out of the bedroom and walk down the hallway , turn slightly left .")
    assert truth_reward(routes, r, w) == pytest.approx(1.0 + 0.25 * 4 / 4 + 1.0)
    # stale: the same words as the route one move shorter
    assert truth_reward(routes, r, w, previous=w) == pytest.approx(1.0 + 0.25 * 4 / 4 + 1.0 - 1.0)
    # a whole reference route with references earns its CIDEr-D (the claim terms at weight 0 there)
    full = routes.full[0]
    e = next(x for x in world.episodes("val_unseen")[:40] if (x.scan, x.path_id) == full.refs[1:])
    words = tokenize(e.instruction)
    from lana_explain.metrics.claims import check_words, scene_truth
    from lana_explain.agent.self_critical import newest_step_claim

    cl = check_words(words, scene_truth(world, full.scan), full.path, full.heading, True)
    v = [c.verdict for c in cl]
    expect = routes.reward_cider.score(full.refs, cider_tokens(e.instruction))
    assert truth_reward(routes, full, words) == pytest.approx(expect) and expect > 2.0
    assert ("false" not in v) and newest_step_claim(cl, full.path, True)        # the claim terms would add 2.25


def test_a_truth_stage_moves_only_the_speaker(world, tmp_path):
    first = train(_cfg(BASE), tmp_path / "base", world=world, progress=False, eval_splits=())
    cfg = _cfg([*BASE, TRUTH])
    seed_continuation(cfg, tmp_path / "base" / "final", tmp_path / "truth")
    after = train(cfg, tmp_path / "truth", world=world, progress=False, eval_splits=())
    w0, w1 = _weights(first), _weights(after)
    moved = {k for k in w0 if not torch.equal(w0[k], w1[k])}
    assert moved and all(k.startswith(SPEAKER_MODULES) for k in moved)
    log = [json.loads(x) for x in (tmp_path / "truth" / "train_log.jsonl").read_text().splitlines()]
    rows = [r for r in log if r.get("stage") == "truth"]
    assert [r["step"] for r in rows] == [6, 7, 8]
    assert all(0.0 <= r["truth_reward"] and r["truth_words"] > 0 and 0.0 <= r["truth_stale"] <= 1.0 for r in rows)
    assert Stage.parse("truth:600:1:0:1.0:constant:truth:5e-05") == Stage("truth", 600, (1, 0), 1.0, "constant",
                                                                          "truth", 5e-05)
    with pytest.raises(ConfigError, match="trains the speaker alone"):
        Stage("t", 10, (1, 1), 1.0, "constant", "truth")


def test_a_truth_stage_grows_a_route_end_embedding_with_its_own_learning_rate(world, tmp_path, monkeypatch):
    import lana_explain.agent.self_critical as sc

    train(_cfg(BASE), tmp_path / "base", world=world, progress=False, eval_splits=())
    first = LanaAgent.load(tmp_path / "base" / "final")
    monkeypatch.setattr(sc, "ROUTE_END_POSITIONS", 3)
    monkeypatch.setattr(sc, "ROUTE_END_LR_SCALE", 40.0)
    one = Stage("truth", 1, (1, 0), 1.0, "constant", "truth", 1e-4)
    cfg = _cfg([*BASE, one])
    seed_continuation(cfg, tmp_path / "base" / "final", tmp_path / "truth")
    after = train(cfg, tmp_path / "truth", world=world, progress=False, eval_splits=())
    assert after.model.config.route_end_positions == 3
    assert LanaAgent.load(tmp_path / "truth" / "final").model.config.route_end_positions == 3
    w0, w1 = _weights(first), _weights(after)
    assert set(w1) - set(w0) == {"language_decoder.route_end_embedding.weight"}
    assert all(torch.equal(w0[k], w1[k]) for k in w0 if not k.startswith(SPEAKER_MODULES))
    # Adam's first step moves every coordinate with a gradient by the lr: ε's is the stage's lr x 40, with no decay
    lr = _lr_at(cfg, 5)
    eps = w1["language_decoder.route_end_embedding.weight"].abs()
    assert eps.max().item() == pytest.approx(40 * lr, rel=1e-3)
    other = (w1["word_head.0.weight"] - w0["word_head.0.weight"]).abs().max().item()
    assert other == pytest.approx(lr, rel=0.02)
    # continued by another truth stage, the grown agent keeps ε in its own group (its moments start afresh)
    two = Stage("truth2", 1, (1, 0), 1.0, "constant", "truth", 2e-4)
    cfg2 = _cfg([*BASE, one, two])
    seed_continuation(cfg2, tmp_path / "truth" / "final", tmp_path / "truth2")
    again = train(cfg2, tmp_path / "truth2", world=world, progress=False, eval_splits=())
    w2 = _weights(again)
    moved = (w2["language_decoder.route_end_embedding.weight"] - w1["language_decoder.route_end_embedding.weight"]).abs()
    assert moved.max().item() == pytest.approx(40 * _lr_at(cfg2, 6), rel=1e-3)
    assert all(torch.equal(w0[k], w2[k]) for k in w0 if not k.startswith(SPEAKER_MODULES))


def test_truth_routes_hold_whole_routes_prefixes_rollouts_and_detours(world):
    from lana_explain.agent.self_critical import TruthRoutes

    agent = LanaAgent.load(continued_agent_dir("shipped", "mt"))
    eps = world.episodes("train")[:24]
    routes = TruthRoutes(world, eps, follower=agent.model, vocab=agent.vocab, rollouts=8)
    assert len(routes.full) == len({(e.scan, e.path_id) for e in eps}) and all(r.ended for r in routes.full)
    n_prefixes = sum(len(e.path) - 2 for e in {(e.scan, e.path_id): e for e in eps}.values())
    assert len(routes.prefixes) == n_prefixes and all(not r.ended and r.refs is None for r in routes.prefixes)
    assert routes.rollouts and {r.source for r in routes.rollouts} == {"own"}
    drawn = routes.draw(__import__("numpy").random.default_rng(0), 16)
    assert [r.source for r in drawn[:8]].count("reference") == 5 and {r.source for r in drawn} >= {"own", "detour"}
    for r in drawn:
        g = world.graph(r.scan)
        assert all(g.has_edge(a, b) for a, b in zip(r.path, r.path[1:]))


def test_generated_descriptions_of_routes_so_far_have_no_stop_and_are_true(world):
    """The truth stage's targets for routes without references: the toy generator's description of the
    route so far, with no stop clause where it has not ended, and true of it by the claim checker."""
    import random as _random

    from lana_explain.agent.self_critical import TruthRoute, generated_description
    from lana_explain.data.vocab import tokenize
    from lana_explain.metrics.claims import check_words, scene_truth

    rng = _random.Random(0)
    n = bad = 0
    for e in world.episodes("val_unseen")[:60:3]:
        for k in range(1, len(e.path) - 1):
            r = TruthRoute(e.scan, tuple(e.path[: k + 1]), e.heading, False)
            text = generated_description(world, r, rng)
            claims = check_words(tokenize(text), scene_truth(world, e.scan), r.path, r.heading, False)
            assert not any(c.kind == "stop" for c in claims), text
            n += 1
            bad += any(c.verdict == "false" for c in claims)
    assert n > 50 and bad / n <= 0.02, (bad, n)
    whole = TruthRoute(e.scan, tuple(e.path), e.heading, True)
    assert any(c.kind == "stop" for c in check_words(tokenize(generated_description(world, whole, rng)),
                                                      scene_truth(world, e.scan), e.path, e.heading, True))


def test_environmental_dropout_scales_every_view_feature_of_a_route(world):
    """feature_scale multiplies each view feature of its route: ones change nothing, zeros equal a route whose
    observations have all-zero features; the other route of the batch is untouched."""
    from dataclasses import replace

    import numpy as np

    from lana_explain.agent.describe import path_observations, routes_states

    agent = LanaAgent.load(continued_agent_dir("shipped", "mt"))
    e1, e2 = world.episodes("train")[:2]
    r1 = path_observations(world, e1.scan, e1.path[:3], e1.heading)
    r2 = path_observations(world, e2.scan, e2.path[:2], e2.heading)
    d = agent.model.config.view_dim
    with torch.no_grad():
        plain = routes_states(agent.model, [r1, r2])
        same = routes_states(agent.model, [r1, r2], [torch.ones(d), torch.ones(d)])
        dropped = routes_states(agent.model, [r1, r2], [torch.zeros(d), torch.ones(d)])
        zero_obs = ([replace(o, features=np.zeros_like(o.features)) for o in r1[0]], r1[1])
        by_hand = routes_states(agent.model, [zero_obs])[0]
    assert all(torch.allclose(a, b, atol=1e-5) for a, b in zip(plain, same))
    assert torch.allclose(dropped[0], by_hand, atol=1e-5) and not torch.allclose(dropped[0], plain[0], atol=1e-3)
    assert torch.allclose(dropped[1], plain[1], atol=1e-5)


def test_the_greedy_baseline_is_the_reward_of_the_greedy_words(world):
    """With baseline_words the advantage of a sample is its reward minus the reward of those words (Rennie
    et al.): a reward that is 1 for any sample and 0 for the baseline words gives advantage 1 everywhere,
    so the loss is -mean log q of the samples; with the mean-of-others baseline the same reward gives 0."""
    from lana_explain.agent.describe import path_observations, routes_states
    from lana_explain.agent.self_critical import _reinforce

    agent = LanaAgent.load(continued_agent_dir("shipped", "mt"))
    e = world.episodes("train")[0]
    with torch.no_grad():
        states = routes_states(agent.model, [path_observations(world, e.scan, e.path, e.heading)])
    reward = lambda i, w: 0.0 if w == ["BASELINE"] else 1.0  # noqa: E731
    loss, rewards, _ = _reinforce(agent.model, agent.vocab, states, reward, torch.Generator().manual_seed(0), 3, 0.5,
                                  [["BASELINE"]])
    assert rewards.tolist() == [[1.0, 1.0, 1.0]] and float(loss) > 0.0
    others, _, _ = _reinforce(agent.model, agent.vocab, states, reward, torch.Generator().manual_seed(0), 3, 0.5)
    assert float(others) == 0.0


def test_word_log_probs_exclude_pad_and_bos_over_the_vocabulary_at_every_position():
    """(B, L, V) logits: PAD and BOS get -inf at every position, every position stays a distribution (a
    mask on the wrong axis once blanked positions 0 and 2 and left REINFORCE without their gradient)."""
    from types import SimpleNamespace

    from lana_explain.agent.describe import _word_log_probs

    cfg = SimpleNamespace(pad_id=0, bos_id=2)
    logits = torch.randn(2, 4, 6, requires_grad=True)
    lp = _word_log_probs(logits, cfg)
    assert torch.isinf(lp[..., [0, 2]]).all() and torch.isfinite(lp[..., [1, 3, 4, 5]]).all()
    assert torch.allclose(lp.exp().sum(-1), torch.ones(2, 4))
    lp[..., 3].sum().backward()
    assert (logits.grad[:, :, [1, 3, 4, 5]].abs() > 0).all()             # every position gets its gradient
    two = _word_log_probs(torch.randn(3, 6), cfg)
    assert torch.isinf(two[:, [0, 2]]).all() and torch.isfinite(two[:, 1]).all()


def test_generic_room_targets_name_rooms_by_their_content_only(world):
    """With generic_rooms=1 the generated targets name no room type but corridors ("the room with the two
    nightstands"), keep the rest of the route, and stay true of it; with 0 they name the types."""
    import random as _random

    from lana_explain.agent.self_critical import TruthRoute, generated_description
    from lana_explain.data.vocab import tokenize
    from lana_explain.metrics.claims import check_words, room_mentions, scene_truth
    from lana_explain.world.toy2.houses import CORRIDORS

    typed = generic = n = bad = 0
    for e in world.episodes("val_unseen")[:90:3]:
        r = TruthRoute(e.scan, tuple(e.path), e.heading, True)
        plain = tokenize(generated_description(world, r, _random.Random(1), generic_rooms=0.0))
        room_free = tokenize(generated_description(world, r, _random.Random(1), generic_rooms=1.0))
        typed += any(t not in CORRIDORS for _, t in room_mentions(plain))
        generic += any(t not in CORRIDORS for _, t in room_mentions(room_free))
        claims = check_words(room_free, scene_truth(world, e.scan), r.path, r.heading, True)
        n += 1
        bad += any(c.verdict == "false" for c in claims)
    assert typed >= 20 and generic == 0 and bad / n <= 0.05, (typed, generic, bad, n)


def test_the_greedy_words_join_the_update_against_the_mean_of_the_samples(world):
    """extra_words add one row per route with advantage r(extra) - mean r(samples): a reward of 1 for the
    samples and 0 for the extra words makes the loss that row's +mean log q (it is pushed down), so the
    loss with the extra row is below the loss without it."""
    from lana_explain.agent.describe import path_observations, routes_states
    from lana_explain.agent.self_critical import _reinforce

    agent = LanaAgent.load(continued_agent_dir("shipped", "mt"))
    e = world.episodes("train")[0]
    with torch.no_grad():
        states = routes_states(agent.model, [path_observations(world, e.scan, e.path, e.heading)])
    greedy = ["walk", "down", "the", "hallway"]
    reward = lambda i, w: 0.0 if w == greedy else 1.0  # noqa: E731
    plain, rewards, _ = _reinforce(agent.model, agent.vocab, states, reward, torch.Generator().manual_seed(0), 3, 0.5)
    with_greedy, rewards2, _ = _reinforce(agent.model, agent.vocab, states, reward, torch.Generator().manual_seed(0),
                                          3, 0.5, extra_words=[greedy])
    assert rewards.tolist() == rewards2.tolist() == [[1.0, 1.0, 1.0]] and float(plain) == 0.0
    assert float(with_greedy) < 0.0          # -(-1) x log q(greedy) summed: log q < 0
    with_greedy.backward()
    assert any(p.grad is not None and bool(p.grad.abs().sum() > 0) for p in agent.model.word_head.parameters())


def test_the_route_mix_and_the_detour_length_are_what_the_settings_say(world, monkeypatch):
    import numpy as np

    import lana_explain.agent.self_critical as sc

    routes = sc.TruthRoutes(world, world.episodes("train")[:24])        # no follower: no own rollouts
    monkeypatch.setattr(sc, "ROUTE_MIX", "2,1,0,5")
    monkeypatch.setattr(sc, "DETOUR_MOVES", 9)
    drawn = routes.draw(np.random.default_rng(1), 400)
    sources = [r.source for r in drawn[:8]]
    assert sources == ["reference"] * 3 + ["detour"] * 5          # 2 whole + 1 prefix, then 5 detours
    assert [r.refs is not None for r in drawn[:3]] == [True, True, False]
    refs: dict = {}
    for r in routes.full:
        refs.setdefault(r.scan, []).append(r.path)

    def beyond_reference(r):         # moves after the longest prefix it shares with a reference path
        shared = max(next((k for k in range(min(len(p), len(r.path)), 0, -1) if p[:k] == r.path[:k]), 0)
                     for p in refs[r.scan])
        return len(r.path) - shared

    detours = [r for r in drawn if r.source == "detour"]
    assert max(beyond_reference(r) for r in detours) > 4 and all(beyond_reference(r) <= 9 for r in detours)
    monkeypatch.setattr(sc, "DETOUR_MOVES", 1)
    detours = [r for r in routes.draw(np.random.default_rng(2), 80) if r.source == "detour"]
    assert all(beyond_reference(r) <= 1 for r in detours)
    monkeypatch.setattr(sc, "ROUTE_MIX", "3,3,3,3")
    with pytest.raises(ValueError, match="ROUTE_MIX"):
        routes.draw(np.random.default_rng(1), 8)


def test_a_generated_target_longer_than_the_decoder_is_left_out_not_cut(world, monkeypatch):
    """A cut target would teach the same words for a route and its longer continuation (a stale report)."""
    import random
    import warnings

    import lana_explain.agent.self_critical as sc
    from lana_explain.agent.follow import TruncationWarning

    agent = LanaAgent.load(continued_agent_dir("shipped", "mt"))
    e = world.episodes("train")[0]
    g = world.graph(e.scan)
    rng = random.Random(0)
    for _ in range(200):                 # a wander of 12 moves whose description is over D^l's positions
        path = list(e.path[:2])
        while len(path) < 14:
            path.append(rng.choice(g.neighbors(path[-1])))
        long_route = sc.TruthRoute(e.scan, tuple(path), float(e.heading), False, None, "detour")
        text = sc.generated_description(world, long_route, random.Random(0), 0.0)
        if len(agent.vocab.encode(text)) > agent.model.config.max_words - 1:
            break
    assert len(agent.vocab.encode(text)) > agent.model.config.max_words - 1
    short_route = sc.TruthRoute(e.scan, tuple(e.path[:3]), float(e.heading), False, None, "detour")
    routes = sc.TruthRoutes(world, world.episodes("train")[:4])
    monkeypatch.setattr(sc, "SAMPLES", 2)
    with warnings.catch_warnings():
        warnings.simplefilter("error", TruncationWarning)
        with sc.speaker_only(agent.model):
            _, stats = sc.truth_loss(agent.model, agent.vocab, routes, [long_route, short_route],
                                     torch.Generator().manual_seed(0))
    assert "truth_xe" in stats            # the short route's target is still learned


def test_follower_sha256_ignores_the_speaker_and_sees_every_other_tensor(tmp_path):
    import hashlib

    from safetensors.torch import save_file

    from lana_explain.agent.self_critical import follower_sha256

    base = {"route_encoder.w": torch.arange(6, dtype=torch.float32).reshape(2, 3),
            "language_decoder.w": torch.ones(2), "word_head.b": torch.zeros(3)}
    save_file(base, str(tmp_path / "a.safetensors"))
    save_file({**base, "language_decoder.w": torch.full((2,), 7.0), "word_head.b": torch.ones(3)},
              str(tmp_path / "b.safetensors"))
    save_file({**base, "route_encoder.w": base["route_encoder.w"] + 1e-3}, str(tmp_path / "c.safetensors"))
    save_file({**base, "route_encoder.w": base["route_encoder.w"].reshape(3, 2)}, str(tmp_path / "d.safetensors"))
    a = follower_sha256(tmp_path / "a.safetensors")
    # by hand: the one follower tensor's name, dtype, shape and bytes
    t = base["route_encoder.w"]
    h = hashlib.sha256(b"route_encoder.w" + b"torch.float32" + b"(2, 3)" + t.numpy().tobytes())
    assert a == h.hexdigest()
    assert follower_sha256(tmp_path / "b.safetensors") == a          # speaker tensors changed only
    assert follower_sha256(tmp_path / "c.safetensors") != a          # a follower value
    assert follower_sha256(tmp_path / "d.safetensors") != a          # a follower shape
