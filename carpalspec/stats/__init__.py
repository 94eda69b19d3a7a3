"""Group statistics on GPS tables: Hotelling T^2 / MANOVA, permutation tests, corrections.

Arrays in, frozen results out. ``X`` and ``Y`` are ``(n_subjects, n_coordinates)``
GPS matrices of two groups; ``groups`` is a list of such matrices.
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass
from functools import lru_cache

import numpy as np
import scipy.linalg
from scipy import stats as sps

# Permutation tests enumerate every relabelling when there are at most this
# many (10 vs 10 subjects: 184,756), else draw random ones.
MAX_EXACT = 200_000
_CHUNK = 50_000  # relabellings evaluated per vectorised step (memory ~ CHUNK * coordinates)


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


_SINGULAR = ("the pooled covariance is singular: subjects repeat one another (the same mesh "
             "listed twice?) or a coordinate does not vary")


def _singular(S: np.ndarray) -> bool:
    """Whether a covariance is singular to working precision (its condition number exceeds 1/eps
    where the diagonal is rescaled to 1, so scale alone never counts)."""
    d = np.sqrt(np.diag(S))
    if not np.all(d > 0) or not np.all(np.isfinite(S)):
        return True
    return bool(np.linalg.cond(S / np.outer(d, d)) > 1 / np.finfo(float).eps)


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


@dataclass(frozen=True)
class PermutationCurve:
    """Permutation p-values of every leading-coordinate prefix, from one set of relabellings.

    ``statistic[j]`` and ``p_values[j]`` belong to the first ``j + 1``
    coordinates; a prefix that cannot be tested (Hotelling with more
    coordinates than the subjects allow) has NaN.
    """

    statistic: np.ndarray
    p_values: np.ndarray
    method: str
    reason: str = ""
    # The smallest p-value these relabellings can give: exact, 1 (or 2, for two groups of one
    # size, whose swap gives the same statistic) over their number; Monte Carlo, 1 / (m + 1).
    smallest_p: float = float("nan")

    def result(self, k: int | None = None) -> TestResult:
        """The :class:`TestResult` of the first ``k`` coordinates (default: all)."""
        j = len(self.p_values) - 1 if k is None else k - 1
        if self.reason or np.isnan(self.p_values[j]):
            return _not_computable(self.method, self.reason or f"{j + 1} coordinates need more subjects")
        return TestResult(float(self.statistic[j]), float(self.p_values[j]), (), self.method)

    def min_coordinates(self, alpha: float = 0.05) -> int | None:
        """The fewest leading coordinates with ``p < alpha`` (paper fig. 4), or None."""
        hits = np.flatnonzero(self.p_values < alpha)
        return int(hits[0]) + 1 if hits.size else None


_STATISTICS = ("mean_distance", "hotelling", "between_groups", "standardized", "shrinkage_hotelling")


def _mean_difference(codes, Z, counts):
    """Group 0's mean minus group 1's for each relabelling, (m, p)."""
    sum_first = (codes == 0).astype(float) @ Z  # one product for all relabellings
    return sum_first / counts[0] - (Z.sum(axis=0) - sum_first) / counts[1]


def _t_values(d, Z, counts):
    """Pooled two-sample t of every coordinate for each relabelling's mean difference ``d``: the
    within-group sum of squares is the total's (fixed) minus the between-group part."""
    n1, n2 = counts
    total = ((Z - Z.mean(axis=0)) ** 2).sum(axis=0)
    within = np.maximum(total - n1 * n2 / (n1 + n2) * d**2, 0.0) / (n1 + n2 - 2)
    with np.errstate(divide="ignore", invalid="ignore"):
        return d / np.sqrt(within * (1 / n1 + 1 / n2))


def _prefix_statistic(codes, Z, counts, statistic, whiten=None, d=None):
    """Statistic of every prefix for each relabelling; ``codes`` (m, n) group labels 0..g-1;
    ``d``: their mean differences when the caller has them (two groups)."""
    if statistic == "between_groups":
        onehot = (codes[:, None, :] == np.arange(len(counts))[None, :, None]).astype(float)
        spread = onehot @ Z / counts[None, :, None] - Z.mean(axis=0)  # (m, g, p)
        return np.cumsum(np.einsum("g,mgp->mp", counts, spread**2), axis=1)
    d = _mean_difference(codes, Z, counts) if d is None else d
    if statistic == "mean_distance":
        return np.sqrt(np.cumsum(d**2, axis=1))
    if statistic == "standardized":
        return np.cumsum(_t_values(d, Z, counts) ** 2, axis=1)
    if statistic == "shrinkage_hotelling":  # one whitening per prefix: the shrinkage depends on it
        return np.stack([np.full(len(d), np.nan) if w is None else np.sum((d[:, :len(w)] @ w.T) ** 2, axis=1)
                         for w in whiten], axis=1)
    return np.cumsum((d[:, :whiten.shape[0]] @ whiten.T) ** 2, axis=1)  # d_k^T T_k^-1 d_k


