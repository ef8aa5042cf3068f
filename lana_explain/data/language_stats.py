"""Language statistics of a split's instructions, the same for every world (toy, toy2, r2r:DIR).

Definitions, used by every key below:

- word: a token of `data.vocab.tokenize` (lower-cased) that starts with a letter or digit;
  punctuation tokens are not words. `words(text)` gives them in order.
- sentence: a piece of an instruction between sentence marks (. ! ?), as its words joined by one
  space; pieces without words are dropped. `sentences(text)` gives them in order.
- 3-gram: three consecutive words of one instruction (across its sentence marks, not across
  instructions).

Keys of `language_stats(texts, train_texts)`:

- `vocabulary`: distinct words over the texts.
- `top30_trigram_share`: occurrences of the 30 most frequent 3-grams / occurrences of all 3-grams.
- `sentences_seen_in_train`: share of the texts' sentences (each occurrence counted) that are also a
  sentence of some train text.
- `share_<phenomenon>`: share of texts with at least one match of the phenomenon's pattern on its
  words joined by spaces (`PHENOMENA`), or, for `attribute_landmark`, with an attribute word
  (`ATTRIBUTES`: colours, materials, sizes) directly followed by a word that is neither an attribute
  nor a function word (`FUNCTION_WORDS`): "the white couch", not "is white and".

On R2R train (../shared/data/r2r) these give vocabulary 2,599, top-30 3-gram share 10.2%, and for
val_unseen 19.2% sentences seen in train (tests/test_language_stats.py).
"""
from __future__ import annotations

import re
from collections import Counter
from typing import Iterable, Sequence

from .vocab import tokenize

__all__ = ["words", "sentences", "language_stats", "phenomena", "PHENOMENA", "ATTRIBUTES", "FUNCTION_WORDS"]

_SENTENCE_MARK = re.compile(r"[.!?]+")

PHENOMENA: dict[str, str] = {
    "ordinal": r"\b(second|third|fourth|fifth|sixth|2nd|3rd|4th|5th|6th)\b",
    "first_last": r"\b(first|last)\b",
    "counting": r"\b(two|three|four|five|six|seven|eight|nine|ten|\d+)\b",
    "until": r"\b(until|till)\b",
    "relative_side": r"\b((on|to) (your|the) (left|right)|(left|right) of|between)\b",
}
_PATTERNS = {k: re.compile(p) for k, p in PHENOMENA.items()}

ATTRIBUTES = frozenset(
    "white black brown red blue green yellow grey gray orange pink purple beige gold golden silver tan cream "
    "wooden wood glass marble metal stone brick tiled leather large big small little tall long round square".split())
FUNCTION_WORDS = frozenset("the a an and of to your you on in at with is are".split())


def words(text: str) -> list[str]:
    """The words of `text` (see the module docstring)."""
    return [w for w in tokenize(text) if w[0].isalnum()]


def sentences(text: str) -> list[str]:
    """The sentences of `text`, each as its words joined by one space."""
    out = []
    for piece in _SENTENCE_MARK.split(text):
        w = words(piece)
        if w:
            out.append(" ".join(w))
    return out


def _has_attribute_landmark(ws: Sequence[str]) -> bool:
    return any(a in ATTRIBUTES and b not in ATTRIBUTES and b not in FUNCTION_WORDS for a, b in zip(ws, ws[1:]))


def phenomena(text: str) -> set[str]:
    """The phenomena (`PHENOMENA` keys and "attribute_landmark") found in one instruction."""
    ws = words(text)
    joined = " ".join(ws)
    found = {k for k, p in _PATTERNS.items() if p.search(joined)}
    if _has_attribute_landmark(ws):
        found.add("attribute_landmark")
    return found


def language_stats(texts: Iterable[str], train_texts: Iterable[str]) -> dict[str, float | int]:
    """The keys of the module docstring over `texts`, with `train_texts` for the seen-sentence share."""
    texts = list(texts)
    vocab: set[str] = set()
    trigrams: Counter = Counter()
    counts: Counter = Counter()
    split_sentences: list[str] = []
    for t in texts:
        ws = words(t)
        vocab.update(ws)
        trigrams.update(zip(ws, ws[1:], ws[2:]))
        counts.update(phenomena(t))
        split_sentences.extend(sentences(t))
    train = {s for t in train_texts for s in sentences(t)}
    total = sum(trigrams.values())
    n = len(texts)
    out: dict[str, float | int] = {
        "vocabulary": len(vocab),
        "top30_trigram_share": round(sum(c for _, c in trigrams.most_common(30)) / total, 4) if total else 0.0,
        "sentences_seen_in_train": (round(sum(s in train for s in split_sentences) / len(split_sentences), 4)
                                    if split_sentences else 0.0),
    }
    for k in (*PHENOMENA, "attribute_landmark"):
        out[f"share_{k}"] = round(counts[k] / n, 4) if n else 0.0
    return out
