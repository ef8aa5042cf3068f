"""viz: figures drawn from an ExplainedEpisode (map, step panel, strip, attention, attribution, charts,
mt vs st), deterministic export, and the standalone meshcat 3D page."""
from __future__ import annotations

import math
import re
from dataclasses import replace

import matplotlib.colors as mcolors
import numpy as np
import pytest

from lana_explain.errors import ConfigError, DataError
from lana_explain.explain.episode import AgentInfo
from lana_explain.explain.failures import tag_trajectory
from lana_explain.explain.reports import segment_starts
from lana_explain import viz
from lana_explain.viz.strip import detokenize
from lana_explain.viz.style import ROLE, new_figure


@pytest.fixture(scope="module")
def world():
    from lana_explain.world import load_world

    return load_world("toy")


@pytest.fixture(scope="module")
def explained(world):
    from lana_explain.agent import load_agent
    from lana_explain.explain import Explainer

    ep = world.episodes("val_unseen")[0]
    return Explainer(load_agent("mt"), world, attributions=("integrated_gradients",), full_attention=True).run(ep)


@pytest.fixture(scope="module")
def graph(world, explained):
    return world.graph(explained.episode.scan)


@pytest.fixture(scope="module")
def scene(world, explained):
    return world.scene(explained.episode.scan)


@pytest.fixture(scope="module")
def wrong_turn(explained, graph):
    """The explained episode with a constructed trajectory: on the route to p_1, then at step 1 the move that
    costs the most progress (over a metre: a wrong turn)."""
    from lana_explain.explain.failures import move_costs

    ref = explained.episode.path
    off = max((v for v in graph.neighbors(ref[1]) if v not in ref),
              key=lambda v: move_costs([ref[1], v], ref[-1], graph)[0])
    assert move_costs([ref[1], off], ref[-1], graph)[0] > 1.0
    traj = [ref[0], ref[1], off]
    tags = tag_trajectory(traj, ref, graph, stopped=True)
    return replace(explained, trajectory=[[v, 0.0, 0.0] for v in traj], failure_tags=tags, stopped=True,
                   steps=explained.steps[:3], agent=AgentInfo(name="constructed", recipe="-"),
                   metrics={**explained.metrics, "success": 0.0})


def _gids(fig, prefix):
    return [a for ax in fig.axes for a in ax.get_children() if (a.get_gid() or "").startswith(prefix)]


def _xy(graph, vp):
    return np.asarray(graph.position(vp)[:2], float)


# ------------------------------------------------------------------ map
def test_map_has_one_line_per_move_step_numbers_and_the_heading(explained, graph, scene):
    t = 2
    fig = viz.draw_episode_map(explained, graph, scene, t)
    moves = {a.get_gid(): a for a in _gids(fig, "agent0-move-")}
    assert set(moves) == {f"agent0-move-{i}" for i in range(len(explained.path) - 1)}
    for i, line in moves.items():
        k = int(i.rsplit("-", 1)[1])
        xs, ys = line.get_data()
        np.testing.assert_allclose([xs[0], ys[0]], _xy(graph, explained.path[k]))
        np.testing.assert_allclose([xs[1], ys[1]], _xy(graph, explained.path[k + 1]))
        assert line.get_linestyle() == ("--" if k >= t else "-")          # after step t: still to come
    assert len({a.get_gid() for a in _gids(fig, "reference-move-")}) == len(explained.episode.path) - 1
    labels = {s for a in _gids(fig, "step-label") for s in a.get_text().split(",")}
    assert labels == {str(i) for i in range(len(explained.path))}
    (cur,) = _gids(fig, "current")
    np.testing.assert_allclose(cur.get_offsets()[0], _xy(graph, explained.steps[t].viewpoint))
    (end,) = _gids(fig, "stop" if explained.stopped else "timeout")     # where it chose STOP or ran out
    np.testing.assert_allclose(end.get_offsets()[0], _xy(graph, explained.path[-1]))
    assert not _gids(fig, "timeout" if explained.stopped else "stop")
    with pytest.raises(DataError, match="no step 99"):
        viz.draw_episode_map(explained, graph, scene, 99)


