"""The three COM variants (docs/reference/com.md §2-§5) from region incidence or word vectors, then normalised."""

from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import TYPE_CHECKING

import numpy as np

from vnla_tools.com.counting import (
    RO_COUNTS,
    Incidence,
    cooccurrence_counts,
    room_object_counts,
    rooms_as_items,
)
from vnla_tools.com.normalise import NORMS, normalise
from vnla_tools.com.wordvectors import load_glove, similarity_matrix
from vnla_tools.errors import DataError
from vnla_tools.io.labels import accepted_objects, com_room_words

if TYPE_CHECKING:
    from gensim.models import KeyedVectors

VARIANTS = ("com", "ro", "ws")
WS_NORMALISATIONS = ("clip", "none")
REGION_MINUS_ONE = ("skip", "wrap")


@dataclass(frozen=True)
class ComOptions:
    """Choices where the spec names an intent default and a compat alternative.

    - ``zero_negative_pmi``: PMI entries with ``v <= 0`` become 0 (dissertation eq. 3.2) instead of
      the logistic value in (0, 0.5) that the original code writes.
    - ``region_minus_one``: an object line whose region or category is ``-1`` is skipped (``skip``)
      or, as the original parser did, takes the last region/category (``wrap``).
    - ``ro_count``: room-object counts per region (``regions``, docs/reference/com.md §4) or once per house
      (``houses``, the dissertation's wording).
    - ``ws_normalisation``: COM-WS similarities clipped at 0 then normalised like counts (``clip``),
      or the raw cosine table the original shipped (``none``; the normalisation is then ignored).
    - ``ws_rooms``: COM-WS items include the 31 room words after the objects.
    """

    zero_negative_pmi: bool = False
    region_minus_one: str = "skip"
    ro_count: str = "regions"
    ws_normalisation: str = "clip"
    ws_rooms: bool = True

    def __post_init__(self) -> None:
        for name, value, allowed in (
            ("region_minus_one", self.region_minus_one, REGION_MINUS_ONE),
            ("ro_count", self.ro_count, RO_COUNTS),
            ("ws_normalisation", self.ws_normalisation, WS_NORMALISATIONS),
        ):
            if value not in allowed:
                raise DataError(f"unknown {name} {value!r} (expected one of {', '.join(allowed)})", field=name)

    def as_dict(self) -> dict[str, object]:
        return asdict(self)


def check_variant(variant: str, norm: str) -> None:
    """Raise :class:`DataError` for an unknown variant or normalisation name."""
    if variant not in VARIANTS:
        raise DataError(f"unknown variant {variant!r} (expected one of {', '.join(VARIANTS)})", field="variant")
    if norm not in NORMS:
        raise DataError(f"unknown normalisation {norm!r} (expected one of {', '.join(NORMS)})", field="norm")


def effective_norm(variant: str, norm: str, options: ComOptions) -> str:
    """The normalisation actually applied: ``none`` for raw COM-WS, else ``norm``."""
    return "none" if variant == "ws" and options.ws_normalisation == "none" else norm


def item_labels(variant: str, options: ComOptions = ComOptions()) -> list[str]:
    """Row/column names in index order: the 289 objects, then the 31 room words for ``ro`` (and ``ws``
    with rooms)."""
    objects = accepted_objects()
    if variant == "ro" or (variant == "ws" and options.ws_rooms):
        return objects + com_room_words()
    return objects


def count_matrix(incidence: Incidence, variant: str, options: ComOptions = ComOptions()) -> np.ndarray:
    """Integer co-occurrence counts for ``com`` (289x289) or ``ro`` (320x320)."""
    counts = cooccurrence_counts(incidence)
    if variant == "com":
        return counts
    if variant == "ro":
        return rooms_as_items(counts, room_object_counts(incidence, len(com_room_words()), per=options.ro_count))
    raise DataError(f"variant {variant!r} has no counts from houses", field="variant")


def ws_matrices(
    norm: str, options: ComOptions = ComOptions(), vectors: KeyedVectors | None = None
) -> tuple[np.ndarray, list[str], np.ndarray]:
    """COM-WS: (matrix, labels, raw cosine similarities). ``vectors`` defaults to the package GloVe."""
    labels = item_labels("ws", options)
    kv = vectors if vectors is not None else load_glove()
    similarities = similarity_matrix(kv, labels).astype(np.float64)
    if options.ws_normalisation == "none":
        return similarities.copy(), labels, similarities
    clipped = np.clip(similarities, 0.0, None)
    return normalise(clipped, norm, options.zero_negative_pmi), labels, similarities


def com_from_incidence(
    incidence: Incidence,
    variant: str = "com",
    norm: str = "pmi",
    options: ComOptions = ComOptions(),
    vectors: KeyedVectors | None = None,
) -> tuple[np.ndarray, list[str], np.ndarray]:
    """(matrix, labels, counts) of one variant from stacked region incidence (ignored for ``ws``)."""
    check_variant(variant, norm)
    if variant == "ws":
        return ws_matrices(norm, options, vectors)
    counts = count_matrix(incidence, variant, options)
    return normalise(counts, norm, options.zero_negative_pmi), item_labels(variant, options), counts
