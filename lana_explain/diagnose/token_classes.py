"""Word classes of an instruction, and the ablations of one class (Zhu et al. 2022, "Diagnosing VLN").

Classes, per word of `tokenize(instruction)`:
- ``direction``: left, right, around, back, up, down, upstairs, downstairs, straight, forward, ahead;
- ``landmark``: the words of a room, object, door or stairs phrase of the claim checker's lexicon
  (longest phrase first: "dining room" is two landmark words);
- ``number``: numbers and ordinals (one, two, three, first, second, last, next, digits);
- ``stop_word``: closed-class function words (the, and, of, to, your, ...).

An ablation either masks a class (its words become PAD, which E^l leaves out of attention: the
positions stay) or replaces each of its words by a random word of the same class from the agent's
vocabulary. The control masks as many words, chosen at random among the instruction's words.
"""
from __future__ import annotations

import random
from typing import Sequence

__all__ = ["TOKEN_CLASSES", "DIRECTION_WORDS", "STOP_WORDS", "word_classes", "class_positions",
           "random_positions", "ablated_ids", "class_pools"]

TOKEN_CLASSES = ("direction", "landmark", "number", "stop_word")

DIRECTION_WORDS = frozenset({"left", "right", "around", "back", "up", "down", "upstairs", "downstairs", "straight",
                             "forward", "ahead", "backward", "backwards"})
STOP_WORDS = frozenset({
    "the", "a", "an", "and", "then", "of", "to", "into", "in", "on", "at", "by", "with", "your", "you", "is",
    "it", "that", "this", "once", "after", "as", "so", "from", "through", "past", "out", "there", "here", "are",
    "be", "for", "its", "when", "just", "until", "till", "all", "way", "which", "where", "have", "has",
    "will", "near", "next", "over", "off", "onto", "toward", "towards", "between", "along", "across", "but",
    "or", "if", "soon", "immediately", "very", "few", "some", "any", "each", "other", "another"})
_LANDMARK_CATEGORIES = {"room", "object", "door_noun", "stairs_noun"}
_NUMBER_CATEGORIES = {"number", "ordinal"}


def _lexicon():
    from ..metrics.claims import LEXICON

    return LEXICON


def word_classes(words: Sequence[str]) -> list[str | None]:
    """The class of each word (None: none of the four, e.g. verbs and punctuation)."""
    lex = _lexicon()
    longest = max(len(k) for k in lex)
    out: list[str | None] = [None] * len(words)
    i = 0
    while i < len(words):
        for n in range(min(longest, len(words) - i), 0, -1):
            hit = lex.get(tuple(words[i:i + n]))
            if hit and (hit[0] in _LANDMARK_CATEGORIES or hit[0] in _NUMBER_CATEGORIES):
                kind = "landmark" if hit[0] in _LANDMARK_CATEGORIES else "number"
                out[i:i + n] = [kind] * n
                i += n
                break
        else:
            i += 1
    for i, w in enumerate(words):
        if out[i] is not None:
            continue
        if w.isdigit() or w == "one":
            out[i] = "number"
        elif w in DIRECTION_WORDS:
            out[i] = "direction"
        elif w in STOP_WORDS:
            out[i] = "stop_word"
    return out


def class_positions(words: Sequence[str], cls: str) -> list[int]:
    """Indices of the words of class `cls`."""
    return [i for i, c in enumerate(word_classes(words)) if c == cls]


def random_positions(words: Sequence[str], n: int, rng: random.Random) -> list[int]:
    """`n` distinct word indices drawn among the instruction's words (punctuation never drawn)."""
    pool = [i for i, w in enumerate(words) if any(ch.isalnum() for ch in w)]
    return sorted(rng.sample(pool, min(n, len(pool))))


def class_pools(vocab, classes: Sequence[str] = TOKEN_CLASSES) -> dict[str, list[str]]:
    """Per class, the agent's vocabulary words that are of that class on their own (replacement pools)."""
    pools: dict[str, list[str]] = {c: [] for c in classes}
    for w in vocab.itos[4:]:
        c = word_classes([w])[0]
        if c in pools:
            pools[c].append(w)
    return pools


def ablated_ids(vocab, words: Sequence[str], positions: Sequence[int], mode: str, rng: random.Random | None = None,
                pool: Sequence[str] = ()) -> list[int]:
    """The word ids of `words` (`tokenize`'s) with those at `positions` masked (PAD) or replaced by a
    random other word of `pool` (`mode` "mask" or "replace")."""
    ids = vocab.encode(list(words))
    for i in positions:
        if mode == "mask":
            ids[i] = vocab.pad_id
        elif mode == "replace":
            others = [w for w in pool if w != words[i]]
            if others:
                ids[i] = vocab.stoi[rng.choice(others)]
        else:
            raise ValueError(f"ablation mode must be 'mask' or 'replace', got {mode!r}")
    return ids
