"""Route reports: the agent's own words for the route so far, and how good they are.

A report at step t describes the route after the action a_t: cumulative (r_1..r_t) or one segment
(since the previous boundary: every `segment_every` steps, or where the region changes). A route that
has not ended is described without a STOP state (as a rollout's route so far); the report then should
claim no stop, and no report, ended or not, should name a room or an object the route has not reached. `report_checks` says whether it does, and
`report_quality` turns reports over a split into the numbers of `lana-explain reports` (the same
functions the Explainer uses for every step).

Room mentions are found with a lexicon of room names (the world's region labels plus common synonyms);
object mentions, where the world has a scene (toy houses), with one of the house's object types
(singular and plural; `world_objects`): an object is reached when it stands in a room that holds a
viewpoint of the route so far. Stop claims are the words of `STOP_WORDS`. All work on tokenised text
(`data.vocab.tokenize`).
"""
from __future__ import annotations

import weakref
from dataclasses import dataclass
from typing import Iterable, Sequence

import numpy as np
from tqdm.auto import tqdm

from ..agent.describe import Description, PhraseBans, describe_states, path_observations, routes_states
from ..data.vocab import tokenize
from ..world.world import World
from .episode import Report

__all__ = ["STOP_WORDS", "ROOM_SYNONYMS", "RoomLexicon", "room_lexicon", "report_checks", "ReportChecks",
           "describe_routes", "segment_starts", "to_report", "prefix_references", "report_quality", "world_lexicon",
           "guard_bans", "ObjectIndex", "world_objects"]

#: words that claim the agent has stopped / will stop
STOP_WORDS = frozenset({"stop", "stops", "stopping", "stopped", "halt", "wait", "waiting"})

#: region label -> further names for it (R2R/Matterport3D region categories and toy room types)
ROOM_SYNONYMS: dict[str, tuple[str, ...]] = {
    "bathroom": ("bathroom", "restroom", "washroom", "toilet room", "powder room"),
    "bedroom": ("bedroom", "bed room"),
    "closet": ("closet", "walk-in closet", "wardrobe room"),
    "dining room": ("dining room", "dining area"),
    "entryway": ("entryway", "entrance", "foyer", "lobby", "entry"),
    "garage": ("garage",),
    "hallway": ("hallway", "hall", "corridor"),
    "kitchen": ("kitchen",),
    "laundry room": ("laundry room", "laundry", "utility room", "mudroom"),
    "living room": ("living room", "lounge", "sitting room", "family room"),
    "office": ("office", "study"),
    "storeroom": ("storeroom", "storage room", "store room", "pantry"),
    "gym": ("gym", "exercise room", "workout room"),
    "stairs": ("stairs", "staircase", "stairway", "steps"),
}
#: Matterport3D region codes (house_segmentations) -> room names used above
MATTERPORT_REGIONS = {"a": "bathroom", "b": "bedroom", "c": "closet", "d": "dining room", "e": "entryway",
                      "h": "hallway", "k": "kitchen", "l": "living room", "o": "office", "r": "laundry room",
                      "s": "stairs", "g": "garage", "x": "gym", "u": "storeroom"}


@dataclass(frozen=True)
class RoomLexicon:
    """Multi-word room names (as token tuples) -> region label; longest match wins."""

    phrases: tuple[tuple[tuple[str, ...], str], ...]

    def mentions(self, words: Sequence[str]) -> list[tuple[int, str]]:
        """(word index, region label) of every room named in `words`."""
        out, i, n = [], 0, len(words)
        while i < n:
            for phrase, label in self.phrases:
                if tuple(words[i:i + len(phrase)]) == phrase:
                    out.append((i, label))
                    i += len(phrase)
                    break
            else:
                i += 1
        return out


