"""ExplainedEpisode: the plain-data contract between computing (the Explainer) and showing (viz, widgets).

One dataclass tree holds what a figure or a widget needs: the episode, the agent's identity, every
step (candidates with probabilities, STOP, the chosen action, entropy, the route report, attention
views, attributions), the trajectory, metrics and failure tags. It round-trips through JSON: arrays
are stored inline, exactly: up to `INLINE_LIST_MAX` values as a list (``{"__ndarray__": dtype, "shape": [...],
"data": [...]}``), larger ones as their little-endian bytes, zlib-compressed and base64-encoded
(``"zlib_b64"``), as float16 (``"stored": "float16"``) where every value is exactly a float16 (the attention
views, `attention.ATTENTION_PRECISION`); or, with ``save(path, arrays="npz")``, in an adjacent compressed
``.npz`` referenced by key. Files carry ``schema_version``; version 2 (every array a list) is read, and
any other version is refused by name.
"""
from __future__ import annotations

import base64
import binascii
import io
import zlib
import json
import math
import os
import types
import typing
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Any, Mapping

import numpy as np

from ..errors import DataError
from ..metrics.claims import Claim

__all__ = ["SCHEMA_VERSION", "SCHEMA", "AgentInfo", "EpisodeInfo", "Candidate", "Claim", "Report", "AttentionView",
           "Attribution", "FailureTag", "StepRecord", "ExplainedEpisode", "encode_value", "decode_value"]

SCHEMA = "lana_explain.explained_episode"
#: the values a claim's verdict and a failure tag's severity take
VERDICTS = ("true", "false", "unverifiable")
SEVERITIES = ("info", "minor", "major")
SCHEMA_VERSION = 3          # 2: Report.claims and Report.constrained (the guard beside the model's words);
                            # 3: arrays as compressed bytes, attention views as head means at float16 precision
#: the schema versions this code reads (2's arrays are lists, which 3 reads as well)
READ_VERSIONS = (2, 3)
#: arrays of at most this many values stay a readable list inline
INLINE_LIST_MAX = 16


