"""The generalized eigensolver ``L phi = lambda M phi`` and the :class:`Spectrum` result.

Conventions: ``L`` positive semi-definite, ``values`` ascending and
non-trivial (``lambda_1 ... lambda_k``; the zero mode is kept apart in
``zero_value``; a Dirichlet condition has none), ``vectors[:, i]`` goes with ``values[i]``, vectors are
M-orthonormal (``Phi.T @ M @ Phi = I``), and each vector's sign makes its
M-weighted third moment positive (``sum_j m_j phi_j**3 > 0``, an intrinsic
rule, so the same shape in another pose or tessellation gets the same sign;
when that moment is ~0 the largest-magnitude entry is made positive).

Method: shift-invert block Lanczos with thick restarts (``lanczos_pairs``, :mod:`._lanczos`)
on a unit-area copy of the problem (``M / A``), so the shift ``-1`` sits
below the spectrum whatever the length unit, with a sparse Cholesky factor
of ``L + M / A`` as the inverse operator (:mod:`._factor`): CHOLMOD through sksparse-minimal
(Linux x86-64 wheels), else cholespy (the other platforms), else SuperLU with
a symmetric ordering. Meshes of at most ``DENSE_MAX`` vertices are solved
densely.
"""

from __future__ import annotations

import contextlib
import functools
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, NamedTuple

import numpy as np
import scipy.linalg
import scipy.linalg.blas
import scipy.sparse as sp

from .._repr import summarised
from ..errors import SolverError
from ._factor import BACKENDS, FACTOR_GUARD, _factorize, _norm1, _solve_backward_error
from ._lanczos import _blas_controller, _crossprod, _tall_times, lanczos_pairs

if TYPE_CHECKING:
    from .anisotropy import Anisotropy

# Shift in unit-area eigenvalue units (lambda * A, dimensionless). The
# spectrum is >= 0 and lambda_1 * A <= 8 pi on a genus-0 surface (Hersch), so
# -1 is safely below it and close to the wanted end, in any length unit.
UNIT_AREA_SHIFT = -1.0


# Largest explicit residual of the shift-inverted problem, ||(L - sigma M)^-1 (L phi - lambda M phi)||_M
# for ||phi||_M = 1, accepted in a result, as a multiple of tol: ARPACK's criterion (which the
# iteration applies to its own recurrences) bounds it by tol for each pair. Recomputed from the
# returned vectors it was 0.07-0.36 tol per pair on spheres, phantoms, needle and marching-cubes
# meshes of 640-45k vertices; it catches pairs that are not eigenpairs whatever the cotangent
# weights. The guard applies it to the root mean square of PROBES random combinations.
PAIR_GUARD = 10.0


# Random combinations of the pairs that the guard solves for (CHOLMOD's solve takes four
# right-hand sides at a time). Their root mean square measured 0.02-0.43 tol (same meshes).
PROBES = 4


# Its rounding floor grows with the mesh's conditioning: up to 5e-8 measured on a needle mesh
# (stiffness entries 1e8), ~1e-12 on well-shaped ones. Below tol = PAIR_FLOOR the guard checks
# against the floor: it refuses pairs that are not eigenpairs, it cannot certify a tol finer
# than the arithmetic allows.
PAIR_FLOOR = 1e-6


# Relative Ritz-residual tolerance of the iteration (ARPACK's criterion,
# ||T y - mu y|| <= tol mu). Eigenvalues, as Rayleigh quotients, are then
# accurate to ~1e-11 relative (measured on bones of 2k-62k vertices): far
# below the FEM discretisation error and every tolerance the tests use.
DEFAULT_TOL = 1e-6


# Range of tol accepted: below MIN_TOL the Ritz residuals cannot get under tol * mu in
# double precision (the iteration would run to its bound); above MAX_TOL the Ritz vectors
# are too rough to be called eigenvectors.
MIN_TOL, MAX_TOL = 1e-14, 1e-2


# |lambda_0 * A| above this means the zero mode was not found (e.g. a shift or
# factorisation problem); a correct solve gives ~1e-12.
ZERO_MODE_ATOL = 1e-6


BOUNDARY_CONDITIONS = ("neumann", "dirichlet")


# Meshes up to this many vertices are solved densely (exact, and the Lanczos
# basis needs n well above k): coarse proxies, test meshes.
DENSE_MAX = 400


# Relative gap below which two consecutive eigenvalues are reported as
# near-degenerate: their eigenvectors' order and mixing are then unstable.
DEGENERACY_RTOL = 1e-3


