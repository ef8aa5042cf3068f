"""Attribution targets: logit, prob, contrast:runner_up, contrast:reference, checked against closed forms on
a linear model and against the hand-computed drop of an occluded word on the shipped LANA_mt."""
from __future__ import annotations

import numpy as np
import pytest
import torch

from lana_explain.errors import ConfigError, DataError
from lana_explain.explain import Explainer
from lana_explain.explain.attribution import OBJECTIVES, AttributionProblem, attribute, objective_values
from lana_explain.explain.context import candidate_token, step_context

W = torch.tensor([[1.0, -2.0, 0.5], [0.0, 3.0, -1.0], [2.0, 1.0, 1.0], [-1.0, 0.5, 2.0]])    # 4 inputs, 3 outputs
X = torch.tensor([[0.5, 1.0, -1.0, 2.0]])


def linear_problem() -> AttributionProblem:
    """logits = x W over 4 scalar features, zero baseline."""
    return AttributionProblem(subject="views", forward=lambda x: x @ W, inputs=X.clone(), baseline=torch.zeros_like(X),
                              baseline_label="zero", args=(), feature_mask=torch.arange(4)[None], labels=list("abcd"))


def test_objective_values_by_hand():
    logits = torch.tensor([[2.0, 0.0, -1.0]])
    p = np.exp([2.0, 0.0, -1.0]) / np.exp([2.0, 0.0, -1.0]).sum()
    assert float(objective_values(logits, 0, "logit")) == 2.0
    assert float(objective_values(logits, 0, "prob")) == pytest.approx(p[0])
    assert float(objective_values(logits, 0, "contrast:runner_up", 1)) == 2.0
    assert float(objective_values(logits, 2, "contrast:reference", 0)) == -3.0
    with pytest.raises(ConfigError, match="needs an output other than 0"):
        objective_values(logits, 0, "contrast:runner_up", 0)
    with pytest.raises(ConfigError, match="must be one of"):
        objective_values(logits, 0, "margin")


@pytest.mark.parametrize("method", ["integrated_gradients", "input_x_gradient", "occlusion"])
def test_on_a_linear_model_each_target_has_its_closed_form(method):
    """For a linear F every one of these methods gives x_i (W_ic - W_ir) for logit(c) - logit(r), x_i W_ic for
    the logit; IG of the probability is complete: its scores sum to p_c(x) - p_c(0)."""
    x = X[0].numpy()
    for c, r in ((0, 2), (2, 1)):
        logit = attribute(linear_problem(), c, method, n_steps=8)
        np.testing.assert_allclose(logit.scores, x * W[:, c].numpy(), atol=1e-5)
        contrast = attribute(linear_problem(), c, method, n_steps=8, objective="contrast:reference", contrast=r,
                             contrast_label=f"out {r}")
        np.testing.assert_allclose(contrast.scores, x * (W[:, c] - W[:, r]).numpy(), atol=1e-5)
        assert (contrast.target, contrast.objective, contrast.contrast, contrast.contrast_label) == \
            (c, "contrast:reference", r, f"out {r}")
        if method == "integrated_gradients":
            assert contrast.target_value == pytest.approx(float((X @ W)[0, c] - (X @ W)[0, r]), abs=1e-5)
            prob = attribute(linear_problem(), c, method, n_steps=256, objective="prob")
            p = torch.softmax(X @ W, -1)[0, c].item()
            assert prob.target_value == pytest.approx(p, abs=1e-6) and prob.baseline_value == pytest.approx(1 / 3)
            assert prob.scores.sum() == pytest.approx(p - 1 / 3, abs=1e-3)
            assert not np.allclose(prob.scores / prob.scores.sum(), logit.scores / logit.scores.sum(), atol=0.05)


@pytest.fixture(scope="module")
def failed(world, mt):
    """A val_unseen failure of LANA_mt with a wrong turn (its decisive step differs from the reference move)."""
    ex = Explainer(mt, world, attention=False, report_mode="none")
    for e in world.episodes("val_unseen")[:60]:
        ep = ex.run(e)
        if ep.tags("wrong_turn"):
            return ex, e, ep
    pytest.fail("no wrong turn among the first 60 val_unseen episodes")