def room_lexicon(labels: Iterable[str]) -> RoomLexicon:
    """A lexicon for the region labels of a world (unknown labels match as themselves).

    Deterministic: a name shared by two labels goes to the label it is (else to the first label in
    sorted order), never to whichever a set happens to iterate first."""
    names = sorted({MATTERPORT_REGIONS.get(raw, raw).replace("_", " ") for raw in labels})
    pairs: dict[tuple[str, ...], str] = {tuple(tokenize(label)): label for label in names}
    for label in names:
        for name in ROOM_SYNONYMS.get(label, (label,)):
            pairs.setdefault(tuple(tokenize(name)), label)
    return RoomLexicon(tuple(sorted(pairs.items(), key=lambda kv: (-len(kv[0]), kv[0]))))


def world_lexicon(world: World, scans: Iterable[str]) -> RoomLexicon | None:
    """Every known room name plus the region labels of `scans`; None for a world without regions."""
    labels = set()
    for s in scans:
        labels.update((world.regions(s) or {}).values())
    return room_lexicon(labels | set(ROOM_SYNONYMS)) if labels else None


@dataclass(frozen=True)
class ObjectIndex:
    """The objects of one house: names (singular, plural) -> object type, and the object types in the
    room of each viewpoint."""

    lexicon: RoomLexicon
    by_viewpoint: dict

    def reached(self, route: Iterable[str]) -> set[str]:
        """Object types in the rooms of the route's viewpoints."""
        out: set[str] = set()
        for v in route:
            out |= self.by_viewpoint.get(v, frozenset())
        return out


_OBJECT_INDEXES: "weakref.WeakKeyDictionary[World, dict]" = weakref.WeakKeyDictionary()


def world_objects(world: World, scan: str) -> ObjectIndex | None:
    """The ObjectIndex of `scan` (built once per world and scan), or None where the world has no scene
    (R2R without geometry)."""
    cache = _OBJECT_INDEXES.setdefault(world, {})
    if scan not in cache:
        cache[scan] = _object_index(world, scan)
    return cache[scan]


def _object_index(world: World, scan: str) -> ObjectIndex | None:
    scene = world.scene(scan)
    if scene is None or not scene.objects:
        return None
    rooms = {tuple(tokenize(name)) for names in ROOM_SYNONYMS.values() for name in names}
    types = sorted({o.type for o in scene.objects})
    pairs: dict[tuple[str, ...], str] = {}
    for t in types:
        for name in (t, _plural(t)):
            if tuple(tokenize(name)) not in rooms:         # "stairs" is a room name: the room guard has it
                pairs.setdefault(tuple(tokenize(name)), t)
    in_room: dict[str, set[str]] = {}
    for o in scene.objects:
        in_room.setdefault(o.room, set()).add(o.type)
    g = world.graph(scan)
    by_vp = {}
    for v in g.viewpoints:
        room = scene.room_at(g.position(v))
        by_vp[v] = frozenset(in_room.get(room.id, ())) if room is not None else frozenset()
    return ObjectIndex(RoomLexicon(tuple(sorted(pairs.items(), key=lambda kv: (-len(kv[0]), kv[0])))), by_vp)


def _plural(name: str) -> str:
    """English plural of an object name's last word (bench -> benches, shelf -> shelves, tv -> tvs)."""
    head, _, last = name.rpartition(" ")
    if last.endswith(("s", "x", "ch", "sh")):
        last = last if last.endswith("s") else last + "es"
    elif last.endswith("f"):
        last = last[:-1] + "ves"
    elif last.endswith("y") and last[-2:-1] not in ("a", "e", "i", "o", "u"):
        last = last[:-1] + "ies"
    else:
        last = last + "s"
    return f"{head} {last}" if head else last


@dataclass(frozen=True)
class ReportChecks:
    """What a report says that can be checked: a stop claim (false while its route has not ended), the rooms
    and objects it names, and those of them its route has not reached."""

    claims_stop: bool
    unvisited_rooms: tuple[str, ...]
    rooms_named: tuple[str, ...]
    unreached_objects: tuple[str, ...] = ()
    objects_named: tuple[str, ...] = ()


