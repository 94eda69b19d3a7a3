"""Permutation and sign-flip tests: p-curves over leading coordinates, the selection-adjusted
test, the two-group tests of one cell from one set of relabellings, and the fewest coordinates
that separate groups. The relabellings are :mod:`~.relabelling`'s.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .._repr import summarised
from .multivariate import _shrunk_whitenings, _whitening
from .relabelling import MAX_EXACT, MAX_EXACT_FLIPS, TIES, Null, mean_difference, relabelled, sign_flip_p
from .result import TestResult, _not_computable

# No quantile of a null (the largest |g|'s 95% point, the simultaneous intervals) is read off fewer
# relabellings than this: at 2 vs 2 there are 6, and their "95% point" is their largest.
MIN_RELABELLINGS = 20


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


def _t_values(d, Z, counts):
    """Pooled two-sample t of every coordinate for each relabelling's mean difference ``d``: the
    within-group sum of squares is the total's (fixed) minus the between-group part."""
    n1, n2 = counts
    total = ((Z - Z.mean(axis=0)) ** 2).sum(axis=0)
    within = np.maximum(total - n1 * n2 / (n1 + n2) * d**2, 0.0) / (n1 + n2 - 2)
    with np.errstate(divide="ignore", invalid="ignore"):
        return d / np.sqrt(within * (1 / n1 + 1 / n2))


def _prefix_sums(x):
    """``np.cumsum(x, axis=1)`` bit for bit (the same additions in the same order), 3x faster on a
    block of relabellings: a row-major cumsum along its short axis walks it element by element,
    this adds contiguous rows of the transpose; the result is column-major."""
    out = np.array(x.T, order="C")
    for j in range(1, len(out)):
        out[j] += out[j - 1]
    return out.T


def _prefix_statistic(codes, Z, counts, statistic, whiten=None, d=None):
    """Statistic of every prefix for each relabelling; ``codes`` (m, n) group labels 0..g-1;
    ``d``: their mean differences when the caller has them (two groups)."""
    if statistic == "between_groups":
        onehot = (codes[:, None, :] == np.arange(len(counts))[None, :, None]).astype(float)
        spread = onehot @ Z / counts[None, :, None] - Z.mean(axis=0)  # (m, g, p)
        return _prefix_sums(np.einsum("g,mgp->mp", counts, spread**2))
    d = mean_difference(codes, Z, counts) if d is None else d
    if statistic == "mean_distance":
        return np.sqrt(_prefix_sums(d**2))
    if statistic == "standardized":
        return _prefix_sums(_t_values(d, Z, counts) ** 2)
    if statistic == "shrinkage_hotelling":  # one whitening per prefix: the shrinkage depends on it
        return np.stack(
            [np.full(len(d), np.nan) if w is None else np.sum((d[:, : len(w)] @ w.T) ** 2, axis=1) for w in whiten],
            axis=1,
        )
    return _prefix_sums((d[:, : whiten.shape[0]] @ whiten.T) ** 2)  # d_k^T T_k^-1 d_k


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
    whiten = _whitening(Z, statistic, None if prefixes else [p])
    if statistic == "hotelling" and whiten is None:
        return PermutationCurve(nan, nan, method, f"{p} coordinates need more than {len(Z)} subjects")
    null = relabelled(
        Z,
        sizes,
        {"curve": _curve_statistic(Z, sizes, statistic, whiten)},
        n_permutations=n_permutations,
        seed=seed,
        max_exact=max_exact,
    )
    return _curve(null, "curve", method, sizes)


def _curve_statistic(Z, sizes, statistic: str, whiten):
    """``f(codes, d)`` of :func:`~.relabelling.relabelled`: ``statistic`` of every prefix of ``Z``'s
    coordinates, NaN beyond those it can test."""
    counts, p = np.array(sizes, float), Z.shape[1]

    def values(codes, d):
        v = _prefix_statistic(codes, Z, counts, statistic, whiten, d)
        return v if v.shape[1] == p else np.pad(v, ((0, 0), (0, p - v.shape[1])), constant_values=np.nan)

    return values


def _curve(null: Null, name: str, method: str, sizes) -> PermutationCurve:
    """The :class:`PermutationCurve` of statistic ``name`` of ``null``."""
    if null.exact:
        smallest = (2 if sizes[0] == sizes[1] else 1) / null.count
        return PermutationCurve(null.observed[name], null.p_values(name), method + ", exact", smallest_p=smallest)
    method += f", {null.count} random"
    return PermutationCurve(null.observed[name], null.p_values(name), method, smallest_p=1 / (null.count + 1))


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
    sizes, p = (len(X), len(Y)), X.shape[1]
    family = p if family is None else min(int(family), p)
    Z = np.vstack([X, Y])
    whiten, t_obs, reason = _selection_inputs(Z, sizes, statistic, family)
    if reason:
        return _no_selection(p, reason)
    Zf = Z if prefixes else Z[:, :family]  # without the prefixes, only the family's differences
    statistics = {"max_t": _max_t_statistic(Zf, sizes, family)}
    if prefixes:
        statistics["curve"] = _curve_statistic(Z, sizes, statistic, whiten)
    null = relabelled(
        Zf, sizes, statistics, keep=statistics, n_permutations=n_permutations, seed=seed, max_exact=max_exact
    )
    return _selection(null, t_obs, sizes, statistic)


