"""Shape modes of a corresponded cohort and the model's quality, as the shape-model literature has them.

A cohort on one template (:func:`~carpalspec.correspondence.local.on_template`), superimposed by
:func:`~carpalspec.correspondence.local.procrustes`, is ``n`` points of ``R^(3m)``: PCA of them gives
the shape modes (each a unit vector of ``R^(3m)``, its variance in mm^2 summed over the vertices,
each subject's score in mm). The same PCA of the GPS vectors gives the modes of the GPS space, so the
two spaces can be compared by how many modes carry a share of their variance.

The model's quality follows Davies et al. (2002) and Styner et al. (2003), with distances as the
root mean square over the vertices of the Euclidean distance between corresponding points (the norm
in ``R^(3m)`` over ``sqrt(m)``, in mm):

- compactness ``C(M)``: the share of the variance in the first ``M`` modes, with its standard error
  ``sqrt(2 / n) C(M)``;
- generalisation ``G(M)``: the distance of each subject, left out, to its reconstruction by the first
  ``M`` modes of the model of the others (mean and SD over the subjects; it falls with ``M``);
- specificity ``S(M)``: the distance of random shapes of the ``M``-mode model (Gaussian scores) to their
  nearest training shape (mean and SD over the samples; it rises with ``M``).

The superimposition is the whole cohort's, the left-out subject included, as in ShapeWorks.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .._repr import summarised

SAMPLES = 1000  # random shapes per number of modes for the specificity: its SE is the spread / 31
MODE_SDS = (-2.0, -1.0, 0.0, 1.0, 2.0)  # the shapes written of each mode, in its standard deviations
_RANK_TOLERANCE = 1e-10  # singular values below this share of the largest are a cohort's rank deficit


@summarised
@dataclass(frozen=True)
class ShapeModes:
    """Principal modes of ``n`` observations (vertex positions or GPS vectors).

    The fractions of the variance and their running sum are ``fractions`` and ``cumulative``;
    ``sd_per_entry`` is each mode's root mean square over its entries (a vertex of ``(m, 3)`` counts as
    one entry) at one standard deviation, in mm for vertex positions.

    Parameters
    ----------
    mean : (m, 3) or (k,) float array
        The mean observation.
    modes : (r, m, 3) or (r, k) float array
        The modes, largest variance first, each of unit norm over all its entries; ``r <= n - 1``.
    variances : (r,) float array
        The variance along each (the sample variance, over ``n - 1``).
    scores : (n, r) float array
        Each observation's coordinate along each mode.
    subjects : tuple of str
    """

    mean: np.ndarray
    modes: np.ndarray
    variances: np.ndarray
    scores: np.ndarray
    subjects: tuple

    @property
    def fractions(self) -> np.ndarray:
        """Each mode's share of the total variance."""
        return self.variances / self.variances.sum()

    @property
    def cumulative(self) -> np.ndarray:
        """The share of the variance in the first 1, 2, ... modes."""
        return np.cumsum(self.fractions)

    @property
    def sd_per_entry(self) -> np.ndarray:
        """Each mode's RMS displacement per vertex (or per coordinate) at one standard deviation."""
        return np.sqrt(self.variances / len(self.mean))

    def modes_for(self, share: float = 0.9) -> int:
        """The fewest modes whose variance is at least ``share`` of the whole."""
        if not 0 < share <= 1:
            raise ValueError(f"share must be in (0, 1], got {share!r}")
        found = int(np.searchsorted(self.cumulative, share - 1e-12) + 1)  # 1e-12: the sum's rounding
        return min(found, len(self.variances))

    def shapes(self, mode: int, sds=MODE_SDS) -> np.ndarray:
        """The mean moved along mode ``mode`` (1-based) by each of ``sds`` standard deviations:
        ``(len(sds), *mean.shape)``."""
        if not 1 <= mode <= len(self.variances):
            raise ValueError(f"mode must be in [1, {len(self.variances)}], got {mode!r}")
        steps = np.asarray(sds, float) * np.sqrt(self.variances[mode - 1])
        return self.mean[None] + steps.reshape((-1,) + (1,) * self.mean.ndim) * self.modes[mode - 1][None]


def _samples(observations) -> np.ndarray:
    X = np.asarray(observations, dtype=float)
    if X.ndim < 2 or X.shape[0] < 3 or X[0].size == 0:
        raise ValueError(f"shape modes need an (n, ...) array of n >= 3 observations, got shape {X.shape}")
    if not np.all(np.isfinite(X)):
        raise ValueError("shape modes need finite observations (a NaN or inf is in them)")
    return X


def _pca(X: np.ndarray):
    """``(mean, unit modes (r, d), variances (r,), scores (n, r))`` of the rows of ``X`` (n, d)."""
    mean = X.mean(axis=0)
    U, s, Vt = np.linalg.svd(X - mean, full_matrices=False)
    keep = s > _RANK_TOLERANCE * (s[0] if len(s) else 0)
    if not np.any(keep):
        raise ValueError("shape modes need observations that differ (these are all the same)")
    U, s, Vt = U[:, keep], s[keep], Vt[keep]
    signs = np.sign(Vt[np.arange(len(s)), np.argmax(np.abs(Vt), axis=1)])  # largest entry positive: one answer
    return mean, Vt * signs[:, None], s**2 / (len(X) - 1), U * s * signs


