"""Shift-invert block Lanczos with thick restarts on the M-inner product, and its BLAS kernels."""

from __future__ import annotations

import functools

import numpy as np
import scipy.linalg
import scipy.linalg.blas
from threadpoolctl import ThreadpoolController

from ..errors import SolverError

# Thick restarts before the iteration gives up with a SolverError: converging solves need
# 0-3 (bones of 2k-62k vertices, k <= 100); 50 bound a hopeless one to seconds at 20k vertices.
MAX_RESTARTS = 50


# Block size of the Lanczos iteration: it finds up to this many copies of a repeated eigenvalue.
# CHOLMOD's solve costs the same per right-hand side for 4 or 8 columns, and a block of 4 converges
# in fewer vectors (a 15.6k CT scaphoid at k = 30: 112 right-hand sides, against 160 for 8). Bones
# have no repeated eigenvalues (the smallest relative gap among the first 31 of 15 CT bones: 2.1e-3);
# a sphere has (2l + 1)-fold ones, which WIDE_BLOCK solves again (see lanczos_pairs). The block of 4
# pays where the solves dominate: measured on bone phantoms (spectrum(), vectors), 10k vertices at
# k = 30: 263 ms against 372 (20k: 402 against 485); it loses where the basis work and the steps do:
# 2.5k at k = 60: 225 against 190, 10k at k = 100: 827 against 737, 5k at k = 30: a tie.
BLOCK = 4
WIDE_BLOCK = 8
BLOCK_MIN_VERTICES = 8000  # the block of 4 for meshes of at least this many vertices ...
BLOCK_MAX_PAIRS = 64  # ... and at most this many pairs; WIDE_BLOCK otherwise
# A run of BLOCK consecutive Ritz values whose relative gaps are all below this may hide one more
# copy of a repeated eigenvalue: the pairs are solved again with WIDE_BLOCK. Below the 2.1e-3 of real
# bones, far above the 1e-12 to which a block-4 run of an icosphere's 5-fold eigenvalue agrees.
DEGENERACY_GAP = 1e-3


# Cholesky-QR of a block whose Gram matrix has a condition number below this leaves its columns
# orthonormal to ~this many ulps, and is not repeated: the Gram matrices of Lanczos blocks on bones
# and spheres have a median condition of 2.5 (the largest 2e4, a start or fresh block). Above it,
# or with a direction dropped, a second pass.
CHOLQR_ONCE_BELOW = 100.0


# Loss of orthogonality (see _block_lanczos) above which every Lanczos step
# reorthogonalises fully: 25x what bone meshes show, far below the sqrt(eps)
# at which Lanczos starts to produce spurious copies of eigenvalues.
REORTH_LOSS_LIMIT = 1e-10


@functools.cache
def _blas_controller() -> ThreadpoolController:
    return ThreadpoolController()


def one_blas_thread():
    """A context manager limiting BLAS (and OpenMP) pools to one thread.

    :func:`carpalspec.spectrum` solves on one thread by default (its ``threads``): OpenBLAS's two
    threads wait for each other whenever one is descheduled, and one thread was 1.2-1.6x faster
    with one other busy process on 2 cores (0-6% slower on an idle machine, at less than half the
    CPU). This is for the caller's own BLAS work around it, and for the solver's dense steps.

    threadpoolctl's ``threadpool_limits(1)`` scans every loaded library on each call: 1.2 ms once
    pyvista's VTK libraries are loaded, as much as the eigh it wraps. The controller is built once,
    at the first call, which comes after this module has loaded numpy's and scipy's BLAS.

    Returns
    -------
    context manager
    """
    return _blas_controller().limit(limits=1)


