"""Group statistics against statsmodels, brute force, and their null calibration."""

import itertools
import math

import numpy as np
import pytest

from carpalspec.stats import benjamini_hochberg, holm, hotelling_t2, manova, min_coordinates, permutation_test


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
    k = min_coordinates(X, Y, test=hotelling_t2)
    assert k == 3
    assert min_coordinates(*groups(10, p=3), test=hotelling_t2) is None


def test_corrections_match_statsmodels():
    multipletests = pytest.importorskip("statsmodels.stats.multitest").multipletests
    p = np.random.default_rng(11).uniform(0, 0.2, 12)
    np.testing.assert_allclose(holm(p), multipletests(p, method="holm")[1], rtol=1e-12)
    np.testing.assert_allclose(benjamini_hochberg(p), multipletests(p, method="fdr_bh")[1], rtol=1e-12)
    with_nan = np.r_[p[:3], np.nan]
    assert np.isnan(holm(with_nan)[-1]) and np.isnan(benjamini_hochberg(with_nan)[-1])


def test_prefix_curve_equals_one_test_per_prefix():
    """One set of relabellings serves every prefix: each p equals the test on that prefix alone."""
    from carpalspec.stats import permutation_curve

    X, Y = groups(12, sizes=(5, 6), p=6, shift=np.r_[0.0, 1.5, 0, 0, 0, 0])
    for statistic in ("mean_distance", "hotelling"):
        curve = permutation_curve([X, Y], statistic=statistic)
        for k in range(1, 7):
            single = permutation_test(X[:, :k], Y[:, :k], statistic=statistic)
            # Counts over the same relabellings: equal up to the rounding of the division.
            assert curve.p_values[k - 1] == pytest.approx(single.p_value, abs=1e-15), (statistic, k)
        assert curve.min_coordinates() == min_coordinates(X, Y, test=permutation_test)
    # Monte Carlo prefixes share their relabellings too: the same seed gives the same p per prefix.
    mc = permutation_curve([X, Y], max_exact=0, n_permutations=499, seed=3)
    assert mc.p_values[2] == permutation_test(X[:, :3], Y[:, :3], max_exact=0, n_permutations=499, seed=3).p_value


def test_between_groups_orders_like_mean_distance_for_two_groups():
    from carpalspec.stats import permutation_curve

    X, Y = groups(13, sizes=(6, 7), p=4, shift=0.6)
    a = permutation_curve([X, Y], statistic="mean_distance").p_values
    b = permutation_curve([X, Y], statistic="between_groups", max_exact=0, n_permutations=50_000).p_values
    # between_groups for two groups is n1 n2 / n |d|^2: the same ordering, so the Monte Carlo p
    # estimates the exact one; 50,000 draws give SD <= 0.0023.
    np.testing.assert_allclose(b, a, atol=0.01)
    three = permutation_curve(groups(14, sizes=(5, 5, 5), p=3, shift=0.0), statistic="between_groups")
    assert "1000 random" in three.method and np.all(three.p_values >= 1 / 1001)
    with pytest.raises(ValueError, match="compares two groups"):
        permutation_curve(groups(14, sizes=(5, 5, 5)), statistic="mean_distance")


def test_rank_tests_against_brute_force():
    from scipy import stats as sps

    from carpalspec.stats import paired_sign_flip_test, rank_sum_test, signed_rank_test

    rng = np.random.default_rng(15)
    x, y = rng.standard_normal(7), rng.standard_normal(8) + 0.5
    rs = rank_sum_test(x, y)
    assert rs.statistic == sum((a > b) for a in x for b in y)  # U counts the pairs x > y
    assert rs.p_value == sps.mannwhitneyu(x, y, method="exact").pvalue
    a, b = rng.standard_normal(9), rng.standard_normal(9)
    sr = signed_rank_test(a, b)
    d = a - b
    ranks = sps.rankdata(np.abs(d))
    assert sr.statistic == ranks[d > 0].sum()
    # Exact null of W+: every sign pattern of the 9 ranks is equally likely.
    signs = (np.arange(2**9)[:, None] >> np.arange(9)) & 1
    w = signs @ ranks
    centre = ranks.sum() / 2
    assert sr.p_value == pytest.approx(np.mean(np.abs(w - centre) >= abs(sr.statistic - centre) - 1e-9), rel=1e-12)
    assert "all paired differences are zero" in signed_rank_test(a, a).reason
    X, Y = rng.standard_normal((6, 3)), rng.standard_normal((6, 3))
    flip = paired_sign_flip_test(X, Y)
    D = X - Y
    stats_ = [np.linalg.norm((s[:, None] * D).mean(0)) for s in 1 - 2 * ((np.arange(64)[:, None] >> np.arange(6)) & 1)]
    assert flip.p_value == np.mean(np.array(stats_) >= np.linalg.norm(D.mean(0)) * (1 - 1e-12))


