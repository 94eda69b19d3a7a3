"""Tetrahedral meshes: every class of bad cells refused or repaired with a sentence, and the
tetrahedralisation of closed surfaces (gmsh)."""

import sys

import numpy as np
import pytest

from carpalspec import Mesh, MeshDefectError, load_mesh
from carpalspec.mesh import (
    FLAT_QUALITY,
    SLIVER_QUALITY,
    boundary_faces,
    cell_quality,
    cell_volumes,
    check_tetrahedra,
    enclosed_volume,
    tetrahedralize,
)
from carpalspec.spectral import solid_spectrum
from carpalspec.volumes import kuhn_tetrahedra
from tests.conftest import icosphere


def block(n=3):
    corners, T = kuhn_tetrahedra(np.ones((n, n, n), dtype=bool))
    return corners.astype(float), T


def spectrum_of(P, T):
    return solid_spectrum(tetrahedra=(P, T), k=6, tol=1e-12).values


def test_kuhn_block_is_conforming_and_positive():
    P, T = block(3)
    assert np.all(cell_volumes(P, T) > 0)
    assert len(boundary_faces(T)) == 6 * 9 * 2  # two triangles per unit square of the six sides
    solid = check_tetrahedra(P, T)
    assert solid.notes == () and solid.volume == pytest.approx(27.0, rel=1e-15)
    assert enclosed_volume(solid.boundary()) == pytest.approx(27.0, rel=1e-14)  # faces turn outward


def test_regular_tetrahedron_has_quality_one():
    P = np.array([[1, 1, 1], [1, -1, -1], [-1, 1, -1], [-1, -1, 1]], dtype=float)
    assert cell_quality(P, np.array([[0, 1, 2, 3]]))[0] == pytest.approx(1.0, rel=1e-15)


@pytest.mark.parametrize(
    "damage, note",
    [
        ("invert", r"cells inverted \(negative orientation\), reordered"),
        ("unused point", "1 points in no cell dropped"),
        ("coincident", "coincident points merged"),
        ("repeated cell", "1 repeated cells dropped"),
    ],
)
def test_repairs_say_what_they_did_and_keep_the_spectrum(damage, note):
    P, T = block(3)
    reference = spectrum_of(P, T)
    if damage == "invert":
        T = T.copy()
        T[::3] = T[::3][:, [1, 0, 2, 3]]
    elif damage == "unused point":
        P = np.vstack([P, [[10.0, 10.0, 10.0]]])
    elif damage == "coincident":  # a copy of point 0 used by the cells that held it: a crack, merged
        P = np.vstack([P, P[:1]])
        T = T.copy()
        T[: len(T) // 2][T[: len(T) // 2] == 0] = len(P) - 1
    else:
        T = np.vstack([T, T[:1]])
    solid = check_tetrahedra(P, T, "damaged")
    assert any(__import__("re").search(note, n) for n in solid.notes), solid.notes
    assert np.all(cell_volumes(solid.points, solid.tetrahedra) > 0)
    # The same operator assembled in another order, solved at tol 1e-12: rounding, far below 1e-10.
    assert np.allclose(spectrum_of(solid.points, solid.tetrahedra), reference, rtol=1e-10)


def test_sliver_is_noted():
    P, T = block(2)
    P = P.copy()
    P[13] = [1.0, 1.0, 1e-4]  # the centre point almost on the bottom: nearly flat cells, still positive
    solid = check_tetrahedra(P, T, "slivers")
    q = cell_quality(solid.points, solid.tetrahedra)
    assert FLAT_QUALITY < q.min() < SLIVER_QUALITY
    assert any("sliver cells" in n and f"{q.min():.2g}" in n for n in solid.notes)


@pytest.mark.parametrize(
    "damage, message",
    [
        ("shape", r"tetrahedra must be an \(m, 4\) integer array"),
        ("float cells", r"tetrahedra must be an \(m, 4\) integer array"),
        ("points shape", r"points must be an \(n, 3\) array"),
        ("complex points", r"points must be an \(n, 3\) array of real numbers"),
        ("nan", "1 points with non-finite coordinates"),
        ("index", r"point indices must be in \[0, 64\)"),
        ("negative index", r"point indices must be in \[0, 64\)"),
        ("repeated point", "1 cells with a repeated point"),
        ("flat", "1 flat cells"),
        ("three cells", "faces shared by more than two cells"),
        ("fold", "folded cells"),
        ("pieces", "2 pieces that share no face"),
        ("empty", r"tetrahedra must be an \(m, 4\) integer array"),
    ],
)
def test_bad_cells_are_refused_naming_the_mesh(damage, message):
    P, T = block(3)
    T = T.copy()
    if damage == "shape":
        T = T[:, :3]
    elif damage == "float cells":
        T = T.astype(float)
    elif damage == "points shape":
        P = P[:, :2]
    elif damage == "complex points":
        P = P + 1j
    elif damage == "nan":
        P = P.copy()
        P[5, 1] = np.nan
    elif damage == "index":
        T[0, 0] = 64
    elif damage == "negative index":
        T[0, 0] = -1
    elif damage == "repeated point":
        T[0, 1] = T[0, 0]
    elif damage == "flat":  # four points of one plane
        P = np.vstack([P, [[0.2, 0.2, 0.0], [0.8, 0.2, 0.0], [0.5, 0.9, 0.0], [0.5, 0.4, 0.0]]])
        T = np.vstack([T, [[64, 65, 66, 67]]])
    elif damage == "three cells":  # a third cell on the face two already share
        P, T = _two_cells()
        P = np.vstack([P, [[0.2, 0.2, 2.0]]])
        T = np.vstack([T, [[0, 1, 2, 5]]])
    elif damage == "fold":  # a cell's apex pushed through its neighbour: both on one side of their face
        P, T = _two_cells()
        P = P.copy()
        P[4] = [0.25, 0.25, -0.5]
    elif damage == "pieces":
        P2, T2 = block(2)
        P = np.vstack([P, P2 + 10.0])
        T = np.vstack([T, T2 + 64])
    elif damage == "empty":
        T = np.zeros((0, 4), dtype=np.int64)
    with pytest.raises(MeshDefectError, match=message) as info:
        check_tetrahedra(P, T, "bone.vtu")
    assert str(info.value).startswith("bone.vtu: ")
    assert "repair()" not in str(info.value)  # surface repair does not apply to cells


def _two_cells():
    """Two cells sharing the face (0, 1, 2): one below it, one above."""
    P = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0.3, 0.3, -1.0], [0.3, 0.3, 1.0]], dtype=float)
    T = np.array([[0, 2, 1, 3], [0, 1, 2, 4]])
    assert np.all(cell_volumes(P, T) > 0) and check_tetrahedra(P, T).notes == ()
    return P, T