def _gemm(a, b, trans_a=False):
    # scipy's dgemm on Fortran-ordered operands: numpy's matmul copies the
    # strided column blocks here and is 3-5x slower. Every product with an n-sized operand goes
    # through scipy's BLAS: numpy's wheel carries a second OpenBLAS, whose idle threads spin
    # beside scipy's on two cores after each call (seen here: one 19k-by-31 product, 1.2 ms alone,
    # took 2-80 ms inside the solver; spectrum() got 7-16% faster with numpy's BLAS kept out).
    return scipy.linalg.blas.dgemm(1.0, a, b, trans_a=trans_a)


def _crossprod(a, b):
    """``a.T @ b`` for row-major ``(n, p)`` and ``(n, q)``, through scipy's BLAS without copies."""
    return scipy.linalg.blas.dgemm(1.0, a.T, b.T, trans_b=True)


def _tall_times(a, b):
    """``a @ b`` for a row-major ``(n, p)`` and a small ``(p, q)``, row-major, through scipy's BLAS."""
    return scipy.linalg.blas.dgemm(1.0, b, a.T, trans_a=True).T


def _subtract_product(c, a, b):
    """``c -= a @ b`` in place (``c`` Fortran-ordered): no n-by-b temporary."""
    out = scipy.linalg.blas.dgemm(-1.0, a, b, 1.0, c, overwrite_c=True)
    if out is not c:  # c was not Fortran-contiguous: dgemm worked on a copy
        c[...] = out


class _Basis:
    """An M-orthonormal basis ``Q``, column-major so that ``Q[:, :d]`` is contiguous for BLAS.

    Only ``Q`` is stored, not ``M Q``: at 60k vertices the first touch of
    each page of a new array costs as much as the arithmetic, so one sparse
    product per block is cheaper than twice the memory.

    ``Q`` starts with room for ``expected`` columns and grows to ``capacity`` only when a solve needs
    more. glibc reuses freed arrays of up to 32 MB from its heap and maps larger ones afresh on every
    call: at 25k vertices the whole capacity (180 columns, 36 MB) was mapped and faulted in anew each
    call (6,000 page faults, 10% of it), the 139 columns where bones converge (28 MB) are not.
    """

    def __init__(self, n: int, expected: int, capacity: int, M):
        self.Q = np.empty((n, min(expected, capacity)), order="F")
        self.capacity = capacity
        self.M = M
        self.d = 0

    def append(self, W):
        end = self.d + W.shape[1]
        if end > self.Q.shape[1]:
            grown = np.empty((self.Q.shape[0], self.capacity), order="F")
            grown[:, : self.d] = self.Q[:, : self.d]
            self.Q = grown
        self.Q[:, self.d : end] = W
        self.d = end


def _orthonormal_block(W, MW, basis: _Basis, local=(), head=None):
    """M-orthonormalise ``W`` (with ``MW = M W``) against the basis and within itself.

    Returns ``(W, MW, C, R, loss)`` with ``W_in = Q[:, :d] C + W_out R``.
    ``local`` lists ``(lo, hi, MQ_block)`` for the last blocks, where Lanczos
    puts nearly all of ``T q``: a first pass against them keeps ``MW`` exact
    without a sparse product. Then one pass against the whole basis, or only
    against its first ``head`` columns, and a second one only if it still
    removed most of the vector ("twice is enough"; Euclidean norms decide
    that yes/no). ``loss``: the largest M-inner product that pass found
    between a basis vector and an M-normalised column of ``W``.
    """
    d = basis.d
    Q = basis.Q
    C = np.zeros((d, W.shape[1]), order="F")
    cols = d if head is None else min(head, d)
    loss = 0.0
    for lo, hi, MQb in local:
        c = _gemm(MQb, W, trans_a=True)
        _subtract_product(W, Q[:, lo:hi], c)
        _subtract_product(MW, MQb, c)
        C[lo:hi] += c
    for i in range(2 if cols else 0):
        before = np.linalg.norm(W, axis=0)
        c = _gemm(MW, Q[:, :cols], trans_a=True).T  # Q^T MW: 1.7x faster this way round (d = 100)
        if i == 0:
            norm = np.sqrt(np.maximum(np.einsum("ij,ij->j", W, MW), 0.0))
            loss = float(np.max(np.abs(c) / np.where(norm > 0, norm, np.inf)))  # a zero column lost nothing
        _subtract_product(W, Q[:, :cols], c)
        C[:cols] += c
        MW = np.asfortranarray(basis.M @ np.ascontiguousarray(W))
        if np.all(np.linalg.norm(W, axis=0) > 0.5 * before):
            break
    R = np.eye(W.shape[1])
    size = None
    for _ in range(2):  # Cholesky-QR, through eigh to survive rank deficiency; twice where needed
        G = _gemm(W, MW, trans_a=True)
        if size is None:
            # Squared M-norm of the input columns (Pythagoras: Q is M-orthonormal).
            size = np.max(np.einsum("ij,ij->j", C, C) + np.diag(G))
        w, U = np.linalg.eigh(0.5 * (G + G.T))
        # Directions whose M-norm fell below 1e-10 of the input's are
        # already in the span: drop them (the caller adds fresh ones).
        keep = w > 1e-20 * size
        T = np.asfortranarray(U[:, keep] / np.sqrt(w[keep]))
        W, MW = _gemm(W, T), _gemm(MW, T)
        R = (np.sqrt(w[keep])[:, None] * U[:, keep].T) @ R
        if keep.all() and w.max() < CHOLQR_ONCE_BELOW * w.min():
            break
    return W, MW, C, R, loss