def test_hedges_g():
    from carpalspec.stats import hedges_g

    X = np.array([[1.0, 2.0], [2.0, 4.0], [3.0, 6.0]])
    Y = np.array([[0.0, 0.0], [1.0, 2.0], [2.0, 4.0]])
    # Both groups have SD 1 and 2 per column and means 1 and 2 apart: d = 1, J = 1 - 3/(4*6 - 9) = 0.8.
    np.testing.assert_allclose(hedges_g(X, Y), [0.8, 0.8], rtol=1e-14)  # exact arithmetic up to rounding
    assert np.all(np.isnan(hedges_g(X[:1], Y)))


def test_classifier_matches_scikit_learn():
    from sklearn.linear_model import LogisticRegression
    from sklearn.model_selection import StratifiedKFold, cross_val_score
    from sklearn.pipeline import make_pipeline
    from sklearn.preprocessing import StandardScaler

    from carpalspec.stats import classifier_test

    X, Y = groups(16, sizes=(10, 10), p=4, shift=np.r_[3.0, 0, 0, 0])  # 3 SD: near-perfectly separable
    labels = np.repeat(["F", "M"], 10)
    ours = classifier_test(np.vstack([X, Y]), labels, n_permutations=50)
    model = make_pipeline(StandardScaler(), LogisticRegression(solver="liblinear"))
    peer = cross_val_score(model, np.vstack([X, Y]), labels, cv=StratifiedKFold(5, shuffle=True, random_state=0))
    # The same folds, the same model: accuracies are fractions k/4 and match unless a prediction
    # flips on the rounding of the standardisation; 1e-12 allows only rounding of the mean.
    assert ours.statistic == pytest.approx(peer.mean(), abs=1e-12)
    assert ours.statistic > 0.7 and ours.p_value < 0.05 and ours.p_value * 51 == pytest.approx(round(ours.p_value * 51))
    assert "needs >= 2 groups" in classifier_test(X, ["F"] * 10).reason


def test_the_batched_classifier_fits_what_scikit_learn_fits():
    """Every fold of every relabelling is one Newton solve of liblinear's objective: on 15 random
    studies (4-11 per group, 1-17 coordinates, 20 relabellings) the accuracy of every relabelling
    equals scikit-learn's liblinear fit, fold by fold (measured: all equal, on 60 studies with p too)."""
    from sklearn.linear_model import LogisticRegression

    from carpalspec.stats.classifier import _accuracies, _standardiser, stratified_folds

    rng = np.random.default_rng(7)
    for trial in range(15):
        n1, n2, p = rng.integers(4, 12), rng.integers(4, 12), rng.integers(1, 18)
        X = rng.standard_normal((n1 + n2, p)) + 0.5 * np.r_[np.zeros(n1), np.ones(n2)][:, None] * rng.standard_normal(p)
        labels = np.array(["f"] * n1 + ["m"] * n2)
        relabelled = [labels] + [rng.permutation(labels) for _ in range(20)]
        splits = [stratified_folds(y, min(5, n1, n2), trial) for y in relabelled]
        ours = _accuracies(X, relabelled, splits, np.array(["f", "m"]))
        peer = []
        for y, folds in zip(relabelled, splits):
            scores = []
            for train, test in folds:
                centre, spread = _standardiser(X[train])
                model = LogisticRegression(solver="liblinear").fit((X[train] - centre) / spread, y[train])
                scores.append(np.mean(model.predict((X[test] - centre) / spread) == y[test]))
            peer.append(np.mean(scores))
        np.testing.assert_array_equal(ours, peer)  # fractions of correct predictions: equal or a flip


def multinomial_objective(X, y, coef, intercept):
    """lbfgs's multinomial objective: half the squared coefficients minus the log-likelihood."""
    scores = X @ coef + intercept
    top = scores.max(axis=1, keepdims=True)
    log_p = scores - top - np.log(np.exp(scores - top).sum(axis=1, keepdims=True))
    return 0.5 * np.sum(coef**2) - log_p[np.arange(len(y)), y].sum()