# --------------------------------------------------------------------------- array <-> JSON
def encode_value(x: Any, arrays: dict[str, np.ndarray] | None = None, key: str = "a") -> Any:
    """JSON-ready form of x: dataclasses by field, ndarrays inline or into `arrays` (by `key`)."""
    if isinstance(x, np.ndarray):
        if arrays is not None:
            k = f"{key}#{len(arrays)}"
            arrays[k] = x
            return {"__npz__": k}
        if x.size <= INLINE_LIST_MAX or x.dtype.kind not in "biuf":
            return {"__ndarray__": str(x.dtype), "shape": list(x.shape), "data": x.reshape(-1).tolist()}
        stored = x.dtype
        if x.dtype == np.float32 and np.array_equal(x.astype(np.float16).astype(np.float32), x, equal_nan=True):
            stored = np.dtype(np.float16)
        raw = np.ascontiguousarray(x, dtype=stored.newbyteorder("<")).tobytes()
        return {"__ndarray__": str(x.dtype), "shape": list(x.shape), "stored": str(stored),
                "zlib_b64": base64.b64encode(zlib.compress(raw, 6)).decode("ascii")}
    if hasattr(x, "__dataclass_fields__"):
        return {f.name: encode_value(getattr(x, f.name), arrays, f"{key}.{f.name}") for f in fields(x)}
    if isinstance(x, dict):
        return {str(k): encode_value(v, arrays, f"{key}.{k}") for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [encode_value(v, arrays, f"{key}.{i}") for i, v in enumerate(x)]
    if isinstance(x, (np.floating, np.integer, np.bool_)):
        return x.item()
    return x


def decode_value(x: Any, arrays: Mapping[str, np.ndarray] | None = None, source: str = "file") -> Any:
    if isinstance(x, dict):
        if "__ndarray__" in x:
            try:
                if "zlib_b64" in x:
                    raw = zlib.decompress(base64.b64decode(x["zlib_b64"], validate=True))
                    stored = np.dtype(x.get("stored", x["__ndarray__"])).newbyteorder("<")
                    return np.frombuffer(raw, dtype=stored).astype(np.dtype(x["__ndarray__"])).reshape(x["shape"])
                return np.asarray(x["data"], dtype=np.dtype(x["__ndarray__"])).reshape(x["shape"])
            except (TypeError, ValueError, KeyError, zlib.error, binascii.Error) as exc:
                raise DataError(f"{source}: malformed inline array ({type(exc).__name__}: {exc})") from None
        if "__npz__" in x:
            if arrays is None or x["__npz__"] not in arrays:
                raise DataError(f"{source}: array {x['__npz__']!r} is missing from its .npz file")
            return np.asarray(arrays[x["__npz__"]])
        return {k: decode_value(v, arrays, source) for k, v in x.items()}
    if isinstance(x, list):
        return [decode_value(v, arrays, source) for v in x]
    return x


def _build(cls, d: Any, source: str):
    """cls(**d) with a named error for a missing or unknown field, or a value of the wrong type."""
    if not isinstance(d, dict):
        raise DataError(f"{source}: expected an object for {cls.__name__}, got {type(d).__name__}")
    names = {f.name for f in fields(cls)}
    unknown = set(d) - names
    if unknown:
        raise DataError(f"{source}: unknown field(s) {sorted(unknown)} in {cls.__name__}")
    hints = _hints(cls)
    for name, value in d.items():
        if not _is(value, hints[name]):
            raise DataError(f"{source}: {cls.__name__} field {name!r} must be {_describe(hints[name])}, "
                            f"got {_shown(value)}")
    try:
        return cls(**d)
    except TypeError as exc:
        raise DataError(f"{source}: {cls.__name__}: {exc}") from None


_HINTS: dict = {}


def _hints(cls) -> dict:
    if cls not in _HINTS:
        _HINTS[cls] = typing.get_type_hints(cls)
    return _HINTS[cls]


def _is(value: Any, hint: Any) -> bool:
    """Whether a decoded JSON value fits a field's annotation (bool is no number; floats are finite)."""
    origin, args = typing.get_origin(hint), typing.get_args(hint)
    if hint is Any:
        return True
    if origin in (typing.Union, types.UnionType):
        return any(_is(value, a) for a in args)
    if hint is type(None):
        return value is None
    if hint is bool:
        return isinstance(value, bool)
    if hint is int:
        return isinstance(value, int) and not isinstance(value, bool)
    if hint is float:
        return isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)
    if hint is str:
        return isinstance(value, str)
    if hint is np.ndarray:
        return isinstance(value, np.ndarray)
    if origin is list or hint is list:
        return isinstance(value, list) and (not args or all(_is(v, args[0]) for v in value))
    if origin is dict or hint is dict:
        return isinstance(value, dict) and (not args or all(_is(k, args[0]) and _is(v, args[1])
                                                            for k, v in value.items()))
    if isinstance(hint, type):
        return isinstance(value, hint)
    return True


def _describe(hint: Any) -> str:
    origin, args = typing.get_origin(hint), typing.get_args(hint)
    if origin in (typing.Union, types.UnionType):
        return " or ".join(_describe(a) for a in args)
    if hint is type(None):
        return "null"
    if origin in (list, dict):
        return f"a {origin.__name__} of " + ", ".join(_describe(a) for a in args)
    if hint in (list, dict):
        return {list: "a list", dict: "a dict (JSON object)"}[hint]
    return {bool: "true/false", int: "an integer", float: "a finite number", str: "a string",
            np.ndarray: "an array"}.get(hint, getattr(hint, "__name__", str(hint)))


def _shown(value: Any) -> str:
    text = repr(value)
    return f"{type(value).__name__} {text[:40] + '...' if len(text) > 40 else text}"


# --------------------------------------------------------------------------- the tree
@dataclass
class AgentInfo:
    """Who acted or spoke: name, recipe, checkpoint digest (sha256), training provenance and the agent's
    hesitation thresholds (`agent.calibration`; None where it has none)."""

    name: str
    recipe: str
    checkpoint_digest: str | None = None
    world: str | None = None
    seed: int | None = None
    training_steps: int | None = None
    hesitation: dict | None = None


@dataclass
class EpisodeInfo:
    """The instruction, its words as the agent read them, the reference path and the alignment."""

    instr_id: str
    scan: str
    path: list[str]
    heading: float
    instruction: str
    words: list[str]                        # tokens fed to E^l (after truncation to max_words)
    sub_instructions: list[dict] = field(default_factory=list)   # {"text", "steps": [s, e], "words": [a, b)}
    regions: dict[str, str] = field(default_factory=dict)        # viewpoint -> room label (where known)

    def sub_instruction_at(self, path_index: int) -> int | None:
        """Index of the sub-instruction that covers the move from reference viewpoint `path_index`."""
        for j, s in enumerate(self.sub_instructions):
            a, b = s["steps"]
            if a <= path_index < b or (j == len(self.sub_instructions) - 1 and path_index == b):
                return j
        return None


