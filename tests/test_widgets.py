"""The ipywidgets apps without a browser: set the widgets' values as a front end would and check what the
kernel side shows (PNG bytes, HTML text) and stores."""
from __future__ import annotations

import copy
import html
import re

import ipywidgets as W
import pytest
from ipywidgets.widgets.widget_link import Link

from lana_explain.agent import load_agent
from lana_explain.errors import ConfigError, DataError
from lana_explain.explain import Explainer
from lana_explain.explain.batch import explain_split, read_episodes
from lana_explain.explain.compare import compare, divergence_step
from lana_explain.explain.reports import describe_routes
from lana_explain.widgets import (CompareWidget, FailureBrowser, Playground, StepExplorer, drop_landmarks, explore,
                                  swap_left_right)
from lana_explain.widgets import explorer as explorer_module
from lana_explain.world import load_world


def is_png(value) -> bool:
    return bytes(value).startswith(b"\x89PNG")


def shows_report(report, value: str) -> bool:
    """Whether the report HTML quotes exactly the report's own words (claims are spans around them)."""
    m = re.search(r"<q>(.*?)</q>", value, re.S)
    return m is not None and html.unescape(re.sub(r"<[^>]+>", "", m.group(1))).split() == list(report.words)


@pytest.fixture(scope="module")
def world():
    return load_world("toy")


@pytest.fixture(scope="module")
def explainer(world):
    return Explainer(load_agent("mt"), world, attributions=("integrated_gradients",))


@pytest.fixture(scope="module")
def episodes(world):
    return world.episodes("val_unseen")


@pytest.fixture(scope="module")
def explained(explainer, episodes):
    return explainer.run(episodes[0])


@pytest.fixture
def ep(explained):
    return copy.deepcopy(explained)          # explorers store attributions into their episode


@pytest.fixture(scope="module")
def st_explainer(world):
    return Explainer(load_agent("st-follower"), world, speaker=load_agent("st-speaker"))


def test_changing_t_updates_map_candidates_instruction_report_and_tags(ep, world, explainer):
    x = StepExplorer(ep, world, explainer)
    assert isinstance(x, W.VBox) and x.slider.max == x.play.max == len(ep.steps) - 1
    assert isinstance(x._link, Link) and x._link.source == (x.play, "value") and x._link.target == (x.slider, "value")
    before = {k: getattr(x, k).value for k in ("map_image", "candidates_image", "instruction_image", "report_image")}
    assert all(is_png(v) for v in before.values())
    t = next(s.t for s in ep.steps if s.t > 0 and any(s.t in tag.steps for tag in ep.failure_tags))
    x.slider.value = t
    for k, v in before.items():
        assert getattr(x, k).value != v, k
    assert shows_report(ep.steps[t].report, x.report_html.value)
    assert ep.steps[t].viewpoint in x.step_html.value
    here = [tag for tag in ep.failure_tags if t in tag.steps]
    assert x.tags_html.value.count("<small>") == len(here)
    assert all(html.escape(tag.message) in x.tags_html.value for tag in here)
    x.back_button.click()                # t > 0, and t may be the last step: back first, then forward
    assert x.t == t - 1 and shows_report(ep.steps[t - 1].report, x.report_html.value)
    x.forward_button.click()
    assert x.t == t and x.map_image.value != before["map_image"] and not x.errors.value


