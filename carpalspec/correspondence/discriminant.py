"""The direction in which two groups' shapes differ: Fisher's discriminant, regularised, cross-validated.

Vertices outnumber subjects, so the within-group covariance of the superimposed positions is
singular. The discriminant is computed on the cohort's principal scores (all ``n - 1`` of them: the
positions are exactly their scores, and the PCA does not see the labels) with the pooled within-group
covariance shrunk towards a multiple of the identity by the Ledoit-Wolf intensity (Ledoit and Wolf
2004; scikit-learn's ``LinearDiscriminantAnalysis(shrinkage="auto")``): analytic, chosen by the data of
each fit, nothing tuned on the labels. Each subject's projection comes from the direction fitted to the
others (leave one out), so no subject is scored by a direction it chose; the separation is Welch's t
of those projections, second group minus first, and its p-value counts the relabellings whose whole
cross-validation separates at least as well (one-sided: the direction points from the first group to
the second by construction).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .._repr import summarised
from .shape_model import _pca

DISCRIMINANT_PERMUTATIONS = 999
_CHUNK = 64  # labellings per batch of fits: (chunk, n, r, r) floats


@summarised
@dataclass(frozen=True)
class Discriminant:
    """Fisher's direction between two groups of superimposed shapes (:func:`fisher_discriminant`).

    Parameters
    ----------
    direction : (m, 3) float array
        Unit norm over all entries, fitted to every subject; positive towards the second group.
    mean_difference : (m, 3) float array
        The second group's mean shape minus the first's.
    projections : (n,) float array
        Each subject's position along the direction fitted without it, from the two groups' midpoint
        (mm when the positions are).
    separation : float
        Welch's t of the projections, second group minus first.
    p_value : float
        One-sided, over ``permutations`` relabellings (the observed one counted).
    shrinkage : float
        The Ledoit-Wolf intensity of the fit to every subject (0: Fisher's own, 1: the mean difference).
    permutations : int
    """

    direction: np.ndarray
    mean_difference: np.ndarray
    projections: np.ndarray
    separation: float
    p_value: float
    shrinkage: float
    permutations: int


def _folds(Y: np.ndarray, labels: np.ndarray):
    """Leave-one-out fits for a batch of labellings: ``(projections (b, n), shrinkage (b, n))``."""
    b, n = labels.shape
    one = labels.astype(float)  # 1: second group
    out_of = np.eye(n)[None]  # (1, n, n): the subject left out of fold i
    member = np.stack([1 - one, one], axis=1)[:, None] * (1 - out_of)[:, :, None]  # (b, n, 2, n)
    counts = member.sum(axis=-1)  # (b, n, 2)
    means = member @ Y / counts[..., None]  # (b, n, 2, r)
    second_moment = Y.T @ Y - np.einsum("ik,il->ikl", Y, Y)  # (n, r, r): without subject i
    scatter = second_moment[None] - np.einsum("bigk,bigl,big->bikl", means, means, counts)
    n_train = n - 1
    S = scatter / n_train
    # Ledoit-Wolf: the within-group centred rows x_k of each fold (k != i)
    own = means[np.arange(b)[:, None, None], np.arange(n)[None, :, None], labels[:, None, :]]  # (b, n, n, r)
    x2 = np.sum((Y[None, None] - own) ** 2, axis=-1) * (1 - out_of)  # (b, n, n): |x_k|^2, 0 for k = i
    w, shrink = _shrunk_direction(S, np.sum(x2**2, axis=-1), n_train, means[:, :, 1] - means[:, :, 0])
    centre = means.mean(axis=2)  # the midpoint of the two groups' means
    return np.einsum("bir,bir->bi", w, Y[None] - centre), shrink


def _shrunk_direction(S: np.ndarray, fourth: np.ndarray, n: int, difference: np.ndarray):
    """Fisher's unit direction with the Ledoit-Wolf shrunk covariance, for a batch: ``S`` (..., r, r)
    the within-group covariance of ``n`` rows, ``fourth`` (...) the sum of their norms to the fourth power,
    ``difference`` (..., r) the groups' mean difference. Returns ``(direction, intensity)``."""
    r = S.shape[-1]
    trace = np.trace(S, axis1=-2, axis2=-1)
    mu = trace / r
    frob = np.sum(S**2, axis=(-2, -1))
    beta = (fourth / n - frob) / (r * n)
    delta = (frob - 2 * mu * trace + r * mu**2) / r
    shrink = np.where(delta > 0, np.minimum(beta, delta) / np.where(delta > 0, delta, 1), 1.0)
    shrink = np.clip(shrink, 0.0, 1.0)
    covariance = (1 - shrink)[..., None, None] * S + (shrink * mu)[..., None, None] * np.eye(r)
    w = np.linalg.solve(covariance, difference[..., None])[..., 0]
    return w / np.linalg.norm(w, axis=-1, keepdims=True), shrink


def _welch(projections: np.ndarray, labels: np.ndarray) -> np.ndarray:
    second = labels.astype(bool)
    out = []
    for s, g in zip(projections, second):
        a, c = s[~g], s[g]
        out.append((c.mean() - a.mean()) / np.sqrt(a.var(ddof=1) / len(a) + c.var(ddof=1) / len(c)))
    return np.array(out)


def fisher_discriminant(
    positions, groups, *, n_permutations: int = DISCRIMINANT_PERMUTATIONS, seed: int = 0
) -> Discriminant:
    """Fisher's discriminant of two groups of superimposed shapes, regularised and cross-validated.

    Parameters
    ----------
    positions : (n, m, 3) float array
        Superimposed vertex positions (a :class:`~carpalspec.correspondence.local.MeanShape`'s
        ``aligned``), or any ``(n, d)`` observations.
    groups : (n,) array of 0 and 1
        Each subject's group (1: the second); at least two subjects in each.
    n_permutations : int
        Relabellings for the p-value, at least 19.
    seed : int

    Returns
    -------
    Discriminant
    """
    X = np.asarray(positions, dtype=float)
    codes = np.asarray(groups)
    if X.ndim < 2 or len(codes) != len(X) or not np.all(np.isfinite(X)):
        raise ValueError(f"fisher_discriminant needs finite (n, ...) positions and n group codes, got {X.shape}")
    if not np.isin(codes, (0, 1)).all() or min(np.sum(codes == 0), np.sum(codes == 1)) < 2:
        raise ValueError("fisher_discriminant needs group codes 0 and 1, with at least two subjects in each")
    if isinstance(n_permutations, bool) or not isinstance(n_permutations, (int, np.integer)) or n_permutations < 19:
        raise ValueError(f"n_permutations must be an integer >= 19, got {n_permutations!r}")
    codes = codes.astype(int)
    flat = X.reshape(len(X), -1)
    mean, modes, _, Y = _pca(flat)
    rng = np.random.default_rng(seed)
    projections = _folds(Y, codes[None])[0][0]
    observed = float(_welch(projections[None], codes[None])[0])
    if not np.isfinite(observed):
        raise ValueError("fisher_discriminant: the subjects' projections do not vary within the groups")
    relabelled = np.array([rng.permutation(codes) for _ in range(n_permutations)])
    chunks = np.array_split(relabelled, -(-n_permutations // _CHUNK))
    separations = np.concatenate([_welch(_folds(Y, chunk)[0], chunk) for chunk in chunks])
    reached = int(np.sum(~(separations < observed)))  # a relabelling without a separation counts against
    full, shrinkage = _full_fit(Y, codes)  # the direction shown: fitted to every subject
    second = codes == 1
    return Discriminant(
        (full @ modes).reshape(X.shape[1:]),
        (flat[second].mean(axis=0) - flat[~second].mean(axis=0)).reshape(X.shape[1:]),
        projections,
        observed,
        (reached + 1) / (n_permutations + 1),
        float(shrinkage),
        int(n_permutations),
    )


def _full_fit(Y: np.ndarray, codes: np.ndarray):
    """The unit direction (in score space) and Ledoit-Wolf intensity of the fit to every subject."""
    means = np.array([Y[codes == g].mean(axis=0) for g in (0, 1)])
    x = Y - means[codes]
    w, shrink = _shrunk_direction(x.T @ x / len(Y), np.sum(np.sum(x**2, axis=1) ** 2), len(Y), means[1] - means[0])
    return w, float(shrink)
