"""The spectrum of the solid bone: linear tetrahedral FEM, Neumann on the bone's surface.

Hat functions ``phi_i`` on the cells ``c`` (volume ``|c|``, constant gradients):

    K_ij = sum_c |c| <grad phi_i, grad phi_j>        M_ij = sum_c |c| (1 + delta_ij) / 20

(stiffness and consistent mass), solved by the surface's eigensolver with ``V^(2/3)`` in place of
the area as the scale of its shift. ``lambda V^(2/3)`` is scale-invariant; the volume signature
is ``1 / sqrt(lambda_i V^(2/3))`` (:func:`carpalspec.spectral.gps_signature` of a solid spectrum).
The unit ball's eigenvalues are the squares of the roots of the spherical Bessel functions'
derivatives ``j_l'`` (4.333 three times, 11.17 five times, ...): the tests check convergence to them.
"""

from __future__ import annotations

import dataclasses
import logging
import time

import numpy as np
import scipy.sparse as sp

from ..mesh.tetrahedra import EDGE_FRACTION, TetMesh, boundary_faces, check_tetrahedra, tetrahedralize
from .eigen import DEFAULT_TOL, Spectrum, eigensolve

log = logging.getLogger(__name__)

# The consistent mass of a linear tetrahedron: |c| / 20 off the diagonal, |c| / 10 on it.
_LOCAL_MASS = (np.ones((4, 4)) + np.eye(4)) / 20.0


def tetrahedral_operators(points: np.ndarray, tetrahedra: np.ndarray):
    """Stiffness and consistent mass of linear tetrahedral FEM (see the module).

    Parameters
    ----------
    points : (n, 3) float64
    tetrahedra : (m, 4) int, positively oriented (:func:`carpalspec.mesh.check_tetrahedra`)

    Returns
    -------
    stiffness, mass : (n, n) scipy.sparse.csc_matrix
        Symmetric; the stiffness positive semi-definite with the constants as its null space.
    volume : float
    """
    P = np.asarray(points, dtype=np.float64)
    T = np.asarray(tetrahedra, dtype=np.int64)
    x0 = P[T[:, 0]]
    e1, e2, e3 = (P[T[:, j]] - x0 for j in (1, 2, 3))
    det = np.einsum("ij,ij->i", e1, np.cross(e2, e3))  # 6 |c|
    # Gradients of the barycentric coordinates: the rows of the inverse of [e1 e2 e3]^T.
    g = np.empty((len(T), 4, 3))
    g[:, 1] = np.cross(e2, e3) / det[:, None]
    g[:, 2] = np.cross(e3, e1) / det[:, None]
    g[:, 3] = np.cross(e1, e2) / det[:, None]
    g[:, 0] = -(g[:, 1] + g[:, 2] + g[:, 3])
    volume = det / 6.0
    local_k = np.einsum("c,cad,cbd->cab", volume, g, g)
    local_m = volume[:, None, None] * _LOCAL_MASS
    rows = np.repeat(T, 4, axis=1).ravel()
    cols = np.tile(T, (1, 4)).ravel()
    n = len(P)
    K = sp.csc_matrix((local_k.ravel(), (rows, cols)), shape=(n, n))
    M = sp.csc_matrix((local_m.ravel(), (rows, cols)), shape=(n, n))
    # Exactly symmetric: the duplicate entries of (i, j) and (j, i) are summed in different orders.
    return (K + K.T) * 0.5, (M + M.T) * 0.5, float(volume.sum())