@lru_cache(maxsize=8)
def _all_splits(n: int, n_first: int) -> np.ndarray:
    """Every relabelling of ``n`` subjects with ``n_first`` in group 0, as (C(n, n_first), n) codes."""
    combos = np.fromiter(itertools.chain.from_iterable(itertools.combinations(range(n), n_first)),
                         dtype=np.int64).reshape(-1, n_first)
    codes = np.ones((len(combos), n), dtype=np.int8)
    np.put_along_axis(codes, combos, 0, axis=1)
    codes.flags.writeable = False
    return codes


def _relabellings(sizes, n_permutations: int, seed: int, max_exact: int):
    """``(chunks, exact, count)``: the relabellings of subjects in groups of ``sizes`` as code
    chunks (all of them for two groups when there are at most ``max_exact``, else
    ``n_permutations`` seeded random ones), whether they are exact, and how many there are.
    Every test of one cell that takes the same arguments sees the same relabellings."""
    n = int(sum(sizes))
    n_total = math.comb(n, sizes[0]) if len(sizes) == 2 else max_exact + 1
    if n_total <= max_exact:
        splits = _all_splits(n, sizes[0])
        return (splits[start:start + _CHUNK] for start in range(0, n_total, _CHUNK)), True, n_total
    observed_codes = np.repeat(np.arange(len(sizes)), sizes)

    def draws():
        rng = np.random.default_rng(seed)
        for start in range(0, n_permutations, _CHUNK):
            m = min(_CHUNK, n_permutations - start)
            yield rng.permuted(np.broadcast_to(observed_codes, (m, n)), axis=1)
    return draws(), False, n_permutations


def permutation_curve(groups, *, statistic: str = "mean_distance", n_permutations: int = 1000,
                      seed: int = 0, max_exact: int = MAX_EXACT, prefixes: bool = True) -> PermutationCurve:
    """Permutation tests of "the groups have the same distribution" for every prefix of coordinates.

    ``statistic``: ``"mean_distance"``, the Euclidean distance between the two
    group mean vectors (the paper's choice); ``"hotelling"``, T^2 (the
    relabellings keep the total scatter ``T`` fixed, so T^2 is a monotone
    function of ``d^T T^-1 d``, computed for all prefixes at once from the
    Cholesky factor of ``T``); ``"between_groups"``, the between-group sum of
    squares ``sum_g n_g |mean_g - mean|^2`` (any number of groups; for two it
    orders relabellings exactly like ``mean_distance``).

    Two groups with at most ``max_exact`` relabellings ``C(n1 + n2, n1)``:
    all are enumerated and the p-value is exact, the fraction of relabellings
    (the observed one included) whose statistic is at least the observed.
    Otherwise ``n_permutations`` random relabellings (seeded, the same for every
    prefix) give the Monte Carlo p-value ``(b + 1) / (m + 1)``. ``prefixes=False``: only the
    test of all coordinates is needed (``shrinkage_hotelling`` then skips the shorter prefixes,
    NaN; the other statistics give every prefix at no extra cost).
    """
    groups = [np.asarray(g, float) for g in groups]
    sizes = [len(g) for g in groups]
    if statistic not in _STATISTICS:
        raise ValueError(f"statistic must be one of {', '.join(_STATISTICS)}, got {statistic!r}")
    method = f"permutation ({statistic})"
    p = groups[0].shape[1]
    nan = np.full(p, np.nan)
    if len(groups) < 2 or min(sizes) < 2:
        reason = (f"n = {sizes[0]} vs {sizes[1]}: each group needs >= 2 subjects" if len(groups) == 2
                  else f"needs >= 2 groups of >= 2 subjects, have sizes {sizes}")
        return PermutationCurve(nan, nan, method, reason)
    if len(groups) > 2 and statistic != "between_groups":
        raise ValueError(f"{statistic!r} compares two groups; use 'between_groups' for {len(groups)}")
    Z = np.vstack(groups)
    n, counts = len(Z), np.array(sizes, float)
    observed_codes = np.repeat(np.arange(len(groups)), sizes)
    whiten = _whitening(Z, statistic, None if prefixes else [p])
    if statistic == "hotelling" and whiten is None:
        return PermutationCurve(nan, nan, method, f"{p} coordinates need more than {n} subjects")

    def stat(codes):
        values = _prefix_statistic(codes, Z, counts, statistic, whiten)
        return np.pad(values, ((0, 0), (0, p - values.shape[1])), constant_values=np.nan)

    observed = stat(observed_codes[None])[0]
    threshold = observed * (1 - 1e-12)  # relabellings equal to the observed up to rounding count
    hits = np.zeros(p)
    chunks, exact, count = _relabellings(sizes, n_permutations, seed, max_exact)
    for codes in chunks:
        hits += np.sum(stat(codes) >= threshold, axis=0)
    if exact:
        p_values = np.where(np.isnan(observed), np.nan, hits / count)
        smallest = (2 if sizes[0] == sizes[1] else 1) / count
        return PermutationCurve(observed, p_values, method + ", exact", smallest_p=smallest)
    p_values = np.where(np.isnan(observed), np.nan, (hits + 1) / (count + 1))
    return PermutationCurve(observed, p_values, method + f", {count} random", smallest_p=1 / (count + 1))