def _random_block(count: int, basis: _Basis, rng):
    """Random M-orthonormal vectors, M-orthogonal to the basis."""
    X = np.asfortranarray(rng.standard_normal((basis.Q.shape[0], count)))
    W, MW, _, _, _ = _orthonormal_block(X, np.asfortranarray(basis.M @ np.ascontiguousarray(X)), basis)
    return W, MW


def lanczos_pairs(L, M_unit, nwant: int, solve, *, tol: float, name: str):
    """The ``nwant`` lowest M-orthonormal eigenvectors by :func:`_block_lanczos`: with ``BLOCK`` on
    meshes of ``BLOCK_MIN_VERTICES`` or more and up to ``BLOCK_MAX_PAIRS`` pairs, solved again with
    ``WIDE_BLOCK`` when ``BLOCK`` Ritz values in a row are closer than ``DEGENERACY_GAP`` (a block of
    b finds at most b copies of a repeated eigenvalue, and would put the next eigenvalue in place of a
    missing copy: an icosphere's 5-fold one, relative error 0.5); with ``WIDE_BLOCK`` otherwise.
    Returns ``(X, L X)``, both row-major (the caller's residuals need ``L X`` too)."""

    def pairs(block):
        X = np.ascontiguousarray(_block_lanczos(L, M_unit, nwant, solve, tol=tol, block=block, name=name))
        return X, L @ X  # scipy's sparse @ dense is ~3x slower on a column-major X

    if L.shape[0] < BLOCK_MIN_VERTICES or nwant > BLOCK_MAX_PAIRS:
        return pairs(WIDE_BLOCK)
    X, LX = pairs(BLOCK)
    if longest_cluster(np.sort(np.einsum("ij,ij->j", X, LX)), DEGENERACY_GAP) >= BLOCK:
        return pairs(WIDE_BLOCK)
    return X, LX


def longest_cluster(values: np.ndarray, gap: float) -> int:
    """The most consecutive sorted ``values`` whose neighbours differ by less than ``gap`` relatively."""
    values = np.asarray(values, float)
    scale = np.maximum(np.abs(values[1:]), np.finfo(float).tiny)
    close = np.abs(np.diff(values)) < gap * scale
    longest = run = 0
    for c in close:
        run = run + 1 if c else 0
        longest = max(longest, run)
    return longest + 1 if len(values) else 0


