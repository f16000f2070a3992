"""Normalisations of a co-occurrence count matrix (docs/reference/com.md §3): PMI + logistic, and row-wise."""

from __future__ import annotations

import numpy as np

from vnla_tools.errors import DataError

NORMS = ("pmi", "row")


def pmi_logistic(counts: np.ndarray, zero_negative: bool = False) -> np.ndarray:
    """Method 2: logistic of the point-wise mutual information, totals over the whole matrix.

    ``P`` is the sum of all off-diagonal entries and ``T`` the sum of the diagonal. For every
    non-zero entry ``v = ln(C_ij / P) - ln(C_ii / T) - ln(C_jj / T)`` and ``S_ij = 1 / (1 + e^-v)``;
    zero entries stay 0 and the diagonal is set to 1. ``zero_negative`` follows the dissertation's
    eq. 3.2 instead and also zeroes entries with ``v <= 0``.
    """
    c = np.asarray(counts, dtype=np.float64)
    if c.ndim != 2 or c.shape[0] != c.shape[1]:
        raise ValueError(f"count matrix must be square, got shape {c.shape}")
    diag = np.diag(c)
    total_diag = diag.sum()
    total_pairs = c.sum() - total_diag
    out = np.zeros_like(c)
    rows, cols = np.nonzero(c)
    off = rows != cols
    rows, cols = rows[off], cols[off]
    if rows.size:
        with np.errstate(divide="ignore", invalid="ignore"):
            log_marginal = np.log(diag / total_diag)
            # (a_i + a_j) is commutative in floating point, so S is exactly symmetric.
            v = np.log(c[rows, cols] / total_pairs) - (log_marginal[rows] + log_marginal[cols])
        if not np.all(np.isfinite(v)):
            bad = int(np.flatnonzero(~np.isfinite(v))[0])
            raise ValueError(
                f"entry ({rows[bad]}, {cols[bad]}) is non-zero but a diagonal entry of its row or column is not positive"
            )
        values = 1.0 / (1.0 + np.exp(-v))
        if zero_negative:
            values = np.where(v > 0, values, 0.0)
        out[rows, cols] = values
    np.fill_diagonal(out, 1.0)
    return out


def row_wise(counts: np.ndarray) -> np.ndarray:
    """Method 1: ``R_ij = C_ij / (sum_k C_ik - C_ii)`` off the diagonal, ``R_ii = 1``.

    A row whose off-diagonal sum is zero is written as 0 (the toolkit's choice, docs/reference/com.md §3).
    """
    c = np.asarray(counts, dtype=np.float64)
    if c.ndim != 2 or c.shape[0] != c.shape[1]:
        raise ValueError(f"count matrix must be square, got shape {c.shape}")
    denominators = c.sum(axis=1) - np.diag(c)
    safe = np.where(denominators != 0, denominators, 1.0)
    out = np.where(denominators[:, None] != 0, c / safe[:, None], 0.0)
    np.fill_diagonal(out, 1.0)
    return out


def normalise(counts: np.ndarray, norm: str, zero_negative_pmi: bool = False) -> np.ndarray:
    """Apply the normalisation named ``norm`` (``pmi`` or ``row``)."""
    if norm == "pmi":
        return pmi_logistic(counts, zero_negative=zero_negative_pmi)
    if norm == "row":
        return row_wise(counts)
    raise DataError(f"unknown normalisation {norm!r} (expected one of {', '.join(NORMS)})", field="norm")
