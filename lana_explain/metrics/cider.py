"""CIDEr-D with fixed document frequencies: a sentence score fast enough to be a training reward.

`language_metrics` scores a corpus with pycocoevalcap's ``Cider`` (CIDEr-D), whose document frequencies
come from the references being scored. Self-critical training (Rennie et al. 2017) scores a few
sampled descriptions per route at every step against that route's references, with the document
frequencies of the whole training corpus computed once: `CiderD` does that, with the same arithmetic as
pycocoevalcap's ``CiderScorer`` (n = 1..4, TF-IDF vectors, clipped overlap, Gaussian length penalty
sigma 6, x10), so that, given the same references and tokens, its sentence scores equal pycocoevalcap's
(tests/test_cider.py). `cider_tokens` stands in for the PTB tokenizer (Java; too slow per step):
lowercase words with punctuation dropped.
"""
from __future__ import annotations

import math
import re
from collections import Counter
from typing import Hashable, Mapping, Sequence

from ..errors import DataError

__all__ = ["CiderD", "cider_tokens"]

_PUNCT = re.compile(r"[^\w\s]")


def cider_tokens(text: str) -> list[str]:
    """Lowercase words, punctuation dropped (as PTBTokenizer's output for plain English sentences)."""
    return _PUNCT.sub(" ", text.lower()).split()


def _ngrams(tokens: Sequence[str], n_max: int = 4) -> list[Counter]:
    return [Counter(tuple(tokens[i:i + n]) for i in range(len(tokens) - n + 1)) for n in range(1, n_max + 1)]


class CiderD:
    """CIDEr-D of candidate token lists against fixed references, with the references' document frequencies.

    `references`: key -> one or more token lists (a "document" is one key's set of references, as in
    pycocoevalcap). `score(key, tokens)` is the CIDEr-D of one candidate against that key's references.
    """

    def __init__(self, references: Mapping[Hashable, Sequence[Sequence[str]]], sigma: float = 6.0) -> None:
        if not references:
            raise DataError("CiderD needs at least one reference set (got none)")
        df: Counter = Counter()
        for key, refs in references.items():
            if not refs:
                raise DataError(f"CiderD: reference set {key!r} is empty")
            seen = set()
            for r in refs:
                for c in _ngrams(r):
                    seen.update(c)
            df.update(seen)
        self.sigma = float(sigma)
        self._df = df
        self._log_n = math.log(float(len(references)))
        self._refs = {k: [self._vector(r) for r in refs] for k, refs in references.items()}

    def _vector(self, tokens: Sequence[str]):
        vecs, norms = [], []
        for counts in _ngrams(tokens):
            v = {g: float(tf) * (self._log_n - math.log(max(1.0, float(self._df.get(g, 0))))) for g, tf in counts.items()}
            vecs.append(v)
            norms.append(math.sqrt(sum(x * x for x in v.values())))
        return vecs, norms, max(len(tokens) - 1, 0)    # pycocoevalcap's length: the number of bigrams

    def score(self, key: Hashable, tokens: Sequence[str]) -> float:
        try:
            refs = self._refs[key]
        except KeyError:
            raise DataError(f"CiderD: no references for {key!r}") from None
        vh, nh, lh = self._vector(tokens)
        total = 0.0
        for vr, nr, lr in refs:
            penalty = math.exp(-((lh - lr) ** 2) / (2 * self.sigma ** 2))
            for n in range(4):
                val = sum(min(x, vr[n].get(g, 0.0)) * vr[n].get(g, 0.0) for g, x in vh[n].items())
                if nh[n] != 0 and nr[n] != 0:
                    val /= nh[n] * nr[n]
                total += val * penalty / 4
        return total / len(refs) * 10.0
