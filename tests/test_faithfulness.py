"""Faithfulness and plausibility numbers worked by hand: the deletion curves on a stub model whose outputs
are sums of what is left (so every k's value is known, and which words or views were removed at it), AOPC,
the aligned span of a step and the pointing game at its edges."""
from __future__ import annotations

import math
from types import SimpleNamespace

import numpy as np
import pytest
import torch

from lana_explain.explain.episode import EpisodeInfo
from lana_explain.explain.faithfulness import aligned_span, aopc, deletion_curve, plausibility, view_deletion_curve

PAD = 0
WORD_WEIGHT = torch.tensor([1.0, 2.0, 3.0, 0.5])       # what each word position adds to candidate 0's logit
TOKEN_VIEWS = [0, 0, 5, 7]                             # O_t's four tokens and the views they show
TOKEN_VALUE = torch.tensor([1.0, 2.0, 4.0, 8.0])       # each token's (one) feature


class StubFollower:
    """Logits (candidate 0, candidate 1, STOP) = (sum of the weights of the words left + sum of the
    features left, 0, 1); it records the rows of words and features it was given."""

    config = SimpleNamespace(pad_id=PAD)

    def __init__(self) -> None:
        self.word_rows: list[torch.Tensor] = []
        self.feature_rows: list[torch.Tensor] = []

    def encode_instruction(self, rows, mask=None):
        self.word_rows.append(rows.clone())
        return SimpleNamespace(hidden=(rows != PAD).float() * WORD_WEIGHT)

    def embed_observation(self, features, angles, step, navigable=None):
        self.feature_rows.append(features.clone())
        return features

    def encode_step(self, history, history_mask, obs, obs_mask):
        return None

    def follow_step(self, instr, instr_mask, history, history_mask, obs, obs_mask, candidate_mask, encoded=None):
        n = max(instr.shape[0], obs.shape[0])
        first = instr.sum(1).expand(n) + obs.sum((1, 2)).expand(n)
        return SimpleNamespace(logits=torch.stack([first, torch.zeros(n), torch.ones(n)], 1))


def _ctx():
    return SimpleNamespace(tokens=torch.tensor([[11, 12, 13, 14]]), instruction_mask=torch.ones(1, 4, dtype=torch.bool),
                           features=TOKEN_VALUE.reshape(1, 4, 1).clone(), angles=torch.zeros(1, 4, 4),
                           step=torch.zeros(1, dtype=torch.long), candidate_mask=torch.ones(1, 3, dtype=torch.bool),
                           history=torch.zeros(1, 1, 1), history_mask=torch.ones(1, 1, dtype=torch.bool),
                           obs_mask=torch.ones(1, 4, dtype=torch.bool),
                           observation=SimpleNamespace(token_views=TOKEN_VIEWS,
                                                       panorama=SimpleNamespace(heading=0.0)))


def test_word_deletion_removes_the_ranked_words_one_more_at_each_k():
    model = StubFollower()
    curve = deletion_curve(model, _ctx(), ranking=[2, 0, 3, 1], target=0, k_max=3, objective="logit")
    feats = 15.0                                              # 1 + 2 + 4 + 8, never removed here
    assert curve.tolist() == pytest.approx([6.5 + feats, 3.5 + feats, 2.5 + feats, 2.0 + feats])
    rows = model.word_rows[0]
    assert rows.tolist() == [[11, 12, 13, 14], [11, 12, PAD, 14], [PAD, 12, PAD, 14], [PAD, 12, PAD, PAD]]
    # the probability of the target: softmax of (x, 0, 1) at each k, by hand
    p = deletion_curve(StubFollower(), _ctx(), ranking=[2, 0, 3, 1], target=0, k_max=3)
    by_hand = [math.exp(x) / (math.exp(x) + 1 + math.e) for x in (21.5, 18.5, 17.5, 17.0)]
    assert p.tolist() == pytest.approx(by_hand, rel=1e-5)
    # k_max beyond the ranking stops at its length; the contrast with STOP is logit(0) - 1
    c = deletion_curve(StubFollower(), _ctx(), ranking=[1], target=0, k_max=5, objective="contrast:runner_up",
                       contrast=2)
    assert c.tolist() == pytest.approx([20.5, 18.5])


def test_view_deletion_zeroes_every_token_of_each_ranked_view():
    model = StubFollower()
    curve = view_deletion_curve(model, _ctx(), ranking=[5, 0, 7], target=0, k_max=3, objective="logit")
    words = 6.5
    assert curve.tolist() == pytest.approx([words + 15, words + 11, words + 8, words])
    rows = model.feature_rows[-1][:, :, 0]
    assert rows.tolist() == [[1, 2, 4, 8], [1, 2, 0, 8], [0, 0, 0, 8], [0, 0, 0, 0]]
    # a view no token shows changes nothing
    flat = view_deletion_curve(StubFollower(), _ctx(), ranking=[30], target=0, k_max=1, objective="logit")
    assert flat.tolist() == pytest.approx([21.5, 21.5])