def test_method_selector_computes_an_attribution_on_demand_and_stores_it(ep, world, explainer):
    x = StepExplorer(ep, world, explainer)
    x.slider.value = 1
    attention_shade = x.instruction_image.value
    assert "saliency:words" not in ep.steps[1].attributions
    x.method_select.value = "saliency"
    a = ep.steps[1].attributions["saliency:words"]
    assert a.method == "saliency" and len(a.scores) == len(ep.episode.words)
    assert x.progress.value == x.progress.max == 1 and x.progress.layout.visibility == "hidden"
    assert x.instruction_image.value != attention_shade and is_png(x.detail_image.value)
    assert "saliency:words" not in ep.steps[2].attributions            # only the step shown
    x.compute_all_button.click()
    assert all(x._key("words", s.t) in s.attributions for s in ep.steps)
    assert x.progress.max == len(ep.steps) - 1 and not x.errors.value
    shown = x.detail_image.value
    x.target_select.value = "contrast:runner_up"                      # why this and not the runner-up
    c = ep.steps[1].attributions["saliency:words:contrast:runner_up"]
    probs = [k.prob for k in ep.steps[1].candidates] + [ep.steps[1].stop_prob]
    runner_up = sorted((i for i in range(len(probs)) if i != ep.steps[1].chosen), key=lambda i: -probs[i])[0]
    assert c.objective == "contrast:runner_up" and c.contrast == 36 + runner_up
    assert x.detail_image.value != shown and not x.errors.value


def test_without_an_explainer_only_stored_attributions_are_offered(ep, world):
    x = StepExplorer(ep, world)
    assert list(x.method_select.options) == ["attention", "integrated_gradients"]
    assert x.compute_all_button.disabled
    x.method_select.value = "integrated_gradients"
    x.subject_select.value = "views"                                    # not stored, nothing to compute it
    assert "not stored" in x.detail_html.value and x.detail_image.layout.display == "none"
    assert not x.errors.value and "integrated_gradients:views" not in ep.steps[0].attributions


def test_a_default_explanation_offers_the_head_mean_and_the_action_rows_only(ep, world):
    x = StepExplorer(ep, world)
    x.slider.value = 1
    assert [v for _, v in x.head_select.options] == ["mean"]
    n_layers = ep.steps[1].attention["instruction"].array.shape[0]
    assert [v for _, v in x.layer_select.options] == ["mean"] + list(range(n_layers))
    assert not x.rows_checkbox.disabled                                 # the instruction view: every token row
    x.view_select.value = "route_encoder_self"
    assert x.rows_checkbox.disabled and x.rows_checkbox.value is False  # only the action rows were kept
    assert x.detail_image.value and not x.errors.value


def test_attention_view_layer_and_head_selectors(world, explainer, episodes):
    full = Explainer(explainer.agent, world, full_attention=True).run(episodes[0])
    ep = full
    x = StepExplorer(ep, world)
    x.slider.value = 1
    mean_detail, mean_instruction = x.detail_image.value, x.instruction_image.value
    n_layers = ep.steps[1].attention["instruction"].array.shape[0]
    assert [v for _, v in x.layer_select.options] == ["mean"] + list(range(n_layers))
    x.layer_select.value, x.head_select.value = n_layers - 1, 0
    assert x.detail_image.value != mean_detail and x.instruction_image.value != mean_instruction
    x.view_select.value = "route_encoder_self"
    enc_layers = ep.steps[1].attention["route_encoder_self"].array.shape[0]
    assert [v for _, v in x.layer_select.options] == ["mean"] + list(range(enc_layers))
    action_rows = x.detail_image.value
    x.rows_checkbox.value = True                                        # S_t's every token, not just the actions
    assert x.detail_image.value != action_rows and x.detail_image.layout.display is None
    assert not x.errors.value


def test_a_failing_callback_shows_its_message_and_the_explorer_keeps_working(ep, world, monkeypatch):
    x = StepExplorer(ep, world)
    real = explorer_module.draw_candidates

    def broken(step, *a, **k):
        raise RuntimeError("candidates exploded")

    monkeypatch.setattr(explorer_module, "draw_candidates", broken)
    x.slider.value = 1
    assert "RuntimeError" in x.errors.value and "candidates exploded" in x.errors.value and x.errors.errors == 1
    monkeypatch.setattr(explorer_module, "draw_candidates", real)
    before = x.candidates_image.value
    x.slider.value = 2
    assert x.errors.value == "" and x.candidates_image.value != before
    assert shows_report(ep.steps[2].report, x.report_html.value)


