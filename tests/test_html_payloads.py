"""Every string of a record that reaches HTML is escaped (the ExplainedEpisode view, the StepExplorer, the
CompareWidget), and a payload in a field that is not a string is refused when the record is read: ipywidgets
sets innerHTML, so an unescaped `<img onerror>` in a tampered record would run in the notebook."""
from __future__ import annotations

import copy
import json

import ipywidgets as W
import pytest

from lana_explain.errors import DataError
from lana_explain.explain import Explainer, ExplainedEpisode
from lana_explain.widgets import CompareWidget, StepExplorer

PAYLOAD = '<img src=x onerror="alert(1)">'
#: strings the widgets look up in the world (a payload there is a bad id, refused elsewhere) or that name
#: the record's own structure
STRUCTURE = {"scan", "viewpoint", "path", "trajectory", "__ndarray__", "stored", "zlib_b64", "schema", "axes", "subject",
             "mode", "instr_id", "action", "world", "verdict", "severity"}


def _poison(x, key=None):
    if key in STRUCTURE:
        return x
    if isinstance(x, str):
        return x + PAYLOAD
    if isinstance(x, list):
        return [_poison(v, key) for v in x]
    if isinstance(x, dict):
        return {k: _poison(v, k) for k, v in x.items()}
    return x


def _html_of(widget) -> list[str]:
    out = []
    if isinstance(widget, W.HTML):
        out.append(widget.value)
    for child in getattr(widget, "children", ()):
        out += _html_of(child)
    return out


@pytest.fixture(scope="module")
def record(world, mt):
    ep = Explainer(mt, world, attention=False, attributions=("saliency",)).run(world.episodes("val_unseen")[5])
    d = json.loads(ep.to_json())
    d["provenance"]["warnings"] = ["features are synthetic"]
    return d


@pytest.mark.outcome("accepted")
def test_payloads_in_every_string_field_are_escaped_everywhere(record, world):
    ep = ExplainedEpisode.from_dict(_poison(copy.deepcopy(record)))
    assert PAYLOAD in ep.episode.instruction and PAYLOAD in ep.agent.name and PAYLOAD in ep.steps[1].report.text
    pages = [ep._repr_html_()]
    explorer = StepExplorer(ep, world)
    for t in range(len(ep.steps)):
        explorer.slider.value = t
        pages += _html_of(explorer)
    pages += _html_of(CompareWidget([ep, ep], world))
    text = "\n".join(pages)
    assert "<img" not in text and "onerror=\"" not in text
    assert text.count("&lt;img") >= 5                   # the payloads are there, as text


@pytest.mark.parametrize("path", [["steps", 0, "t"], ["steps", 0, "chosen"], ["steps", 1, "report", "steps"],
                                  ["metrics", "nav_error"], ["schema_version"], ["steps", 0, "entropy"],
                                  ["steps", 0, "candidates", 0, "prob"], ["failure_tags"],
                                  ["steps", 1, "report", "claims", 0, "verdict"]])
def test_a_payload_in_a_field_that_is_no_string_is_refused(record, path):
    d = copy.deepcopy(record)
    target = d
    for k in path[:-1]:
        target = target[k]
    target[path[-1]] = PAYLOAD
    with pytest.raises(DataError):
        ExplainedEpisode.from_dict(d, source="tampered")
