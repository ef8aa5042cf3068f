"""The validation layer at the readers' boundary: pydantic schemas of the JSON files the toolkit reads.

Every reader parses its file (`files.read_json`), validates the parsed value against one schema here
with `validate(...)`, and only then builds its objects, so nothing is half-loaded. The schemas are
strict: a flag must be a JSON boolean (the string "false" is refused, not read as true), an integer is
not a float, a number must be finite (NaN and Infinity are refused), and a string is not a number.
A `ValidationError` becomes the reader's own error (`WorldError`, `DataError`, `CheckpointError`) naming
the file, the entry and its id, and the field.

pydantic's validator runs in compiled code: validating a 200 MB annotation file costs a fraction of
parsing it (see tests/test_bad_input.py::test_large_annotation_file_loads_in_seconds).
"""
from __future__ import annotations

from typing import Annotated, Any, Callable, Literal, Optional, Union

from pydantic import ConfigDict, Field, PlainValidator, StrictBool, StrictInt, TypeAdapter, ValidationError
from pydantic_core import PydanticCustomError
from typing_extensions import NotRequired, TypedDict

__all__ = ["validate", "ANNOTATIONS", "EPISODE", "CONNECTIVITY", "REGIONS", "SCENE", "METADATA", "SCAN_ID_PATTERN"]

_STRICT = ConfigDict(strict=True, allow_inf_nan=False)

NonEmptyStr = Annotated[str, Field(min_length=1)]
Finite = Annotated[float, Field(allow_inf_nan=False)]
NonNegative = Annotated[float, Field(ge=0.0, allow_inf_nan=False)]
Count = Annotated[int, Field(ge=0)]
# Matterport3D scan ids are 11 alphanumerics; toy scans are "toy_..."; no path separators, no leading dot.
SCAN_ID_PATTERN = r"^[A-Za-z0-9][A-Za-z0-9_.\-]*$"
ScanId = Annotated[str, Field(pattern=SCAN_ID_PATTERN)]


def _path_id(value: Any) -> Union[int, str]:
    if isinstance(value, bool) or not (isinstance(value, int) or (isinstance(value, str) and value)):
        raise PydanticCustomError("path_id_type", "Input should be an integer or a non-empty string")
    return value


# An integer or a non-empty string, one message for both (a Union would report each member's error).
PathId = Annotated[Any, PlainValidator(_path_id)]


# ---------------------------------------------------------------- annotations (R2R / R4R)
class SubInstructionEntry(TypedDict):
    __pydantic_config__ = _STRICT  # type: ignore[misc]
    text: str
    steps: Annotated[list[Count], Field(min_length=2, max_length=2)]


class AnnotationEntry(TypedDict):
    """One path entry of R2R_{split}.json / R4R_{split}.json (unknown fields are ignored)."""

    __pydantic_config__ = _STRICT  # type: ignore[misc]
    scan: ScanId
    path_id: PathId
    path: Annotated[list[NonEmptyStr], Field(min_length=1)]
    heading: Finite
    instructions: Annotated[list[str], Field(min_length=1)]
    distance: NotRequired[Optional[NonNegative]]
    sub_instructions: NotRequired[Optional[list[list[SubInstructionEntry]]]]
    joined_from: NotRequired[Any]
    new_instructions: NotRequired[Any]          # FGR2R: sub-instructions as word lists, per instruction
    chunk_view: NotRequired[list[list[Annotated[list[int], Field(min_length=2, max_length=2)]]]]


ANNOTATIONS = TypeAdapter(list[AnnotationEntry])


class EpisodeEntry(TypedDict):
    """`Episode.to_dict()`: one instruction with its path (the toolkit's own episode record)."""

    __pydantic_config__ = _STRICT  # type: ignore[misc]
    instr_id: NonEmptyStr
    path_id: PathId
    scan: ScanId
    path: Annotated[list[NonEmptyStr], Field(min_length=1)]
    heading: Finite
    instruction: str
    distance: NotRequired[Optional[NonNegative]]
    sub_instructions: NotRequired[Optional[list[SubInstructionEntry]]]
    extra: NotRequired[Optional[dict[str, Any]]]


EPISODE = TypeAdapter(EpisodeEntry)


# ---------------------------------------------------------------- connectivity (Matterport3D)
class ConnectivityEntry(TypedDict):
    """One viewpoint of {scan}_connectivity.json (unknown fields are ignored)."""

    __pydantic_config__ = _STRICT  # type: ignore[misc]
    image_id: NonEmptyStr
    pose: Annotated[list[Finite], Field(min_length=16, max_length=16)]
    included: StrictBool
    unobstructed: list[StrictBool]
    visible: NotRequired[list[StrictBool]]
    height: NotRequired[Finite]


CONNECTIVITY = TypeAdapter(Annotated[list[ConnectivityEntry], Field(min_length=1)])

# ---------------------------------------------------------------- regions: {viewpoint: room label}
REGIONS = TypeAdapter(dict[NonEmptyStr, str], config=_STRICT)


# ---------------------------------------------------------------- scenes: {scan}_scene.json (toy geometry)
_ENTRY = ConfigDict(strict=True, allow_inf_nan=False, extra="forbid")
Positive = Annotated[float, Field(gt=0.0, allow_inf_nan=False)]
Point = Annotated[list[Finite], Field(min_length=3, max_length=3)]


class RoomEntry(TypedDict):
    __pydantic_config__ = _ENTRY  # type: ignore[misc]
    id: NonEmptyStr
    type: NonEmptyStr
    floor: StrictInt
    x0: Finite
    y0: Finite
    x1: Finite
    y1: Finite