def test_a_failing_attribution_leaves_the_step_shown(ep, world, explainer, monkeypatch):
    x = StepExplorer(ep, world, explainer)

    def broken(*a, **k):
        raise DataError("attribution exploded")

    monkeypatch.setattr(explainer, "attribute", broken)
    x.method_select.value = "occlusion"
    assert "attribution exploded" in x.errors.value and x.progress.layout.visibility == "hidden"
    before = x.map_image.value
    x.slider.value = 3                                                   # fails again, the rest of step 3 shows
    assert "attribution exploded" in x.errors.value and x.map_image.value != before
    assert shows_report(ep.steps[3].report, x.report_html.value) and "occlusion:words" in x.detail_html.value
    monkeypatch.undo()
    x.slider.value = 4
    assert not x.errors.value and "occlusion:words" in ep.steps[4].attributions


def test_live_explorer_advances_one_step_per_click(world, explainer, episodes, explained):
    x = StepExplorer.live(explainer, episodes[0])
    assert len(x.ep.steps) == 1 and x.advance_button.layout.display is None
    assert "come when the run has ended" in x.tags_html.value
    x.advance_button.click()
    assert len(x.ep.steps) == 2 and x.slider.max == x.play.max == 1 and x.t == 1
    assert shows_report(x.ep.steps[1].report, x.report_html.value)
    x.finish_button.click()
    assert x.finished and x.advance_button.disabled and x.ep.path == explained.path
    assert x.t == len(x.ep.steps) - 1 and "tags:" in x.tags_html.value
    x.advance_button.click()                                             # disabled in a browser; here: a message
    assert "has stopped" in x.errors.value
    x.slider.value = 0
    assert not x.errors.value


@pytest.fixture(scope="module")
def diverging(explainer, st_explainer, episodes):
    for e in episodes[:10]:
        c = compare({"mt": explainer, "st": st_explainer}, e)
        if c.divergence is not None:
            return c
    pytest.fail("LANA_mt and LANA_st agree on the first ten val_unseen episodes")


def test_compare_widget_synchronises_steps_and_marks_the_divergence(diverging, world):
    w = CompareWidget(diverging, world)
    div = diverging.divergence
    eps = list(diverging.episodes.values())
    assert w.divergence == div == divergence_step([e.path for e in eps])
    assert len(w.columns) == len(w.maps) == 2 and is_png(w.overview_image.value)
    w.slider.value = max(0, div - 1) if div else 1
    assert "diverge here" not in w.divergence_html.value and w.columns[0].layout.border != "2px solid #D55E00"
    maps = [m.value for m in w.maps]
    w.divergence_button.click()
    assert w.t == div and f"step {div}: the agents diverge here" in w.divergence_html.value
    assert all(e.steps[div].action_label in w.divergence_html.value for e in eps)
    assert all(c.layout.border == "2px solid #D55E00" for c in w.columns)
    assert all(m.value != old for m, old in zip(w.maps, maps))
    for k, e in enumerate(eps):
        assert shows_report(e.steps[div].report, w.report_htmls[k].value)
    assert CompareWidget(eps, world).divergence == div                   # a list of episodes works the same
    assert CompareWidget(eps, world).split_html.value == ""


def test_compare_widget_reads_the_episode_against_the_split(diverging, world):
    """The split's paired statistics above the episode: intervals, McNemar, caveats, all escaped."""
    from lana_explain.explain.compare import paired_statistics

    eps = list(diverging.episodes.values())
    st = paired_statistics([eps[0]], [eps[1]])
    st["caveats"].append("<img src=x onerror=alert(1)>")
    w = CompareWidget(diverging, world, split={"paired": {"LANA_mt vs LANA_st": st}})
    text = w.split_html.value
    sr = st["metrics"]["success_rate"]
    assert f"{sr['diff'] * 100:+.1f} [{sr['ci'][0] * 100:+.1f}, {sr['ci'][1] * 100:+.1f}]" in text
    assert f"exact p = {st['mcnemar']['p_value']:.3g}" in text and "only 1 episodes" in text
    assert "<img" not in text and "&lt;img" in text and w.children[0] is w.split_html