def as_tetmesh(source, name: str | None = None) -> TetMesh:
    """A checked :class:`~carpalspec.mesh.TetMesh` from a TetMesh, a ``pyvista.UnstructuredGrid``
    of tetrahedra or a ``(points, tetrahedra)`` pair.

    Parameters
    ----------
    source : TetMesh, pyvista.UnstructuredGrid or (points, tetrahedra)
    name : str, optional

    Returns
    -------
    TetMesh
    """
    if isinstance(source, TetMesh):
        return source if name is None else dataclasses.replace(source, name=name)
    if hasattr(source, "cells_dict") and hasattr(source, "points"):  # a pyvista.UnstructuredGrid
        import pyvista as pv

        cells = source.cells_dict
        others = sorted(int(kind) for kind in cells if kind != pv.CellType.TETRA)
        if others or pv.CellType.TETRA not in cells:
            raise TypeError(f"{name or 'grid'}: the grid must hold tetrahedra only (VTK cell types {others} found)")
        return check_tetrahedra(source.points, cells[pv.CellType.TETRA], name or "grid")
    if isinstance(source, (tuple, list)) and len(source) == 2:
        return check_tetrahedra(source[0], source[1], name or "tetrahedra")
    raise TypeError(
        "tetrahedra must be a TetMesh, a pyvista.UnstructuredGrid of tetrahedra or a (points, tetrahedra) "
        f"pair, not a {type(source).__name__}"
    )


def solid_spectrum(
    mesh=None,
    k: int = 30,
    *,
    tetrahedra=None,
    edge_fraction: float = EDGE_FRACTION,
    tol: float = DEFAULT_TOL,
    vectors: bool = True,
    backend: str = "auto",
    threads: int | None = 1,
) -> Spectrum:
    """The first ``k`` non-trivial Neumann eigenpairs of the solid that a closed surface bounds.

    Parameters
    ----------
    mesh : Mesh, pyvista.PolyData or (V, F), optional
        A closed surface, tetrahedralised by :func:`carpalspec.mesh.tetrahedralize` (gmsh, the
        ``solid`` extra); not needed when ``tetrahedra`` is given.
    k : int
        Non-trivial pairs, ``1 <= k <= n - 2`` for ``n`` points.
    tetrahedra : TetMesh, pyvista.UnstructuredGrid or (points, tetrahedra), optional
        Your own cells (checked and repaired by :func:`carpalspec.mesh.check_tetrahedra`), e.g.
        :func:`carpalspec.volumes.label_tetrahedra` of a label volume.
    edge_fraction : float
        The tetrahedralisation's largest edge inside, as a fraction of the surface's bounding-box
        diagonal (see :func:`carpalspec.mesh.tetrahedralize`).
    tol, vectors, backend, threads
        As in :func:`carpalspec.spectrum`.

    Returns
    -------
    Spectrum
        ``stiffness="tetrahedral"``, ``volume`` the solid's, ``area`` its surface's, ``vectors``
        (n, k) on ``points`` (M-orthonormal over the solid), ``tetrahedra`` the cells.

    Raises
    ------
    MeshDefectError
        For a surface that bounds no solid, or cells that :func:`~carpalspec.mesh.check_tetrahedra` refuses.
    SolverError
        When the eigensolver cannot deliver pairs it can vouch for.
    """
    from ..mesh import as_mesh, face_areas

    if tetrahedra is not None:
        solid = as_tetmesh(tetrahedra, None if mesh is None else as_mesh(mesh).name)
    elif mesh is not None:
        solid = tetrahedralize(mesh, edge_fraction=edge_fraction)
    else:
        raise TypeError("solid_spectrum needs a closed surface (mesh) or tetrahedra")
    start = time.perf_counter()
    K, M, volume = tetrahedral_operators(solid.points, solid.tetrahedra)
    spec = eigensolve(
        K,
        M,
        k,
        area=volume ** (2.0 / 3.0),  # the shift's scale: lambda V^(2/3) is dimensionless
        tol=tol,
        vectors=vectors,
        backend=backend,
        name=solid.name,
        stiffness_label="tetrahedral",
        mass_label="full",
        threads=threads,
    )
    log.info("%s: %d solid eigenpairs in %.2f s (%s)", solid.name, k, time.perf_counter() - start, spec.backend)
    return dataclasses.replace(
        spec,
        area=float(face_areas(solid.points, boundary_faces(solid.tetrahedra)).sum()),
        volume=volume,
        points=solid.points,
        tetrahedra=solid.tetrahedra,
        solver_note="; ".join(filter(None, [*solid.notes, spec.solver_note])) or None,
    )
