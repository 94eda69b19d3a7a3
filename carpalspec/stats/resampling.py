"""Permutation and sign-flip tests: the relabelling engine, p-curves over leading coordinates,
the selection-adjusted test and the fewest coordinates that separate groups.

Every relabelling is enumerated when there are at most ``MAX_EXACT`` (sign flips:
``MAX_EXACT_FLIPS``), else random ones are drawn from ``seed``.
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from .._repr import summarised
from .multivariate import _whitening
from .result import TestResult, _not_computable

# Permutation tests enumerate every relabelling when there are at most this
# many (10 vs 10 subjects: 184,756), else draw random ones.
MAX_EXACT = 200_000


# No quantile of a null (the largest |g|'s 95% point, the simultaneous intervals) is read off fewer
# relabellings than this: at 2 vs 2 there are 6, and their "95% point" is their largest.
MIN_RELABELLINGS = 20
_CHUNK = 50_000  # relabellings evaluated per vectorised step (memory ~ CHUNK * coordinates)


@summarised
@dataclass(frozen=True)
class PermutationCurve:
    """Permutation p-values of every leading-coordinate prefix, from one set of relabellings.

    Parameters
    ----------
    statistic : (p,) float array
        ``statistic[j]`` of the first ``j + 1`` coordinates (NaN for a prefix that cannot be
        tested, e.g. Hotelling with more coordinates than the subjects allow).
    p_values : (p,) float array
        Its permutation p.
    method : str
    reason : str
        Why nothing could be tested, else "".
    smallest_p : float
        The smallest p the relabellings allow (``1 / C(n1 + n2, n1)`` when all are enumerated).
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
        return np.stack(
            [np.full(len(d), np.nan) if w is None else np.sum((d[:, : len(w)] @ w.T) ** 2, axis=1) for w in whiten],
            axis=1,
        )
    return np.cumsum((d[:, : whiten.shape[0]] @ whiten.T) ** 2, axis=1)  # d_k^T T_k^-1 d_k


@lru_cache(maxsize=8)
def _all_splits(n: int, n_first: int) -> np.ndarray:
    """Every relabelling of ``n`` subjects with ``n_first`` in group 0, as (C(n, n_first), n) codes."""
    combos = np.fromiter(
        itertools.chain.from_iterable(itertools.combinations(range(n), n_first)), dtype=np.int64
    ).reshape(-1, n_first)
    codes = np.ones((len(combos), n), dtype=np.int8)
    np.put_along_axis(codes, combos, 0, axis=1)
    codes.flags.writeable = False
    return codes


def relabellings(sizes, n_permutations: int, seed: int, max_exact: int):
    """The relabellings of subjects in groups, as chunks of group codes.

    All of them for two groups when there are at most ``max_exact``, else ``n_permutations``
    seeded random ones. Every test of one cell that takes the same arguments sees the same.

    Parameters
    ----------
    sizes : sequence of int
        The groups' sizes.
    n_permutations : int
    seed : int
    max_exact : int

    Returns
    -------
    chunks : iterator of (b, n) int arrays
        Each row a relabelling: the group code of each subject.
    exact : bool
        Whether every relabelling is enumerated.
    count : int
        How many there are in all.
    """
    n = int(sum(sizes))
    n_total = math.comb(n, sizes[0]) if len(sizes) == 2 else max_exact + 1
    if n_total <= max_exact:
        splits = _all_splits(n, sizes[0])
        return (splits[start : start + _CHUNK] for start in range(0, n_total, _CHUNK)), True, n_total
    observed_codes = np.repeat(np.arange(len(sizes)), sizes)

    def draws():
        rng = np.random.default_rng(seed)
        for start in range(0, n_permutations, _CHUNK):
            m = min(_CHUNK, n_permutations - start)
            yield rng.permuted(np.broadcast_to(observed_codes, (m, n)), axis=1)

    return draws(), False, n_permutations