@dataclass(frozen=True)
class SelectionAdjusted:
    """Results that account for choosing among coordinates or prefixes, from one set of
    relabellings (the same ones :func:`permutation_curve` uses with the same arguments).

    ``t``: the pooled two-sample t of each coordinate; ``max_t_p``: its Westfall-Young
    single-step max-T adjusted p (the share of relabellings whose largest ``|t|`` over all the
    coordinates reaches this one's; family-wise error control over the coordinates);
    ``prefix_min_p``: the smallest p over the leading-coordinate prefixes of ``statistic`` (what
    figure 4 picks from) and ``prefix_p`` the p of that minimum (the share of relabellings whose
    own smallest prefix p is as small); ``max_abs_g``: the largest ``|Hedges' g|``,
    ``max_abs_g_p`` its p (equal to the smallest ``max_t_p``: g is t times one constant), and
    ``max_abs_g_null95`` the 95th percentile of the largest ``|g|`` under relabelling.
    """

    t: np.ndarray
    max_t_p: np.ndarray
    prefix_min_p: float
    prefix_p: float
    max_abs_g: float
    max_abs_g_p: float
    max_abs_g_null95: float
    method: str
    reason: str = ""


def selection_adjusted(X: np.ndarray, Y: np.ndarray, *, statistic: str = "mean_distance",
                       n_permutations: int = 1000, seed: int = 0, max_exact: int = MAX_EXACT,
                       family: int | None = None, prefixes: bool = True) -> SelectionAdjusted:
    """Max-T adjusted coordinates, the prefix-selection p and the max-|g| null of two groups
    (see :class:`SelectionAdjusted`); ``statistic`` is the prefix curve's (see
    :func:`permutation_curve`, two groups), over every coordinate of ``X`` and ``Y``;
    ``family``: the leading coordinates the max-T adjustment and max-|g| cover (default all;
    ``t`` and ``max_t_p`` have that many). ``prefixes=False`` skips the prefix-selection p
    (NaN), the costly part."""
    X, Y = np.asarray(X, float), np.asarray(Y, float)
    n1, n2, p = len(X), len(Y), X.shape[1]
    family = p if family is None else min(int(family), p)
    nan = np.full(p, np.nan)
    if min(n1, n2) < 2:
        return SelectionAdjusted(nan, nan, np.nan, np.nan, np.nan, np.nan, np.nan, "",
                                 f"n = {n1} vs {n2}: each group needs >= 2 subjects")
    Z, counts = np.vstack([X, Y]), np.array([n1, n2], float)
    observed_codes = np.repeat([0, 1], [n1, n2])[None]
    whiten = _whitening(Z, statistic)
    if statistic == "hotelling" and whiten is None:
        return SelectionAdjusted(nan, nan, np.nan, np.nan, np.nan, np.nan, np.nan, "",
                                 f"{p} coordinates need more than {n1 + n2} subjects")

    def curve(codes, d):
        values = _prefix_statistic(codes, Z, counts, statistic, whiten, d)
        return np.pad(values, ((0, 0), (0, p - values.shape[1])), constant_values=np.nan)

    Zf = Z[:, :family]
    t_obs = _t_values(_mean_difference(observed_codes, Zf, counts), Zf, counts)[0]
    chunks, exact, count = _relabellings([n1, n2], n_permutations, seed, max_exact)
    max_t, curves = [], []
    for codes in chunks:
        d = _mean_difference(codes, Z if prefixes else Zf, counts)
        max_t.append(np.nanmax(np.abs(_t_values(d[:, :family], Zf, counts)), axis=1))
        if prefixes:
            curves.append(curve(codes, d))
    max_t = np.concatenate(max_t)
    if not exact:  # the observed labelling joins the random ones: (b + 1) / (m + 1)
        max_t = np.r_[np.nanmax(np.abs(t_obs)), max_t]
    max_t_p = np.array([np.mean(max_t >= abs(t) * (1 - 1e-12)) if np.isfinite(t) else np.nan for t in t_obs])
    observed_min = prefix_p = np.nan
    if prefixes:
        curves, observed_curve = np.concatenate(curves), curve(observed_codes, None)[0]
        if not exact:
            curves = np.vstack([observed_curve, curves])
        observed_min, prefix_p = _prefix_selection(curves, observed_curve)
    scale = (1 - 3 / (4 * (n1 + n2) - 9)) * math.sqrt(1 / n1 + 1 / n2)  # g = J d / s = scale * t
    method = f"permutation ({statistic}), {'exact' if exact else f'{count} random'}"
    return SelectionAdjusted(t_obs, max_t_p, observed_min, prefix_p, float(np.nanmax(np.abs(t_obs)) * scale),
                             float(np.nanmin(max_t_p)), float(np.quantile(max_t, 0.95) * scale), method)


