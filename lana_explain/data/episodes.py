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

from ..schema import describe_type
from ..files import as_path, atomic_write_json, gc_paused, read_json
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
        try:
            s, e = d["steps"]
            return cls(text=str(d["text"]), start=int(s), end=int(e))
        except (KeyError, TypeError, ValueError, OverflowError):
            raise DataError(f"sub-instruction {d!r:.80} must be {{'text': str, 'steps': [start, end]}}") from None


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
    def from_dict(cls, d: Mapping, source: str = "episode") -> "Episode":
        """Inverse of `to_dict`; a record of the wrong shape raises DataError naming `source` and the field."""
        from ..schema import EPISODE, validate

        if not isinstance(d, Mapping):
            raise DataError(f"{source}: an episode is an object, got a {type(d).__name__}")
        v = validate(EPISODE, dict(d), source, DataError)
        subs = v.get("sub_instructions")
        return cls(instr_id=v["instr_id"], path_id=v["path_id"], scan=v["scan"], path=list(v["path"]),
                   heading=v["heading"], instruction=v["instruction"], distance=v.get("distance"),
                   sub_instructions=[SubInstruction(s["text"], *s["steps"]) for s in subs] if subs is not None else None,
                   extra=dict(v.get("extra") or {}))


def _fgr2r_sub_instructions(entry: dict, where: str, n: int) -> list[list[dict]]:
    """FGR2R's alignment (Hong et al. 2020) as `sub_instructions`: per instruction, `new_instructions` holds
    its sub-instructions as word lists (a Python-literal string in the released files) and `chunk_view`
    the 1-based viewpoint range [first, last] of each; here 0-based path steps."""
    import ast

    words, views = entry["new_instructions"], entry["chunk_view"]
    try:
        if isinstance(words, str):
            words = ast.literal_eval(words)
        out = []
        for k, (ws, vs) in enumerate(zip(words, views, strict=True)):
            if len(ws) != len(vs):
                raise ValueError(f"instruction {k} has {len(ws)} sub-instructions and {len(vs)} view ranges")
            out.append([{"text": " ".join(w) if isinstance(w, list) else str(w), "steps": [int(a) - 1, int(b) - 1]}
                        for w, (a, b) in zip(ws, vs)])
    except (ValueError, TypeError, SyntaxError, MemoryError, RecursionError) as exc:
        raise DataError(f"{where}: fields 'new_instructions' / 'chunk_view' are not an FGR2R alignment "
                        f"({str(exc)[:120]})") from None
    for k, subs in enumerate(out):
        for j, s in enumerate(subs):
            a, b = s["steps"]
            if not 0 <= a <= b < n:
                raise DataError(f"{where}: field 'chunk_view'[{k}][{j}] is viewpoints {a + 1}..{b + 1}, outside the "
                                f"path's 1..{n}")
    return out


def _entry_episodes(entry: dict, i: int, source: str) -> list[Episode]:
    """Episodes of one validated path entry (see `schema.AnnotationEntry`); cross-field checks here."""
    pid, path, instrs = entry["path_id"], entry["path"], entry["instructions"]
    where = f"{source}: entry {i} (path_id {pid!r})"
    for k, text in enumerate(instrs):
        if not text.strip():
            raise DataError(f"{where}: instruction {k} (instr_id {pid}_{k}) is empty")
    subs_all = entry.get("sub_instructions")
    if subs_all is None and "chunk_view" in entry and "new_instructions" in entry:
        subs_all = _fgr2r_sub_instructions(entry, where, len(path))
    if subs_all is not None and len(subs_all) != len(instrs):
        raise DataError(f"{where}: field 'sub_instructions' has {len(subs_all)} lists for "
                        f"{len(instrs)} instructions")
    distance = entry.get("distance")
    extra = {"joined_from": entry["joined_from"]} if "joined_from" in entry else {}
    out = []
    for k, text in enumerate(instrs):
        subs = None
        if subs_all is not None:
            subs = []
            for j, s in enumerate(subs_all[k]):
                start, end = s["steps"]
                if not start <= end < len(path):
                    raise DataError(f"{where}: field 'sub_instructions'[{k}][{j}] covers steps {start}..{end}, "
                                    f"outside the path's steps 0..{len(path) - 1}")
                subs.append(SubInstruction(text=s["text"], start=start, end=end))
        out.append(Episode(instr_id=f"{pid}_{k}", path_id=pid, scan=entry["scan"], path=list(path),
                           heading=entry["heading"], instruction=text, distance=distance,
                           sub_instructions=subs, extra=dict(extra)))
    return out


def load_r2r_annotations(path: str | os.PathLike) -> list[Episode]:
    """Read an R2R/R4R annotation JSON file into episodes, one per instruction.

    The file is validated as a whole first (`schema.ANNOTATIONS`: types, finite numbers, non-empty
    paths and instruction lists), then each instruction id must be unique; any problem raises DataError
    naming the file, the entry, its path_id and the field. Linear in the file's size.
    """
    from ..schema import ANNOTATIONS, entry_label, validate

    path = as_path(path, "annotation file", DataError)
    with gc_paused():
        data = read_json(path, "annotation file", DataError)
        if not isinstance(data, list):
            raise DataError(f"{path}: expected a list of path entries, found {describe_type(data)}")
        entries = validate(ANNOTATIONS, data, str(path), DataError, entry_label(data, "path_id"))
        del data
        episodes: list[Episode] = []
        # instr_id = f"{path_id}_{k}" with k = 0, 1, ...: two instr_ids clash exactly when str(path_id) does
        seen: dict[str, int] = {}
        for i, entry in enumerate(entries):
            pid = str(entry["path_id"])
            first = seen.setdefault(pid, i)
            if first != i:
                raise DataError(f"{path}: instr_id {pid}_0 occurs twice (path_id {entry['path_id']!r} "
                                f"in entries {first} and {i})")
            episodes.extend(_entry_episodes(entry, i, str(path)))
    return episodes


def _instruction_index(e: Episode) -> tuple[int, str]:
    """k of instr_id "{path_id}_{k}" (instr_ids of another form sort after, by text)."""
    k = str(e.instr_id).rsplit("_", 1)[-1]
    return (int(k), "") if k.isascii() and k.isdigit() else (1 << 62, str(e.instr_id))


def episodes_to_r2r(episodes: Iterable[Episode]) -> list[dict]:
    """Group episodes back into R2R path entries (one per path_id, instructions in k order)."""
    groups: dict[Any, list[Episode]] = {}
    for e in episodes:
        groups.setdefault(e.path_id, []).append(e)
    out = []
    for pid, eps in groups.items():
        eps = sorted(eps, key=_instruction_index)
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