def test_map_marks_the_wrong_turn_of_a_constructed_episode(wrong_turn, graph, scene):
    (tag,) = wrong_turn.tags("wrong_turn")
    assert tag.steps == [1]
    fig = viz.draw_episode_map(wrong_turn, graph, scene)
    (mark,) = _gids(fig, "failure-wrong_turn")
    np.testing.assert_allclose(mark.get_offsets()[0], _xy(graph, wrong_turn.path[1]))
    (stop,) = _gids(fig, "stop")                       # this one chose STOP
    np.testing.assert_allclose(stop.get_offsets()[0], _xy(graph, wrong_turn.path[-1]))
    assert "wrong turn (step 1)" in [t.get_text() for ax in fig.axes for t in ax.get_legend().get_texts()]
    strip = viz.draw_step_strip(wrong_turn)
    (x,) = _gids(strip, "failure-wrong_turn")
    assert x.get_offsets()[0][0] == 1


def test_map_of_a_scan_without_geometry_is_the_graph_alone(explained, graph):
    fig = viz.draw_episode_map(explained, graph, None, ax=new_figure().add_subplot())
    (ax,) = fig.axes
    assert not ax.patches                                    # no rooms
    points = sum(len(c.get_offsets()) for c in ax.collections if c.get_gid() is None and len(c.get_offsets()) > 2)
    assert points == len(graph.viewpoints)


# ------------------------------------------------------------------ step panel
def test_candidate_bars_equal_the_probabilities(explained):
    step = explained.steps[1]
    fig = viz.draw_candidates(step)
    bars = sorted(_gids(fig, "candidate-"), key=lambda b: int(b.get_gid().split("-")[1]))
    assert len(bars) == len(step.candidates)
    for b, c in zip(bars, step.candidates):
        assert b.get_height() == pytest.approx(c.prob)
        assert b.get_x() + b.get_width() / 2 == pytest.approx(c.rel_heading)
    chosen = bars[step.chosen].get_facecolor()
    assert mcolors.to_hex(chosen) == ROLE["chosen"].lower()
    assert f"STOP {step.stop_prob:.2f}" in [t.get_text() for t in fig.axes[0].texts]
    with pytest.raises(ConfigError, match="polar"):
        viz.draw_candidates(step, ax=new_figure().add_subplot())


def test_instruction_words_are_shaded_by_the_chosen_scores(explained):
    t = 1
    step = explained.steps[t]
    words = explained.episode.words
    fig = viz.draw_instruction(explained, t, "integrated_gradients:words")
    texts = sorted(_gids(fig, "word-"), key=lambda x: int(x.get_gid().split("-")[1]))
    assert [x.get_text() for x in texts] == words
    scores = step.attributions["integrated_gradients:words"].scores
    top = int(np.argmax(np.abs(scores)))
    full = ROLE["positive"] if scores[top] > 0 else ROLE["negative"]
    assert mcolors.to_hex(texts[top].get_bbox_patch().get_facecolor()) == full.lower()
    att = viz.word_scores(step, "attention", len(words))
    assert att.sum() == pytest.approx(1.0, abs=1e-5)
    np.testing.assert_allclose(viz.word_scores(step, "attention:0:1", len(words)),
                               step.attention["instruction"].array[0, 1, 36 + step.chosen, : len(words)], rtol=1e-6)
    with pytest.raises(DataError, match="available: integrated_gradients:words, attention"):
        viz.word_scores(step, "saliency:words", len(words))


def test_step_panel_composes_map_candidates_instruction_and_report(explained, graph, scene):
    bare = replace(explained, steps=[replace(s, attention={}, attributions={}, report=None) for s in explained.steps])
    fig = viz.draw_step_panel(bare, 0)                      # nothing recorded: unshaded words, "no report"
    assert "shade: none recorded" in fig.axes[1].get_title(loc="left")
    assert all(mcolors.to_hex(x.get_bbox_patch().get_facecolor()) == "#ffffff" for x in _gids(fig, "word-"))
    assert "(no report at this step)" in [x.get_text() for x in fig.axes[2].texts]
    fig = viz.draw_step_panel(explained, 2, graph=graph, scene=scene)
    assert len(_gids(fig, "candidate-")) == len(explained.steps[2].candidates)
    assert [x.get_text() for x in sorted(_gids(fig, "report-word-"), key=lambda x: int(x.get_gid().split("-")[2]))] \
        == explained.steps[2].report.words
    assert _gids(fig, "current")


