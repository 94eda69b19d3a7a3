"""Parametric multivariate tests and covariances: Hotelling T^2, MANOVA, Ledoit-Wolf shrinkage, whitening.

``X`` and ``Y`` are ``(n_subjects, n_coordinates)`` GPS matrices of two groups; ``groups`` is a list of such matrices.
"""

from __future__ import annotations

import math

import numpy as np
import scipy.linalg
from scipy import stats as sps

from .result import TestResult, _not_computable


def hotelling_t2(X: np.ndarray, Y: np.ndarray) -> TestResult:
    """Two-sample Hotelling T^2 with its exact F p-value (equal covariances assumed).

    ``F = (n - p - 1) / (p (n - 2)) T^2 ~ F(p, n - p - 1)``, ``n = n1 + n2``. Not computable when
    ``n - p - 1 < 1`` (fewer subjects than coordinates allow) or a group has fewer than 2 subjects.

    Parameters
    ----------
    X : (n1, p) float array
        The first group, a row per subject.
    Y : (n2, p) float array
        The second group.

    Returns
    -------
    TestResult
        ``statistic`` T^2, ``df`` ``(p, n - p - 1)``.
    """
    X, Y = np.asarray(X, float), np.asarray(Y, float)
    n1, n2, p = len(X), len(Y), X.shape[1]
    n = n1 + n2
    method = "Hotelling T^2"
    if min(n1, n2) < 2:
        return _not_computable(method, f"n = {n1} vs {n2}: each group needs >= 2 subjects")
    if n - p - 1 < 1:
        return _not_computable(method, f"{p} coordinates need more than {p + 1} subjects, have {n}")
    d = X.mean(axis=0) - Y.mean(axis=0)
    centred = np.vstack([X - X.mean(axis=0), Y - Y.mean(axis=0)])
    S = centred.T @ centred / (n - 2)
    if _singular(S):
        return _not_computable(method, _SINGULAR)
    # d^T S^-1 d from the QR factor of the centred data, R^T R = (n - 2) S: solving with R
    # meets the square root of S's condition number (GPS covariances reach 1e10 at 10 + 10:
    # up to 7e-6 relative error through S, 3e-11 through R, against a 60-digit reference).
    R = np.linalg.qr(centred, mode="r")
    y = scipy.linalg.solve_triangular(R, d, trans="T")
    t2 = float(n1 * n2 / n * (n - 2) * y @ y)
    df1, df2 = p, n - p - 1
    F = t2 * df2 / (p * (n - 2))
    return TestResult(t2, float(sps.f.sf(F, df1, df2)), (df1, df2), method)


_SINGULAR = (
    "the pooled covariance is singular: subjects repeat one another (the same mesh "
    "listed twice?) or a coordinate does not vary"
)


def _singular(S: np.ndarray) -> bool:
    """Whether a covariance is singular to working precision (its condition number exceeds 1/eps
    where the diagonal is rescaled to 1, so scale alone never counts)."""
    d = np.sqrt(np.diag(S))
    if not np.all(d > 0) or not np.all(np.isfinite(S)):
        return True
    return bool(np.linalg.cond(S / np.outer(d, d)) > 1 / np.finfo(float).eps)


