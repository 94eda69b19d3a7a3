"""Shape modes and model quality: planted modes recovered through the superimposition, scikit-learn's
PCA as the peer, the literature's behaviour of the quality curves, and exact identities."""

import numpy as np
import pytest
from sklearn.decomposition import PCA

from carpalspec.correspondence.dense import _similarity
from carpalspec.correspondence.local import procrustes
from carpalspec.correspondence.shape_model import model_quality, shape_modes
from carpalspec.phantoms import icosphere

PLANTED_SD = np.array([3.0, 2.0, 1.0, 0.5])  # mm along each planted unit mode of R^(3m)
NOISE_SD = 0.02  # mm per coordinate of every vertex


def random_rotation(rng):
    R = np.linalg.qr(rng.standard_normal((3, 3)))[0]
    return R * np.sign(np.linalg.det(R))


def planted_cohort(n: int, seed: int = 0):
    """``n`` shapes of a 30 x 20 x 10 mm ellipsoid with four smooth modes of known SD, each moved by a
    random rigid motion, and the planted (mean, modes). The modes are orthonormal and orthogonal to
    the similarities at the mean, so the superimposition cannot take them away."""
    rng = np.random.default_rng(seed)
    mean = np.array(icosphere(2).vertices) * [15.0, 10.0, 5.0]
    x, y, z = (mean / [15.0, 10.0, 5.0]).T
    normals = mean / [225.0, 100.0, 25.0]
    normals /= np.linalg.norm(normals, axis=1, keepdims=True)
    fields = [f[:, None] * normals for f in (x * y, x**2 - y**2, y * z, x * z * y)]
    moves = [np.tile(np.eye(3)[a], (len(mean), 1)) for a in range(3)]  # translations
    moves += [np.cross(np.eye(3)[a], mean) for a in range(3)]  # rotations
    moves.append(mean)  # scale
    Q_similar = np.linalg.qr(np.array([m.ravel() for m in moves]).T)[0]
    F = np.array([f.ravel() for f in fields]).T
    F -= Q_similar @ (Q_similar.T @ F)
    modes = np.linalg.qr(F)[0].T  # orthonormal, in the order of the fields
    scores = rng.standard_normal((n, len(PLANTED_SD))) * PLANTED_SD
    shapes = mean[None] + (scores @ modes).reshape(n, -1, 3) + NOISE_SD * rng.standard_normal((n, len(mean), 3))
    moved = np.array([s @ random_rotation(rng).T + 5 * rng.standard_normal(3) for s in shapes])
    return moved, mean, modes.reshape(len(PLANTED_SD), -1, 3)


def test_planted_modes_are_recovered_through_procrustes():
    """300 subjects: each planted mode is found (|cos| > 0.98: the expected sine of the angle from
    the sampling error is 0.08 for the closest pair of variances) with its variance within 3 of its
    standard errors (sqrt(2 / (n - 1)) of it), and the rest of the variance is the noise's."""
    n = 300
    moved, mean, planted = planted_cohort(n)
    aligned = procrustes(moved, scale=False).aligned
    model = shape_modes(aligned)
    _, R, _ = _similarity(mean, model.mean)  # the superimposition's frame is its own
    planted = planted @ R.T
    for i, sd in enumerate(PLANTED_SD):
        cosine = abs(np.sum(model.modes[i] * planted[i]))
        assert cosine > 0.98, (i, cosine)
        assert model.variances[i] == pytest.approx(sd**2, rel=3 * np.sqrt(2 / (n - 1))), i
    noise = NOISE_SD**2 * aligned[0].size  # the noise's total variance
    # 0.1: Procrustes takes 7 of the 486 dimensions (1.4% of the noise), the estimate from 300 subjects
    # spreads by about 0.4%, and the planted modes' estimation error moves a little variance either way.
    assert model.variances[4:].sum() == pytest.approx(noise, rel=0.1)
    assert model.modes_for(0.9) == 3  # 9 + 4 + 1 of 14.25 + noise 0.12 is 0.90 of it only with the third