def _next_check(done: int, worst: float, last_check, tol: float, b: int) -> int:
    """Where the next convergence check of :func:`_block_lanczos` comes (each is a dense eigh).

    The largest Ritz residual falls geometrically, a little faster as it goes (4-5x a step on bones
    at k = 30). Extrapolated from the last two checks, the steps still needed came out up to 2.5x
    too many (the 19.2k scaphoid at k = 60: 25 predicted, 10 left), so the next check comes after
    a third of them: one step where fewer than six are predicted, as before.
    """
    if last_check is None or not 0.0 < worst < last_check[1]:
        return done + b
    per_step = (worst / last_check[1]) ** (b / (done - last_check[0]))
    steps = np.log(tol / worst) / np.log(per_step)
    return done + b * max(1, int(steps / 3))


def _block_lanczos(L, M_unit, nwant: int, solve, *, tol: float, block: int, name: str):
    """Thick-restart block Lanczos: M-orthonormal eigenvectors of the ``nwant`` smallest eigenvalues.

    Works on ``T = (L - sigma M)^-1 M``, self-adjoint in the M inner product,
    whose largest eigenvalues ``mu = 1/(lambda - sigma)`` are the wanted ones.
    A block of random start vectors (rather than one) finds every copy of a
    repeated eigenvalue up to the block size, and lets each step solve with
    ``block`` right-hand sides at once, which a sparse Cholesky does at a
    fraction of the per-vector cost. The projected matrix ``H = Q^T M T Q``
    comes from the orthogonalisation coefficients, so a Ritz residual
    ``||T y - mu y||_M`` costs no work on n-vectors; a pair is converged
    when it is below ``tol * mu`` (ARPACK's criterion).
    """
    n = L.shape[0]
    rng = np.random.default_rng(0)  # fixed: bit-for-bit repeatable results
    b = block
    # Measured on bone meshes: convergence at ~nwant + 20 sqrt(nwant) vectors with block 8 (k = 30:
    # 152, k = 100: 304), ~nwant + 15 sqrt(nwant) with block 4 (k = 30: 112-120). Checks start a little
    # before that (each is a dense eigh), spaced by _next_check; the basis is capped a little after
    # it, then restarts.
    first_check = nwant + int((10 if b <= 4 else 16) * np.sqrt(nwant))
    maxdim = min(n - b, nwant + int(24 * np.sqrt(nwant)) + 2 * b)
    if maxdim < nwant + 2 * b:
        raise SolverError(f"{name}: too few vertices ({n}) for {nwant} eigenpairs with block {b}")
    # Room for the vectors where bones converge (see _Basis): 3 sqrt(nwant) past the 15 (block 4)
    # and 2 past the 20 (block 8) measured above, and the open block with one more.
    expected = nwant + int((18 if b <= 4 else 22) * np.sqrt(nwant)) + 2 * b
    basis = _Basis(n, expected, maxdim + 2 * b, M_unit)
    H = np.zeros((maxdim + 2 * b, maxdim + 2 * b))
    W, MW = _random_block(b, basis, rng)
    basis.append(W)
    # Columns [0, done) have their T-image in H; [done, d) is the open block,
    # whose M-image is MW; `local` holds the blocks with known M-images.
    done = 0
    local: list = []
    # Full reorthogonalisation on every other step; in between, against the
    # first two blocks only, where the orthogonality is lost (they hold the
    # zero mode and the lowest modes, which converge first). Measured on
    # bones and spheres of 1.4k-62k vertices: the full passes then find
    # <= 4e-12 (~1e-11 when every step is full), the eigenvalues move by
    # <= 1.4e-13, and a solve is 6-9% faster. The first step after a restart
    # is full (the open block is coupled to every kept Ritz vector). Should a
    # full pass find more than REORTH_LOSS_LIMIT, every later step is full.
    every_step, cheap, restarts, restarted, worst = False, False, 0, False, np.inf
    next_check, last_check = first_check, None  # last_check: (done, worst) of the previous check
    while restarts <= MAX_RESTARTS:  # converging runs restart 0-3 times
        d = basis.d
        local = local[-1:] + [(done, d, MW)]
        head = 2 * b if cheap and not every_step else None
        cheap = not cheap
        # Sparse products and solves on row-major blocks: scipy's sparse @ dense
        # is ~3x slower on column-major ones (62k vertices: 7.9 vs 2.8 ms).
        TW = solve(np.ascontiguousarray(MW))
        W, MW, C, R, loss = _orthonormal_block(
            np.asfortranarray(TW), np.asfortranarray(M_unit @ TW), basis, local, head
        )
        # Not on the step after a restart: the open block's image along the kept Ritz vectors is
        # the recurrence there (their coupling), not lost orthogonality.
        every_step |= head is None and loss > REORTH_LOSS_LIMIT and not restarted
        restarted = False
        H[:d, done:d] = C
        H[d : d + W.shape[1], done:d] = R
        basis.append(W)
        if W.shape[1] < b:  # an invariant subspace was found: go on in fresh directions
            fresh, Mfresh = _random_block(b - W.shape[1], basis, rng)
            basis.append(fresh)
            MW = np.column_stack([MW, Mfresh])
        done = d
        if done < next_check and basis.d + b <= maxdim:  # no check due, and no restart
            continue
        # One BLAS thread: OpenBLAS's threads make eigh of this size slower.
        with one_blas_thread():
            mu, Z = np.linalg.eigh(0.5 * (H[:done, :done] + H[:done, :done].T))
        mu, Z = mu[::-1], Z[:, ::-1]
        residual = np.linalg.norm(H[done : basis.d, :done] @ Z[:, :nwant], axis=0)
        worst = float(np.max(residual / np.abs(mu[:nwant])))
        next_check, last_check = _next_check(done, worst, last_check, tol, b), (done, worst)
        if worst <= tol:
            # Ericsson-Ruhe purification, free of extra solves: T y = mu y + Q_open H_open z, so
            # x = T y / mu. A Ritz vector y may keep components of size ~tol along the
            # pencil's highest modes (which T maps to ~0); T damps them by lambda_j / lambda.
            # On meshes with slivers (stiffness entries of 1e5-1e8) those components made
            # ||L y - lambda M y|| up to 250 lambda ||M y|| at tol = 1e-6; x's residual is ~tol.
            # In the basis Q (M-orthonormal) x has the coefficients [z; H_open z / mu]: its
            # Gram matrix I + P^T P is known without n-sized work, and the symmetric
            # (Loewdin) orthonormalisation by G^-1/2, which moves each vector least, makes
            # the vectors M-orthonormal to rounding. P is ~tol, so G - I is ~tol^2.
            Zw = Z[:, :nwant]
            coeffs = np.vstack([Zw, (H[done : basis.d, :done] @ Zw) / mu[:nwant]])
            g, U = np.linalg.eigh(coeffs.T @ coeffs)
            coeffs = coeffs @ (U / np.sqrt(g)) @ U.T
            return _gemm(basis.Q[:, : basis.d], np.asfortranarray(coeffs))
        if basis.d + b > maxdim:
            # Thick restart: keep the best Ritz vectors and the open block;
            # the coupling of the two is H[open, :p] = H[open, :done] Z[:, :p].
            p = min(nwant + b, done - b)
            Y = _gemm(basis.Q[:, :done], np.asfortranarray(Z[:, :p]))
            coupling = H[done : basis.d, :done] @ Z[:, :p]
            open_block = basis.Q[:, done : basis.d].copy(order="F")
            H[:] = 0.0
            H[:p, :p] = np.diag(mu[:p])
            H[p : p + open_block.shape[1], :p] = coupling
            basis.d = 0
            basis.append(Y)
            basis.append(open_block)
            done, local, cheap, restarted = p, [], False, True
            next_check, last_check = first_check, None
            restarts += 1
    raise SolverError(
        f"{name}: the eigensolver did not converge to tol {tol:g} in {MAX_RESTARTS} restarts "
        f"(largest relative residual {worst:.2g}); a larger --tol, or check_mesh and repair"
    )
