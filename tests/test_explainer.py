"""The Explainer on the shipped agents and the toy houses: steps, reports, attention views, Captum
attributions (completeness, a hand-computed occlusion), the JSON round trip, speakers, the guard."""
from __future__ import annotations

import json

import numpy as np
import pytest
import torch

from lana_explain.agent import load_agent
from lana_explain.errors import ConfigError, DataError
from lana_explain.explain import Explainer, ExplainedEpisode, list_methods, register_method
from lana_explain.explain.attention import attention_rollout
from lana_explain.explain.context import candidate_token, step_context
from lana_explain.explain.reports import segment_starts



@pytest.fixture(scope="module")
def explained(world, mt):
    ex = Explainer(mt, world, attributions=("integrated_gradients",), subjects=("words", "views"), n_steps=64,
                   full_attention=True)
    return ex, world.episodes("val_unseen")[3], ex.run(world.episodes("val_unseen")[3])


def test_the_default_views_are_the_full_ones_head_averaged_on_the_action_rows(explained, world, mt):
    """By default a step keeps each view's head mean and, of the self-attention maps over S_t, only the
    action tokens' rows (candidates, STOP), at float16 precision: computed here from the full views."""
    _, episode, full = explained
    compact = Explainer(mt, world).run(episode)
    assert compact.path == full.path
    for f, c in zip(full.steps, compact.steps):
        assert set(c.attention) == set(f.attention)
        for name, fv in f.attention.items():
            cv = c.attention[name]
            want = fv.array.mean(axis=1, keepdims=True)
            rows = list(range(want.shape[2]))
            if name in ("route_decoder_self", "route_encoder_self"):
                rows = [i for i, q in enumerate(fv.labels["query"]) if q.startswith("→ ") or q == "STOP"]
                assert len(rows) == len(f.candidates) + 1 and cv.labels["query"] == [fv.labels["query"][i] for i in rows]
                assert cv.labels["key"] == fv.labels["key"]
            assert cv.labels["head"] == ["mean"] and not cv.heads_kept and fv.heads_kept
            assert cv.array.shape == want[:, :, rows].shape
            np.testing.assert_allclose(cv.array, want[:, :, rows], atol=2e-3, rtol=2e-3)
            assert np.array_equal(cv.array.astype(np.float16).astype(np.float32), cv.array)   # float16 values
        assert c.report.route_attention_heads is None and f.report.route_attention_heads is not None
    view = compact.steps[1].attention["instruction"]
    assert np.allclose(view.reduced(), view.array.mean(axis=(0, 1)))
    with pytest.raises(ConfigError, match="keeps only the mean over heads .*full_attention=True"):
        view.reduced(head=0)
    with pytest.raises(ConfigError, match="square self-attention stack .*--full-attention"):
        attention_rollout(compact.steps[1].attention["route_encoder_self"])
    small = len(compact.to_json()) / len(full.to_json())
    assert small < 0.25, small


