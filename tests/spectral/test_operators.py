"""Exact identities of the discrete operators, and the checks that guard them."""

import igl
import numpy as np
import pytest
import scipy.sparse as sp

from carpalspec import SolverError, laplace_beltrami, load_mesh, surface_area
from carpalspec.spectral.operators import MASS_KINDS, STIFFNESS_KINDS, check_operators

# Identities below hold to rounding: entries are sums of a handful of
# cotangents, so a few ulps of the largest entry; 1e-12 relative is ~1e4 ulps.
EXACT = 1e-12

RIGHT_TRIANGLE = (np.array([[0.0, 0, 0], [1, 0, 0], [0, 1, 0]]), np.array([[0, 1, 2]]))


def test_single_triangle_stiffness_exact():
    ops = laplace_beltrami(*RIGHT_TRIANGLE)
    # Right angle at vertex 0 (cot 0), 45 degrees at 1 and 2 (cot 1): L_ij = -cot/2.
    expected = np.array([[1.0, -0.5, -0.5], [-0.5, 0.5, 0.0], [-0.5, 0.0, 0.5]])
    np.testing.assert_allclose(ops.stiffness.toarray(), expected, rtol=0, atol=EXACT)


def test_single_triangle_full_mass_is_eq8():
    ops = laplace_beltrami(*RIGHT_TRIANGLE, mass="full")
    expected = 0.5 / 12 * np.array([[2.0, 1, 1], [1, 2, 1], [1, 1, 2]])  # paper eq. 8, A = 1/2
    np.testing.assert_allclose(ops.mass.toarray(), expected, rtol=0, atol=EXACT)


def test_barycentric_mass_single_triangle():
    ops = laplace_beltrami(*RIGHT_TRIANGLE, mass="barycentric")
    np.testing.assert_allclose(ops.mass.toarray(), np.eye(3) / 6, rtol=0, atol=EXACT)


@pytest.mark.parametrize("stiffness", STIFFNESS_KINDS)
@pytest.mark.parametrize("mass", MASS_KINDS)
def test_identities_on_a_bone_like_phantom(phantom, stiffness, mass):
    ops = laplace_beltrami(phantom.vertices, phantom.faces, stiffness=stiffness, mass=mass)
    L, M = ops.stiffness, ops.mass
    n = phantom.n_vertices
    scale = abs(L).max()
    assert abs(L - L.T).max() <= EXACT * scale, "L not symmetric"
    assert abs(M - M.T).max() <= EXACT * abs(M).max(), "M not symmetric"
    np.testing.assert_allclose(L @ np.ones(n), 0.0, rtol=0, atol=EXACT * scale, err_msg="row sums")
    np.testing.assert_allclose(M.sum(), surface_area(phantom), rtol=EXACT, err_msg="M.sum() != area")
    assert ops.area == pytest.approx(surface_area(phantom), rel=EXACT)
    # Positive semi-definite: x^T L x >= 0 for random x (up to rounding).
    x = np.random.default_rng(0).standard_normal((n, 20))
    assert np.all(np.einsum("ij,ij->j", x, L @ x) >= -EXACT * scale * n)
    if mass != "full":
        assert sp.triu(M, 1).nnz == 0, "a lumped mass must be diagonal"


def test_stiffness_is_gradient_gram(phantom):
    """L = G^T diag(face areas) G: the FEM definition of the stiffness matrix."""
    V, F = phantom.vertices, phantom.faces
    G = igl.grad(V, F)
    area = np.tile(igl.doublearea(V, F) / 2, 3)
    gram = G.T @ sp.diags(area) @ G
    L = laplace_beltrami(V, F).stiffness
    np.testing.assert_allclose((L - gram).toarray(), 0.0, rtol=0, atol=EXACT * abs(L).max())


def test_full_mass_integrates_products_exactly(phantom):
    """For linear hat functions, u^T M v is the exact integral of u v."""
    V, F = phantom.vertices, phantom.faces
    M = laplace_beltrami(V, F).mass
    x = V[:, 0]
    # The integral of x over each triangle is area * mean(x at corners).
    a = igl.doublearea(V, F) / 2
    assert np.ones(len(V)) @ M @ x == pytest.approx(np.sum(a * x[F].mean(axis=1)), rel=EXACT)


