"""The claim checker (metrics/claims.py), whole claims: kind, word span, verdict and every evidence field,
worked out by hand from the toy house's facts and from small hand-made SceneTruths whose numbers sit on
the thresholds (a stop 2.0 m from an object's footprint, a bearing of exactly 45 deg, an offset of exactly
0.2 m, a rise of exactly 1.0 m, a turn of exactly 90 deg), and `_build_truth` run on stub worlds (the
module caches truths per world, so the toy world's is built once by whichever test comes first).

Bearings: a move's heading is atan2(dx, dy) (0 = +y, 90 deg = +x, clockwise); an object's bearing is its
heading from the last viewpoint less the last move's, > 0 on the right. Lateral offsets: for a move a->b
of length L, with u = (b - a) / L and v = q - a, t = v.u and lat = u0 v1 - u1 v0 (> 0 on the left)."""
import math

import numpy as np
import pytest

from lana_explain.data.vocab import tokenize
from lana_explain.metrics.claims import Claim, SceneTruth, _build_truth, check_words, object_mentions, room_type, scene_truth
from lana_explain.world import load_world
from lana_explain.world.toy2.catalog import OBJECTS

# toyhouse060 (val_unseen), read off the house (see test_claims.py): v022 (5.296, 2.987), v023 (5.290, 5.375)
# in bedroom r04; v075 (6.536, 6.415) the doorway r04 / hallway r01; v011 (6.673, 7.113) in r01; v080
# (6.486, 8.197) the doorway r01 / bathroom r09; all at z 1.5. Last move v011 -> v080: (-0.187, 1.084),
# heading atan2(-0.187, 1.084) = -9.79 deg.
SCAN = "toyhouse060"
PATH = ["v022", "v023", "v075", "v011", "v080"]
HEADING = 0.7820626998879947
BED = {"type": "bed", "room": "r04", "colour": "grey", "material": "wooden"}       # no size word: 1.757 x 2.196
SINK9 = {"type": "sink", "room": "r09", "colour": "silver", "material": "marble", "size": "large"}
CAB9 = {"type": "cabinet", "room": "r09", "colour": "brown", "material": "wooden", "size": "large"}
ROUTE_ROOMS = ["bathroom", "bedroom", "hallway"]


@pytest.fixture(scope="module")
def truth():
    return scene_truth(load_world("toy"), SCAN)


def claims(truth, text, path=PATH, ended=True, heading=HEADING):
    return check_words(tokenize(text), truth, path, heading, ended)


def C(kind_, words, verdict, **evidence):
    return Claim(kind=kind_, words=list(words), verdict=verdict, evidence=evidence)


