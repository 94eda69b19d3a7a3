"""The sparse Cholesky factor of ``L - sigma M``: CHOLMOD (sksparse-minimal), cholespy or SuperLU,
and the backward-error check of its solves.
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as sla

from ..errors import SolverError

# Largest normwise backward error ||K x - b|| / (||K|| ||x|| + ||b||) of one solve with the
# factor of K = L - sigma M: a backward-stable Cholesky solve gives a small multiple of the
# machine epsilon (measured <= 1e-15 here, sliver meshes included); 1e-10 only fails a factor
# that does not solve K at all.
FACTOR_GUARD = 1e-10


BACKENDS = ("auto", "cholmod", "cholespy", "superlu")


def _cholmod_solver(K: sp.csc_matrix, simplicial: bool = True):
    """CHOLMOD (sksparse-minimal), or None when that package is not installed.

    Its private core is used because the public wrapper copies both arrays on
    every solve and cannot keep a simplicial factor. CHOLMOD picks a
    supernodal factor for large matrices, the fastest to compute. That factor
    is then converted to a simplicial one, which solves 8 right-hand sides
    2.5x faster (the wheel's BLAS is the reference one). Measured against
    cholespy, operators + eigensolve: 1.3x faster at 15.6k vertices and 1.5x
    at 62k. ``simplicial=False`` keeps the supernodal factor, for a single solve.
    """
    try:
        from sksparse_minimal._cholespy_core import CholeskySolver
    except ImportError:
        return None
    chol = CholeskySolver(
        K.shape[0],
        K.indptr.astype(np.int32),
        K.indices.astype(np.int32),
        np.ascontiguousarray(K.data, dtype=np.float64),
    )
    if simplicial and chol.is_super():
        chol.change_factor(True, False)  # to a simplicial LL'

    def solve(b):
        b = np.ascontiguousarray(b, dtype=np.float64)
        x = np.empty_like(b)
        chol.solve(b, x, 0)  # 0: CHOLMOD_A, solve K x = b
        return x

    return solve


def _factorize(K: sp.csc_matrix, backend: str, name: str = "mesh"):
    """``(solve, used)``: a function solving ``K x = b`` for SPD ``K`` (b of shape (n,) or (n, r))
    and the name of the backend that factorised ``K``."""
    try:
        return _factor(K, backend)
    except (RuntimeError, ValueError, np.linalg.LinAlgError) as exc:
        raise SolverError(f"{name}: could not factorise L - sigma M ({exc})") from None


def _factor(K: sp.csc_matrix, backend: str):
    if backend in ("auto", "cholmod"):
        K = K.tocsc()
        K.sort_indices()
        solve = _cholmod_solver(K)
        if solve is not None:
            return solve, "cholmod"
        if backend == "cholmod":
            raise ImportError(
                "backend='cholmod' needs the sksparse-minimal package "
                "(wheels for Linux x86-64): pip install sksparse-minimal"
            )
    if backend in ("auto", "cholespy"):
        try:
            from cholespy import CholeskySolverD, MatrixType
        except ImportError:
            if backend == "cholespy":
                raise ImportError(
                    "backend='cholespy' needs the cholespy package (pip install cholespy); "
                    "it cannot be loaded beside sksparse-minimal in one process"
                ) from None
        else:
            K = K.tocsc()
            K.sort_indices()
            chol = CholeskySolverD(
                K.shape[0],
                K.indptr.astype(np.int32),
                K.indices.astype(np.int32),
                np.ascontiguousarray(K.data, dtype=np.float64),
                MatrixType.CSC,
            )

            def solve(b):
                b = np.ascontiguousarray(b, dtype=np.float64)
                x = np.empty_like(b)
                chol.solve(b, x)
                return x

            return solve, "cholespy"
    lu = sla.splu(K.tocsc(), permc_spec="MMD_AT_PLUS_A", diag_pivot_thresh=0.0, options={"SymmetricMode": True})
    return lu.solve, "superlu"


def _row_sums_of_magnitudes(A) -> np.ndarray:
    """``sum_j |a_ij|`` per row of a CSC matrix (its indices are row indices), from its arrays: 5x
    faster than ``abs(A).sum(axis=1)``, which builds a second matrix."""
    return np.bincount(A.indices, weights=np.abs(A.data), minlength=A.shape[0])


def _norm1(A) -> float:
    """``||A||_1`` of a symmetric CSC matrix (there equal to ``||A||_inf``, the largest row sum of
    magnitudes); an upper bound on ``||A||_2``."""
    return float(_row_sums_of_magnitudes(A).max())


def _solve_backward_error(K, solve) -> float:
    """Normwise backward error ``||K x - b|| / (||K|| ||x|| + ||b||)`` (inf-norms) of one solve."""
    b = np.random.default_rng(1).standard_normal(K.shape[0])
    x = solve(b)
    if not np.all(np.isfinite(x)):
        return float("inf")
    return float(np.abs(K @ x - b).max() / (_row_sums_of_magnitudes(K).max() * np.abs(x).max() + np.abs(b).max()))
