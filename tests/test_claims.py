"""The claim checker (metrics/claims.py): hand-built reports with known verdicts on a toy house, every kind,
order cases, synonyms and attributes; agreement with the toy generator's own sentences; worlds without
ground truth give "unverifiable"."""
import math
import random

import pytest

from lana_explain.data.vocab import tokenize
from lana_explain.metrics.claims import LEXICON, check_words, room_mentions, scene_truth
from lana_explain.world import load_world

# toyhouse060 (val_unseen), the reference path of 30060013_0, facts read off the house:
#   v022, v023 in bedroom r04 (carpet, beige walls; a grey wooden bed at (6.04, 2.90), a red framed painting)
#   v075 the doorway bedroom r04 / hallway r01 (wooden floor, beige walls)
#   v011 in the hallway, v080 the doorway hallway / bathroom r09 (a brown wooden cabinet 0.86 m from v080's
#   footprint distance, a silver marble sink 3.25 m)
#   start heading 44.8 deg; moves: 0 deg (change -44.8, a slight left), 50.2 deg (+50.2, a slight right),
#   15.9 deg (-34.3), -10.3 deg (-26.2)
SCAN = "toyhouse060"
PATH = ["v022", "v023", "v075", "v011", "v080"]
HEADING = 0.7820626998879947


@pytest.fixture(scope="module")
def truth():
    return scene_truth(load_world("toy"), SCAN)


def verdicts(truth, text, path=PATH, ended=True):
    return [(c.kind, c.verdict) for c in check_words(tokenize(text), truth, path, HEADING, ended)]


def test_the_path_is_as_the_comment_says(truth):
    assert [sorted(truth.types_at(v)) for v in PATH] == [["bedroom"], ["bedroom"], ["bedroom", "hallway"],
                                                         ["hallway"], ["bathroom", "hallway"]]
    assert [truth.kinds[v] for v in PATH] == ["room", "room", "door", "room", "door"]
    assert truth.flooring["r04"] == "carpet" and truth.flooring["r01"] == "wooden"


def test_exit_is_true_only_once_the_route_has_left(truth):
    text = "walk out of the bedroom ."
    assert verdicts(truth, text, PATH[:2], ended=False) == [("exit", "false")]        # still inside
    assert verdicts(truth, text, PATH[:3], ended=False) == [("exit", "true")]         # on its threshold
    assert verdicts(truth, text, PATH[:4], ended=False) == [("exit", "true")]
    assert verdicts(truth, "walk out of the kitchen .") == [("exit", "false")]        # never in one


def test_enter_pass_and_rooms_by_synonym(truth):
    assert verdicts(truth, "walk down the corridor .") == [("pass", "true")]          # hallway
    assert verdicts(truth, "walk into the restroom .") == [("enter", "true")]         # bathroom, at v080
    assert verdicts(truth, "walk into the restroom .", PATH[:4], ended=False) == [("enter", "false")]
    assert verdicts(truth, "walk through the kitchen .") == [("pass", "false")]
    assert verdicts(truth, "walk into the bedroom .") == [("enter", "false")]          # it started there
    assert verdicts(truth, "the dining room .") == [("room", "false")]


def test_route_order(truth):
    # the hallway is reached at v075, the stay in the bedroom began at v022: told the other way round, false
    assert verdicts(truth, "walk down the hallway and walk out of the bedroom .") == [("pass", "true"), ("exit", "false")]
    assert verdicts(truth, "walk out of the bedroom and walk down the hallway .") == [("exit", "true"), ("pass", "true")]
    # "B after you A" tells A first
    assert verdicts(truth, "walk down the hallway after you walk out of the bedroom .") == [("pass", "true"),
                                                                                             ("exit", "true")]
    assert verdicts(truth, "walk into the bathroom and walk out of the bedroom .") == [("enter", "true"),
                                                                                        ("exit", "false")]