def test_the_batched_multinomial_fits_are_scikit_learns_optimum():
    """Three groups: every fold's multinomial fit (lbfgs's objective, by batched Newton) reaches an
    objective at most scikit-learn's (which stops at lbfgs's tolerance; measured up to 2e-6 above
    ours), and predicts as it does on all but a few folds (measured: 1 relabelling of 930 on 30
    studies changed its accuracy, and there ours had the lower objective)."""
    from sklearn.linear_model import LogisticRegression

    from carpalspec.stats.classifier import _multinomial_fits, _standardiser, stratified_folds

    rng = np.random.default_rng(2)
    names = np.array(["a", "b", "c"])
    same = total = 0
    for trial in range(8):
        sizes, p = rng.integers(4, 11, size=3), int(rng.integers(1, 18))
        X = np.vstack([rng.standard_normal((m, p)) + 0.6 * rng.standard_normal(p) for m in sizes])
        labels = rng.permutation(np.repeat(names, sizes))
        for train, test in stratified_folds(labels, 4, trial):
            centre, spread = _standardiser(X[train])
            Xt, y = (X[train] - centre) / spread, np.searchsorted(names, labels[train])
            W = _multinomial_fits(np.c_[Xt, np.ones(len(Xt))][None], y[None], np.ones((1, len(Xt))), 3)[0]
            peer = LogisticRegression(solver="lbfgs").fit(Xt, labels[train])
            ours_objective = multinomial_objective(Xt, y, W[:-1], W[-1])
            # 1e-9: the rounding of two sums of ~30 logs of order 1, not a looser optimum
            assert ours_objective <= multinomial_objective(Xt, y, peer.coef_.T, peer.intercept_) + 1e-9
            ours = names[np.argmax((X[test] - centre) / spread @ W[:-1] + W[-1], axis=1)]
            same += np.array_equal(ours, peer.predict((X[test] - centre) / spread))
            total += 1
    # lbfgs's tolerance flips a test prediction now and then (1 in 930 measured): 5% allows that, not a wrong fit
    assert same >= 0.95 * total, (same, total)


def test_the_folds_are_scikit_learns():
    """``stratified_folds`` is StratifiedKFold(shuffle=True)'s algorithm without its per-call checks:
    the same train and test indices for 300 labellings of 2 and 3 groups, 2-5 folds, seeds 0-299."""
    from sklearn.model_selection import StratifiedKFold

    from carpalspec.stats.classifier import stratified_folds

    rng = np.random.default_rng(11)
    for seed in range(300):
        sizes = rng.integers(5, 12, size=rng.integers(2, 4))
        labels = rng.permutation(np.repeat(np.array(["b", "a", "c"])[: len(sizes)], sizes))
        folds = int(rng.integers(2, 6))
        peer = StratifiedKFold(folds, shuffle=True, random_state=seed).split(np.zeros(len(labels)), labels)
        for (train, test), (peer_train, peer_test) in zip(stratified_folds(labels, folds, seed), peer, strict=True):
            np.testing.assert_array_equal(train, peer_train)
            np.testing.assert_array_equal(test, peer_test)


def test_hotelling_prefixes_beyond_the_subjects_are_not_computable():
    from carpalspec.stats import permutation_curve

    X, Y = groups(17, sizes=(3, 3), p=8)
    curve = permutation_curve([X, Y], statistic="hotelling")
    # 6 subjects: the total scatter has rank 5, so prefixes of up to 5 coordinates are testable.
    assert np.all(np.isfinite(curve.p_values[:5])) and np.all(np.isnan(curve.p_values[5:]))
    assert curve.result(8).p_value is None and curve.result(5).p_value is not None


def test_rank_sum_is_exact_at_ten_vs_ten_with_and_without_ties():
    """scipy's method="auto" takes the normal approximation above 8 per group (up to 0.009 off
    at 10 + 10): the rank-sum p is the exact one, from every split of the ranks (mid-ranks
    when values tie)."""
    from scipy import stats as sps

    from carpalspec.stats import rank_sum_test

    rng = np.random.default_rng(31)
    for x, y in [
        (rng.standard_normal(10), rng.standard_normal(10) + 0.6),
        (np.round(rng.standard_normal(10), 1), np.round(rng.standard_normal(10) + 0.6, 1)),
        (3 * rng.standard_normal(10), rng.standard_normal(10) - 0.4),  # the first's null, from the cache
    ]:
        ranks = sps.rankdata(np.r_[x, y])
        combos = np.array(list(itertools.combinations(range(20), 10)))
        u = ranks[combos].sum(axis=1) - 55.0  # U of the first sample: its rank sum minus n1 (n1 + 1) / 2
        u_obs = ranks[:10].sum() - 55.0
        exact = np.mean(np.abs(u - 50.0) >= abs(u_obs - 50.0) - 1e-9)
        ours = rank_sum_test(x, y)
        assert ours.p_value == pytest.approx(exact, rel=1e-12) and "exact" in ours.method
        assert ours.statistic == u_obs
    # 30 + 30 (1.2e17 splits, counted, not listed) against scipy's exact method.
    x, y = rng.standard_normal(30), rng.standard_normal(30) + 0.3
    exact = sps.mannwhitneyu(x, y, method="exact").pvalue
    assert rank_sum_test(x, y).p_value == pytest.approx(exact, rel=1e-10)
    # Beyond MAX_EXACT_RANKS subjects: the normal approximation with the tie correction, said so.
    big = rank_sum_test(rng.standard_normal(101), rng.standard_normal(100))
    assert "normal approximation" in big.method