def _prefix_selection(curves: np.ndarray, observed: np.ndarray):
    """``(smallest observed prefix p, its p)``: the share of labellings (rows of ``curves``, the
    observed among them) whose own smallest prefix p, against all the labellings, is at most the
    observed smallest. A labelling's p for prefix j is at most that ``p_min`` exactly when its
    statistic exceeds the ``(K + 1)``-th largest of column j, ``K = p_min m``: one partial sort
    per column instead of ranking every labelling (30 prefixes of 184,756: 40 ms, not 600)."""
    m = len(curves)
    usable = np.flatnonzero(~np.isnan(observed))
    if not len(usable):  # no prefix could be tested
        return np.nan, np.nan
    counts = [int(np.sum(curves[:, j] >= observed[j] * (1 - 1e-12))) for j in usable]
    observed_min = min(counts) / m
    if min(counts) >= m:
        return observed_min, 1.0
    thresholds = np.array([np.partition(curves[:, j], m - min(counts) - 1)[m - min(counts) - 1] for j in usable])
    beyond = curves[:, usable] * (1 - 1e-12) > thresholds  # more than K labellings at or above: not beyond
    return observed_min, float(np.mean(beyond.any(axis=1)))


def hedges_g_interval(X: np.ndarray, Y: np.ndarray, level: float = 0.95):
    """``(g, low, high)`` per coordinate: Hedges' g and the exact confidence interval of the
    standardised mean difference, from the noncentral t distribution of the pooled t (its
    noncentrality ``delta / sqrt(1/n1 + 1/n2)``, inverted at ``(1 -+ level) / 2``); NaN where
    undefined."""
    from scipy.optimize import brentq

    X, Y = np.atleast_2d(np.asarray(X, float)), np.atleast_2d(np.asarray(Y, float))
    n1, n2 = len(X), len(Y)
    g = hedges_g(X, Y)
    low, high = np.full_like(g, np.nan), np.full_like(g, np.nan)
    if min(n1, n2) < 2:
        return g, low, high
    df, root = n1 + n2 - 2, math.sqrt(1 / n1 + 1 / n2)
    t = g / (1 - 3 / (4 * (n1 + n2) - 9)) / root
    tail = (1 - level) / 2
    for j, tj in enumerate(t):
        if not np.isfinite(tj):
            continue
        # sf(t; nc) grows with nc, cdf(t; nc) falls: step out from t by about the interval's
        # half-width until the sign changes (far out scipy's nct is NaN), then Brent.
        step = math.sqrt(1 + tj * tj / (2 * df))
        for k, f in ((0, lambda nc: sps.nct.sf(tj, df, nc) - tail), (1, lambda nc: sps.nct.cdf(tj, df, nc) - tail)):
            a, b = tj, tj - step if k == 0 else tj + step
            while f(b) * f(a) > 0:
                a, b = b, b - step if k == 0 else b + step
            (low if k == 0 else high)[j] = brentq(f, min(a, b), max(a, b), xtol=1e-12) * root
    return g, low, high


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
    """Ledoit-Wolf (2004) shrinkage of the covariance of centred rows ``U`` towards ``mu I``, as
    scikit-learn's ``ledoit_wolf(U, assume_centered=True)`` (tested equal), without its overhead
    (17 prefixes of one cell: 1 ms instead of 20)."""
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