def test_the_modes_equal_scikit_learns_pca():
    """Variances, modes (up to sign) and scores equal scikit-learn's PCA of the flattened positions
    (1e-10: two SVDs of the same matrix)."""
    moved, _, _ = planted_cohort(12, seed=3)
    model = shape_modes(moved)
    peer = PCA().fit(moved.reshape(12, -1))
    r = len(model.variances)
    np.testing.assert_allclose(model.variances, peer.explained_variance_[:r], rtol=1e-10)
    signs = np.sign(np.sum(model.modes.reshape(r, -1) * peer.components_[:r], axis=1))
    np.testing.assert_allclose(model.modes.reshape(r, -1), peer.components_[:r] * signs[:, None], atol=1e-10)
    # 1e-8 mm: scores are sums over 486 coordinates of mm-sized terms, each mode known to 1e-10.
    np.testing.assert_allclose(model.scores, peer.transform(moved.reshape(12, -1))[:, :r] * signs, atol=1e-8)
    assert r == 11  # n - 1 modes for 12 shapes in general position


def test_scores_rebuild_the_subjects_exactly():
    """Mean plus the scores times the modes is each subject (1e-10 mm: rounding of the SVD); the mode
    shapes step by the mode's SD."""
    moved, _, _ = planted_cohort(8, seed=4)
    model = shape_modes(moved, subjects=[f"s{i}" for i in range(8)])
    rebuilt = model.mean + np.einsum("nr,rmk->nmk", model.scores, model.modes)
    np.testing.assert_allclose(rebuilt, moved, atol=1e-10)
    steps = model.shapes(1)
    np.testing.assert_allclose(steps[2], model.mean, atol=1e-12)
    np.testing.assert_allclose(steps[4] - steps[2], 2 * np.sqrt(model.variances[0]) * model.modes[0], atol=1e-12)
    assert model.subjects == tuple(f"s{i}" for i in range(8))
    assert model.cumulative[-1] == pytest.approx(1.0, abs=1e-12)  # a running sum of 7 shares: rounding only
    assert model.modes_for(1.0) == len(model.variances)  # all of them, never one more


def test_the_gps_space_has_modes_too():
    """(n, k) vectors: the same PCA, with (k,) mean and modes."""
    rng = np.random.default_rng(5)
    G = rng.standard_normal((20, 6)) @ np.diag([3, 2, 1, 0.5, 0.2, 0.1])
    model = shape_modes(G)
    assert model.mean.shape == (6,) and model.modes.shape == (6, 6)
    np.testing.assert_allclose(np.sort(model.variances)[::-1], model.variances)
    # The trace is kept by the rotation to the modes: equal to rounding (1e-12).
    np.testing.assert_allclose(model.variances.sum(), np.var(G, axis=0, ddof=1).sum(), rtol=1e-12)


def test_quality_curves_behave_as_the_literature_says():
    """On the planted cohort: compactness rises to 1, generalisation falls (a projection onto more
    modes cannot leave more) and reaches the noise's level once the four modes are in, specificity
    rises (more modes make more varied shapes); each with its spread."""
    n = 40
    moved, _, _ = planted_cohort(n, seed=6)
    aligned = procrustes(moved, scale=False).aligned
    q = model_quality(aligned, max_modes=10, samples=400)
    assert list(q.n_modes) == list(range(1, 11))
    assert np.all(np.diff(q.compactness) > 0) and q.compactness[-1] < 1
    assert np.all(np.diff(q.generalisation) <= 1e-12)
    assert np.all(np.diff(q.specificity) > 0)
    # Four modes in, what is left of a new subject is the noise (0.02 mm per coordinate, sqrt(3) per
    # vertex) and the modes' estimation error: within 1.5x of the noise's RMS per vertex.
    assert NOISE_SD * np.sqrt(3) < q.generalisation[3] < 1.5 * NOISE_SD * np.sqrt(3)
    # One mode leaves the other three (SDs 2, 1, 0.5 mm in R^486: 0.18 mm RMS per vertex), over 3x the noise.
    assert q.generalisation[0] > 3 * q.generalisation[3]
    assert np.all(q.generalisation_sd > 0) and np.all(q.specificity_sd > 0) and np.all(q.compactness_se > 0)
    frame = q.to_frame()
    assert list(frame.columns[:4]) == ["n_modes", "compactness", "compactness_se", "generalisation_mm"]
    assert len(frame) == 10


