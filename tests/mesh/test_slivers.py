"""Valid meshes with sliver and needle triangles (marching-cubes surfaces of CT masks) solve at
the default settings, under every operator option, and agree with peer solvers."""

import numpy as np
import pytest
import scipy.sparse as sp
import scipy.sparse.linalg as sla

from carpalspec import check_mesh, laplace_beltrami, spectrum
from carpalspec.phantoms import icosphere, marching_cubes_ellipsoid, needle_icosphere

OPTIONS = [("cotan", "full"), ("cotan", "voronoi"), ("intrinsic_delaunay", "full"), ("intrinsic_delaunay", "voronoi")]


def _smallest_angle_degrees(mesh):
    V, F = mesh.vertices, mesh.faces
    smallest = np.inf
    for j in range(3):
        u = V[F[:, (j + 1) % 3]] - V[F[:, j]]
        w = V[F[:, (j + 2) % 3]] - V[F[:, j]]
        cos = np.einsum("ij,ij->i", u, w) / (np.linalg.norm(u, axis=1) * np.linalg.norm(w, axis=1))
        smallest = min(smallest, np.degrees(np.arccos(np.clip(cos, -1, 1))).min())
    return smallest


def _largest_off_diagonal(L):
    return abs(L - sp.diags(L.diagonal())).max()


@pytest.fixture(scope="module")
def marching_cubes():
    mesh = marching_cubes_ellipsoid()
    # The hard case the issue measured on CT masks: slivers of ~1e-3 degrees, stiffness
    # entries of 1e4 and more.
    assert _smallest_angle_degrees(mesh) < 1e-2
    assert _largest_off_diagonal(laplace_beltrami(mesh.vertices, mesh.faces).stiffness) > 1e4
    assert check_mesh(mesh).ok
    return mesh


@pytest.mark.parametrize(("stiffness", "mass"), OPTIONS)
def test_needle_icosphere_has_the_icospheres_spectrum(stiffness, mass):
    """The needle vertex lies on the old edge: the same surface, and (on the given triangles)
    a finite-element space that contains the old one, whose eigenvalues differ by less than
    the rounding that 1e8 weights cause."""
    mesh = needle_icosphere(3)  # 643 vertices: above DENSE_MAX, the Lanczos path
    ops = laplace_beltrami(mesh.vertices, mesh.faces, stiffness=stiffness, mass=mass)
    assert _largest_off_diagonal(ops.stiffness) > 1e7  # needles: weights ~ 1 / split
    s = spectrum(mesh, 30, stiffness=stiffness, mass=mass)
    plain = spectrum(icosphere(3), 30, stiffness=stiffness, mass=mass).values
    # LaPy's eigenvalues are within 1.6e-8 of the plain icosphere's (measured in the issue);
    # ours are within 1e-8. (A dense eigh of the needle operators is off by 1.7e-8: its
    # rounding error grows with ||L|| ~ 1e8, so it is no reference here.)
    np.testing.assert_allclose(s.values, plain, rtol=1e-8, err_msg=f"{stiffness}/{mass}")
    assert s.solver_note is None  # solved on the first attempt


def test_needle_icosphere_equals_eigsh():
    mesh = needle_icosphere(4)  # 2563 vertices, stiffness entries 1e8
    ops = laplace_beltrami(mesh.vertices, mesh.faces)
    ours = spectrum(mesh, 20).values  # 20: eigsh misses no copy of the 3-, 5-, 7-fold values below
    peer = np.sort(sla.eigsh(ops.stiffness, 21, ops.mass, sigma=-1.0 / ops.area, which="LM", tol=1e-12)[0])[1:]
    np.testing.assert_allclose(ours, peer, rtol=1e-8)  # the bar


@pytest.mark.parametrize(("stiffness", "mass"), OPTIONS)
def test_marching_cubes_slivers_solve_and_equal_eigsh(marching_cubes, stiffness, mass):
    ops = laplace_beltrami(marching_cubes.vertices, marching_cubes.faces, stiffness=stiffness, mass=mass)
    s = spectrum(marching_cubes, 30, stiffness=stiffness, mass=mass)
    peer = np.sort(sla.eigsh(ops.stiffness, 31, ops.mass, sigma=-1.0 / ops.area, which="LM", tol=1e-12)[0])[1:]
    np.testing.assert_allclose(s.values, peer, rtol=1e-8, err_msg=f"{stiffness}/{mass}")
    # The shift-inverted residual is the guard; the backward error (LAPACK's measure) is tiny.
    assert s.backward_errors.max() < 1e-9


def test_marching_cubes_slivers_equal_lapy(marching_cubes):
    lapy = pytest.importorskip("lapy")
    ours = spectrum(marching_cubes, 30).values
    tria = lapy.TriaMesh(np.asarray(marching_cubes.vertices), np.asarray(marching_cubes.faces))
    theirs = lapy.Solver(tria, lump=False).eigs(31)[0][1:]
    np.testing.assert_allclose(ours, theirs, rtol=1e-8)  # the bar


def test_check_mesh_reports_triangle_quality(marching_cubes):
    import igl

    report = check_mesh(marching_cubes)
    assert report.ok  # a valid mesh: slivers are a note, not a problem
    np.testing.assert_allclose(report.min_angle_degrees, _smallest_angle_degrees(marching_cubes), rtol=1e-6)
    # Negative cotangent weights are negative off-diagonal entries of libigl's cotmatrix; the
    # rounding of an exact 0 (a right angle opposite each side of an edge) does not count.
    C = sp.triu(igl.cotmatrix(marching_cubes.vertices, marching_cubes.faces), 1).tocoo()
    assert report.n_negative_cotan_weights == int(np.sum(C.data < -1e-12 * np.abs(C.data).mean())) > 0
    assert report.n_sliver_faces > 0
    note = next(n for n in report.notes if n.startswith("triangle quality"))
    assert f"{report.n_sliver_faces} triangles under 0.1 degrees" in note
    assert "--stiffness intrinsic_delaunay" in note
    assert not any(n.startswith("triangle quality") for n in check_mesh(icosphere(3)).notes)
