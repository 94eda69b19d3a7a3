"""GPS signatures: formulas, invariances, distances, files."""

import numpy as np
import pytest

from carpalspec import gps_embedding, gps_signature, load_signatures, nmse, save_signatures, shape_distance, spectrum
from carpalspec.phantoms import bone_phantom


@pytest.fixture(scope="module")
def spec(phantom):
    return spectrum(phantom, 30)


def test_signature_formula(spec):
    # The same formula evaluated twice: equal to a few ulps (1e-15).
    sig = gps_signature(spec)
    np.testing.assert_allclose(sig.values, 1 / np.sqrt(spec.values * spec.area), rtol=1e-15)
    raw = gps_signature(spec, normalize=False)
    np.testing.assert_allclose(raw.values, 1 / np.sqrt(spec.values), rtol=1e-15)
    assert sig.normalized and not raw.normalized and sig.k == 30


def test_normalised_is_scale_invariant_and_raw_scales_linearly(phantom, spec):
    alpha = 7.0
    scaled = spectrum(phantom.with_vertices(alpha * phantom.vertices), 30, vectors=False)
    # lambda * A is exactly scale-invariant; the solve adds ~1e-12 relative.
    np.testing.assert_allclose(gps_signature(scaled).values, gps_signature(spec).values, rtol=1e-10)
    np.testing.assert_allclose(
        gps_signature(scaled, normalize=False).values, alpha * gps_signature(spec, normalize=False).values, rtol=1e-10
    )
    # (1e-10 above and below: the solve's ~1e-11 relative eigenvalue error.)
    # The paper's "square of the surface area" is not invariant: lambda A^2 scales by alpha^2.
    ratio = (scaled.values * scaled.area**2) / (spec.values * spec.area**2)
    np.testing.assert_allclose(ratio, alpha**2, rtol=1e-10)


def test_embedding(spec):
    E = gps_embedding(spec)
    assert E.shape == (spec.vectors.shape[0], 30)
    # A division undone by a multiplication: a few ulps.
    np.testing.assert_allclose(E * np.sqrt(spec.values), spec.vectors, rtol=1e-14)
    with pytest.raises(ValueError, match="without eigenvectors"):
        gps_embedding(spectrum(bone_phantom(1), 3, vectors=False))


def test_distance_and_nmse(spec):
    a = gps_signature(spec)
    b = gps_signature(spectrum(bone_phantom(8), 30, vectors=False))
    d = shape_distance(a, b)
    assert d == pytest.approx(np.linalg.norm(a.values - b.values), rel=1e-15) and d > 0
    assert shape_distance(a, a) == 0.0
    assert shape_distance(a, b, n=5) == pytest.approx(np.linalg.norm(a.values[:5] - b.values[:5]))
    assert nmse(a, a) == 0.0
    assert nmse(a, b) == pytest.approx(np.sum((a.values - b.values) ** 2) / np.sum(a.values**2))
    with pytest.raises(ValueError, match="normalised"):
        shape_distance(a, gps_signature(spec, normalize=False))
    with pytest.raises(ValueError, match="exceeds"):
        shape_distance(a, b, n=31)
    with pytest.raises(ValueError, match="shapes differ"):
        nmse(a.values, b.values[:3])


@pytest.mark.parametrize("suffix", [".csv", ".npz"])
def test_save_load_round_trip_is_exact(tmp_path, spec, suffix):
    sigs = [gps_signature(spec), gps_signature(spectrum(bone_phantom(9), 30, vectors=False))]
    save_signatures(tmp_path / f"gps{suffix}", sigs)
    back = load_signatures(tmp_path / f"gps{suffix}")
    assert [s.name for s in back] == [s.name for s in sigs]
    for a, b in zip(sigs, back):
        np.testing.assert_array_equal(a.values, b.values)  # repr floats: exact
        assert a.area == b.area
    raw = load_signatures(tmp_path / f"gps{suffix}", normalize=False)
    np.testing.assert_array_equal(raw[0].values, 1 / np.sqrt(spec.values))


def test_csv_has_both_normalisations(tmp_path, spec):
    save_signatures(tmp_path / "gps.csv", [gps_signature(spec)])
    header = (tmp_path / "gps.csv").read_text().splitlines()[0].split(",")
    assert header[:3] == ["mesh", "area", "lambda_1"]
    assert "gps_30" in header and "gps_raw_30" in header


def test_save_rejections(tmp_path, spec):
    with pytest.raises(ValueError, match="no signatures"):
        save_signatures(tmp_path / "x.csv", [])
    with pytest.raises(ValueError, match=".csv or .npz"):
        save_signatures(tmp_path / "x.txt", [gps_signature(spec)])