def test_failure_browser_filters_sorts_and_opens(tmp_path, world, explainer, st_explainer, episodes):
    mt = Explainer(explainer.agent, world, attention=False)
    st = Explainer(st_explainer.agent, world, speaker=st_explainer.speaker, attention=False)
    explain_split({"mt": mt, "st": st}, episodes[:3], tmp_path, progress=False)
    recs = read_episodes(tmp_path)
    b = FailureBrowser(tmp_path, world, mt)
    assert len(b.episode_select.options) == len(recs) == 6
    assert "<b>LANA_mt</b>: 3 episodes" in b.summary_html.value and "<b>LANA_st-follower</b>" in b.summary_html.value
    kinds = [v for _, v in b.tag_select.options if v is not None]
    tag = min(kinds, key=lambda k: sum(any(t["kind"] == k for t in r["failure_tags"]) for r in recs))
    b.tag_select.value = tag
    shown = [recs[i] for _, i in b.episode_select.options]
    assert 0 < len(shown) < len(recs) and all(any(t["kind"] == tag for t in r["failure_tags"]) for r in shown)
    assert len(shown) == sum(any(t["kind"] == tag for t in r["failure_tags"]) for r in recs)
    assert f"<b>{len(shown)}</b>" in b.count_html.value
    b.tag_select.value = None
    b.agent_select.value = "LANA_st-follower"
    b.sort_select.value, b.descending.value = "nav_error", True
    errs = [recs[i]["metrics"]["nav_error"] for _, i in b.episode_select.options]
    assert len(errs) == 3 and errs == sorted(errs, reverse=True)
    b.agent_select.value = "LANA_mt"
    missing = [k for k in kinds if not any(t["kind"] == k for r in recs if r["agent"]["name"] == "LANA_mt"
                                           for t in r["failure_tags"])]
    if missing:                                                         # a tag only the other agent has
        b.tag_select.value = missing[0]
        assert b.episode_select.options == () and b.histogram_image.layout.display == "none"
        b.tag_select.value = None
    assert b.histogram_image.layout.display is None
    i = b.episode_select.options[0][1]
    b.episode_select.value = i
    assert isinstance(b.explorer, StepExplorer) and b.explorer_box.children == (b.explorer,)
    assert b.explorer.ep.instr_id == recs[i]["instr_id"] and b.explorer.explainer is mt
    assert not b.errors.value


def test_edits():
    assert swap_left_right("Turn left, then Right. Go leftwards.") == "Turn right, then Left. Go leftwards."
    assert drop_landmarks("Walk past the bed into the living room and stop by a sink.", ["living room"]) == \
        "Walk past into and stop by."


def test_playground_follows_a_typed_instruction_and_describes_a_route(world, episodes):
    ex = Explainer(load_agent("mt"), world, max_actions=4)
    e = episodes[0]
    p = Playground(ex, world)
    p.scan_select.value = e.scan
    p.start_select.value = e.path[0]
    p.follow_button.click()
    assert "type an instruction" in p.errors.value and p.explorer is None
    p.instruction_text.value = "Turn left and walk out of the bedroom into the hallway."
    p.follow_button.click()
    x = p.explorer
    assert p.output_box.children == (x,) and x.ep.episode.path == [e.path[0]] and len(x.ep.steps) == 1
    assert "goal unknown" in x.header_html.value and "success" not in x.header_html.value
    x.finish_button.click()
    assert x.finished and len(x.ep.steps) <= 5 and "no failure tags" in x.tags_html.value
    p.goal_select.value = e.path[-1]
    p.describe_button.click()
    path = world.graph(e.scan).shortest_path(e.path[0], e.path[-1])
    (d,) = describe_routes(ex.speaker, world, [(e.scan, path, 0.0, True)])
    assert p.description == d.text == p.instruction_text.value and is_png(p.route_image.value)
    assert html.escape(d.text) in p.description_html.value
    p.instruction_text.value = "Turn left and walk out of the bedroom. Turn right into the hallway."
    p.edit_select.value = "swap_left_right"
    p.whatif_button.click()
    w = p.comparison
    assert isinstance(w, CompareWidget) and p.output_box.children == (w,) and not p.errors.value
    typed = p.instruction_text.value
    assert [e.episode.instruction for e in w.episodes] == [typed, swap_left_right(typed)]
    assert "(original)" in w.titles[0].value and "(edited)" in w.titles[1].value
    assert all(ep.episode.path == path for ep in w.episodes)            # the goal is known now: real reference