def test_twenty_pairs_are_enumerated():
    """All 2^20 sign flips of 20 pairs (one study cell was 0.867 with 1000 random flips against
    an exact 0.826), against all sums of two halves of 10 pairs each (another way to list them)."""
    from carpalspec.stats import paired_sign_flip_test

    rng = np.random.default_rng(32)
    X, Y = rng.standard_normal((20, 4)), rng.standard_normal((20, 4)) + 0.15
    D = X - Y
    halves = 1 - 2 * ((np.arange(1024)[:, None] >> np.arange(10)) & 1)
    low, high = halves @ D[:10], halves @ D[10:]
    norms = np.linalg.norm((low[:, None, :] + high[None, :, :]) / 20, axis=2)
    observed = np.linalg.norm(D.mean(axis=0))
    flip = paired_sign_flip_test(X, Y)
    assert "exact" in flip.method
    assert flip.p_value == np.mean(norms >= observed * (1 - 1e-12))


def test_selection_adjusted_against_brute_force():
    """Max-T adjusted p, the prefix-selection p and the max-|g| null on 4 + 4 subjects and 3
    coordinates, by listing the 70 relabellings with scipy's t test and one permutation curve
    per relabelling."""
    from scipy import stats as sps

    from carpalspec.stats import hedges_g, permutation_curve, selection_adjusted

    X, Y = groups(40, sizes=(4, 4), p=3, shift=0.9)
    Z = np.vstack([X, Y])
    splits = [list(c) for c in itertools.combinations(range(8), 4)]
    rest = [[i for i in range(8) if i not in c] for c in splits]
    t = np.array([sps.ttest_ind(Z[a], Z[b]).statistic for a, b in zip(splits, rest)])  # (70, 3)
    t_obs = sps.ttest_ind(X, Y).statistic
    ours = selection_adjusted(X, Y)
    np.testing.assert_allclose(ours.t, t_obs, rtol=1e-12)
    expected = [np.mean(np.abs(t).max(axis=1) >= abs(tj) * (1 - 1e-12)) for tj in t_obs]
    np.testing.assert_array_equal(ours.max_t_p, expected)
    # Each relabelling's own smallest prefix p, as its own permutation curve would give it.
    mins = np.array([permutation_curve([Z[a], Z[b]]).p_values.min() for a, b in zip(splits, rest)])
    observed = permutation_curve([X, Y]).p_values.min()
    assert ours.prefix_min_p == observed
    assert ours.prefix_p == np.mean(mins <= observed * (1 + 1e-12))
    assert ours.max_abs_g == pytest.approx(np.abs(hedges_g(X, Y)).max(), rel=1e-12)
    g_null = np.array([np.abs(hedges_g(Z[a], Z[b])).max() for a, b in zip(splits, rest)])
    assert ours.max_abs_g_null95 == pytest.approx(np.quantile(g_null, 0.95), rel=1e-12)
    assert ours.max_abs_g_p == min(expected)