def report_checks(words: Sequence[str], visited_regions: Iterable[str | None], lexicon: RoomLexicon | None,
                  objects: ObjectIndex | None = None, route: Sequence[str] = ()) -> ReportChecks:
    """`objects` and `route` (the viewpoints so far) add the object check."""
    visited = {MATTERPORT_REGIONS.get(r, r).replace("_", " ") for r in visited_regions if r}
    named = tuple(label for _, label in lexicon.mentions(words)) if lexicon else ()
    things = tuple(label for _, label in objects.lexicon.mentions(words)) if objects else ()
    reached = objects.reached(route) if objects else set()
    return ReportChecks(claims_stop=any(w in STOP_WORDS for w in words),
                        unvisited_rooms=tuple(sorted({r for r in named if r not in visited})), rooms_named=named,
                        unreached_objects=tuple(sorted({o for o in things if o not in reached})), objects_named=things)


def segment_starts(regions: Sequence[str | None], moves: int, every: int | None) -> list[int]:
    """Start step of the segment each step 0..moves-1 belongs to.

    `regions[i]` is the region of the i-th viewpoint of the route; a segment closes after step t when it
    has `every` steps or when the move of step t enters another region.
    """
    starts, s = [], 0
    for t in range(moves):
        starts.append(s)
        changed = t + 1 < len(regions) and regions[t + 1] != regions[t] and regions[t] is not None
        if (every and t - s + 1 >= every) or changed:
            s = t + 1
    return starts


def guard_bans(vocab, lexicon: RoomLexicon | None, visited: Iterable[str | None], ended: bool,
               objects: ObjectIndex | None = None, route: Sequence[str] = ()) -> PhraseBans:
    """What a report may not say: a room its route has not visited or (with `objects` and the
    viewpoints of `route`) an object in none of its rooms, and, while the route has not ended, a stop
    claim; as word-id phrases for `describe_states(bans=...)`. Names of reached objects stay allowed
    where a banned one ends them."""
    ids = lambda phrase: tuple(vocab.stoi[w] for w in phrase) if all(w in vocab.stoi for w in phrase) else None  # noqa: E731
    seen = {MATTERPORT_REGIONS.get(r, r).replace("_", " ") for r in visited if r}
    out = [] if ended else [(vocab.stoi[w],) for w in sorted(STOP_WORDS) if w in vocab.stoi]
    for phrase, label in (lexicon.phrases if lexicon else ()):
        if label not in seen and ids(phrase):
            out.append(ids(phrase))
    allowed = []
    if objects is not None:
        reached = objects.reached(route)
        for phrase, label in objects.lexicon.phrases:
            if ids(phrase):
                (allowed if label in reached else out).append(ids(phrase))
    return PhraseBans(out, allowed)


def describe_routes(speaker, world: World, scan_paths: Sequence[tuple[str, Sequence[str], float, bool]],
                    beam_size: int = 1, max_len: int | None = None, lexicon: RoomLexicon | None = None,
                    guard: bool = False) -> list[Description]:
    """The speaker's descriptions of routes (scan, viewpoints, start heading, ended-with-STOP); with
    `guard`, under `guard_bans` (stop words allowed on the routes that have ended)."""
    routes = [path_observations(world, scan, path, heading, stop=stopped) for scan, path, heading, stopped in scan_paths]
    states = routes_states(speaker.model, routes)
    bans = [guard_bans(speaker.vocab, lexicon, visited_regions(world, scan, path), stopped, world_objects(world, scan), path)
            for scan, path, _, stopped in scan_paths] if guard else None
    return describe_states(speaker.model, speaker.vocab, states, beam_size=beam_size, max_len=max_len, bans=bans)


