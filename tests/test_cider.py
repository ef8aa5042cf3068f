"""`metrics.cider`: CIDEr-D sentence scores worked by hand on tiny corpora, and equal to pycocoevalcap's.

CIDEr-D of a candidate c against the references R of its key, with N keys ("documents") and df(g) the
number of keys whose references contain n-gram g:
    idf(g) = ln N - ln max(1, df(g));  vector_n(s)[g] = count of g in s * idf(g), for the n-grams g of s
    sim_n(c, r) = sum_g min(c_n[g], r_n[g]) * r_n[g] / (|c_n| |r_n|)   (no division when a norm is 0)
    penalty(c, r) = exp(-(l_c - l_r)^2 / (2 sigma^2)), l = number of bigrams = max(len - 1, 0)
    CIDEr-D = 10 / |R| * sum_r penalty(c, r) * (sim_1 + sim_2 + sim_3 + sim_4) / 4
"""
from __future__ import annotations

import math
import random

import pytest

from lana_explain.errors import DataError
from lana_explain.metrics.cider import CiderD, cider_tokens

L2, L3, L15 = math.log(2), math.log(3), math.log(1.5)

# Two documents: "go" is in both (idf ln2 - ln2 = 0), everything else in one (idf ln2).
TWO = {"a": [["go", "left"]], "b": [["go", "right"]]}


def test_a_reference_scores_itself_half_of_ten():
    # n=1: c = r = {go: 0, left: ln2}: sum = 0*0 + ln2*ln2 = ln2^2, / (ln2 * ln2) -> 1
    # n=2: {(go, left): ln2} both: 1; n=3, 4: no n-grams (norms 0): 0; lengths 1 and 1: penalty 1
    # 10 / 1 * (1 + 1 + 0 + 0) / 4 = 5
    assert CiderD(TWO).score("a", ["go", "left"]) == pytest.approx(5.0, abs=1e-12)
    assert CiderD(TWO).score("b", ["go", "right"]) == pytest.approx(5.0, abs=1e-12)


def test_the_other_documents_reference_scores_zero():
    # "go right" against "a": unigram overlap only "go", whose idf is 0; no bigram overlap
    assert CiderD(TWO).score("a", ["go", "right"]) == 0.0


def test_a_repeated_word_is_clipped_to_the_references_count():
    # c = "left left": n=1 {left: 2 ln2}, |c| = 2 ln2; r = {go: 0, left: ln2}, |r| = ln2
    # sum = min(2 ln2, ln2) * ln2 = ln2^2; / (2 ln2 * ln2) = 1/2 (unclipped, max: 1)
    # n=2: {(left, left): ln2} against {(go, left): ln2}: 0; lengths 1, 1: penalty 1
    # 10 * (1/2 + 0) / 4 = 1.25
    assert CiderD(TWO).score("a", ["left", "left"]) == pytest.approx(1.25, abs=1e-12)


def test_a_one_word_candidate_has_no_bigrams_and_a_length_penalty():
    # c = "left": n=1 {left: ln2} against {go: 0, left: ln2}: ln2^2 / (ln2 * ln2) = 1
    # n=2: |c_2| = 0, |r_2| = ln2: the sum 0 is not divided; l_c = 0, l_r = 1: penalty exp(-1 / 72)
    # 10 * 1/4 * exp(-1/72) = 2.5 exp(-1/72)
    assert CiderD(TWO).score("a", ["left"]) == pytest.approx(2.5 * math.exp(-1 / 72), abs=1e-12)
    # sigma 1: exp(-1/2); sigma 2: exp(-1/8)
    assert CiderD(TWO, sigma=1).score("a", ["left"]) == pytest.approx(2.5 * math.exp(-1 / 2), abs=1e-12)
    assert CiderD(TWO, sigma=2.0).sigma == 2.0
    assert CiderD(TWO).sigma == 6.0