def test_aopc_is_the_mean_drop_after_the_first_point():
    assert aopc(np.array([0.9, 0.5, 0.3, 0.6])) == pytest.approx(((0.4 + 0.6 + 0.3) / 3))
    assert aopc(np.array([0.2, 0.5])) == pytest.approx(-0.3)        # a removal that helps gives a negative AOPC
    assert aopc(np.array([0.7])) == 0.0


@pytest.mark.parametrize("scores, span, mass, hit", [
    ([-3, 1, 0, 2], (1, 3), 1 / 6, 0.0),     # the top word (|-3|) lies before the span
    ([-3, 1, 0, 2], (0, 1), 3 / 6, 1.0),     # the span's first word is its left edge, inside
    ([0, 0, 0, 5], (3, 4), 1.0, 1.0),        # the last word of the instruction
    ([0, 1, 5], (0, 2), 1 / 6, 0.0),         # the top word at b is outside [a, b)
    ([0, 0, 0], (0, 2), 0.0, 0.0),           # nothing scored: no mass, no hit
])
def test_plausibility_by_hand(scores, span, mass, hit):
    got_mass, got_hit = plausibility(np.array(scores, float), span)
    assert got_mass == pytest.approx(mass) and got_hit == hit


def _episode(path):
    info = EpisodeInfo("x_0", "s", path, 0.0, "w " * 9, ["w"] * 9,
                       sub_instructions=[{"text": "a", "steps": [0, 2], "words": [0, 5]},
                                         {"text": "b", "steps": [2, 4], "words": [5, 9]}])
    return SimpleNamespace(episode=info)


@pytest.mark.parametrize("path, viewpoint, t, span", [
    (["a", "b", "c", "d", "e"], "a", 0, (0, 5)),
    (["a", "b", "c", "d", "e"], "b", 1, (0, 5)),      # the move from b is the first sub-instruction's last
    (["a", "b", "c", "d", "e"], "c", 2, (5, 9)),
    (["a", "b", "c", "d", "e"], "e", 4, (5, 9)),      # the goal belongs to the last sub-instruction
    (["a", "b", "c", "d", "e"], "z", 2, None),        # off the reference path
    (["a", "b", "c", "b", "e"], "b", 3, (5, 9)),      # b twice on the path: the index nearest the step
    (["a", "b", "c", "b", "e"], "b", 0, (0, 5)),
])
def test_aligned_span_of_a_step(path, viewpoint, t, span):
    assert aligned_span(_episode(path), SimpleNamespace(viewpoint=viewpoint, t=t)) == span


def test_an_empty_sub_instruction_has_no_span():
    ep = _episode(["a", "b", "c", "d", "e"])
    ep.episode.sub_instructions[0]["words"] = [4, 4]
    assert aligned_span(ep, SimpleNamespace(viewpoint="a", t=0)) is None


# ------------------------------------------------------------------ faithfulness_table on LANA_mt, recomputed
def _objective(model, ctx, tokens, features, target):
    """p(target) of one row, each piece of the forward run anew (no shared encoding, no batching)."""
    from lana_explain.explain.attribution import objective_values

    with torch.no_grad():
        enc = model.encode_instruction(tokens, mask=ctx.instruction_mask)
        obs = model.embed_observation(features, ctx.angles, ctx.step, navigable=ctx.candidate_mask)
        out = model.follow_step(enc.hidden, ctx.instruction_mask, ctx.history, ctx.history_mask, obs, ctx.obs_mask,
                                ctx.candidate_mask)
        return float(objective_values(out.logits.float(), target, "prob")[0])


@pytest.fixture(scope="module")
def explainer(world, mt):
    from lana_explain.explain import Explainer

    return Explainer(mt, world, report_mode="none")


