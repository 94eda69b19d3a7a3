"""The relabelling engine: one pass gives what each test gives alone, ties of exact arithmetic stay
ties whatever the rounding, and the shortcuts (half the labellings, half the sign flips, the
prefix sums) change no result."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from carpalspec import stats
from carpalspec.stats.relabelling import MAX_EXACT_FLIPS, sign_flip_p
from carpalspec.stats.resampling import _prefix_sums

STATISTICS = ("mean_distance", "hotelling", "standardized", "shrinkage_hotelling")


def gps_like(seed, sizes=(10, 10), p=30, shift=0.3):
    """GPS-like groups: decaying, correlated coordinates, the first group shifted on a few."""
    rng = np.random.default_rng(seed)
    base = 1 / np.sqrt(np.arange(1, p + 1))
    X = base + 0.02 * rng.standard_normal((sizes[0], p)) @ np.triu(np.ones((p, p))) / p
    Y = base + 0.02 * rng.standard_normal((sizes[1], p)) @ np.triu(np.ones((p, p))) / p
    X[:, :3] += shift * 0.02
    return X, Y


def ill_conditioned(seed, n=4, p=7):
    """Two groups of ``n`` whose coordinates are nearly one: a Hotelling T^2 of this scatter rounds
    at more than the 1e-12 a tie is allowed (a labelling and its complement came out on either
    side of the observed in 274 of 300 such draws)."""
    rng = np.random.default_rng(seed)
    Z = 0.2 + 0.01 * rng.standard_normal((2 * n, 1)) + 1e-6 * rng.standard_normal((2 * n, p)) * np.logspace(0, -3, p)
    return Z[:n], Z[n:]


@pytest.mark.parametrize(
    "sizes, statistic",
    [((10, 10), "mean_distance"), ((6, 9), "mean_distance"), ((8, 8), "hotelling"), ((13, 12), "mean_distance")],
)
def test_one_pass_gives_what_each_test_gives_alone(sizes, statistic):
    """Exact (10 + 10 mirrored, 6 + 9 not) and Monte Carlo (13 + 12: 5.2 million relabellings):
    the p-values equal, the statistics equal to rounding (1e-12: a mean difference of 30 columns
    and of 17 round apart in the last bits)."""
    X, Y = gps_like(sum(sizes), sizes, p=20 if statistic == "hotelling" else 30)
    n = 5 if statistic == "hotelling" else 17
    both = stats.two_group_tests(X, Y, n=n, statistic=statistic, n_permutations=2000)
    curve = stats.permutation_curve([X, Y], statistic=statistic, n_permutations=2000)
    assert np.array_equal(both.curve.p_values, curve.p_values, equal_nan=True)
    np.testing.assert_allclose(both.curve.statistic, curve.statistic, rtol=1e-12)
    for name, result in (("standardized", both.standardized), ("shrinkage_hotelling", both.shrinkage_hotelling)):
        alone = stats.permutation_test(X[:, :n], Y[:, :n], statistic=name, n_permutations=2000)
        assert result.p_value == alone.p_value and result.method == alone.method
        assert result.statistic == pytest.approx(alone.statistic, rel=1e-12)
    sel = stats.selection_adjusted(X, Y, statistic=statistic, family=n, n_permutations=2000)
    assert np.array_equal(both.selection.max_t_p, sel.max_t_p, equal_nan=True)
    assert (both.selection.prefix_min_p, both.selection.prefix_p) == (sel.prefix_min_p, sel.prefix_p)
    assert both.selection.max_abs_g_null95 == pytest.approx(sel.max_abs_g_null95, rel=1e-12)
    assert both.selection.method == sel.method


def test_a_cell_that_cannot_be_tested_says_why_in_each_test():
    X, Y = gps_like(0, (10, 1))
    both = stats.two_group_tests(X, Y, n=17)
    assert "each group needs >= 2" in both.curve.reason and "each group needs >= 2" in both.selection.reason
    assert both.standardized.p_value is None and "each group needs >= 2" in both.standardized.reason
    same = np.ones((4, 5))
    assert "same GPS" in stats.two_group_tests(same, same, n=3).curve.reason


@pytest.mark.parametrize("seed", range(12))
def test_a_labelling_and_its_complement_tie_whatever_the_rounding(seed):
    """Equal groups, every labelling enumerated: swapping the groups' names leaves every statistic
    as it is, so each count is even, and the observed labelling and its complement reach the
    observed: no p below 2 / C(8, 4)."""
    X, Y = ill_conditioned(seed)
    for statistic in STATISTICS:
        curve = stats.permutation_curve([X, Y], statistic=statistic)
        p = curve.p_values[~np.isnan(curve.p_values)]
        hits = p * 70
        assert np.allclose(hits, np.round(hits)) and np.all(np.round(hits) % 2 == 0), statistic
        assert np.all(p >= curve.smallest_p) and curve.smallest_p == 2 / 70
    sel = stats.selection_adjusted(X, Y)
    assert np.nanmin(sel.max_t_p) >= 2 / 70 and sel.prefix_p >= 2 / 70


def test_the_observed_labelling_reaches_itself_unequal_groups():
    """Unequal groups: no complement, but the observed labelling's own row is its statistic, so it
    counts itself: no p below 1 / C(7, 3) however the scatter rounds."""
    for seed in range(12):
        rng = np.random.default_rng(seed)
        Z = 0.2 + 0.01 * rng.standard_normal((7, 1)) + 1e-6 * rng.standard_normal((7, 5)) * np.logspace(0, -3, 5)
        for statistic in STATISTICS:
            curve = stats.permutation_curve([Z[:3], Z[3:]], statistic=statistic)
            assert np.nanmin(curve.p_values) >= 1 / 35, (seed, statistic)


@pytest.mark.parametrize("n", [1, 2, 5, 11])
def test_half_the_sign_flips_give_every_flip_s_p(n):
    """The norm of ``s @ D`` of ``-s`` is that of ``s``: half the 2^n vectors, the same p exactly."""
    D = np.random.default_rng(n).standard_normal((n, 4)) + 0.3

    def statistic(signs):
        return np.linalg.norm(signs @ D / n, axis=1)

    half = sign_flip_p(statistic, n, 1000, 0, MAX_EXACT_FLIPS, even=True)
    every = sign_flip_p(statistic, n, 1000, 0, MAX_EXACT_FLIPS, even=False)
    assert half == every and half[2]
    assert half[1] * 2**n == round(half[1] * 2**n) and half[1] >= (2 / 2**n if n > 1 else 1)


@settings(max_examples=60, deadline=None)
@given(arrays(np.float64, st.tuples(st.integers(1, 40), st.integers(1, 33)), elements=st.floats(-1e6, 1e6)))
def test_prefix_sums_are_cumsum_bit_for_bit(x):
    assert np.array_equal(_prefix_sums(x), np.cumsum(x, axis=1))


def test_power_shares_its_draws_and_not_its_answers():
    """The power at each n reads its pooled variances once for every effect (cached per n); the
    answers are those of fresh draws."""
    from carpalspec.stats.power import _standardized_draws

    covariance = np.cov(np.random.default_rng(3).standard_normal((40, 6)), rowvar=False)
    g = np.full(6, 0.5)
    cached = _standardized_draws(covariance, 2000, 0)
    first = [cached(n, g, 0.05) for n in (5, 10, 20)]
    assert [cached(n, 0.8 * g / 0.5, 0.05) for n in (5, 10, 20)] != first  # another effect, another power
    assert [cached(n, g, 0.05) for n in (5, 10, 20)] == first
    assert [_standardized_draws(covariance, 2000, 0)(n, g, 0.05) for n in (20, 10, 5)] == first[::-1]


@pytest.mark.parametrize("statistic", STATISTICS)
def test_monte_carlo_is_within_its_stated_error_of_the_enumeration(statistic):
    """Beyond MAX_EXACT the relabellings are drawn: the p of 20,000 draws is within 4 standard
    errors, sqrt(p (1 - p) / m) (+ 1/m for the observed one), of the exact p of all 184,756; a
    99.99% bound per prefix, so a failure is a bug, not bad luck."""
    X, Y = gps_like(7, (10, 10), p=8, shift=0.06)  # p from 0.02 to 0.6
    exact = stats.permutation_curve([X, Y], statistic=statistic)
    drawn = stats.permutation_curve([X, Y], statistic=statistic, n_permutations=20_000, max_exact=0, seed=3)
    assert "exact" in exact.method and "20000 random" in drawn.method
    p, m = exact.p_values, 20_000
    ok = ~np.isnan(p)
    assert ok.sum() >= 4 and np.any((p[ok] > 0.01) & (p[ok] < 0.99))  # p-values the draws must estimate
    assert np.all(np.abs(drawn.p_values[ok] - p[ok]) <= 4 * np.sqrt(p[ok] * (1 - p[ok]) / m) + 1 / m)


def test_signed_rank_tests_are_each_column_s_test():
    """All the coordinates in one call of scipy: the same statistic, p, method and reason as one
    call per coordinate, with ties, zero differences, a column of zeros, and too few pairs."""
    rng = np.random.default_rng(5)
    X, Y = rng.standard_normal((12, 6)), rng.standard_normal((12, 6))
    X[:, 1] = np.round(X[:, 1], 1)  # ties
    Y[:, 1] = np.round(Y[:, 1], 1)
    X[:3, 2] = Y[:3, 2]  # some differences zero
    X[:, 3] = Y[:, 3]  # every difference zero: not computable
    for A, B in ((X, Y), (X[:1], Y[:1]), (X[:, 3:4], Y[:, 3:4])):
        together = stats.signed_rank_tests(A, B)
        alone = [stats.signed_rank_test(A[:, j], B[:, j]) for j in range(A.shape[1])]
        assert together == alone
    assert "all paired differences are zero" in stats.signed_rank_tests(X, Y)[3].reason