def test_every_step_has_a_decision_a_report_and_labelled_views(explained):
    _, episode, ep = explained
    # one step per viewpoint of the trajectory: the last is the STOP, chosen or imposed by the budget
    assert ep.steps and ep.path[0] == episode.path[0] and len(ep.trajectory) == len(ep.steps)
    n_words = len(ep.episode.words)
    for t, s in enumerate(ep.steps):
        assert s.t == t and s.viewpoint == ep.path[t]
        assert sum(c.prob for c in s.candidates) + s.stop_prob == pytest.approx(1.0, abs=1e-5)
        p = sorted(s.probs, reverse=True)
        assert s.margin == pytest.approx(p[0] - p[1], abs=1e-6)
        assert s.entropy == pytest.approx(-sum(q * np.log(q) for q in s.probs if q > 0), abs=1e-5)
        assert s.report is not None and s.report.words and s.report.text
        assert s.report.route_attention.shape == (len(s.report.words), t + 1)
        assert np.allclose(s.report.route_attention.sum(1), 1.0, atol=1e-4)
        heads = s.report.route_attention_heads           # D^l per layer and head; their mean is route_attention
        assert heads.shape == (len(s.report.words), 2, 4, t + 1)
        assert np.allclose(heads.mean(axis=(1, 2)), s.report.route_attention, atol=1e-6)
        view = s.report.attention_view()                 # the same, labelled: words x route states
        assert view.axes == ["layer", "head", "word", "step"] and view.array.shape == (2, 4, len(s.report.words), t + 1)
        assert view.labels == {"word": s.report.words, "step": [f"r_{j + 1}" for j in range(t + 1)]}
        assert np.allclose(view.reduced(), s.report.route_attention, atol=1e-6)
        k = 36 + len(s.candidates)
        ins = s.attention["instruction"]
        assert ins.array.shape[2:] == (k + 1, n_words) and ins.labels["word"] == ep.episode.words
        assert ins.labels["token"][-1] == "STOP" and len(ins.labels["token"]) == k + 1
        seq = s.attention["route_decoder_self"]
        assert seq.array.shape[2:] == (t + k + 1, t + k + 1) and seq.labels["query"][:t] == [f"r_{j + 1}" for j in range(t)]
        assert np.allclose(seq.array.sum(-1), 1.0, atol=1e-4)
        views = s.attention["views"]
        assert views.array.shape[-1] == k and np.allclose(views.array.sum(-1), 1.0, atol=1e-4)
        roll = attention_rollout(s.attention["route_encoder_self"])
        assert roll.shape == (t + k + 1, t + k + 1) and np.allclose(roll.sum(-1), 1.0, atol=1e-4)
    words = ep.steps[0].attention["instruction_self"]          # E^l, once per episode
    assert words.array.shape[2:] == (n_words, n_words) and words.labels["query"] == ep.episode.words
    assert np.allclose(words.array.sum(-1), 1.0, atol=1e-4)
    assert "instruction_self" not in ep.steps[-1].attention or len(ep.steps) == 1
    assert ep.steps[-1].stopped and ep.steps[-1].forced == (not ep.stopped)
    assert not any(s.forced for s in ep.steps[:-1]) and ep.final_report is ep.steps[-1].report
    assert ep.final_report.mode == "final"


def test_replayed_context_reproduces_the_rollout(explained, world, mt):
    _, episode, ep = explained
    for s in ep.steps:
        ctx = step_context(mt.model, mt.vocab, world, episode, ep.trajectory, s.t)
        with torch.no_grad():
            logits = ctx.logits(mt.model)[0]
        sel = torch.cat([logits[36:36 + len(s.candidates)], logits[-1:]])
        assert np.allclose(torch.softmax(sel, -1).numpy(), s.probs, atol=1e-5)


def test_integrated_gradients_is_complete(explained, world, mt):
    """Completeness against an independent forward: the scores sum to F(x) - F(x'), with F(x) the chosen
    logit of the replayed step and F(x') that logit with every word PAD (words) or every view zero (views),
    computed here, not read from the attribution."""
    _, episode, ep = explained
    for s in ep.steps:
        ctx = step_context(mt.model, mt.vocab, world, episode, ep.trajectory, s.t)
        tok = candidate_token(ctx, s.chosen)
        with torch.no_grad():
            full = float(ctx.logits(mt.model)[0, tok])
            words = step_context(mt.model, mt.vocab, world, episode, ep.trajectory, s.t)
            words.tokens[:] = mt.model.config.pad_id
            no_words = float(words.logits(mt.model)[0, tok])
            views = step_context(mt.model, mt.vocab, world, episode, ep.trajectory, s.t)
            views.features.zero_()
            no_views = float(views.logits(mt.model)[0, tok])
        for subject, base in (("words", no_words), ("views", no_views)):
            a = s.attributions[f"integrated_gradients:{subject}"]
            assert a.target_value == pytest.approx(full, abs=1e-4)
            assert a.baseline_value == pytest.approx(base, abs=1e-4)
            gap = full - base
            assert abs(float(a.scores.sum()) - gap) <= 0.05 * abs(gap) + 0.02, (s.t, subject)   # 64 points
            assert len(a.scores) == len(a.labels) == (len(ep.episode.words) if subject == "words" else 36)