@summarised
@dataclass(frozen=True, eq=False)
class Spectrum:
    """The first ``k`` non-trivial Laplace-Beltrami eigenpairs of a mesh.

    Parameters
    ----------
    values : (k,) float64, [length units]**-2
        ``lambda_1 <= ... <= lambda_k``.
    vectors : (n, k) float64 or None
        M-orthonormal eigenvectors (``None`` if not requested).
    zero_value : float or None
        The computed ``lambda_0`` (~0; its eigenvector is the constant
        ``1/sqrt(area)``); None under a Dirichlet condition, which has no zero mode.
    area : float, [length units]**2
    residuals : (k,) float64
        ``||L phi - lambda M phi|| / (lambda ||M phi||)`` per pair (dimensionless).
        A diagnostic: on meshes with sliver triangles it is dominated by the
        highest frequencies of the pencil and says little about the pair.
    backward_errors : (k,) float64
        ``||L phi - lambda M phi|| / ((||L||_1 + lambda ||M||_1) ||phi||)``: the
        normwise backward error (LAPACK's measure) that the result is checked on.
    orthonormality_error : float
        ``max |Phi^T M Phi - I|`` over the zero mode and the ``k`` vectors.
    near_degenerate : tuple of (int, int)
        Mode numbers ``(i, i + 1)`` (1-based, as ``lambda_i``) whose relative
        gap is below ``DEGENERACY_RTOL``.
    name, stiffness, mass : str
    boundary : str
        ``"neumann"`` (natural; the only condition on a closed surface) or
        ``"dirichlet"`` (``phi = 0`` on the fixed vertices, see :func:`eigensolve`).
    tol : float
    backend : str
        The factorisation that solved: ``"cholmod"``, ``"cholespy"``, ``"superlu"`` or
        ``"dense"`` (meshes of at most ``DENSE_MAX`` vertices).
    solver_note : str or None
        What was done besides one plain solve (a fallback factorisation, a retry at a
        tighter tolerance, and why), else None.
    anisotropy : Anisotropy or None
        The anisotropic operator's settings (``stiffness == "anisotropic"``), else None.
    volume : float or None, [length units]**3
        Of a solid's spectrum (``stiffness == "tetrahedral"``, :func:`~carpalspec.spectral.solid_spectrum`),
        whose ``area`` is then its bounding surface's; None for a surface's.
    points, tetrahedra : (n, 3) float64 and (m, 4) int64, or None
        Where a solid's vectors live (a surface's live on its mesh's vertices).
    """

    values: np.ndarray
    vectors: np.ndarray | None
    zero_value: float | None
    area: float
    residuals: np.ndarray
    backward_errors: np.ndarray
    orthonormality_error: float
    near_degenerate: tuple = field(default=())
    name: str = "mesh"
    stiffness: str = "cotan"
    mass: str = "full"
    boundary: str = "neumann"
    tol: float = DEFAULT_TOL
    backend: str = "dense"
    solver_note: str | None = None
    anisotropy: Anisotropy | None = None
    volume: float | None = None
    points: np.ndarray | None = None
    tetrahedra: np.ndarray | None = None

    @property
    def k(self) -> int:
        return len(self.values)

    @property
    def domain(self) -> str:
        """``"solid"`` (tetrahedra) or ``"surface"``."""
        return "surface" if self.volume is None else "solid"

    @property
    def measure(self) -> float:
        """The domain's size: the volume of a solid, the area of a surface (``phi_0^2 = 1 / measure``)."""
        return self.area if self.volume is None else self.volume

    @property
    def operator(self) -> str:
        """``"isotropic"``, or the anisotropic operator's :attr:`~carpalspec.spectral.Anisotropy.label`."""
        return "isotropic" if self.anisotropy is None else self.anisotropy.label

    def write_vtp(self, path, mesh, *, signatures: dict | None = None):
        """Write ``mesh`` with these eigenfunctions (and per-vertex ``signatures``) for ParaView / 3D Slicer
        (see :mod:`carpalspec.spectral.export`; a solid's: :func:`~carpalspec.spectral.write_vtu`)."""
        from .export import write_vtp

        return write_vtp(path, mesh, self, signatures=signatures)


def _dense_eigh(L, M_unit, name):
    try:
        return scipy.linalg.eigh(L.toarray(), M_unit.toarray())
    except np.linalg.LinAlgError as exc:
        raise SolverError(f"{name}: the dense eigensolver failed ({exc})") from None