def to_report(d: Description, steps: tuple[int, int], mode: str, speaker: str | None = None,
              guarded: bool = False, heads: bool = False) -> Report:
    """A Report of a Description; `heads` keeps D^l's per-layer/head attention (L, layers, heads, T)."""
    return Report(text=d.text, words=list(d.words), log_probs=np.asarray(d.log_probs, np.float32),
                  route_attention=np.asarray(d.route_attention, np.float32), steps=[int(steps[0]), int(steps[1])],
                  mode=mode, speaker=speaker, guarded=guarded,
                  route_attention_heads=d.route_attention_heads if heads else None)


def prefix_references(episodes: Sequence, path_index: int) -> list[str]:
    """Reference texts for the reference-path prefix ending at viewpoint `path_index` (mid-route).

    For each instruction of the path whose alignment has a sub-instruction ending exactly there, the
    sub-instructions it covers (`agent.train.prefix_reference`, what D^l is trained on). Empty when no
    alignment has a boundary at `path_index`."""
    from ..agent.train import prefix_reference

    refs = []
    for e in episodes:
        if any(s.end == path_index for s in e.sub_instructions or []):
            ref = prefix_reference(e, path_index)
            if ref:
                refs.append(ref)
    return refs


def visited_regions(world: World, scan: str, path: Sequence[str]) -> list[str | None]:
    return [world.region(scan, vp) for vp in path]



