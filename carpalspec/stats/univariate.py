"""Per-coordinate tests and effect sizes: rank-sum, signed-rank, paired equivalence (TOST), Hedges' g."""

from __future__ import annotations

import functools
import math

import numpy as np
from scipy import stats as sps

from .result import TestResult, _not_computable


def hedges_g_interval(X: np.ndarray, Y: np.ndarray, level: float = 0.95):
    """Hedges' g and the exact confidence interval of the standardised mean difference, per coordinate.

    From the noncentral t distribution of the pooled t (its noncentrality
    ``delta / sqrt(1/n1 + 1/n2)``, inverted at ``(1 -+ level) / 2``).

    Parameters
    ----------
    X : (n1, p) float array
        The first group, a row per subject.
    Y : (n2, p) float array
        The second group.
    level : float
        Coverage of each interval.

    Returns
    -------
    g, low, high : (p,) float64 arrays
        NaN where undefined.
    """
    X, Y = np.atleast_2d(np.asarray(X, float)), np.atleast_2d(np.asarray(Y, float))
    n1, n2 = len(X), len(Y)
    g = hedges_g(X, Y)
    low, high = np.full_like(g, np.nan), np.full_like(g, np.nan)
    if min(n1, n2) < 2:
        return g, low, high
    df, root = n1 + n2 - 2, math.sqrt(1 / n1 + 1 / n2)
    t = g / (1 - 3 / (4 * (n1 + n2) - 9)) / root
    tail = (1 - level) / 2
    finite = np.isfinite(t)
    low[finite] = _noncentrality(t[finite], df, tail, lower=True) * root
    high[finite] = _noncentrality(t[finite], df, tail, lower=False) * root
    return g, low, high


def _noncentrality(t: np.ndarray, df: int, tail: float, *, lower: bool) -> np.ndarray:
    """The noncentrality putting ``tail`` of the noncentral t above ``t`` (``lower``) or below it.

    All coordinates at once: sf(t; nc) grows with nc, cdf(t; nc) falls. Each bracket steps out
    from t by about the interval's half-width until the sign changes (far out scipy's nct is
    NaN), then Chandrupatla's method to 1e-12 (as Brent's, coordinate by coordinate, before).
    """
    from scipy.optimize import elementwise

    tail_of = sps.nct.sf if lower else sps.nct.cdf

    def f(nc, t):
        return tail_of(t, df, nc) - tail

    step = np.sqrt(1 + t * t / (2 * df)) * (-1.0 if lower else 1.0)
    a, b = t.copy(), t + step
    fa, fb = f(a, t), f(b, t)
    while np.any(same := fa * fb > 0):
        a[same], fa[same] = b[same], fb[same]
        b[same] += step[same]
        fb[same] = f(b[same], t[same])
    found = elementwise.find_root(f, (np.minimum(a, b), np.maximum(a, b)), args=(t,), tolerances={"xatol": 1e-12})
    return found.x


def simultaneous_hedges_g_intervals(X: np.ndarray, Y: np.ndarray, max_abs_g_null95: float):
    """Intervals of Hedges' g per coordinate that hold for all the coordinates at once at 95%.

    The max-T null's 95th percentile of the largest ``|g|`` is turned into the per-coordinate level
    it implies, and each coordinate's interval is inverted through the noncentral t as
    :func:`hedges_g_interval` does. So the interval of a coordinate picked for its largest ``|t|``
    keeps its coverage (a fixed-coordinate 95% interval beside the max covered 72.5% under the
    null); the noncentral inversion keeps it under an effect too.

    Parameters
    ----------
    X : (n1, p) float array
        The first group, a row per subject.
    Y : (n2, p) float array
        The second group.
    max_abs_g_null95 : float
        From :func:`~carpalspec.stats.selection_adjusted` on the same X and Y.

    Returns
    -------
    g, low, high : (p,) float64 arrays
        NaN where undefined.
    """
    X, Y = np.atleast_2d(np.asarray(X, float)), np.atleast_2d(np.asarray(Y, float))
    n1, n2 = len(X), len(Y)
    if min(n1, n2) < 2 or not np.isfinite(max_abs_g_null95):
        nan = np.full(X.shape[1], np.nan)
        return hedges_g(X, Y), nan, nan.copy()
    scale = (1 - 3 / (4 * (n1 + n2) - 9)) * math.sqrt(1 / n1 + 1 / n2)  # g = scale * t
    level = 1 - 2 * float(sps.t.sf(max_abs_g_null95 / scale, n1 + n2 - 2))
    return hedges_g_interval(X, Y, level)


# The rank-sum test is exact (its null distribution counted) up to this many subjects in all.
MAX_EXACT_RANKS = 200