# ------------------------------------------------------------------ strip
def test_step_strip_has_one_box_per_segment_with_its_report(world, explained):
    from lana_explain.agent import load_agent
    from lana_explain.explain import Explainer

    ep = world.episode("val_unseen", explained.instr_id)
    seg = Explainer(load_agent("mt"), world, report_mode="segment", segment_every=2).run(ep)
    ends: dict[int, int] = {}
    for s in seg.steps:                      # a segment's report grows step by step: [a, a], [a, a+1], ...
        a, b = s.report.steps
        ends[a] = max(ends.get(a, b), b)
    spans = sorted(ends.items())
    assert len(spans) >= 2
    fig = viz.draw_step_strip(seg)
    boxes = sorted(_gids(fig, "segment-"), key=lambda x: int(x.get_gid().split("-")[1]))
    assert len(boxes) == len(spans)
    for box, (a, b) in zip(boxes, spans):
        text, counts = box.get_text().rsplit("\n", 1)        # the report, then its claims by verdict
        assert " ".join(text.split()) == detokenize(seg.steps[b].report.words)
        v = [c.verdict for c in seg.steps[b].report.claims]
        assert counts == f"✓ {v.count('true')}  ✗ {v.count('false')}  ? {v.count('unverifiable')}"
    assert len(_gids(fig, "step-")) == len(seg.steps)
    # cumulative reports: segments by the Explainer's rule, the first box is the whole first report
    regions = [explained.episode.regions.get(v) for v in explained.path]
    n_groups = len(set(segment_starts(regions, len(explained.steps), 3)))
    cum = viz.report_segments(explained, every=3)
    assert len(cum) == n_groups and cum[0].text == detokenize(explained.steps[cum[0].last].report.words)
    assert len(_gids(viz.draw_step_strip(explained), "segment-")) == n_groups


# ------------------------------------------------------------------ matrices
def test_attention_matrix_has_labels_and_the_selected_layer_head(explained):
    view = explained.steps[1].attention["instruction"]
    fig = viz.draw_attention(view, max_labels=200)
    ax = fig.axes[0]
    np.testing.assert_allclose(ax.images[0].get_array(), view.array.mean(axis=(0, 1)), rtol=1e-6)
    assert [t.get_text() for t in ax.get_xticklabels()] == view.labels["word"]
    assert [t.get_text() for t in ax.get_yticklabels()] == view.labels["token"]
    fig = viz.draw_attention(view, layer=1, head=0, rows=[36, 37])
    np.testing.assert_allclose(fig.axes[0].images[0].get_array(), view.array[1, 0, 36:38], rtol=1e-6)
    with pytest.raises(ConfigError, match="layer must be 'mean' or 0..1"):
        viz.draw_attention(view, layer=5)
    from lana_explain.explain.attention import compact_view

    small = compact_view(view)                       # what a default explanation keeps: the head mean
    np.testing.assert_allclose(viz.draw_attention(small).axes[0].images[0].get_array(), view.array.mean(axis=(0, 1)),
                               atol=2e-3)
    with pytest.raises(ConfigError, match="keeps only the mean over heads"):
        viz.draw_attention(small, layer=1, head=0)
    r = explained.steps[2].report
    fig = viz.draw_report_attention(r)
    assert [t.get_text() for t in fig.axes[0].get_xticklabels()] == [f"step {j}" for j in range(r.route_attention.shape[1])]


def test_attribution_bars_equal_the_scores(explained):
    a = explained.steps[0].attributions["integrated_gradients:words"]
    fig = viz.draw_attribution(a)
    bars = sorted(_gids(fig, "feature-"), key=lambda b: int(b.get_gid().split("-")[1]))
    np.testing.assert_allclose([b.get_height() for b in bars], a.scores, rtol=1e-6)
    top = viz.draw_attribution(a, top=3)
    assert {int(b.get_gid().split("-")[1]) for b in _gids(top, "feature-")} == set(np.argsort(-np.abs(a.scores))[:3])