# ------------------------------------------------------------------ the toy house, whole claims
TOY = [
    # exit: the stay in r04 is v022..v023 (order index 0), v075 its threshold (index 2)
    ("walk out of the bedroom .", PATH, True,
     [C("exit", (1, 5), "true", room="bedroom", room_id="r04", at="v075", index=2)]),
    ("walk out of the kitchen .", PATH, True,
     [C("exit", (1, 5), "false", room="kitchen", reason="no exit of a kitchen on the route", route_rooms=ROUTE_ROOMS)]),
    ("walk out of the bedroom .", PATH[:2], False,
     [C("exit", (1, 5), "false", room="bedroom", reason="no exit of a bedroom on the route", route_rooms=["bedroom"])]),
    # enter: r09 first reached at v080 (index 4), the bedroom never entered (the route starts in it)
    ("walk into the restroom .", PATH, True, [C("enter", (1, 4), "true", room="bathroom", room_id="r09", at="v080", index=4)]),
    ("walk into the bedroom .", PATH, True,
     [C("enter", (1, 4), "false", room="bedroom", reason="no enter of a bedroom on the route", route_rooms=ROUTE_ROOMS)]),
    # pass and room claims say "visit"
    ("walk through the kitchen .", PATH, True,
     [C("pass", (1, 4), "false", room="kitchen", reason="no visit of a kitchen on the route", route_rooms=ROUTE_ROOMS)]),
    ("the dining room .", PATH, True,
     [C("room", (0, 3), "false", room="dining room", reason="no visit of a dining room on the route",
        route_rooms=ROUTE_ROOMS)]),
    ("walk down the hallway and walk out of the bedroom .", PATH, True,
     [C("pass", (1, 4), "true", room="hallway", room_id="r01", at="v075", index=2),
      C("exit", (6, 10), "false", room="bedroom", room_id="r04", at="v075", index=2, reason="out of order")]),
    # start: the first viewpoint; a room claim after a pass does not move the cursor
    ("starting in the bedroom , walk down the hallway .", PATH, True,
     [C("start", (0, 4), "true", room="bedroom", room_id="r04", at="v022", index=0),
      C("pass", (6, 9), "true", room="hallway", room_id="r01", at="v075", index=2)]),
    ("starting in the hallway .", PATH, True,
     [C("start", (0, 4), "false", room="hallway", reason="no start of a hallway on the route", route_rooms=ROUTE_ROOMS)]),
    # floorings, walls, shapes of the room the event matched: r01 wooden, beige, 15.26 x 1.782
    ("walk down the wood floored hallway .", PATH, True,
     [C("pass", (1, 6), "true", room="hallway", room_id="r01", at="v075", index=2),
      C("flooring", (3, 5), "true", room_id="r01", flooring="wooden")]),
    ("walk down the carpeted hallway .", PATH, True,
     [C("pass", (1, 5), "true", room="hallway", room_id="r01", at="v075", index=2),
      C("flooring", (3, 4), "false", room_id="r01", said="carpet", actual="wooden")]),
    ("walk down the green hallway .", PATH, True,
     [C("pass", (1, 5), "true", room="hallway", room_id="r01", at="v075", index=2),
      C("walls", (3, 4), "false", room_id="r01", said="green", actual="beige")]),
    ("walk down the hallway with beige walls .", PATH, True,
     [C("pass", (1, 4), "true", room="hallway", room_id="r01", at="v075", index=2),
      C("walls", (4, 7), "true", room_id="r01", walls="beige")]),
    ("walk down the long hallway .", PATH, True,
     [C("pass", (1, 5), "true", room="hallway", room_id="r01", at="v075", index=2),
      C("shape", (3, 4), "true", room_id="r01", shape="long")]),
    ("the tiled kitchen .", PATH, True,
     [C("room", (0, 3), "false", room="kitchen", reason="no visit of a kitchen on the route", route_rooms=ROUTE_ROOMS),
      C("flooring", (1, 2), "false", value="tiled", reason="no kitchen on the route")]),
    ("walk out of the bedroom with the tiled floor .", PATH, True,
     [C("exit", (1, 5), "true", room="bedroom", room_id="r04", at="v075", index=2),
      C("flooring", (5, 9), "false", room_id="r04", said="tiled", actual="carpet")]),
    # a room claim does not move the cursor: the bedroom left at v075 after the bathroom (v080) named
    ("the bathroom and walk out of the bedroom .", PATH, True,
     [C("room", (0, 2), "true", room="bathroom", room_id="r09", at="v080", index=4),
      C("exit", (4, 8), "true", room="bedroom", room_id="r04", at="v075", index=2)]),
    # nor does the cursor bind it: the bedroom named after the bathroom is its first viewpoint
    ("walk into the bathroom . the bedroom .", PATH, True,
     [C("enter", (1, 4), "true", room="bathroom", room_id="r09", at="v080", index=4),
      C("room", (5, 7), "true", room="bedroom", room_id="r04", at="v022", index=0)]),
    # the route ends in the bathroom: no exit (the last viewpoint does not wrap round to the first)
    ("walk out of the bathroom .", PATH, True,
     [C("exit", (1, 5), "false", room="bathroom", reason="no exit of a bathroom on the route", route_rooms=ROUTE_ROOMS)]),
    # the exit begins where the stay in r04 began (v022, index 0): the turn made there may be told after it
    ("walk out of the bedroom turning slightly left .", PATH, True,
     [C("exit", (1, 5), "true", room="bedroom", room_id="r04", at="v075", index=2),
      C("turn", (6, 8), "true", size="slight", side="left", at="v022", index=0)]),
    # the side phrase ends at its own side word, not at a later one
    ("walk with the bed on your right and turn left .", PATH, True,
     [C("object", (2, 4), "true", object=BED),
      C("side", (1, 7), "true", object=BED, move=0, offset_m=0.74, side="right"),
      C("turn", (8, 10), "true", size="plain", side="left", at="v022", index=0)]),
    # no enter of a bedroom (the route starts in r04): the flooring is judged on the bedroom visited
    ("walk into the tiled bedroom .", PATH, True,
     [C("enter", (1, 5), "false", room="bedroom", reason="no enter of a bedroom on the route", route_rooms=ROUTE_ROOMS),
      C("flooring", (3, 4), "false", room_id="r04", said="tiled", actual="carpet")]),
    # objects in the rooms reached (r04, r01, r09)
    ("the grey bed .", PATH, True, [C("object", (0, 3), "true", object=BED)]),
    ("the blue bed .", PATH, True,
     [C("object", (0, 3), "false", said={"type": "bed", "colour": "blue"}, reason="attributes differ", found=[BED])]),
    ("the piano .", PATH, True, [C("object", (0, 2), "false", said={"type": "piano"}, reason="not in this house")]),
    ("the sofa .", PATH, True,                                   # r14's, not reached
     [C("object", (0, 2), "false", said={"type": "sofa"}, reason="not in a room the route reached")]),
    ("the room with the toilet .", PATH, True,
     [C("room", (0, 2), "true", room="bathroom", room_id="r09", at="v080", index=4),
      C("object", (3, 5), "true", object={"type": "toilet", "room": "r09", "colour": "white", "material": "ceramic"})]),
    # the bed r04 (6.041, 2.900) beside the first move v022 -> v023 (u = (-0.0025, 1.0), L 2.388):
    # v = (0.745, -0.087), t = -0.089 (>= -0.5), lat = -0.745: 0.74 m on the right; the second move's t = -1.01
    ("walk with the bed on your right .", PATH, True,
     [C("object", (2, 4), "true", object=BED),
      C("side", (1, 7), "true", object=BED, move=0, offset_m=0.74, side="right")]),
    ("walk with the bed on your left .", PATH, True,
     [C("object", (2, 4), "true", object=BED),
      C("side", (1, 7), "false", side="left", reason="not on that side of any move", seen=["right"])]),
    ("walk with the sofa on your left .", PATH, True,
     [C("object", (2, 4), "false", said={"type": "sofa"}, reason="not in a room the route reached"),
      C("side", (1, 7), "false", reason="no such object in the rooms reached", object={"type": "sofa"})]),
    # stops at v080: the cabinet r09 (5.836, 9.563), 1.298 wide: |(-0.650, 1.366)| = 1.513 - 0.649 = 0.86 m,
    # bearing atan2(-0.650, 1.366) = -25.4 + 9.8 = -16; the sink r09 (7.448, 11.764): |(0.962, 3.567)| = 3.694
    # - 0.857 / 2 = 3.27 m, bearing 15.1 + 9.8 = 25; the sink r11 (10.644, 9.012): |(4.158, 0.815)| = 4.237 -
    # 0.309 = 3.93 m, bearing 78.9 + 9.8 = 89 (on the right)
    ("stop next to the cabinet .", PATH, True,
     [C("stop", (0, 1), "true", ended=True),
      C("stop_near", (1, 5), "true", object=CAB9, distance_m=0.86, bearing_deg=-16, at="v080")]),
    ("stop next to the white cabinet .", PATH, True,
     [C("stop", (0, 1), "true", ended=True),
      C("stop_near", (1, 6), "false", said={"type": "cabinet", "colour": "white"}, reason="attributes differ", at="v080")]),
    ("stop next to the piano .", PATH, True,
     [C("stop", (0, 1), "true", ended=True),
      C("stop_near", (1, 5), "false", said={"type": "piano"}, reason="no such object on this floor", at="v080")]),
    ("stop next to the sink .", PATH, True,
     [C("stop", (0, 1), "true", ended=True),
      C("stop_near", (1, 5), "false", object=SINK9, distance_m=3.27, bearing_deg=25, at="v080")]),
    ("stop facing the sink .", PATH, True,
     [C("stop", (0, 1), "true", ended=True),
      C("stop_facing", (1, 4), "true", object=SINK9, distance_m=3.27, bearing_deg=25, at="v080")]),
    ("stop with the sink on your left .", PATH, True,
     [C("stop", (0, 1), "true", ended=True),
      C("stop_side", (1, 7), "false", object=SINK9, distance_m=3.27, bearing_deg=25, at="v080")]),
    ("stop with the sink on your right .", PATH, True,
     [C("stop", (0, 1), "true", ended=True),
      C("stop_side", (1, 7), "true", object={"type": "sink", "room": "r11", "colour": "silver", "material": "marble"},
        distance_m=3.93, bearing_deg=89, at="v080")]),
    ("stop .", PATH, False, [C("stop", (0, 1), "false", ended=False, at="v080")]),
    ("stop .", PATH[:4], False, [C("stop", (0, 1), "false", ended=False, at="v011")]),
    # turns: changes -44.9 (into move 0), +50.2, -34.3, -26.2 deg
    ("turn slightly left .", PATH, True, [C("turn", (0, 3), "true", size="slight", side="left", at="v022", index=0)]),
    ("turn right and turn right .", PATH, True,
     [C("turn", (0, 2), "true", size="plain", side="right", at="v023", index=1),
      C("turn", (3, 5), "false", size="plain", side="right", reason="no such heading change")]),
    ("turn around .", PATH, True, [C("turn", (0, 2), "false", size="around", side=None, reason="no such heading change")]),
    # the right turn (at v023, index 1) comes before the hallway (v075): out of order
    ("walk down the hallway and turn slightly right .", PATH, True,
     [C("pass", (1, 4), "true", room="hallway", room_id="r01", at="v075", index=2),
      C("turn", (5, 8), "false", size="slight", side="right", reason="out of order", only_at=["v023"])]),
    # doors: v075 (index 2) and v080 (index 4) are doorways
    ("walk until you reach the doorway .", PATH, True, [C("door", (3, 6), "true", at="v075", index=2)]),
    ("walk until you reach the doorway .", PATH[:2], False, [C("door", (3, 6), "false", reason="no doorway on the route")]),
    ("walk out of the bedroom and walk until you reach the doorway .", PATH, True,
     [C("exit", (1, 5), "true", room="bedroom", room_id="r04", at="v075", index=2),
      C("door", (9, 12), "true", at="v075", index=2)]),
    ("walk into the bathroom and walk to the doorway .", PATH, True,
     [C("enter", (1, 4), "true", room="bathroom", room_id="r09", at="v080", index=4),
      C("door", (6, 9), "true", at="v080", index=4)]),
    ("take the second door on the left .", PATH, True,
     [C("door", (2, 7), "true", at="v075", index=2),
      C("door_order", (2, 7), "unverifiable", reason="door ordinals and counts are not checked")]),
    ("take the second door .", PATH, True,
     [C("door", (2, 4), "true", at="v075", index=2),
      C("door_order", (2, 4), "unverifiable", reason="door ordinals and counts are not checked")]),
    ("pass two doors on your right .", PATH, True,
     [C("door_order", (0, 6), "unverifiable", reason="door ordinals and counts are not checked")]),
    ("walk past two doors .", PATH, True,                  # "walk past" is one cue
     [C("door_order", (0, 4), "unverifiable", reason="door ordinals and counts are not checked")]),
    # final rooms: v080 is the doorway r01 / r09
    ("wait in the doorway of the bathroom .", PATH, True,
     [C("stop", (0, 1), "true", ended=True),
      C("doorway", (3, 7), "true", at="v080", kind="door", rooms=["bathroom", "hallway"])]),
    ("wait in the doorway of the kitchen .", PATH, True,
     [C("stop", (0, 1), "true", ended=True),
      C("doorway", (3, 7), "false", at="v080", kind="door", rooms=["bathroom", "hallway"])]),
    ("stop in the doorway of the bathroom .", PATH[:4], True,
     [C("stop", (0, 1), "true", ended=True),
      C("doorway", (3, 7), "false", at="v011", kind="room", rooms=["hallway"])]),
    ("stop just inside the bathroom .", PATH, True,
     [C("stop", (0, 1), "true", ended=True), C("inside", (1, 5), "true", at="v080", rooms=["bathroom", "hallway"])]),
    ("stop just inside the kitchen .", PATH, True,
     [C("stop", (0, 1), "true", ended=True), C("inside", (1, 5), "false", at="v080", rooms=["bathroom", "hallway"])]),
    # the bathroom entered at v080, but the route ends before: inside is false at v011
    ("stop just inside the bathroom .", PATH[:4], True,
     [C("stop", (0, 1), "true", ended=True), C("inside", (1, 5), "false", at="v011", rooms=["hallway"])]),
    # one floor: no stairs, no rise
    ("walk up the stairs .", PATH, True,
     [C("stairs", (1, 4), "false", direction="up", rise_m=0.0, reason="the route does not go up stairs")]),
    ("walk down the two flights of stairs .", PATH, True,
     [C("stairs", (1, 7), "false", direction="down", rise_m=0.0, reason="the route does not go down a floor")]),
    ("walk until you reach the stairs .", PATH, True,
     [C("stairs", (3, 6), "false", reason="the route never comes to the stairs")]),
    # "between": the painting r04 (8.019, 4.302) lies at t = 1.4, lat = -2.73 (right) of the first move, and
    # the bed on the right too: no move has one on each side
    ("walk between the bed and the painting .", PATH, True,
     [C("object", (2, 4), "true", object=BED),
      C("object", (5, 7), "true", object={"type": "painting", "room": "r04", "colour": "red", "material": "framed"}),
      C("between", (1, 7), "false", objects=["bed", "painting"])]),
]