def rank_sum_test(x: np.ndarray, y: np.ndarray) -> TestResult:
    """Wilcoxon rank-sum (Mann-Whitney U) test of one coordinate, two-sided.

    Exact up to ``MAX_EXACT_RANKS`` subjects: the share of all ``C(n1 + n2, n1)`` splits of the ranks
    whose U is at least as far from its mean as the observed, mid-ranks for tied values (the exact
    conditional p), counted by the subset-sum recursion rather than listed. scipy's
    ``method="auto"`` is exact only up to 8 per group without ties (up to 0.009 off at 10 + 10).
    Beyond: the normal approximation with the tie correction.

    Parameters
    ----------
    x : (n1,) float array
    y : (n2,) float array

    Returns
    -------
    TestResult
        ``statistic``: U of ``x``; the rank-biserial effect size is ``2 U / (n1 n2) - 1``.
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
    doubled = np.sort(np.rint(2 * ranks).astype(np.int64))  # mid-ranks are multiples of 1/2
    counts = _subset_sums(doubled.tobytes(), n1)  # counts[s]: splits whose first group's doubled rank sum is s
    u_of = np.arange(len(counts)) / 2 - n1 * (n1 + 1) / 2
    far = np.abs(u_of - n1 * n2 / 2) >= abs(u - n1 * n2 / 2) - 1e-9
    return TestResult(u, float(counts[far].sum() / counts.sum()), (), method + ", exact")


@functools.lru_cache(maxsize=64)
def _subset_sums(values_bytes: bytes, size: int) -> np.ndarray:
    """How many ``size``-element subsets of the non-negative integers ``values`` (int64 bytes)
    have each sum (index = sum); float counts (exact below 2^53, relative rounding ~1e-16 beyond).

    Cached: without ties every coordinate of a comparison has the same ranks, 1 to n, so a study
    counts one null per pair of group sizes (27 for the left/right tests of 810 coordinates).
    """
    values = np.frombuffer(values_bytes, dtype=np.int64)
    table = np.zeros((size + 1, int(values.sum()) + 1))
    table[0, 0] = 1.0
    for v in values:  # add one element: subsets of k elements now also come from k - 1 and v
        table[1:, v:] += table[:-1, : len(table[0]) - v].copy()
    counts = table[size].copy()  # not a view: the cache keeps only this row
    counts.setflags(write=False)
    return counts


SIGNED_RANK = "Wilcoxon signed-rank (paired)"


def signed_rank_test(x: np.ndarray, y: np.ndarray) -> TestResult:
    """Wilcoxon signed-rank test of paired ``x - y`` (same subjects), two-sided.

    Parameters
    ----------
    x, y : (n,) float arrays

    Returns
    -------
    TestResult
        ``statistic``: the sum of the ranks of the positive differences; its matched-pairs
        rank-biserial effect size is ``2 W+ / (n (n + 1) / 2) - 1``.
    """
    d = np.asarray(x, float) - np.asarray(y, float)
    if len(d) < 2:
        return _not_computable(SIGNED_RANK, f"{len(d)} pairs: needs >= 2")
    if np.all(d == 0):
        return _not_computable(SIGNED_RANK, "all paired differences are zero")
    result = sps.wilcoxon(d, alternative="two-sided", zero_method="wilcox", method="auto")
    return TestResult(_positive_rank_sum(d), float(result.pvalue), (), SIGNED_RANK)


def signed_rank_tests(X: np.ndarray, Y: np.ndarray) -> list[TestResult]:
    """:func:`signed_rank_test` of every column of paired ``X`` and ``Y``, scipy's exact or normal
    p computed for all the columns in one call (the same results: tested; 20x faster at 30).

    Parameters
    ----------
    X, Y : (n, p) float arrays
        The same subjects in the same rows.

    Returns
    -------
    list of TestResult
        One per column.
    """
    X, Y = np.asarray(X, float), np.asarray(Y, float)
    D = X - Y
    testable = [j for j in range(D.shape[1]) if len(D) >= 2 and np.any(D[:, j] != 0)]
    out = {j: signed_rank_test(X[:, j], Y[:, j]) for j in range(D.shape[1]) if j not in testable}  # says why
    if testable:
        p = sps.wilcoxon(D[:, testable], alternative="two-sided", zero_method="wilcox", method="auto", axis=0).pvalue
        for j, pj in zip(testable, np.atleast_1d(p)):
            out[j] = TestResult(_positive_rank_sum(D[:, j]), float(pj), (), SIGNED_RANK)
    return [out[j] for j in range(D.shape[1])]


def _positive_rank_sum(d: np.ndarray) -> float:
    """W+: the sum of the ranks of ``|d|`` (zeros dropped) over the positive differences."""
    ranks = sps.rankdata(np.abs(d[d != 0]))
    return float(ranks[d[d != 0] > 0].sum())


def paired_equivalence_test(x: np.ndarray, y: np.ndarray, margin: float) -> TestResult:
    """Two one-sided paired t tests (TOST) of equivalence: is the mean of ``x - y`` within the margin?

    ``p`` is the larger of the two one-sided p-values; ``p < alpha`` concludes equivalence
    (non-significance of a difference test does not).

    Parameters
    ----------
    x, y : (n,) float arrays
        The same subjects, paired.
    margin : float
        The equivalence interval is ``(-margin, margin)``, fixed in advance.

    Returns
    -------
    TestResult
        ``statistic``: the mean difference.
    """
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
    """Standardised mean difference per coordinate, ``(mean_x - mean_y) / pooled SD``, Hedges-corrected.

    Hedges' small-sample correction is ``1 - 3 / (4 (n1 + n2) - 9)``.

    Parameters
    ----------
    X : (n1, p) float array
        The first group, a row per subject.
    Y : (n2, p) float array
        The second group.

    Returns
    -------
    (p,) float64 array
        NaN where undefined (a group of one, no spread).
    """
    X, Y = np.atleast_2d(np.asarray(X, float)), np.atleast_2d(np.asarray(Y, float))
    n1, n2 = len(X), len(Y)
    if min(n1, n2) < 2:
        return np.full(X.shape[1], np.nan)
    pooled = np.sqrt(((n1 - 1) * X.var(axis=0, ddof=1) + (n2 - 1) * Y.var(axis=0, ddof=1)) / (n1 + n2 - 2))
    with np.errstate(divide="ignore", invalid="ignore"):
        d = (X.mean(axis=0) - Y.mean(axis=0)) / pooled
    return d * (1 - 3 / (4 * (n1 + n2) - 9))