def test_flooring_walls_and_shape_of_the_room_named(truth):
    assert verdicts(truth, "walk down the wood floored hallway .") == [("pass", "true"), ("flooring", "true")]
    assert verdicts(truth, "walk down the carpeted hallway .") == [("pass", "true"), ("flooring", "false")]
    assert verdicts(truth, "walk out of the bedroom with the carpeted floor .") == [("exit", "true"), ("flooring", "true")]
    assert verdicts(truth, "walk out of the bedroom with the tiled floor .") == [("exit", "true"), ("flooring", "false")]
    assert verdicts(truth, "walk down the hallway with beige walls .") == [("pass", "true"), ("walls", "true")]
    assert verdicts(truth, "walk down the green hallway .") == [("pass", "true"), ("walls", "false")]
    assert verdicts(truth, "walk down the long hallway .") == [("pass", "true"), ("shape", "true")]   # 15.3 m
    assert verdicts(truth, "walk down the short hallway .") == [("pass", "true"), ("shape", "false")]


def test_objects_with_attributes_sides_and_stop_relations(truth):
    assert verdicts(truth, "pass the grey bed .") == [("pass", "true"), ("object", "true")] or \
        verdicts(truth, "pass the grey bed .")[-1] == ("object", "true")
    assert verdicts(truth, "the blue bed .") == [("object", "false")]                  # it is grey
    assert verdicts(truth, "the piano .") == [("object", "false")]                     # none in the house
    assert verdicts(truth, "the toilet .") == [("object", "true")]                     # r09 reached at v080
    assert verdicts(truth, "the toilet .", PATH[:4], ended=False) == [("object", "false")]
    # the bed lies 0.74 m right of the first move
    assert ("side", "true") in verdicts(truth, "walk with the bed on your right .")
    assert ("side", "false") in verdicts(truth, "walk with the bed on your left .")
    assert verdicts(truth, "stop next to the cabinet .") == [("stop", "true"), ("stop_near", "true")]
    assert verdicts(truth, "stop next to the white cabinet .") == [("stop", "true"), ("stop_near", "false")]
    assert verdicts(truth, "stop next to the sink .") == [("stop", "true"), ("stop_near", "false")]   # 3.25 m


def test_turns_by_direction_and_size(truth):
    assert verdicts(truth, "turn slightly left .") == [("turn", "true")]               # -44.8 at the start
    assert verdicts(truth, "turn right .") == [("turn", "true")]                       # +50.2 at v023
    assert verdicts(truth, "turn around .") == [("turn", "false")]
    assert verdicts(truth, "turn sharply left .") == [("turn", "false")]
    # one turn of the route backs one claim: the only right turn cannot back two
    assert verdicts(truth, "turn right and turn right .") == [("turn", "true"), ("turn", "false")]
    # order: the only right turn (v023) comes before the hallway (reached at v075); after it the route
    # turns left only (-34.3 then -26.2, summed -60.5: a plain left)
    assert verdicts(truth, "walk down the hallway and turn slightly right .") == [("pass", "true"), ("turn", "false")]
    assert verdicts(truth, "walk down the hallway and turn left .") == [("pass", "true"), ("turn", "true")]


def test_doors_reached_and_their_ordinals_left_unverifiable(truth):
    assert verdicts(truth, "walk until you reach the doorway .") == [("door", "true")]
    assert verdicts(truth, "walk until you reach the doorway .", PATH[:2], ended=False) == [("door", "false")]
    assert verdicts(truth, "take the second door on the left .") == [("door", "true"), ("door_order", "unverifiable")]
    assert verdicts(truth, "pass two doors on your right .") == [("door_order", "unverifiable")]


def test_stop_doorway_and_inside(truth):
    assert verdicts(truth, "stop .", ended=False) == [("stop", "false")]
    assert verdicts(truth, "wait in the doorway of the bathroom .") == [("stop", "true"), ("doorway", "true")]
    assert verdicts(truth, "wait in the doorway of the kitchen .") == [("stop", "true"), ("doorway", "false")]
    assert verdicts(truth, "stop in the doorway of the bathroom .", PATH[:4]) == [("stop", "true"), ("doorway", "false")]
    assert verdicts(truth, "stop just inside the bathroom .") == [("stop", "true"), ("inside", "true")]
    back = ["v011", "v075", "v023"]             # hallway -> the bedroom's doorway -> into the bedroom
    assert verdicts(truth, "stop just inside the bedroom .", back) == [("stop", "true"), ("inside", "true")]
    assert verdicts(truth, "stop in the doorway of the bedroom .", back) == [("stop", "true"), ("doorway", "false")]
    assert verdicts(truth, "stop in the doorway of the bedroom .", back[:2]) == [("stop", "true"), ("doorway", "true")]