def test_explore(world, explainer, episodes):
    import lana_explain

    assert lana_explain.explore is explore
    x = explore(explainer.agent, episodes[1].instr_id, world, attention=False)
    assert isinstance(x, StepExplorer) and x.ep.instr_id == episodes[1].instr_id
    assert x.explainer.agent is explainer.agent and x.view_select.options == ("(none recorded)",)
    assert "no instruction attention" not in x.errors.value and not x.errors.value
    with pytest.raises(ConfigError):
        explore(explainer.agent, 1.5, world)
    with pytest.raises(DataError):
        explore(explainer.agent, "no_such_id", world)


def test_the_report_shows_its_claims_by_verdict_and_the_constrained_decoding_on_request(world, episodes):
    ex = Explainer(load_agent("mt"), world, attention=False, report_guard=True)
    guarded = episodes[1]      # 30060000_1: a report with a false claim that the guard changes (LANA_mt of 2026-12-20)
    ep = ex.run(guarded)
    x = StepExplorer(ep, world)
    t = next(i for i, s in enumerate(ep.steps) if s.report.false_claims and s.report.constrained["changed_words"])
    x.show(t)
    r = ep.steps[t].report
    value = x.report_html.value
    assert "its own words" in value and f"{len(r.false_claims)} false" in value
    assert value.count("color:#D55E00") >= len(r.false_claims) + 1          # each false claim, and the list
    assert html.escape(r.false_claims[0].evidence.get("reason", ""), quote=True) in value   # its evidence
    assert x.constrained_checkbox.layout.display is None and "constrained decoding" not in value
    own_png = bytes(x.report_image.value)
    x.constrained_checkbox.value = True
    assert "constrained decoding" in x.report_html.value and "outline:1px solid" in x.report_html.value
    assert bytes(x.report_image.value) != own_png
    plain = StepExplorer(Explainer(load_agent("mt"), world, attention=False).run(guarded), world)
    assert plain.constrained_checkbox.layout.display == "none"


def test_an_explanation_with_warnings_says_so_in_every_widget(world, episodes, ep):
    ep.provenance = {**ep.provenance, "warnings": ["the view features are synthetic (x.hdf5)"]}
    assert "read with care" in StepExplorer(ep, world).header_html.value
    assert "synthetic" in "".join(t.value for t in CompareWidget([ep, ep], world).titles)


def _images(widget) -> list:
    """Every Image widget in a widget tree that shows something."""
    out, todo = [], [widget]
    while todo:
        w = todo.pop(0)
        if isinstance(w, W.Image) and w.value:
            out.append(w)
        todo.extend(getattr(w, "children", ()))
    return out