def test_convergence_delta_equals_captums(explained, world, mt):
    """The delta is computed from F(x), F(x') of the one no-grad forward; Captum's own gives the same."""
    from captum.attr import LayerIntegratedGradients

    from lana_explain.explain.attribution import attribute, words_problem

    _, episode, ep = explained
    s = ep.steps[1]
    ctx = step_context(mt.model, mt.vocab, world, episode, ep.trajectory, s.t)
    problem = words_problem(mt.model, ctx, ep.episode.words)
    target = candidate_token(ctx, s.chosen)
    ours = attribute(problem, target, "integrated_gradients", n_steps=16)
    lig = LayerIntegratedGradients(problem.forward, problem.layer)
    raw, delta = lig.attribute(problem.inputs, baselines=problem.baseline, target=target,
                               additional_forward_args=problem.args, n_steps=16, return_convergence_delta=True)
    assert ours.delta == pytest.approx(float(delta.reshape(-1)[0]), abs=1e-4)
    assert np.allclose(ours.scores, raw.detach().sum(-1)[0].numpy(), atol=1e-5)


def test_word_occlusion_is_the_drop_when_the_word_becomes_pad(explained, world, mt):
    ex, episode, ep = explained
    s = ep.steps[1]
    a = ex.attribute(ep, 1, "occlusion", "words")
    ctx = step_context(mt.model, mt.vocab, world, episode, ep.trajectory, 1)
    tok = candidate_token(ctx, s.chosen)
    i = int(np.argmax(np.abs(a.scores)))
    with torch.no_grad():
        full = float(ctx.logits(mt.model)[0, tok])
        ctx.tokens[0, i] = mt.model.config.pad_id
        dropped = float(ctx.logits(mt.model)[0, tok])
    assert a.scores[i] == pytest.approx(full - dropped, rel=1e-4, abs=1e-4)
    fa = ex.attribute(ep, 1, "feature_ablation", "words")
    assert np.allclose(fa.scores, a.scores, atol=1e-4)        # one word per feature: the same perturbation


