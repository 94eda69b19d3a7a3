"""Group statistics against statsmodels, brute force, and their null calibration."""

import itertools
import math

import numpy as np
import pytest

from carpalspec.stats import (benjamini_hochberg, holm, hotelling_t2, manova, min_coordinates,
                              permutation_test)


def groups(seed, sizes=(10, 10), p=5, shift=0.0):
    rng = np.random.default_rng(seed)
    return [rng.standard_normal((n, p)) + (shift if i else 0.0) for i, n in enumerate(sizes)]


def statsmodels_manova(gs):
    pd = pytest.importorskip("pandas")
    MANOVA = pytest.importorskip("statsmodels.multivariate.manova").MANOVA
    p = gs[0].shape[1]
    frame = pd.DataFrame(np.vstack(gs), columns=[f"y{i}" for i in range(p)])
    frame["g"] = np.repeat([f"g{i}" for i in range(len(gs))], [len(g) for g in gs])
    table = MANOVA.from_formula(" + ".join(frame.columns[:p]) + " ~ g", frame).mv_test().results["g"]["stat"]
    return table


def test_hotelling_matches_statsmodels():
    X, Y = groups(1, shift=0.4)
    ours = hotelling_t2(X, Y)
    table = statsmodels_manova([X, Y])
    # Two groups: Wilks' F is exact and equals Hotelling's. Same formulas, so to rounding.
    assert ours.p_value == pytest.approx(table.loc["Wilks' lambda", "Pr > F"], rel=1e-10)
    assert ours.df == (5, 14)


@pytest.mark.parametrize("statistic, row", [("wilks", "Wilks' lambda"), ("pillai", "Pillai's trace")])
def test_manova_matches_statsmodels(statistic, row):
    gs = groups(2, sizes=(8, 9, 7), p=4, shift=0.3)
    ours = manova(gs, statistic)
    table = statsmodels_manova(gs)
    assert ours.statistic == pytest.approx(table.loc[row, "Value"], rel=1e-10)
    assert ours.p_value == pytest.approx(table.loc[row, "Pr > F"], rel=1e-10)


def test_exact_permutation_matches_brute_force():
    X, Y = groups(3, sizes=(4, 5), p=3, shift=0.8)
    Z = np.vstack([X, Y])
    d = lambda a: np.linalg.norm(Z[list(a)].mean(0) - np.delete(Z, list(a), 0).mean(0))  # noqa: E731
    observed = d(range(4))
    combos = list(itertools.combinations(range(9), 4))
    expected = sum(d(c) >= observed * (1 - 1e-12) for c in combos) / len(combos)
    ours = permutation_test(X, Y)
    assert ours.p_value == expected and "exact" in ours.method
    assert ours.statistic == pytest.approx(observed, rel=1e-14)


def test_hotelling_permutation_orders_like_t2():
    X, Y = groups(4, sizes=(4, 4), p=2, shift=0.5)
    Z = np.vstack([X, Y])
    t2 = lambda a: hotelling_t2(Z[list(a)], np.delete(Z, list(a), 0)).statistic  # noqa: E731
    observed = t2(range(4))
    combos = list(itertools.combinations(range(8), 4))
    expected = sum(t2(c) >= observed * (1 - 1e-9) for c in combos) / len(combos)
    assert permutation_test(X, Y, statistic="hotelling").p_value == expected


def test_ten_vs_ten_is_enumerated():
    X, Y = groups(5, p=17, shift=0.2)
    result = permutation_test(X, Y)
    assert "exact" in result.method and math.comb(20, 10) == 184_756
    # An exact p-value is a multiple of 1 / 184756.
    assert result.p_value * 184_756 == pytest.approx(round(result.p_value * 184_756), abs=1e-6)


def test_monte_carlo_convention_and_seed():
    X, Y = groups(6, sizes=(15, 15), p=3)
    a = permutation_test(X, Y, n_permutations=999, seed=1)
    b = permutation_test(X, Y, n_permutations=999, seed=1)
    assert a.p_value == b.p_value and "999 random" in a.method
    assert (a.p_value * 1000) == pytest.approx(round(a.p_value * 1000))  # (b + 1) / (m + 1)
    assert a.p_value >= 1 / 1000


def test_not_computable_cells_say_why():
    X, Y = groups(7, sizes=(1, 2))
    for result in (hotelling_t2(X, Y), permutation_test(X, Y), manova([X, Y])):
        assert result.p_value is None
        assert ("n = 1 vs 2" in result.reason) or ("sizes [1, 2]" in result.reason), result.reason
    X, Y = groups(8, sizes=(5, 5), p=12)
    assert "coordinates need" in hotelling_t2(X, Y).reason


def test_type_one_error_is_nominal():
    """On null data (seeded, so the outcome is fixed) the tests reject at ~5%."""
    rejections = {"hotelling": 0, "permutation": 0}
    replicates = 300
    for seed in range(replicates):
        X, Y = groups(1000 + seed, p=4)
        rejections["hotelling"] += hotelling_t2(X, Y).p_value < 0.05
        rejections["permutation"] += permutation_test(X, Y, max_exact=0, n_permutations=199, seed=seed).p_value < 0.05
    for name, count in rejections.items():
        # Binomial(300, 0.05) has SD 1.3%: [2%, 8%] is +-2.3 SD.
        assert 0.02 <= count / replicates <= 0.08, (name, count)


def test_power_and_min_coordinates():
    X, Y = groups(9, sizes=(10, 10), p=10, shift=np.r_[0.0, 0.0, 2.0, np.zeros(7)])
    assert hotelling_t2(X, Y).p_value < 0.05  # 10 coordinates, 20 subjects: df2 = 9, modest power
    # Only coordinate 3 carries the (2 SD) effect, so the first 1 or 2 do not reach p < 0.05.
    k = min_coordinates(X, Y, hotelling_t2)
    assert k == 3
    assert min_coordinates(*groups(10, p=3), hotelling_t2) is None


def test_corrections_match_statsmodels():
    multipletests = pytest.importorskip("statsmodels.stats.multitest").multipletests
    p = np.random.default_rng(11).uniform(0, 0.2, 12)
    np.testing.assert_allclose(holm(p), multipletests(p, method="holm")[1], rtol=1e-12)
    np.testing.assert_allclose(benjamini_hochberg(p), multipletests(p, method="fdr_bh")[1], rtol=1e-12)
    with_nan = np.r_[p[:3], np.nan]
    assert np.isnan(holm(with_nan)[-1]) and np.isnan(benjamini_hochberg(with_nan)[-1])
