"""Tests adjusted for covariates: Freedman-Lane permutation, MANCOVA, and left/right adjusted for hand dominance."""

from __future__ import annotations

import numpy as np
from scipy import stats as sps

from .multivariate import _SINGULAR, _singular
from .relabelling import MAX_EXACT_FLIPS, TIES
from .resampling import _sign_flip_test
from .result import TestResult, _not_computable

# The spellings of a missing value in a table (lower case): pandas', R's and spreadsheets' alike.
MISSING = ("", "na", "n/a", "nan", "null", "none", "<na>", "nat")


def covariate_matrix(columns) -> np.ndarray:
    """Covariates as a design block: numeric columns as they are, others as 0/1 indicators.

    A non-numeric column becomes indicators of its values but the first (e.g. dominant side:
    left/right gives one column).

    Parameters
    ----------
    columns : list of list
        One list of per-subject values per covariate.

    Returns
    -------
    (n, c) float64 array

    Raises
    ------
    ValueError
        For a missing value.
    """
    blocks = []
    for values in columns:
        values = ["" if v is None else str(v).strip() for v in values]
        missing = sum(v.lower() in MISSING for v in values)
        if missing:  # every spelling of "missing": never a category of its own
            raise ValueError(f"a covariate is missing for {missing} of {len(values)} subjects (empty, NA, NaN or null)")
        try:
            blocks.append(np.array([float(v) for v in values])[:, None])
        except ValueError:
            levels = sorted(set(values))
            blocks.append(np.array([[v == lv for lv in levels[1:]] for v in values], dtype=float))
    return np.hstack(blocks) if blocks else np.zeros((0, 0))


def coefficient_t(Y, design, column: int):
    """The t of one design column's coefficient in the OLS fit of every column of ``Y``.

    Parameters
    ----------
    Y : (..., n, p) float array
        ``p`` responses of ``n`` subjects (a leading batch of data sets allowed).
    design : (n, q) float array
        Of full column rank.
    column : int
        The coefficient's column of ``design``.

    Returns
    -------
    (..., p) float array
        NaN where a response is fitted exactly.
    """
    inverse = np.linalg.inv(design.T @ design)
    beta = np.einsum("qn,...np->...qp", inverse @ design.T, Y)
    residual = Y - np.einsum("nq,...qp->...np", design, beta)
    s2 = np.einsum("...np,...np->...p", residual, residual) / (design.shape[0] - design.shape[1])
    with np.errstate(divide="ignore", invalid="ignore"):
        return beta[..., column, :] / np.sqrt(s2 * inverse[column, column])


def freedman_lane(
    Y: np.ndarray, group: np.ndarray, covariates: np.ndarray, *, n_permutations: int = 1000, seed: int = 0
) -> TestResult:
    """The group effect on ``Y`` adjusted for covariates, by permutation of the reduced model's residuals.

    Freedman and Lane (1983): each permuted data set is the fitted values of ``Y ~ 1 + covariates``
    plus its permuted residuals, refitted with the group. The statistic is the sum over the
    coordinates of the squared t of the group coefficient (each coordinate on its own scale);
    ``p = (b + 1) / (m + 1)``.

    Parameters
    ----------
    Y : (n, p) float array
    group : (n,) int array
        0/1 per subject.
    covariates : (n, c) float array
    n_permutations : int
        Random relabellings when they are not all enumerated.
    seed : int
        Of the random relabellings (the same for every test of a cell given the same arguments).

    Returns
    -------
    TestResult
    """
    Y, group = np.asarray(Y, float), np.asarray(group, float)
    covariates = np.asarray(covariates, float).reshape(len(Y), -1)
    n, p = Y.shape
    method = f"Freedman-Lane permutation, {covariates.shape[1]} covariate columns, {n_permutations} random"
    reduced = np.column_stack([np.ones(n), covariates])
    full = np.column_stack([np.ones(n), group, covariates])
    if n - full.shape[1] < 2:
        return _not_computable(
            method, f"{full.shape[1]} model terms need more than {full.shape[1] + 1} subjects, have {n}"
        )
    if np.linalg.matrix_rank(full) < full.shape[1]:
        return _not_computable(method, "the group is a function of the covariates (or a covariate is constant)")
    fitted = reduced @ np.linalg.lstsq(reduced, Y, rcond=None)[0]
    residual = Y - fitted
    observed = float(np.nansum(coefficient_t(Y, full, 1) ** 2))
    rng = np.random.default_rng(seed)
    hits = 0
    for start in range(0, n_permutations, 2000):
        m = min(2000, n_permutations - start)
        order = rng.permuted(np.broadcast_to(np.arange(n), (m, n)), axis=1)
        stat = np.nansum(coefficient_t(fitted + residual[order], full, 1) ** 2, axis=1)
        hits += int(np.sum(stat >= observed * TIES))
    return TestResult(observed, (hits + 1) / (n_permutations + 1), (), method)