def manova(groups, statistic: str = "wilks") -> TestResult:
    """One-way MANOVA across groups: Wilks' lambda or Pillai's trace with F approximations.

    The F approximations are Rao's (Wilks) and Pillai's, as in statsmodels; for two groups Wilks'
    F is exact and equals Hotelling's.

    Parameters
    ----------
    groups : sequence of (n_g, p) float arrays
        One array per group.
    statistic : {"wilks", "pillai"}

    Returns
    -------
    TestResult
    """
    groups = [np.asarray(g, float) for g in groups]
    p = groups[0].shape[1]
    N, g = sum(len(x) for x in groups), len(groups)
    q, v = g - 1, N - g
    method = {"wilks": "Wilks' lambda", "pillai": "Pillai's trace"}.get(statistic)
    if method is None:
        raise ValueError(f"statistic must be 'wilks' or 'pillai', got {statistic!r}")
    if g < 2 or min(len(x) for x in groups) < 2:
        return _not_computable(
            method, "needs >= 2 groups of >= 2 subjects, have sizes " + str([len(x) for x in groups])
        )
    if v < p:
        return _not_computable(method, f"{p} coordinates need more than {p + g - 1} subjects, have {N}")
    grand = np.vstack(groups).mean(axis=0)
    H = sum(len(x) * np.outer(x.mean(0) - grand, x.mean(0) - grand) for x in groups)
    E = sum((x - x.mean(0)).T @ (x - x.mean(0)) for x in groups)
    if _singular(E):
        return _not_computable(method, _SINGULAR)
    s, m, nn = min(p, q), (abs(p - q) - 1) / 2, (v - p - 1) / 2
    if statistic == "wilks":
        lam = float(np.linalg.det(E) / np.linalg.det(E + H))
        r, u = v - (p - q + 1) / 2, (p * q - 2) / 4
        t = math.sqrt((p**2 * q**2 - 4) / (p**2 + q**2 - 5)) if p**2 + q**2 - 5 > 0 else 1.0
        df1, df2 = p * q, r * t - 2 * u
        F = (1 - lam ** (1 / t)) / lam ** (1 / t) * df2 / df1
        return TestResult(lam, float(sps.f.sf(F, df1, df2)), (df1, df2), method)
    V = float(np.trace(H @ np.linalg.inv(H + E)))
    df1, df2 = s * (2 * m + s + 1), s * (2 * nn + s + 1)
    F = (2 * nn + s + 1) / (2 * m + s + 1) * V / (s - V)
    return TestResult(V, float(sps.f.sf(F, df1, df2)), (df1, df2), method)


def _whitening(Z: np.ndarray, statistic: str, only=None):
    """What ``_prefix_statistic`` whitens with: for ``hotelling`` the inverse Cholesky factor of
    the total scatter (None when not even one coordinate's is positive), for
    ``shrinkage_hotelling`` one per prefix (``only``: the prefixes needed), else None."""
    if statistic == "hotelling":
        centred = Z - Z.mean(axis=0)
        return _inverse_cholesky(centred.T @ centred, len(Z))
    if statistic == "shrinkage_hotelling":
        return _shrunk_whitenings(Z, only)
    return None


def _shrunk_whitenings(Z: np.ndarray, only=None) -> list:
    """Per prefix k, ``inv(chol(R_k)) / sd_k``: R_k the Ledoit-Wolf shrunk correlation of the first
    k coordinates of all subjects (target: the identity), sd_k their total SDs; None for the
    prefixes not in ``only`` (default: all)."""
    from scipy.linalg import cholesky, solve_triangular

    sd = Z.std(axis=0, ddof=1)
    sd = np.where(sd > 0, sd, 1.0)  # a constant coordinate adds nothing, whatever its scale
    U = (Z - Z.mean(axis=0)) / sd
    out = []
    for k in range(1, Z.shape[1] + 1):
        if only is not None and k not in only:
            out.append(None)
            continue
        R = ledoit_wolf_covariance(U[:, :k])
        out.append(solve_triangular(cholesky(R, lower=True), np.eye(k), lower=True) / sd[:k])
    return out


def ledoit_wolf_covariance(U: np.ndarray) -> np.ndarray:
    """Ledoit-Wolf (2004) shrinkage of the covariance of centred rows towards ``mu I``.

    As scikit-learn's ``ledoit_wolf(U, assume_centered=True)`` (tested equal), without its overhead
    (17 prefixes of one cell: 1 ms instead of 20).

    Parameters
    ----------
    U : (n, p) float array
        Centred rows.

    Returns
    -------
    (p, p) float64 array
    """
    n, p = U.shape
    S = U.T @ U / n
    mu = np.trace(S) / p
    squares = U * U
    beta = (np.sum(squares.T @ squares) / n - np.sum(S * S)) / (p * n)
    delta = np.sum((S - mu * np.eye(p)) ** 2) / p
    shrinkage = 0.0 if beta == 0 or delta == 0 else min(beta, delta) / delta  # one coordinate: delta 0
    return (1 - shrinkage) * S + shrinkage * mu * np.eye(p)


def _inverse_cholesky(T: np.ndarray, n: int):
    """``inv(chol(T_r))`` for the largest leading block ``T_r`` (r <= n - 1) that is positive definite."""
    from scipy.linalg import cholesky, solve_triangular

    for r in range(min(len(T), n - 1), 0, -1):
        try:
            factor = cholesky(T[:r, :r], lower=True)
        except np.linalg.LinAlgError:
            continue
        if np.min(np.abs(np.diag(factor))) > 1e-10 * np.sqrt(np.max(np.diag(T[:r, :r]))):
            return solve_triangular(factor, np.eye(r), lower=True)
    return None