@dataclass
class Candidate:
    """One navigable candidate at a step: relative heading/elevation (radians) and its probability."""

    viewpoint: str
    rel_heading: float
    rel_elevation: float
    view_index: int
    prob: float
    logit: float
    distance: float                          # metres from the current viewpoint
    region: str | None = None


@dataclass
class Report:
    """The agent's own words for a route r_s..r_t: per-word log q_l and D^l attention over the steps.

    `text`/`words` are always the speaker's own decoding under the Explainer's policy. `claims` judge
    them against the world (never shaping them). `constrained`, only where a constrained decoding was
    asked for (the guard), holds its words beside them: {"text", "words", "changed_words": [indices
    into its words that differ from the model's]}; else None."""

    text: str
    words: list[str]
    log_probs: np.ndarray                    # (L,)
    route_attention: np.ndarray              # (L, T) head/layer mean, rows sum to 1
    steps: list[int]                         # [first, last] step described (0-based, inclusive)
    mode: str = "cumulative"                 # cumulative | segment | final
    speaker: str | None = None               # agent name when another agent speaks
    claims: list[Claim] = field(default_factory=list)
    constrained: dict | None = None
    route_attention_heads: np.ndarray | None = None   # (L, layers, heads, T) where requested

    @property
    def false_claims(self) -> list[Claim]:
        return [c for c in self.claims if c.verdict == "false"]

    def attention_view(self) -> "AttentionView":
        """D^l's cross-attention of the report's words over the route steps it describes, as a labelled
        view: (layer, head, word, step) where the heads were kept, else the mean (word, step); steps are
        labelled by their route states r_s..r_t."""
        t = self.route_attention.shape[1] if self.route_attention.ndim == 2 else 0
        labels = {"word": list(self.words), "step": [f"r_{self.steps[0] + j + 1}" for j in range(t)]}
        if self.route_attention_heads is not None and self.route_attention_heads.size:
            return AttentionView("report_route", np.transpose(self.route_attention_heads, (1, 2, 0, 3)),
                                 ["layer", "head", "word", "step"], labels)
        return AttentionView("report_route", self.route_attention, ["word", "step"], labels)


@dataclass
class AttentionView:
    """A named attention array with axis names and labels, e.g. axes ("layer", "head", "token", "word")."""

    name: str
    array: np.ndarray
    axes: list[str]
    labels: dict[str, list[str]] = field(default_factory=dict)

    @property
    def heads_kept(self) -> bool:
        """Whether each head's maps are here (else only their mean: the head axis is labelled "mean")."""
        return "head" in self.axes and self.labels.get("head") != ["mean"]

    def query_index(self, i: int) -> int:
        """The array's row of query i of the whole sequence (as the key axis labels it): i where every row is
        kept, else its place among the rows kept (the action tokens'); a row not kept is the package's error."""
        q, k = self.labels.get("query"), self.labels.get("key")
        if q is None or k is None or q == k:
            return i
        if not 0 <= i < len(k) or k[i] not in q:
            from ..errors import ConfigError

            raise ConfigError(f"attention view {self.name!r} keeps only the action tokens' query rows (row {i} asked): "
                              "explain with full_attention=True (--full-attention) for every row")
        return q.index(k[i])

    def reduced(self, layer: int | str = "mean", head: int | str = "mean") -> np.ndarray:
        """The (query, key) map of one layer/head, or their mean ("mean")."""
        if head != "mean" and "head" in self.axes and not self.heads_kept:
            from ..errors import ConfigError

            raise ConfigError(f"attention view {self.name!r} keeps only the mean over heads (head {head!r} asked): "
                              "explain with full_attention=True (--full-attention) for each head's maps")
        a = self.array
        if "layer" in self.axes:
            a = a.mean(0) if layer == "mean" else a[int(layer)]
        if "head" in self.axes:
            a = a.mean(0) if head == "mean" else a[int(head)]
        return a