def permutation_test(X: np.ndarray, Y: np.ndarray, *, statistic: str = "mean_distance",
                     n_permutations: int = 1000, seed: int = 0, max_exact: int = MAX_EXACT) -> TestResult:
    """Permutation test of two groups on all their coordinates (see :func:`permutation_curve`)."""
    return permutation_curve([X, Y], statistic=statistic, n_permutations=n_permutations,
                             seed=seed, max_exact=max_exact).result()


def min_coordinates(*groups: np.ndarray, test, alpha: float = 0.05):
    """The fewest leading coordinates whose test reaches ``p < alpha`` (paper fig. 4), or None.

    ``test(*[g[:, :k] for g in groups])`` must return a :class:`TestResult`.
    """
    for k in range(1, groups[0].shape[1] + 1):
        result = test(*[g[:, :k] for g in groups])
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


# The rank-sum test is exact (its null distribution counted) up to this many subjects in all.
MAX_EXACT_RANKS = 200


def rank_sum_test(x: np.ndarray, y: np.ndarray) -> TestResult:
    """Wilcoxon rank-sum (Mann-Whitney U) test of one coordinate, two-sided.

    Exact up to ``MAX_EXACT_RANKS`` subjects: the share of all ``C(n1 + n2, n1)`` splits of the
    ranks whose U is at least as far from its mean as the observed, mid-ranks for tied values
    (the exact conditional p), counted by the subset-sum recursion rather than listed. scipy's
    ``method="auto"`` is exact only up to 8 per group without ties (up to 0.009 off at 10 + 10).
    Beyond: the normal approximation with the tie correction. ``statistic`` is U of ``x``;
    the rank-biserial effect size is ``2 U / (n1 n2) - 1``.
    """
    x, y = np.asarray(x, float), np.asarray(y, float)
    method = "Wilcoxon rank-sum"
    n1, n2 = len(x), len(y)
    if min(n1, n2) < 2:
        return _not_computable(method, f"n = {n1} vs {n2}: each side needs >= 2")
    ranks = sps.rankdata(np.r_[x, y])
    u = float(ranks[:n1].sum() - n1 * (n1 + 1) / 2)
    if n1 + n2 > MAX_EXACT_RANKS:
        result = sps.mannwhitneyu(x, y, alternative="two-sided", method="asymptotic", use_continuity=True)
        return TestResult(u, float(result.pvalue), (), method + ", normal approximation")
    doubled = np.rint(2 * ranks).astype(np.int64)  # mid-ranks are multiples of 1/2
    counts = _subset_sums(doubled, n1)  # counts[s]: splits whose first group's doubled rank sum is s
    u_of = np.arange(len(counts)) / 2 - n1 * (n1 + 1) / 2
    far = np.abs(u_of - n1 * n2 / 2) >= abs(u - n1 * n2 / 2) - 1e-9
    return TestResult(u, float(counts[far].sum() / counts.sum()), (), method + ", exact")


def _subset_sums(values: np.ndarray, size: int) -> np.ndarray:
    """How many ``size``-element subsets of the non-negative integers ``values`` have each sum
    (index = sum); float counts (exact below 2^53, relative rounding ~1e-16 beyond)."""
    table = np.zeros((size + 1, int(values.sum()) + 1))
    table[0, 0] = 1.0
    for v in values:  # add one element: subsets of k elements now also come from k - 1 and v
        table[1:, v:] += table[:-1, :len(table[0]) - v].copy()
    return table[size]


def signed_rank_test(x: np.ndarray, y: np.ndarray) -> TestResult:
    """Wilcoxon signed-rank test of paired ``x - y`` (same subjects), two-sided.

    ``statistic`` is the sum of the ranks of the positive differences; its
    matched-pairs rank-biserial effect size is ``2 W+ / (n (n + 1) / 2) - 1``.
    """
    d = np.asarray(x, float) - np.asarray(y, float)
    method = "Wilcoxon signed-rank (paired)"
    if len(d) < 2:
        return _not_computable(method, f"{len(d)} pairs: needs >= 2")
    if np.all(d == 0):
        return _not_computable(method, "all paired differences are zero")
    ranks = sps.rankdata(np.abs(d[d != 0]))
    w_plus = float(ranks[d[d != 0] > 0].sum())
    result = sps.wilcoxon(d, alternative="two-sided", zero_method="wilcox", method="auto")
    return TestResult(w_plus, float(result.pvalue), (), method)