def test_intrinsic_delaunay_equals_cotan_on_a_delaunay_mesh(sphere4):
    cot = laplace_beltrami(sphere4.vertices, sphere4.faces).stiffness
    idt = laplace_beltrami(sphere4.vertices, sphere4.faces, stiffness="intrinsic_delaunay").stiffness
    np.testing.assert_allclose((cot - idt).toarray(), 0.0, rtol=0, atol=EXACT * abs(cot).max())


def test_intrinsic_delaunay_removes_negative_weights():
    # A flat rhombus split along its long diagonal: the angles opposite that
    # edge are obtuse (~157 degrees), so its cotangent weight is negative.
    V = np.array([[-1.0, 0, 0], [1, 0, 0], [0, 0.2, 0], [0, -0.2, 0]])
    F = np.array([[0, 1, 2], [1, 0, 3]])
    cot = laplace_beltrami(V, F).stiffness.toarray()
    idt = laplace_beltrami(V, F, stiffness="intrinsic_delaunay").stiffness.toarray()
    off = ~np.eye(4, dtype=bool)
    assert cot[off].max() > 0, "the cotan Laplacian should have a negative weight here"
    assert idt[off].max() <= EXACT, "intrinsic Delaunay must have no negative weight"
    assert laplace_beltrami(V, F, stiffness="intrinsic_delaunay").mass.sum() == pytest.approx(0.4, rel=EXACT)


def test_unknown_kinds_rejected(phantom):
    with pytest.raises(ValueError, match="stiffness must be one of"):
        laplace_beltrami(phantom.vertices, phantom.faces, stiffness="fem2")
    with pytest.raises(ValueError, match="mass must be one of"):
        laplace_beltrami(phantom.vertices, phantom.faces, mass="lumped")


def test_checks_catch_wrong_matrices(phantom):
    ops = laplace_beltrami(phantom.vertices, phantom.faces)
    L, M, A, n = ops.stiffness, ops.mass, ops.area, phantom.n_vertices
    with pytest.raises(SolverError, match="shape"):
        check_operators(sp.csc_matrix((0, 0)), M, A, n=n, name="b")
    with pytest.raises(SolverError, match="empty"):
        check_operators(sp.csc_matrix((n, n)), M, A, n=n, name="b")
    with pytest.raises(SolverError, match="not symmetric"):
        check_operators(L + sp.csc_matrix(([1.0], ([0], [1])), shape=(n, n)), M, A, n=n, name="b")
    with pytest.raises(SolverError, match="negative diagonal"):
        check_operators(-L, M, A, n=n, name="b")
    with pytest.raises(SolverError, match="do not sum to zero"):
        check_operators(L + sp.eye(n, format="csc"), M, A, n=n, name="b")
    with pytest.raises(SolverError, match="surface area"):
        check_operators(L, 2 * M, A, n=n, name="b")
    with pytest.raises(SolverError, match="NaN"):
        bad = M.copy()
        bad.data[0] = np.nan
        check_operators(L, bad, A, n=n, name="b")


def test_real_bone_mass_equals_area(shared_meshes):
    bone = load_mesh(shared_meshes / "hamate.stl")
    ops = laplace_beltrami(bone.vertices, bone.faces)
    assert ops.mass.sum() == pytest.approx(surface_area(bone), rel=EXACT)
    # Area of a carpal bone in metres: ~5e-4 to 1.6e-3 m^2 (shared/meshes/README.md).
    assert 5e-4 <= ops.area <= 1.6e-3


@pytest.mark.parametrize("exponent", range(-120, 121, 15))
def test_every_scale_is_a_spectrum_or_a_sentence_saying_rescale(exponent):
    """Across 240 orders of magnitude: inside the coordinate limits lambda * A is the unit mesh's
    (scale invariance, to rounding), outside them the mesh check and the operators both say
    "rescale", never an infinite matrix or zero-area faces (once: 1e150 said "mass matrix has NaN",
    1e-90 "zero-area faces")."""
    from carpalspec import MeshDefectError, check_mesh, spectrum
    from carpalspec.mesh import COORDINATE_LIMITS
    from carpalspec.phantoms import icosphere

    unit = icosphere(2)
    mesh = unit.with_vertices(unit.vertices * 10.0**exponent)
    inside = COORDINATE_LIMITS[0] <= 2 * 10.0**exponent and 10.0**exponent <= COORDINATE_LIMITS[1]
    if inside:
        assert check_mesh(mesh).ok
        reference, scaled = spectrum(unit, 5, vectors=False), spectrum(mesh, 5, vectors=False)
        # lambda * A is scale-invariant exactly; the operators round at each scale: 1e-9 relative.
        np.testing.assert_allclose(scaled.values * scaled.area, reference.values * reference.area, rtol=1e-9)
        return
    assert any("rescale the mesh" in p for p in check_mesh(mesh).problems)
    with pytest.raises(MeshDefectError, match="rescale the mesh") as caught:
        spectrum(mesh, 5, vectors=False)
    assert "repair()" not in str(caught.value)  # repair cannot rescale: no hint that it can
    with pytest.raises(SolverError, match="rescale the mesh"):
        laplace_beltrami(mesh.vertices, mesh.faces)


