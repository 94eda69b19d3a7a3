"""Projection and reconstruction in the M inner product; the NMSE curve."""

import numpy as np
import pytest

from carpalspec import load_mesh
from carpalspec.phantoms import icosphere
from carpalspec.sensitivity.invariance import rotation_matrix
from carpalspec.spectral.reconstruct import eigenbasis


@pytest.fixture(scope="module")
def basis(phantom):
    return eigenbasis(phantom, 61)


def test_k1_is_the_centroid_and_nmse_starts_at_one(basis):
    X = basis.mesh.vertices
    weights = np.asarray(basis.mass.sum(axis=1)).ravel()
    centroid = weights @ X / weights.sum()
    np.testing.assert_allclose(basis.reconstruct(X, 1), np.tile(centroid, (len(X), 1)), rtol=1e-12)
    assert basis.reconstruction_error(1)[0] == pytest.approx(1.0, abs=1e-12)


def test_curve_is_non_increasing(basis):
    curve = basis.reconstruction_error()
    assert len(curve) == basis.K == 61
    # An M-orthogonal projection onto nested spaces: exact in exact arithmetic;
    # rounding in the sums is ~1e-15 of the total.
    assert np.all(np.diff(curve) <= 1e-13), np.diff(curve).max()
    assert curve[-1] < 1e-2


def test_projection_recovers_coefficients_exactly(basis):
    """A field made of basis functions is projected back to its coefficients (M-orthonormality)."""
    coeffs = np.random.default_rng(0).standard_normal((basis.K, 2))
    field = basis.basis @ coeffs
    # Exact up to M-orthonormality of the basis (1e-12) times the coefficients' size.
    np.testing.assert_allclose(basis.coefficients(field), coeffs, atol=1e-10)
    np.testing.assert_allclose(basis.reconstruct(field, 10), basis.basis[:, :10] @ coeffs[:10], atol=1e-10)


def test_sphere_is_rebuilt_from_four_eigenfunctions():
    b = eigenbasis(icosphere(4), 11)
    curve = b.reconstruction_error()
    # k = 1..3: the l = 1 modes come in three: 1, 2/3, 1/3 up to the mesh.
    np.testing.assert_allclose(curve[:3], [1.0, 2 / 3, 1 / 3], rtol=1e-7)
    # The coordinate functions of the icosphere differ from its discrete l = 1
    # eigenvectors by O(h^2), so NMSE(4) = O(h^4): 4e-9 at level 4 (6e-8 at
    # level 3, 2.6e-10 at level 5). 1e-7 bounds it with room.
    assert curve[3] < 1e-7


def test_nmse_invariant_to_rigid_motion_and_scale(phantom, basis):
    moved = phantom.with_vertices(3.0 * phantom.vertices @ rotation_matrix(1, 40).T + [5.0, -2.0, 1.0])
    other = eigenbasis(moved, 61)
    # Exact up to the eigensolver: the moved copy's vectors differ by ~1e-6
    # relative (the Ritz tolerance), which could show in the curve at that
    # level; measured 1.5e-12. The bound is that worst case, 1e-6.
    a, b = basis.reconstruction_error(), other.reconstruction_error()
    np.testing.assert_allclose(b, a, rtol=1e-6)


def test_reconstruct_mesh_and_bad_k(basis):
    m = basis.reconstruct_mesh(20)
    assert m.n_faces == basis.mesh.n_faces and "(k=20)" in m.name
    for k in (0, basis.K + 1, 2.0):
        with pytest.raises(ValueError, match="k must be an integer"):
            basis.reconstruct(basis.mesh.vertices, k)
    with pytest.raises(ValueError, match="rows"):
        basis.coefficients(np.zeros(3))


def test_real_bones_curves(shared_meshes):
    for bone in ("lunate", "1mc"):
        b = eigenbasis(load_mesh(shared_meshes / f"{bone}.stl"), 100)
        curve = b.reconstruction_error()
        # Facts measured on these meshes: NMSE(100) ~ 6e-5 to 1.1e-4; below 1e-3 for any clean bone.
        assert curve[-1] < 1e-3 and np.all(np.diff(curve) <= 1e-13)


def test_bad_K(phantom):
    with pytest.raises(ValueError, match="K must be an integer >= 2"):
        eigenbasis(phantom, 1)


def test_dirichlet_basis_on_an_open_surface():
    """Under phi = 0 on the boundary: K Dirichlet modes, M-orthonormal; a mode rebuilds itself
    exactly; the boundary is never rebuilt, so the NMSE stays well above 0; the Neumann basis
    of the same surface still starts at NMSE(1) = 1 with the shared definition."""
    from carpalspec.phantoms import unit_square

    square = unit_square(24)
    basis = eigenbasis(square, 12, boundary="dirichlet")
    assert basis.K == 12 and basis.n_modes == 12 and basis.spectrum.boundary == "dirichlet"
    gram = basis.basis.T @ (basis.mass @ basis.basis)
    np.testing.assert_allclose(gram, np.eye(12), atol=1e-9)  # the solver's orthonormality, to rounding
    mode = basis.basis[:, 4]
    # A mode's coefficients are e_5 up to the basis' orthonormality error (<= 1e-9 above).
    np.testing.assert_allclose(basis.reconstruct(mode, 5), mode, atol=1e-9)
    curve = basis.reconstruction_error()
    assert np.all(np.diff(curve) <= 1e-12) and curve[-1] > 0.05
    neumann = eigenbasis(square, 12)
    assert neumann.reconstruction_error(1)[0] == pytest.approx(1.0, abs=1e-12)