@pytest.mark.parametrize("text, path, ended, expected", TOY, ids=[f"{t[0]}|{len(t[1])}" for t in TOY])
def test_whole_claims_on_the_toy_house(truth, text, path, ended, expected):
    assert claims(truth, text, path, ended) == expected


# ------------------------------------------------------------------ hand-made truths
def hand_truth(points, rooms=None, kinds=None, types=None, objects=(), flooring=None, walls=None, footprint=None,
               neighbours=None, has_kinds=True):
    """A SceneTruth from literals: points {vp: (x, y, z)}; objects (type, room, (x, y, z), (w, d, h), colour,
    material, size word)."""
    rooms = rooms if rooms is not None else {v: ("K",) for v in points}
    types = types if types is not None else {"K": "kitchen"}
    objs = [(o[0], o[1], np.asarray(o[2], float), tuple(o[3])) + tuple(o[4:]) + (None,) * (7 - len(o)) for o in objects]
    return SceneTruth(scan="hand", positions={v: np.asarray(p, float) for v, p in points.items()}, rooms=rooms,
                      kinds=kinds if kinds is not None else {v: "room" for v in points}, room_types=types,
                      flooring=flooring or {}, walls=walls or {}, footprint=footprint or {}, objects=objs,
                      neighbours=neighbours or {}, has_rooms=bool(types), has_objects=bool(objs),
                      has_appearance=bool(flooring), has_kinds=has_kinds)


def one(truth, text, path=("a", "b"), heading=0.0, ended=True):
    """The claims of `text`, the stop claim dropped."""
    return [c for c in check_words(tokenize(text), truth, list(path), heading, ended) if c.kind != "stop"]


# the stop: a = (0, 0, 0) -> b = (0, 1, 0), facing +y; an object at (x, y) has bearing atan2(x, y - 1)
AB = {"a": (0, 0, 0), "b": (0, 1, 0)}
POINT = (0.0, 0.0, 1.0)          # no footprint: the distance is the centre's


def at_bearing(deg, dist):
    return (dist * math.sin(math.radians(deg)), 1 + dist * math.cos(math.radians(deg)), 0.0)


@pytest.mark.parametrize("text, obj, verdict, dist, bearing", [
    # (0, 4) with footprint 2.0 x 1.0: 3.0 - max(2.0, 1.0) / 2 = 2.0 m, exactly the limit
    ("stop next to the sofa .", ("sofa", "K", (0, 4, 0), (2.0, 1.0, 3.0)), "true", 2.0, 0),
    ("stop next to the sofa .", ("sofa", "K", (0, 1.5, 0), POINT), "true", 0.5, 0),
    ("stop next to the sofa .", ("sofa", "K", (0, 3.5, 0), POINT), "false", 2.5, 0),
    # a footprint that covers the stop: distance 0, not negative
    ("stop next to the sofa .", ("sofa", "K", (0, 1.5, 0), (2.0, 2.0, 1.0)), "true", 0.0, 0),
    # facing: within 45 deg and 5 m
    ("stop facing the sofa .", ("sofa", "K", (2, 3, 0), POINT), "true", 2.83, 45),      # atan2(2, 2) = 45 exactly
    ("stop facing the sofa .", ("sofa", "K", at_bearing(45.6, 2), POINT), "false", 2.0, 46),
    ("stop facing the sofa .", ("sofa", "K", (0, 6, 0), POINT), "true", 5.0, 0),
    ("stop facing the sofa .", ("sofa", "K", (0, 6.5, 0), POINT), "false", 5.5, 0),
    ("stop facing the sofa .", ("sofa", "K", (1, 1, 0), POINT), "false", 1.0, 90),
    # a side: 45-135 deg that way (< 0 on the left) and 4 m
    ("stop with the sofa on your left .", ("sofa", "K", (-2, 3, 0), POINT), "true", 2.83, -45),
    ("stop with the sofa on your left .", ("sofa", "K", (-2, -1, 0), POINT), "true", 2.83, -135),
    ("stop with the sofa on your left .", ("sofa", "K", at_bearing(-135.6, 2), POINT), "false", 2.0, -136),
    ("stop with the sofa on your left .", ("sofa", "K", at_bearing(-44.6, 2), POINT), "false", 2.0, -45),
    ("stop with the sofa on your right .", ("sofa", "K", at_bearing(45.6, 2), POINT), "true", 2.0, 46),
    ("stop with the sofa on your left .", ("sofa", "K", (-4, 1, 0), POINT), "true", 4.0, -90),
    ("stop with the sofa on your left .", ("sofa", "K", (-4.5, 1, 0), POINT), "false", 4.5, -90),
    ("stop with the sofa on your left .", ("sofa", "K", at_bearing(-10, 2), POINT), "false", 2.0, -10),
    ("stop with the sofa on your left .", ("sofa", "K", (10, 1, 0), POINT), "false", 10.0, 90),
    ("stop with the sofa on your right .", ("sofa", "K", (-2, 1, 0), POINT), "false", 2.0, -90),
])
def test_stop_relations_at_their_edges(text, obj, verdict, dist, bearing):
    t = hand_truth(AB, objects=[obj])
    (c,) = one(t, text)
    assert (c.verdict, c.evidence) == (verdict, {"object": {"type": "sofa", "room": "K"}, "distance_m": dist,
                                                 "bearing_deg": bearing, "at": "b"})


def test_stop_objects_on_another_floor_and_ties():
    # the sink 2.5 m above the stop is on another floor (< 2.5 m only), the toilet 3.0 m above (its own height
    # 1.0 m is no floor)
    t = hand_truth(AB, objects=[("sink", "K", (0, 1.5, 2.5), POINT), ("toilet", "K", (0, 1.5, 3.0), POINT),
                                ("sofa", "K", (0, 1.5, -2.4), POINT, "red")])
    for what in ("sink", "toilet"):
        assert one(t, f"stop next to the {what} .") == [
            C("stop_near", (1, 5), "false", said={"type": what}, reason="no such object on this floor", at="b")]
    assert one(t, "stop next to the sofa .") == [C("stop_near", (1, 5), "true", object={"type": "sofa", "room": "K",
                                                 "colour": "red"}, distance_m=0.5, bearing_deg=0, at="b")]
    assert one(t, "stop next to the blue sofa .") == [
        C("stop_near", (1, 6), "false", said={"type": "sofa", "colour": "blue"}, reason="attributes differ", at="b")]
    # two cushions both 3 m away, neither near: the first one listed stands for them
    t = hand_truth(AB, objects=[("cushion", "K", (0, 4, 0), POINT, "red"), ("cushion", "K", (3, 1, 0), POINT, "blue")])
    assert one(t, "stop next to the cushion .") == [
        C("stop_near", (1, 5), "false", object={"type": "cushion", "room": "K", "colour": "red"}, distance_m=3.0,
          bearing_deg=0, at="b")]
    # a near one beats a closer-listed far one; material and size select
    t = hand_truth(AB, objects=[("chair", "K", (0, 5, 0), POINT, "red", "metal", "small"),
                                ("chair", "K", (1, 1, 0), POINT, "red", "wooden", "large")])
    assert one(t, "stop next to the chair .") == [
        C("stop_near", (1, 5), "true", object={"type": "chair", "room": "K", "colour": "red", "material": "wooden",
                                               "size": "large"}, distance_m=1.0, bearing_deg=90, at="b")]
    assert one(t, "stop next to the metal chair .")[0].evidence["distance_m"] == 4.0
    assert one(t, "stop next to the small chair .")[0].evidence["object"]["material"] == "metal"


