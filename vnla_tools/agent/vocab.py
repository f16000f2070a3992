"""Vocabulary files and instruction encoding (docs/reference/formats.md §7)."""

from __future__ import annotations

from collections import Counter
from collections.abc import Iterable, Sequence
from pathlib import Path

import numpy as np

from vnla_tools.errors import DataError
from vnla_tools.io.atomic import write_text

PAD, UNK, EOS = "<PAD>", "<UNK>", "<EOS>"
BASE_TOKENS = (PAD, UNK, EOS)
PAD_ID, UNK_ID, EOS_ID = 0, 1, 2

SUBGOAL_TOKENS = {
    "verbal_easy": "turn left right look up down go forward stop , .".split(),
    "verbal_hard": "turn left right look up down go forward stop , . degrees 60 90 120 steps 2 3 4".split(),
}


class Vocab:
    """Token <-> id table; ids 0, 1, 2 are ``<PAD>``, ``<UNK>``, ``<EOS>``."""

    def __init__(self, tokens: Sequence[str]):
        if tuple(tokens[:3]) != BASE_TOKENS:
            raise DataError("a vocabulary must start with <PAD>, <UNK>, <EOS>")
        self.tokens = list(tokens)
        self.index = {t: i for i, t in enumerate(self.tokens)}
        if len(self.index) != len(self.tokens):
            raise DataError("duplicate token in vocabulary")

    def __len__(self) -> int:
        return len(self.tokens)

    def merged(self, extra: Iterable[str]) -> Vocab:
        """This vocabulary followed by the tokens of ``extra`` it lacks (subgoal vocab merge)."""
        tokens = list(self.tokens)
        seen = set(tokens)
        for token in extra:
            if token not in seen:
                tokens.append(token)
                seen.add(token)
        return Vocab(tokens)

    def encode(self, instructions: Sequence[str], max_length: int = 50) -> tuple[np.ndarray, np.ndarray]:
        """Encode each instruction: split on spaces, reverse, ``<UNK>`` unknowns, append ``<EOS>``, pad/cut.

        Returns ``(ids [B, max_length] int64, lengths [B] int64)``. More than ``max_length - 2``
        tokens would leave no ``<PAD>`` (the original computes length 0): a :class:`DataError`.
        """
        ids = np.zeros((len(instructions), max_length), dtype=np.int64)
        lengths = np.zeros(len(instructions), dtype=np.int64)
        for row, text in enumerate(instructions):
            words = text.split()
            if len(words) > max_length - 2:
                raise DataError(
                    f"instruction has {len(words)} tokens, more than the {max_length - 2} that encode: '{text}'",
                    field="instruction",
                )
            seq = [self.index.get(w, UNK_ID) for w in reversed(words)] + [EOS_ID]
            ids[row, : len(seq)] = seq
            lengths[row] = len(seq)
        return ids, lengths


def build_vocab(instructions: Iterable[str], min_count: int = 1) -> Vocab:
    """Train vocabulary: base tokens, then tokens with count >= min_count, most frequent first (ties: first seen)."""
    counts: Counter[str] = Counter()
    for text in instructions:
        counts.update(text.split())
    order = {t: i for i, t in enumerate(counts)}  # Counter keeps first-seen order
    ranked = sorted((t for t, c in counts.items() if c >= min_count), key=lambda t: (-counts[t], order[t]))
    return Vocab(list(BASE_TOKENS) + [t for t in ranked if t not in BASE_TOKENS])


def read_vocab(path: str | Path) -> Vocab:
    """Read a vocabulary file (one token per line)."""
    path = Path(path)
    try:
        lines = path.read_text().split("\n")
    except FileNotFoundError:
        raise DataError("vocabulary file not found", path=path) from None
    tokens = [line for line in lines if line != ""]
    try:
        return Vocab(tokens)
    except DataError as exc:
        raise DataError(exc.message, path=path) from None


def write_vocab(vocab: Vocab, path: str | Path) -> None:
    """Write a vocabulary file atomically, one token per line."""
    write_text(Path(path), "\n".join(vocab.tokens) + "\n")


def subgoal_vocab(advisor: str) -> Vocab:
    """The advisor's own vocabulary (``verbal_hard_vocab.txt`` / ``verbal_easy_vocab.txt``)."""
    return Vocab(list(BASE_TOKENS) + SUBGOAL_TOKENS[advisor])