# ------------------------------------------------------------------ charts
def test_faithfulness_and_failure_charts_show_the_table_values():
    table = {"attention": {"aopc": 0.1, "aligned_mass": 0.4, "pointing_game": 0.3, "steps": 8},
             "integrated_gradients": {"aopc": 0.3, "aligned_mass": 0.5, "pointing_game": None, "steps": 8}}
    fig = viz.draw_faithfulness(table)
    got = {b.get_gid(): b.get_height() for b in _gids(fig, "faith-")}
    assert got == {"faith-aopc-attention": 0.1, "faith-aligned_mass-attention": 0.4,
                   "faith-pointing_game-attention": 0.3, "faith-aopc-integrated_gradients": 0.3,
                   "faith-aligned_mass-integrated_gradients": 0.5}
    assert "n/a: integrated_gradients pointing_game" in fig.axes[0].get_title(loc="left")
    summary = {"agents": {"LANA_mt": {"episodes": 4, "failure_modes": {"success": 3, "loop": 1}},
                          "LANA_st": {"episodes": 4, "failure_modes": {"success": 1, "wrong_turn": 2}}}}
    fig = viz.draw_failure_histogram(summary)
    got = {b.get_gid(): b.get_height() for b in _gids(fig, "tag-")}
    assert got["tag-success-LANA_mt"] == 0.75 and got["tag-wrong_turn-LANA_st"] == 0.5
    assert got["tag-loop-LANA_st"] == 0 and "tag-timeout-LANA_mt" not in got     # kinds nobody has are left out
    counts = viz.draw_failure_histogram({"success": 2, "loop": 1})
    assert {b.get_gid(): b.get_height() for b in _gids(counts, "tag-")} == {"tag-success-agent": 2, "tag-loop-agent": 1}
    fig = viz.draw_deletion_curves({"random": np.array([[0.9, 0.8, 0.7], [0.7, 0.6, 0.5]])})
    np.testing.assert_allclose(_gids(fig, "deletion-random")[0].get_ydata(), [0.8, 0.7, 0.6])
    with pytest.raises(DataError):
        viz.draw_failure_histogram({})


def test_comparison_marks_the_divergence_and_shows_both_reports(explained, wrong_turn, graph, scene):
    fig = viz.draw_comparison([explained, wrong_turn], graph, scene)
    (ring,) = _gids(fig, "divergence")
    a, b = explained.path, wrong_turn.path          # the ring sits on the last viewpoint both share
    shared = next((i for i, (x, y) in enumerate(zip(a, b)) if x != y), min(len(a), len(b)))
    np.testing.assert_allclose(ring.get_offsets()[0], _xy(graph, a[shared - 1]))
    assert len({a.get_gid() for a in _gids(fig, "agent1-move-")}) == 2
    texts = {a.get_gid(): a.get_text() for a in _gids(fig, "report-")}
    assert set(texts) == {"report-LANA_mt", "report-constructed"}
    final = detokenize(explained.final_report.words)
    assert final.split()[-1] in " ".join(texts["report-LANA_mt"].split())
    with pytest.raises(ConfigError, match="different instructions"):
        viz.draw_comparison([explained, replace(explained, episode=replace(explained.episode, instr_id="x_0"))], graph)


def test_every_figure_draws_into_a_given_ax(explained, graph, scene):
    fig = new_figure(6, 3)
    ax = fig.add_subplot(1, 2, 1)
    assert viz.draw_episode_map(explained, graph, scene, 1, ax=ax) is fig
    assert viz.draw_attention(explained.steps[0].attention["views"], ax=fig.add_subplot(1, 2, 2)) is fig
    for draw in (lambda a: viz.draw_instruction(explained, 0, "attention", a),
                 lambda a: viz.draw_report(explained.steps[0].report, a),
                 lambda a: viz.draw_step_strip(explained, a),
                 lambda a: viz.draw_attribution(explained.steps[0].attributions["integrated_gradients:words"], a)):
        f = new_figure()
        assert draw(f.add_subplot()) is f


# ------------------------------------------------------------------ export
def test_saved_files_are_byte_identical_for_the_same_episode(explained, graph, scene, tmp_path):
    for fmt in ("svg", "pdf", "png"):
        a = viz.save_figure(viz.draw_step_panel(explained, 1, graph=graph, scene=scene), tmp_path / f"a.{fmt}")
        b = viz.save_figure(viz.draw_step_panel(explained, 1, graph=graph, scene=scene), tmp_path / f"b.{fmt}")
        assert a.read_bytes() == b.read_bytes(), fmt
    from lana_explain.explain import ExplainedEpisode

    again = ExplainedEpisode.from_json(explained.to_json())                 # a saved explanation draws the same
    c = viz.save_figure(viz.draw_step_panel(again, 1, graph=graph, scene=scene), tmp_path / "c.svg")
    assert c.read_bytes() == (tmp_path / "a.svg").read_bytes()
    svg = (tmp_path / "a.svg").read_text()
    assert "<dc:date>" not in svg and explained.episode.words[0] in svg      # text kept as text
    assert b"CreationDate" not in (tmp_path / "a.pdf").read_bytes()
    assert not list(tmp_path.glob(".*.tmp"))
    with pytest.raises(ConfigError, match=".png, .pdf or .svg"):
        viz.save_figure(viz.draw_candidates(explained.steps[0]), tmp_path / "x.jpg")