def test_other_targets_route_attributions_and_the_registry(explained):
    ex, _, ep = explained
    s = ep.steps[0]
    a = ex.attribute(ep, 0, "integrated_gradients", "words", target="STOP")
    assert a.target_label == "STOP" and a.target == 36 + len(s.candidates)
    r = ex.attribute(ep, 0, "integrated_gradients", "route", word=0)
    assert r.subject == "route" and len(r.scores) == 1 and r.target_label == s.report.words[0]
    assert r.scores.sum() - (r.target_value - r.baseline_value) == pytest.approx(r.delta, abs=1e-3)
    assert {"integrated_gradients", "saliency", "input_x_gradient", "occlusion", "feature_ablation"} <= set(list_methods())
    from captum.attr import DeepLift, GuidedBackprop, InputXGradient, IntegratedGradients

    # another Captum method is one line, whatever it needs: no layer variant (words go in as their
    # embeddings), a module to hook (DeepLift), a baseline without points (its delta is recorded)
    register_method("ixg_again", InputXGradient, "gradient")
    register_method("ig_again", IntegratedGradients, "path")
    register_method("deeplift", DeepLift, "baseline")
    register_method("guided_backprop", GuidedBackprop, "gradient", absolute=True)
    try:
        gb = ex.attribute(ep, 0, "guided_backprop", "words", store=False)      # hooks the module, |grad| per word
        assert (gb.scores >= 0).all() and gb.scores.max() > 0 and gb.delta is None
        for subject in ("words", "views"):
            again = ex.attribute(ep, 0, "ixg_again", subject, store=False)
            ixg = ex.attribute(ep, 0, "input_x_gradient", subject, store=False)
            assert np.allclose(again.scores, ixg.scores, atol=1e-5) and np.abs(ixg.scores).max() > 1e-3
            again = ex.attribute(ep, 0, "ig_again", subject, store=False)      # IG on E(x) = LayerIG on E
            ig = ex.attribute(ep, 0, "integrated_gradients", subject, store=False)
            assert np.allclose(again.scores, ig.scores, atol=1e-4) and again.n_steps == ig.n_steps
            import lana_explain.explain.attribution as attribution

            calls = []
            once = attribution._attribute_once
            attribution._attribute_once = lambda *a, **k: calls.append(1) or once(*a, **k)
            try:
                dl = ex.attribute(ep, 0, "deeplift", subject, store=False)
            finally:
                attribution._attribute_once = once
            assert dl.scores.sum() - (dl.target_value - dl.baseline_value) == pytest.approx(dl.delta, abs=1e-3)
            assert np.isfinite(dl.scores).all() and dl.n_steps is None and len(calls) == 1   # no points to double
    finally:
        from lana_explain.explain.attribution import _METHODS

        for m in ("ixg_again", "ig_again", "deeplift", "guided_backprop"):
            _METHODS.pop(m)
    for method in ("saliency", "input_x_gradient", "feature_ablation", "occlusion", "integrated_gradients"):
        for subject in ("words", "views"):
            a = ex.attribute(ep, 0, method, subject, store=False)        # every method on every subject
            assert a.scores.shape == (len(ep.episode.words) if subject == "words" else 36,)
            assert np.isfinite(a.scores).all() and (method != "saliency" or (a.scores >= 0).all())
    with pytest.raises(ConfigError, match="unknown attribution method 'nope'"):
        ex.attribute(ep, 0, "nope")
    with pytest.raises(DataError, match="not a candidate"):
        ex.attribute(ep, 0, target="v999")


def test_json_round_trip_is_lossless(explained, tmp_path):
    _, _, ep = explained
    for arrays in ("inline", "npz"):
        path = ep.save(tmp_path / f"ep_{arrays}.json", arrays=arrays)
        back = ExplainedEpisode.load(path)
        assert json.dumps(back.to_dict(), sort_keys=True) == json.dumps(ep.to_dict(), sort_keys=True)
    a = ep.steps[0].attributions["integrated_gradients:words"].scores
    b = ExplainedEpisode.from_json(ep.to_json()).steps[0].attributions["integrated_gradients:words"].scores
    assert a.dtype == b.dtype == np.float32 and np.array_equal(a, b)
    d = ep.to_dict()
    d["schema_version"] = 99
    with pytest.raises(DataError, match="schema_version 99 is not supported"):
        ExplainedEpisode.from_dict(d)
    for older in (1, 0, None):                # an older file (or one with no version) is refused by name, too
        d = ep.to_dict()
        d["schema_version"] = older
        old_file = tmp_path / "older.json"
        old_file.write_text(json.dumps(d))
        with pytest.raises(DataError, match=f"older.json: schema_version {older!r} is not supported .* reads versions "
                                            "2, 3"):
            ExplainedEpisode.load(old_file)


def _as_version_2(x):
    """A record as version 2 wrote it: every array a list of its values (decoded here with base64/zlib/numpy
    directly, not by the package)."""
    import base64
    import zlib

    if isinstance(x, dict):
        if "zlib_b64" in x:
            raw = zlib.decompress(base64.b64decode(x["zlib_b64"]))
            values = np.frombuffer(raw, dtype=np.dtype(x["stored"]).newbyteorder("<")).astype(x["__ndarray__"])
            return {"__ndarray__": x["__ndarray__"], "shape": x["shape"], "data": values.tolist()}
        return {k: _as_version_2(v) for k, v in x.items()}
    if isinstance(x, list):
        return [_as_version_2(v) for v in x]
    return x