# the side of a move: a = (0, 0, 0) -> c = (0, 4, 0): u = (0, 1), t = y, lat = -x
AC = {"a": (0, 0, 0), "c": (0, 4, 0)}


@pytest.mark.parametrize("q, side, verdict, offset", [
    ((-1, -0.5, 0), "left", "true", 1.0),          # t = -0.5, the lower edge
    ((-1, -1.2, 0), "left", "false", None),
    ((-1, 4.5, 0), "left", "true", 1.0),           # t = L + 0.5
    ((-1, 5.2, 0), "left", "false", None),
    ((-0.2, 2, 0), "left", "true", 0.2),           # |lat| = 0.2, the inner edge
    ((-0.1, 2, 0), "left", "false", None),
    ((-3.5, 2, 0), "left", "true", 3.5),           # the outer edge
    ((-4.0, 2, 0), "left", "false", None),
    ((1.5, 2, 0), "right", "true", 1.5),
    ((-1, 2, 2.5), "left", "true", 1.0),           # 2.5 m above both ends: still beside the move
    ((-1, 2, 3.0), "left", "false", None),
])
def test_side_of_a_move_at_its_edges(q, side, verdict, offset):
    t = hand_truth(AC, objects=[("sofa", "K", q, POINT)])
    cl = one(t, f"walk with the sofa on your {side} .", path=("a", "c"))
    assert cl[0] == C("object", (2, 4), "true", object={"type": "sofa", "room": "K"})
    if verdict == "true":
        assert cl[1] == C("side", (1, 7), "true", object={"type": "sofa", "room": "K"}, move=0, offset_m=offset, side=side)
    else:
        assert cl[1] == C("side", (1, 7), "false", side=side, reason="not on that side of any move", seen=[])


def test_side_on_diagonal_sloped_and_skipped_moves():
    # a diagonal move (0, 0) -> (3, 4): u = (0.6, 0.8); q = (0.4, 2.2): v = q, t = 0.24 + 1.76 = 2.0,
    # lat = 0.6 * 2.2 - 0.8 * 0.4 = 1.0 (left)
    t = hand_truth({"a": (0, 0, 0), "d": (3, 4, 0)}, objects=[("sofa", "K", (0.4, 2.2, 0), POINT)])
    assert one(t, "walk with the sofa on your left .", path=("a", "d"))[1].evidence == {
        "object": {"type": "sofa", "room": "K"}, "move": 0, "offset_m": 1.0, "side": "left"}
    # a sloped move 0 -> 3 m: the object at z 0 is within 2.5 m of its start only: still beside it
    t = hand_truth({"a": (0, 0, 0), "e": (0, 4, 3)}, objects=[("sofa", "K", (-1, 2, 0), POINT)])
    assert one(t, "walk with the sofa on your left .", path=("a", "e"))[1].verdict == "true"
    # a first move of 0.1 m is skipped (< 0.3 m), the next one counts: move 1, t = 1.9
    t = hand_truth({"a": (0, 0, 0), "f": (0, 0.1, 0), "g": (0, 4.1, 0)}, objects=[("sofa", "K", (-1, 2, 0), POINT)])
    assert one(t, "walk with the sofa on your left .", path=("a", "f", "g"))[1].evidence["move"] == 1
    # a move of exactly 0.3 m counts
    t = hand_truth({"a": (0, 0, 0), "h": (0, 0.3, 0)}, objects=[("sofa", "K", (-1, 0.15, 0), POINT)])
    assert one(t, "walk with the sofa on your left .", path=("a", "h"))[1].evidence["move"] == 0
    # a first move 9 m up (skipped for an object at z 0), then down beside it: move 1, t = 2
    t = hand_truth({"a": (0, 0, 9), "b": (0, 4, 9), "c": (0, 8, 0)}, objects=[("sofa", "K", (-1, 6, 0), POINT)])
    assert one(t, "walk with the sofa on your left .", path=("a", "b", "c"))[1].evidence["move"] == 1


def test_side_seen_lists_three_and_found_lists_three():
    # four cushions right of the move (lat -1 .. -4 is out past 3.5; use -1, -1.5, -2, -2.5), one left at 0.5
    objs = [("cushion", "K", (x, 2, 0), POINT, "red") for x in (1, 1.5, 2, 2.5)]
    t = hand_truth(AC, objects=objs)
    assert one(t, "walk with the cushion on your left .", path=("a", "c"))[1] == C(
        "side", (1, 7), "false", side="left", reason="not on that side of any move", seen=["right", "right", "right"])
    assert one(t, "walk past the blue cushion .", path=("a", "c")) == [
        C("object", (2, 5), "false", said={"type": "cushion", "colour": "blue"}, reason="attributes differ",
          found=[{"type": "cushion", "room": "K", "colour": "red"}] * 3)]
    t = hand_truth(AC, objects=[("cushion", "K", (-0.5, 2, 0), POINT)])
    assert one(t, "walk with the cushion on your right .", path=("a", "c"))[1].evidence["seen"] == ["left"]


def test_between_needs_one_on_each_side():
    # sofa 0.5 m left, chair 1 m right of the move
    t = hand_truth(AC, objects=[("sofa", "K", (-0.5, 2, 0), POINT), ("chair", "K", (1, 2, 0), POINT),
                                ("lamp", "K", (-0.5, 3, 0), POINT)])
    cl = one(t, "walk between the chair and the sofa .", path=("a", "c"))
    assert cl == [C("object", (2, 4), "true", object={"type": "chair", "room": "K"}),
                  C("object", (5, 7), "true", object={"type": "sofa", "room": "K"}),
                  C("between", (1, 7), "true", objects=["chair", "sofa"])]
    assert one(t, "walk between the sofa and the chair .", path=("a", "c"))[-1].verdict == "true"
    assert one(t, "walk between the sofa and the lamp .", path=("a", "c"))[-1].verdict == "false"
    # no objects at all: unverifiable
    t = hand_truth(AC)
    assert one(t, "walk between the sofa and the lamp .", path=("a", "c")) == [
        C("object", (2, 4), "unverifiable", reason="the world has no objects for this scan"),
        C("object", (5, 7), "unverifiable", reason="the world has no objects for this scan"),
        C("between", (1, 7), "unverifiable", reason="the world has no objects for this scan")]


def test_counts_of_objects_per_room():
    # room K has two chairs (red, blue), room L one; the route reaches both
    t = hand_truth(AB, rooms={"a": ("K",), "b": ("L",)}, types={"K": "kitchen", "L": "office"},
                   objects=[("chair", "K", (5, 0, 0), POINT, "red"), ("chair", "K", (5, 1, 0), POINT, "blue"),
                            ("chair", "L", (6, 1, 0), POINT, "green")])
    assert one(t, "the two chairs .") == [C("object", (0, 3), "true", object={"type": "chair", "room": "K", "colour": "red"})]
    assert one(t, "the two blue chairs .") == [
        C("object", (0, 4), "true", object={"type": "chair", "room": "K", "colour": "blue"})]
    assert one(t, "the three chairs .")[0].evidence["reason"] == "attributes differ"
    assert one(t, "the green chair .")[0].evidence["object"] == {"type": "chair", "room": "L", "colour": "green"}
    assert one(t, "the two green chairs .")[0].verdict == "false"
    # the room with the chair: the office's chair, judged in the room matched
    assert one(t, "the office with the green chair .") == [
        C("room", (0, 2), "true", room="office", room_id="L", at="b", index=1),
        C("object", (3, 6), "true", object={"type": "chair", "room": "L", "colour": "green"})]
    assert one(t, "the office with the red chair .")[1].evidence == {
        "said": {"type": "chair", "colour": "red"}, "reason": "attributes differ",
        "found": [{"type": "chair", "room": "L", "colour": "green"}]}
    # the room with the red chair: the kitchen scores (its chair matches), not the office
    assert one(t, "the room with the red chair .")[0].evidence == {"room": "kitchen", "room_id": "K", "at": "a", "index": 0}