def covariate_matrix(columns) -> np.ndarray:
    """Covariates as a design block: numeric columns as they are, any other column as 0/1
    indicators of its values but the first (e.g. dominant side: left/right -> one column).
    ``columns``: a list of per-subject value lists. ValueError for a missing value."""
    blocks = []
    for values in columns:
        values = ["" if v is None else str(v).strip() for v in values]
        if any(v in ("", "nan") for v in values):
            raise ValueError("a covariate is missing for some subjects")
        try:
            blocks.append(np.array([float(v) for v in values])[:, None])
        except ValueError:
            levels = sorted(set(values))
            blocks.append(np.array([[v == lv for lv in levels[1:]] for v in values], dtype=float))
    return np.hstack(blocks) if blocks else np.zeros((0, 0))


def _group_t(Y, design, column: int):
    """t of one design column's coefficient in the OLS fit of every column of ``Y`` (..., n, p)."""
    inverse = np.linalg.inv(design.T @ design)
    beta = np.einsum("qn,...np->...qp", inverse @ design.T, Y)
    residual = Y - np.einsum("nq,...qp->...np", design, beta)
    s2 = np.einsum("...np,...np->...p", residual, residual) / (design.shape[0] - design.shape[1])
    with np.errstate(divide="ignore", invalid="ignore"):
        return beta[..., column, :] / np.sqrt(s2 * inverse[column, column])


def freedman_lane(Y: np.ndarray, group: np.ndarray, covariates: np.ndarray, *, n_permutations: int = 1000,
                  seed: int = 0) -> TestResult:
    """The group effect on ``Y`` (n, p) adjusted for ``covariates`` (n, c), by permutation of the
    residuals of the reduced model ``Y ~ 1 + covariates`` (Freedman and Lane 1983): each
    permuted data set is its fitted values plus permuted residuals, refitted with the group.
    The statistic is the sum over the coordinates of the squared t of the group coefficient
    (each coordinate on its own scale); ``p = (b + 1) / (m + 1)``. ``group``: 0/1 per subject."""
    Y, group = np.asarray(Y, float), np.asarray(group, float)
    covariates = np.asarray(covariates, float).reshape(len(Y), -1)
    n, p = Y.shape
    method = f"Freedman-Lane permutation, {covariates.shape[1]} covariate columns, {n_permutations} random"
    reduced = np.column_stack([np.ones(n), covariates])
    full = np.column_stack([np.ones(n), group, covariates])
    if n - full.shape[1] < 2:
        return _not_computable(method, f"{full.shape[1]} model terms need more than {full.shape[1] + 1} subjects, have {n}")
    if np.linalg.matrix_rank(full) < full.shape[1]:
        return _not_computable(method, "the group is a function of the covariates (or a covariate is constant)")
    fitted = reduced @ np.linalg.lstsq(reduced, Y, rcond=None)[0]
    residual = Y - fitted
    observed = float(np.nansum(_group_t(Y, full, 1) ** 2))
    rng = np.random.default_rng(seed)
    hits = 0
    for start in range(0, n_permutations, 2000):
        m = min(2000, n_permutations - start)
        order = rng.permuted(np.broadcast_to(np.arange(n), (m, n)), axis=1)
        stat = np.nansum(_group_t(fitted + residual[order], full, 1) ** 2, axis=1)
        hits += int(np.sum(stat >= observed * (1 - 1e-12)))
    return TestResult(observed, (hits + 1) / (n_permutations + 1), (), method)


def mancova(Y: np.ndarray, group: np.ndarray, covariates: np.ndarray) -> TestResult:
    """The parametric peer of :func:`freedman_lane`: Wilks' lambda of the group term in the
    multivariate regression ``Y ~ 1 + group + covariates``, with its exact F (one-degree-of-
    freedom term: ``F = (1 - L) / L (df_e - p + 1) / p`` on ``(p, df_e - p + 1)``)."""
    Y, group = np.asarray(Y, float), np.asarray(group, float)
    covariates = np.asarray(covariates, float).reshape(len(Y), -1)
    n, p = Y.shape
    method = "MANCOVA (Wilks' lambda of the group)"
    full = np.column_stack([np.ones(n), group, covariates])
    reduced = np.delete(full, 1, axis=1)
    df_e = n - full.shape[1]
    if df_e - p + 1 < 1:
        return _not_computable(method, f"{p} coordinates and {full.shape[1]} terms need more than "
                               f"{p + full.shape[1] - 1} subjects, have {n}")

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


