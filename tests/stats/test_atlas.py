"""The GPS atlas (paper eq. 9), distances, outliers, the 2-D map."""

import numpy as np
import pytest

from carpalspec.stats.atlas import distance_matrix, embed_2d, shape_atlas


def test_variance_is_eq_9():
    # The same sums in another order: agreement to rounding (1e-14 relative).
    X = np.random.default_rng(0).standard_normal((12, 5))
    atlas = shape_atlas(X)
    mean = X.sum(axis=0) / 12
    assert atlas.variance == pytest.approx(np.sum((X - mean) ** 2) / 12, rel=1e-14)
    # eq. 9 is the trace of the population covariance: the sum of per-coordinate variances.
    assert atlas.variance == pytest.approx(atlas.coordinate_variance.sum(), rel=1e-14)
    np.testing.assert_allclose(atlas.distances, np.linalg.norm(X - mean, axis=1), rtol=1e-14)


def test_planted_outlier_is_flagged():
    X = np.random.default_rng(1).normal(0.1, 0.001, (20, 8))
    X[7] += 0.02  # 20 population SDs away in every coordinate
    atlas = shape_atlas(X)
    assert atlas.outliers.tolist() == [7]
    assert np.all(np.isnan(shape_atlas(np.ones((4, 3))).scores))  # MAD 0: no score, no flags
    with pytest.raises(ValueError, match="at least one"):
        shape_atlas(np.zeros((0, 3)))


def test_distance_matrix_and_map():
    rng = np.random.default_rng(2)
    plane = rng.standard_normal((10, 2)) @ rng.standard_normal((2, 6))  # rank 2
    D = distance_matrix(plane)
    assert D[3, 5] == pytest.approx(np.linalg.norm(plane[3] - plane[5]), rel=1e-14) and np.all(np.diag(D) == 0)
    xy, explained = embed_2d(plane)
    # Points in a plane: PCA (= classical MDS for Euclidean distances) keeps every distance,
    # up to the rounding of an SVD of O(1) numbers (1e-12 absolute).
    np.testing.assert_allclose(distance_matrix(xy), D, atol=1e-12)
    assert explained.sum() == pytest.approx(1.0, abs=1e-12)
    with pytest.raises(ValueError, match="at least 3"):
        embed_2d(plane[:2])
