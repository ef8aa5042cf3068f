"""schema.validate's messages by hand: the file, the entry (by its id), the field path and pydantic's reason,
whole-document type errors, values cut at 60 characters, and documents nested too deeply."""
from __future__ import annotations

import pytest

from lana_explain.errors import DataError, WorldError
from lana_explain.schema import ANNOTATIONS, CONNECTIVITY, EPISODE, REGIONS, describe_type, entry_label, validate

GOOD = {"path_id": 7, "scan": "s1", "heading": 0.5, "path": ["a", "b"], "instructions": ["go"]}


def message(adapter, data, error=DataError, labelled=True):
    with pytest.raises(error) as info:
        validate(adapter, data, "f.json", error, entry_label(data, "path_id") if labelled else None)
    return str(info.value)


def test_a_document_of_the_wrong_type_says_what_it_found():
    assert message(ANNOTATIONS, {"a": 1}) == "f.json: input should be a valid list, found a dict"
    assert message(EPISODE, 5, labelled=False) == "f.json: input should be a valid dictionary, found an int"
    assert message(CONNECTIVITY, [], WorldError) == \
        "f.json: list should have at least 1 item after validation, not 0, found a list"
    from pydantic import TypeAdapter

    assert message(TypeAdapter(int), "x" * 70, labelled=False) == \
        "f.json: Input should be a valid integer, unable to parse string as an integer (got '" + "x" * 56 + "...)"
    assert [describe_type(v) for v in (1, "s", [], None, 1.5)] == ["an int", "a str", "a list", "a NoneType", "a float"]


def test_an_entry_is_named_by_its_index_and_id_and_the_field_by_its_path():
    assert message(ANNOTATIONS, [GOOD, dict(GOOD, instructions=["go", 3])]) == (
        "f.json: entry 1 (path_id 7) field 'instructions'[1] must be a non-empty list of instruction strings "
        "(Input should be a valid string, got 3)")
    assert message(ANNOTATIONS, [{"path_id": 3}]) == "f.json: entry 0 (path_id 3) has no field 'scan'"
    assert message(ANNOTATIONS, [[]]) == "f.json: entry 0: Input should be a valid dictionary, got []"
    assert message(ANNOTATIONS, [GOOD, 4]) == "f.json: entry 1: Input should be a valid dictionary, got 4"
    assert message(REGIONS, {"v1": 3}, WorldError, labelled=False) == \
        "f.json: field 'v1': Input should be a valid string, got 3"


def test_path_ids_scan_ids_and_long_values():
    assert message(ANNOTATIONS, [dict(GOOD, path_id=True)]) == \
        "f.json: entry 0 (path_id True) field 'path_id': Input should be an integer or a non-empty string, got True"
    assert message(ANNOTATIONS, [dict(GOOD, path_id="")]).endswith("an integer or a non-empty string, got ''")
    assert "must be a scan id (letters, digits, '_', '-', '.'; no path separators) (String should match pattern" in \
        message(ANNOTATIONS, [dict(GOOD, scan="../x")])
    long_id = message(ANNOTATIONS, [dict(GOOD, path_id="p" * 50, heading=None)])
    assert long_id.startswith("f.json: entry 0 (path_id '" + "p" * 36 + "...) field 'heading'")
    cut = message(ANNOTATIONS, [dict(GOOD, heading="y" * 100)])
    assert cut.endswith("got '" + "y" * 56 + "...") and len(cut.split("got ")[1]) == 60
    exact = message(ANNOTATIONS, [dict(GOOD, heading="z" * 58)])
    assert exact.endswith("got '" + "z" * 58 + "'")                 # 60 characters: not cut
    label = entry_label([GOOD], "path_id", "path")
    assert (label(0), label(1), label(-1), label("k")) == ("entry 0 (path 7)", "entry 1", "entry -1", "entry k")
    assert entry_label({"a": 1}, "path_id")(0) == "entry 0" and entry_label([{"x": 1}], "path_id")(0) == "entry 0"


def test_a_value_nested_too_deeply_is_refused_by_name():
    deep: list = []
    for _ in range(100_000):
        deep = [deep]
    with pytest.raises(DataError, match=r"^f.json: field 'v': Input should be a valid string, got a list nested too "
                                        r"deeply to show$"):
        validate(REGIONS, {"v": deep}, "f.json", DataError)


def test_a_document_nested_too_deeply_for_the_validator_is_refused_by_name(monkeypatch):
    class Deep:
        def validate_python(self, data):
            raise RecursionError("maximum recursion depth exceeded")

    with pytest.raises(DataError, match=r"^f.json: nested too deeply to validate$"):
        validate(Deep(), [], "f.json", DataError)
