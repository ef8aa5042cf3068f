"""report_truth's rates over constructed episodes, every count worked by hand: reports with no false claim,
claim precision, claims per report, reports that say nothing checkable, stale region entries (a missing
report between two equal ones is not staleness), disfluency, claims by kind and the guard's row."""
from __future__ import annotations

import numpy as np
import pytest

from lana_explain.explain.episode import AgentInfo, EpisodeInfo, ExplainedEpisode, Report, StepRecord
from lana_explain.explain.report_truth import is_disfluent, report_truth, truth_rows
from lana_explain.metrics.claims import Claim


def _report(text, verdicts=(), constrained=None):
    words = text.split()
    claims = [Claim(kind, [0, 1], verdict) for kind, verdict in verdicts]
    return Report(text, words, np.zeros(len(words)), np.zeros((len(words), 1)), [0, 0], claims=claims,
                  constrained=constrained)


def _episode(scan, path, regions, reports):
    """One step per report; the last step stops, the others move to the next viewpoint of `path`."""
    steps = []
    for t, rep in enumerate(reports):
        stop = t == len(reports) - 1
        steps.append(StepRecord(t=t, viewpoint=path[t], heading=0.0, elevation=0.0, region=regions.get(path[t]),
                                candidates=[], stop_prob=1.0, chosen=0 if stop else 1, entropy=0.0, margin=0.0,
                                on_reference=True, report=rep))
    info = EpisodeInfo(instr_id=f"{scan}_0", scan=scan, path=list(path), heading=0.0, instruction="go", words=["go"],
                       regions=regions)
    return ExplainedEpisode(episode=info, agent=AgentInfo("A", "mt"), steps=steps,
                            trajectory=[[v, 0.0, 0.0] for v in path], stopped=True, metrics={})


@pytest.fixture
def episodes():
    one = _episode("s1", ["a", "b", "c", "d", "e"], {"a": "r1", "b": "r1", "c": "r2", "d": "r2", "e": "r3"}, [
        _report("walk ahead .", [("turn", "true")]),                                  # t0: no entry counted
        _report("walk ahead .", [("turn", "true")]),                                  # t1: b -> c enters: stale
        _report("walk into the kitchen .", [("enter", "false"), ("room", "true")]),   # t2: c -> d, same region
        _report("walk into the kitchen kitchen .", [("enter", "true"), ("room", "unverifiable")]),  # t3: enters
        _report("stop .", [("stop", "true")], constrained={"text": "stop here", "words": ["stop", "here"],
                                                           "claims": [{"kind": "stop", "verdict": "false"}],
                                                           "changed_words": [1]}),
    ])
    two = _episode("s2", ["x"], {"x": "r1"}, [_report("go .")])
    three = _episode("s3", ["p", "q", "s", "u"], {"p": "r1", "q": "r1", "s": "r1", "u": "r2"},
                     [_report("go ."), None, _report("go ."), _report("stop .")])
    three.steps[3].report = None
    return [one, two, three]


def test_the_rates_by_hand(episodes):
    rt = report_truth(episodes)
    # reports: 5 + 1 + 2 = 8; with a false claim: one (t2 of the first)
    assert (rt["episodes"], rt["scans"], rt["reports"]) == (3, 3, 8)
    assert rt["true_rate"] == pytest.approx(7 / 8)
    assert rt["claim_precision"] == pytest.approx(5 / 6)            # 5 true, 1 false, 1 unverifiable
    assert rt["claims_per_report"] == pytest.approx(7 / 8)
    assert rt["empty_rate"] == pytest.approx(3 / 8)                 # "go ." three times
    assert rt["unverifiable_share"] == pytest.approx(1 / 7)
    # entering steps: first t1 (stale), first t3 (new words), third t2 (after a missing report: not stale)
    assert rt["region_entering_steps"] == 3 and rt["stale_rate"] == pytest.approx(1 / 3)
    assert rt["disfluent_rate"] == pytest.approx(1 / 8)
    zero = {"true": 0, "false": 0, "unverifiable": 0}
    assert rt["by_kind"] == {"enter": {**zero, "true": 1, "false": 1}, "room": {**zero, "true": 1, "unverifiable": 1},
                             "stop": {**zero, "true": 1}, "turn": {**zero, "true": 2}}
    assert list(rt["by_kind"]) == sorted(rt["by_kind"])
    guard = rt["constrained"]
    assert guard["reports"] == 1 and guard["true_rate"] == 0.0 and guard["changed_reports"] == 1.0
    assert guard["claim_precision"] == 0.0 and guard["stale_rate"] is None and guard["region_entering_steps"] == 0


def test_rows_per_step(episodes):
    rows = truth_rows(episodes[0])
    assert [r["entering"] for r in rows] == [None, True, False, True, None]
    assert [r["same_as_previous"] for r in rows] == [False, True, False, False, False]
    assert [r["words"] for r in rows] == [3, 3, 5, 6, 2] and [r["t"] for r in rows] == [0, 1, 2, 3, 4]
    assert [r["changed"] for r in rows] == [False] * 4 + [True]
    assert [r["t"] for r in truth_rows(episodes[0], constrained=True)] == [4]
    assert [r["same_as_previous"] for r in truth_rows(episodes[2])] == [False, False]


def test_no_reports_and_no_claims_give_none_not_zero():
    rt = report_truth([_episode("s", ["a"], {}, [None])])
    assert rt["reports"] == 0 and rt["true_rate"] is None and rt["claim_precision"] is None
    assert rt["claims_per_report"] is None and rt["stale_rate"] is None and "constrained" not in rt
    bare = report_truth([_episode("s", ["a"], {}, [_report("go .")])])
    assert bare["true_rate"] == 1.0 and bare["claim_precision"] is None and bare["empty_rate"] == 1.0
    assert bare["unverifiable_share"] is None and bare["claims_per_report"] == 0.0


@pytest.mark.parametrize("words, expected", [
    ("walk the the hall", True), ("dining dining room", True), ("go . . now", False), ("go , , now", False),
    ("a b a b", False), ("", False), ("x", False), ("stop stop", True)])
def test_is_disfluent(words, expected):
    assert is_disfluent(words.split()) is expected