def test_stairs_claims_against_the_height_change():
    world = load_world("toy")
    ep = next(e for e in world.episodes("val_unseen")
              if abs(world.graph(e.scan).position(e.path[-1])[2] - world.graph(e.scan).position(e.path[0])[2]) > 2.5)
    t = scene_truth(world, ep.scan)
    up = world.graph(ep.scan).position(ep.path[-1])[2] > world.graph(ep.scan).position(ep.path[0])[2]
    said, other = ("up", "down") if up else ("down", "up")
    out = lambda text: [(c.kind, c.verdict) for c in check_words(tokenize(text), t, ep.path, ep.heading, True)]  # noqa: E731
    assert out(f"walk {said} the two flights of stairs .") == [("stairs", "true")]
    assert out(f"walk {other} the stairs .") == [("stairs", "false")]
    flat = [v for v in ep.path[:2]]
    assert [(c.kind, c.verdict) for c in check_words(tokenize(f"walk {said} the stairs ."), t, flat, ep.heading,
                                                     False)] == [("stairs", "false")]


def test_the_generators_own_sentences_check_true_and_other_paths_do_not():
    """Agreement with the route facts: every toy instruction is measured on its house and path, so on its
    own path (and each prefix reference on its prefix) it must check true; on another path of the same
    house it must not."""
    world = load_world("toy")
    eps = world.episodes("val_unseen")[:240]
    own = bad = 0
    for e in eps:
        t = scene_truth(world, e.scan)
        jobs = [(e.instruction, e.path, True)]
        done = []
        for s in e.sub_instructions[:-1]:
            done.append(s.text)
            jobs.append((" ".join(done), e.path[: s.end + 1], False))
        for text, path, ended in jobs:
            own += 1
            bad += any(c.verdict == "false" for c in check_words(tokenize(text), t, path, e.heading, ended))
    assert own > 450 and bad / own <= 0.01, (bad, own)
    rng = random.Random(0)
    wrong = 0
    for e in eps:
        o = rng.choice([x for x in eps if x.scan == e.scan and x.path_id != e.path_id])
        wrong += any(c.verdict == "false" for c in check_words(tokenize(o.instruction), scene_truth(world, e.scan),
                                                                e.path, e.heading, True))
    assert wrong / len(eps) >= 0.85, wrong


def test_a_world_without_regions_or_objects_leaves_rooms_and_objects_unverifiable(r2r):
    world = r2r
    e = world.episodes("val_unseen")[0]
    t = scene_truth(world, e.scan)
    cl = check_words(tokenize("walk out of the bedroom past the sofa and turn left . stop in the doorway of the "
                              "kitchen ."), t, e.path, e.heading, True)
    kinds = {c.kind: c.verdict for c in cl}
    assert kinds["exit"] == kinds["object"] == kinds["doorway"] == "unverifiable"
    assert kinds["stop"] == "true" and kinds["turn"] in ("true", "false")


def test_room_mentions_use_the_shared_lexicon():
    assert room_mentions("walk down the hall to the entrance of the restroom".split()) == [(3, "hallway"), (9, "bathroom")]
    assert LEXICON[("entrance",)][0] == "cue"           # never a room
    assert LEXICON[("kitchen", "island")] == ("object", "island")