# ------------------------------------------------------------------ rooms: shapes, floorings, unknowns
@pytest.mark.parametrize("footprint, word, verdict", [
    ((6.0, 2.0), "long", "true"), ((6.5, 2.5), "long", "true"), ((5.9, 2.0), "long", "false"),
    ((4.0, 1.0), "short", "true"), ((4.5, 1.0), "short", "false"),
    ((6.0, 2.0), "narrow", "true"), ((2.1, 6.0), "narrow", "false"), ((4.0, 2.5), "narrow", "false"),
])
def test_shape_of_a_hallway_at_its_edges(footprint, word, verdict):
    t = hand_truth(AB, types={"K": "hallway"}, footprint={"K": footprint})
    cl = one(t, f"walk down the {word} hallway .")
    assert cl[0] == C("pass", (1, 5), "true", room="hallway", room_id="K", at="a", index=0)
    if verdict == "true":
        assert cl[1] == C("shape", (3, 4), "true", room_id="K", shape=word)
    else:
        assert cl[1] == C("shape", (3, 4), "false", room_id="K", said=word, actual=list(footprint))


def test_room_attributes_without_ground_truth():
    t = hand_truth(AB)              # no flooring, walls, footprints
    assert one(t, "the tiled kitchen .")[1] == C("flooring", (1, 2), "unverifiable",
                                                 reason="the world has no flooring for this scan")
    assert one(t, "the kitchen with white walls .")[1] == C("walls", (2, 5), "unverifiable",
                                                            reason="the world has no walls for this scan")
    assert one(t, "the long kitchen .")[1] == C("shape", (1, 2), "unverifiable",
                                                reason="the world has no room geometry for this scan")
    # a kitchen is not a corridor: long is false, with its footprint; a room without a footprint unknown
    two = {"a": ("K",), "b": ("M",)}
    t = hand_truth(AB, rooms=two, types={"K": "kitchen", "M": "kitchen", "X": "office"}, footprint={"K": (7.0, 3.0)},
                   flooring={"X": "tiled"}, walls={"X": "white"})
    assert one(t, "the long kitchen .", path=("a",))[1] == C("shape", (1, 2), "false", room_id="K", said="long",
                                                             actual=[7.0, 3.0])
    assert one(t, "the long kitchen .", path=("b",))[1] == C("shape", (1, 2), "unverifiable", reason="no shape known for M")
    t2 = hand_truth(AB, rooms=two, types={"K": "kitchen", "M": "kitchen", "X": "office"}, flooring={"X": "tiled"},
                    walls={"K": "white"})
    assert one(t2, "the white kitchen .")[1] == C("walls", (1, 2), "true", room_id="K", walls="white")
    assert one(t2, "the green kitchen .")[1] == C("walls", (1, 2), "false", room_id="K", said="green", actual="white")
    assert one(t2, "the tiled office .")[1] == C("flooring", (1, 2), "false", value="tiled", reason="no office on the route")


def test_flooring_of_rooms_with_none_known_names_them_all():
    # two kitchens on the route, neither with a flooring: "carpet" said of "the kitchens" (no event: a
    # flooring word with a generic room) reaches the candidates list
    two = {"a": ("K",), "b": ("M",)}
    t = hand_truth(AB, rooms=two, types={"K": "kitchen", "M": "kitchen"}, flooring={"X": "tiled"})
    cl = one(t, "the carpeted room .")
    assert cl == [C("flooring", (1, 2), "unverifiable", reason="no flooring known for K, M")]
    cl = one(t, "the carpeted area .", path=("b",))
    assert cl == [C("flooring", (1, 2), "unverifiable", reason="no flooring known for M")]


def test_rooms_without_labels_and_doorways_without_kinds():
    t = hand_truth(AB, rooms={}, types={}, has_kinds=False)
    no_rooms = {"reason": "the world has no room labels for this scan"}
    assert one(t, "walk out of the bedroom .") == [C("exit", (1, 5), "unverifiable", **no_rooms)]
    assert one(t, "stop just inside the bedroom .") == [C("inside", (1, 5), "unverifiable", **no_rooms)]
    assert one(t, "wait in the doorway of the bedroom .") == [C("doorway", (3, 7), "unverifiable", **no_rooms)]
    no_doors = {"reason": "the world does not say which viewpoints are doorways"}
    assert one(t, "walk until you reach the doorway .") == [C("door", (3, 6), "unverifiable", **no_doors)]
    assert one(t, "walk until you reach the stairs .") == [
        C("stairs", (3, 6), "unverifiable", reason="the world does not say which viewpoints are stairs")]
    t = hand_truth(AB, has_kinds=False)
    assert one(t, "wait in the doorway of the kitchen .") == [C("doorway", (3, 7), "unverifiable", **no_doors)]


def test_enter_from_a_threshold_and_exit_onto_one():
    # a, b in K; b the doorway K / H; c in H: from the doorway into H is an enter at c; K left at b
    pts = {"a": (0, 0, 0), "b": (0, 2, 0), "c": (0, 4, 0)}
    t = hand_truth(pts, rooms={"a": ("K",), "b": ("K", "H"), "c": ("H",)}, types={"K": "kitchen", "H": "office"},
                   kinds={"a": "room", "b": "door", "c": "room"})
    assert one(t, "walk into the office .", path=("a", "b", "c")) == [
        C("enter", (1, 4), "true", room="office", room_id="H", at="b", index=1)]
    assert one(t, "walk into the office .", path=("b", "c")) == [
        C("enter", (1, 4), "true", room="office", room_id="H", at="c", index=1)]
    assert one(t, "walk out of the kitchen .", path=("a", "b")) == [
        C("exit", (1, 5), "true", room="kitchen", room_id="K", at="b", index=1)]
    assert one(t, "walk out of the kitchen .", path=("a", "b", "c"))[0].evidence["at"] == "b"
    assert one(t, "stop just inside the office .", path=("b", "c")) == [C("inside", (1, 5), "true", at="c", rooms=["office"])]
    assert one(t, "stop just inside the office .", path=("c",)) == [C("inside", (1, 5), "false", at="c", rooms=["office"])]


def test_start_room_only_at_the_first_viewpoint():
    pts = {"a": (0, 0, 0), "b": (0, 2, 0)}
    t = hand_truth(pts, rooms={"a": ("H",), "b": ("K",)}, types={"K": "kitchen", "H": "office"})
    assert one(t, "starting in the kitchen .") == [
        C("start", (0, 4), "false", room="kitchen", reason="no start of a kitchen on the route", route_rooms=["kitchen", "office"])]
    assert one(t, "starting in the office .") == [C("start", (0, 4), "true", room="office", room_id="H", at="a", index=0)]
    # a room named with no type ("the room with the sofa") skips corridors and the stairs
    t = hand_truth({"a": (0, 0, 0), "b": (0, 2, 0), "c": (0, 4, 0)}, rooms={"a": ("S",), "b": ("H",), "c": ("K",)},
                   types={"S": "stairs", "H": "hallway", "K": "kitchen"}, objects=[("sofa", "K", (1, 4, 0), POINT)])
    assert one(t, "the room with the sofa .", path=("a", "b", "c"))[0] == C("room", (0, 2), "true", room="kitchen",
                                                                           room_id="K", at="c", index=2)