def test_3d_scene_is_one_self_contained_page_with_the_house(explained, graph, scene, tmp_path):
    from lana_explain.viz.scene3d import external_scripts

    s = viz.scene3d(graph, scene, explained, t=1)
    path = s.save(tmp_path / "scene.html")
    page = path.read_text()
    assert external_scripts(page) == [] and "MeshCat.Viewer" in page
    assert not re.search(r"""(src|href)\s*=\s*["']?https?://""", page)
    rec = s.recorder
    assert rec.count("house/floor") == 2 * len(scene.rooms)                   # a translucent box and a floor slab
    assert rec.count("house/doors") == len(scene.doors) and rec.count("house/objects") == len(scene.objects)
    assert rec.count("graph/viewpoints") == len(graph.viewpoints)
    moves = lambda p: sum(a != b for a, b in zip(p, p[1:]))                # noqa: E731  (one tube segment each)
    assert rec.count("paths/reference") == moves(explained.episode.path) and rec.count("paths/goal") == 1
    assert rec.count("paths/agent0") == moves(explained.path) and rec.count("steps") == 2 * len(explained.steps)   # body, heading
    assert rec.count("labels/rooms") == len(scene.rooms)                     # each room's name above it
    assert 'id="lana-legend"' in page and "reference path" in page and f"{explained.agent.name}&#x27;s trajectory" in page
    assert page.count("viewer.handle_command_bytearray(new Uint8Array(b))") == sum(
        (n["object"] is not None) + len(n["properties"]) + (n["transform"] is not None) for n in rec.nodes.values())
    import base64

    import umsgpack

    cmds = [umsgpack.unpackb(base64.b64decode(b)) for b in re.findall(r'base64,([A-Za-z0-9+/=]+)"', page)]
    objects = {c["path"]: c["object"] for c in cmds if c["type"] == "set_object"}
    assert len(objects) == rec.count()
    room = scene.rooms[0]
    box = objects[f"/meshcat/house/floor{room.floor}/rooms/{room.id}"]
    assert box["geometries"][0]["type"] == "BoxGeometry" and box["materials"][0]["transparent"] is True
    assert box["geometries"][0]["width"] == pytest.approx(room.x1 - room.x0)
    label = objects[next(p for p in objects if p.startswith("/meshcat/labels/rooms/"))]
    assert label["geometries"][0]["type"] == "PlaneGeometry"        # one face up: the name is never mirrored
    placed = {c["path"]: c["matrix"] for c in cmds if c["type"] == "set_transform"}
    # the camera looks at the middle of the box around the reference path and the trajectory
    route = np.array([graph.position(v) for v in explained.path + explained.episode.path], float)
    np.testing.assert_allclose(placed["/Cameras/default"][12:15], (route.min(0) + route.max(0)) / 2, rtol=1e-6)
    np.testing.assert_allclose(placed["/meshcat/steps/1/body"][12:15], graph.position(explained.steps[1].viewpoint), rtol=1e-6)
    assert viz.scene3d(graph, scene, explained, t=1).html() == page          # deterministic ids
    bare = viz.scene3d(graph)                                                 # a scan with no geometry: the graph
    assert bare.recorder.count("house") == 0 and bare.recorder.count("graph/viewpoints") == len(graph.viewpoints)
    seg = np.array(placed["/meshcat/paths/agent0/segment0"]).reshape(4, 4).T   # column-major: the tube's pose
    a, b = (np.asarray(graph.position(v), float) for v in explained.path[:2])
    np.testing.assert_allclose(seg[:3, 3], (a + b) / 2 + [0, 0, 0.12], atol=1e-6)   # centred on the first move
    np.testing.assert_allclose(seg[:3, 1], (b - a) / np.linalg.norm(b - a), atol=1e-6)   # its axis along it
    assert 'iframe srcdoc="' in s._repr_html_()