def report_quality(agent, world: World, episodes: Sequence, *, speaker=None, batch_size: int = 32,
                   progress: bool = False, spice: bool = False, guard: bool = True) -> dict:
    """The numbers of `lana-explain reports` over `episodes`.

    Mid-route reports come from two sources, both described by `speaker` (default: the agent): the
    route so far at every step of the agent's own rollouts (when it follows) and every proper prefix of
    each reference path. For each: does it claim a stop, does it name a room the route has not visited
    (regions of the viewpoints so far), does it name an object in none of the rooms so far (where the
    world has a scene). Prefixes that end at a sub-instruction boundary are scored with
    BLEU-4 / CIDEr against the sub-instructions they cover (`prefix_references`); whole reference routes
    (ending with STOP) against their full instructions. Routes that ended (whole reference routes,
    the final reports of the own rollouts) are checked for rooms and objects too (`full_*`,
    `own_final_*`). `guard` (default, as the Explainer's `report_guard`) measures guarded decoding
    (`guard_bans`); `guard=False` what the decoder says unconstrained.
    """
    from ..metrics.language import language_metrics
    from .explainer import Explainer

    speaker = speaker or agent
    episodes = list(episodes)
    by_path: dict = {}
    for e in episodes:
        by_path.setdefault((e.scan, e.path_id), []).append(e)
    lex = world_lexicon(world, sorted({e.scan for e in episodes}))
    checks: list[tuple[str, ReportChecks]] = []
    prefix_hyp, prefix_refs = {}, {}
    # 1. the agent's own rollouts, reported step by step by the Explainer
    if "follow" in agent.tasks:
        ex = Explainer(agent, world, speaker=speaker, attention=False, report_guard=guard)
        for i in tqdm(range(0, len(episodes), batch_size), desc="reports: own rollouts", disable=not progress,
                      leave=False):
            for ep in ex.run_batch(episodes[i:i + batch_size], batch_size=batch_size):
                path = ep.path
                if ep.final_report is not None:
                    checks.append(("own_final", report_checks(ep.final_report.words, visited_regions(
                        world, ep.episode.scan, path), lex, world_objects(world, ep.episode.scan), path)))
                for s in ep.steps:
                    if s.stopped or s.report is None:
                        continue
                    so_far = path[: s.t + 2]
                    checks.append(("own", report_checks(s.report.words, visited_regions(world, ep.episode.scan, so_far),
                                                        lex, world_objects(world, ep.episode.scan), so_far)))
                    if so_far == ep.episode.path[: len(so_far)]:
                        refs = prefix_references(by_path[(ep.episode.scan, _path_id(ep, episodes))], len(so_far) - 1)
                        if refs:
                            prefix_hyp[f"own/{ep.instr_id}/{s.t}"] = s.report.text or "."
                            prefix_refs[f"own/{ep.instr_id}/{s.t}"] = refs
    # 2. reference paths: every proper prefix (no STOP) and the whole route (with STOP)
    jobs, keys = [], []
    for (scan, pid), eps in by_path.items():
        path, heading = eps[0].path, eps[0].heading
        for j in range(1, len(path) - 1):
            jobs.append((scan, path[: j + 1], heading, False))
            keys.append(("prefix", scan, pid, j))
        jobs.append((scan, path, heading, True))
        keys.append(("full", scan, pid, len(path) - 1))
    full_hyp, full_refs = {}, {}
    for i in tqdm(range(0, len(jobs), batch_size), desc="reports: reference paths", disable=not progress, leave=False):
        descs = describe_routes(speaker, world, jobs[i:i + batch_size], lexicon=lex, guard=guard)
        for (kind, scan, pid, j), d, job in zip(keys[i:i + batch_size], descs, jobs[i:i + batch_size]):
            key = f"{kind}/{scan}/{pid}/{j}"
            if kind == "full":
                full_hyp[key] = d.text or "."
                full_refs[key] = [e.instruction for e in by_path[(scan, pid)]]
                checks.append(("full", report_checks(d.words, visited_regions(world, scan, job[1]), lex,
                                                     world_objects(world, scan), job[1])))
                continue
            checks.append(("reference", report_checks(d.words, visited_regions(world, scan, job[1]), lex,
                                                      world_objects(world, scan), job[1])))
            refs = prefix_references(by_path[(scan, pid)], j)
            if refs:
                prefix_hyp[key] = d.text or "."
                prefix_refs[key] = refs
    pre = language_metrics(prefix_hyp, prefix_refs, spice=spice) if prefix_hyp else {}
    full = language_metrics(full_hyp, full_refs, spice=spice) if full_hyp else {}

    has_objects = any(world_objects(world, scan) for scan in {e.scan for e in episodes})

    def rates(source=None):          # None: every mid-route report (own and reference prefixes)
        cs = [c for s, c in checks if (s in ("own", "reference") if source is None else s == source)]
        if not cs:
            return None, None, None
        unvisited = float(np.mean([bool(c.unvisited_rooms) for c in cs])) if lex else None
        unreached = float(np.mean([bool(c.unreached_objects) for c in cs])) if has_objects else None
        return unvisited, float(np.mean([c.claims_stop for c in cs])), unreached

    u, st, ob = rates()
    out = {"agent": agent.name, "speaker": speaker.name, "guard": guard, "episodes": len(episodes),
           "reports": sum(1 for s, _ in checks if s in ("own", "reference")),
           "prefix_reports_scored": len(prefix_hyp), "prefix_bleu_4": pre.get("bleu_4"), "prefix_cider": pre.get("cider"),
           "unvisited_region_rate": u, "stop_claim_rate": st, "unreached_object_rate": ob,
           "full_routes": len(full_hyp), "full_bleu_4": full.get("bleu_4"), "full_cider": full.get("cider")}
    for source in ("own", "reference"):
        u, st, ob = rates(source)
        out[f"{source}_reports"] = sum(1 for s, _ in checks if s == source)
        out[f"{source}_unvisited_region_rate"], out[f"{source}_stop_claim_rate"] = u, st
        out[f"{source}_unreached_object_rate"] = ob
    for source in ("full", "own_final"):              # routes that ended: a stop is no false claim there
        u, _, ob = rates(source)
        out[f"{source}_unvisited_region_rate"], out[f"{source}_unreached_object_rate"] = u, ob
    return out


def _path_id(ep, episodes) -> object:
    for e in episodes:
        if e.instr_id == ep.instr_id and e.scan == ep.episode.scan:
            return e.path_id
    raise KeyError(ep.instr_id)