# ------------------------------------------------------------------ turns and stairs at their edges
@pytest.mark.parametrize("heading_deg, text, verdict", [
    (-90, "turn sharply right .", "true"),         # exactly 90: sharp starts there
    (-90, "turn right .", "true"),
    (-45, "turn slightly right .", "true"),
    (90, "turn sharply left .", "true"),
    (90, "turn sharply right .", "false"),
    (-10, "turn slightly right .", "false"),       # 10 deg is no turn
])
def test_turn_sizes_from_the_start_heading(heading_deg, text, verdict):
    t = hand_truth(AC)
    (c,) = one(t, text, path=("a", "c"), heading=math.radians(heading_deg))
    assert c.verdict == verdict
    if verdict == "true":
        assert (c.evidence["at"], c.evidence["index"]) == ("a", 0)


def _turn_path(*turns_deg):
    """Unit moves from (0, 0) heading +y, turning by each angle (deg, > 0 right) before each next move."""
    pts, h, p = {"p0": (0.0, 0.0, 0.0)}, 0.0, np.zeros(2)
    for i, tdeg in enumerate((0.0,) + turns_deg):
        h += math.radians(tdeg)
        p = p + np.array([math.sin(h), math.cos(h)])
        pts[f"p{i + 1}"] = (float(p[0]), float(p[1]), 0.0)
    return pts


@pytest.mark.parametrize("turns, text, verdict", [
    # 50 then 15 (< 20 deg: breaks the sum) then 30: no 90 summed
    ((50, 15, 30), "turn sharply right .", "false"),
    # 50, 20.5, 30: summed 100.5 from the first
    ((50, 20.5, 30), "turn sharply right .", "true"),
    # 50 then 45 summed: 95, sharp
    ((50, 45), "turn sharply right .", "true"),
    # 50 right then 45 left: no sum across the change of way
    ((50, -45), "turn sharply right .", "false"),
    ((-50, -45), "turn sharply left .", "true"),
])
def test_turns_summed_over_consecutive_changes(turns, text, verdict):
    pts = _turn_path(*turns)
    t = hand_truth(pts)
    (c,) = one(t, text, path=tuple(pts), heading=0.0)
    assert c.verdict == verdict, c


@pytest.mark.parametrize("zs, text, verdict, rise", [
    ((0, 0, 1.0), "walk up the stairs .", "true", 1.0),         # exactly 1 m
    ((0, 0.9), "walk up the stairs .", "false", 0.9),
    ((0, 1.5), "walk up the stairs .", "true", 1.5),
    ((0, 1.5), "walk up the two flights of stairs .", "false", 1.5),
    ((0, 2.7), "walk up the two flights of stairs .", "true", 2.7),
    ((1.0, 0.4), "walk down the stairs .", "false", 0.6),
    ((1.0, 0.0), "walk up the stairs .", "false", 1.0),
    ((2.0, 1.0), "walk down the stairs .", "true", 1.0),
    ((2.0, 3.5), "go upstairs .", "true", 1.5),
])
def test_stairs_against_the_height_change(zs, text, verdict, rise):
    pts = {f"s{i}": (0, 2 * i, z) for i, z in enumerate(zs)}
    t = hand_truth(pts)
    (c,) = one(t, text, path=tuple(pts))
    direction = "down" if "down" in text else "up"
    if verdict == "true":
        assert (c.verdict, c.evidence) == ("true", {"direction": direction, "rise_m": rise, "at": "s0", "index": 0})
    else:
        what = "a floor" if "flights" in text else "stairs"
        assert (c.verdict, c.evidence) == ("false", {"direction": direction, "rise_m": rise,
                                                     "reason": f"the route does not go {direction} {what}"})


def test_stairs_out_of_order_and_reached():
    # s0 s1 s2 climb 1.5 m at s0 -> s1; a hallway at s2 told first
    pts = {"s0": (0, 0, 0), "s1": (0, 2, 1.5), "s2": (0, 4, 1.5)}
    t = hand_truth(pts, rooms={"s0": ("K",), "s1": ("K",), "s2": ("H",)}, types={"K": "kitchen", "H": "office"},
                   kinds={"s0": "room", "s1": "room", "s2": "room", "st": "stairs"}, neighbours={"s1": ("st",)})
    assert one(t, "walk into the office and walk up the stairs .", path=("s0", "s1", "s2")) == [
        C("enter", (1, 4), "true", room="office", room_id="H", at="s2", index=2),
        C("stairs", (6, 9), "false", direction="up", rise_m=1.5, reason="out of order", only_at=["s0"])]
    # "until you reach the stairs": s1 is next to the stairs viewpoint st
    assert one(t, "walk until you reach the stairs .", path=("s0", "s1", "s2")) == [
        C("stairs", (3, 6), "true", at="s1", index=1)]
    t.positions["st"] = np.array([0.0, 3.0, 0.7])
    t.rooms["st"] = ("K",)
    assert one(t, "walk until you reach the stairs .", path=("s0", "st")) == [C("stairs", (3, 6), "true", at="st", index=1)]


# ------------------------------------------------------------------ _build_truth on stub worlds
class _Graph:
    def __init__(self, pos, nb):
        self.pos, self.nb = pos, nb
        self.viewpoints = list(pos)

    def position(self, v):
        return self.pos[v]

    def neighbors(self, v):
        return list(self.nb[v])


class _Room:
    def __init__(self, id, type, x0, x1, y0, y1):
        self.id, self.type, self.x0, self.x1, self.y0, self.y1 = id, type, x0, x1, y0, y1


class _Obj:
    def __init__(self, type, room, position, size, colour, material):
        self.type, self.room, self.position, self.size, self.colour, self.material = type, room, position, size, colour, material


class _Scene:
    def __init__(self, rooms, objects):
        self.rooms, self.objects = rooms, objects

    def room_at(self, p):
        return next((r for r in self.rooms if r.x0 <= p[0] < r.x1 and r.y0 <= p[1] < r.y1), None)


class _World:
    name = "stub"

    def __init__(self, pos, nb, scene=None, regions=None):
        self.g, self._scene, self._regions = _Graph(pos, nb), scene, regions

    def graph(self, scan):
        assert scan == "s1"
        return self.g

    def scene(self, scan):
        assert scan == "s1"
        return self._scene

    def regions(self, scan):
        assert scan == "s1"
        return self._regions


POS = {"a": (0.0, 0.0, 1.5), "b": (5.0, 1.0, 1.5), "c": (20.0, 20.0, 1.5)}
NB = {"a": ["b"], "b": ["a", "c"], "c": ["b"]}


def test_build_truth_of_region_labels():
    w = _World(POS, NB, regions={"a": "k", "b": "laundry_room"})       # a Matterport code, a label with "_"
    t = scene_truth(w, "s1")
    assert scene_truth(w, "s1") is t
    assert t.scan == "s1"
    assert {v: list(p) for v, p in t.positions.items()} == {v: list(p) for v, p in POS.items()}
    assert t.neighbours == {"a": ("b",), "b": ("a", "c"), "c": ("b",)}
    assert t.rooms == {"a": ("region:kitchen",), "b": ("region:laundry room",), "c": ()}
    assert t.room_types == {"region:kitchen": "kitchen", "region:laundry room": "laundry room"}
    assert t.kinds == {"a": None, "b": None, "c": None}
    assert (t.flooring, t.walls, t.footprint, t.objects) == ({}, {}, {}, [])
    assert (t.has_rooms, t.has_objects, t.has_appearance, t.has_kinds) == (True, False, False, False)
    t = _build_truth(_World(POS, NB, regions=None), "s1")
    assert t.rooms == {"a": (), "b": (), "c": ()} and t.room_types == {} and t.has_rooms is False