def test_a_version_2_record_reads_as_the_same_episode(explained):
    _, _, ep = explained
    d = ep.to_dict()
    assert any("zlib_b64" in json.dumps(s["attention"]) for s in d["steps"])      # compressed in version 3
    old = dict(_as_version_2(d), schema_version=2)
    assert "zlib_b64" not in json.dumps(old)
    back = ExplainedEpisode.from_dict(old)
    assert back.schema_version == 3
    assert json.dumps(back.to_dict(), sort_keys=True) == json.dumps(d, sort_keys=True)
    bad = ep.to_dict()
    bad["steps"][0]["attention"]["instruction"]["array"]["zlib_b64"] = "not base64!"
    with pytest.raises(DataError, match="malformed inline array"):
        ExplainedEpisode.from_dict(bad, source="x.json")
    d = ep.to_dict()
    del d["steps"][0]["chosen"]
    with pytest.raises(DataError, match="StepRecord"):
        ExplainedEpisode.from_dict(d, source="x.json")


def test_a_stop_imposed_by_the_budget_is_marked_forced(world, mt):
    eps = world.episodes("val_unseen")[:40]
    ran = Explainer(mt, world, attention=False, report_mode="none").run_batch(eps, batch_size=20)
    chosen = next(ep for ep in ran if ep.stopped)           # the agent chose STOP
    assert chosen.steps[-1].stopped and not any(s.forced for s in chosen.steps)
    assert chosen.steps[-1].action_label == "STOP"
    cut = Explainer(mt, world, attention=False, report_mode="none", max_actions=2).run(eps[0])
    assert len(cut.steps) == 3 and not cut.stopped           # moves at t = 0, 1; STOP imposed at t = 2
    assert [s.forced for s in cut.steps] == [False, False, True] and cut.steps[-1].stopped
    assert cut.steps[-1].action_label == "STOP (action budget spent)"
    assert "timeout" in {t.kind for t in cut.failure_tags}
    assert ExplainedEpisode.from_json(cut.to_json()).steps[-1].forced          # survives the round trip


def test_the_same_seed_gives_the_same_json(world, mt):
    e = world.episodes("val_unseen")[5]
    a = Explainer(mt, world, attention=False).run(e).to_json()
    b = Explainer(mt, world, attention=False).run(e).to_json()
    assert a == b


def test_full_decoding_reproduces_the_cached_reports(world, mt):
    e = world.episodes("val_unseen")[7]
    cached = Explainer(mt, world, attention=False).run(e)
    full = Explainer(mt, world, attention=False, decode="full").run(e)
    assert cached.path == full.path
    for a, b in zip(cached.steps, full.steps):
        assert a.report.words == b.report.words
        assert np.allclose(a.report.log_probs, b.report.log_probs, atol=1e-4)


def test_batched_run_equals_one_at_a_time(world, mt):
    eps = world.episodes("val_unseen")[:4]
    ex = Explainer(mt, world, attention=False)
    batch = ex.run_batch(eps, batch_size=4)
    for e, b in zip(eps, batch):
        one = ex.run(e)
        assert one.path == b.path
        assert [s.report.words for s in one.steps] == [s.report.words for s in b.steps]


def test_run_decodes_the_step_reports_together_with_the_words_of_stepping(world, mt):
    """run() queues each step's report and decodes them in one padded batch when the agent stops; a
    notebook's start()/step() decodes each at its step. Same words, same spans, same log-probs."""
    for e in world.episodes("val_unseen")[10:13]:
        ex = Explainer(mt, world, attention=False)
        r = ex.start(e)
        stepped = []
        while not r.finished:
            rec = r.step()
            assert rec.report is not None and rec.report.steps == [0, rec.t]     # reported at its own step
            stepped.append(rec.report)
        whole = ex.run(e)
        assert len(whole.steps) == len(stepped) > 1
        for a, b in zip(stepped, (s.report for s in whole.steps)):
            assert a.words == b.words and a.steps == b.steps and a.mode == b.mode
            assert np.allclose(a.log_probs, b.log_probs, atol=1e-4)
        assert not any(w == "stop" for s in whole.steps[:-1] for w in s.report.words)