@dataclass
class Attribution:
    """Captum scores of one target over interpretable features (words, views or route steps)."""

    method: str
    subject: str                             # words | views | route
    target: int                              # output index explained (candidate token / STOP / word)
    target_label: str
    baseline: str
    scores: np.ndarray                       # (n_features,)
    labels: list[str]
    target_value: float | None = None        # f(x) at the target
    baseline_value: float | None = None      # f(baseline) (path methods)
    delta: float | None = None               # IG convergence delta
    n_steps: int | None = None
    word: int | None = None                  # report word index for subject "route"
    objective: str = "logit"                 # what of the target is explained (attribution.OBJECTIVES)
    contrast: int | None = None              # the contrasted output (contrast:* objectives)
    contrast_label: str | None = None


@dataclass
class FailureTag:
    """One failure-mode tag with the steps it concerns and its evidence (numbers and text)."""

    kind: str
    steps: list[int]
    severity: str                            # info | minor | major
    evidence: dict
    message: str

    @property
    def step(self) -> int | None:
        return self.steps[0] if self.steps else None


@dataclass
class StepRecord:
    """Step t: where the agent is, what it could do, what it did and why, and what it says."""

    t: int
    viewpoint: str
    heading: float
    elevation: float
    region: str | None
    candidates: list[Candidate]
    stop_prob: float
    chosen: int                               # index into candidates; len(candidates) = STOP
    entropy: float
    margin: float                             # top-1 minus top-2 probability
    on_reference: bool
    action: str = ""                          # the chosen candidate's viewpoint, or "STOP"
    forced: bool = False                      # STOP imposed by the action budget (max_actions), not chosen
    report: Report | None = None
    attention: dict[str, AttentionView] = field(default_factory=dict)
    attributions: dict[str, Attribution] = field(default_factory=dict)

    @property
    def stopped(self) -> bool:
        return self.chosen == len(self.candidates)

    @property
    def chosen_viewpoint(self) -> str | None:
        return None if self.stopped else self.candidates[self.chosen].viewpoint

    @property
    def probs(self) -> np.ndarray:
        return np.array([c.prob for c in self.candidates] + [self.stop_prob], np.float32)

    @property
    def action_label(self) -> str:
        if self.stopped:
            return "STOP (action budget spent)" if self.forced else "STOP"
        return self.candidates[self.chosen].viewpoint