def test_a_longer_candidate_is_penalised_by_the_squared_length_difference():
    # c = "go left left left": l_c = 3, l_r = 1: penalty exp(-4/72)
    # n=1 c {go: 0, left: 3 ln2}, |c| = 3 ln2; sum min(3 ln2, ln2) ln2 = ln2^2: 1/3
    # n=2 c {(go,left): ln2, (left,left): 2 ln2}, |c| = sqrt(5) ln2; sum = ln2^2: 1/sqrt(5)
    # n=3, n=4: c has trigrams, r none (norm 0): 0
    want = 10 * (1 / 3 + 1 / math.sqrt(5)) / 4 * math.exp(-4 / 72)
    assert CiderD(TWO).score("a", ["go", "left", "left", "left"]) == pytest.approx(want, abs=1e-12)


def test_four_grams_count_and_nothing_above_them():
    # N = 2, every n-gram of "walk past the sofa" in one document only: idf ln2 each; the candidate is the
    # reference: sim 1 for n = 1, 2, 3 and 4 (one 4-gram), lengths 3, 3: 10 * (1 + 1 + 1 + 1) / 4 = 10
    refs = {"a": [["walk", "past", "the", "sofa"]], "b": [["stop"]]}
    assert CiderD(refs).score("a", ["walk", "past", "the", "sofa"]) == pytest.approx(10.0, abs=1e-12)
    # five words: the 5-gram is no term; n = 1..4 each: c and r equal
    refs = {"a": [["walk", "past", "the", "big", "sofa"]], "b": [["stop"]]}
    assert CiderD(refs).score("a", ["walk", "past", "the", "big", "sofa"]) == pytest.approx(10.0, abs=1e-12)


def test_an_empty_candidate_scores_zero():
    assert CiderD(TWO).score("a", []) == 0.0


def test_one_document_gives_every_ngram_idf_zero():
    # N = 1: idf = ln 1 - ln 1 = 0 for every reference n-gram, and ln 1 - ln max(1, 0) = 0 for the others
    assert CiderD({"a": [["go", "left"]]}).score("a", ["go", "left"]) == 0.0


THREE = {"a": [["turn", "left", "now"], ["go", "left"]], "b": [["go", "right"]], "c": [["stop"]]}


def test_two_references_of_three_documents_worked_by_hand():
    # N = 3; df: go 2 (a, b), every other n-gram 1 -> idf(go) = ln3 - ln2 = ln1.5, the others ln3;
    # a candidate n-gram in no reference: ln3 - ln max(1, 0) = ln3.
    # c = "go left now": n1 {go: ln1.5, left: ln3, now: ln3}, |c1| = sqrt(ln1.5^2 + 2 ln3^2)
    #                    n2 {(go,left): ln3, (left,now): ln3}, |c2| = sqrt2 ln3; n3 {(go,left,now): ln3}
    c1 = math.sqrt(L15 ** 2 + 2 * L3 ** 2)
    # r1 = "turn left now" (l = 2, penalty 1): n1 norm sqrt3 ln3, overlap left, now: 2 ln3^2
    #   n2 norm sqrt2 ln3, overlap (left,now): ln3^2 / (2 ln3^2) = 1/2; n3 (turn,left,now) no overlap: 0
    s1 = (2 * L3 ** 2 / (c1 * math.sqrt(3) * L3) + 1 / 2 + 0 + 0) / 4
    # r2 = "go left" (l = 1, penalty exp(-1/72)): n1 norm sqrt(ln1.5^2 + ln3^2), overlap go, left:
    #   (ln1.5^2 + ln3^2) / (|c1| sqrt(ln1.5^2 + ln3^2)); n2 norm ln3: ln3^2 / (sqrt2 ln3 ln3) = 1/sqrt2;
    #   n3: r2 has no trigram (norm 0): 0
    s2 = (math.sqrt(L15 ** 2 + L3 ** 2) / c1 + 1 / math.sqrt(2)) / 4 * math.exp(-1 / 72)
    want = 10 / 2 * (s1 + s2)
    assert CiderD(THREE).score("a", ["go", "left", "now"]) == pytest.approx(want, abs=1e-12)
    # "stop" against "stop": n1 1, n2..n4 none; lengths 0, 0: 10 * 1/4
    assert CiderD(THREE).score("c", ["stop"]) == pytest.approx(2.5, abs=1e-12)