def permutation_curve(
    groups,
    *,
    statistic: str = "mean_distance",
    n_permutations: int = 1000,
    seed: int = 0,
    max_exact: int = MAX_EXACT,
    prefixes: bool = True,
) -> PermutationCurve:
    """Permutation tests of "the groups have the same distribution" for every prefix of coordinates.

    ``statistic``: ``"mean_distance"``, the Euclidean distance between the two group mean vectors
    (the paper's choice); ``"hotelling"``, T^2 (the relabellings keep the total scatter ``T`` fixed,
    so T^2 is a monotone function of ``d^T T^-1 d``, computed for all prefixes at once from the
    Cholesky factor of ``T``); ``"between_groups"``, the between-group sum of squares
    ``sum_g n_g |mean_g - mean|^2`` (any number of groups; for two it orders relabellings exactly
    like ``mean_distance``); ``"standardized"``, the sum of the coordinates' squared pooled t
    (each coordinate on its own scale); ``"shrinkage_hotelling"``, T^2 with the Ledoit-Wolf
    covariance of each prefix (:func:`ledoit_wolf_covariance`), defined beyond n - 2 coordinates.

    Two groups with at most ``max_exact`` relabellings ``C(n1 + n2, n1)``: all are enumerated and
    the p-value is exact, the fraction of relabellings (the observed one included) whose statistic
    is at least the observed. Otherwise ``n_permutations`` random relabellings (seeded, the same for
    every prefix) give the Monte Carlo p-value ``(b + 1) / (m + 1)``.

    Parameters
    ----------
    groups : sequence of (n_g, p) float arrays
    statistic : {"mean_distance", "hotelling", "between_groups", "standardized", "shrinkage_hotelling"}
    n_permutations : int
        Random relabellings when they are not all enumerated.
    seed : int
        Of the random relabellings (the same for every test of a cell given the same arguments).
    max_exact : int
    prefixes : bool
        False: only the test of all coordinates is needed (``shrinkage_hotelling`` then skips the
        shorter prefixes, NaN; the other statistics give every prefix at no extra cost).

    Returns
    -------
    PermutationCurve
    """
    groups = [np.asarray(g, float) for g in groups]
    sizes = [len(g) for g in groups]
    if statistic not in _STATISTICS:
        raise ValueError(f"statistic must be one of {', '.join(_STATISTICS)}, got {statistic!r}")
    method = f"permutation ({statistic})"
    p = groups[0].shape[1]
    nan = np.full(p, np.nan)
    if len(groups) < 2 or min(sizes) < 2:
        reason = (
            f"n = {sizes[0]} vs {sizes[1]}: each group needs >= 2 subjects"
            if len(groups) == 2
            else f"needs >= 2 groups of >= 2 subjects, have sizes {sizes}"
        )
        return PermutationCurve(nan, nan, method, reason)
    if len(groups) > 2 and statistic != "between_groups":
        raise ValueError(f"{statistic!r} compares two groups; use 'between_groups' for {len(groups)}")
    Z = np.vstack(groups)
    if not np.any(np.ptp(Z, axis=0) > 0):  # the same GPS for every subject: nothing to relabel
        return PermutationCurve(nan, nan, method, "every subject has the same GPS (one mesh listed for each?)")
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
    chunks, exact, count = relabellings(sizes, n_permutations, seed, max_exact)
    for codes in chunks:
        hits += np.sum(stat(codes) >= threshold, axis=0)
    if exact:
        p_values = np.where(np.isnan(observed), np.nan, hits / count)
        smallest = (2 if sizes[0] == sizes[1] else 1) / count
        return PermutationCurve(observed, p_values, method + ", exact", smallest_p=smallest)
    p_values = np.where(np.isnan(observed), np.nan, (hits + 1) / (count + 1))
    return PermutationCurve(observed, p_values, method + f", {count} random", smallest_p=1 / (count + 1))


