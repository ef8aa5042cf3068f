"""Word-level tokenizer and vocabulary (lower-case, punctuation split, PAD/UNK/BOS/EOS).

Works on toy and real R2R text alike; built from a train split with a minimum count.
"""
from __future__ import annotations

import re
import warnings
from collections import Counter
from pathlib import Path
from typing import Iterable, Sequence

from ..errors import ConfigError, DataError

__all__ = ["tokenize", "detokenize", "Vocabulary", "TruncationWarning", "PAD", "UNK", "BOS", "EOS"]

PAD, UNK, BOS, EOS = "<pad>", "<unk>", "<bos>", "<eos>"
SPECIALS = (PAD, UNK, BOS, EOS)

# A word is a run of letters/digits (any script: "café" and "客厅" stay one word each, an unknown word
# becomes UNK, not a string of single characters), with an optional "'s"-style suffix; every other
# non-space character is a token of its own. On ASCII text this is exactly [a-z0-9]+('[a-z]+)? | [^\sa-z0-9].
_WORD = r"[^\W_]+(?:'[^\W\d_]+)?"
_TOKEN_RE = re.compile(rf"{_WORD}|[^\s\w]|_")
_PUNCT_RE = re.compile(r"[^\s\w]|_")


class TruncationWarning(UserWarning):
    """An instruction longer than the model's word positions was cut to fit."""


def tokenize(text: str) -> list[str]:
    """Lower-case and split into words and single punctuation marks.

    >>> tokenize("Walk out of the bedroom, turn LEFT.")
    ['walk', 'out', 'of', 'the', 'bedroom', ',', 'turn', 'left', '.']
    """
    if not isinstance(text, str):
        raise DataError(f"tokenize: expected an instruction string, got a {type(text).__name__}")
    return _TOKEN_RE.findall(text.lower())


def detokenize(words: Sequence[str]) -> str:
    out = ""
    for w in words:
        if out and not _PUNCT_RE.fullmatch(w):
            out += " "
        out += w
    return out


def _check_max_len(max_len: object, specials: int) -> int:
    """Room for words within `max_len` ids after `specials` BOS/EOS ids."""
    if isinstance(max_len, bool) or not isinstance(max_len, int) or max_len < specials:
        raise ConfigError(f"encode: max_len must be an integer >= {specials} (room for BOS/EOS), got {max_len!r}")
    return max_len - specials


class Vocabulary:
    """Word <-> id map with PAD=0, UNK=1, BOS=2, EOS=3."""

    def __init__(self, words: Iterable[str]) -> None:
        self.itos: list[str] = list(SPECIALS)
        seen = set(self.itos)
        for w in words:
            if w not in seen:
                self.itos.append(w)
                seen.add(w)
        self.stoi: dict[str, int] = {w: i for i, w in enumerate(self.itos)}

    pad_id, unk_id, bos_id, eos_id = 0, 1, 2, 3

    @classmethod
    def build(cls, texts: Iterable[str], min_count: int = 1) -> "Vocabulary":
        """Vocabulary of the words occurring at least `min_count` times, most frequent first."""
        counts = Counter(w for t in texts for w in tokenize(t))
        words = sorted((w for w, c in counts.items() if c >= min_count), key=lambda w: (-counts[w], w))
        return cls(words)

    def __len__(self) -> int:
        return len(self.itos)

    def __contains__(self, word: str) -> bool:
        return word in self.stoi

    def encode(self, text: str | Sequence[str], max_len: int | None = None, add_bos: bool = False,
               add_eos: bool = False) -> list[int]:
        """Word ids of `text` (a string, or its words); unknown words are UNK.

        With `max_len`, the result (BOS and EOS included) is at most `max_len` ids: longer text is cut and
        a `TruncationWarning` says so. An empty or whitespace-only text gives no word ids (only BOS/EOS).
        """
        if isinstance(text, str):
            words = tokenize(text)
        elif isinstance(text, Sequence) and all(isinstance(w, str) for w in text):
            words = list(text)
        else:
            raise DataError(f"encode: expected an instruction string or a list of words, got {type(text).__name__}")
        ids = [self.stoi.get(w, self.unk_id) for w in words]
        if max_len is not None:
            room = _check_max_len(max_len, int(add_bos) + int(add_eos))
            if len(ids) > room:
                warnings.warn(f"instruction of {len(ids)} words cut to the first {room} "
                              f"(max_len {max_len})", TruncationWarning, stacklevel=2)
                ids = ids[:room]
        return ([self.bos_id] if add_bos else []) + ids + ([self.eos_id] if add_eos else [])

    def decode_words(self, ids: Iterable[int], strip_special: bool = True) -> list[str]:
        out = []
        for i in ids:
            try:
                i = int(i)
            except (TypeError, ValueError, OverflowError):
                raise DataError(f"decode: word id {i!r} is not an integer") from None
            if i == self.eos_id and strip_special:
                break
            if strip_special and i in (self.pad_id, self.bos_id):
                continue
            out.append(self.itos[i] if 0 <= i < len(self.itos) else UNK)
        return out

    def decode(self, ids: Iterable[int]) -> str:
        return detokenize(self.decode_words(ids))

    def to_dict(self) -> dict:
        return {"format": "lana_explain.vocab/1", "itos": self.itos}

    @classmethod
    def from_dict(cls, d: dict, source: str = "vocabulary") -> "Vocabulary":
        itos = d.get("itos") if isinstance(d, dict) else None
        if not isinstance(itos, list) or tuple(itos[:4]) != SPECIALS or not all(isinstance(w, str) for w in itos):
            raise DataError(f"{source}: field 'itos' must be a list of words starting with {list(SPECIALS)}")
        if len(set(itos)) != len(itos):
            raise DataError(f"{source}: field 'itos' lists a word twice")
        return cls(itos[4:])

    def save(self, path: str | Path) -> Path:
        from ..files import atomic_write_json

        return atomic_write_json(path, self.to_dict())

    @classmethod
    def load(cls, path: str | Path) -> "Vocabulary":
        from ..files import read_json

        return cls.from_dict(read_json(path, "vocabulary file", DataError), source=str(path))

    def __eq__(self, other: object) -> bool:
        return isinstance(other, Vocabulary) and other.itos == self.itos

    def __repr__(self) -> str:
        return f"Vocabulary({len(self)} words)"