def test_room_names_fit_their_rooms_and_do_not_overlap(world):
    """Narrow rooms (closets, laundry rooms) get their names wrapped or in smaller type, not spilled over."""
    from matplotlib.figure import Figure

    from lana_explain.viz.topdown import _ROOM_WIDTH

    scan = world.split_scans("val_unseen")[0]
    a = Figure(figsize=(3.5, 3.5)).add_subplot()       # a panel's size: unfitted, 6 names overflow, 3 overlap
    viz.draw_topdown(world.graph(scan), world.scene(scan), floor=0, ax=a)
    names = [t for t in a.texts if t.get_gid() == "room-label"]
    assert len(names) >= 8
    per_metre = abs(a.transData.transform((1.0, 0.0))[0] - a.transData.transform((0.0, 0.0))[0])
    boxes = []
    for t in names:
        box = t.get_window_extent()
        assert box.width <= 0.92 * _ROOM_WIDTH[t] * per_metre + 0.5 or t.get_fontsize() == 4.0, t.get_text()
        boxes.append(box)
    assert any("\n" in t.get_text() for t in names)
    for i, b in enumerate(boxes):
        assert not any(b.overlaps(c) for c in boxes[i + 1:]), names[i].get_text()


def test_paired_chart_draws_each_interval_where_it_is():
    st = {"episodes": 200, "paths": 70, "scans": 10, "caveats": ["only 2 scans"],
          "mcnemar": {"a_only": 30, "b_only": 14, "p_value": 0.023},
          "metrics": {"success_rate": {"diff": 0.08, "ci": [0.02, 0.15]},
                      "nav_error": {"diff": -0.6, "ci": [-1.1, -0.05]}}}
    fig = viz.draw_paired("LANA_mt vs LANA_st", st)
    (sr,) = _gids(fig, "paired-success_rate")
    (ne,) = _gids(fig, "paired-nav_error")
    assert [float(x) for x in sr.get_data()[0]] == [pytest.approx(8.0)]
    assert [float(x) for x in ne.get_data()[0]] == [pytest.approx(-0.6)]
    ax = fig.axes[0]
    assert "p = 0.023" in ax.get_title() and "only 2 scans" in ax.get_title()
    texts = [t.get_text() for t in ax.texts]
    assert "+8.0 [+2.0, +15.0]" in texts and "-0.6 [-1.1, -0.1]" in texts


def test_map_frames_look_as_the_map_drawn_for_each_step(explained, graph, scene):
    """The explorer's map (EpisodeMapFrames: laid out once, the routes and marks drawn over a cached house)
    against draw_episode_map drawn anew for the same step, pixel by pixel."""
    import io

    from PIL import Image

    from lana_explain.viz.topdown import EpisodeMapFrames
    from lana_explain.widgets._common import png

    frames = EpisodeMapFrames(explained, graph, scene)
    pixels = lambda b: np.asarray(Image.open(io.BytesIO(b)).convert("RGB")).astype(int)  # noqa: E731
    order = list(range(len(explained.steps)))[::-1] + [0]
    seen = {}
    moves = lambda fig: {a.get_gid(): (a.get_linestyle(), a.get_alpha()) for ax in fig.axes  # noqa: E731
                         for a in ax.get_lines() if (a.get_gid() or "").startswith("agent0-move-")}
    for t in order:
        frame = frames.png(t)
        fresh = viz.draw_episode_map(explained, graph, scene, t)
        assert moves(frames.fig) == moves(fresh) and len(moves(fresh)) == len(explained.path) - 1   # dashed from t on
        got, want = pixels(frame), pixels(png(fresh, dpi=frames.dpi))
        assert got.shape == want.shape
        off = (np.abs(got - want).max(axis=2) > 40).mean()
        assert off < 0.005, (t, off)                       # the same picture up to antialiasing at edges
        seen[t] = got
    assert not np.array_equal(seen[0], seen[len(explained.steps) - 1])   # the step shows
    with pytest.raises(DataError, match="no step 99"):
        frames.png(99)
    # the CompareWidget's frames: no step numbers, its own title
    plain = EpisodeMapFrames(explained, graph, scene, failures=False, step_numbers=False, title=lambda t: f"A, step {t}")
    for t in (len(explained.steps) - 1, 1):
        fresh = viz.draw_episode_map(explained, graph, scene, t, failures=False, step_numbers=False, title=f"A, step {t}")
        got, want = pixels(plain.png(t)), pixels(png(fresh, dpi=plain.dpi))
        assert got.shape == want.shape and (np.abs(got - want).max(axis=2) > 40).mean() < 0.005, t
        assert plain.fig.axes[0].get_title() == f"A, step {t}"


