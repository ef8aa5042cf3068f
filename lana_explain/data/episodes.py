"""Episodes: one instruction with its scan, reference path and start heading (R2R / R4R style).

R2R annotation files hold one entry per path with three instructions; an Episode is one
(path, instruction) pair with `instr_id = f"{path_id}_{k}"`. Toy episodes also carry the
sub-instruction <-> path-step alignment (like Fine-Grained R2R), kept for plausibility scores.
"""
from __future__ import annotations

import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Iterable, Mapping, Sequence

from ..files import atomic_write_json, read_json
from ..errors import DataError

__all__ = ["SubInstruction", "Episode", "load_r2r_annotations", "episodes_to_r2r", "write_r2r_annotations"]




@dataclass(frozen=True)
class SubInstruction:
    """A span of the instruction and the path steps it covers: path indices start..end, inclusive."""

    text: str
    start: int
    end: int

    def to_dict(self) -> dict:
        return {"text": self.text, "steps": [self.start, self.end]}

    @classmethod
    def from_dict(cls, d: Mapping) -> "SubInstruction":
        s, e = d["steps"]
        return cls(text=str(d["text"]), start=int(s), end=int(e))


@dataclass
class Episode:
    instr_id: str
    path_id: Any
    scan: str
    path: list[str]
    heading: float
    instruction: str
    distance: float | None = None
    sub_instructions: list[SubInstruction] | None = None
    extra: dict = field(default_factory=dict)

    @property
    def start(self) -> str:
        return self.path[0]

    @property
    def goal(self) -> str:
        return self.path[-1]

    def to_dict(self) -> dict:
        d = {"instr_id": self.instr_id, "path_id": self.path_id, "scan": self.scan, "path": list(self.path),
             "heading": self.heading, "instruction": self.instruction, "distance": self.distance}
        if self.sub_instructions is not None:
            d["sub_instructions"] = [s.to_dict() for s in self.sub_instructions]
        if self.extra:
            d["extra"] = self.extra
        return d

    @classmethod
    def from_dict(cls, d: Mapping) -> "Episode":
        subs = d.get("sub_instructions")
        return cls(instr_id=str(d["instr_id"]), path_id=d["path_id"], scan=str(d["scan"]), path=list(d["path"]),
                   heading=float(d["heading"]), instruction=str(d["instruction"]), distance=d.get("distance"),
                   sub_instructions=[SubInstruction.from_dict(s) for s in subs] if subs is not None else None,
                   extra=dict(d.get("extra") or {}))


_REQUIRED = {"scan": str, "path_id": (int, str), "path": list, "heading": (int, float), "instructions": list}


def _parse_entry(entry: Any, i: int, source: str) -> list[Episode]:
    if not isinstance(entry, dict):
        raise DataError(f"{source}: entry {i} is a {type(entry).__name__}, expected an object")
    for key, typ in _REQUIRED.items():
        if key not in entry:
            raise DataError(f"{source}: entry {i} (path_id {entry.get('path_id')!r}) has no field {key!r}")
        if not isinstance(entry[key], typ) or isinstance(entry[key], bool):
            raise DataError(f"{source}: entry {i} (path_id {entry.get('path_id')!r}) field {key!r} "
                            f"is a {type(entry[key]).__name__}")
    path = entry["path"]
    if not path or not all(isinstance(v, str) for v in path):
        raise DataError(f"{source}: path_id {entry['path_id']} field 'path' must be a non-empty list of viewpoint ids")
    instrs = entry["instructions"]
    if not all(isinstance(s, str) for s in instrs):
        raise DataError(f"{source}: path_id {entry['path_id']} field 'instructions' must hold strings")
    subs_all = entry.get("sub_instructions")
    out = []
    for k, text in enumerate(instrs):
        subs = None
        if subs_all is not None:
            try:
                subs = [SubInstruction.from_dict(s) for s in subs_all[k]]
            except (KeyError, IndexError, TypeError, ValueError):
                raise DataError(f"{source}: path_id {entry['path_id']} field 'sub_instructions'[{k}] is malformed") from None
        out.append(Episode(
            instr_id=f"{entry['path_id']}_{k}", path_id=entry["path_id"], scan=entry["scan"], path=list(path),
            heading=float(entry["heading"]), instruction=text,
            distance=float(entry["distance"]) if entry.get("distance") is not None else None,
            sub_instructions=subs,
            extra={k2: entry[k2] for k2 in ("joined_from",) if k2 in entry},
        ))
    return out


def load_r2r_annotations(path: str | os.PathLike) -> list[Episode]:
    """Read an R2R/R4R annotation JSON file into episodes, one per instruction."""
    path = Path(path)
    data = read_json(path, "annotation file", DataError)
    if not isinstance(data, list):
        raise DataError(f"{path}: expected a list of path entries, found a {type(data).__name__}")
    episodes: list[Episode] = []
    for i, entry in enumerate(data):
        episodes.extend(_parse_entry(entry, i, str(path)))
    ids = [e.instr_id for e in episodes]
    if len(set(ids)) != len(ids):
        dup = next(x for x in ids if ids.count(x) > 1)
        raise DataError(f"{path}: instr_id {dup} occurs twice (path_id repeated)")
    return episodes


def episodes_to_r2r(episodes: Iterable[Episode]) -> list[dict]:
    """Group episodes back into R2R path entries (one per path_id, instructions in k order)."""
    groups: dict[Any, list[Episode]] = {}
    for e in episodes:
        groups.setdefault(e.path_id, []).append(e)
    out = []
    for pid, eps in groups.items():
        eps = sorted(eps, key=lambda e: int(str(e.instr_id).rsplit("_", 1)[-1]))
        first = eps[0]
        entry = {"distance": first.distance, "scan": first.scan, "path_id": pid, "path": list(first.path),
                 "heading": first.heading, "instructions": [e.instruction for e in eps]}
        if all(e.sub_instructions is not None for e in eps):
            entry["sub_instructions"] = [[s.to_dict() for s in e.sub_instructions] for e in eps]
        if first.extra.get("joined_from") is not None:
            entry["joined_from"] = first.extra["joined_from"]
        out.append(entry)
    return out


def write_r2r_annotations(path: str | os.PathLike, episodes: Sequence[Episode]) -> Path:
    return atomic_write_json(path, episodes_to_r2r(episodes))