def _no_selection(p: int, reason: str) -> SelectionAdjusted:
    nan = np.full(p, np.nan)
    return SelectionAdjusted(nan, nan, np.nan, np.nan, np.nan, np.nan, np.nan, "", reason)


def _selection_inputs(Z, sizes, statistic: str, family: int):
    """``(whiten, t, reason)`` of a selection-adjusted test of the two groups of ``Z``: the curve's
    whitening, the observed t of the family's coordinates, and why nothing can be computed ("")."""
    n1, n2 = sizes
    if min(n1, n2) < 2:
        return None, None, f"n = {n1} vs {n2}: each group needs >= 2 subjects"
    whiten = _whitening(Z, statistic)
    if statistic == "hotelling" and whiten is None:
        return None, None, f"{Z.shape[1]} coordinates need more than {n1 + n2} subjects"
    Zf, counts = Z[:, :family], np.array(sizes, float)
    t_obs = _t_values(mean_difference(np.repeat([0, 1], sizes)[None], Zf, counts), Zf, counts)[0]
    if not np.isfinite(t_obs).any():  # no spread within the groups: no t, so no null of its maximum either
        return None, None, "no coordinate varies within the groups"
    return whiten, t_obs, ""


def _max_t_statistic(Z, sizes, family: int):
    """``f(codes, d)``: the largest ``|t|`` over the first ``family`` coordinates of ``Z``."""
    Zf, counts = Z[:, :family], np.array(sizes, float)
    return lambda codes, d: np.nanmax(np.abs(_t_values(d[:, :family], Zf, counts)), axis=1)[:, None]


def _selection(null: Null, t_obs, sizes, statistic: str) -> SelectionAdjusted:
    """The :class:`SelectionAdjusted` of ``null``'s ``max_t`` (and ``curve``, when kept)."""
    n1, n2 = sizes
    max_t = null.kept["max_t"][:, 0]  # the observed labelling among them: (b + 1) / (m + 1) when drawn
    # |t_j| is at most the observed max |t|, also in rounding: so the observed labelling reaches each.
    reach = np.minimum(np.abs(t_obs), null.observed["max_t"][0])
    max_t_p = np.array([np.mean(max_t >= a * TIES) if np.isfinite(a) else np.nan for a in reach])
    # A 95% point needs relabellings to read it off: from 6 (2 vs 2) it is one of them, not a quantile.
    labellings = len(max_t) * null.weight
    few = labellings < MIN_RELABELLINGS
    reason = f"{labellings} relabellings: too few (< {MIN_RELABELLINGS}) for a 95% point of the null" if few else ""
    observed_min = prefix_p = np.nan
    if "curve" in null.kept:  # the observed labelling reaches itself: one more when it is not among the hits
        reaching = (null.hits["curve"] + (0 if null.exact else 1)) // null.weight
        observed_min, prefix_p = _prefix_selection(null.kept["curve"], null.observed["curve"], reaching)
    scale = (1 - 3 / (4 * (n1 + n2) - 9)) * math.sqrt(1 / n1 + 1 / n2)  # g = J d / s = scale * t
    method = f"permutation ({statistic}), {'exact' if null.exact else f'{null.count} random'}"
    return SelectionAdjusted(
        t_obs,
        max_t_p,
        observed_min,
        prefix_p,
        float(np.nanmax(np.abs(t_obs)) * scale),
        float(np.nanmin(max_t_p)),
        np.nan if few else float(np.quantile(np.repeat(max_t, null.weight), 0.95) * scale),
        method,
        reason,
    )


@summarised
@dataclass(frozen=True)
class TwoGroupTests:
    """The permutation tests of two groups that Table 1 reports, from one pass over one set of relabellings.

    Each is what its own function gives on the same arguments (tested equal).

    Parameters
    ----------
    curve : PermutationCurve
        :func:`permutation_curve` with ``statistic``, every prefix of all the coordinates.
    standardized : TestResult
        The standardised test (sum of squared t) on the first ``n`` coordinates.
    shrinkage_hotelling : TestResult
        The shrinkage-Hotelling test on the first ``n`` coordinates.
    selection : SelectionAdjusted
        :func:`selection_adjusted` with ``family=n``.
    """

    curve: PermutationCurve
    standardized: TestResult
    shrinkage_hotelling: TestResult
    selection: SelectionAdjusted