def test_build_truth_of_a_scene():
    w_sofa, d_sofa = OBJECTS["sofa"][:2]
    rooms = [_Room("R1", "kitchen", 0.0, 4.0, -1.0, 3.0), _Room("R2", "hallway", 4.0, 10.0, 0.0, 2.0)]
    objs = [_Obj("sofa", "R2", [6.0, 1.0, 0.4], [2 * w_sofa, 2 * d_sofa, 0.8], "red", "leather"),
            _Obj("toy", "R1", [1.0, 1.0, 0.1], [0.3, 0.3, 0.3], None, None)]
    t = _build_truth(_World(POS, NB, scene=_Scene(rooms, objs)), "s1")
    assert t.room_types == {"R1": "kitchen", "R2": "hallway"}
    assert t.footprint == {"R1": (4.0, 4.0), "R2": (6.0, 2.0)}
    assert t.rooms == {"a": ("R1",), "b": ("R2",), "c": ()}
    assert t.kinds == {"a": None, "b": None, "c": None}
    (s, k, p, size, col, mat, word), toy = t.objects
    assert (s, k, list(p), size, col, mat, word) == ("sofa", "R2", [6.0, 1.0, 0.4], (2 * w_sofa, 2 * d_sofa, 0.8), "red",
                                                      "leather", "large")      # 4x the nominal footprint
    assert isinstance(p, np.ndarray) and toy[0] == "toy" and toy[6] is None
    assert (t.has_rooms, t.has_objects, t.has_appearance, t.has_kinds) == (True, True, False, False)
    # a scene without rooms falls back to the region labels
    t = _build_truth(_World(POS, NB, scene=_Scene([], objs), regions={"c": "o"}), "s1")
    assert t.rooms == {"a": (), "b": (), "c": ("region:office",)} and len(t.objects) == 2


def test_build_truth_of_a_toy_house():
    world = load_world("toy")
    t = _build_truth(world, SCAN)
    assert t.scan == SCAN
    assert list(t.positions["v080"]) == [6.486, 8.197, 1.5]
    assert t.neighbours["v080"] == ("v010", "v011", "v036")
    assert t.rooms["v075"] == ("r04", "r01") and t.kinds["v075"] == "door" and t.kinds["v011"] == "room"
    assert t.room_types["r04"] == "bedroom" and t.room_types["stairs"] == "stairs"
    assert t.footprint["r00"] == (15.26, 1.782)                  # x 0 .. 15.26, y 0 .. 1.782
    assert t.footprint["r02"] == pytest.approx((9.842 - 8.061, 6.415 - 1.782))
    assert (t.flooring["r01"], t.walls["r01"], t.flooring["r04"], t.walls["r04"]) == ("wooden", "beige", "carpet", "beige")
    bed = next(o for o in t.objects if o[0] == "bed" and o[1] == "r04")
    assert (list(bed[2]), bed[3], bed[4], bed[5], bed[6]) == ([6.041, 2.9, 0.3], (1.757, 2.196, 0.6), "grey", "wooden", None)
    cab = next(o for o in t.objects if o[0] == "cabinet" and o[1] == "r09")
    assert cab[6] == "large"
    assert (t.has_rooms, t.has_objects, t.has_appearance, t.has_kinds) == (True, True, True, True)
    # a stairs viewpoint stands in the room "stairs"
    for scan in sorted({e.scan for e in world.episodes("val_unseen")}):
        from lana_explain.world.toy2 import toy2_house

        h = toy2_house(world, scan)
        st = [v for v in h.graph.viewpoints if h.info[v].kind == "stairs"]
        if st:
            tt = _build_truth(world, scan)
            assert tt.rooms[st[0]] == ("stairs",) and tt.kinds[st[0]] == "stairs"
            other = next(v for v in h.graph.viewpoints if h.info[v].kind == "room")
            assert tt.rooms[other] == tuple(h.info[other].rooms)
            break
    else:
        pytest.fail("no toy house with stairs")


def test_room_type_and_object_mentions():
    assert room_type(None) is None
    assert room_type("k") == "kitchen" and room_type("laundry_room") == "laundry room" and room_type("x") == "gym"
    assert room_type("tv_room") == "tv room"
    assert object_mentions("walk past the sofa into the kitchen near two armchairs".split()) == [(3, "sofa"), (9, "armchair")]


# ------------------------------------------------------------------ the parser through its claims
@pytest.mark.parametrize("text, expected", [
    # "B after you A" tells A first; not after "right" / "just", nor "after you enter / reach"
    ("walk down the hallway after you walk out of the bedroom .", [("pass", "true"), ("exit", "true")]),
    ("walk down the hallway just after you walk out of the bedroom .", [("pass", "true"), ("exit", "false")]),
    ("walk out of the bedroom after you reach the bathroom .", [("exit", "true"), ("enter", "true")]),
    ("walk out of the bedroom after you walk into the bathroom .", [("exit", "false"), ("enter", "true")]),
    # sides: up to four filler words between the object and the side
    ("walk with the bed right .", [("object", "true")]),
    ("walk with the bed to your right .", [("object", "true"), ("side", "true")]),
    ("walk with the bed is on your right .", [("object", "true"), ("side", "true")]),
    ("walk with the bed at your right .", [("object", "true"), ("side", "true")]),
    ("walk with the bed off to your right .", [("object", "true"), ("side", "true")]),
    ("walk with the bed just on the right .", [("object", "true"), ("side", "true")]),
    ("walk with the bed is just off to your right .", [("object", "true"), ("side", "true")]),
    ("walk with the bed is just off to the your right .", [("object", "true")]),
])
def test_tell_order_and_sides_through_verdicts(truth, text, expected):
    assert [(c.kind, c.verdict) for c in claims(truth, text)] == expected


@pytest.mark.parametrize("text, span, direction, full", [
    ("go downstairs .", (1, 2), "down", False),
    ("go upstairs .", (1, 2), "up", False),
    ("take the stairs down .", (2, 4), "down", False),
    ("climb both flights of stairs .", (0, 5), "up", True),
    ("walk up the two flights of stairs .", (1, 7), "up", True),
    ("go up and take the stairs .", (1, 6), "up", False),
    ("take the stairs all the way down .", (2, 7), "down", False),
    ("go up the stairs , then down .", (1, 4), "up", False),
    ("take the stairs and go down .", None, None, None),
    ("take the stairs , down .", None, None, None),
    ("take the stairs then down .", None, None, None),
    ("take the stairs all of the way down .", None, None, None),
    ("up and then walk on past the stairs .", None, None, None),
])
def test_stairs_phrases_and_their_spans(truth, text, span, direction, full):
    cl = [c for c in claims(truth, text) if c.kind == "stairs"]
    if span is None:
        assert cl == []
    else:
        what = "a floor" if full else "stairs"
        assert cl == [C("stairs", span, "false", direction=direction, rise_m=0.0,
                        reason=f"the route does not go {direction} {what}")]


def test_final_rooms_entered_or_not_and_unknown_rooms():
    # a (K kitchen) -> b (doorway K / H) -> c (H office) -> d (G bedroom)
    pts = {"a": (0, 0, 0), "b": (0, 2, 0), "c": (0, 4, 0), "d": (0, 6, 0)}
    t = hand_truth(pts, rooms={"a": ("K",), "b": ("K", "H"), "c": ("H",), "d": ("G",)},
                   types={"K": "kitchen", "H": "office", "G": "bedroom"},
                   kinds={"a": "room", "b": "door", "c": "room", "d": "room"}, objects=[("sofa", "H", (1, 4, 0), POINT)])
    # the route starts in the kitchen: standing in its doorway is not "just inside" it (the office was entered)
    assert one(t, "stop just inside the kitchen .", path=("a", "b")) == [
        C("inside", (1, 5), "false", at="b", rooms=["kitchen", "office"])]
    # the office entered at b, then left for the bedroom: not inside it at the end
    assert one(t, "stop just inside the office .", path=("a", "b", "c", "d")) == [
        C("inside", (1, 5), "false", at="d", rooms=["bedroom"])]
    # "the room with the sofa": any room entered will do
    assert one(t, "stop just inside the room with the sofa .", path=("b", "c"))[0] == C(
        "inside", (1, 5), "true", at="c", rooms=["office"])
    # a last viewpoint in no room
    t = hand_truth(AB, rooms={"a": ("K",)})
    assert one(t, "wait in the doorway of the kitchen .") == [C("doorway", (3, 7), "false", at="b", kind="room", rooms=[])]


def test_attribute_of_the_room_instance_the_event_matched():
    # K1 tiled (at a), K2 stone (at b): "into the tiled kitchen" is K2, the one entered
    t = hand_truth(AB, rooms={"a": ("K1",), "b": ("K2",)}, types={"K1": "kitchen", "K2": "kitchen"},
                   flooring={"K1": "tiled", "K2": "stone"}, walls={"K1": "white"})
    assert one(t, "walk into the tiled kitchen .") == [
        C("enter", (1, 5), "true", room="kitchen", room_id="K2", at="b", index=1),
        C("flooring", (3, 4), "false", room_id="K2", said="tiled", actual="stone")]
    # K2's walls unknown
    assert one(t, "walk into the white kitchen .")[1] == C("walls", (3, 4), "unverifiable", reason="no walls known for K2")