@pytest.mark.parametrize("subject, k_max", [("words", 3), ("views", 2)])
def test_faithfulness_table_equals_a_loop_written_apart(explainer, world, mt, subject, k_max):
    from lana_explain.explain.attention import instruction_relevance
    from lana_explain.explain.context import candidate_token, step_context
    from lana_explain.explain.faithfulness import faithfulness_table, view_relevance

    episodes = world.episodes("val_unseen")[:1]
    got = faithfulness_table(explainer, episodes, methods=("attention", "random"), k_max=k_max, seed=3,
                             subject=subject)
    rng = np.random.default_rng(3)
    acc = {m: {"aopc": [], "mass": [], "hit": [], "curves": []} for m in ("attention", "random")}
    model = mt.model
    for e in episodes:
        ep = explainer.run(e)
        for step in ep.steps:
            ctx = step_context(model, mt.vocab, world, e, ep.trajectory, step.t)
            target = candidate_token(ctx, step.chosen)
            n = len(ep.episode.words) if subject == "words" else 36
            for m in ("attention", "random"):
                if m == "random":
                    scores = rng.random(n)
                elif subject == "words":
                    scores = instruction_relevance(step.attention, target)[:n]
                else:
                    scores = view_relevance(step, ctx.observation.token_views, target)
                order = list(np.argsort(-np.abs(scores) if m == "attention" else -np.asarray(scores), kind="stable"))
                curve = []
                for k in range(min(k_max, len(order)) + 1):
                    tokens, feats = ctx.tokens.clone(), ctx.features.clone()
                    for i in order[:k]:
                        if subject == "words":
                            tokens[0, int(i)] = model.config.pad_id
                        else:
                            feats[0, torch.as_tensor(np.asarray(ctx.observation.token_views) == int(i))] = 0.0
                    curve.append(_objective(model, ctx, tokens, feats, target))
                acc[m]["aopc"].append(np.mean([curve[0] - c for c in curve[1:]]))
                if len(curve) == k_max + 1:
                    acc[m]["curves"].append(curve)
                span = aligned_span(ep, step) if subject == "words" else None
                if span is not None:
                    s = np.abs(np.asarray(scores, float))
                    acc[m]["mass"].append(s[span[0]:span[1]].sum() / s.sum())
                    acc[m]["hit"].append(span[0] <= int(np.argmax(s)) < span[1])
    for m, v in acc.items():
        g = got[m]
        assert g["steps"] == len(v["aopc"]) == sum(len(explainer.run(e).steps) for e in episodes)
        assert g["aopc"] == pytest.approx(np.mean(v["aopc"]), abs=1e-5)
        assert g["deletion_curve"] == pytest.approx(np.mean(v["curves"], axis=0).tolist(), abs=1e-5)
        assert g["target"] == "prob"
        if subject == "words":
            assert g["aligned_steps"] == len(v["mass"]) > 0
            assert g["aligned_mass"] == pytest.approx(np.mean(v["mass"]), abs=1e-6)
            assert g["pointing_game"] == pytest.approx(np.mean(v["hit"]))
        else:
            assert g["aligned_mass"] is None and g["pointing_game"] is None and g["aligned_steps"] == 0


def test_contrast_reference_scores_only_the_steps_off_the_reference(explainer, world):
    from lana_explain.explain.faithfulness import faithfulness_table

    episodes = world.episodes("val_unseen")[:4]
    got = faithfulness_table(explainer, episodes, methods=("random",), k_max=2, objective="contrast:reference")
    off = 0
    for e in episodes:
        ep = explainer.run(e)
        g = world.graph(e.scan)
        for step in ep.steps:        # on the reference: STOP at the goal, else a move of least detour to it
            n, goal = len(step.candidates), e.path[-1]
            if step.viewpoint == goal or not n:
                on = step.chosen == n
            else:
                detour = [g.edge_length(step.viewpoint, c.viewpoint) + g.distance(c.viewpoint, goal)
                          - g.distance(step.viewpoint, goal) for c in step.candidates]
                on = step.chosen < n and detour[step.chosen] <= min(detour) + 1e-6
            off += not on
    assert 0 < off < sum(len(explainer.run(e).steps) for e in episodes)
    assert got["random"]["steps"] == off and got["random"]["target"] == "contrast:reference"
    with pytest.raises(ValueError, match="faithfulness target must be one of"):
        faithfulness_table(explainer, episodes[:1], methods=("random",), objective="logits")
    with pytest.raises(ValueError, match="faithfulness subject must be one of"):
        faithfulness_table(explainer, episodes[:1], methods=("random",), subject="pixels")


def test_view_relevance_sums_the_chosen_tokens_attention_per_view():
    """D^r self-attention of S_t = [history (t), O_t tokens, STOP]: the row of O_t token 1 at step t = 2,
    over O_t's three tokens (views 0, 0, 5), heads and layers averaged, summed per view."""
    from lana_explain.explain.episode import AttentionView
    from lana_explain.explain.faithfulness import view_relevance

    a = np.zeros((2, 2, 6, 6), np.float32)
    a[0, 0, 3, 2:5] = [0.4, 0.2, 0.4]          # layer 0 head 0; row 3 = t + token, columns t .. t+3
    a[1, 1, 3, 2:5] = [0.0, 0.8, 0.2]
    a[:, :, 3, :2] = 9.0                       # the history's columns are not O_t's
    step = SimpleNamespace(t=2, attention={"route_decoder_self": AttentionView("route_decoder_self", a, [])})
    got = view_relevance(step, [0, 0, 5], token=1)
    expect = np.zeros(36)
    expect[0] = (0.4 + 0.2 + 0.0 + 0.8) / 4
    expect[5] = (0.4 + 0.2) / 4
    assert got.shape == (36,) and got == pytest.approx(expect)
    assert view_relevance(SimpleNamespace(t=0, attention={}), [0], 0) is None
