"""The agent layer on a hand-built world: O_t, steppable rollouts, route states, describing, training."""
from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from lana_explain.agent import FollowRollout, LanaAgent, observe, path_observations, route_states
from lana_explain.agent.describe import describe_states
from lana_explain.agent.follow import action_targets, teacher_actions
from lana_explain.agent.train import if_loss, ig_loss
from lana_explain.data.episodes import Episode
from lana_explain.data.vocab import Vocabulary
from lana_explain.model.lana import LanaConfig, LanaModel
from lana_explain.world import InMemoryFeatureStore, NavGraph, World

# a 4 x 3 grid, 2 m apart: v0..v3 along +x at y=0, v4..v7 at y=2, v8..v11 at y=4
POS = {f"v{i}": (2.0 * (i % 4), 2.0 * (i // 4), 1.5) for i in range(12)}
EDGES = [(f"v{i}", f"v{i + 1}") for i in range(11) if i % 4 != 3] + [(f"v{i}", f"v{i + 4}") for i in range(8)]


@pytest.fixture(scope="module")
def world():
    rng = np.random.default_rng(0)
    g = NavGraph("grid", POS, EDGES)
    fs = InMemoryFeatureStore(dim=16)
    for v in POS:
        fs.set("grid", v, rng.standard_normal((36, 16)).astype(np.float32))
    eps = [Episode("1_0", 1, "grid", ["v0", "v1", "v2", "v6"], math.pi / 2, "walk right twice then turn left"),
           Episode("2_0", 2, "grid", ["v5", "v9"], 0.0, "go up and stop"),
           Episode("3_0", 3, "grid", ["v11", "v10", "v6"], 0.0, "walk left and down")]
    return World("grid", ["grid"], lambda s: g, {"val": lambda: eps}, features=fs)


@pytest.fixture(scope="module")
def vocab(world):
    return Vocabulary.build(e.instruction for e in world.episodes("val"))


def _model(vocab, seed=0):
    torch.manual_seed(seed)
    return LanaModel(LanaConfig.tiny(len(vocab), view_dim=16)).eval()


def test_observation_tokens(world):
    o = observe(world, "grid", "v5", heading=0.0)
    # 36 views + 4 candidates (v4 west, v6 east, v1 south, v9 north)
    assert o.n_tokens == 40 and sorted(c.viewpoint for c in o.candidates) == ["v1", "v4", "v6", "v9"]
    feats = world.view_features("grid", "v5")
    np.testing.assert_array_equal(o.features[:36], feats)
    tok = o.token_of("v6")
    assert o.token_views[tok] == 12 + 3                    # east: heading index 3, middle level
    np.testing.assert_array_equal(o.features[tok], feats[15])
    np.testing.assert_allclose(o.angles[tok], [0, 1, 1, 0], atol=1e-6)   # 90 deg to the right


def test_teacher_forced_rollout_walks_the_reference(world, vocab):
    model = _model(vocab)
    eps = world.episodes("val")

    def teacher(logits, r):
        return action_targets(r.current_observations, teacher_actions(world, r), logits.shape[-1] - 1)

    with torch.no_grad():
        r = FollowRollout(model, vocab, world, eps, policy=teacher)
        assert r.t == 0 and not r.finished
        r.step()
        assert [v for v in r.viewpoints] == ["v1", "v9", "v10"] and r.done == [False, False, False]
        res = r.run()
    for e, x in zip(eps, res):
        assert x.path == e.path and x.stopped
        assert len(x.steps) == len(e.path)                 # one decision per viewpoint, the last is STOP
        assert x.steps[-1].chosen_viewpoint is None
        for s in x.steps:
            assert s.probs.sum() == pytest.approx(1.0, abs=1e-5) and s.entropy >= 0
    # headings follow the moves: v0 -> v1 is east
    assert res[0].trajectory[1][1] == pytest.approx(math.pi / 2)
    assert res[0].to_submission()["trajectory"][0] == ["v0", math.pi / 2, 0.0]


def test_rollout_route_states_equal_path_route_states(world, vocab):
    """r_t depends on a_t, O_t and t only: the rollout's states equal the batch computation over the path."""
    model = _model(vocab)
    e = world.episodes("val")[0]

    def teacher(logits, r):
        return action_targets(r.current_observations, teacher_actions(world, r), logits.shape[-1] - 1)

    with torch.no_grad():
        r = FollowRollout(model, vocab, world, [e], policy=teacher)
        r.run()
        obs, acts = path_observations(world, e.scan, e.path, e.heading)
        direct = route_states(model, obs, acts)
    torch.testing.assert_close(r.route_so_far(0), direct, atol=1e-5, rtol=1e-5)
    assert acts[-1] == -1 and acts[:-1] == [o.token_of(v) for o, v in zip(obs, e.path[1:])]


def test_max_actions_forces_stop(world, vocab):
    model = _model(vocab)
    never_stop = lambda logits, r: torch.tensor(  # noqa: E731
        [36 if logits[i, 36] > float("-inf") else logits.shape[-1] - 1 for i in range(logits.shape[0])])
    with torch.no_grad():
        res = FollowRollout(model, vocab, world, world.episodes("val")[:1], max_actions=4, policy=never_stop).run()
    assert len(res[0].trajectory) == 5 and not res[0].stopped


def test_describe_partial_routes_and_attention(world, vocab):
    model = _model(vocab)
    e = world.episodes("val")[0]
    with torch.no_grad():
        obs, acts = path_observations(world, e.scan, e.path, e.heading)
        states = route_states(model, obs, acts)
        d_full, d_part = describe_states(model, vocab, [states, states[:2]], max_len=12)
        alone = describe_states(model, vocab, [states[:2]], max_len=12)[0]
    for d, t in ((d_full, 4), (d_part, 2)):
        assert d.route_attention.shape == (len(d.words), t)
        np.testing.assert_allclose(d.route_attention.sum(1), 1.0, atol=1e-5)
        assert np.all(d.log_probs <= 0) and len(d.log_probs) == len(d.words) <= 12
        assert "<pad>" not in d.words and "<bos>" not in d.words
    # padding a shorter route in a batch changes nothing
    assert alone.token_ids == d_part.token_ids
    np.testing.assert_allclose(alone.log_probs, d_part.log_probs, atol=1e-5)


def test_beam_search_is_at_least_as_likely_as_greedy(world, vocab):
    model = _model(vocab, seed=3)
    e = world.episodes("val")[1]
    with torch.no_grad():
        obs, acts = path_observations(world, e.scan, e.path, e.heading)
        states = route_states(model, obs, acts)
        greedy = describe_states(model, vocab, [states], max_len=8)[0]
        beam = describe_states(model, vocab, [states], beam_size=4, max_len=8)[0]

    def score(d):
        return float(d.log_probs.sum()) + (d.eos_log_prob or 0.0)

    if greedy.eos_log_prob is not None and beam.eos_log_prob is not None:
        assert score(beam) / max(len(beam.words), 1) >= score(greedy) / max(len(greedy.words), 1) - 1e-5


def test_joint_training_fits_the_tiny_world(world, vocab):
    """Joint IF + IG updates fit three episodes: the agent walks every reference path and says every
    instruction word for word (checked every 20 updates; 40 sufficed on one CPU kind, the round-off of
    another needs more, so the budget is 200)."""
    torch.manual_seed(0)
    model = LanaModel(LanaConfig.tiny(len(vocab), view_dim=16))
    opt = torch.optim.AdamW(model.parameters(), 2e-3)
    eps = world.episodes("val")
    agent = LanaAgent(model, vocab, recipe="mt")
    for it in range(1, 201):
        model.train()
        l1, _ = if_loss(model, vocab, world, eps, teacher_forcing=True)
        l2, _ = ig_loss(model, vocab, world, eps)
        opt.zero_grad()
        (l1 + l2).backward()
        opt.step()
        if it % 20 == 0:
            model.eval()
            paths = [r.path for r in agent.follow(world, eps)]
            texts = [d.text for d in agent.describe(world, eps)]
            if paths == [e.path for e in eps] and texts == [e.instruction for e in eps]:
                break
    assert paths == [e.path for e in eps]
    assert texts == [e.instruction for e in eps]


def test_student_forcing_loss_is_finite_and_counts_every_decision(world, vocab):
    torch.manual_seed(0)
    model = LanaModel(LanaConfig.tiny(len(vocab), view_dim=16))
    gen = torch.Generator().manual_seed(0)
    loss, stats = if_loss(model, vocab, world, world.episodes("val"), teacher_forcing=False, generator=gen,
                          max_actions=6)
    loss.backward()
    assert torch.isfinite(loss) and 0 <= stats["if_acc"] <= 1
    assert model.action_head[0].weight.grad is not None
