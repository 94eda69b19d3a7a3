"""Shape atlas in GPS space (paper eq. 9): mean, variance, distances, outliers, 2-D maps.

GPS vectors live in a Euclidean space, so a population of one bone has a
mean shape signature (the atlas) and a variance
``sigma^2 = 1/N sum_n |GPS(S_n) - mean|^2``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .._repr import summarised

# A mesh is flagged as an outlier when its robust z-score of the distance to
# the atlas exceeds this (Iglewicz & Hoaglin's 3.5 for the modified z-score).
OUTLIER_SCORE = 3.5


@summarised
@dataclass(frozen=True, eq=False)
class Atlas:
    """The atlas of ``n`` GPS vectors of one bone.

    Attributes
    ----------
    mean : (k,) float64, the mean GPS vector
    variance : float, eq. 9: mean squared distance to ``mean``
    coordinate_variance : (k,) float64, per coordinate (population, 1/N)
    distances : (n,) float64, each mesh's distance to ``mean``
    scores : (n,) float64, robust z-scores of ``distances``:
        ``(d - median) / (1.4826 MAD)``; NaN when the MAD is zero
    """

    mean: np.ndarray
    variance: float
    coordinate_variance: np.ndarray
    distances: np.ndarray
    scores: np.ndarray

    @property
    def outliers(self) -> np.ndarray:
        """Indices of meshes whose score exceeds :data:`OUTLIER_SCORE`."""
        return np.flatnonzero(np.nan_to_num(self.scores) > OUTLIER_SCORE)


def shape_atlas(X: np.ndarray) -> Atlas:
    """The atlas of the rows of ``X`` (``(n, k)`` GPS vectors, ``n >= 1``)."""
    X = np.atleast_2d(np.asarray(X, float))
    if len(X) == 0:
        raise ValueError("an atlas needs at least one GPS vector")
    mean = X.mean(axis=0)
    distances = np.linalg.norm(X - mean, axis=1)
    median = np.median(distances)
    mad = 1.4826 * np.median(np.abs(distances - median))  # 1.4826: MAD -> SD for normal data
    with np.errstate(divide="ignore", invalid="ignore"):
        scores = np.where(mad > 0, (distances - median) / mad, np.nan)
    return Atlas(mean, float(np.mean(distances**2)), X.var(axis=0), distances, scores)


def distance_matrix(X: np.ndarray) -> np.ndarray:
    """``(n, n)`` Euclidean (l2) GPS distances between all pairs of rows."""
    from scipy.spatial.distance import pdist, squareform

    return squareform(pdist(np.asarray(X, float)))


def embed_2d(X: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """A 2-D map of the rows of ``X``: PCA (scikit-learn), and the variance fraction per axis.

    For Euclidean distances such as the GPS l2 distance, classical
    multidimensional scaling is the same map as PCA, so one method serves.
    Rows are not rescaled: GPS coordinates share one unit.
    """
    from sklearn.decomposition import PCA

    X = np.asarray(X, float)
    if len(X) < 3:
        raise ValueError(f"a 2-D map needs at least 3 meshes, have {len(X)}")
    if not np.ptp(X, axis=0).any():
        raise ValueError("every row is the same: there is no spread to map")
    pca = PCA(n_components=2).fit(X)
    return pca.transform(X), pca.explained_variance_ratio_


def bone_embeddings(rows, n_coordinates: int) -> dict:
    """Per bone of a GPS table (``gps.csv`` rows or its DataFrame), the 2-D map of its meshes on the
    first ``n_coordinates`` coordinates (:func:`embed_2d`): ``bone -> (xy (n, 2), groups, sides,
    explained)``; a bone of fewer than 3 meshes, or whose meshes do not differ, has none."""
    from ..tables import coordinate_count, gps_matrix, records

    rows = records(rows)
    k = min(n_coordinates, coordinate_count(rows)) if rows else 0
    out = {}
    for bone in dict.fromkeys(r["bone"] for r in rows):
        members = [r for r in rows if r["bone"] == bone]
        X = gps_matrix(members, "gps", k) if k >= 2 else np.zeros((0, 0))  # a plane needs two coordinates
        if len(members) >= 3 and X.size and np.ptp(X, axis=0).any():
            xy, explained = embed_2d(X)
            out[bone] = (xy, [r["group"] for r in members], [r["side"] for r in members], explained)
    return out