def test_st_speaker_describes_the_route_st_follower_walked(world):
    follower, speaker = load_agent("st-follower"), load_agent("st-speaker")
    with pytest.raises(ConfigError, match="does not describe routes"):
        Explainer(follower, world)
    ex = Explainer(follower, world, speaker=speaker)        # IG from 32 points, doubled until converged
    ep = ex.run(world.episodes("val_unseen")[0])
    assert all(s.report.words and s.report.speaker == "LANA_st-speaker" for s in ep.steps)
    # IG's completeness on the single-task agents too: the follower's step (words, views), the
    # speaker's report words over the route steps the follower walked
    t = len(ep.steps) // 2
    for subject, kw in (("words", {}), ("views", {}), ("route", {"word": 0}),
                        ("route", {"word": len(ep.steps[t].report.words) - 1})):
        a = ex.attribute(ep, t, "integrated_gradients", subject, store=False, **kw)
        gap = a.target_value - a.baseline_value
        assert a.scores.sum() - gap == pytest.approx(a.delta, abs=1e-3) and abs(a.delta) <= 0.05 * abs(gap) + 0.01
        if subject == "route":
            assert len(a.labels) == t + 1 and a.labels[0].startswith("step 0: ") and a.word == kw["word"]
            # through E^r's first LayerNorm the zero-baseline path is flat until alpha is tiny: 32 points
            # leave a large delta, so the points were doubled (and recorded)
            fixed = Explainer(follower, world, speaker=speaker, ig_tolerance=None).attribute(
                ep, t, "integrated_gradients", "route", store=False, **kw)
            assert fixed.n_steps == 32 and abs(fixed.delta) > 0.05 * abs(gap) + 0.01 and a.n_steps > 32
        else:
            assert a.n_steps == 32
    with pytest.raises(ConfigError, match="does not follow"):
        Explainer(speaker, world)


def test_segment_reports_restart_at_boundaries(world, mt):
    assert segment_starts(["a", "a", "a", "a", "a", "a"], 5, 2) == [0, 0, 2, 2, 4]
    assert segment_starts(["a", "b", "b", "b", "c"], 4, None) == [0, 1, 1, 1]
    ep = Explainer(mt, world, report_mode="segment", segment_every=2, attention=False).run(world.episodes("val_unseen")[3])
    regions = [ep.episode.regions.get(v) for v in ep.path]
    starts = segment_starts(regions, len(ep.steps), 2)
    for s, first in zip(ep.steps, starts):
        assert s.report.steps == [first, s.t] and s.report.route_attention.shape[1] == s.t - first + 1


def test_reports_are_the_models_own_words_and_the_guard_sits_beside_them(world, mt):
    """Default: no constrained decoding at all; with report_guard the model's words are unchanged, the
    constrained words are stored beside them, the changed ones marked, and they obey the bans."""
    from lana_explain.metrics.claims import LEXICON, room_mentions, scene_truth

    eps = world.episodes("val_unseen")[:3]
    own = Explainer(mt, world, attention=False, max_report_words=30).run_batch(eps)
    guarded = Explainer(mt, world, attention=False, report_guard=True, max_report_words=30).run_batch(eps)
    stops = {" ".join(k) for k, (cat, _) in LEXICON.items() if cat == "stop"}
    changed = 0
    for a, b in zip(own, guarded):
        assert a.path == b.path
        for s, g in zip(a.steps, b.steps):
            assert s.report.constrained is None and s.report.words == g.report.words      # the model's, always
            c = g.report.constrained
            assert c is not None and c["text"] and isinstance(c["claims"], list)
            assert (not c["changed_words"]) == (c["words"] == s.report.words)
            kept = [w for j, w in enumerate(c["words"]) if j not in set(c["changed_words"])]
            it = iter(s.report.words)                   # the unmarked words are the model's own, in order
            assert all(w in it for w in kept)
            changed += bool(c["changed_words"])
            if not g.stopped:                                              # mid-route: no stop phrase
                assert not stops & set(c["words"])
            truth = scene_truth(world, a.episode.scan)
            route = [p[0] for p in b.trajectory][: s.t + (1 if g.stopped else 2)]
            seen = set().union(*(truth.types_at(v) for v in route))
            assert {t for _, t in room_mentions(c["words"])} <= seen        # no room the route has not visited
    assert changed >= 1