def test_widget_images_are_rendered_at_their_display_size_times_the_device_pixel_ratio(ep, world, explainer,
                                                                                       diverging):
    """Each image's PNG is (its CSS width) x DPR pixels wide, its CSS width is its figure's inches x 96
    whatever the DPR, so a screen of that ratio shows every pixel once and none is upscaled."""
    from lana_explain.viz.step import draw_candidates
    from lana_explain.widgets import _common

    css = {}
    try:
        for dpr in (1.0, 3.0, 2.0):
            _common.set_device_pixel_ratio(dpr)
            x = StepExplorer(copy.deepcopy(ep), world, explainer)
            x.slider.value = 2
            c = CompareWidget(diverging, world)
            c.slider.value = 1
            images = _images(x) + _images(c)
            assert len(images) == 5 + 1 + 2 * 2            # explorer: map, candidates, instruction, report, detail
            for i, img in enumerate(images):
                width, height = _common.png_size(img.value)
                shown = float(img.layout.width.removesuffix("px"))
                assert width == pytest.approx(shown * dpr, abs=0.5) and img.layout.max_width == "100%"
                assert img.layout.height == "auto"          # the height follows the PNG's own aspect
                css.setdefault(i, shown)
                assert shown == pytest.approx(css[i], abs=0.5)     # the same CSS size at every DPR
            inches = x._map_frames(True).fig.get_size_inches()
            assert _common.png_size(x.map_image.value) == tuple(int(round(v * 96 * dpr)) for v in inches)
            cand = draw_candidates(x.step).get_size_inches()
            assert float(x.candidates_image.layout.width[:-2]) == pytest.approx(cand[0] * 96, abs=0.5)
    finally:
        _common.set_device_pixel_ratio(2.0)
    assert x.map_image.layout.width == "384px" and _common.png_size(x.map_image.value)[0] == 768   # 4 in at DPR 2
    with pytest.raises(ConfigError):
        _common.set_device_pixel_ratio(0)


def test_the_explorer_3d_panel_is_built_once_and_follows_the_slider_in_the_browser(ep, world):
    """Off by default; on, the page is made once and names the slider it follows (a CSS class the slider
    carries); moving the slider leaves the page as it is (the browser switches the step's visibility)."""
    x = StepExplorer(ep, world)
    assert x.scene_html not in x.children and x.scene_html.value == ""
    x = StepExplorer(ep, world, show_3d=True)
    assert x.scene_html in x.children and 'iframe srcdoc="' in x.scene_html.value
    (cls,) = [c for c in x.slider._dom_classes if c.startswith("lana-step-")]
    page = x.scene3d.html()
    assert f'follow = ".{cls}"' in page and f"var n = {len(ep.steps)}, shown = 0" in page
    before = x.scene_html.value
    x.slider.value = 2
    assert x.scene_html.value == before and x.t == 2 and "step 2" in x.step_html.value


# ------------------------------------------------------------------ a step change: cached, reused, shown at once
def _pixels(data):
    import io

    import numpy as np
    from PIL import Image

    return np.asarray(Image.open(io.BytesIO(bytes(data))).convert("RGB"))


def test_every_panel_of_a_step_is_the_image_a_new_figure_gives_whatever_steps_came_before(ep, world, explainer):
    """The explorer's panels (figures built once and drawn again per step, images cached per step) against
    each panel drawn anew for the step shown, pixel for pixel, after other steps and on revisits (from the
    cache): no panel can show a stale step; the HTML panels say the same step."""
    import numpy as np

    from lana_explain.viz.matrices import draw_attention
    from lana_explain.viz.step import draw_candidates, draw_instruction, draw_report
    from lana_explain.viz.topdown import EpisodeMapFrames
    from lana_explain.widgets._common import png, render_dpi, tags_html

    x = StepExplorer(ep, world, explainer)
    last = len(ep.steps) - 1
    maps = EpisodeMapFrames(ep, x.graph, x.scene, failures=True, dpi=render_dpi())
    for t in (last, 1, 0, last, 2, 1):                 # steps drawn after others, then revisits
        x.slider.value = t
        s = ep.steps[t]
        view = s.attention["instruction"]
        fresh = {"candidates_image": draw_candidates(s), "instruction_image": draw_instruction(ep, t, "attention"),
                 "detail_image": draw_attention(view, rows=list(x._rows(view)))}
        if s.report is not None:
            fresh["report_image"] = draw_report(s.report)
            assert shows_report(s.report, x.report_html.value)
        for name, fig in fresh.items():
            assert np.array_equal(_pixels(getattr(x, name).value), _pixels(png(fig))), (t, name)
        shown = _pixels(x.map_image.value).astype(int)  # the map's frames: up to antialiasing (test_viz), and
        off = [(np.abs(shown - _pixels(maps.png(u))).max(axis=2) > 40).mean() for u in range(last + 1)]
        assert off[t] < 0.005 and off[t] == min(off) and sorted(off)[1] > off[t], (t, off)   # nearest step t's
        assert f"<b>step {t}</b> at <code>{s.viewpoint}</code>" in x.step_html.value
        assert x.tags_html.value == tags_html(ep.failure_tags, t) and not x.errors.value
    solves = {name: f.solves for (name, _), f in x._panels.items()}
    assert solves["attention"] == len({0, last, 1, 2}), solves
    assert all(solves[p] <= 2 for p in ("candidates", "instruction", "report")), solves
    # (the attention map's rows change by step: solved at each step drawn; the others' layouts are reused)


