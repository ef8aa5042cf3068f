"""Agents v2 on a hand-built world: IG prefixes as a rollout's route so far, and rollouts that refuse
actions that do not exist, stop at their budget whatever the policy says, and name NaN logits."""
from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from lana_explain.agent import FollowRollout, path_observations, routes_states
from lana_explain.agent.follow import action_targets, instruction_tensors, teacher_actions
from lana_explain.agent.train import ig_examples, ig_loss, prefix_reference
from lana_explain.data.episodes import Episode, SubInstruction
from lana_explain.data.vocab import Vocabulary
from lana_explain.errors import RolloutError
from lana_explain.world import World
from test_agent import _model
from test_agent import world as grid_world  # noqa: F401  (the fixture)

SUBS = [SubInstruction("Walk right.", 0, 1), SubInstruction("Go on and turn left.", 1, 3),
        SubInstruction("Walk up and stop.", 3, 4)]
ALIGNED = Episode("1_0", 1, "grid", ["v0", "v1", "v2", "v6", "v10"], math.pi / 2,
                  " ".join(s.text for s in SUBS), sub_instructions=SUBS)
PLAIN = Episode("2_0", 2, "grid", ["v5", "v9"], 0.0, "go up and stop")


@pytest.fixture(scope="module")
def world(grid_world):
    """test_agent's 4 x 3 grid (2 m apart, random features) with an aligned and a plain episode."""
    return World("grid", ["grid"], grid_world.graph, {"val": lambda: [ALIGNED, PLAIN]}, features=grid_world.features)


@pytest.fixture(scope="module")
def vocab(world):
    return Vocabulary.build(e.instruction for e in world.episodes("val"))


def test_prefix_reference_covers_completed_sub_instructions_only():
    assert prefix_reference(ALIGNED, 1) == "Walk right."
    assert prefix_reference(ALIGNED, 2) == "Walk right."                      # inside leg 2: up to leg 1
    assert prefix_reference(ALIGNED, 3) == "Walk right. Go on and turn left."
    assert prefix_reference(ALIGNED, 4) is None                               # the whole route
    assert prefix_reference(ALIGNED, 0) is None and prefix_reference(PLAIN, 1) is None


def test_ig_batch_pairs_route_lengths_with_targets(world):
    pairs = set()
    for seed in range(40):
        for x in ig_examples(world, [ALIGNED, PLAIN], prefix_share=1.0, rng=np.random.default_rng(seed)):
            pairs.add((x.prefix, len(x.observations), x.actions[-1] == -1, x.text))
    assert pairs == {
        (True, 1, False, "Walk right."),                          # t moves: t route states, the last a move
        (True, 2, False, "Walk right."),
        (True, 3, False, "Walk right. Go on and turn left."),
        (False, 2, True, "go up and stop"),                       # no alignment: whole route, STOP state last
    }
    whole = ig_examples(world, [ALIGNED], prefix_share=0.0)[0]
    assert (whole.prefix, len(whole.observations), whole.actions[-1], whole.text) == (False, 5, -1, ALIGNED.instruction)
    half = [x.prefix for s in range(200) for x in ig_examples(world, [ALIGNED], 0.5, np.random.default_rng(s))]
    assert 0.4 < np.mean(half) < 0.6


def test_a_prefix_route_is_the_rollouts_route_so_far(world, vocab):
    """r_1..r_t of a t-move prefix equal the rollout's route_so_far after t moves (no STOP state)."""
    model = _model(vocab)

    def teacher(logits, r):
        return action_targets(r.current_observations, teacher_actions(world, r), logits.shape[-1] - 1)

    with torch.no_grad():
        r = FollowRollout(model, vocab, world, [ALIGNED], policy=teacher)
        for t in (1, 2, 3):
            r.step()
            states = routes_states(model, [path_observations(world, "grid", ALIGNED.path[: t + 1], ALIGNED.heading,
                                                             stop=False)])[0]
            assert states.shape[0] == t
            torch.testing.assert_close(states, r.route_so_far(0), atol=1e-5, rtol=0)
        whole = routes_states(model, [path_observations(world, "grid", ALIGNED.path, ALIGNED.heading)])[0]
        assert whole.shape[0] == 5                          # whole routes keep their STOP state