@summarised
@dataclass(frozen=True)
class SelectionAdjusted:
    """Results that account for choosing among coordinates or prefixes, from one set of relabellings.

    The relabellings are those :func:`permutation_curve` uses with the same arguments.

    Parameters
    ----------
    t : (q,) float array
        The pooled two-sample t of each coordinate of the family.
    max_t_p : (q,) float array
        Its Westfall-Young single-step max-T adjusted p: the share of relabellings whose largest
        ``|t|`` over the family reaches this one's (family-wise error control).
    prefix_min_p : float
        The smallest p over the leading-coordinate prefixes (what figure 4 picks from).
    prefix_p : float
        The p of that minimum: the share of relabellings whose own smallest prefix p is as small.
    max_abs_g : float
        The largest ``|Hedges' g|`` of the family.
    max_abs_g_p : float
        Its p (the smallest ``max_t_p``: g is t times one constant).
    max_abs_g_null95 : float
        The 95th percentile of the largest ``|g|`` under relabelling.
    method : str
    reason : str
        Why nothing could be computed, else "".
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


def selection_adjusted(
    X: np.ndarray,
    Y: np.ndarray,
    *,
    statistic: str = "mean_distance",
    n_permutations: int = 1000,
    seed: int = 0,
    max_exact: int = MAX_EXACT,
    family: int | None = None,
    prefixes: bool = True,
) -> SelectionAdjusted:
    """Max-T adjusted coordinates, the prefix-selection p and the max-``|g|`` null of two groups.

    See :class:`SelectionAdjusted`; ``statistic`` is the prefix curve's (see
    :func:`permutation_curve`, two groups), over every coordinate of ``X`` and ``Y``.

    Parameters
    ----------
    X : (n1, p) float array
        The first group, a row per subject.
    Y : (n2, p) float array
        The second group.
    statistic : str
    n_permutations : int
        Random relabellings when they are not all enumerated.
    seed : int
        Of the random relabellings (the same for every test of a cell given the same arguments).
    max_exact : int
    family : int, optional
        The leading coordinates the max-T adjustment and max-``|g|`` cover (default all; ``t`` and
        ``max_t_p`` have that many).
    prefixes : bool
        False skips the prefix-selection p (NaN), the costly part.

    Returns
    -------
    SelectionAdjusted
    """
    X, Y = np.asarray(X, float), np.asarray(Y, float)
    n1, n2, p = len(X), len(Y), X.shape[1]
    family = p if family is None else min(int(family), p)
    nan = np.full(p, np.nan)
    if min(n1, n2) < 2:
        return SelectionAdjusted(
            nan, nan, np.nan, np.nan, np.nan, np.nan, np.nan, "", f"n = {n1} vs {n2}: each group needs >= 2 subjects"
        )
    Z, counts = np.vstack([X, Y]), np.array([n1, n2], float)
    observed_codes = np.repeat([0, 1], [n1, n2])[None]
    whiten = _whitening(Z, statistic)
    if statistic == "hotelling" and whiten is None:
        return SelectionAdjusted(
            nan, nan, np.nan, np.nan, np.nan, np.nan, np.nan, "", f"{p} coordinates need more than {n1 + n2} subjects"
        )

    def curve(codes, d):
        values = _prefix_statistic(codes, Z, counts, statistic, whiten, d)
        return np.pad(values, ((0, 0), (0, p - values.shape[1])), constant_values=np.nan)

    Zf = Z[:, :family]
    t_obs = _t_values(_mean_difference(observed_codes, Zf, counts), Zf, counts)[0]
    if not np.isfinite(t_obs).any():  # no spread within the groups: no t, so no null of its maximum either
        return SelectionAdjusted(
            nan, nan, np.nan, np.nan, np.nan, np.nan, np.nan, "", "no coordinate varies within the groups"
        )
    chunks, exact, count = relabellings([n1, n2], n_permutations, seed, max_exact)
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
    # A 95% point needs relabellings to read it off: from 6 (2 vs 2) it is one of them, not a quantile.
    few = len(max_t) < MIN_RELABELLINGS
    reason = f"{len(max_t)} relabellings: too few (< {MIN_RELABELLINGS}) for a 95% point of the null" if few else ""
    observed_min = prefix_p = np.nan
    if prefixes:
        curves, observed_curve = np.concatenate(curves), curve(observed_codes, None)[0]
        if not exact:
            curves = np.vstack([observed_curve, curves])
        observed_min, prefix_p = _prefix_selection(curves, observed_curve)
    scale = (1 - 3 / (4 * (n1 + n2) - 9)) * math.sqrt(1 / n1 + 1 / n2)  # g = J d / s = scale * t
    method = f"permutation ({statistic}), {'exact' if exact else f'{count} random'}"
    return SelectionAdjusted(
        t_obs,
        max_t_p,
        observed_min,
        prefix_p,
        float(np.nanmax(np.abs(t_obs)) * scale),
        float(np.nanmin(max_t_p)),
        np.nan if few else float(np.quantile(max_t, 0.95) * scale),
        method,
        reason,
    )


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


def permutation_test(
    X: np.ndarray,
    Y: np.ndarray,
    *,
    statistic: str = "mean_distance",
    n_permutations: int = 1000,
    seed: int = 0,
    max_exact: int = MAX_EXACT,
) -> TestResult:
    """Permutation test of two groups on all their coordinates (see :func:`permutation_curve`).

    Parameters
    ----------
    X : (n1, p) float array
        The first group, a row per subject.
    Y : (n2, p) float array
        The second group.
    statistic : {"mean_distance", "hotelling", "between_groups", "standardized", "shrinkage_hotelling"}
    n_permutations : int
        Random relabellings when they are not all enumerated.
    seed : int
        Of the random relabellings (the same for every test of a cell given the same arguments).
    max_exact : int
        Enumerate every relabelling up to this many.

    Returns
    -------
    TestResult
    """
    return permutation_curve(
        [X, Y], statistic=statistic, n_permutations=n_permutations, seed=seed, max_exact=max_exact
    ).result()


def min_coordinates(*groups: np.ndarray, test, alpha: float = 0.05):
    """The fewest leading coordinates whose test reaches ``p < alpha`` (the paper's figure 4).

    Parameters
    ----------
    *groups : (n_g, p) float arrays
    test : callable
        ``test(*[g[:, :k] for g in groups])`` returns a :class:`TestResult`.
    alpha : float

    Returns
    -------
    int or None
        None when no prefix reaches it.
    """
    for k in range(1, groups[0].shape[1] + 1):
        result = test(*[g[:, :k] for g in groups])
        if result.p_value is not None and result.p_value < alpha:
            return k
    return None


# Sign flips of paired tests are enumerated up to this many (20 pairs: 2^20, ~0.3 s).
MAX_EXACT_FLIPS = 2**20


def paired_sign_flip_test(
    X: np.ndarray, Y: np.ndarray, *, n_permutations: int = 1000, seed: int = 0, max_exact: int = MAX_EXACT_FLIPS
) -> TestResult:
    """Multivariate paired permutation test: are the mean paired differences zero?

    Under the null each difference ``x_i - y_i`` is as likely as its negative; the statistic is the
    norm of the mean difference. All ``2^n`` sign flips are enumerated when that is at most
    ``max_exact`` (20 pairs); else Monte Carlo, ``(b + 1) / (m + 1)``.

    Parameters
    ----------
    X, Y : (n, p) float arrays
        The same subjects in the same rows (e.g. right and left bone).
    n_permutations : int
        Random relabellings when they are not all enumerated.
    seed : int
        Of the random relabellings (the same for every test of a cell given the same arguments).
    max_exact : int

    Returns
    -------
    TestResult
    """
    D = np.asarray(X, float) - np.asarray(Y, float)
    n = len(D)
    method = "paired sign-flip permutation (mean difference)"
    if n < 2:
        return _not_computable(method, f"{n} pairs: needs >= 2")
    return _sign_flip_test(
        lambda signs: np.linalg.norm(signs @ D / n, axis=1), n, n_permutations, seed, max_exact, method
    )


def _sign_flip_test(statistic, n: int, n_permutations: int, seed: int, max_exact: int, method: str):
    """p of ``statistic(signs)`` (a value per row of a ``(m, n)`` block of +-1) against the all-plus
    row: over all ``2^n`` sign vectors when at most ``max_exact``, else ``n_permutations`` random
    ones with ``p = (b + 1) / (m + 1)``."""
    observed = float(statistic(np.ones((1, n)))[0])
    if 2**n <= max_exact:
        step = 2**14
        chunks = (
            (1.0 - 2.0 * ((np.arange(a, min(a + step, 2**n))[:, None] >> np.arange(n)) & 1))
            for a in range(0, 2**n, step)
        )
    else:
        rng = np.random.default_rng(seed)
        chunks = (
            rng.choice([-1.0, 1.0], size=(min(2000, n_permutations - a), n)) for a in range(0, n_permutations, 2000)
        )
    hits = total = 0
    for signs in chunks:
        hits += int(np.sum(statistic(signs) >= observed * (1 - 1e-12)))
        total += len(signs)
    if 2**n <= max_exact:
        return TestResult(observed, hits / total, (), method + ", exact")
    return TestResult(observed, (hits + 1) / (total + 1), (), method + f", {n_permutations} random")