def test_claims_are_stored_with_every_report_and_judge_its_own_words(world, mt):
    from lana_explain.explain.reports import report_route
    from lana_explain.metrics.claims import check_words, scene_truth

    ep = Explainer(mt, world, attention=False).run(world.episodes("val_unseen")[0])
    truth = scene_truth(world, ep.episode.scan)
    for s in ep.steps:
        assert s.report.claims, s.report.text
        path, heading = report_route(ep.trajectory, s.report, s.stopped)
        assert path == ep.path[: s.t + (1 if s.stopped else 2)]
        again = check_words(s.report.words, truth, path, heading, s.stopped)
        assert [(c.kind, c.words, c.verdict) for c in again] == [(c.kind, c.words, c.verdict) for c in s.report.claims]
    # the round trip keeps them as Claims
    back = type(ep).from_json(ep.to_json())
    assert back.steps[0].report.claims == ep.steps[0].report.claims


def test_the_guard_bans_unreached_objects_but_keeps_the_longest_reached_name(world, mt):
    """The constrained decoding bans every catalog object type in none of the rooms reached, but a
    banned name that ends a reached one ("table" in "coffee table") stays sayable there."""
    from lana_explain.agent.describe import PhraseBans, _apply_bans
    from lana_explain.explain.reports import guard_bans
    from lana_explain.metrics.claims import scene_truth

    e = world.episodes("val_unseen")[0]
    truth, scene = scene_truth(world, e.scan), world.scene(e.scan)
    reached_rooms = {r for v in e.path[:2] for r in truth.rooms[v]}
    reached = {o.type for o in scene.objects if o.room in reached_rooms}
    far = next(t for t in sorted({o.type for o in scene.objects} - reached) if all(w in mt.vocab.stoi for w in t.split()))
    ids = lambda t: tuple(mt.vocab.stoi[w] for w in t.split())  # noqa: E731
    bans = guard_bans(mt.vocab, truth, e.path[:2], False)
    assert ids(far) in bans and ids("piano") in bans                   # the whole catalog, not just this house's
    assert all(ids(t) in bans.allowed for t in reached if all(w in mt.vocab.stoi for w in t.split()))
    assert (mt.vocab.stoi["stop"],) in bans
    ended = guard_bans(mt.vocab, truth, e.path[:2], True)               # an ended route may say "stop", not `far`
    assert ids(far) in ended and (mt.vocab.stoi["stop"],) not in ended
    v = mt.vocab.stoi
    row = PhraseBans([(v["table"],)], allowed=[(v["coffee"], v["table"])])
    logp = torch.zeros(1, len(mt.vocab.itos))
    assert _apply_bans(logp, [[v["the"], v["coffee"]]], [row])[0, v["table"]] == 0          # "coffee table": allowed
    assert _apply_bans(logp, [[v["the"]]], [row])[0, v["table"]] == float("-inf")           # "the table": banned
    assert _apply_bans(logp, [[v["the"]]], [[(v["table"],)]])[0, v["table"]] == float("-inf")   # plain lists too


