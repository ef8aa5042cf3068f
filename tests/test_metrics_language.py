"""Language metrics through pycocoevalcap (Java PTBTokenizer and METEOR 1.5).

The Java-backed tests take ~10 s each (METEOR loads its paraphrase table), so each corpus is scored
once per module.
"""
from __future__ import annotations

import math
import shutil

import pytest

from lana_explain.errors import DataError, LanaExplainError
from lana_explain.metrics import language as lang
from lana_explain.metrics import (
    LANGUAGE_KEYS, ExternalToolError, JavaNotFoundError, language_metrics, ptb_tokenize, spice_status,
)

needs_java = pytest.mark.skipif(shutil.which("java") is None, reason="needs a Java runtime")

IDENTICAL_C = {"p1_0": "Walk past the sofa and stop at the door.",
               "p2_0": "Turn left into the kitchen, then wait by the fridge."}
IDENTICAL_R = {"p1_0": ["Walk past the sofa and stop at the door.", "Go by the couch and wait at the door."],
               "p2_0": ["Turn left into the kitchen, then wait by the fridge."]}


@pytest.fixture(scope="module")
def identical():
    return language_metrics(IDENTICAL_C, IDENTICAL_R)


@pytest.fixture(scope="module")
def bleu_case():
    # candidate "the cat the cat" (4 tokens) against the single reference "the cat sat on the mat" (6 tokens)
    return language_metrics({"x": "the cat the cat"}, {"x": ["the cat sat on the mat"]})


@needs_java
def test_identical_candidates(identical):
    assert set(identical) == set(LANGUAGE_KEYS) | {"unavailable"}
    # every candidate equals one of its references
    assert identical["bleu_4"] == pytest.approx(1.0, abs=1e-6)
    assert identical["bleu_1"] == pytest.approx(1.0, abs=1e-6)
    assert identical["rouge_l"] == pytest.approx(1.0)
    assert identical["meteor"] == pytest.approx(1.0)
    assert identical["cider"] > 0


@needs_java
def test_bleu_1_by_hand(bleu_case):
    # Clipped unigram matches: "the" 2 (the reference has two), "cat" 1 (the reference has one) -> 3 of 4,
    # precision 3/4. Candidate length c = 4 < reference length r = 6: brevity penalty exp(1 - 6/4) = e^-0.5.
    # BLEU-1 = 0.75 * e^-0.5 = 0.454898
    assert bleu_case["bleu_1"] == pytest.approx(0.75 * math.exp(-0.5), rel=1e-6)
    assert bleu_case["bleu_1"] == pytest.approx(0.454898, abs=1e-6)
    # bigrams: "the cat" 1 (clipped to the reference's one), "cat the" 0 -> 1/3
    # BLEU-2 = BP * sqrt(3/4 * 1/3) = e^-0.5 * 0.5 = 0.303265
    assert bleu_case["bleu_2"] == pytest.approx(math.exp(-0.5) * 0.5, rel=1e-6)


@needs_java
def test_meteor_in_range(bleu_case, identical):
    assert 0.0 < bleu_case["meteor"] < 1.0
    assert 0.0 < identical["meteor"] <= 1.0


@needs_java
def test_cider_needs_a_corpus(bleu_case):
    # coco-caption's CIDEr takes IDF from the references being scored: with one id every n-gram has
    # document frequency 1 = corpus size, so idf = log(1/1) = 0 and CIDEr is 0 whatever the text.
    assert bleu_case["cider"] == 0.0


@needs_java
def test_spice_is_none_with_reason(identical):
    ok, reason = spice_status()
    if ok:  # the CoreNLP jars happen to be installed: then SPICE is a real score
        assert identical["spice"] is not None or "spice" in identical["unavailable"]
        return
    assert identical["spice"] is None
    assert identical["spice"] != 0
    assert "stanford-corenlp-3.6.0" in identical["unavailable"]["spice"]
    assert reason == identical["unavailable"]["spice"]


