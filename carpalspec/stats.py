"""Group statistics on GPS tables: Hotelling T^2 / MANOVA, permutation tests, corrections.

Arrays in, frozen results out. ``X`` and ``Y`` are ``(n_subjects, n_coordinates)``
GPS matrices of two groups; ``groups`` is a list of such matrices.
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass

import numpy as np
from scipy import stats as sps

# Permutation tests enumerate every relabelling when there are at most this
# many (10 vs 10 subjects: 184,756), else draw random ones.
MAX_EXACT = 200_000
_CHUNK = 20_000  # relabellings evaluated per vectorised step (memory ~ CHUNK * n)


@dataclass(frozen=True)
class TestResult:
    """A test's outcome, or why it could not be computed (``p_value`` is then None)."""

    statistic: float | None
    p_value: float | None
    df: tuple = ()
    method: str = ""
    reason: str = ""


def _not_computable(method: str, reason: str) -> TestResult:
    return TestResult(None, None, (), method, reason)


def hotelling_t2(X: np.ndarray, Y: np.ndarray) -> TestResult:
    """Two-sample Hotelling T^2 with its exact F p-value (equal covariances assumed).

    ``F = (n - p - 1) / (p (n - 2)) T^2 ~ F(p, n - p - 1)``, ``n = n1 + n2``.
    Not computable when ``n - p - 1 < 1`` (fewer subjects than coordinates
    allow) or a group has fewer than 2 subjects.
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
    S = ((n1 - 1) * np.cov(X, rowvar=False).reshape(p, p)
         + (n2 - 1) * np.cov(Y, rowvar=False).reshape(p, p)) / (n - 2)
    t2 = float(n1 * n2 / n * d @ np.linalg.solve(S, d))
    df1, df2 = p, n - p - 1
    F = t2 * df2 / (p * (n - 2))
    return TestResult(t2, float(sps.f.sf(F, df1, df2)), (df1, df2), method)


def manova(groups, statistic: str = "wilks") -> TestResult:
    """One-way MANOVA across groups: Wilks' lambda or Pillai's trace with F approximations.

    The F approximations are Rao's (Wilks) and Pillai's, as in statsmodels;
    for two groups Wilks' F is exact and equals Hotelling's.
    """
    groups = [np.asarray(g, float) for g in groups]
    p = groups[0].shape[1]
    N, g = sum(len(x) for x in groups), len(groups)
    q, v = g - 1, N - g
    method = {"wilks": "Wilks' lambda", "pillai": "Pillai's trace"}.get(statistic)
    if method is None:
        raise ValueError(f"statistic must be 'wilks' or 'pillai', got {statistic!r}")
    if g < 2 or min(len(x) for x in groups) < 2:
        return _not_computable(method, "needs >= 2 groups of >= 2 subjects, have sizes "
                               + str([len(x) for x in groups]))
    if v < p:
        return _not_computable(method, f"{p} coordinates need more than {p + g - 1} subjects, have {N}")
    grand = np.vstack(groups).mean(axis=0)
    H = sum(len(x) * np.outer(x.mean(0) - grand, x.mean(0) - grand) for x in groups)
    E = sum((x - x.mean(0)).T @ (x - x.mean(0)) for x in groups)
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


def permutation_test(X: np.ndarray, Y: np.ndarray, *, statistic: str = "mean_distance",
                     n_permutations: int = 1000, seed: int = 0, max_exact: int = MAX_EXACT) -> TestResult:
    """Permutation test of "the groups have the same distribution".

    ``statistic``: ``"mean_distance"``, the Euclidean distance between the
    group mean vectors (the paper's choice), or ``"hotelling"`` (T^2; the
    permutations keep the total scatter fixed, so T^2 is a monotone function
    of ``d^T T^-1 d`` and is computed that way).

    When the number of relabellings ``C(n1 + n2, n1)`` is at most
    ``max_exact`` all are enumerated and the p-value is exact: the fraction
    of relabellings (the observed one included) whose statistic is at least
    the observed. Otherwise ``n_permutations`` random relabellings (seeded)
    give the Monte Carlo p-value ``(b + 1) / (m + 1)``.
    """
    X, Y = np.asarray(X, float), np.asarray(Y, float)
    n1, n2 = len(X), len(Y)
    n = n1 + n2
    method = f"permutation ({statistic})"
    if min(n1, n2) < 2:
        return _not_computable(method, f"n = {n1} vs {n2}: each group needs >= 2 subjects")
    if statistic not in ("mean_distance", "hotelling"):
        raise ValueError(f"statistic must be 'mean_distance' or 'hotelling', got {statistic!r}")
    Z = np.vstack([X, Y])
    total = Z.sum(axis=0)
    if statistic == "hotelling":
        centred = Z - Z.mean(axis=0)
        scatter = centred.T @ centred
        if np.linalg.matrix_rank(scatter) < scatter.shape[0]:
            return _not_computable(method, f"{Z.shape[1]} coordinates need more than {n} subjects")
        W = np.linalg.inv(scatter)

    def stat(sum_a):  # sum_a: (m, p) sums of group A for m relabellings
        d = sum_a / n1 - (total - sum_a) / n2
        if statistic == "mean_distance":
            return np.sqrt(np.einsum("ij,ij->i", d, d))
        return np.einsum("ij,jk,ik->i", d, W, d)

    observed = stat(X.sum(axis=0)[None])[0]
    threshold = observed * (1 - 1e-12)  # relabellings equal to the observed up to rounding count
    n_total = math.comb(n, n1)
    if n_total <= max_exact:
        count = 0
        combos = itertools.combinations(range(n), n1)
        while True:
            block = np.array(list(itertools.islice(combos, _CHUNK)), dtype=np.int64)
            if block.size == 0:
                break
            count += int(np.sum(stat(Z[block].sum(axis=1)) >= threshold))
        return TestResult(float(observed), count / n_total, (), method + ", exact")
    rng = np.random.default_rng(seed)
    hits = 0
    for start in range(0, n_permutations, _CHUNK):
        m = min(_CHUNK, n_permutations - start)
        idx = np.argsort(rng.random((m, n)), axis=1)[:, :n1]
        hits += int(np.sum(stat(Z[idx].sum(axis=1)) >= threshold))
    return TestResult(float(observed), (hits + 1) / (n_permutations + 1), (),
                      method + f", {n_permutations} random")


def min_coordinates(X: np.ndarray, Y: np.ndarray, test, *, alpha: float = 0.05):
    """The fewest leading coordinates whose test reaches ``p < alpha`` (paper fig. 4), or None.

    ``test(X[:, :k], Y[:, :k])`` must return a :class:`TestResult`.
    """
    for k in range(1, X.shape[1] + 1):
        result = test(X[:, :k], Y[:, :k])
        if result.p_value is not None and result.p_value < alpha:
            return k
    return None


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
    """Holm's step-down adjusted p-values (family-wise error), NaN kept as NaN."""
    return _adjust_finite(p_values, _holm)


def benjamini_hochberg(p_values) -> np.ndarray:
    """Benjamini-Hochberg adjusted p-values (false discovery rate), NaN kept as NaN."""
    return _adjust_finite(p_values, _bh)