def test_guarded_greedy_backs_off_from_a_banned_phrase_it_began(world, mt, monkeypatch):
    """Masking only the last word of a banned phrase leaves the decoder half-way into it (the shipped
    agents said "walk out of the dining table" where "dining room" was banned); backing off to where the
    phrase began gives the model's next choice there. Found on the first route prefix, from val_unseen
    episode 130 on, where masking alone walks into one (for the LANA_mt shipped 2026-12-20 that is episode
    141, 30061007_0; its predecessor had one in the first 40); teacher-forcing the final words shows none
    left half-said, and the words before it are the model's own greedy ones."""
    import lana_explain.agent.describe as describe
    from lana_explain.agent.describe import _dead_end, describe_states, path_observations, routes_states
    from lana_explain.explain.reports import guard_bans
    from lana_explain.metrics.claims import scene_truth

    def dead_ends(d, states, bans):
        ids = torch.tensor([[mt.model.config.bos_id] + d.token_ids])
        enc = mt.model.encode_route(*describe._pad_routes(states))
        with torch.no_grad():
            wanted = mt.model.decode_words(ids, enc.hidden, enc.mask).logits[0].argmax(-1).tolist()
        return [x for k in range(len(d.token_ids)) if (x := _dead_end(d.token_ids[:k], wanted[k], bans))]

    found = None
    for e in world.episodes("val_unseen")[130:400]:
        for k in range(2, len(e.path)):
            path = e.path[:k]
            bans = guard_bans(mt.vocab, scene_truth(world, e.scan), path, ended=False)
            states = routes_states(mt.model, [path_observations(world, e.scan, path, e.heading, stop=False)])
            monkeypatch.setattr(describe, "MAX_BACKOFFS", 0)
            masked_only = describe_states(mt.model, mt.vocab, states, bans=[bans])[0]
            monkeypatch.undo()
            if dead_ends(masked_only, states, bans):
                found = (states, bans, masked_only)
                break
        if found:
            break
    assert found, "no route prefix where masking alone walks into a banned phrase"
    states, bans, masked_only = found
    began, firsts = dead_ends(masked_only, states, bans)[0]      # where the banned phrase began, its first words
    backed_off = describe_states(mt.model, mt.vocab, states, bans=[bans])[0]
    assert dead_ends(backed_off, states, bans) == []
    assert backed_off.token_ids[:began] == masked_only.token_ids[:began]       # the model's own words up to there
    assert len(backed_off.token_ids) <= began or backed_off.token_ids[began] not in firsts
    assert not any(tuple(backed_off.token_ids[k:k + len(b)]) == b for b in bans if b not in bans.allowed
                   for k in range(len(backed_off.words)))


def test_bad_arguments_are_named(world, mt):
    with pytest.raises(ConfigError, match="report_mode"):
        Explainer(mt, world, report_mode="poem")
    with pytest.raises(ConfigError, match="agent must be a LanaAgent"):
        Explainer("mt", world)
    ep = Explainer(mt, world, attention=False).run(world.episodes("val_unseen")[0])
    with pytest.raises(DataError, match="no step 99"):
        Explainer(mt, world).attribute(ep, 99)


def test_compare_runs_every_agent_on_the_episode(world, mt):
    from lana_explain.explain.compare import compare, divergence_step

    st = Explainer(load_agent("st-follower"), world, speaker=load_agent("st-speaker"), attention=False)
    e = world.episodes("val_unseen")[0]
    c = compare({"mt": Explainer(mt, world, attention=False), "st": st}, e)
    assert set(c.episodes) == {"mt", "st"} and all(ep.instr_id == e.instr_id for ep in c.episodes.values())
    assert c.divergence == divergence_step([ep.path for ep in c.episodes.values()])
    d = json.loads(json.dumps(c.to_dict()))
    for k, ep in c.episodes.items():
        assert c.metrics[k] == ep.metrics and d["metrics"][k]["nav_error"] == pytest.approx(ep.metrics["nav_error"])
        assert d["tags"][k] == [t.kind for t in ep.failure_tags] and len(d["reports"][k]) == len(ep.steps)
    assert c.episodes["st"].steps[0].report.speaker == "LANA_st-speaker"
    with pytest.raises(ConfigError, match="at least two agents"):
        compare({"mt": st}, e)