def test_spice_status_never_downloads(tmp_path, monkeypatch):
    import urllib.request

    def no_network(*a, **k):  # pragma: no cover - must not be called
        raise AssertionError("tried to download")

    monkeypatch.setattr(urllib.request, "urlretrieve", no_network)
    ok, reason = spice_status(tmp_path)
    assert not ok and "spice-1.0.jar" in reason
    (tmp_path / "spice-1.0.jar").write_bytes(b"")
    (tmp_path / "lib").mkdir()
    ok, reason = spice_status(tmp_path)
    assert not ok and "stanford-corenlp-3.6.0.jar" in reason and "stanford-corenlp-3.6.0-models.jar" in reason


@needs_java
def test_ptb_tokenize_matches_coco():
    # lower-cased, punctuation tokens dropped, non-ASCII kept, embedded newlines don't split a sentence
    out = ptb_tokenize(["Walk past the Café, then STOP.", "go up\nthe stairs!", "x"])
    assert out == ["walk past the café then stop", "go up the stairs", "x"]


def test_mismatched_ids_and_bad_texts():
    with pytest.raises(DataError, match=r"candidate ids without references: 'b'"):
        language_metrics({"a": "x", "b": "y"}, {"a": ["x"]})
    with pytest.raises(DataError, match=r"reference ids without a candidate: 'c'"):
        language_metrics({"a": "x"}, {"a": ["x"], "c": ["z"]})
    with pytest.raises(DataError, match="candidate 'a' is empty"):
        language_metrics({"a": "   "}, {"a": ["x"]})
    with pytest.raises(DataError, match="must be a list of strings"):
        language_metrics({"a": "x"}, {"a": "x"})
    with pytest.raises(DataError, match="reference 1 for 'a' is empty"):
        language_metrics({"a": "x"}, {"a": ["x", ""]})
    with pytest.raises(DataError, match="no candidates"):
        language_metrics({}, {})


def test_missing_java_is_a_clear_error(monkeypatch):
    monkeypatch.setenv("PATH", "")
    monkeypatch.delenv("JAVA_HOME", raising=False)
    with pytest.raises(JavaNotFoundError, match="Java") as info:
        language_metrics({"a": "walk ahead"}, {"a": ["walk ahead"]})
    assert isinstance(info.value, LanaExplainError) and isinstance(info.value, ExternalToolError)


@needs_java
def test_meteor_process_death_is_reported(monkeypatch):
    # A JVM that dies at once (here: an unknown VM option) must raise with Java's message, not hang
    # or fail later with "Broken pipe" / "could not convert string to float".
    monkeypatch.setattr(lang, "_JVM_FLAGS", ["-XX:+NoSuchVmOptionForLanaExplain"] + lang._JVM_FLAGS)
    with pytest.raises(ExternalToolError, match="METEOR.*NoSuchVmOptionForLanaExplain"):
        lang.meteor_score(["a b"], [["a b"]], timeout=60)


@needs_java
def test_a_subset_of_metrics_runs_no_meteor(bleu_case, identical, monkeypatch):
    """A BLEU-4 / CIDEr summary starts no METEOR (its JVM and paraphrase tables are the slow part)."""
    def no_meteor(*a, **k):
        raise AssertionError("METEOR was run for a BLEU-4 / CIDEr summary")

    monkeypatch.setattr(lang, "meteor_score", no_meteor)
    two = language_metrics({"x": "the cat the cat"}, {"x": ["the cat sat on the mat"]}, metrics=("bleu_4", "bleu_1"))
    assert set(two) == {"bleu_1", "bleu_4", "unavailable"}
    assert two["bleu_1"] == pytest.approx(0.75 * math.exp(-0.5), rel=1e-6) and two["bleu_4"] == bleu_case["bleu_4"]
    c = language_metrics(IDENTICAL_C, IDENTICAL_R, metrics=["cider"])
    assert set(c) == {"cider", "unavailable"} and c["cider"] == identical["cider"]
    with pytest.raises(DataError, match="non-empty subset"):
        language_metrics(IDENTICAL_C, IDENTICAL_R, metrics=["bleu"])
    with pytest.raises(DataError, match="non-empty subset"):
        language_metrics(IDENTICAL_C, IDENTICAL_R, metrics=[])