class DoorEntry(TypedDict):
    __pydantic_config__ = _ENTRY  # type: ignore[misc]
    id: NonEmptyStr
    rooms: Annotated[list[NonEmptyStr], Field(min_length=2, max_length=2)]
    position: Point
    width: NotRequired[Positive]
    kind: NotRequired[Literal["door", "opening", "stairs"]]


class ObjectEntry(TypedDict):
    __pydantic_config__ = _ENTRY  # type: ignore[misc]
    id: NonEmptyStr
    type: NonEmptyStr
    room: NonEmptyStr
    position: Point
    size: NotRequired[Annotated[list[Positive], Field(min_length=3, max_length=3)]]
    colour: NotRequired[Optional[NonEmptyStr]]
    material: NotRequired[Optional[NonEmptyStr]]


class SceneEntry(TypedDict):
    """`Scene.to_dict()`: rooms, doors and objects of one house (unknown top-level fields are ignored)."""

    __pydantic_config__ = _STRICT  # type: ignore[misc]
    scan: ScanId
    rooms: list[RoomEntry]
    doors: list[DoorEntry]
    objects: list[ObjectEntry]


SCENE = TypeAdapter(SceneEntry)


# ---------------------------------------------------------------- checkpoint metadata.json
class CheckpointMetadata(TypedDict, total=False):
    """The fields of metadata.json the toolkit reads; any other field is the caller's own."""

    __pydantic_config__ = _STRICT  # type: ignore[misc]
    weights_sha256: Annotated[str, Field(pattern=r"^[0-9a-f]{64}$")]
    package_version: str
    torch_version: str
    recipe: str
    world: str
    seed: StrictInt
    training_steps: Count
    train_config: dict[str, Any]
    metrics: dict[str, Any]


METADATA = TypeAdapter(CheckpointMetadata)

# What a field must be, in words, for the messages (pydantic's own message follows in parentheses).
_HINTS = {
    "pose": "must be 16 numbers",
    "included": "must be true or false (a JSON boolean)",
    "unobstructed": "must be a list of true/false flags (JSON booleans)",
    "visible": "must be a list of true/false flags (JSON booleans)",
    "instructions": "must be a non-empty list of instruction strings",
    "path": "must be a non-empty list of viewpoint ids",
    "scan": "must be a scan id (letters, digits, '_', '-', '.'; no path separators)",
    "weights_sha256": "must be a sha256 digest (64 lower-case hex digits)",
}


def _field_path(loc: tuple) -> str:
    if not loc:
        return ""
    head, rest = loc[0], loc[1:]
    return repr(head) + "".join(f"[{p!r}]" for p in rest)


def _short(value: Any, limit: int = 60) -> str:
    try:
        text = repr(value)
    except RecursionError:          # a value nested deeper than repr can go
        return f"{describe_type(value)} nested too deeply to show"
    return text if len(text) <= limit else text[: limit - 3] + "..."


def validate(adapter: TypeAdapter, data: Any, source: str, error: type[Exception],
             label: Callable[[Any], str] | None = None) -> Any:
    """Validate `data` with `adapter`; on failure raise `error` naming `source`, the entry and the field.

    `label(key)` names the entry at the first position of the error's location (e.g. an index into a
    list of path entries → "entry 3 (path_id 7)"); without it the location is named as a field path.
    Only the first error is reported (the file is refused as a whole either way).
    """
    try:
        return adapter.validate_python(data)
    except ValidationError as exc:
        err = exc.errors(include_url=False)[0]
    except RecursionError:
        raise error(f"{source}: nested too deeply to validate") from None
    loc = tuple(err["loc"])
    where, loc = (label(loc[0]), loc[1:]) if label is not None and loc else ("", loc)
    head = f"{source}: {where}" if where else f"{source}:"
    if not loc and where:
        return _raise(error, f"{head}: {err['msg']}, got {_short(err.get('input'))}")
    if not loc:
        if err["type"] in ("list_type", "dict_type", "too_short"):
            return _raise(error, f"{head} {err['msg'].lower()}, found {describe_type(err.get('input'))}")
        return _raise(error, f"{head} {err['msg']} (got {_short(err.get('input'))})")
    if err["type"] == "missing":
        return _raise(error, f"{head} has no field {_field_path(loc)}")
    hint = _HINTS.get(loc[0]) if isinstance(loc[0], str) else None
    detail = f"{err['msg']}, got {_short(err.get('input'))}"
    text = f"field {_field_path(loc)} {hint} ({detail})" if hint else f"field {_field_path(loc)}: {detail}"
    return _raise(error, f"{head} {text}" if where else f"{source}: {text}")


def describe_type(value: Any) -> str:
    name = type(value).__name__
    return f"{'an' if name[0] in 'aeiou' else 'a'} {name}"


def _raise(error: type[Exception], message: str):
    raise error(message) from None


def entry_label(data: Any, id_field: str, id_name: str | None = None) -> Callable[[Any], str]:
    """A `label` for `validate` over a list of objects: "entry i (id_name ID)"."""
    id_name = id_name or id_field

    def label(i: Any) -> str:
        if isinstance(i, int) and isinstance(data, list) and 0 <= i < len(data):
            item = data[i]
            if isinstance(item, dict) and id_field in item:
                return f"entry {i} ({id_name} {_short(item[id_field], 40)})"
        return f"entry {i}"

    return label