def test_closed_surface_is_filled_keeping_its_triangles_and_deterministic():
    pytest.importorskip("gmsh")
    sphere = icosphere(3)
    first = tetrahedralize(sphere, edge_fraction=0.1)
    again = tetrahedralize(sphere, edge_fraction=0.1)
    assert np.array_equal(first.points, again.points) and np.array_equal(first.tetrahedra, again.tetrahedra)
    # Cell volumes summed against the divergence theorem on the same triangles: rounding only.
    assert first.volume == pytest.approx(enclosed_volume(sphere), rel=1e-12)
    # The boundary is the surface's own triangles (gmsh keeps the input points first).
    surface = {tuple(sorted(f)) for f in np.asarray(sphere.faces)}
    assert {tuple(sorted(f)) for f in boundary_faces(first.tetrahedra)} == surface
    assert np.array_equal(first.points[: sphere.n_vertices], sphere.vertices)
    finer = tetrahedralize(sphere, edge_fraction=0.02)
    assert finer.n_points > first.n_points
    for bad in (-1.0, 0.0, 0.6, float("nan"), "0.1"):
        with pytest.raises(ValueError, match=r"edge_fraction must be a number in \(0, 0.5\]"):
            tetrahedralize(sphere, edge_fraction=bad)


def test_surfaces_that_bound_no_solid_are_refused():
    pytest.importorskip("gmsh")
    sphere = icosphere(2)
    open_sphere = Mesh(sphere.vertices, np.asarray(sphere.faces)[1:], "open.stl")
    with pytest.raises(MeshDefectError, match=r"open.stl: .*the surface does not close \(3 boundary edges\)"):
        tetrahedralize(open_sphere)


def test_without_gmsh_the_message_names_the_extra(monkeypatch):
    monkeypatch.setitem(sys.modules, "gmsh", None)
    with pytest.raises(ImportError, match=r"pip install 'carpalspec\[solid\]'"):
        tetrahedralize(icosphere(2))


def test_real_bones(shared_meshes):
    pytest.importorskip("gmsh")
    with pytest.raises(MeshDefectError, match="pisiform.stl: .*non-manifold edges"):
        tetrahedralize(load_mesh(shared_meshes / "pisiform.stl"))
    bone = load_mesh(shared_meshes / "lunate.stl")
    solid = tetrahedralize(bone, edge_fraction=0.05)  # coarse, for the suite's time
    assert solid.volume == pytest.approx(enclosed_volume(bone), rel=1e-9)
    spec = solid_spectrum(tetrahedra=solid, k=10)
    assert spec.domain == "solid" and np.all(np.diff(spec.values) >= 0) and spec.values[0] > 0