def _libigl_default(V, F):
    return sp.csc_matrix(-igl.cotmatrix(V, F)), sp.csc_matrix(igl.massmatrix(V, F, igl.MASSMATRIX_TYPE_FULL))


def _default_operator_meshes():
    from carpalspec.phantoms import bone_phantom, ct_like_surface, icosphere

    sphere = icosphere(3)
    cap = sphere.faces[sphere.vertices[sphere.faces].mean(axis=1)[:, 2] > 0.2]  # an open surface, a boundary
    used, cap = np.unique(cap, return_inverse=True)
    fin = np.vstack([RIGHT_TRIANGLE[0], [[0.0, 0, 1]]])  # three faces on edge 0-1: non-manifold
    bone = bone_phantom(0, level=3, size=11.0)
    return {
        "phantom": (bone.vertices, bone.faces),
        "ct-like slivers": (lambda m: (m.vertices, m.faces))(ct_like_surface(bone, voxel=0.5, level=0.3)),
        "open cap": (sphere.vertices[used], cap.reshape(-1, 3)),
        "non-manifold fin": (np.vstack([fin, [[0.0, -1, 0]]]), np.array([[0, 1, 2], [1, 0, 3], [0, 1, 4]])),
        "one triangle": RIGHT_TRIANGLE,
    }


@pytest.mark.parametrize("case", list(_default_operator_meshes()))
def test_the_default_operators_equal_libigls(case):
    """The numpy assembly of cotan stiffness and full mass against libigl's cotmatrix and massmatrix,
    the peer it replaces: the same formulas, so the same matrices to rounding. 1e-12 of the largest
    entry: on sliver triangles Kahan's area amplifies a one-ulp difference in a squared length
    (libigl sums x^2 + y^2 + z^2 in another order) to ~5e-14 of the face's entries (measured
    1.6e-13 of the largest on a refined MyoSim metacarpal, 2 ulps on CT-like meshes)."""
    from carpalspec.spectral.operators import cotan_and_full_mass

    V, F = (np.ascontiguousarray(a) for a in _default_operator_meshes()[case])
    V, F = V.astype(np.float64), F.astype(np.int64)
    L, M = cotan_and_full_mass(V, F)
    Lg, Mg = _libigl_default(V, F)
    assert abs(L - Lg).max() <= EXACT * abs(Lg).max()
    assert abs(M - Mg).max() <= EXACT * abs(Mg).max()
    assert L.has_sorted_indices and M.has_sorted_indices
    assert np.array_equal(L.indptr, M.indptr) and np.array_equal(L.indices, M.indices)  # one pattern
    edges = np.unique(np.sort(np.vstack([F[:, [0, 1]], F[:, [1, 2]], F[:, [2, 0]]]), axis=1), axis=0)
    assert L.nnz == len(V) + 2 * len(edges)  # the diagonal and each edge both ways


def test_an_unreferenced_vertex_gets_an_empty_row():
    """A vertex on no face: a zero row in both matrices, also the last one (libigl's massmatrix is
    then one row short: its size is the largest index in F, plus one)."""
    from carpalspec.spectral.operators import cotan_and_full_mass

    V = np.vstack([[[5.0, 5, 5]], RIGHT_TRIANGLE[0]])
    L, M = cotan_and_full_mass(V, RIGHT_TRIANGLE[1] + 1)
    Lg, Mg = _libigl_default(V, RIGHT_TRIANGLE[1] + 1)
    assert abs(L - Lg).max() <= EXACT and abs(M - Mg).max() <= EXACT
    assert not L[0].toarray().any() and not M[0].toarray().any()
    L, M = cotan_and_full_mass(V[::-1].copy(), 3 - (RIGHT_TRIANGLE[1] + 1))
    assert L.shape == M.shape == (4, 4) and not M[3].toarray().any()