def test_new_statistics_order_relabellings_as_defined():
    """standardized: the sum of squared pooled t; shrinkage_hotelling: d^T R^-1 d with the
    Ledoit-Wolf correlation of all subjects, here for 6 coordinates of 3 + 3 subjects (more
    coordinates than subjects: the plain Hotelling cannot be computed)."""
    from scipy import stats as sps
    from sklearn.covariance import ledoit_wolf

    from carpalspec.stats import permutation_curve

    X, Y = groups(41, sizes=(3, 3), p=6, shift=0.7)
    Z = np.vstack([X, Y])
    splits = [list(c) for c in itertools.combinations(range(6), 3)]
    rest = [[i for i in range(6) if i not in c] for c in splits]
    sd = Z.std(axis=0, ddof=1)
    U = (Z - Z.mean(axis=0)) / sd
    R = ledoit_wolf(U, assume_centered=True)[0]

    def shrunk(a, b):
        d = (Z[a].mean(0) - Z[b].mean(0)) / sd
        return d @ np.linalg.solve(R, d)

    for name, f in (
        ("standardized", lambda a, b: np.sum(sps.ttest_ind(Z[a], Z[b]).statistic ** 2)),
        ("shrinkage_hotelling", shrunk),
    ):
        values = np.array([f(a, b) for a, b in zip(splits, rest)])
        curve = permutation_curve([X, Y], statistic=name)
        assert curve.statistic[-1] == pytest.approx(values[0], rel=1e-10)
        assert curve.p_values[-1] == np.mean(values >= values[0] * (1 - 1e-12))
    assert np.isnan(permutation_curve([X, Y], statistic="hotelling").p_values[-1])


def test_ledoit_wolf_equals_scikit_learn():
    from sklearn.covariance import ledoit_wolf

    from carpalspec.stats import ledoit_wolf_covariance

    rng = np.random.default_rng(44)
    for n, p in [(20, 17), (20, 1), (6, 6), (3, 10)]:
        U = rng.standard_normal((n, p)) * np.arange(1, p + 1)
        U -= U.mean(axis=0)
        expected = ledoit_wolf(U, assume_centered=True)[0]
        np.testing.assert_allclose(ledoit_wolf_covariance(U), expected, rtol=1e-12, atol=1e-14 * np.abs(expected).max())


def test_hedges_g_interval():
    """The ends of the interval are the noncentralities at which the observed t is the 2.5% and
    97.5% point, and the interval covers the true standardised difference 95% of the time
    (2000 seeded draws at 10 + 10, delta = 0.8: Monte Carlo SD of the coverage 0.005)."""
    from scipy import stats as sps

    from carpalspec.stats import hedges_g_interval

    rng = np.random.default_rng(42)
    X, Y = rng.standard_normal((10, 2)) + [0.8, 0.0], rng.standard_normal((10, 2))
    g, low, high = hedges_g_interval(X, Y)
    t = sps.ttest_ind(X, Y).statistic
    root = np.sqrt(0.2)
    np.testing.assert_allclose(sps.nct.sf(t, 18, low / root), 0.025, atol=1e-9)
    np.testing.assert_allclose(sps.nct.cdf(t, 18, high / root), 0.025, atol=1e-9)
    covered = 0
    for _ in range(2000):
        _, lo, hi = hedges_g_interval(rng.standard_normal((10, 1)) + 0.8, rng.standard_normal((10, 1)))
        covered += lo[0] <= 0.8 <= hi[0]
    assert 0.935 <= covered / 2000 <= 0.965


@pytest.mark.parametrize(("n1", "n2", "level"), [(2, 2, 0.95), (6, 5, 0.99), (10, 10, 0.5), (24, 3, 0.999)])
def test_hedges_g_intervals_of_every_coordinate_at_once(n1, n2, level):
    """All coordinates are inverted together (one bracket and root search over the array): every
    end still satisfies its defining equation, from no effect to t of ~1e3 (brackets stepped out
    far), and a coordinate without variance gets NaN. 1e-9 on the tail probability: the roots are
    found to 1e-12 in the noncentrality, the nct's slope there is below 0.5."""
    from scipy import stats as sps

    from carpalspec.stats import hedges_g_interval

    rng = np.random.default_rng(n1 * 100 + n2)
    shift = np.array([0.0, 0.3, 1.0, 3.0, 10.0, 40.0, 150.0, -80.0, 0.0])
    X = rng.standard_normal((n1, len(shift))) * 0.5 + shift
    Y = rng.standard_normal((n2, len(shift))) * 0.5
    X[:, -1], Y[:, -1] = 2.0, 2.0  # no variance: no t
    g, low, high = hedges_g_interval(X, Y, level)
    df, root = n1 + n2 - 2, np.sqrt(1 / n1 + 1 / n2)
    t = g / (1 - 3 / (4 * (n1 + n2) - 9)) / root
    tail = (1 - level) / 2
    assert np.isnan(low[-1]) and np.isnan(high[-1])
    np.testing.assert_allclose(sps.nct.sf(t[:-1], df, low[:-1] / root), tail, atol=1e-9)
    np.testing.assert_allclose(sps.nct.cdf(t[:-1], df, high[:-1] / root), tail, atol=1e-9)
    assert np.all(low[:-1] < g[:-1]) and np.all(g[:-1] < high[:-1])