def test_runner_up_and_reference_options(failed, world):
    ex, e, ep = failed
    t = ep.tags("wrong_turn")[0].step
    step = ep.steps[t]
    probs = [c.prob for c in step.candidates] + [step.stop_prob]
    order = np.argsort(probs)[::-1]
    assert ex.contrast_index(step, step.chosen, "contrast:runner_up", e) == \
        (order[1] if order[0] == step.chosen else order[0])
    ref = ex.reference_option(step, e)
    graph, goal = world.graph(e.scan), e.path[-1]
    costs = [graph.edge_length(step.viewpoint, c.viewpoint) + graph.distance(c.viewpoint, goal)
             - graph.distance(step.viewpoint, goal) for c in step.candidates]
    assert costs[ref] == pytest.approx(min(costs), abs=1e-6) and costs[step.chosen] > 1.0
    assert step.candidates[ref].viewpoint in ep.tags("wrong_turn")[0].evidence["keeps_progress"]
    first = [(f, ex.run(f).steps[0]) for f in world.episodes("val_unseen")[:10]]
    f, on_way = next((f, s) for f, s in first if s.chosen == ex.reference_option(s, f))
    with pytest.raises(DataError, match="already the reference action"):
        ex.contrast_index(on_way, on_way.chosen, "contrast:reference", f)


def test_the_wrong_turn_is_explained_against_the_reference_by_default(failed, world, mt):
    ex, e, ep = failed
    t = ep.tags("wrong_turn")[0].step
    step = ep.steps[t]
    a = ex.attribute(ep, t, "occlusion", "words", store=False)
    ref = ex.reference_option(step, e)
    assert a.objective == "contrast:reference" and a.contrast_label == step.candidates[ref].viewpoint
    ctx = step_context(mt.model, mt.vocab, world, e, ep.trajectory, t)
    c, r = candidate_token(ctx, step.chosen), candidate_token(ctx, ref)
    i = int(np.argmax(np.abs(a.scores)))
    with torch.no_grad():
        full = ctx.logits(mt.model)[0]
        ctx.tokens[0, i] = mt.model.config.pad_id
        dropped = ctx.logits(mt.model)[0]
    assert a.target_value == pytest.approx(float(full[c] - full[r]), abs=1e-4)
    assert a.scores[i] == pytest.approx(float((full[c] - full[r]) - (dropped[c] - dropped[r])), abs=1e-4)
    other = next(s for s in range(len(ep.steps)) if s != t)
    assert ex.attribute(ep, other, "occlusion", "words", store=False).objective == "logit"
    for objective in OBJECTIVES:
        if objective == "contrast:reference" and step.chosen == ref:
            continue
        b = ex.attribute(ep, t, "saliency", "views", objective=objective, store=False)
        assert b.objective == objective and b.scores.shape == (36,) and np.isfinite(b.scores).all()
    with pytest.raises(ConfigError, match="route attributions explain"):
        from lana_explain.explain.attribution import route_problem

        states = torch.zeros(2, mt.model.config.d_model)
        attribute(route_problem(mt.model, states, [5, 6], 0, ["a", "b"]), 5, "saliency", objective="prob")


def test_a_run_records_its_target_and_adds_the_contrast_at_the_wrong_turn(failed, world, mt):
    _, e, _ = failed
    ex = Explainer(mt, world, attention=False, report_mode="none", attributions=("saliency",),
                   attribution_target="prob")
    ep = ex.run(e)
    tag = ep.tags("wrong_turn")[0]
    for s in ep.steps:
        if not s.stopped:
            assert s.attributions["saliency:words"].objective == "prob"
    contrast = ep.steps[tag.step].attributions["saliency:words:contrast:reference"]
    assert contrast.objective == "contrast:reference"
    assert tag.evidence["words_objective"] == "contrast:reference"
    top = np.argsort(-contrast.scores, kind="stable")[:3]
    assert [w["word_index"] for w in tag.evidence["words"]] == [int(i) for i in top]
    with pytest.raises(ConfigError, match="attribution_target must be one of"):
        Explainer(mt, world, attribution_target="margin")