def mancova(Y: np.ndarray, group: np.ndarray, covariates: np.ndarray) -> TestResult:
    """The parametric peer of :func:`freedman_lane`: Wilks' lambda of the group term, exact F.

    The multivariate regression ``Y ~ 1 + group + covariates``; for a one-degree-of-freedom term
    ``F = (1 - L) / L (df_e - p + 1) / p`` on ``(p, df_e - p + 1)``.

    Parameters
    ----------
    Y : (n, p) float array
    group : (n,) int array
        0/1 per subject.
    covariates : (n, c) float array

    Returns
    -------
    TestResult
        Not computable when the error degrees of freedom do not exceed the coordinates.
    """
    Y, group = np.asarray(Y, float), np.asarray(group, float)
    covariates = np.asarray(covariates, float).reshape(len(Y), -1)
    n, p = Y.shape
    method = "MANCOVA (Wilks' lambda of the group)"
    full = np.column_stack([np.ones(n), group, covariates])
    reduced = np.delete(full, 1, axis=1)
    df_e = n - full.shape[1]
    if df_e - p + 1 < 1:
        return _not_computable(
            method,
            f"{p} coordinates and {full.shape[1]} terms need more than {p + full.shape[1] - 1} subjects, have {n}",
        )

    def sscp(design):
        r = Y - design @ np.linalg.lstsq(design, Y, rcond=None)[0]
        return r.T @ r

    E, E0 = sscp(full), sscp(reduced)
    if _singular(E):
        return _not_computable(method, _SINGULAR)
    lam = float(np.linalg.det(E) / np.linalg.det(E0))
    df1, df2 = p, df_e - p + 1
    F = (1 - lam) / lam * df2 / df1
    return TestResult(lam, float(sps.f.sf(F, df1, df2)), (df1, df2), method)


def _intercept_by_flips(D, x, n_permutations, seed, max_exact, method):
    """The intercept ``a`` of ``D = a + c x + e`` (paired differences, one covariate), by sign
    flips of the residuals of ``D = c x + e`` (Freedman-Lane for a paired design): the statistic
    is the sum over the coordinates of the squared t of ``a``."""
    n = len(D)
    design = np.column_stack([np.ones(n), x])
    gram = design.T @ design
    A = np.linalg.solve(gram, design.T)
    fitted = x[:, None] * np.linalg.lstsq(x[:, None], D, rcond=None)[0]
    residual = D - fitted
    # For flipped data F + sign * R everything is linear in the signs: two products per block
    # (all 2^20 flips of 20 pairs and 17 coordinates in ~1 s).
    base, by_sign = A @ fitted, [A[q][:, None] * residual for q in range(2)]
    square, cross = np.sum(fitted**2 + residual**2, axis=0), 2 * fitted * residual
    scale = np.linalg.inv(gram)[0, 0] / (n - 2)

    def statistic(signs):
        beta = [base[q] + signs @ by_sign[q] for q in range(2)]
        explained = gram[0, 0] * beta[0] ** 2 + 2 * gram[0, 1] * beta[0] * beta[1] + gram[1, 1] * beta[1] ** 2
        variance = np.maximum(square + signs @ cross - explained, 0.0) * scale
        with np.errstate(divide="ignore", invalid="ignore"):
            return np.nansum(beta[0] ** 2 / variance, axis=1)

    return _sign_flip_test(statistic, n, n_permutations, seed, max_exact, method)


def side_and_dominance(
    right: np.ndarray,
    left: np.ndarray,
    dominant_right,
    *,
    n_permutations: int = 1000,
    seed: int = 0,
    max_exact: int = MAX_EXACT_FLIPS,
) -> tuple[TestResult, TestResult]:
    """Right vs left adjusted for hand dominance, and dominant vs non-dominant adjusted for side.

    With ``s = +1`` (right dominant) or ``-1`` the paired differences are modelled as
    ``right - left = a + b s``: ``a`` is the side effect, ``b`` the dominance effect. Each is tested
    adjusted for the other by sign flips of the residuals of the model without it (all ``2^n`` when
    at most ``max_exact``), statistic the sum of squared t over the coordinates. When every subject
    has the same dominant hand the two cannot be told apart and both are not computable.

    Parameters
    ----------
    right, left : (n, p) float arrays
        The same subjects in the same rows.
    dominant_right : (n,) bool array
        True where the subject's dominant hand is the right.
    n_permutations : int
        Random relabellings when they are not all enumerated.
    seed : int
        Of the random relabellings (the same for every test of a cell given the same arguments).
    max_exact : int

    Returns
    -------
    side : TestResult
    dominance : TestResult
    """
    D = np.atleast_2d(np.asarray(right, float) - np.asarray(left, float))
    s = np.where(np.asarray(dominant_right, bool), 1.0, -1.0)
    side = "right vs left adjusted for dominance (sign flips of residuals)"
    dominance = "dominant vs non-dominant adjusted for side (sign flips of residuals)"
    n_right = int(np.sum(s > 0))
    if len(D) < 4:
        reason = f"{len(D)} pairs: needs >= 4 to fit a side and a dominance effect"
    elif n_right in (0, len(D)):
        reason = (
            f"every subject's dominant hand is the {'right' if n_right else 'left'}: side and dominance "
            "cannot be told apart"
        )
    else:
        reason = ""
    if reason:
        return _not_computable(side, reason), _not_computable(dominance, reason)
    return (
        _intercept_by_flips(D, s, n_permutations, seed, max_exact, side),
        _intercept_by_flips(s[:, None] * D, s, n_permutations, seed, max_exact, dominance),
    )