def shape_modes(observations, *, subjects=None) -> ShapeModes:
    """The principal modes of a cohort: ``(n, m, 3)`` superimposed vertex positions (a
    :class:`~carpalspec.correspondence.local.MeanShape`'s ``aligned``) or ``(n, k)`` GPS vectors.

    Parameters
    ----------
    observations : (n, m, 3) or (n, k) float array
        ``n >= 3`` observations.
    subjects : sequence of str, optional
        Their names (default "1", "2", ...).

    Returns
    -------
    ShapeModes
        Each mode's sign fixed so that its largest entry is positive.
    """
    X = _samples(observations)
    names = tuple(str(s) for s in subjects) if subjects is not None else tuple(str(i + 1) for i in range(len(X)))
    if len(names) != len(X):
        raise ValueError(f"{len(names)} subjects for {len(X)} observations")
    mean, modes, variances, scores = _pca(X.reshape(len(X), -1))
    return ShapeModes(mean.reshape(X.shape[1:]), modes.reshape((-1,) + X.shape[1:]), variances, scores, names)


@summarised
@dataclass(frozen=True)
class ModelQuality:
    """Compactness, generalisation and specificity for 1, 2, ... modes (:func:`model_quality`).

    Parameters
    ----------
    n_modes : (M,) int array
    compactness, compactness_se : (M,) float arrays
        The share of the variance in the first modes, and its standard error.
    generalisation, generalisation_sd : (M,) float arrays
        RMS distance per vertex of a left-out subject to its reconstruction (mesh units): mean and SD
        over the subjects.
    specificity, specificity_sd : (M,) float arrays
        RMS distance per vertex of a random model shape to its nearest training shape: mean and SD over
        the samples.
    samples : int
        Random shapes per number of modes.
    """

    n_modes: np.ndarray
    compactness: np.ndarray
    compactness_se: np.ndarray
    generalisation: np.ndarray
    generalisation_sd: np.ndarray
    specificity: np.ndarray
    specificity_sd: np.ndarray
    samples: int

    def to_frame(self):
        """The quality as a DataFrame, a row per number of modes (``generalisation_mm``,
        ``specificity_mm`` and their ``_sd``: mm when the positions are)."""
        import pandas as pd

        return pd.DataFrame(
            {
                "n_modes": self.n_modes,
                "compactness": self.compactness,
                "compactness_se": self.compactness_se,
                "generalisation_mm": self.generalisation,
                "generalisation_sd": self.generalisation_sd,
                "specificity_mm": self.specificity,
                "specificity_sd": self.specificity_sd,
            }
        )


def model_quality(positions, *, max_modes: int | None = None, samples: int = SAMPLES, seed: int = 0) -> ModelQuality:
    """The quality of the shape model of ``positions`` for 1 to ``max_modes`` modes.

    Parameters
    ----------
    positions : (n, m, 3) float array
        Superimposed vertex positions of ``n >= 3`` subjects.
    max_modes : int, optional
        At most ``n - 2`` (the left-out models have ``n - 1`` subjects); default that.
    samples : int
        Random shapes per number of modes for the specificity.
    seed : int

    Returns
    -------
    ModelQuality
    """
    X = _samples(positions)
    if X.ndim != 3 or X.shape[2] != 3:
        raise ValueError(f"model quality needs (n, m, 3) vertex positions, got shape {X.shape}")
    n, vertices = X.shape[:2]
    limit = n - 2
    if max_modes is None:
        max_modes = limit
    if isinstance(max_modes, bool) or not isinstance(max_modes, (int, np.integer)) or not 1 <= max_modes <= limit:
        raise ValueError(f"max_modes must be an integer in [1, {limit}] (n - 2 for {n} subjects), got {max_modes!r}")
    if isinstance(samples, bool) or not isinstance(samples, (int, np.integer)) or samples < 1:
        raise ValueError(f"samples must be a positive integer, got {samples!r}")
    flat = X.reshape(n, -1)
    _, _, variances, scores = _pca(flat)
    M = np.arange(1, max_modes + 1)
    m_kept = np.minimum(M, len(variances))
    total = variances.sum()
    compactness = np.cumsum(variances)[m_kept - 1] / total
    # Generalisation: each subject against the model of the others; a projection onto more modes
    # leaves less, so the curve cannot rise.
    errors = np.empty((n, max_modes))
    for i in range(n):
        mean, modes, _, _ = _pca(np.delete(flat, i, axis=0))
        d = flat[i] - mean
        captured = np.concatenate([[0.0], np.cumsum((modes @ d) ** 2)])
        residual = d @ d - captured[np.minimum(M, len(modes))]
        errors[i] = np.sqrt(np.maximum(residual, 0.0) / vertices)
    # Specificity: the training shapes are exactly their scores on all the modes, so the distance of a
    # sample (scores b on the first M modes, 0 beyond) to each is that of the score vectors.
    rng = np.random.default_rng(seed)
    z = rng.standard_normal((samples, len(variances)))  # the same draws for every M
    nearest = np.empty((samples, max_modes))
    square_scores = np.sum(scores**2, axis=1)
    for j, m in enumerate(m_kept):
        b = z[:, :m] * np.sqrt(variances[:m])
        d2 = np.sum(b**2, axis=1)[:, None] - 2 * b @ scores[:, :m].T + square_scores[None]
        nearest[:, j] = np.sqrt(np.maximum(d2.min(axis=1), 0.0) / vertices)
    return ModelQuality(
        M,
        compactness,
        np.sqrt(2.0 / n) * compactness,
        errors.mean(axis=0),
        errors.std(axis=0, ddof=1),
        nearest.mean(axis=0),
        nearest.std(axis=0, ddof=1),
        int(samples),
    )
