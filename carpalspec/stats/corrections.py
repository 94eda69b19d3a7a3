"""Multiplicity corrections: Holm (family-wise error) and Benjamini-Hochberg (false discovery rate)."""

from __future__ import annotations

import numpy as np


def _adjust_finite(p_values, adjust) -> np.ndarray:
    """Apply ``adjust`` to the non-NaN p-values (the untestable cells stay NaN)."""
    p = np.asarray(p_values, float)
    out = np.full_like(p, np.nan)
    ok = ~np.isnan(p)
    out[ok] = adjust(p[ok])
    return out


def _holm(q: np.ndarray) -> np.ndarray:
    order = np.argsort(q)
    res = np.empty_like(q)
    res[order] = np.minimum(np.maximum.accumulate((len(q) - np.arange(len(q))) * q[order]), 1.0)
    return res


def _bh(q: np.ndarray) -> np.ndarray:
    m = len(q)
    order = np.argsort(q)[::-1]
    res = np.empty_like(q)
    res[order] = np.minimum(np.minimum.accumulate(q[order] * m / (m - np.arange(m))), 1.0)
    return res


def holm(p_values) -> np.ndarray:
    """Holm's step-down adjusted p-values (family-wise error), NaN kept as NaN.

    Parameters
    ----------
    p_values : (m,) float array

    Returns
    -------
    (m,) float64 array
    """
    return _adjust_finite(p_values, _holm)


def benjamini_hochberg(p_values) -> np.ndarray:
    """Benjamini-Hochberg adjusted p-values (false discovery rate), NaN kept as NaN.

    Parameters
    ----------
    p_values : (m,) float array

    Returns
    -------
    (m,) float64 array
    """
    return _adjust_finite(p_values, _bh)