def gps_like_null(rng, n1=10, n2=10, p=17):
    """Both groups from one distribution shaped like GPS coordinates: SDs falling as 1/j (GPS_1
    dominates the variance) and neighbouring coordinates correlated (AR(1), 0.6)."""
    C = 0.6 ** np.abs(np.subtract.outer(np.arange(p), np.arange(p))) / np.outer(
        np.arange(1, p + 1), np.arange(1, p + 1)
    )
    L = np.linalg.cholesky(C)
    return (rng.standard_normal((n1, p)) @ L.T, rng.standard_normal((n2, p)) @ L.T)


def test_the_defensible_tests_are_calibrated():
    """2000 null replicates of 10 + 10 subjects and 17 GPS-like coordinates, each test on 199
    seeded relabellings (with (b + 1) / 200, 'p <= 0.05' has size 5% exactly): every new test
    rejects in [3.5%, 6.5%] (binomial SD at 5%: 0.49%, so 3 SD); the paper's selected 'fewest coordinates
    with p <= 0.05' rejects more often than its nominal 5%, its selection-adjusted p does not."""
    from carpalspec.stats import permutation_curve, selection_adjusted

    rng = np.random.default_rng(43)
    rejected = {"standardized": 0, "shrinkage_hotelling": 0, "max_t": 0, "prefix": 0, "naive prefix": 0}
    for rep in range(2000):
        X, Y = gps_like_null(rng)
        for name in ("standardized", "shrinkage_hotelling"):
            curve = permutation_curve([X, Y], statistic=name, n_permutations=199, seed=rep, max_exact=0)
            rejected[name] += curve.p_values[-1] <= 0.05
        adjusted = selection_adjusted(X, Y, n_permutations=199, seed=rep, max_exact=0)
        rejected["max_t"] += np.min(adjusted.max_t_p) <= 0.05
        rejected["prefix"] += adjusted.prefix_p <= 0.05
        rejected["naive prefix"] += adjusted.prefix_min_p <= 0.05
    rates = {k: v / 2000 for k, v in rejected.items()}
    for name in ("standardized", "shrinkage_hotelling", "max_t", "prefix"):
        assert 0.035 <= rates[name] <= 0.065, rates
    # The selection inflates the size (5.1-7.1% in issue #15); the adjusted p keeps it: at least
    # 20 of the 2000 null replicates pass only the unadjusted test.
    assert rejected["naive prefix"] - rejected["prefix"] >= 20, rates


def _hotelling_p_mpmath(X, Y, digits=60):
    """Hotelling's exact F p-value in 60-digit arithmetic (the reference)."""
    mp = pytest.importorskip("mpmath")
    mp.mp.dps = digits
    n1, n2, p = len(X), len(Y), X.shape[1]
    Xm, Ym = mp.matrix(X.tolist()), mp.matrix(Y.tolist())
    means = [[mp.fsum(M[i, j] for i in range(M.rows)) / M.rows for j in range(p)] for M in (Xm, Ym)]
    S = mp.matrix(p, p)
    for M, m in zip((Xm, Ym), means):
        for i in range(M.rows):
            r = [M[i, j] - m[j] for j in range(p)]
            for a in range(p):
                for b in range(p):
                    S[a, b] += r[a] * r[b]
    S /= n1 + n2 - 2
    d = mp.matrix([means[0][j] - means[1][j] for j in range(p)])
    t2 = mp.mpf(n1 * n2) / (n1 + n2) * (d.T * mp.lu_solve(S, d))[0]
    df1, df2 = p, n1 + n2 - p - 1
    F = t2 * df2 / (p * (n1 + n2 - 2))
    return float(mp.betainc(mp.mpf(df2) / 2, mp.mpf(df1) / 2, 0, df2 / (df2 + df1 * F), regularized=True))


