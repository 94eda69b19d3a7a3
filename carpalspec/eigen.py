"""The generalized eigensolver ``L phi = lambda M phi`` and the :class:`Spectrum` result.

Conventions: ``L`` positive semi-definite, ``values`` ascending and
non-trivial (``lambda_1 ... lambda_k``; the zero mode is kept apart in
``zero_value``), ``vectors[:, i]`` goes with ``values[i]``, vectors are
M-orthonormal (``Phi.T @ M @ Phi = I``), and each vector's sign makes its
M-weighted third moment positive (``sum_j m_j phi_j**3 > 0``, an intrinsic
rule, so the same shape in another pose or tessellation gets the same sign;
when that moment is ~0 the largest-magnitude entry is made positive).

Method: shift-invert Lanczos (ARPACK) on a unit-area copy of the problem
(``M / A``), so the shift ``-1`` sits below the spectrum whatever the units,
with a sparse Cholesky factor (cholespy) of ``L + M / A`` as the inverse
operator; SuperLU with a symmetric ordering is the fallback.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import scipy.linalg
import scipy.sparse as sp
import scipy.sparse.linalg as sla

from .errors import SolverError

# Shift in unit-area eigenvalue units (lambda * A, dimensionless). The
# spectrum is >= 0 and lambda_1 * A <= 8 pi on a genus-0 surface (Hersch), so
# -1 is safely below it and close to the wanted end, in any length unit.
UNIT_AREA_SHIFT = -1.0
# ARPACK's relative Ritz-residual tolerance. Eigenvalue errors are of the
# order of its square (Rayleigh quotient), ~1e-12 relative: far below FEM
# discretisation error and below every tolerance the tests use.
DEFAULT_TOL = 1e-6
# |lambda_0 * A| above this means the zero mode was not found (e.g. a shift or
# factorisation problem); a correct solve gives ~1e-12.
ZERO_MODE_ATOL = 1e-6
# Extra eigenpairs computed beyond the k + 1 wanted and then dropped. A
# single-vector Lanczos can miss copies of an exactly repeated eigenvalue at
# the end of the wanted range (an icosphere has 9-fold ones); a buffer past
# the end makes the wanted ones converge with all their copies.
BUFFER = 8
# Meshes up to this many vertices are solved densely (exact, and ARPACK is
# fragile when k is close to n): coarse proxies, test meshes.
DENSE_MAX = 400
# Relative gap below which two consecutive eigenvalues are reported as
# near-degenerate: their eigenvectors' order and mixing are then unstable.
DEGENERACY_RTOL = 1e-3


@dataclass(frozen=True, eq=False)
class Spectrum:
    """The first ``k`` non-trivial Laplace-Beltrami eigenpairs of a mesh.

    Attributes
    ----------
    values : (k,) float64, [length units]**-2
        ``lambda_1 <= ... <= lambda_k``.
    vectors : (n, k) float64 or None
        M-orthonormal eigenvectors (``None`` if not requested).
    zero_value : float
        The computed ``lambda_0`` (~0; its eigenvector is the constant ``1/sqrt(area)``).
    area : float, [length units]**2
    residuals : (k,) float64
        ``||L phi - lambda M phi|| / (lambda ||M phi||)`` per pair (dimensionless).
    orthonormality_error : float
        ``max |Phi^T M Phi - I|`` over the zero mode and the ``k`` vectors.
    near_degenerate : tuple of (int, int)
        Mode numbers ``(i, i + 1)`` (1-based, as ``lambda_i``) whose relative
        gap is below ``DEGENERACY_RTOL``.
    name, stiffness, mass : str
    tol : float
    """

    values: np.ndarray
    vectors: np.ndarray | None
    zero_value: float
    area: float
    residuals: np.ndarray
    orthonormality_error: float
    near_degenerate: tuple = field(default=())
    name: str = "mesh"
    stiffness: str = "cotan"
    mass: str = "full"
    tol: float = DEFAULT_TOL

    @property
    def k(self) -> int:
        return len(self.values)


def _factorize(K: sp.csc_matrix, backend: str):
    """A function solving ``K x = b`` for SPD ``K`` (b of shape (n,) or (n, r))."""
    if backend in ("auto", "cholespy"):
        try:
            from cholespy import CholeskySolverD, MatrixType
        except ImportError:
            if backend == "cholespy":
                raise
        else:
            K = K.tocsc()
            K.sort_indices()
            chol = CholeskySolverD(
                K.shape[0], K.indptr.astype(np.int32), K.indices.astype(np.int32),
                np.ascontiguousarray(K.data, dtype=np.float64), MatrixType.CSC,
            )

            def solve(b):
                b = np.ascontiguousarray(b, dtype=np.float64)
                x = np.empty_like(b)
                chol.solve(b, x)
                return x

            return solve
    if backend not in ("auto", "superlu"):
        raise ValueError(f"backend must be 'auto', 'cholespy' or 'superlu', got {backend!r}")
    lu = sla.splu(
        K.tocsc(), permc_spec="MMD_AT_PLUS_A", diag_pivot_thresh=0.0,
        options={"SymmetricMode": True},
    )
    return lu.solve


def _dense_eigh(L, M_unit, name):
    try:
        return scipy.linalg.eigh(L.toarray(), M_unit.toarray())
    except np.linalg.LinAlgError as exc:
        raise SolverError(f"{name}: the dense eigensolver failed ({exc})") from None


def _lanczos(L, M_unit, nev, tol, backend, name):
    n = L.shape[0]
    K = (L - UNIT_AREA_SHIFT * M_unit).tocsc()
    try:
        solve = _factorize(K, backend)
    except (RuntimeError, ValueError) as exc:
        raise SolverError(f"{name}: could not factorise L - sigma M ({exc})") from None
    op = sla.LinearOperator((n, n), matvec=solve, matmat=solve, dtype=np.float64)
    # A fixed start vector makes the result bit-for-bit repeatable.
    v0 = np.random.default_rng(0).standard_normal(n)
    try:
        return sla.eigsh(
            L, k=nev, M=M_unit, sigma=UNIT_AREA_SHIFT, which="LM", OPinv=op,
            tol=tol, v0=v0, maxiter=max(1000, 10 * n),
        )
    except sla.ArpackError as exc:
        raise SolverError(f"{name}: the eigensolver failed ({exc})") from None


def _sign_fix(vectors: np.ndarray, weights: np.ndarray) -> np.ndarray:
    """Deterministic, intrinsic signs (see module docstring); works in place."""
    # Unit-area scaling makes the moment dimensionless and O(1).
    area = weights.sum()
    unit = vectors * np.sqrt(area)
    moment = (weights / area) @ unit**3
    largest = unit[np.argmax(np.abs(unit), axis=0), np.arange(unit.shape[1])]
    # A moment below 1e-3 (it is O(1) for a generic shape) is too close to 0
    # to decide the sign robustly under a change of tessellation.
    sign = np.where(np.abs(moment) > 1e-3, np.sign(moment), np.sign(largest))
    sign[sign == 0] = 1.0
    vectors *= sign
    return vectors


def eigensolve(
    L: sp.spmatrix,
    M: sp.spmatrix,
    k: int = 30,
    *,
    area: float | None = None,
    tol: float = DEFAULT_TOL,
    vectors: bool = True,
    backend: str = "auto",
    name: str = "mesh",
    stiffness: str = "cotan",
    mass: str = "full",
) -> Spectrum:
    """Solve ``L phi = lambda M phi`` for the zero mode and ``k`` non-trivial pairs.

    Parameters
    ----------
    L : (n, n) sparse, positive semi-definite, one-dimensional null space
    M : (n, n) sparse, symmetric positive definite
    k : int
        Number of non-trivial pairs, ``1 <= k <= n - 2``.
    area : float, optional
        Surface area (``M.sum()`` if omitted); sets the scale of the shift.
    tol : float
        ARPACK tolerance (see ``DEFAULT_TOL``).
    vectors : bool
        Keep the eigenvectors in the result (residuals are computed either way).
    backend : {"auto", "cholespy", "superlu"}

    Raises
    ------
    SolverError
        ARPACK fails, the zero mode is missing or not constant, or the matrices
        are not positive definite after the shift.
    """
    n = L.shape[0]
    if not (isinstance(k, (int, np.integer)) and 1 <= k <= n - 2):
        raise ValueError(f"{name}: k must be an integer in [1, {n - 2}] for {n} vertices, got {k!r}")
    A = float(M.sum()) if area is None else float(area)
    L = sp.csc_matrix(L)
    M_unit = sp.csc_matrix(M) / A
    if n <= DENSE_MAX:
        theta, X = _dense_eigh(L, M_unit, name)
    else:
        theta, X = _lanczos(L, M_unit, min(k + 1 + BUFFER, n - 1), tol, backend, name)
    order = np.argsort(theta)[: k + 1]
    theta, X = theta[order], X[:, order]
    if not np.all(np.isfinite(theta)):
        raise SolverError(f"{name}: the eigensolver returned non-finite eigenvalues")
    if abs(theta[0]) > ZERO_MODE_ATOL or theta[1] <= ZERO_MODE_ATOL:
        raise SolverError(
            f"{name}: expected exactly one zero eigenvalue, got lambda*A = "
            f"{theta[0]:.3g}, {theta[1]:.3g} (disconnected or broken mesh?)"
        )
    # Back to the original scaling: M-orthonormal in M, eigenvalues in 1/length^2.
    X /= np.sqrt(A)
    values = theta / A
    zero = X[:, 0]
    if np.ptp(zero) > 1e-4 * np.abs(zero).max():
        # ARPACK's tol bounds the vector error by ~tol relative; 1e-4 = 100 tol.
        raise SolverError(f"{name}: the zero-eigenvalue eigenvector is not constant")
    weights = np.asarray(M.sum(axis=1)).ravel()
    Phi = _sign_fix(X[:, 1:], weights)
    LPhi = L @ Phi
    MPhi = M @ Phi
    residuals = np.linalg.norm(LPhi - MPhi * values[1:], axis=0) / (
        values[1:] * np.linalg.norm(MPhi, axis=0)
    )
    Xfull = np.column_stack([np.sign(zero.sum()) * zero, Phi])
    gram = Xfull.T @ (M @ Xfull)
    ortho = float(np.abs(gram - np.eye(k + 1)).max())
    lam = values[1:]
    gaps = np.diff(lam) / lam[1:]
    degenerate = tuple((int(i) + 1, int(i) + 2) for i in np.flatnonzero(gaps < DEGENERACY_RTOL))
    Phi.setflags(write=False)
    lam.setflags(write=False)
    return Spectrum(
        values=lam,
        vectors=Phi if vectors else None,
        zero_value=float(values[0]),
        area=A,
        residuals=residuals,
        orthonormality_error=ortho,
        near_degenerate=degenerate,
        name=name,
        stiffness=stiffness,
        mass=mass,
        tol=tol,
    )


def spectrum(
    mesh,
    k: int = 30,
    *,
    stiffness: str = "cotan",
    mass: str = "full",
    tol: float = DEFAULT_TOL,
    vectors: bool = True,
    backend: str = "auto",
) -> Spectrum:
    """Validate ``mesh`` and compute its first ``k`` non-trivial eigenpairs.

    Raises :class:`~carpalspec.errors.MeshDefectError` (naming the mesh and
    each defect) for a mesh whose spectrum is not well defined; see
    :func:`carpalspec.check_mesh` and :func:`carpalspec.repair`.
    """
    from .mesh import require_valid
    from .operators import laplace_beltrami

    require_valid(mesh)
    ops = laplace_beltrami(mesh.vertices, mesh.faces, stiffness=stiffness, mass=mass, name=mesh.name)
    return eigensolve(
        ops.stiffness, ops.mass, k, area=ops.area, tol=tol, vectors=vectors,
        backend=backend, name=mesh.name, stiffness=stiffness, mass=mass,
    )