def test_specificity_against_brute_force():
    """The score-space shortcut equals distances computed on the vertices (1e-9 mm)."""
    moved, _, _ = planted_cohort(6, seed=7)
    q = model_quality(moved, max_modes=2, samples=5, seed=11)
    model = shape_modes(moved)
    z = np.random.default_rng(11).standard_normal((5, len(model.variances)))
    for j, m in enumerate((1, 2)):
        shapes = model.mean + np.einsum("sr,rmk->smk", z[:, :m] * np.sqrt(model.variances[:m]), model.modes[:m])
        d = np.sqrt(np.mean(np.sum((shapes[:, None] - moved[None]) ** 2, axis=-1), axis=-1)).min(axis=1)
        # 1e-9 mm: the shortcut expands |b - s|^2 into three terms of ~100 mm^2, losing ~1e-13 of them.
        assert q.specificity[j] == pytest.approx(d.mean(), abs=1e-9)


@pytest.mark.parametrize(
    "data, options, message",
    [
        (np.zeros((2, 5, 3)), {}, "n >= 3"),
        (np.full((4, 5, 3), np.nan), {}, "finite"),
        (np.ones((4, 5, 3)), {}, "differ"),
        (np.random.default_rng(0).standard_normal((5, 4, 3)), {"max_modes": 4}, r"\[1, 3\]"),
        (np.random.default_rng(0).standard_normal((5, 4, 3)), {"max_modes": 1.5}, "integer"),
        (np.random.default_rng(0).standard_normal((5, 4, 3)), {"samples": 0}, "positive"),
        (np.random.default_rng(0).standard_normal((5, 4)), {}, r"\(n, m, 3\)"),
    ],
)
def test_quality_refuses_what_it_cannot_measure(data, options, message):
    with pytest.raises(ValueError, match=message):
        model_quality(data, **options)


def test_modes_refuse_bad_arguments():
    G = np.random.default_rng(0).standard_normal((5, 3))
    with pytest.raises(ValueError, match="4 subjects for 5"):
        shape_modes(G, subjects="abcd")
    model = shape_modes(G)
    with pytest.raises(ValueError, match=r"mode must be in \[1, 3\]"):
        model.shapes(4)
    with pytest.raises(ValueError, match="share"):
        model.modes_for(0)


def test_the_strip_and_the_quality_figure():
    """The strip is a row per mode and a column per SD (200 x 200 pixels a panel); the quality figure
    draws three panels on the Figure it is given; both refuse what they cannot draw."""
    import pandas as pd
    from matplotlib.figure import Figure

    from carpalspec.viz import plot_model_quality, render_shape_modes

    moved, _, _ = planted_cohort(8, seed=8)
    model = shape_modes(procrustes(moved, scale=False).aligned)
    image = render_shape_modes(model, np.array(icosphere(2).faces), modes=2)
    assert image.shape == (2 * 200, 5 * 200, 3) and image.std() > 0
    with pytest.raises(ValueError, match=r"modes must be an integer in \[1, 7\]"):
        render_shape_modes(model, np.array(icosphere(2).faces), modes=8)
    with pytest.raises(ValueError, match="vertex positions"):
        render_shape_modes(shape_modes(np.random.default_rng(0).standard_normal((5, 3))), None)
    quality = model_quality(moved, max_modes=3).to_frame().assign(bone="lunate", side="right", space="shape")
    fig = Figure()
    assert plot_model_quality(pd.DataFrame(quality), fig=fig) is fig and len(fig.axes) == 3
    with pytest.raises(ValueError, match="model_quality table"):
        plot_model_quality(pd.DataFrame({"n_modes": [1]}))
