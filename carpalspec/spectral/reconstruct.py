"""Projection onto the Laplace-Beltrami eigenbasis, reconstruction, and NMSE curves (paper figs. 2, 3).

Counting convention: "the first k eigenfunctions" include the constant zero
mode, so k = 1 reconstructs every vertex as the surface's centroid and, on a
sphere, k = 4 (zero mode plus the three l = 1 modes, which are the
coordinate functions) reconstructs the sphere. Under a Dirichlet condition
(``boundary="dirichlet"``, open surfaces) there is no zero mode: the first k
are the k lowest Dirichlet modes, which vanish on the boundary, so the
boundary itself is never rebuilt.

NMSE definition (the paper does not give one):

    NMSE(k) = ||X - X_k||_M^2 / ||X - Xbar||_M^2,   ||Y||_M^2 = trace(Y^T M Y),

the M-weighted (area-weighted) squared error of the reconstructed vertex
positions ``X_k``, over the M-weighted squared distance of the surface to its
centroid ``Xbar`` (which is ``X_1`` under the natural condition, so NMSE(1) = 1).
It is non-increasing in k (the projection is M-orthogonal), and invariant to
rotation, translation and scale.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp

from .._repr import summarised
from ..mesh import Mesh, as_mesh
from .eigen import DEFAULT_TOL, Spectrum
from .surface import mesh_spectrum


@summarised
@dataclass(frozen=True, eq=False)
class EigenBasis:
    """The eigenbasis of one mesh, computed once, for projections at many k.

    Parameters
    ----------
    mesh : Mesh
    spectrum : Spectrum
        The non-trivial pairs with vectors (``K - 1``; ``K`` under a Dirichlet condition).
    basis : (n, K) float64
        The constant zero mode ``1/sqrt(A)`` followed by the ``K - 1`` eigenvectors
        (a Dirichlet basis: its ``K`` eigenvectors).
    mass : (n, n) sparse
        The mass matrix of the M inner product.
    """

    mesh: Mesh
    spectrum: Spectrum
    basis: np.ndarray
    mass: sp.spmatrix

    @property
    def K(self) -> int:
        """Number of eigenfunctions available, the zero mode included (if there is one)."""
        return self.basis.shape[1]

    @property
    def n_modes(self) -> int:
        """Non-trivial modes available: eigenfunction ``i`` is ``spectrum.vectors[:, i - 1]``, i <= n_modes."""
        return self.spectrum.k

    def coefficients(self, field: np.ndarray) -> np.ndarray:
        """M-inner products ``Phi^T M f`` of a per-vertex field ``(n,)`` or ``(n, d)``: ``(K, ...)``."""
        field = np.asarray(field, dtype=np.float64)
        if field.shape[0] != self.basis.shape[0]:
            raise ValueError(f"field has {field.shape[0]} rows, the mesh {self.basis.shape[0]} vertices")
        return self.basis.T @ (self.mass @ field)

    def reconstruct(self, field: np.ndarray, k: int) -> np.ndarray:
        """The field projected onto the first ``k`` eigenfunctions (zero mode included)."""
        self._check_k(k)
        return self.basis[:, :k] @ self.coefficients(field)[:k]

    def reconstruct_mesh(self, k: int) -> Mesh:
        """The surface rebuilt from the first ``k`` eigenfunctions (same triangles)."""
        return Mesh(self.reconstruct(self.mesh.vertices, k), self.mesh.faces, f"{self.mesh.name} (k={k})")

    def reconstruction_error(self, k_max: int | None = None) -> np.ndarray:
        """NMSE(k) for k = 1 .. k_max (default all K); see the module docstring."""
        k_max = self.K if k_max is None else k_max
        self._check_k(k_max)
        X = self.mesh.vertices
        c = self.coefficients(X)  # (K, 3)
        weights = np.asarray(self.mass.sum(axis=1)).ravel()
        centred = X - weights @ X / weights.sum()  # the M-weighted centroid: X_1 when there is a zero mode
        total = np.einsum("ij,ij->", centred, self.mass @ centred)
        errors = np.empty(k_max)
        for k in range(1, k_max + 1):
            # Direct evaluation, not the Parseval shortcut, so that the
            # curve shows the actual reconstruction error.
            residual = X - self.basis[:, :k] @ c[:k]
            errors[k - 1] = np.einsum("ij,ij->", residual, self.mass @ residual) / total
        return errors

    def write_vtp(self, path, *, k: int | None = None):
        """Write the mesh, or its reconstruction from ``k`` eigenfunctions, with the eigenfunctions
        as point arrays for ParaView / 3D Slicer (see :mod:`carpalspec.spectral.export`)."""
        from .export import write_vtp

        points = None if k is None else self.reconstruct_mesh(k).vertices
        return write_vtp(path, self.mesh, self.spectrum, points)

    def _check_k(self, k):
        if not (isinstance(k, (int, np.integer)) and 1 <= k <= self.K):
            raise ValueError(f"k must be an integer in [1, {self.K}], got {k!r}")


def eigenbasis(
    mesh,
    K: int = 100,
    *,
    stiffness: str = "cotan",
    mass: str = "full",
    tol: float = DEFAULT_TOL,
    backend: str = "auto",
    boundary: str = "neumann",
    anisotropy=None,
) -> EigenBasis:
    """Validate a mesh and compute its first ``K`` eigenfunctions, by the path :func:`carpalspec.spectrum` takes.

    Parameters
    ----------
    mesh : Mesh, pyvista.PolyData or (V, F)
        Anything :func:`carpalspec.mesh.as_mesh` takes.
    K : int
        Eigenfunctions in the basis: the zero mode and ``K - 1`` more (under
        ``boundary="dirichlet"`` the ``K`` lowest Dirichlet modes).
    stiffness : {"cotan", "intrinsic_delaunay", "anisotropic"}
        The cotangent Laplacian of the mesh, or of its intrinsic Delaunay triangulation (no
        negative weights; for meshes with slivers), or the anisotropic operator (see
        :func:`carpalspec.spectrum`).
    mass : {"full", "voronoi", "barycentric"}
        The consistent linear-FEM mass matrix (the paper's eq. 8), or a lumped one.
    tol : float
        Convergence tolerance: the relative residual of each pair, in [1e-14, 0.01].
    backend : {"auto", "cholmod", "cholespy", "superlu"}
        The sparse Cholesky factorisation; ``"auto"``: the first installed.
    boundary : {"neumann", "dirichlet"}
        ``"neumann"``, the natural condition of the paper's eq. 1 (the only one on a closed
        surface), or ``"dirichlet"``: ``phi = 0`` on the boundary vertices of an open surface.
    anisotropy : Anisotropy, optional
        The anisotropic operator's settings (``stiffness="anisotropic"``).

    Returns
    -------
    EigenBasis
        ``basis`` (n, K); ``reconstruct(k)``, ``reconstruction_error()`` and ``write_vtp``.

    Raises
    ------
    MeshDefectError
        For a mesh whose spectrum is not well defined.
    """
    if not (isinstance(K, (int, np.integer)) and K >= 2):
        raise ValueError(f"K must be an integer >= 2 (the zero mode and at least one more), got {K!r}")
    mesh = as_mesh(mesh)
    dirichlet = boundary == "dirichlet"
    spec, ops = mesh_spectrum(
        mesh,
        K if dirichlet else K - 1,
        stiffness=stiffness,
        mass=mass,
        tol=tol,
        backend=backend,
        boundary=boundary,
        anisotropy=anisotropy,
    )
    basis = spec.vectors.copy()
    if not dirichlet:
        basis = np.hstack([np.full((mesh.n_vertices, 1), 1.0 / np.sqrt(spec.area)), basis])
    basis.setflags(write=False)
    return EigenBasis(mesh, spec, basis, ops.mass)


def fewest_eigenfunctions(curve: np.ndarray, level: float = 0.01) -> int | None:
    """The smallest k with NMSE(k) below ``level``.

    Parameters
    ----------
    curve : (K,) float array
        NMSE(k) for k = 1..K.
    level : float

    Returns
    -------
    int or None
        None if never.
    """
    below = np.flatnonzero(np.asarray(curve) < level)
    return int(below[0]) + 1 if below.size else None