def two_group_tests(
    X: np.ndarray,
    Y: np.ndarray,
    *,
    n: int | None = None,
    statistic: str = "mean_distance",
    n_permutations: int = 1000,
    seed: int = 0,
    max_exact: int = MAX_EXACT,
) -> TwoGroupTests:
    """Every permutation test of two groups in Table 1, the relabellings evaluated once for all.

    The same as :func:`permutation_curve` (with ``statistic``, and with ``"standardized"`` and
    ``"shrinkage_hotelling"`` on the first ``n``) and :func:`selection_adjusted` (``family=n``)
    called one by one, at the cost of one of them: the mean differences of each relabelling are
    computed once and every statistic is read off them.

    Parameters
    ----------
    X : (n1, p) float array
        The first group, a row per subject.
    Y : (n2, p) float array
        The second group.
    n : int, optional
        The leading coordinates of the standardised, shrinkage and max-T tests (default all).
    statistic : {"mean_distance", "hotelling"}
        Of the prefix curve.
    n_permutations : int
        Random relabellings when they are not all enumerated.
    seed : int
        Of the random relabellings.
    max_exact : int
        Enumerate every relabelling up to this many.

    Returns
    -------
    TwoGroupTests
    """
    X, Y = np.asarray(X, float), np.asarray(Y, float)
    sizes, p = (len(X), len(Y)), X.shape[1]
    n = p if n is None else min(int(n), p)
    Z = np.vstack([X, Y])
    whiten, t_obs, reason = _selection_inputs(Z, sizes, statistic, n)
    if reason or not np.any(np.ptp(Z, axis=0) > 0):  # each test says why on its own
        args = {"n_permutations": n_permutations, "seed": seed, "max_exact": max_exact}
        one = {"prefixes": False, **args}
        return TwoGroupTests(
            permutation_curve([X, Y], statistic=statistic, **args),
            permutation_curve([X[:, :n], Y[:, :n]], statistic="standardized", **one).result(),
            permutation_curve([X[:, :n], Y[:, :n]], statistic="shrinkage_hotelling", **one).result(),
            selection_adjusted(X, Y, statistic=statistic, family=n, **args),
        )
    Zn, counts = Z[:, :n], np.array(sizes, float)
    shrink = _shrunk_whitenings(Zn, [n])[-1]
    last: dict = {}

    def t_of(d):  # the t of a chunk's differences, once for the standardised and the max-T statistic
        if last.get("d") is not d:
            last.update(d=d, t=_t_values(d[:, :n], Zn, counts))
        return last["t"]

    statistics = {
        "curve": _curve_statistic(Z, sizes, statistic, whiten),
        "standardized": lambda codes, d: _prefix_sums(t_of(d) ** 2)[:, -1:],
        "shrinkage_hotelling": lambda codes, d: np.sum((d[:, :n] @ shrink.T) ** 2, axis=1)[:, None],
        "max_t": lambda codes, d: np.nanmax(np.abs(t_of(d)), axis=1)[:, None],
    }
    null = relabelled(
        Z, sizes, statistics, keep=("curve", "max_t"), n_permutations=n_permutations, seed=seed, max_exact=max_exact
    )
    return TwoGroupTests(
        _curve(null, "curve", f"permutation ({statistic})", sizes),
        _curve(null, "standardized", "permutation (standardized)", sizes).result(),
        _curve(null, "shrinkage_hotelling", "permutation (shrinkage_hotelling)", sizes).result(),
        _selection(null, t_obs, sizes, statistic),
    )


def _prefix_selection(curves: np.ndarray, observed: np.ndarray, reaching: np.ndarray):
    """``(smallest observed prefix p, its p)``: the share of labellings (rows of ``curves``, the
    observed among them) whose own smallest prefix p, against all the labellings, is at most the
    observed smallest. ``reaching[j]``: the labellings whose prefix j reaches the observed one's.
    A labelling's p for prefix j is at most that ``p_min`` exactly when its statistic exceeds the
    ``(K + 1)``-th largest of column j, ``K = p_min m``: one partial sort per column instead of
    ranking every labelling, and only the K rows above it tested (the statistics are >= 0)."""
    m = len(curves)
    usable = np.flatnonzero(~np.isnan(observed))
    if not len(usable):  # no prefix could be tested
        return np.nan, np.nan
    K = int(np.min(reaching[usable]))
    if K >= m:
        return K / m, 1.0
    beyond = np.zeros(m, dtype=bool)
    for j in usable:
        order = np.argpartition(curves[:, j], m - K - 1)
        threshold, above = curves[order[m - K - 1], j], order[m - K :]
        beyond[above[curves[above, j] * TIES > threshold]] = True  # more than K at or above: not beyond
    return K / m, float(np.mean(beyond))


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
    # A norm of signs @ D: -s gives -(s @ D) bit for bit, so half the sign vectors are evaluated.
    return _sign_flip_test(
        lambda signs: np.linalg.norm(signs @ D / n, axis=1), n, n_permutations, seed, max_exact, method, even=True
    )


def _sign_flip_test(statistic, n: int, n_permutations: int, seed: int, max_exact: int, method: str, even=False):
    """The :class:`TestResult` of :func:`~.relabelling.sign_flip_p`."""
    observed, p, exact = sign_flip_p(statistic, n, n_permutations, seed, max_exact, even=even)
    return TestResult(observed, p, (), method + (", exact" if exact else f", {n_permutations} random"))
