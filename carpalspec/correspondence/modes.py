"""Vibration modes matched across subjects through a correspondence.

The paper assumes that eigenfunction i of one bone is eigenfunction i of another. When two
eigenvalues are close, their order can swap between subjects, and GPS coordinate i then
compares different modes. The functional map ``C`` of a template -> subject correspondence
(:func:`carpalspec.correspondence.dense.functional_map`) says which subject mode each template mode is:
``|C[i, j]|`` near 1. An assignment on ``|C|`` (the Hungarian method) gives, for template mode i,
the subject's mode ``match[i]``; the matched GPS takes coordinate i from that mode's eigenvalue.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.optimize import linear_sum_assignment

from .._repr import summarised
from ..spectral.gps import gps_values


@summarised
@dataclass(frozen=True)
class ModeMatch:
    """The subject's mode for each template mode.

    ``swapped`` (a property): how many of the modes are not the subject's own i-th.

    Parameters
    ----------
    match : (k,) int array
        ``match[i]``: the subject's mode (1-based) for template mode ``i + 1``.
    weight : (k,) float array
        Its ``|C|``: 1 for a mode carried over whole, lower when it mixes with others.
    """

    match: np.ndarray
    weight: np.ndarray

    @property
    def swapped(self) -> int:
        return int(np.sum(self.match != np.arange(1, len(self.match) + 1)))


def match_modes(C: np.ndarray, k: int | None = None) -> ModeMatch:
    """Match the template's modes 1..k to the subject's by maximising ``sum |C[i, match[i]]|``.

    Parameters
    ----------
    C : (K, K) float array
        Rows the template's basis, columns the subject's, the constant first.
    k : int, optional
        Modes matched (default all but the constant).

    Returns
    -------
    ModeMatch
    """
    W = np.abs(np.asarray(C)[1:, 1:])
    k = len(W) if k is None else k
    rows, cols = linear_sum_assignment(W[:k, :k], maximize=True)
    match = np.empty(k, dtype=np.int64)
    match[rows] = cols + 1
    return ModeMatch(match, W[np.arange(k), match - 1])


def matched_gps(values: np.ndarray, area: float, match: ModeMatch) -> np.ndarray:
    """GPS ``1/sqrt(lambda A)`` with coordinate i from the subject's mode ``match[i]``.

    Parameters
    ----------
    values : (K,) float array
        The subject's eigenvalues.
    area : float
    match : ModeMatch

    Returns
    -------
    (k,) float64 array
    """
    return gps_values(np.asarray(values, float)[match.match - 1], area)
