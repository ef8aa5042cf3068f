"""Language statistics: hand-computed values on tiny cases, and R2R's own numbers on the real data."""
from __future__ import annotations

import json

import pytest

from lana_explain.data.language_stats import language_stats, phenomena, sentences, words


def test_words_and_sentences():
    assert words("Walk past the sofa, then STOP.") == ["walk", "past", "the", "sofa", "then", "stop"]
    assert sentences("Go left.  Stop!  . Wait there?") == ["go left", "stop", "wait there"]


def test_vocabulary_and_trigrams_hand_computed():
    # words: "a b c d" and "a b c a b c": vocabulary {a, b, c, d} = 4
    # 3-grams: (a b c) (b c d) | (a b c) (b c a) (c a b) (a b c) -> 6 in all, (a b c) 3 times
    s = language_stats(["a b c d", "a b c. a b c"], [])
    assert s["vocabulary"] == 4
    assert s["top30_trigram_share"] == 1.0       # only 4 distinct 3-grams: the top 30 hold them all
    many = [" ".join(f"w{i}{k}" for k in range(5)) for i in range(40)]   # 40 texts, 3 distinct 3-grams each
    s = language_stats(many + ["w00 w01 w02"], [])
    # 121 3-grams; the most frequent is (w00 w01 w02), twice; the other 29 of the top 30 once each
    assert s["top30_trigram_share"] == round(31 / 121, 4)


def test_sentences_seen_in_train_hand_computed():
    train = ["Walk down the hall. Stop.", "Turn left."]
    # sentences: "turn left" (seen), "stop" (seen), "go up" (not), "stop" (seen) -> 3 / 4
    s = language_stats(["Turn LEFT! Stop.", "Go up. Stop"], train)
    assert s["sentences_seen_in_train"] == 0.75


@pytest.mark.parametrize("text, found", [
    ("Take the second door on the left.", {"ordinal", "relative_side"}),
    ("Stop at the first door.", {"first_last"}),
    ("Pass two doors, then 3 more.", {"counting"}),
    ("Walk until you reach the stairs.", {"until"}),
    ("Stop next to the white couch.", {"attribute_landmark"}),
    ("The sofa is white and big.", set()),         # attribute followed by a function word / attribute
    ("Turn left and go right.", set()),            # a turn is not a side relative to something
    ("Walk between the beds with the sink to your right.", {"relative_side"}),
])
def test_phenomena_constructed(text, found):
    assert phenomena(text) == found


def test_phenomenon_shares_hand_computed():
    s = language_stats(["Take the second door.", "Go to the last room.", "Walk until the end.", "Stop."], [])
    assert s["share_ordinal"] == 0.25 and s["share_first_last"] == 0.25 and s["share_until"] == 0.25
    assert s["share_counting"] == 0.0 and s["share_relative_side"] == 0.0


def _r2r_texts(r2r_dir, split):
    return [t for d in json.loads((r2r_dir / f"R2R_{split}.json").read_text()) for t in d["instructions"]]


def test_r2r_reproduces_the_issue_numbers(r2r_dir):
    train = _r2r_texts(r2r_dir, "train")
    s = language_stats(train, train)
    print("R2R train", s)
    assert s["vocabulary"] == 2599
    assert s["top30_trigram_share"] == pytest.approx(0.102, abs=0.001)
    assert s["share_ordinal"] == pytest.approx(0.059, abs=0.002)
    assert s["share_first_last"] == pytest.approx(0.105, abs=0.002)
    assert s["share_counting"] == pytest.approx(0.097, abs=0.002)
    assert s["share_until"] == pytest.approx(0.071, abs=0.002)
    assert s["share_attribute_landmark"] == pytest.approx(0.25, abs=0.03)
    assert s["share_relative_side"] == pytest.approx(0.38, abs=0.03)
    vu = language_stats(_r2r_texts(r2r_dir, "val_unseen"), train)
    print("R2R val_unseen", vu)
    assert vu["sentences_seen_in_train"] == pytest.approx(0.192, abs=0.001)