def test_the_document_frequencies_are_those_of_the_references_given():
    # with a fourth document holding "left": df(left) = 2 of N = 4, idf ln4 - ln2 = ln2 ... worked on TWO + d:
    # N = 3, df: go 2, left 2 (a, d), right 1, (go,left) 1, (go,right) 1
    refs = dict(TWO, d=[["left"]])
    # c = "go left" against a: n1 {go: ln1.5, left: ln1.5} equal to r: 1; n2 {(go,left): ln3}: 1 -> 10 * 2/4
    assert CiderD(refs).score("a", ["go", "left"]) == pytest.approx(5.0, abs=1e-12)
    # c = "left" against a: n1 {left: ln1.5}, r {go: ln1.5, left: ln1.5}: ln1.5^2 / (ln1.5 * sqrt2 ln1.5)
    #   = 1/sqrt2; penalty exp(-1/72): 10 * (1/sqrt2) / 4 * exp(-1/72)
    want = 10 * (1 / math.sqrt(2)) / 4 * math.exp(-1 / 72)
    assert CiderD(refs).score("a", ["left"]) == pytest.approx(want, abs=1e-12)


def test_errors_name_what_is_missing():
    with pytest.raises(DataError, match=r"^CiderD needs at least one reference set \(got none\)$"):
        CiderD({})
    with pytest.raises(DataError, match=r"^CiderD: reference set 'b' is empty$"):
        CiderD({"a": [["go"]], "b": []})
    with pytest.raises(DataError, match=r"^CiderD: no references for 'z'$"):
        CiderD(TWO).score("z", ["go"])


def test_cider_tokens_lowercase_and_drop_punctuation():
    assert cider_tokens("Turn LEFT, then stop.") == ["turn", "left", "then", "stop"]
    assert cider_tokens("left,then;go!") == ["left", "then", "go"]
    assert cider_tokens("  walk   past the sofa's end  ") == ["walk", "past", "the", "sofa", "s", "end"]
    assert cider_tokens("...") == []


# ---------------------------------------------------------------- agreement with pycocoevalcap
# The docstring's claim: given the same references (whose keys make pycocoevalcap's documents) and the
# same tokens, `CiderD.score` equals pycocoevalcap's per-key CIDEr-D.

def _corpus(seed: int, keys: int):
    rng = random.Random(seed)
    vocab = ["go", "left", "right", "stop", "turn", "walk", "past", "the", "sofa", "door"]
    refs, hyps = {}, {}
    for k in range(keys):
        refs[f"k{k}"] = [[rng.choice(vocab) for _ in range(rng.randint(1, 9))] for _ in range(rng.randint(1, 3))]
        hyps[f"k{k}"] = [rng.choice(vocab) for _ in range(rng.randint(1, 9))]
    return refs, hyps


CORPORA = [(TWO, {"a": ["left", "left"], "b": ["go"]}),
           (THREE, {"a": ["go", "left", "now"], "b": ["go", "left", "left", "left", "right"], "c": ["door"]}),
           _corpus(1, 6), _corpus(2, 12), _corpus(3, 20)]


@pytest.mark.parametrize("refs, hyps", CORPORA)
def test_sentence_scores_equal_pycocoevalcaps(refs, hyps):
    from pycocoevalcap.cider.cider import Cider

    gts = {k: [" ".join(r) for r in v] for k, v in refs.items()}
    res = {k: [" ".join(hyps[k])] for k in refs}
    mean, per = Cider().compute_score(gts, res)
    scorer = CiderD(refs)
    mine = [scorer.score(k, hyps[k]) for k in refs]
    assert mine == pytest.approx(list(per), rel=1e-12, abs=1e-12)
    assert sum(mine) / len(mine) == pytest.approx(float(mean), rel=1e-12, abs=1e-12)
    assert max(mine) > 0.5            # not vacuous: the candidates overlap their references