def test_hotelling_is_accurate_on_ill_conditioned_covariances():
    """GPS coordinates are smooth functions of a few shape parameters, so their pooled covariance
    at 10 + 10 is near singular (condition numbers 1e8-3e10 on the phantom study's cells; there
    statsmodels was up to 2.8e-4 off this reference, carpalspec through the covariance 3.4e-8 and
    through the QR factor of the data 3.1e-11). Here: three latent parameters, 17 coordinates,
    noise 1e-4 (through the covariance: 7e-6 off)."""
    rng = np.random.default_rng(45)
    A = rng.standard_normal((3, 17))
    X = rng.standard_normal((10, 3)) @ A + 1e-4 * rng.standard_normal((10, 17))
    Y = rng.standard_normal((10, 3)) @ A + 1e-4 * rng.standard_normal((10, 17)) + 1e-4
    d = np.sqrt(np.diag(np.cov(np.vstack([X, Y]), rowvar=False)))
    assert np.linalg.cond(np.cov(np.vstack([X, Y]), rowvar=False) / np.outer(d, d)) > 1e8
    ours = hotelling_t2(X, Y).p_value
    # The QR factor meets sqrt(cond) ~ 1e5: eps * 1e5 ~ 1e-11 (measured 9e-12); 1e-9 leaves room.
    assert ours == pytest.approx(_hotelling_p_mpmath(X, Y), rel=1e-9)


def test_paired_equivalence_against_statsmodels():
    """TOST equals statsmodels' ttost_paired; at a true difference on the margin it rejects 5%
    of the time (the size of TOST at its boundary; 4000 draws, SD 0.34%)."""
    ttost_paired = pytest.importorskip("statsmodels.stats.weightstats").ttost_paired

    from carpalspec.stats import paired_equivalence_test

    rng = np.random.default_rng(46)
    x, y = rng.standard_normal(20), rng.standard_normal(20)
    for margin in (0.2, 0.8):
        ours = paired_equivalence_test(x, y, margin)
        assert ours.p_value == pytest.approx(ttost_paired(x, y, -margin, margin)[0], rel=1e-12)
    hits = sum(
        paired_equivalence_test(rng.standard_normal(20) + 0.5, np.zeros(20), 0.5).p_value < 0.05 for _ in range(4000)
    )
    assert abs(hits / 4000 - 0.05) <= 0.01
    assert "margin must be positive" in paired_equivalence_test(x, y, 0.0).reason


def test_mancova_matches_statsmodels():
    pd = pytest.importorskip("pandas")
    MANOVA = pytest.importorskip("statsmodels.multivariate.manova").MANOVA

    from carpalspec.stats import covariate_matrix, mancova

    rng = np.random.default_rng(47)
    n, p = 24, 3
    group = np.repeat([0, 1], 12)
    age = rng.uniform(20, 60, n)
    hand = rng.choice(["left", "right"], n)
    Y = rng.standard_normal((n, p)) + 0.02 * age[:, None] + 0.4 * group[:, None]
    C = covariate_matrix([age.tolist(), hand.tolist()])
    assert C.shape == (n, 2) and set(C[:, 1]) == {0.0, 1.0}
    ours = mancova(Y, group, C)
    frame = pd.DataFrame(Y, columns=["a", "b", "c"])
    frame["g"], frame["age"], frame["hand"] = group.astype(str), age, hand
    table = MANOVA.from_formula("a + b + c ~ g + age + hand", frame).mv_test().results["g"]["stat"]
    assert ours.statistic == pytest.approx(table.loc["Wilks' lambda", "Value"], rel=1e-10)
    assert ours.p_value == pytest.approx(table.loc["Wilks' lambda", "Pr > F"], rel=1e-8)


def test_freedman_lane_removes_a_confounder():
    """Age drives the coordinates and differs between the groups (by 1.2 within-group SDs of the
    first coordinate), which do not differ otherwise: the unadjusted permutation test rejects in
    64.5% of 400 replicates, the Freedman-Lane test of the group adjusted for age at its nominal
    rate (measured 6.0%; 199 permutations, p <= 0.05 has size 5%; 3 SD of 400 draws: 3.3%)."""
    from carpalspec.stats import freedman_lane, permutation_curve

    rng = np.random.default_rng(48)
    adjusted = naive = 0
    for rep in range(400):
        group = np.repeat([0, 1], 10)
        age = rng.normal(40, 8, 20) + 10 * group  # the second group is older
        Y = 0.3 * age[:, None] * np.array([1.0, 0.5, 0.2]) + rng.standard_normal((20, 3))
        adjusted += freedman_lane(Y, group, age, n_permutations=199, seed=rep).p_value <= 0.05
        naive += (
            permutation_curve(
                [Y[:10], Y[10:]], statistic="standardized", n_permutations=199, seed=rep, max_exact=0
            ).p_values[-1]
            <= 0.05
        )
    assert abs(adjusted / 400 - 0.05) <= 0.033, adjusted
    assert naive / 400 > 0.5, naive