def test_ig_loss_trains_on_prefix_targets(world, vocab):
    model = _model(vocab).train()
    loss, stats = ig_loss(model, vocab, world, [ALIGNED] * 8, prefix_share=1.0, rng=np.random.default_rng(0))
    assert stats["ig_prefix"] == 1.0 and torch.isfinite(loss)
    _, stats = ig_loss(model, vocab, world, [ALIGNED] * 8, prefix_share=0.0, rng=np.random.default_rng(0))
    assert stats["ig_prefix"] == 0.0


def test_instruction_tensors_for_encoder_and_decoder(vocab):
    ids = vocab.encode("walk right .")
    enc = instruction_tensors(vocab, ["walk right .", "go up"], max_words=10, pad_id=0)
    assert enc.tolist()[0] == ids and enc.shape == (2, 3)
    inp, tgt = instruction_tensors(vocab, ["walk right ."], max_words=10, pad_id=0, decoder=True)
    assert inp.tolist() == [[vocab.bos_id] + ids] and tgt.tolist() == [ids + [vocab.eos_id]]


# ----------------------------------------------------------------------------------------- rollouts
def _rollout(world, vocab, policy, episodes, **kw):
    return FollowRollout(_model(vocab), vocab, world, episodes, policy=policy, **kw)


def test_a_view_token_is_no_action(world, vocab):
    r = _rollout(world, vocab, lambda logits, r: torch.full((logits.shape[0],), 5), [PLAIN])
    with torch.no_grad(), pytest.raises(RolloutError, match=r"episode 2_0 .*viewpoint v5.*token 5, a view token"):
        r.step()


def test_a_padding_index_is_no_action(world, vocab):
    # v0 (a corner, 2 candidates: tokens 36, 37) beside v5 (4 candidates): tokens 38, 39 pad v0's row
    corner = Episode("3_0", 3, "grid", ["v0", "v1"], 0.0, "walk right")
    r = _rollout(world, vocab, lambda logits, r: torch.tensor([38, 36]), [corner, PLAIN])
    with torch.no_grad(), pytest.raises(RolloutError, match=r"episode 3_0 .*token 38, a padding index.*36\.\.37 and STOP = 40"):
        r.step()
    r = _rollout(world, vocab, lambda logits, r: torch.tensor([41, 36]), [corner, PLAIN])
    with torch.no_grad(), pytest.raises(RolloutError, match="token 41, out of range"):
        r.step()


def test_the_budget_stops_a_policy_that_always_moves(world, vocab):
    always_first = lambda logits, r: torch.full((logits.shape[0],), 36)   # noqa: E731
    r = _rollout(world, vocab, always_first, [PLAIN], max_actions=2)
    with torch.no_grad():
        for _ in range(10):
            if r.finished:
                break
            r.step()
    assert r.finished and r.t == 3
    res = r.results()[0]
    assert len(res.path) == 3 and not res.stopped                          # two moves, then the forced STOP
    assert [s.forced for s in res.steps] == [False, False, True] and res.steps[-1].chosen_viewpoint is None
    assert res.steps[-1].probs[-1] < 1.0                                    # the model's own p_t, not a mask


def test_nan_logits_raise_instead_of_walking_forever(world, vocab):
    model = _model(vocab)
    with torch.no_grad():
        model.action_head[2].bias.fill_(float("nan"))
        r = FollowRollout(model, vocab, world, [PLAIN, ALIGNED])
        with pytest.raises(RolloutError, match=r"NaN or \+inf for 2 agent\(s\): 2_0 \(scan grid, viewpoint v5\)"):
            r.step()
