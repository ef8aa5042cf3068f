"""Panorama convention and candidate geometry on hand-built cases."""
from __future__ import annotations

import math

import numpy as np
import pytest

from lana_explain.errors import WorldError
from lana_explain.world import NavGraph, panorama
from lana_explain.world.panorama import (angle_feature, heading_elevation_to, nearest_view, view_elevation,
                                         view_heading, view_index)

# a plus-shaped graph around "c" at the origin; "up" is 1 m higher than "n2"
POS = {"c": (0, 0, 0), "n": (0, 2, 0), "e": (2, 0, 0), "s": (0, -2, 0), "w": (-2, 0, 0), "ne": (1, 1, 0),
       "up": (0, 4, 2 * math.tan(math.radians(30)) * 1)}
EDGES = [("c", "n"), ("c", "e"), ("c", "s"), ("c", "w"), ("c", "ne"), ("n", "up")]


@pytest.fixture
def g():
    return NavGraph("plus", POS, EDGES)


def test_view_index_convention():
    assert view_index(0, 0) == 0 and view_index(1, 0) == 12 and view_index(2, 11) == 35
    assert view_heading(13) == pytest.approx(math.radians(30))
    assert view_elevation(5) == pytest.approx(math.radians(-30))
    assert view_elevation(17) == 0.0 and view_elevation(30) == pytest.approx(math.radians(30))
    with pytest.raises(WorldError):
        view_index(3, 0)


def test_heading_is_clockwise_from_plus_y():
    assert heading_elevation_to((0, 0, 0), (0, 1, 0))[0] == pytest.approx(0)
    assert heading_elevation_to((0, 0, 0), (1, 0, 0))[0] == pytest.approx(math.pi / 2)
    assert heading_elevation_to((0, 0, 0), (0, -1, 0))[0] == pytest.approx(math.pi)
    assert heading_elevation_to((0, 0, 0), (-1, 0, 0))[0] == pytest.approx(3 * math.pi / 2)
    assert heading_elevation_to((0, 0, 0), (1, 0, 1))[1] == pytest.approx(math.pi / 4)


def test_candidates_relative_to_heading(g):
    # agent at c facing east (heading 90 deg)
    pano = panorama(g, "c", heading=math.pi / 2)
    by = {c.viewpoint: c for c in pano.candidates}
    assert set(by) == {"n", "e", "s", "w", "ne"}
    assert by["e"].rel_heading == pytest.approx(0.0)
    assert by["s"].rel_heading == pytest.approx(math.pi / 2)        # south is to the right
    assert by["n"].rel_heading == pytest.approx(-math.pi / 2)       # north is to the left
    assert abs(by["w"].rel_heading) == pytest.approx(math.pi)       # behind
    assert by["ne"].rel_heading == pytest.approx(-math.pi / 4)
    assert by["ne"].distance == pytest.approx(math.sqrt(2))
    # nearest views are absolute: east = heading index 3, middle level
    assert by["e"].view_index == 12 + 3 and by["n"].view_index == 12 + 0 and by["w"].view_index == 12 + 9
    # ne at 45 deg lies halfway between views 13 (30 deg) and 14 (60 deg)
    assert by["ne"].view_index in (13, 14)
    np.testing.assert_allclose(by["s"].angle_feature, [0, 1, 1, 0], atol=1e-6)


def test_turning_reuses_the_viewpoint_geometry_and_only_the_relative_angles_change(g):
    """A panorama's heading-independent part (neighbour, absolute direction, nearest view, distance) is
    computed once per viewpoint (`neighbor_directions`); turning changes only the relative angles."""
    east, west = panorama(g, "c", heading=math.pi / 2), panorama(g, "c", heading=3 * math.pi / 2)
    assert g.neighbor_directions("c") is g.neighbor_directions("c")
    for a, b, (nb, h, e, view, dist) in zip(east.candidates, west.candidates, g.neighbor_directions("c")):
        assert a.viewpoint == b.viewpoint == nb and a.view_index == b.view_index == view
        assert (a.abs_heading, a.abs_elevation, a.distance) == (b.abs_heading, b.abs_elevation, b.distance) == (h, e, dist)
        assert abs(math.remainder(a.rel_heading - b.rel_heading - math.pi, 2 * math.pi)) < 1e-9   # half a turn apart
    assert g.neighbor_directions("n")[1][3] == view_index(2, 0)     # "up": north, 30 deg above
    with pytest.raises(WorldError, match="unknown viewpoint 'nowhere' in scan plus"):
        g.neighbor_directions("nowhere")