def _signs(vectors: np.ndarray, weights: np.ndarray) -> np.ndarray:
    """Deterministic, intrinsic signs (see module docstring), one per column."""
    # Unit-area scaling makes the moment dimensionless and O(1).
    area = weights.sum()
    unit = vectors * np.sqrt(area)
    moment = np.einsum("i,ij->j", weights / area, unit * unit * unit)
    largest = unit[np.argmax(np.abs(unit), axis=0), np.arange(unit.shape[1])]
    # A moment below 1e-3 (it is O(1) for a generic shape) is too close to 0
    # to decide the sign robustly under a change of tessellation.
    sign = np.where(np.abs(moment) > 1e-3, np.sign(moment), np.sign(largest))
    sign[sign == 0] = 1.0
    return sign


class _Attempt(NamedTuple):
    """One solve's pairs (None where it was refused before any: see :meth:`refused`)."""

    theta: np.ndarray | None  # lambda * A, ascending
    X: np.ndarray | None  # M_unit-orthonormal vectors
    MX: np.ndarray | None
    residuals: np.ndarray | None  # relative residuals, zero mode included (0/0 there)
    backward: np.ndarray | None  # normwise backward errors, zero mode included
    backend: str  # which factorisation solved ("dense" below DENSE_MAX)
    failure: str | None  # why the pairs were refused, or None
    note: str | None  # what was done besides the plain solve (a fallback), or None

    @classmethod
    def refused(cls, backend: str, failure: str, note: str | None) -> _Attempt:
        return cls(None, None, None, None, None, backend, failure, note)


def _solve_checked(L, M_unit, nwant: int, *, tol: float, backend: str, name: str) -> _Attempt:
    """One solve with both guards: the factor must solve ``K x = b``, the pairs must be eigenpairs."""
    n = L.shape[0]
    note = None
    K = (L - UNIT_AREA_SHIFT * M_unit).tocsc()
    if n <= DENSE_MAX:
        X, used = np.ascontiguousarray(_dense_eigh(L, M_unit, name)[1][:, :nwant]), "dense"
        LX = L @ X
        solve = functools.partial(scipy.linalg.cho_solve, scipy.linalg.cho_factor(K.toarray()))
    else:
        solve, used = _factorize(K, backend, name)
        error = _solve_backward_error(K, solve)
        if not error <= FACTOR_GUARD:
            if used == "superlu":
                return _Attempt.refused(
                    used,
                    f"the {used} factorisation does not solve (L - sigma M) x = b "
                    f"(backward error {error:.2g} > {FACTOR_GUARD:g})",
                    None,
                )
            note = f"the {used} factor failed its check (backward error {error:.2g}); solved with superlu"
            solve, used = _factorize(K, "superlu", name)
        X, LX = lanczos_pairs(L, M_unit, nwant, solve, tol=tol, name=name)
    MX = M_unit @ X
    theta = np.einsum("ij,ij->j", X, LX)  # Rayleigh quotients (lambda * A): X is M_unit-orthonormal
    order = np.argsort(theta)
    if np.any(order != np.arange(len(order))):  # the Ritz order almost always holds: skip three n-by-k copies
        theta, X, LX, MX = theta[order], X[:, order], LX[:, order], MX[:, order]
    if not np.all(np.isfinite(theta)):
        return _Attempt.refused(used, "the eigensolver returned non-finite eigenvalues", note)
    R = LX - MX * theta
    r = np.linalg.norm(R, axis=0)
    with np.errstate(divide="ignore", invalid="ignore"):  # the zero mode's relative residual is 0/0
        residuals = r / (np.abs(theta) * np.linalg.norm(MX, axis=0))
    backward = r / ((_norm1(L) + np.abs(theta) * _norm1(M_unit)) * np.linalg.norm(X, axis=0))
    # The guard: the explicit residual of the shift-inverted problem, ||K^-1 r||_M with
    # ||x||_M = 1, which ARPACK's criterion bounds by tol (K^-1 r = -(theta - sigma)(T x - mu x)).
    # K^-1 damps the pencil's highest frequencies, so slivers' huge cotangent weights do not
    # inflate it as they inflate ||r|| / (lambda ||M x||) and even ||r||_{M^-1} / lambda (the
    # rounding noise of the basis along a needle's own mode, times its 1e8 weights: 1e-4).
    # Formed as x - (theta - sigma) K^-1 M x: L x would carry that noise too. Measured on
    # PROBES random combinations of the pairs (one 4-column solve instead of k + 1 columns):
    # their mean square estimates the sum of the pairs' squares, so one pair that is not an
    # eigenpair shows unless all its PROBES weights are ~0 (a probability far below 1e-6).
    W = np.random.default_rng(2).standard_normal((X.shape[1], PROBES))
    S = _tall_times(X, W) - solve(_tall_times(MX, W * (theta - UNIT_AREA_SHIFT)[:, None]))
    inverted = float(np.sqrt(np.maximum(np.einsum("ij,ij->", S, M_unit @ S), 0.0) / PROBES))
    limit = PAIR_GUARD * max(tol, PAIR_FLOOR)
    failure = None
    if not inverted <= limit:
        failure = (
            f"the eigensolver's pairs do not satisfy L phi = lambda M phi (shift-inverted residual "
            f"{inverted:.3g} > {limit:.3g}, backward error {backward.max():.3g})"
        )
    return _Attempt(theta, X, MX, residuals, backward, used, failure, note)