def test_a_sloped_move_and_a_route_of_one_viewpoint():
    # the sloped move 0 -> 3 m with the object at z 3: within 2.5 m of its end only, still beside it
    t = hand_truth({"a": (0, 0, 0), "e": (0, 4, 3)}, objects=[("sofa", "K", (-1, 2, 3), POINT)])
    assert one(t, "walk with the sofa on your left .", path=("a", "e"))[1].evidence == {
        "object": {"type": "sofa", "room": "K"}, "move": 0, "offset_m": 1.0, "side": "left"}
    # no move: the stop faces the start heading (+y); the sofa at (1, 1) is 1 m away at 90 deg
    t = hand_truth(AB, objects=[("sofa", "K", (1, 1, 0), POINT)])
    assert one(t, "stop next to the sofa .", path=("b",)) == [
        C("stop_near", (1, 5), "true", object={"type": "sofa", "room": "K"}, distance_m=1.0, bearing_deg=90, at="b")]


def test_room_scores_objects_materials_and_sizes():
    # a (R1 office, tiled, no sofa), b (R2 study, stone, the sofa): "the tiled room with the sofa" scores 1 each,
    # the earlier wins
    t = hand_truth(AB, rooms={"a": ("R1",), "b": ("R2",)}, types={"R1": "office", "R2": "bedroom"},
                   flooring={"R1": "tiled", "R2": "stone"},
                   objects=[("sofa", "R2", (1, 1, 0), POINT), ("chair", "R1", (1, 0, 0), POINT, "red", "wooden", "large")])
    assert one(t, "the tiled room with the sofa .")[0] == C("room", (0, 3), "true", room="office", room_id="R1", at="a",
                                                            index=0)
    chair = {"type": "chair", "room": "R1", "colour": "red", "material": "wooden", "size": "large"}
    assert one(t, "the wooden chair .") == [C("object", (0, 3), "true", object=chair)]
    for text, said in (("the metal chair .", {"type": "chair", "material": "metal"}),
                       ("the small chair .", {"type": "chair", "size": "small"}),
                       ("the carpeted chair .", {"type": "chair", "material": "carpet"})):
        assert one(t, text) == [C("object", (0, 3), "false", said=said, reason="attributes differ", found=[chair])], text
    # a shape word says nothing of an object
    assert one(t, "the long chair .") == [C("object", (0, 3), "true", object=chair)]
    # no objects in the world: the room is still judged by its type
    t = hand_truth(AB)
    assert one(t, "the room with the sofa .") == [
        C("room", (0, 2), "true", room="kitchen", room_id="K", at="a", index=0),
        C("object", (3, 5), "unverifiable", reason="the world has no objects for this scan")]


def test_a_room_of_no_type_is_not_the_stairs_or_a_corridor():
    t = hand_truth({"a": (0, 0, 0), "b": (0, 2, 0), "c": (0, 4, 0)}, rooms={"a": ("S",), "b": ("H",), "c": ("K",)},
                   types={"S": "stairs", "H": "hallway", "K": "kitchen"}, objects=[("sofa", "K", (1, 4, 0), POINT)])
    # no piano anywhere: every room scores 0, the first non-corridor room (K at c) stands for it
    assert one(t, "the room with the piano .", path=("a", "b", "c"))[0] == C("room", (0, 2), "true", room="kitchen",
                                                                            room_id="K", at="c", index=2)


CAB = [C("object", (2, 4), "true", object=CAB9)]


@pytest.mark.parametrize("text, expected", [
    # texts cut short (no final punctuation): the parser stops at the last word
    ("walk into", []), ("walk into the", []), ("the red", []),
    ("walk into the bathroom", [C("enter", (1, 4), "true", room="bathroom", room_id="r09", at="v080", index=4)]),
    ("the bathroom with", [C("room", (0, 2), "true", room="bathroom", room_id="r09", at="v080", index=4)]),
    ("walk with the bed", [C("object", (2, 4), "true", object=BED)]),
    # a room without a determiner is named; a generic "room" is not
    ("walk into kitchen .", [C("enter", (1, 3), "false", room="kitchen", reason="no enter of a kitchen on the route",
                               route_rooms=ROUTE_ROOMS)]),
    ("walk into room with the toilet .",
     [C("object", (4, 6), "true", object={"type": "toilet", "room": "r09", "colour": "white", "material": "ceramic"})]),
    # "with" binds to rooms only
    ("the sofa with the lamp .",
     [C("object", (0, 2), "false", said={"type": "sofa"}, reason="not in a room the route reached"),
      C("object", (3, 5), "true", object={"type": "lamp", "room": "r04", "colour": "black", "material": "metal"})]),
    ("the large cabinet .", [C("object", (0, 3), "true", object=CAB9)]),
    # stairs and doors reached, passed, near
    ("walk near the stairs .", [C("stairs", (1, 4), "false", reason="the route never comes to the stairs")]),
    ("walk until you reach the stairs and turn left .",
     [C("stairs", (3, 6), "false", reason="the route never comes to the stairs"),
      C("turn", (7, 9), "true", size="plain", side="left", at="v022", index=0)]),
    ("walk through the doorway .", [C("door", (1, 4), "true", at="v075", index=2)]),
    ("walk near the door .", [C("door", (1, 4), "true", at="v075", index=2)]),
    # objects and stops: "to the cabinet" is an object; with a stop after it, a stop next to it
    ("walk to the cabinet .", CAB),
    ("stop by the cabinet .", [C("stop", (0, 1), "true", ended=True)] + CAB),
    ("walk to the cabinet and stop .",
     [C("stop_near", (1, 4), "true", object=CAB9, distance_m=0.86, bearing_deg=-16, at="v080"),
      C("stop", (5, 6), "true", ended=True)]),
    # "stop with the cabinet" (no side): one object claim
    ("stop with the cabinet .", [C("stop", (0, 1), "true", ended=True)] + CAB),
    # flooring materials: r09 marble, r01 wooden
    ("the marble bathroom .", [C("room", (0, 3), "true", room="bathroom", room_id="r09", at="v080", index=4),
                               C("flooring", (1, 2), "true", room_id="r09", flooring="marble")]),
    ("the stone hallway .", [C("room", (0, 3), "true", room="hallway", room_id="r01", at="v075", index=2),
                             C("flooring", (1, 2), "false", room_id="r01", said="stone", actual="wooden")]),
    ("the concrete hallway .", [C("room", (0, 3), "true", room="hallway", room_id="r01", at="v075", index=2),
                                C("flooring", (1, 2), "false", room_id="r01", said="concrete", actual="wooden")]),
    ("the wooden hallway .", [C("room", (0, 3), "true", room="hallway", room_id="r01", at="v075", index=2),
                              C("flooring", (1, 2), "true", room_id="r01", flooring="wooden")]),
    ("the carpet bedroom .", [C("room", (0, 3), "true", room="bedroom", room_id="r04", at="v022", index=0),
                              C("flooring", (1, 2), "true", room_id="r04", flooring="carpet")]),
])
def test_parser_edges_through_whole_claims(truth, text, expected):
    assert claims(truth, text) == expected


def test_out_of_order_lists_four_and_rises_keep_two_decimals():
    # flat s0..s5 then s6 1.234 m up: every one of s0..s5 starts a rise of 1.234 (>= 1 m)
    pts = {f"s{i}": (0, 2 * i, 1.234 if i == 6 else 0.0) for i in range(7)}
    rooms = {v: ("K",) for v in pts}
    rooms["s6"] = ("H",)
    t = hand_truth(pts, rooms=rooms, types={"K": "kitchen", "H": "office"})
    assert one(t, "walk into the office and walk up the stairs .", path=tuple(pts)) == [
        C("enter", (1, 4), "true", room="office", room_id="H", at="s6", index=6),
        C("stairs", (6, 9), "false", direction="up", rise_m=1.23, reason="out of order", only_at=["s0", "s1", "s2", "s3"])]