@dataclass
class ExplainedEpisode:
    """Everything the Explainer found about one agent on one episode; figures and widgets draw from it."""

    episode: EpisodeInfo
    agent: AgentInfo
    steps: list[StepRecord]
    trajectory: list[list]                    # R2R format [[viewpoint, heading, elevation], ...]
    stopped: bool
    metrics: dict
    failure_tags: list[FailureTag] = field(default_factory=list)
    final_report: Report | None = None        # the whole route described (with its STOP)
    world: str | None = None
    settings: dict = field(default_factory=dict)
    provenance: dict = field(default_factory=dict)   # features, training worlds, out-of-vocabulary share, warnings
    schema_version: int = SCHEMA_VERSION

    # ------------------------------------------------------------------ views
    @property
    def instr_id(self) -> str:
        return self.episode.instr_id

    @property
    def path(self) -> list[str]:
        return [p[0] for p in self.trajectory]

    @property
    def success(self) -> bool:
        return bool(self.metrics.get("success", 0.0))

    @property
    def warnings(self) -> list[str]:
        """What makes this explanation unlike any other result (synthetic features, another world)."""
        return list(self.provenance.get("warnings", []))

    def tags(self, kind: str | None = None) -> list[FailureTag]:
        return [t for t in self.failure_tags if kind is None or t.kind == kind]

    def to_submission(self) -> dict:
        return {"instr_id": self.instr_id, "trajectory": self.trajectory}

    def __repr__(self) -> str:
        kinds = ", ".join(t.kind for t in self.failure_tags) or "-"
        return (f"ExplainedEpisode({self.instr_id!r}, agent={self.agent.name!r}, steps={len(self.steps)}, "
                f"success={self.success}, tags=[{kinds}])")

    def _repr_html_(self) -> str:
        from .html import episode_html

        return episode_html(self)

    # --------------------------------------------------------------- storage
    def to_dict(self, arrays: dict[str, np.ndarray] | None = None) -> dict:
        d = encode_value(self, arrays)
        d["schema"] = SCHEMA
        d["instr_id"], d["scan"] = self.episode.instr_id, self.episode.scan   # convenience keys for readers
        return d

    @classmethod
    def from_dict(cls, d: Any, arrays: Mapping[str, np.ndarray] | None = None,
                  source: str = "ExplainedEpisode") -> "ExplainedEpisode":
        if not isinstance(d, dict):
            raise DataError(f"{source}: an ExplainedEpisode is a JSON object, got {type(d).__name__}")
        if d.get("schema") != SCHEMA:
            raise DataError(f"{source}: field 'schema' is {d.get('schema')!r}, not {SCHEMA!r}")
        version = d.get("schema_version")
        if version not in READ_VERSIONS or isinstance(version, bool):
            raise DataError(f"{source}: schema_version {version!r} is not supported by this lana_explain "
                            f"(it reads versions {', '.join(map(str, READ_VERSIONS))}); re-run the explanation "
                            "with this version")
        d = decode_value({k: v for k, v in d.items() if k not in ("schema", "instr_id", "scan")}, arrays, source)
        d["schema_version"] = SCHEMA_VERSION          # read into this version's classes: saved as this version
        try:
            d["episode"] = _build(EpisodeInfo, d["episode"], source)
            d["agent"] = _build(AgentInfo, d["agent"], source)
            d["steps"] = [_step(s, source) for s in d["steps"]]
            d["failure_tags"] = [_build(FailureTag, t, source) for t in d.get("failure_tags", [])]
            if d.get("final_report") is not None:
                d["final_report"] = _report(d["final_report"], source)
        except KeyError as exc:
            raise DataError(f"{source}: missing field {exc}") from None
        ep = _build(cls, d, source)
        _check_ranges(ep, source)
        return ep

    def to_json(self) -> str:
        return json.dumps(self.to_dict(), allow_nan=False, separators=(",", ":"))

    @classmethod
    def from_json(cls, text: str, source: str = "ExplainedEpisode") -> "ExplainedEpisode":
        try:
            d = json.loads(text)
        except (json.JSONDecodeError, RecursionError, ValueError) as exc:
            raise DataError(f"{source}: malformed JSON ({type(exc).__name__}: {exc})") from None
        return cls.from_dict(d, source=source)

    def save(self, path: str | os.PathLike, arrays: str = "inline") -> Path:
        """Write `path` (JSON); with arrays="npz" the arrays go to `path` with suffix .npz beside it."""
        from ..files import atomic_file, atomic_write_json

        path = Path(path)
        if arrays not in ("inline", "npz"):
            raise DataError(f"arrays must be 'inline' or 'npz', not {arrays!r}")
        store: dict[str, np.ndarray] | None = {} if arrays == "npz" else None
        d = self.to_dict(store)
        if store is not None:
            buf = io.BytesIO()
            np.savez_compressed(buf, **store)
            with atomic_file(path.with_suffix(".npz")) as tmp:
                tmp.write_bytes(buf.getvalue())
        return atomic_write_json(path, d)

    @classmethod
    def load(cls, path: str | os.PathLike) -> "ExplainedEpisode":
        from ..arguments import require_path
        from ..files import read_json

        path = require_path(path, "path", "ExplainedEpisode.load")
        _regular(path)
        d = read_json(path, "explained episode", DataError)
        npz = path.with_suffix(".npz")
        arrays = _read_npz(npz) if npz.exists() or npz.is_symlink() else None
        return cls.from_dict(d, arrays, source=str(path))


def _regular(path: Path) -> None:
    """Only regular files are opened (a FIFO or a device would hang or stream forever)."""
    import stat

    try:
        mode = path.stat().st_mode
    except OSError as exc:
        raise DataError(f"{path}: cannot be read ({exc.strerror or exc})") from None
    if not stat.S_ISREG(mode):
        raise DataError(f"{path}: is not a regular file")


def _read_npz(npz: Path) -> dict[str, np.ndarray]:
    """The arrays of an episode's .npz, each one's declared size checked against the memory budget before
    it is read; a malformed file is the package's error naming it."""
    import zipfile

    from ..resources import memory_budget_mb

    _regular(npz)
    budget = memory_budget_mb() * 2 ** 20
    try:
        with zipfile.ZipFile(npz) as zf:
            sizes = {i.filename: i.file_size for i in zf.infolist()}
        if sum(sizes.values()) > budget:
            raise DataError(f"{npz}: its arrays take {sum(sizes.values()) / 2 ** 20:.0f} MB unpacked, more than the "
                            f"memory budget of {budget / 2 ** 20:.0f} MB (LANA_EXPLAIN_MEMORY_MB)")
        with np.load(npz, allow_pickle=False) as z:
            return {k: z[k] for k in z.files}
    except DataError:
        raise
    except (OSError, ValueError, zipfile.BadZipFile, EOFError, KeyError) as exc:
        raise DataError(f"{npz}: not a readable .npz of arrays ({type(exc).__name__}: {exc})") from None


