"""The spectrum of a surface mesh: validate, build the operators, solve (:func:`spectrum`).

The solid's counterpart is :func:`carpalspec.spectral.solid_spectrum` (:mod:`~.solid`); both solve
with :func:`~carpalspec.spectral.eigensolve` (:mod:`~.eigen`).
"""

from __future__ import annotations

import dataclasses
import logging
import time
from typing import TYPE_CHECKING

from .eigen import BOUNDARY_CONDITIONS, DEFAULT_TOL, Spectrum, eigensolve

if TYPE_CHECKING:
    from .anisotropy import Anisotropy

log = logging.getLogger(__name__)


def spectrum(
    mesh,
    k: int = 30,
    *,
    stiffness: str = "cotan",
    mass: str = "full",
    tol: float = DEFAULT_TOL,
    vectors: bool = True,
    backend: str = "auto",
    boundary: str = "neumann",
    threads: int | None = 1,
    anisotropy: Anisotropy | None = None,
    curvature=None,
) -> Spectrum:
    """Validate a mesh and compute its first ``k`` non-trivial Laplace-Beltrami eigenpairs.

    Parameters
    ----------
    mesh : Mesh, pyvista.PolyData or (V, F)
        A :class:`~carpalspec.Mesh`, a ``pyvista.PolyData``, anything with ``.vertices`` and
        ``.faces`` (e.g. a ``trimesh.Trimesh``) or a ``(V, F)`` pair of an (n, 3) float array and
        an (m, 3) integer array (see :func:`carpalspec.mesh.as_mesh`).
    k : int
        Non-trivial pairs, ``1 <= k <= n - 2``.
    stiffness : {"cotan", "intrinsic_delaunay", "anisotropic"}
        The cotangent Laplacian of the mesh, or of its intrinsic Delaunay triangulation (no
        negative weights; for meshes with slivers), or the anisotropic operator ``anisotropy``
        defines (diffusion slowed by curvature; :mod:`carpalspec.spectral.anisotropy`).
    mass : {"full", "voronoi", "barycentric"}
        The consistent linear-FEM mass matrix (the paper's eq. 8), or a lumped one.
    tol : float
        Convergence tolerance: the relative residual of each pair, in [1e-14, 0.01].
    backend : {"auto", "cholmod", "cholespy", "superlu"}
        The sparse Cholesky factorisation; ``"auto"``: the first installed.
    boundary : {"neumann", "dirichlet"}
        ``"neumann"``, the natural condition of the paper's eq. 1 (the only one on a closed
        surface), or ``"dirichlet"``: ``phi = 0`` on the boundary vertices of an open surface.
    vectors : bool
        Keep the eigenvectors (False saves their memory; the GPS needs only the values).
    threads : int or None
        BLAS threads of the solve (1; None: as the caller set the BLAS); see :func:`eigensolve`.
    anisotropy : Anisotropy, optional
        The anisotropic operator's settings (``stiffness="anisotropic"``; default ``Anisotropy()``).
    curvature : (PD1, PD2, PV1, PV2), optional
        Per-vertex principal directions and curvatures in place of the estimator (see
        :func:`carpalspec.spectral.laplace_beltrami`).

    Returns
    -------
    Spectrum
        ``values`` (k,) ascending, ``vectors`` (n, k) M-orthonormal with an intrinsic sign.

    Raises
    ------
    MeshDefectError
        Naming the mesh and each defect, for a mesh whose spectrum is not well defined; see
        :func:`carpalspec.check_mesh` and :func:`carpalspec.repair`.
    ValueError
        For ``boundary="dirichlet"`` on a closed surface, which has no boundary.
    SolverError
        When the eigensolver cannot deliver pairs it can vouch for.
    """
    return mesh_spectrum(
        mesh,
        k,
        stiffness=stiffness,
        mass=mass,
        tol=tol,
        vectors=vectors,
        backend=backend,
        boundary=boundary,
        threads=threads,
        anisotropy=anisotropy,
        curvature=curvature,
    )[0]


def mesh_spectrum(
    mesh,
    k: int,
    *,
    stiffness: str = "cotan",
    mass: str = "full",
    tol: float = DEFAULT_TOL,
    vectors: bool = True,
    backend: str = "auto",
    boundary: str = "neumann",
    threads: int | None = 1,
    anisotropy: Anisotropy | None = None,
    curvature=None,
):
    """The one validate, operators, solve path (see :func:`spectrum`), with the operators it built.

    Parameters
    ----------
    mesh : Mesh, pyvista.PolyData or (V, F)
    k : int
        Non-trivial pairs.
    stiffness, mass, tol, vectors, backend, boundary, threads, anisotropy, curvature
        As in :func:`spectrum`.

    Returns
    -------
    spectrum : Spectrum
    operators : Operators
    """
    from ..mesh import as_mesh, boundary_vertices, valid_edges
    from .operators import laplace_beltrami

    if boundary not in BOUNDARY_CONDITIONS:
        raise ValueError(f"boundary must be one of {BOUNDARY_CONDITIONS}, got {boundary!r}")
    mesh = as_mesh(mesh)
    report, edges = valid_edges(mesh)
    dirichlet = None
    if boundary == "dirichlet":
        dirichlet = boundary_vertices(mesh.faces)
        if not len(dirichlet):
            raise ValueError(f"{mesh.name}: a Dirichlet condition needs an open surface; this one is closed")
    start = time.perf_counter()
    ops = laplace_beltrami(
        mesh.vertices,
        mesh.faces,
        stiffness=stiffness,
        mass=mass,
        name=mesh.name,
        area=report.area,
        edges=edges,
        anisotropy=anisotropy,
        curvature=curvature,
    )
    spec = eigensolve(
        ops.stiffness,
        ops.mass,
        k,
        area=ops.area,
        tol=tol,
        vectors=vectors,
        backend=backend,
        name=mesh.name,
        stiffness_label=stiffness,
        mass_label=mass,
        dirichlet=dirichlet,
        threads=threads,
    )
    if ops.anisotropy is not None:
        spec = dataclasses.replace(spec, anisotropy=ops.anisotropy)
    log.info(
        "%s: %d eigenpairs in %.2f s (%s)%s",
        mesh.name,
        k,
        time.perf_counter() - start,
        spec.backend,
        f"; {spec.solver_note}" if spec.solver_note else "",
    )
    return spec, ops
