"""Where on the bone shape goes with a covariate (age, height, grip strength): per-vertex association
of a displacement map with one variable of the manifest, family-wise error controlled as the group maps.

At each vertex the displacement is fitted by ``1 + variable`` (``+ group`` when the cohort has two:
the association within the groups). The t of the variable's slope is tested against the maximum
``|t|`` over the vertices under Freedman-Lane permutation of the reduced model's residuals (Freedman
and Lane 1983, as :func:`carpalspec.stats.freedman_lane`; Winkler et al. 2014 for its use with
max-statistics). The variable's direction in shape space is the slope of every superimposed
coordinate on it: the displacement field of one unit of the variable.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .._repr import summarised
from ..stats.regression import coefficient_t
from ..stats.relabelling import TIES
from .local import LOCAL_PERMUTATIONS


@summarised
@dataclass(frozen=True)
class CovariateMap:
    """One variable's per-vertex association (:func:`covariate_map`).

    Parameters
    ----------
    variable : str
    t : (m,) float array
        Of the slope at each vertex.
    p_fwe : (m,) float array
        Against the maximum ``|t|`` over the vertices, ``(b + 1) / (B + 1)``.
    slope : (m,) float array
        Displacement per unit of the variable (mm per unit when the displacement is in mm).
    direction : (m, 3) float array or None
        Each superimposed coordinate's slope on the variable (given ``positions``).
    adjusted_for_group : bool
    permutations : int
    """

    variable: str
    t: np.ndarray
    p_fwe: np.ndarray
    slope: np.ndarray
    direction: np.ndarray | None
    adjusted_for_group: bool
    permutations: int


def covariate_map(
    D,
    values,
    *,
    group=None,
    positions=None,
    variable: str = "",
    n_permutations: int = LOCAL_PERMUTATIONS,
    seed: int = 0,
) -> CovariateMap:
    """Per-vertex association of ``D`` (n, m) with ``values`` (n,), FWE-controlled.

    Parameters
    ----------
    D : (n, m) float array
        A map per subject (normal displacement or a distance).
    values : (n,) float array
        The variable.
    group : (n,) array of 0 and 1, optional
        Adjust for it (the association within the groups).
    positions : (n, m, 3) float array, optional
        Superimposed positions, for the variable's direction in shape space.
    variable : str
        Its name.
    n_permutations : int
        At least 19.
    seed : int

    Returns
    -------
    CovariateMap
    """
    D = np.asarray(D, dtype=float)
    x = np.asarray(values, dtype=float)
    n = len(D)
    if D.ndim != 2 or x.shape != (n,) or not (np.all(np.isfinite(D)) and np.all(np.isfinite(x))):
        raise ValueError(f"covariate_map needs a finite (n, m) map and n values, got {D.shape} and {x.shape}")
    if isinstance(n_permutations, bool) or not isinstance(n_permutations, (int, np.integer)) or n_permutations < 19:
        raise ValueError(f"n_permutations must be an integer >= 19, got {n_permutations!r}")
    nuisance = [np.ones(n)] + ([np.asarray(group, dtype=float)] if group is not None else [])
    reduced = np.column_stack(nuisance)
    full = np.column_stack([*nuisance, x])
    if n - full.shape[1] < 2 or np.linalg.matrix_rank(full) < full.shape[1]:
        raise ValueError(
            f"{variable or 'the variable'}: {n} subjects cannot fit {full.shape[1]} terms (or the variable is "
            "constant, or a function of the group)"
        )
    column = full.shape[1] - 1
    t = coefficient_t(D, full, column)
    fitted = reduced @ np.linalg.lstsq(reduced, D, rcond=None)[0]
    residual = D - fitted
    rng = np.random.default_rng(seed)
    chunks = []
    for start in range(0, n_permutations, 100):  # 100 maps at a time: memory ~ 100 x vertices
        order = rng.permuted(np.broadcast_to(np.arange(n), (min(100, n_permutations - start), n)), axis=1)
        chunks.append(np.nanmax(np.abs(coefficient_t(fitted + residual[order], full, column)), axis=1))
    maxima = np.concatenate(chunks)
    hits = np.sum(maxima[None, :] >= np.abs(t)[:, None] * TIES, axis=1)
    coefficients = np.linalg.lstsq(full, D, rcond=None)[0]
    direction = None
    if positions is not None:
        P = np.asarray(positions, dtype=float)
        direction = np.linalg.lstsq(full, P.reshape(n, -1), rcond=None)[0][column].reshape(P.shape[1:])
    return CovariateMap(
        variable,
        t,
        (hits + 1) / (n_permutations + 1),
        coefficients[column],
        direction,
        group is not None,
        int(n_permutations),
    )