def paired_equivalence_test(x: np.ndarray, y: np.ndarray, margin: float) -> TestResult:
    """Two one-sided paired t tests (TOST) of equivalence: is the mean of ``x - y`` within
    ``(-margin, margin)``? ``p`` is the larger of the two one-sided p-values; ``p < alpha``
    concludes equivalence (non-significance of a difference test does not). ``statistic`` is the
    mean difference."""
    d = np.asarray(x, float) - np.asarray(y, float)
    method = f"paired TOST, margin {margin:.3g}"
    if len(d) < 2:
        return _not_computable(method, f"{len(d)} pairs: needs >= 2")
    if not margin > 0:
        return _not_computable(method, "the margin must be positive")
    se = d.std(ddof=1) / math.sqrt(len(d))
    if se == 0:
        return TestResult(float(d.mean()), 0.0 if abs(d.mean()) < margin else 1.0, (len(d) - 1,), method)
    df = len(d) - 1
    lower = sps.t.sf((d.mean() + margin) / se, df)  # H0: mean <= -margin
    upper = sps.t.cdf((d.mean() - margin) / se, df)  # H0: mean >= margin
    return TestResult(float(d.mean()), float(max(lower, upper)), (df,), method)


def hedges_g(X: np.ndarray, Y: np.ndarray) -> np.ndarray:
    """Standardised mean difference per coordinate, ``(mean_x - mean_y) / pooled SD``,
    with Hedges' small-sample correction ``1 - 3 / (4 (n1 + n2) - 9)``; NaN where undefined."""
    X, Y = np.atleast_2d(np.asarray(X, float)), np.atleast_2d(np.asarray(Y, float))
    n1, n2 = len(X), len(Y)
    if min(n1, n2) < 2:
        return np.full(X.shape[1], np.nan)
    pooled = np.sqrt(((n1 - 1) * X.var(axis=0, ddof=1) + (n2 - 1) * Y.var(axis=0, ddof=1)) / (n1 + n2 - 2))
    with np.errstate(divide="ignore", invalid="ignore"):
        d = (X.mean(axis=0) - Y.mean(axis=0)) / pooled
    return d * (1 - 3 / (4 * (n1 + n2) - 9))


# Sign flips of paired tests are enumerated up to this many (20 pairs: 2^20, ~0.3 s).
MAX_EXACT_FLIPS = 2**20


def paired_sign_flip_test(X: np.ndarray, Y: np.ndarray, *, n_permutations: int = 1000, seed: int = 0,
                          max_exact: int = MAX_EXACT_FLIPS) -> TestResult:
    """Multivariate paired permutation test: are the mean paired differences zero?

    Rows of ``X`` and ``Y`` are the same subjects (e.g. right and left bone).
    Under the null each difference ``x_i - y_i`` is as likely as its negative;
    the statistic is the norm of the mean difference, and all ``2^n`` sign
    flips are enumerated when that is at most ``max_exact`` (20 pairs; else Monte Carlo,
    ``(b + 1) / (m + 1)``).
    """
    D = np.asarray(X, float) - np.asarray(Y, float)
    n = len(D)
    method = "paired sign-flip permutation (mean difference)"
    if n < 2:
        return _not_computable(method, f"{n} pairs: needs >= 2")
    return _sign_flip_test(lambda signs: np.linalg.norm(signs @ D / n, axis=1), n, n_permutations, seed,
                           max_exact, method)


def _sign_flip_test(statistic, n: int, n_permutations: int, seed: int, max_exact: int, method: str):
    """p of ``statistic(signs)`` (a value per row of a ``(m, n)`` block of +-1) against the all-plus
    row: over all ``2^n`` sign vectors when at most ``max_exact``, else ``n_permutations`` random
    ones with ``p = (b + 1) / (m + 1)``."""
    observed = float(statistic(np.ones((1, n)))[0])
    if 2**n <= max_exact:
        step = 2**14
        chunks = ((1.0 - 2.0 * ((np.arange(a, min(a + step, 2**n))[:, None] >> np.arange(n)) & 1))
                  for a in range(0, 2**n, step))
    else:
        rng = np.random.default_rng(seed)
        chunks = (rng.choice([-1.0, 1.0], size=(min(2000, n_permutations - a), n))
                  for a in range(0, n_permutations, 2000))
    hits = total = 0
    for signs in chunks:
        hits += int(np.sum(statistic(signs) >= observed * (1 - 1e-12)))
        total += len(signs)
    if 2**n <= max_exact:
        return TestResult(observed, hits / total, (), method + ", exact")
    return TestResult(observed, (hits + 1) / (total + 1), (), method + f", {n_permutations} random")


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


