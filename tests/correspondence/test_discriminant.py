"""Fisher's discriminant of two groups of shapes: each fold against a plain fit with scikit-learn's
Ledoit-Wolf intensity, the p-value's size on simulated nulls, and its power on a planted difference."""

import numpy as np
import pytest
from sklearn.covariance import ledoit_wolf_shrinkage

from carpalspec.correspondence.discriminant import _folds, fisher_discriminant
from carpalspec.correspondence.shape_model import _pca


def cohort(n_per_group: int, dims: int, effect: float, seed: int):
    """Two groups in ``dims`` dimensions with a decaying covariance (as shape modes have), the second
    moved by ``effect`` SDs of the first coordinate along a direction that is not the first mode."""
    rng = np.random.default_rng(seed)
    sd = 1.0 / np.arange(1, dims + 1)
    X = rng.standard_normal((2 * n_per_group, dims)) * sd
    codes = np.repeat([0, 1], n_per_group)
    shift = np.zeros(dims)
    shift[2] = effect * sd[0]
    return X + codes[:, None] * shift, codes


def test_each_fold_is_a_plain_shrunk_fisher_fit():
    """The batched folds equal a loop of fits: group means without the subject, the pooled within-group
    covariance shrunk by scikit-learn's Ledoit-Wolf intensity, the unit direction, the projection from
    the midpoint (1e-10: the same arithmetic in another order)."""
    X, codes = cohort(6, 40, 1.0, seed=1)
    _, _, _, Y = _pca(X)
    projections, shrink = _folds(Y, codes[None])
    for i in range(len(Y)):
        keep = np.arange(len(Y)) != i
        y, c = Y[keep], codes[keep]
        means = np.array([y[c == g].mean(axis=0) for g in (0, 1)])
        x = y - means[c]
        s = ledoit_wolf_shrinkage(x, assume_centered=True)
        assert shrink[0, i] == pytest.approx(s, abs=1e-10)
        S = x.T @ x / len(y)
        mu = np.trace(S) / S.shape[0]
        w = np.linalg.solve((1 - s) * S + s * mu * np.eye(len(S)), means[1] - means[0])
        w /= np.linalg.norm(w)
        assert projections[0, i] == pytest.approx(w @ (Y[i] - means.mean(axis=0)), abs=1e-10)


def test_the_p_value_is_calibrated_under_the_null():
    """2,000 null cohorts of 6 + 6 in 30 dimensions, 19 relabellings each (p <= 0.05 is the observed
    labelling separating best of 20): the share with p <= 0.05 is in [3.5, 6.5]% (a relabelling test of a
    statistic computed alike for every labelling is exact, so the expected share is 5%; the band is 3
    binomial SEs of 2,000 studies)."""
    rejected = [
        fisher_discriminant(*cohort(6, 30, 0.0, seed=s), n_permutations=19, seed=s).p_value <= 0.05 for s in range(2000)
    ]
    assert 0.035 <= np.mean(rejected) <= 0.065, np.mean(rejected)


def test_a_planted_difference_is_found_along_its_direction():
    """10 + 10 in 200 dimensions, the second group moved by 1 SD of the largest mode along the third: the
    cross-validated separation is significant and the direction lies mostly along the planted shift."""
    X, codes = cohort(10, 200, 1.0, seed=2)
    result = fisher_discriminant(X, codes, n_permutations=199, seed=0)
    assert result.p_value <= 0.01
    assert result.separation > 2
    assert abs(result.direction[2]) > 0.7  # a unit vector: most of it on the planted coordinate
    assert result.direction[2] > 0  # towards the second group
    assert 0 <= result.shrinkage <= 1
    difference = X[codes == 1].mean(0) - X[codes == 0].mean(0)
    np.testing.assert_allclose(result.mean_difference, difference, atol=1e-12)  # the same means: rounding only
    assert result.projections[codes == 1].mean() > result.projections[codes == 0].mean()


def test_vertex_positions_keep_their_shape():
    rng = np.random.default_rng(3)
    X = rng.standard_normal((8, 10, 3))
    result = fisher_discriminant(X, [0, 0, 0, 0, 1, 1, 1, 1], n_permutations=19)
    assert result.direction.shape == (10, 3) and result.mean_difference.shape == (10, 3)
    assert np.sum(result.direction**2) == pytest.approx(1.0)


@pytest.mark.parametrize(
    "groups, options, message",
    [
        ([0, 0, 0, 1, 1, 2], {}, "codes 0 and 1"),
        ([0, 1, 1, 1, 1, 1], {}, "two subjects in each"),
        ([0, 0, 0, 1, 1], {}, "n group codes"),
        ([0, 0, 0, 1, 1, 1], {"n_permutations": 5}, ">= 19"),
    ],
)
def test_refusals(groups, options, message):
    X = np.random.default_rng(0).standard_normal((6, 4, 3))
    with pytest.raises(ValueError, match=message):
        fisher_discriminant(X, groups, **options)