def test_side_and_dominance_against_ols_and_brute_force():
    """The observed statistic is the sum of squared OLS t (statsmodels) of the intercept of
    ``right - left ~ 1 + s``; the exact p of 8 pairs equals a loop over all 256 sign flips."""
    sm = pytest.importorskip("statsmodels.api")
    from carpalspec.stats import side_and_dominance

    rng = np.random.default_rng(60)
    n, p = 8, 3
    right, left = rng.standard_normal((n, p)) + 0.3, rng.standard_normal((n, p))
    dominant_right = np.array([1, 1, 0, 1, 0, 1, 1, 0], bool)
    side, dominance = side_and_dominance(right, left, dominant_right)
    D, s = right - left, np.where(dominant_right, 1.0, -1.0)
    for result, Y in ((side, D), (dominance, s[:, None] * D)):
        t = [sm.OLS(Y[:, j], sm.add_constant(s)).fit().tvalues[0] for j in range(p)]
        # t from sums of squares linear in the signs here, from a QR fit in statsmodels: rounding.
        assert result.statistic == pytest.approx(np.sum(np.square(t)), rel=1e-10)
        assert result.method.endswith("exact")
        c = np.linalg.lstsq(s[:, None], Y, rcond=None)[0]
        fitted = s[:, None] * c
        null = []
        for signs in itertools.product([1.0, -1.0], repeat=n):
            Z = fitted + np.array(signs)[:, None] * (Y - fitted)
            null.append(sum(sm.OLS(Z[:, j], sm.add_constant(s)).fit().tvalues[0] ** 2 for j in range(p)))
        assert result.p_value == pytest.approx(np.mean(np.array(null) >= result.statistic * (1 - 1e-12)), abs=1e-12)


def test_side_and_dominance_are_not_confused():
    """A dominance effect (dominant hand's bones 1 SD larger) with 15 of 20 subjects right-handed
    and no side effect: the paired sign-flip test of right vs left rejects in most of 1000
    replicates, the side test adjusted for dominance at its nominal rate; with a side effect
    and no dominance effect, the dominance test at its nominal rate. (199 random flips, so
    p <= 0.05 has size 5%; the issue's band [3.5%, 6.5%] is 2.2 SD of 1000 draws.)"""
    from carpalspec.stats import paired_sign_flip_test, side_and_dominance

    rng = np.random.default_rng(61)
    dominant_right = np.arange(20) < 15
    s = np.where(dominant_right, 1.0, -1.0)
    side_rejects = dominance_rejects = naive = 0
    for rep in range(1000):
        subject = rng.standard_normal((20, 4))
        right = subject + 0.5 * s[:, None] + 0.5 * rng.standard_normal((20, 4))  # dominance only
        left = subject - 0.5 * s[:, None] + 0.5 * rng.standard_normal((20, 4))
        naive += paired_sign_flip_test(right, left, n_permutations=199, seed=rep, max_exact=0).p_value <= 0.05
        side_rejects += (
            side_and_dominance(right, left, dominant_right, n_permutations=199, seed=rep, max_exact=0)[0].p_value
            <= 0.05
        )
        right = subject + 0.5 + 0.5 * rng.standard_normal((20, 4))  # side only
        left = subject + 0.5 * rng.standard_normal((20, 4))
        dominance_rejects += (
            side_and_dominance(right, left, dominant_right, n_permutations=199, seed=rep, max_exact=0)[1].p_value
            <= 0.05
        )
    assert naive / 1000 > 0.5, naive
    assert 0.035 <= side_rejects / 1000 <= 0.065, side_rejects
    assert 0.035 <= dominance_rejects / 1000 <= 0.065, dominance_rejects


def test_side_and_dominance_say_when_they_cannot_be_told_apart():
    from carpalspec.stats import side_and_dominance

    X = np.random.default_rng(62).standard_normal((6, 2))
    for result in side_and_dominance(X, X[::-1], np.ones(6, bool)):
        assert result.p_value is None and "every subject's dominant hand is the right" in result.reason
    assert "needs >= 4" in side_and_dominance(X[:3], X[3:], [True, False, True])[0].reason


@pytest.mark.parametrize("spelling", ["", "NA", "N/A", "NaN", "nan", "null", "None", "<NA>", None, float("nan")])
def test_every_spelling_of_missing_is_missing_not_a_category(spelling):
    """A missing age is not a level of a categorical 'age' (once: NA made age categorical, silently)."""
    from carpalspec.stats import covariate_matrix

    with pytest.raises(ValueError, match="missing for 1 of 4 subjects"):
        covariate_matrix([[31, 45, spelling, 52]])
    assert covariate_matrix([[31, 45, 38, 52]]).shape == (4, 1)  # numbers stay one column