def _solve(L, M_unit, pairs: int, tol: float, backend: str, name: str) -> _Attempt:
    """The checked solve, and one retry at a tolerance 100x tighter before refusing: a pair that is not
    an eigenpair at ``tol`` is a sign of an iteration stopped too early, not of the mesh."""
    attempt = _solve_checked(L, M_unit, pairs, tol=tol, backend=backend, name=name)
    if attempt.failure and L.shape[0] > DENSE_MAX:
        tighter = max(tol * 1e-2, MIN_TOL)
        retry = _solve_checked(L, M_unit, pairs, tol=tighter, backend=attempt.backend, name=name)
        note = f"{attempt.failure}; retried at tol = {tighter:.0e}"
        attempt = retry._replace(note="; ".join(filter(None, [attempt.note, note])))
    return attempt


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
    stiffness_label: str = "cotan",
    mass_label: str = "full",
    dirichlet=None,
    threads: int | None = 1,
) -> Spectrum:
    """Solve ``L phi = lambda M phi`` for the zero mode and ``k`` non-trivial pairs.

    Parameters
    ----------
    L : (n, n) sparse, positive semi-definite, one-dimensional null space
    M : (n, n) sparse, symmetric positive definite
    k : int
        Number of non-trivial pairs, ``1 <= k <= n - 2`` (``n`` counting
        only the free vertices under a Dirichlet condition).
    area : float, optional
        Surface area (``M.sum()`` if omitted); sets the scale of the shift.
    tol : float
        Convergence tolerance: the relative residual of each pair (see ``DEFAULT_TOL``).
    vectors : bool
        Keep the eigenvectors in the result (residuals are computed either way).
    backend : {"auto", "cholmod", "cholespy", "superlu"}
        ``"auto"``: the first of these that is installed.
    stiffness_label, mass_label : str
        Recorded in the Spectrum as the operators ``L`` and ``M`` were built with;
        they select nothing (:func:`spectrum` builds and labels them).
    name : str
        The mesh, named in every error and recorded in the Spectrum.
    dirichlet : (d,) int array, optional
        Vertices held at ``phi = 0`` (a Dirichlet condition; e.g. the
        boundary of an open surface). The problem is then solved on the
        other vertices: there is no zero mode, ``values`` are its first ``k``
        eigenvalues and the vectors are 0 on these vertices.
    threads : int or None
        BLAS threads of the solve. 1, the default: on an idle 2-core machine within 6% of two
        threads' time (9% at 62k vertices, k = 100), beside one other busy process 1.16-1.65x
        faster, always at half the CPU or less, and the same numbers, bit for bit, as the study's
        and the command line's processes give. None: the BLAS as the caller set it (e.g. with
        threadpoolctl).

    Returns
    -------
    Spectrum
        ``values`` (k,), ``vectors`` (n, k) M-orthonormal (None with ``vectors=False``), the
        zero mode's value, residuals and backward errors per pair.

    Raises
    ------
    SolverError
        The factorisation fails (``L + M/A`` not positive definite), the
        iteration does not converge, or the zero mode is missing or not constant
        (with ``dirichlet``: a zero eigenvalue, from a part of the mesh that
        holds no fixed vertex).
    """
    n_all = L.shape[0]
    if threads is not None and not (isinstance(threads, (int, np.integer)) and threads >= 1):
        raise ValueError(f"threads must be None or an integer >= 1, got {threads!r}")
    if backend not in BACKENDS:
        raise ValueError(f"backend must be one of {BACKENDS}, got {backend!r}")
    if not (isinstance(tol, (float, int)) and MIN_TOL <= tol <= MAX_TOL):  # NaN fails too
        raise ValueError(f"tol must be a number in [{MIN_TOL:g}, {MAX_TOL:g}], got {tol!r}")
    A = float(M.sum()) if area is None else float(area)  # the whole surface's, also under Dirichlet
    L, M = sp.csc_matrix(L), sp.csc_matrix(M)
    free = None
    if dirichlet is not None:
        fixed = np.asarray(dirichlet, dtype=np.int64).reshape(-1)
        if not len(fixed):
            raise ValueError(f"{name}: dirichlet must list vertex indices in [0, {n_all}), got none")
        if fixed.min() < 0 or fixed.max() >= n_all:
            raise ValueError(
                f"{name}: dirichlet must list vertex indices in [0, {n_all}), "
                f"got indices in [{fixed.min()}, {fixed.max()}]"
            )
        mask = np.ones(n_all, dtype=bool)
        mask[fixed] = False
        free = np.flatnonzero(mask)
        L, M = L[free][:, free], M[free][:, free]
    n = L.shape[0]
    z = 1 if free is None else 0  # zero modes among the computed columns (kept apart below)
    if not (isinstance(k, (int, np.integer)) and 1 <= k <= n - 2):
        raise ValueError(f"{name}: k must be an integer in [1, {n - 2}] for {n} free vertices, got {k!r}")
    M_unit = M / A
    with contextlib.nullcontext() if threads is None else _blas_controller().limit(limits=int(threads)):
        attempt = _solve(L, M_unit, k + z, tol, backend, name)
    if attempt.failure:
        raise SolverError(f"{name}: {attempt.failure}" + (f" ({attempt.note})" if attempt.note else ""))
    theta, X, MX = attempt.theta, attempt.X, attempt.MX
    assert theta is not None and X is not None and MX is not None  # no failure: the pairs are there (for mypy)
    assert attempt.residuals is not None and attempt.backward is not None
    if free is not None:
        if theta[0] <= ZERO_MODE_ATOL:
            raise SolverError(
                f"{name}: a zero eigenvalue (lambda*A = {theta[0]:.3g}) although "
                f"{n_all - n} vertices are held at 0: a part of the mesh holds none of them"
            )
    elif abs(theta[0]) > ZERO_MODE_ATOL or theta[1] <= ZERO_MODE_ATOL:
        raise SolverError(
            f"{name}: expected exactly one zero eigenvalue, got lambda*A = "
            f"{theta[0]:.3g}, {theta[1]:.3g} (disconnected or broken mesh?)"
        )
    elif np.ptp(X[:, 0]) > 1e-4 * np.abs(X[:, 0]).max():
        # The solver's tol bounds the vector error by ~tol relative; 1e-4 = 100 tol.
        raise SolverError(f"{name}: the zero-eigenvalue eigenvector is not constant")
    ortho = float(np.abs(_crossprod(X, MX) - np.eye(k + z)).max())  # the signs below do not change it
    Phi = None
    if vectors:
        weights = np.asarray(M.sum(axis=1)).ravel()
        # Back to the original scaling: M-orthonormal in M.
        Phi = X[:, z:] * _signs(X[:, z:], weights) / np.sqrt(A)
        if free is not None:  # 0 on the fixed vertices
            full = np.zeros((n_all, k))
            full[free] = Phi
            Phi = full
        Phi.setflags(write=False)
    values = np.asarray(theta / A)  # in 1/length^2
    lam = values[z:]
    gaps = np.diff(lam) / lam[1:]
    degenerate = tuple((int(i) + 1, int(i) + 2) for i in np.flatnonzero(gaps < DEGENERACY_RTOL))
    lam.setflags(write=False)
    return Spectrum(
        values=lam,
        vectors=Phi,
        zero_value=float(values[0]) if z else None,
        area=A,
        residuals=attempt.residuals[z:],
        backward_errors=attempt.backward[z:],
        orthonormality_error=ortho,
        near_degenerate=degenerate,
        name=name,
        stiffness=stiffness_label,
        mass=mass_label,
        boundary="neumann" if free is None else "dirichlet",
        tol=tol,
        backend=attempt.backend,
        solver_note=attempt.note,
    )