def _check_ranges(ep: "ExplainedEpisode", source: str) -> None:
    """Indices and lengths of a decoded episode against each other: steps numbered in order, every chosen
    action among its candidates (or STOP), report spans within the trajectory, one log-probability and one
    attention row per report word, claim spans within the words, one score per attribution label, finite
    metrics, trajectory entries [viewpoint, heading, elevation]."""
    def bad(what: str) -> DataError:
        return DataError(f"{source}: {what}")

    n = len(ep.trajectory)
    for i, p in enumerate(ep.trajectory):
        if not (isinstance(p, list) and len(p) == 3 and isinstance(p[0], str) and _is(p[1], float) and _is(p[2], float)):
            raise bad(f"trajectory entry {i} must be [viewpoint, heading, elevation], got {_shown(p)}")
    if len(ep.steps) > max(n, 1):
        raise bad(f"{len(ep.steps)} steps for a trajectory of {n} viewpoints")
    for tag in ep.failure_tags:
        if tag.severity not in SEVERITIES:
            raise bad(f"failure tag {tag.kind!r} has severity {tag.severity!r}, not one of {', '.join(SEVERITIES)}")
    for k, v in ep.metrics.items():
        if not _is(v, float):
            raise bad(f"metric {k!r} must be a finite number, got {_shown(v)}")
    reports = [(f"step {s.t}", s.report) for s in ep.steps if s.report is not None]
    reports += [("final report", ep.final_report)] if ep.final_report is not None else []
    for i, s in enumerate(ep.steps):
        if s.t != i:
            raise bad(f"step {i} says t = {s.t}")
        if not 0 <= s.chosen <= len(s.candidates):
            raise bad(f"step {i}: chosen {s.chosen} is neither a candidate (0..{len(s.candidates) - 1}) nor STOP "
                      f"({len(s.candidates)})")
        for key, a in s.attributions.items():
            if a.scores.ndim != 1 or len(a.scores) != len(a.labels):
                raise bad(f"step {i}: attribution {key!r} has {a.scores.size} scores for {len(a.labels)} labels")
    for where, r in reports:
        a, b = (r.steps + [None, None])[:2] if isinstance(r.steps, list) else (None, None)
        if len(r.steps) != 2 or not all(_is(x, int) for x in r.steps) or not 0 <= a <= b < max(n, 1):
            raise bad(f"{where}: report steps {r.steps!r} are not [first, last] within the trajectory of {n}")
        if len(r.log_probs) != len(r.words) or (r.route_attention.ndim != 2 and r.route_attention.size) \
                or (r.route_attention.size and r.route_attention.shape[0] != len(r.words)):
            raise bad(f"{where}: {len(r.words)} report words with {len(r.log_probs)} log-probabilities and route "
                      f"attention of shape {tuple(r.route_attention.shape)}")
        for c in r.claims:
            if c.verdict not in VERDICTS:
                raise bad(f"{where}: claim {c.kind!r} has verdict {c.verdict!r}, not one of {', '.join(VERDICTS)}")
            if not (isinstance(c.words, list) and len(c.words) == 2 and all(_is(x, int) for x in c.words)
                    and 0 <= c.words[0] <= c.words[1] <= len(r.words)):
                raise bad(f"{where}: claim {c.kind!r} spans words {c.words!r} of {len(r.words)}")


def _step(d: Any, source: str) -> StepRecord:
    if not isinstance(d, dict):
        raise DataError(f"{source}: a step must be an object")
    d = dict(d)
    d["candidates"] = [_build(Candidate, c, source) for c in d.get("candidates", [])]
    if d.get("report") is not None:
        d["report"] = _report(d["report"], source)
    d["attention"] = {k: _build(AttentionView, v, source) for k, v in d.get("attention", {}).items()}
    d["attributions"] = {k: _build(Attribution, v, source) for k, v in d.get("attributions", {}).items()}
    return _build(StepRecord, d, source)


def _report(d: Any, source: str) -> Report:
    if not isinstance(d, dict):
        raise DataError(f"{source}: a report must be an object")
    d = dict(d)
    d["claims"] = [_build(Claim, c, source) for c in d.get("claims", [])]
    return _build(Report, d, source)