def test_turn_of_the_start_heading_is_measured_against_it(truth):
    # the same first move seen from a start heading 90 deg to its left is a right turn of 90 deg
    cl = check_words(tokenize("turn right ."), truth, PATH[:2], -math.pi / 2, False)
    assert [(c.kind, c.verdict) for c in cl] == [("turn", "true")]
    cl = check_words(tokenize("turn left ."), truth, PATH[:2], -math.pi / 2, False)
    assert [(c.kind, c.verdict) for c in cl] == [("turn", "false")]
    # from a heading 100 deg to the left: no slight turn (15-75), no turn around (>= 120), a sharp one (>= 90)
    for text in ("turn slightly right .", "bear right .", "turn around ."):
        cl = check_words(tokenize(text), truth, PATH[:2], math.radians(-100), False)
        assert [(c.kind, c.verdict) for c in cl] == [("turn", "false")], text
    cl = check_words(tokenize("turn sharply right ."), truth, PATH[:2], math.radians(-100), False)
    assert [(c.kind, c.verdict) for c in cl] == [("turn", "true")]


@pytest.mark.parametrize("name, plural", [("box", "boxes"), ("bench", "benches"), ("dish", "dishes"),
                                          ("shelf", "shelves"), ("library", "libraries"), ("tray", "trays"),
                                          ("glass", "glass"), ("coffee table", "coffee tables"), ("lamp", "lamps")])
def test_plural_of_object_names(name, plural):
    from lana_explain.metrics.claims import _plural

    assert _plural(name) == plural


@pytest.mark.parametrize("phrase, entry", [
    ("bed", ("object", "bed")), ("beds", ("object", "bed")), ("couches", ("object", "sofa")),
    ("commode", ("object", "toilet")), ("tv screen", ("object", "tv")),
    ("restroom", ("room", "bathroom")), ("hall", ("room", "hallway")), ("toilet room", ("room", "bathroom")),
    ("mudroom", ("room", "laundry room")), ("laundry", ("room", "laundry room")), ("garage", ("room", "garage")),
    ("gray", ("colour", "grey")), ("porcelain", ("material", "ceramic")), ("carpeted", ("floor_adj", "carpet")),
    ("wood floored", ("floor_adj", "wooden")), ("big", ("size", "large")), ("small", ("size", "small")),
    ("narrow", ("shape", "narrow")), ("area", ("generic_room", "area")), ("floors", ("floor_noun", "floors")),
    ("wall", ("walls_noun", "wall")), ("flight of stairs", ("stairs_noun", "flight of stairs")),
    ("steps", ("stairs_noun", "steps")), ("opening", ("door_noun", "opening")), ("three", ("number", "3")),
    ("five", ("number", "5")), ("last", ("ordinal", "last")), ("right", ("side", "right")),
    ("stand still", ("stop", "stand still")), ("that's it", ("stop", "that's it")), ("to", ("cue", "enter")),
    ("out of", ("cue", "exit")), ("past", ("cue", "pass")), ("starting in", ("cue", "start")),
    ("door to", ("cue", "doorway")), ("one step into", ("cue", "inside")), ("right by", ("cue", "near")),
    ("opposite", ("cue", "facing")), ("in between", ("cue", "between")), ("keeping", ("cue", "with")),
    ("a little", ("filler", "a little")), ("all the way", ("filler", "all the way")),
])
def test_the_lexicon_built_entry_by_entry(phrase, entry):
    """`_build_lexicon` run here (the module's LEXICON is built at import), against the entries its tables
    and override order give by hand: later `overwrite` tables win ("carpeted" is a floor adjective, not the
    material; "steps" the stairs, not an object; "to" a cue)."""
    from lana_explain.metrics.claims import _build_lexicon

    lex = _build_lexicon()
    assert lex[tuple(tokenize(phrase))] == entry
    assert lex == LEXICON


def test_the_lexicon_has_no_empty_or_unknown_entries():
    from lana_explain.metrics.claims import _build_lexicon

    lex = _build_lexicon()
    cats = {"object", "cue", "room", "stop", "material", "colour", "door_noun", "stairs_noun", "ordinal", "floor_adj",
            "number", "filler", "size", "shape", "generic_room", "floor_noun", "walls_noun", "side"}
    assert () not in lex and {c for c, _ in lex.values()} == cats
    assert ("stairs",) in lex and lex[("stairs",)][0] == "stairs_noun"      # never a room, never an object
    assert all(v for _, v in lex.values())