def test_figure_frames_solve_the_layout_again_when_what_it_reads_changes(explained):
    import numpy as np

    from lana_explain.viz.frames import FigureFrames
    from lana_explain.viz.step import draw_report, report_figure
    from lana_explain.widgets._common import png, render_dpi

    r = next(s.report for s in explained.steps if s.report is not None)
    frames = FigureFrames(report_figure, render_dpi())
    titles = ("short", "a title\nof three\nlines", "short", "another short one")
    for title in titles:
        got = frames.png(lambda fig: draw_report(r, ax=fig.axes[0], title=title))
        assert np.array_equal(_pixels(got), _pixels(png(draw_report(r, title=title)))), title
        assert frames.fig.axes[0].get_title(loc="left") == title
    assert frames.solves == 3                           # the last title changes nothing the layout reads


def test_a_step_change_draws_every_panel_before_it_shows_any(ep, world, explainer, monkeypatch):
    """One swap: at a slider change every image is drawn first, then every panel changes (so a front end
    never shows the map of one step beside the candidates of another)."""
    from lana_explain.widgets import _common

    x = StepExplorer(ep, world, explainer)
    events = []
    real = _common.PngCache.image

    def image(cache, key, make):
        events.append(("drawn", key[0]))
        return real(cache, key, make)

    monkeypatch.setattr(_common.PngCache, "image", image)
    names = ("map_image", "candidates_image", "instruction_image", "report_image", "detail_image", "step_html",
             "report_html", "tags_html")
    for name in names:
        getattr(x, name).observe(lambda _, name=name: events.append(("shown", name)), names="value")
    for t in (2, 1):
        events.clear()
        x.slider.value = t
        kinds = [k for k, _ in events]
        assert kinds == sorted(kinds)                   # "drawn" < "shown": every draw comes first
        assert {w for k, w in events if k == "drawn"} == {"map", "candidates", "instruction", "report", "attention"}
        assert {w for k, w in events if k == "shown"} >= set(names) - {"tags_html"}   # the same tags at 1 and 2


def test_compare_widget_columns_are_the_images_a_new_figure_gives(diverging, world):
    import numpy as np

    from lana_explain.viz.step import draw_candidates
    from lana_explain.widgets._common import png

    w = CompareWidget(diverging, world)
    eps = list(diverging.episodes.values())
    for t in (w.slider.max, 1, 0, w.slider.max):
        w.slider.value = t
        for k, e in enumerate(eps):
            te = min(t, len(e.steps) - 1)
            fresh = png(draw_candidates(e.steps[te]))
            assert np.array_equal(_pixels(w.candidate_images[k].value), _pixels(fresh)), (t, k)
            assert f"<b>step {te}</b>" in w.step_htmls[k].value
            frame = _pixels(w._map_frames(k).png(te)).astype(int)
            assert (np.abs(_pixels(w.maps[k].value) - frame).max(axis=2) > 40).mean() < 0.005, (t, k)
