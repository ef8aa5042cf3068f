"""Route reports: the agent's own words for the route so far, and how good they are.

A report at step t describes the route after the action a_t: cumulative (r_1..r_t) or one segment
(since the previous boundary: every `segment_every` steps, or where the region changes). A route that
has not ended is described without a STOP state (as a rollout's route so far); the report then should
claim no stop and name no room the route has not reached. `report_checks` says whether it does, and
`report_quality` turns reports over a split into the numbers of `lana-explain reports` (the same
functions the Explainer uses for every step).

Room mentions are found with a lexicon of room names (the world's region labels plus common synonyms);
stop claims by the words of `STOP_WORDS`. Both work on tokenised text (`data.vocab.tokenize`).
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Iterable, Sequence

import numpy as np

from ..agent.describe import Description, describe_states, path_observations, routes_states
from ..data.vocab import tokenize
from ..world.world import World
from .episode import Report

__all__ = ["STOP_WORDS", "ROOM_SYNONYMS", "RoomLexicon", "room_lexicon", "report_checks", "ReportChecks",
           "describe_routes", "segment_starts", "to_report", "prefix_references"]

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
    """A lexicon for the region labels of a world (unknown labels match as themselves)."""
    pairs: dict[tuple[str, ...], str] = {}
    for raw in set(labels):
        label = MATTERPORT_REGIONS.get(raw, raw).replace("_", " ")
        for name in ROOM_SYNONYMS.get(label, (label,)):
            pairs[tuple(tokenize(name))] = label
    return RoomLexicon(tuple(sorted(pairs.items(), key=lambda kv: -len(kv[0]))))


def world_lexicon(world: World, scans: Iterable[str]) -> RoomLexicon | None:
    labels = set()
    for s in scans:
        labels.update((world.regions(s) or {}).values())
    return room_lexicon(labels) if labels else None


@dataclass(frozen=True)
class ReportChecks:
    """Whether a report of a route that has not ended claims a stop or names an unreached room."""

    claims_stop: bool
    unvisited_rooms: tuple[str, ...]
    rooms_named: tuple[str, ...]


def report_checks(words: Sequence[str], visited_regions: Iterable[str | None], lexicon: RoomLexicon | None
                  ) -> ReportChecks:
    visited = {MATTERPORT_REGIONS.get(r, r).replace("_", " ") for r in visited_regions if r}
    named = tuple(label for _, label in lexicon.mentions(words)) if lexicon else ()
    return ReportChecks(claims_stop=any(w in STOP_WORDS for w in words),
                        unvisited_rooms=tuple(sorted({r for r in named if r not in visited})), rooms_named=named)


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


def describe_routes(speaker, world: World, scan_paths: Sequence[tuple[str, Sequence[str], float, bool]],
                    beam_size: int = 1, max_len: int | None = None) -> list[Description]:
    """The speaker's descriptions of routes (scan, viewpoints, start heading, ended-with-STOP)."""
    routes = [path_observations(world, scan, path, heading, stop=stopped) for scan, path, heading, stopped in scan_paths]
    states = routes_states(speaker.model, routes)
    return describe_states(speaker.model, speaker.vocab, states, beam_size=beam_size, max_len=max_len)


def to_report(d: Description, steps: tuple[int, int], mode: str, speaker: str | None = None) -> Report:
    return Report(text=d.text, words=list(d.words), log_probs=np.asarray(d.log_probs, np.float32),
                  route_attention=np.asarray(d.route_attention, np.float32), steps=[int(steps[0]), int(steps[1])],
                  mode=mode, speaker=speaker)


def prefix_references(episodes: Sequence, path_index: int) -> list[str]:
    """Reference texts for the reference-path prefix ending at viewpoint `path_index` (mid-route).

    For each instruction of the path whose alignment has a sub-instruction ending exactly there, the
    sub-instructions it covers, joined. Empty when no alignment has a boundary at `path_index`."""
    refs = []
    for e in episodes:
        subs = e.sub_instructions or []
        if any(s.end == path_index for s in subs) and path_index < len(e.path) - 1:
            refs.append(" ".join(s.text for s in subs if s.end <= path_index))
    return refs


def visited_regions(world: World, scan: str, path: Sequence[str]) -> list[str | None]:
    return [world.region(scan, vp) for vp in path]