def side_and_dominance(right: np.ndarray, left: np.ndarray, dominant_right, *, n_permutations: int = 1000,
                       seed: int = 0, max_exact: int = MAX_EXACT_FLIPS) -> tuple[TestResult, TestResult]:
    """Right vs left adjusted for hand dominance, and dominant vs non-dominant adjusted for side.

    Rows of ``right`` and ``left`` are the same subjects; ``dominant_right`` is True where the
    subject's dominant hand is the right. With ``s = +1`` (right dominant) or ``-1`` the paired
    differences are modelled as ``right - left = a + b s``: ``a`` is the side effect, ``b`` the
    dominance effect. Each is tested adjusted for the other by sign flips of the residuals of the
    model without it (all ``2^n`` when at most ``max_exact``), statistic the sum of squared t over
    the coordinates. When every subject has the same dominant hand the two cannot be told apart
    and both are not computable.
    """
    D = np.atleast_2d(np.asarray(right, float) - np.asarray(left, float))
    s = np.where(np.asarray(dominant_right, bool), 1.0, -1.0)
    side = "right vs left adjusted for dominance (sign flips of residuals)"
    dominance = "dominant vs non-dominant adjusted for side (sign flips of residuals)"
    n_right = int(np.sum(s > 0))
    if len(D) < 4:
        reason = f"{len(D)} pairs: needs >= 4 to fit a side and a dominance effect"
    elif n_right in (0, len(D)):
        reason = (f"every subject's dominant hand is the {'right' if n_right else 'left'}: side and dominance "
                  "cannot be told apart")
    else:
        reason = ""
    if reason:
        return _not_computable(side, reason), _not_computable(dominance, reason)
    return (_intercept_by_flips(D, s, n_permutations, seed, max_exact, side),
            _intercept_by_flips(s[:, None] * D, s, n_permutations, seed, max_exact, dominance))


def classifier_test(X: np.ndarray, labels, *, n_splits: int = 5, n_permutations: int = 100,
                    seed: int = 0) -> TestResult:
    """Cross-validated accuracy of a classifier of ``labels`` from ``X``, with a permutation p-value.

    Logistic regression (scikit-learn: liblinear for two groups, lbfgs multinomial for more) on coordinates standardised
    with the training fold's mean and SD, stratified
    ``n_splits``-fold cross-validation (fewer folds when a group is smaller);
    the same is repeated on ``n_permutations`` seeded relabellings, and
    ``p = (b + 1) / (m + 1)`` with ``b`` the relabellings scoring at least the
    observed accuracy (scikit-learn's ``permutation_test_score``, without its
    per-call overhead). ``statistic`` is the mean accuracy over the folds.
    """
    import sklearn
    from sklearn.linear_model import LogisticRegression
    from sklearn.model_selection import StratifiedKFold

    X, labels = np.asarray(X, float), np.asarray(labels)
    names, sizes = np.unique(labels, return_counts=True)
    folds = int(min(n_splits, sizes.min())) if len(names) else 0
    method = f"logistic regression, {folds}-fold CV, {n_permutations} permutations"
    if len(names) < 2 or folds < 2:
        return _not_computable(method, "needs >= 2 groups of >= 2 subjects")
    rng = np.random.default_rng(seed)
    solver = "liblinear" if len(names) == 2 else "lbfgs"  # liblinear takes two classes only

    def accuracy(y):
        cv = StratifiedKFold(folds, shuffle=True, random_state=seed)
        scores = []
        for train, test in cv.split(X, y):
            centre, spread = X[train].mean(axis=0), X[train].std(axis=0)
            spread[spread == 0] = 1.0  # StandardScaler's rule for constant columns
            model = LogisticRegression(solver=solver).fit((X[train] - centre) / spread, y[train])
            scores.append(np.mean(model.predict((X[test] - centre) / spread) == y[test]))
        return float(np.mean(scores))

    with sklearn.config_context(assume_finite=True, skip_parameter_validation=True):
        observed = accuracy(labels)
        hits = sum(accuracy(rng.permutation(labels)) >= observed for _ in range(n_permutations))
    return TestResult(observed, (hits + 1) / (n_permutations + 1), (folds,), method)