# ------------------------------------------------------------------ map labels and loops
@pytest.fixture(scope="module")
def looping(explained, graph):
    """The explained episode with a constructed timed-out trajectory that goes p_1 -> p_2 -> p_1 three times
    over (five crossings of one edge, both ways)."""
    ref = explained.episode.path
    assert len(ref) >= 3 and ref[2] in graph.neighbors(ref[1])
    traj = [ref[0], ref[1], ref[2], ref[1], ref[2], ref[1], ref[2]]
    last = len(explained.steps) - 1
    steps = [replace(explained.steps[min(i, last)], viewpoint=v) for i, v in enumerate(traj)]
    return replace(explained, trajectory=[[v, 0.0, 0.0] for v in traj], steps=steps, stopped=False,
                   failure_tags=tag_trajectory(traj, ref, graph, stopped=False),
                   agent=AgentInfo(name="constructed", recipe="-"))


def _drawn(fig):
    from matplotlib.backends.backend_agg import FigureCanvasAgg

    canvas = FigureCanvasAgg(fig)
    canvas.draw()
    return canvas.get_renderer()


def test_map_labels_do_not_overlap_in_a_crowded_house(world, looping, graph, scene):
    """Room names, object names and step numbers of a drawn map: no two boxes overlap (as the renderer
    measures them after the figure is drawn), on a house with 14 more objects packed into 1.2 m, and
    the labels are shown, not dropped: every step number, and most object names."""
    from lana_explain.viz.topdown import floor_of
    from lana_explain.world.scene import FLOOR_HEIGHT, SceneObject

    room = next(r for r in scene.rooms if r.x1 - r.x0 > 3 and r.y1 - r.y0 > 3)
    cx, cy = (room.x0 + room.x1) / 2, (room.y0 + room.y1) / 2
    extra = [SceneObject(f"crowd{i}", kind, room.id, (cx + 0.3 * (i % 4), cy + 0.3 * (i // 4), room.floor * FLOOR_HEIGHT))
             for i, kind in enumerate(["lamp", "chair", "table", "plant", "vase", "sofa", "rug", "clock", "mirror",
                                       "shelf", "books", "bench", "stool", "radio"])]
    crowded = replace(scene, objects=list(scene.objects) + extra)
    for fig in (viz.draw_topdown(graph, crowded, floor=room.floor, trajectory=looping.path),
                viz.draw_episode_map(looping, graph, crowded, 3, label_objects=True)):
        renderer = _drawn(fig)
        texts = [t for ax in fig.axes for t in ax.texts if t.get_visible() and t.get_text()
                 and t.get_gid() in ("room-label", "object-label", "step-label")]
        boxes = [t.get_window_extent(renderer) for t in texts]
        clashes = [(texts[i].get_text(), texts[j].get_text()) for i in range(len(boxes))
                   for j in range(i + 1, len(boxes)) if boxes[i].overlaps(boxes[j])]
        assert not clashes, clashes
        names = [t for ax in fig.axes for t in ax.texts if t.get_gid() == "object-label"]
        assert len(names) >= len([o for o in crowded.objects if floor_of(o.position[2]) == room.floor]) > 40
        assert sum(t.get_visible() for t in names) >= 0.75 * len(names)
    steps = [t.get_text() for ax in fig.axes for t in ax.texts if t.get_gid() == "step-label" and t.get_visible()]
    assert sorted(steps) == sorted(["0", "1,3,5", "2,4,6"])          # every step numbered, revisits together


def test_map_draws_the_laps_of_a_loop_side_by_side(looping, graph, scene):
    """Five crossings of one edge: five lines, none on top of another (their centre lines, across the
    edge, further apart than their half widths added, in pixels as drawn)."""
    fig = viz.draw_episode_map(looping, graph, scene)
    _drawn(fig)
    ax = fig.axes[0]
    lines = {int(a.get_gid().rsplit("-", 1)[1]): a for a in _gids(fig, "agent0-move-")}
    assert sorted(lines) == list(range(6))
    p, q = (ax.transData.transform(_xy(graph, v)) for v in looping.episode.path[1:3])
    normal = np.array([-(q - p)[1], (q - p)[0]]) / np.linalg.norm(q - p)
    across, half = [], []
    for k in range(1, 6):                                            # moves 1..5: p_1 <-> p_2
        xy = ax.transData.transform(np.column_stack(lines[k].get_data()))
        np.testing.assert_allclose((xy[1] - xy[0]) @ normal, 0.0, atol=1e-6)   # parallel to the edge
        across.append(float((xy.mean(0) - (p + q) / 2) @ normal))
        half.append(lines[k].get_linewidth() * fig.dpi / 72 / 2)
    order = np.argsort(across)
    gaps = np.diff(np.array(across)[order])
    need = np.array(half)[order][:-1] + np.array(half)[order][1:]
    assert np.all(gaps > need + 0.5), (gaps, need)
    assert lines[1].get_linewidth() > lines[3].get_linewidth()      # the first lap drawn widest
    assert looping.tags("loop")                                      # the constructed episode is a loop


def test_3d_scene_draws_every_step_once_and_shows_step_t(explained, graph, scene):
    """The 3D page holds one group per step (the agent and its heading there); the group of step t is the
    only one visible (meshcat's `visible` property), and the page's script switches that property."""
    import umsgpack

    for t in (0, 2):
        s = viz.scene3d(graph, scene, explained, t=t)
        visible = {}
        for k, step in enumerate(explained.steps):
            (prop,) = [umsgpack.unpackb(b) for b in s.recorder.nodes[f"/meshcat/steps/{k}"]["properties"]]
            assert prop["property"] == "visible"
            visible[k] = prop["value"]
            body = umsgpack.unpackb(s.recorder.nodes[f"/meshcat/steps/{k}/body"]["transform"])["matrix"]
            np.testing.assert_allclose(body[12:15], graph.position(step.viewpoint), rtol=1e-6)
        assert [k for k, v in visible.items() if v] == [t]
        page = s.html()
        assert f"var n = {len(explained.steps)}, shown = {t}, follow = null;" in page
        assert f'the agent at step <em id="lana-step" style="font-style:normal">{t}</em>' in page
        assert 'path: "/meshcat/steps/" + t, property: "visible", value: true' in page
    assert viz.scene3d(graph, scene, explained).step == len(explained.steps) - 1     # default: the last step


def test_candidate_labels_keep_clear_of_each_other_and_of_stop(explained):
    """Two candidates 6 degrees apart with near-equal probabilities, a third behind near the STOP label:
    the rendered labels (and STOP's, and the radius ticks') overlap nowhere."""
    import dataclasses

    step = explained.steps[0]
    c0 = step.candidates[0]
    cands = [dataclasses.replace(c0, viewpoint="vA", rel_heading=0.0, prob=0.41),
             dataclasses.replace(c0, viewpoint="vB", rel_heading=math.radians(-6), prob=0.40),
             dataclasses.replace(c0, viewpoint="vC", rel_heading=math.pi, prob=0.12)]
    crowded = dataclasses.replace(step, candidates=cands, chosen=0, stop_prob=0.07)
    fig = viz.draw_candidates(crowded)
    from matplotlib.backends.backend_agg import FigureCanvasAgg

    canvas = FigureCanvasAgg(fig)
    canvas.draw()
    r = canvas.get_renderer()
    ax = fig.axes[0]
    boxes = [t.get_window_extent(r) for t in ax.texts]
    boxes += [t.get_window_extent(r) for t in ax.get_yticklabels() if t.get_text()]
    names = [t.get_text().split("\n")[0] for t in ax.texts] + [t.get_text() for t in ax.get_yticklabels() if t.get_text()]
    assert {"vA", "vB", "vC"} <= set(names) and any(n.startswith("STOP") for n in names)
    for i in range(len(boxes)):
        for j in range(i + 1, len(boxes)):
            assert not boxes[i].overlaps(boxes[j]), (names[i], names[j])


def test_the_step_panels_texts_stay_inside_the_figure(explained, graph, scene):
    """Every title and the verdict legend of the step panel (map, candidates, instruction, report) end inside
    the figure once it is laid out: the report's title is wrapped to its column."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg

    fig = viz.draw_step_panel(explained, len(explained.steps) - 1, graph=graph, scene=scene)
    canvas = FigureCanvasAgg(fig)
    canvas.draw()
    r = canvas.get_renderer()
    report_ax = fig.axes[2]
    title = report_ax.get_title(loc="left")
    assert title.startswith("report of steps") and "\n" in title
    texts = [ax.title for ax in fig.axes] + [ax._left_title for ax in fig.axes] + list(report_ax.artists)
    for t in texts:
        box = t.get_window_extent(r)
        if box.width > 0:
            assert 0 <= box.x0 and box.x1 <= fig.bbox.x1 + 0.5, (t, box, fig.bbox)