def test_candidate_elevation_picks_upper_view(g):
    pano = panorama(g, "n", heading=0.0)
    up = pano.candidate("up")
    assert up.rel_elevation == pytest.approx(math.radians(30), abs=1e-6)
    assert up.view_index == 24 + 0
    with pytest.raises(WorldError, match="not a navigable candidate"):
        pano.candidate("e")


def test_view_angles_relative(g):
    pano = panorama(g, "c", heading=math.radians(60), elevation=0.0)
    assert pano.angle_features.shape == (36, 4)
    # view 14 looks at heading 60: straight ahead, downward level
    assert pano.rel_headings[2 + 12] == pytest.approx(0.0)
    assert pano.rel_headings[0] == pytest.approx(-math.radians(60))
    assert np.all(pano.rel_headings >= -math.pi) and np.all(pano.rel_headings < math.pi)
    np.testing.assert_allclose(pano.angle_features[14], angle_feature(0.0, 0.0))
    np.testing.assert_allclose(pano.angle_features[2], angle_feature(0.0, -math.radians(30)), atol=1e-6)


def test_nearest_view_wraps():
    assert nearest_view(math.radians(355), 0.0) == 12
    assert nearest_view(math.radians(-40), math.radians(-80)) == 11   # 320 deg -> index 11, lowest level
    assert nearest_view(math.radians(100), math.radians(50)) == 24 + 3


def test_graph_geodesics_and_errors(g):
    assert g.distance("e", "w") == pytest.approx(4.0)
    assert g.shortest_path("e", "up") == ["e", "c", "n", "up"]
    assert g.n_edges == 6 and g.mean_degree == pytest.approx(12 / 7)
    with pytest.raises(WorldError, match="unknown viewpoint 'zz' in scan plus"):
        g.position("zz")
    with pytest.raises(WorldError, match="jumps from e to w"):
        g.check_path(["e", "w"], "path of episode 7_0")
    g.check_path(["e", "e", "c"])  # in-place rotation is fine


def test_disconnected_path_raises():
    g = NavGraph("two", {"a": (0, 0, 0), "b": (1, 0, 0)}, [])
    assert math.isinf(g.distance("a", "b"))
    with pytest.raises(WorldError, match="no navigable path"):
        g.shortest_path("a", "b")


def test_view_labels_are_relative_to_the_agents_heading():
    """View k looks at the absolute heading (k mod 12) x 30 deg: an agent heading 306 deg sees view 12 (0 deg
    absolute) 54 deg to its right; one heading 283 deg sees view 19 (210 deg) 73 deg to its left."""
    import math

    from lana_explain.explain.attention import token_labels, view_labels

    assert view_labels(math.radians(306))[12] == "view 12 (+54°, +0°)"
    assert view_labels(math.radians(283))[19] == "view 19 (-73°, +0°)"
    assert view_labels(math.radians(283))[31] == "view 31 (-73°, +30°)"
    assert view_labels(0.0)[6] == "view 6 (-180°, -30°)" and view_labels(0.0)[0] == "view 0 (+0°, -30°)"
    assert view_labels()[19] == "view 19 (abs 210°, +0°)"
    assert token_labels(["v9"], math.radians(90))[-1] == "→ v9" and token_labels([], math.radians(90))[3] == \
        "view 3 (+0°, -30°)"


def test_view_labels_agree_with_the_panoramas_relative_headings(world):
    import math

    from lana_explain.agent.observation import observe
    from lana_explain.explain.attention import view_labels

    e = world.episodes("val_unseen")[0]
    for heading in (e.heading, 1.0, 4.5):
        obs = observe(world, e.scan, e.path[0], heading)
        labels = view_labels(heading)
        for k in range(36):
            said = int(labels[k].split("(")[1].split("°")[0])
            assert said == round(math.degrees(obs.panorama.rel_headings[k])) or \
                abs(said) == 180 == abs(round(math.degrees(obs.panorama.rel_headings[k])))