@pytest.mark.parametrize("stiffness", STIFFNESS_KINDS)
@pytest.mark.parametrize("mass", MASS_KINDS)
def test_every_kind_keeps_a_row_for_a_last_vertex_on_no_face(stiffness, mass):
    """Every operator kind is n by n with an empty row for a vertex on no face, the last one too
    (libigl's mass matrices stop at the largest index in F; the check refused them as misshapen)."""
    V = np.vstack([RIGHT_TRIANGLE[0], [[5.0, 5, 5]]])
    ops = laplace_beltrami(V, RIGHT_TRIANGLE[1], stiffness=stiffness, mass=mass)
    assert ops.stiffness.shape == ops.mass.shape == (4, 4)
    assert not ops.stiffness[3].toarray().any() and not ops.mass[3].toarray().any()
    alone = laplace_beltrami(*RIGHT_TRIANGLE, stiffness=stiffness, mass=mass)
    np.testing.assert_allclose(ops.mass[:3, :3].toarray(), alone.mass.toarray(), rtol=0, atol=EXACT)


def test_a_zero_area_face_is_refused_by_the_operator_check():
    """Collinear corners: the cotangents are infinite; the check names it, with no floating-point
    warning on the way (the suite turns RuntimeWarnings into errors)."""
    V = np.array([[0.0, 0, 0], [1, 0, 0], [2, 0, 0], [0, 1, 0]])
    F = np.array([[0, 1, 2], [0, 1, 3]])
    with pytest.raises(SolverError, match="NaN or infinite"):
        laplace_beltrami(V, F, area=1.0)


@pytest.mark.parametrize("case", ["phantom", "ct-like slivers", "open cap"])
def test_the_checks_edges_give_the_same_operators_bit_for_bit(case):
    """spectrum() hands the edges check_mesh sorted to the operators instead of sorting them again:
    the matrices are the same to the bit, and edges of other faces are refused (they would give a
    wrong stiffness that every later check passes: symmetry and row sums hold by construction)."""
    from carpalspec import Mesh
    from carpalspec.mesh import undirected_edges, valid_edges

    V, F = (np.ascontiguousarray(a) for a in _default_operator_meshes()[case])
    mesh = Mesh(V.astype(np.float64), F.astype(np.int64), case)
    report, edges = valid_edges(mesh)
    fresh = undirected_edges(mesh.faces)
    for got, want in zip(edges, fresh):
        assert np.array_equal(got, want)
    shared = laplace_beltrami(mesh.vertices, mesh.faces, area=report.area, edges=edges)
    alone = laplace_beltrami(mesh.vertices, mesh.faces)
    for A, B in ((shared.stiffness, alone.stiffness), (shared.mass, alone.mass)):
        assert np.array_equal(A.indptr, B.indptr) and np.array_equal(A.indices, B.indices)
        assert np.array_equal(A.data, B.data)
    flipped = mesh.faces[:, [0, 2, 1]]  # the same triangles, other half-edges
    for other in (flipped, mesh.faces[1:], np.roll(mesh.faces, 1, axis=0)):
        with pytest.raises(ValueError, match="edges must be undirected_edges"):
            laplace_beltrami(mesh.vertices, np.ascontiguousarray(other), edges=edges)
    for wrong in (tuple(edges), edges.edges, "edges"):  # not an Edges: the same sentence, no AttributeError
        with pytest.raises(ValueError, match="edges must be undirected_edges.* got (tuple|ndarray|str)"):
            laplace_beltrami(mesh.vertices, mesh.faces, edges=wrong)


def test_the_three_way_selection_is_a_sort():
    """_sorted3 (min/max network) against np.sort along rows, ties and zeros included: exact."""
    from carpalspec.spectral.operators import _sorted3

    rng = np.random.default_rng(3)
    x = np.round(rng.random((5000, 3)) * 4) / 4  # many ties
    got = np.stack(_sorted3(x[:, 0], x[:, 1], x[:, 2]), axis=1)
    assert np.array_equal(got, np.sort(x, axis=1))


def test_the_coordinate_range_is_min_and_max():
    from carpalspec.mesh import coordinate_range

    V = np.random.default_rng(4).standard_normal((777, 3)) * [1.0, 1e3, 1e-3]
    lo, hi = coordinate_range(V)
    assert np.array_equal(lo, V.min(axis=0)) and np.array_equal(hi, V.max(axis=0))
