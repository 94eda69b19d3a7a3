"""The eigensolver against analytic truth (spheres), a dense solver, LaPy, and its own invariants."""

from pathlib import Path

import numpy as np
import pytest
import scipy.linalg
import scipy.sparse as sp

import carpalspec.spectral._lanczos as lanczos_module
import carpalspec.spectral.eigen as eigen_module
from carpalspec import Mesh, MeshDefectError, eigensolve, laplace_beltrami, load_mesh, spectrum
from carpalspec.phantoms import bone_phantom, fibonacci_sphere, icosphere, unit_square

# Unit sphere: lambda = l (l + 1) with multiplicity 2 l + 1.
SPHERE_24 = np.repeat([2.0, 6.0, 12.0, 20.0], [3, 5, 7, 9])


@pytest.fixture(scope="module")
def sphere5_spectrum():
    return spectrum(icosphere(5), 24)  # 10242 vertices


def test_sphere_eigenvalues_with_multiplicities(sphere5_spectrum):
    # Tolerance from the issue: first 24 non-trivial within 0.5% at ~10k
    # vertices (linear FEM error is ~0.2% here).
    np.testing.assert_allclose(sphere5_spectrum.values, SPHERE_24, rtol=5e-3)


def test_sphere_lambda1_area_is_8pi(sphere5_spectrum):
    # lambda_1 * A = 2 * 4 pi for the unit sphere; the icosphere's FEM value
    # converges at O(h^2): 6e-5 off at level 5, so 1e-4.
    s = sphere5_spectrum
    assert s.values[0] * s.area == pytest.approx(8 * np.pi, rel=1e-4)


def test_sphere_convergence_is_second_order():
    errors = []
    for level in (3, 4, 5):
        values = spectrum(icosphere(level), 24, vectors=False).values
        errors.append(np.max(np.abs(values / SPHERE_24 - 1)))
    ratios = np.array(errors[:-1]) / np.array(errors[1:])
    # Halving h must divide the error by ~4 for O(h^2); measured 4.1 and 4.0.
    assert np.all((ratios > 3.5) & (ratios < 4.5)), (errors, ratios)


def test_repeated_eigenvalues_are_all_found_on_a_coarse_sphere():
    """Icosahedral symmetry makes exact 3-, 4- and 5-fold eigenvalues: none may be missed."""
    mesh = icosphere(3)  # 642 vertices, above the dense-solver limit
    assert mesh.n_vertices > eigen_module.DENSE_MAX
    ops = laplace_beltrami(mesh.vertices, mesh.faces)
    dense = scipy.linalg.eigh(ops.stiffness.toarray(), ops.mass.toarray(), eigvals_only=True)
    ours = eigensolve(ops.stiffness, ops.mass, 30).values
    # tol = 1e-6 on Ritz residuals gives eigenvalues to ~1e-11 relative.
    np.testing.assert_allclose(ours, dense[1:31], rtol=1e-9)


def test_zero_mode_kept_apart(sphere5_spectrum):
    s = sphere5_spectrum
    # |lambda_0| relative to lambda_1: solver noise, ~1e-14 here; 1e-9 is far above it.
    assert abs(s.zero_value) < 1e-9 * s.values[0]
    assert np.all(s.values > 0)


def test_residuals_and_m_orthonormality(phantom):
    s = spectrum(phantom, 30)
    ops = laplace_beltrami(phantom.vertices, phantom.faces)
    Phi = s.vectors
    # M-orthonormal to rounding (block Gram-Schmidt twice): 1e-12.
    np.testing.assert_allclose(Phi.T @ ops.mass @ Phi, np.eye(30), rtol=0, atol=1e-12)
    assert s.orthonormality_error < 1e-12
    # Relative residual ||L phi - lambda M phi|| / (lambda ||M phi||): with a
    # Ritz tolerance of 1e-6 in the shift-inverted norm this is <= ~1e-4.
    assert s.residuals.max() < 1e-3
    assert np.all(np.diff(s.values) >= 0), "values must ascend"
    # Every vector is M-orthogonal to the constant (zero) mode.
    np.testing.assert_allclose(ops.mass.sum(axis=0) @ Phi, 0.0, atol=1e-10)


def test_agrees_with_dense_solver(phantom):
    ops = laplace_beltrami(phantom.vertices, phantom.faces)
    dense = scipy.linalg.eigh(ops.stiffness.toarray(), ops.mass.toarray(), eigvals_only=True)
    ours = eigensolve(ops.stiffness, ops.mass, 30, vectors=False).values
    np.testing.assert_allclose(ours, dense[1:31], rtol=1e-9)


def test_agrees_with_lapy(phantom):
    lapy = pytest.importorskip("lapy")
    values, _ = lapy.Solver(lapy.TriaMesh(phantom.vertices, phantom.faces), lump=False).eigs(31)
    ours = spectrum(phantom, 30).values
    # Same FEM matrices, two solvers: equal to 1e-8 relative (the bound).
    np.testing.assert_allclose(ours, np.sort(values)[1:], rtol=1e-8)


@pytest.mark.parametrize("bone", ["scaphoid", "hamate", "1mc"])
def test_agrees_with_lapy_on_real_bones(shared_meshes, bone):
    lapy = pytest.importorskip("lapy")
    mesh = load_mesh(shared_meshes / f"{bone}.stl")
    values, _ = lapy.Solver(lapy.TriaMesh(mesh.vertices, mesh.faces), lump=False).eigs(31)
    np.testing.assert_allclose(spectrum(mesh, 30).values, np.sort(values)[1:], rtol=1e-8)


_BACKEND_RUN = """
import json, sys
from carpalspec.spectral.eigen import eigensolve
from carpalspec.spectral.operators import laplace_beltrami
from carpalspec.phantoms import bone_phantom
mesh = bone_phantom(3)
ops = laplace_beltrami(mesh.vertices, mesh.faces)
print(json.dumps(eigensolve(ops.stiffness, ops.mass, 20, backend=sys.argv[1]).values.tolist()))
"""


@pytest.mark.parametrize("backend, module", [("cholmod", "sksparse_minimal"), ("cholespy", "cholespy")])
def test_cholesky_backends_agree_with_superlu(phantom, backend, module):
    """Each Cholesky backend in a fresh interpreter: sksparse-minimal is a fork of cholespy, and
    loading both into one process registers one extension type twice (nanobind warns)."""
    import importlib.util
    import json
    import subprocess
    import sys

    if importlib.util.find_spec(module) is None:
        pytest.skip(f"{module} is not installed on this platform")
    out = subprocess.run([sys.executable, "-c", _BACKEND_RUN, backend], capture_output=True, text=True, check=True)
    ours = np.array(json.loads(out.stdout))  # JSON floats round-trip exactly
    ops = laplace_beltrami(phantom.vertices, phantom.faces)
    reference = eigensolve(ops.stiffness, ops.mass, 20, backend="superlu").values
    # Same Lanczos iteration, different factorisations: rounding-level differences only.
    np.testing.assert_allclose(ours, reference, rtol=1e-9)
    assert "already registered" not in out.stderr


def test_deterministic_and_sign_convention(phantom):
    a, b = spectrum(phantom, 10), spectrum(phantom, 10)
    np.testing.assert_array_equal(a.values, b.values)
    np.testing.assert_array_equal(a.vectors, b.vectors)
    ops = laplace_beltrami(phantom.vertices, phantom.faces)
    weights = np.asarray(ops.mass.sum(axis=1)).ravel()
    # The convention: positive M-weighted third moment.
    assert np.all(weights @ a.vectors**3 > 0)


def test_signs_are_intrinsic_under_rotation_and_renumbering(phantom):
    rng = np.random.default_rng(5)
    R, _ = np.linalg.qr(rng.standard_normal((3, 3)))
    perm = rng.permutation(phantom.n_vertices)
    inverse = np.argsort(perm)
    moved = Mesh(phantom.vertices[perm] @ R.T, inverse[phantom.faces], "moved")
    a, b = spectrum(phantom, 8), spectrum(moved, 8)
    # Same function on the same surface: equal up to solver noise (vectors to ~1e-6).
    np.testing.assert_allclose(b.vectors[inverse], a.vectors, atol=1e-5 * np.abs(a.vectors).max())


def test_near_degenerate_pairs_flagged(sphere5_spectrum):
    pairs = sphere5_spectrum.near_degenerate
    assert (1, 2) in pairs and (2, 3) in pairs  # the 3-fold l = 1 eigenvalue
    assert (3, 4) not in pairs  # 2.0 vs 6.0


def test_vectors_optional(phantom):
    s = spectrum(phantom, 5, vectors=False)
    assert s.vectors is None and s.k == 5 and len(s.residuals) == 5


def test_scale_does_not_change_the_work(phantom):
    """A mesh in metres or scaled by 100 solves to the same normalised spectrum."""
    base = spectrum(phantom, 20, vectors=False)
    for factor in (1e-3, 100.0):
        s = spectrum(phantom.with_vertices(phantom.vertices * factor), 20, vectors=False)
        np.testing.assert_allclose(s.values * s.area, base.values * base.area, rtol=1e-10)


def test_small_meshes_use_the_dense_path():
    tiny = icosphere(2)  # 162 vertices
    assert tiny.n_vertices <= eigen_module.DENSE_MAX
    s = spectrum(tiny, 10)
    assert s.orthonormality_error < 1e-12 and s.values[0] > 0


def test_bad_k_rejected(phantom):
    ops = laplace_beltrami(phantom.vertices, phantom.faces)
    for k in (0, -1, phantom.n_vertices, 2.5):
        with pytest.raises(ValueError, match="k must be an integer"):
            eigensolve(ops.stiffness, ops.mass, k)


def test_two_components_refused():
    a, b = bone_phantom(0, level=3), bone_phantom(1, level=3)
    both = Mesh(np.vstack([a.vertices, b.vertices + 100.0]), np.vstack([a.faces, b.faces + a.n_vertices]), "two")
    with pytest.raises(MeshDefectError, match="2 connected components"):
        spectrum(both, 5)


def test_unknown_backend(phantom):
    ops = laplace_beltrami(phantom.vertices, phantom.faces)
    with pytest.raises(ValueError, match="backend must be"):
        eigensolve(ops.stiffness, ops.mass, 5, backend="pardiso")


def _wrong_factor(ops, right, backends):
    """A factorisation of K plus the mesh's graph Laplacian (the same zero mode, other
    eigenvectors) for the named backends, the right one for the others."""
    import scipy.sparse as sp

    adjacency = (ops.stiffness != 0).astype(float)
    adjacency.setdiag(0)
    graph = sp.diags(np.asarray(adjacency.sum(axis=1)).ravel()) - adjacency

    def factor(K, backend, name="mesh"):
        solve, used = right(K, backend, name)
        return (right(sp.csc_matrix(K + graph), backend, name)[0], used) if used in backends else (solve, used)

    return factor


def test_a_factor_that_does_not_solve_falls_back_to_superlu(phantom, monkeypatch):
    """A wrong factorisation fails the check of one solve (K x = b) before any Lanczos step;
    the solve is redone with SuperLU and says so."""
    ops = laplace_beltrami(phantom.vertices, phantom.faces)
    plain = eigensolve(ops.stiffness, ops.mass, 10)
    monkeypatch.setattr(
        eigen_module, "_factorize", _wrong_factor(ops, eigen_module._factorize, {"cholmod", "cholespy"})
    )
    s = eigensolve(ops.stiffness, ops.mass, 10)
    assert s.backend == "superlu"
    assert "failed its check" in s.solver_note and "solved with superlu" in s.solver_note
    # Two factorisations of one matrix, same iteration: rounding-level differences (1e-11 is
    # the eigenvalue accuracy of tol = 1e-6).
    np.testing.assert_allclose(s.values, plain.values, rtol=1e-10)


def test_pairs_are_refused_when_no_factor_solves(phantom, monkeypatch):
    from carpalspec import SolverError

    ops = laplace_beltrami(phantom.vertices, phantom.faces)
    monkeypatch.setattr(
        eigen_module, "_factorize", _wrong_factor(ops, eigen_module._factorize, {"cholmod", "cholespy", "superlu"})
    )
    with pytest.raises(SolverError, match=r"does not solve \(L - sigma M\) x = b"):
        eigensolve(ops.stiffness, ops.mass, 10)


def test_pairs_that_are_not_eigenpairs_are_retried_then_refused(phantom, monkeypatch):
    """Vectors that are not eigenvectors (the right ones mixed with the next Lanczos block)
    fail the shift-inverted residual check: one retry at 100x tighter tol, then a refusal."""
    from carpalspec import SolverError

    ops = laplace_beltrami(phantom.vertices, phantom.faces)
    right = eigen_module.lanczos_pairs
    rng = np.random.default_rng(3)
    spoiled_at = []

    def spoiled(L, M_unit, nwant, solve, *, tol, name):
        X, LX = right(L, M_unit, nwant, solve, tol=tol, name=name)
        if tol >= spoil_above:
            spoiled_at.append(tol)
            X = X + 1e-2 * rng.standard_normal(X.shape) * np.abs(X).max()
            LX = L @ X
        return X, LX

    monkeypatch.setattr(eigen_module, "lanczos_pairs", spoiled)
    spoil_above = 1e-6  # the retry at 1e-8 is clean
    s = eigensolve(ops.stiffness, ops.mass, 10)
    assert spoiled_at == [1e-6]
    assert "do not satisfy L phi = lambda M phi" in s.solver_note and "retried at tol = 1e-08" in s.solver_note
    plain_tight = eigensolve(ops.stiffness, ops.mass, 10, tol=1e-8)
    np.testing.assert_allclose(s.values, plain_tight.values, rtol=1e-12)  # the same clean solve
    spoil_above = 0.0  # every attempt is spoiled
    with pytest.raises(SolverError, match=r"shift-inverted residual .* retried at tol = 1e-08"):
        eigensolve(ops.stiffness, ops.mass, 10)


@pytest.mark.parametrize(
    ("mesh", "k"),
    [(bone_phantom(3), 30), (icosphere(4), 30), (fibonacci_sphere(8000), 100)],
    ids=["phantom", "icosphere", "fibonacci-restarted"],
)
def test_reorthogonalising_every_other_step_changes_nothing(mesh, k, monkeypatch):
    """Full reorthogonalisation on every other Lanczos step only (see _block_lanczos) against
    every step (the loss limit at 0 makes the first full pass switch it on for good)."""
    heads, sizes = [], []
    block = lanczos_module._orthonormal_block

    def recording(W, MW, basis, local=(), head=None):
        heads.append(head)
        sizes.append(basis.d)
        return block(W, MW, basis, local, head)

    monkeypatch.setattr(lanczos_module, "_orthonormal_block", recording)
    ops = laplace_beltrami(mesh.vertices, mesh.faces)
    alternate = eigensolve(ops.stiffness, ops.mass, k, vectors=False)
    assert any(h is not None for h in heads)
    # A thick restart shrinks the basis to the kept Ritz vectors (> nwant); a fresh solve (the icosphere's
    # second, with the wide block: its 5-fold eigenvalues) starts again from one block.
    drops = [b for a, b in zip(sizes, sizes[1:]) if b < a]
    restarted = any(d > lanczos_module.WIDE_BLOCK for d in drops)
    assert restarted == (k == 100)
    if restarted:
        # The step after a restart finds the kept Ritz vectors' coupling to the open block, which is
        # the recurrence, not a loss: the steps after it still alternate (they had all gone full).
        after = heads[[i for i, (a, b) in enumerate(zip(sizes, sizes[1:])) if b < a][0] + 1 :]
        assert after[0] is None and any(h is not None for h in after)
    heads.clear()
    monkeypatch.setattr(lanczos_module, "REORTH_LOSS_LIMIT", 0.0)
    full = eigensolve(ops.stiffness, ops.mass, k, vectors=False)
    assert heads and all(h is None for h in heads)
    # Measured on 19 meshes (MyoSim bones, spheres, 1.4k-20k vertices, k = 30; two also k = 5-200):
    # eigenvalues within 1.4e-13, M-orthonormality errors 1e-15 to 1e-13; a lost restart
    # coupling gave 2e-9 and 4e-10.
    np.testing.assert_allclose(alternate.values, full.values, rtol=1e-12)
    assert alternate.orthonormality_error < 1e-12


@pytest.mark.parametrize("order", ["F", "C"])
def test_subtract_product_in_place(order):
    """``c -= a @ b`` writes into ``c``, also when ``c`` is not Fortran-ordered (dgemm then works on
    a copy, which must be copied back)."""
    rng = np.random.default_rng(1)
    a, b = np.asfortranarray(rng.standard_normal((50, 7))), np.asfortranarray(rng.standard_normal((7, 3)))
    c = np.array(rng.standard_normal((50, 3)), order=order)
    expected = c - a @ b
    lanczos_module._subtract_product(c, a, b)
    # One dgemm against numpy's matmul: the same products, summed in another order (~1e-15).
    np.testing.assert_allclose(c, expected, rtol=0, atol=1e-13)


def test_one_blas_thread_limits_and_restores():
    from threadpoolctl import threadpool_info, threadpool_limits

    def blas_threads():
        return [lib["num_threads"] for lib in threadpool_info() if lib["user_api"] == "blas"]

    with threadpool_limits(limits=2, user_api="blas"):  # the suite runs on one thread (conftest)
        before = blas_threads()
        assert before and all(n == 2 for n in before)
        with lanczos_module.one_blas_thread():
            assert all(n == 1 for n in blas_threads())
        assert blas_threads() == before


def square_eigenvalues(boundary: str, k: int) -> np.ndarray:
    """``pi^2 (i^2 + j^2)`` with i, j >= 1 (Dirichlet) or >= 0, not both 0 (Neumann), ascending."""
    lo = 1 if boundary == "dirichlet" else 0
    values = sorted(np.pi**2 * (i * i + j * j) for i in range(lo, 12) for j in range(lo, 12) if i + j > 0)
    return np.array(values[:k])


@pytest.mark.parametrize("boundary", ["dirichlet", "neumann"])
def test_square_spectra_converge_from_above(boundary):
    """Both conditions on the unit square against pi^2 (i^2 + j^2): conforming linear FEM with the
    consistent mass gives upper bounds (min-max), with an error falling as h^2."""
    exact = square_eigenvalues(boundary, 10)
    errors = []
    for m in (32, 64):
        s = spectrum(unit_square(m), 10, boundary=boundary)
        assert s.boundary == boundary
        # Strictly above: the smallest FEM error here is 2e-4 relative, the solver's ~1e-11.
        assert np.all(s.values > exact)
        errors.append(np.max((s.values - exact) / exact))
    # Measured: 1.9e-2 -> 4.7e-3 (Dirichlet), 9.6e-3 -> 2.4e-3 (Neumann).
    assert errors[1] < 6e-3
    assert 3.5 < errors[0] / errors[1] < 4.5  # second order: 4 when h halves


def test_dirichlet_vectors_vanish_on_the_boundary():
    from carpalspec import boundary_vertices

    square = unit_square(32)
    edge = boundary_vertices(square.faces)
    assert len(edge) == 4 * 32
    s = spectrum(square, 12, boundary="dirichlet")
    assert s.zero_value is None
    assert np.all(s.vectors[edge] == 0.0)
    ops = laplace_beltrami(square.vertices, square.faces)
    gram = s.vectors.T @ ops.mass @ s.vectors  # M-orthonormal in the whole surface's M
    # Measured 1.3e-15; 1e-12 is the bound the reorthogonalisation test uses (loss limit 1e-10 far below).
    assert np.abs(gram - np.eye(12)).max() < 1e-12


def test_dirichlet_lanczos_agrees_with_dense_solver():
    """The Lanczos path (1089 vertices, 961 free) against scipy's dense eigh of the restricted problem."""
    from carpalspec import boundary_vertices

    square = unit_square(32)
    ops = laplace_beltrami(square.vertices, square.faces)
    free = np.setdiff1d(np.arange(square.n_vertices), boundary_vertices(square.faces))
    L, M = ops.stiffness.toarray()[np.ix_(free, free)], ops.mass.toarray()[np.ix_(free, free)]
    dense = scipy.linalg.eigh(L, M, eigvals_only=True)[:20]
    s = eigensolve(ops.stiffness, ops.mass, 20, dirichlet=boundary_vertices(square.faces))
    # tol = 1e-6 on the Ritz residual gives eigenvalues to ~1e-11 (see DEFAULT_TOL).
    np.testing.assert_allclose(s.values, dense, rtol=1e-9)


def test_dirichlet_refusals(phantom):
    ops = laplace_beltrami(phantom.vertices, phantom.faces)
    with pytest.raises(ValueError, match="needs an open surface"):
        spectrum(phantom, 5, boundary="dirichlet")
    with pytest.raises(ValueError, match="boundary must be one of"):
        spectrum(phantom, 5, boundary="robin")
    with pytest.raises(ValueError, match="dirichlet must list vertex indices"):
        eigensolve(ops.stiffness, ops.mass, 5, dirichlet=[phantom.n_vertices])
    with pytest.raises(ValueError, match="dirichlet must list vertex indices"):
        eigensolve(ops.stiffness, ops.mass, 5, dirichlet=[])


def test_dirichlet_zero_eigenvalue_refused():
    """Two squares, only one of them held on its boundary: the other keeps a constant mode."""
    import scipy.sparse as sp

    from carpalspec import SolverError, boundary_vertices

    square = unit_square(12)
    ops = laplace_beltrami(square.vertices, square.faces)
    L, M = sp.block_diag([ops.stiffness] * 2), sp.block_diag([ops.mass] * 2)
    with pytest.raises(SolverError, match="a part of the mesh holds none of them"):
        eigensolve(L, M, 5, dirichlet=boundary_vertices(square.faces))


@pytest.mark.parametrize("tol", [0.0, -1.0, float("nan"), 1.0, "1e-6"])
def test_tolerances_outside_the_range_are_refused(phantom, tol):
    """0, NaN and negative tolerances once ran the iteration to its 100 n bound."""
    ops = laplace_beltrami(phantom.vertices, phantom.faces)
    with pytest.raises(ValueError, match=r"tol must be a number in \[1e-14, 0.01\]"):
        eigensolve(ops.stiffness, ops.mass, 5, tol=tol)


def test_a_hopeless_iteration_ends_with_a_solver_error(monkeypatch):
    """The Lanczos loop is bounded by MAX_RESTARTS, not by 100 n steps (once: --tol 0 hung)."""
    from carpalspec import SolverError

    monkeypatch.setattr(eigen_module, "MIN_TOL", 0.0)  # let an unattainable tolerance through
    with pytest.raises(SolverError, match=f"did not converge to tol 1e-30 in {lanczos_module.MAX_RESTARTS} restarts"):
        spectrum(icosphere(3), 30, tol=1e-30)


def test_longest_cluster():
    assert lanczos_module.longest_cluster(np.array([1.0, 2.0, 3.0]), 1e-3) == 1
    assert lanczos_module.longest_cluster(np.array([1.0, 2.0, 2.0 + 1e-9, 2.0 + 2e-9, 5.0]), 1e-3) == 3
    assert lanczos_module.longest_cluster(np.array([0.0, 0.0]), 1e-3) == 2
    assert lanczos_module.longest_cluster(np.array([]), 1e-3) == 0


@pytest.mark.parametrize(("mesh", "blocks"), [(icosphere(4), [4, 8]), (bone_phantom(3), [4])], ids=["sphere", "bone"])
def test_block_four_and_the_wide_fallback(mesh, blocks, monkeypatch):
    """Block 4 solves a bone once; on an icosphere (5- and 7-fold eigenvalues among the first 31) a
    run of 4 equal Ritz values sends it to block 8, and every copy is found: the values equal the
    dense solver's (block 4 alone put the next eigenvalue in place of a fifth copy: error 0.5). The
    size rule is lifted so that these small meshes, which take block 8 by it, take block 4."""
    monkeypatch.setattr(lanczos_module, "BLOCK_MIN_VERTICES", 0)
    used = []
    real = lanczos_module._block_lanczos

    def spy(*args, block, **kwargs):
        used.append(block)
        return real(*args, block=block, **kwargs)

    monkeypatch.setattr(lanczos_module, "_block_lanczos", spy)
    monkeypatch.setattr(eigen_module, "DENSE_MAX", 0)  # the sparse path even on these small meshes
    ops = laplace_beltrami(mesh.vertices, mesh.faces)
    s = eigensolve(ops.stiffness, ops.mass, 30, vectors=False)
    assert used == blocks
    dense = scipy.linalg.eigh(ops.stiffness.toarray(), ops.mass.toarray(), eigvals_only=True)[1:31]
    # tol 1e-6 on the Ritz residual puts eigenvalues within ~tol^2 relative; 1e-9 leaves room.
    np.testing.assert_allclose(s.values, dense, rtol=1e-9)


@pytest.mark.parametrize(("n_vertices", "k", "block"), [(642, 30, 8), (10242, 30, 4), (10242, 100, 8)])
def test_the_block_follows_the_size_rule(n_vertices, k, block, monkeypatch):
    """Block 4 where the solves dominate (large meshes, moderate k), block 8 elsewhere (measured)."""
    used = []
    solved = np.zeros((n_vertices, 2))  # what the spy returns: only the block chosen is under test
    monkeypatch.setattr(lanczos_module, "_block_lanczos", lambda *a, block, **kw: used.append(block) or solved)
    L = sp.identity(n_vertices, format="csr")
    monkeypatch.setattr(lanczos_module, "longest_cluster", lambda values, gap: 1)
    lanczos_module.lanczos_pairs(L, L, k + 1, None, tol=1e-6, name="m")
    assert used == [block]


def test_without_either_cholesky_wheel_superlu_takes_over():
    """The permissive route of the README: with sksparse-minimal and cholespy not importable (never
    installed, or uninstalled for their GPL CHOLMOD Supernodal module), ``spectrum`` factorises with
    scipy's SuperLU and finds the same eigenvalues (1e-9 relative: the solver tolerance's order)."""
    import subprocess
    import sys

    script = (
        "import sys\n"
        "class Block:\n"
        "    def find_spec(self, name, path=None, target=None):\n"
        "        if name.split('.')[0] in ('sksparse_minimal', 'cholespy'): raise ImportError(name)\n"
        "sys.meta_path.insert(0, Block())\n"
        "import carpalspec as cs\n"
        "from carpalspec.phantoms import icosphere\n"
        "s = cs.spectrum(icosphere(3), 8)\n"
        "print(s.backend, *s.values)\n"
    )
    out = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, check=True).stdout.split()
    from carpalspec import spectrum
    from carpalspec.phantoms import icosphere

    assert out[0] == "superlu"
    np.testing.assert_allclose([float(x) for x in out[1:]], spectrum(icosphere(3), 8).values, rtol=1e-9)


def test_the_norms_of_the_backward_errors_equal_scipys():
    """The row sums of magnitudes come from the CSC arrays (bincount over row indices) instead of a
    second matrix ``abs(A)``: equal to scipy's sums to rounding (bincount adds in another order),
    and ``_norm1`` of a symmetric matrix, with negative entries, is its largest column sum."""
    from carpalspec.spectral._factor import _norm1, _row_sums_of_magnitudes

    rng = np.random.default_rng(5)
    A = sp.random(300, 300, density=0.03, random_state=6, data_rvs=lambda k: rng.standard_normal(k)).tocsc()
    np.testing.assert_allclose(_row_sums_of_magnitudes(A), np.asarray(abs(A).sum(axis=1)).ravel(), rtol=1e-14)
    S = (A + A.T).tocsc()
    assert _norm1(S) == pytest.approx(float(abs(S).sum(axis=0).max()), rel=1e-14)


def test_the_next_check_comes_after_a_third_of_the_extrapolated_steps():
    """Residual 1e-2 then 1e-3 a step later: a tenth a step, 3 more steps to 1e-6, so the next
    step is checked; 2e-3 then 1e-3: half a step, 10 more, so 3 steps on. No history or no
    decrease: the next step."""
    from carpalspec.spectral._lanczos import _next_check

    assert _next_check(92, 1e-3, (88, 1e-2), 1e-6, 4) == 96
    assert _next_check(92, 1e-3, (88, 2e-3), 1e-6, 4) == 104
    assert _next_check(92, 1e-3, (84, 4e-3), 1e-6, 4) == 104  # two steps apart: the same rate
    assert _next_check(92, 1e-3, None, 1e-6, 4) == 96
    assert _next_check(92, 1e-3, (88, 1e-3), 1e-6, 4) == 96


@pytest.mark.parametrize(
    ("mesh", "k"), [(bone_phantom(0, level=5), 30), (bone_phantom(1, level=5), 60), (fibonacci_sphere(3000), 100)]
)
def test_fewer_convergence_checks_stop_where_every_step_checked(mesh, k, monkeypatch):
    """The checks skipped by the extrapolation are checks that would have failed: on these meshes
    (10k vertices, block 4; 3k, block 8 with a restart) the iteration stops at the same step as with
    a check on every step, so the eigenvalues are the same bits, with fewer dense eighs."""
    ops = laplace_beltrami(mesh.vertices, mesh.faces)
    eighs = []
    real_eigh = np.linalg.eigh

    def counted(a, *args, **kwargs):
        eighs.append(a.shape[0])
        return real_eigh(a, *args, **kwargs)

    monkeypatch.setattr(lanczos_module.np.linalg, "eigh", counted)
    skipping = eigensolve(ops.stiffness, ops.mass, k, vectors=False)
    # Only the checks' eighs are larger than 2k: they start at nwant + 10 sqrt(nwant) (block 4) or
    # + 16 sqrt(nwant) (block 8); Cholesky-QR's are block-sized and the purification's k + 1.
    skipped = len([n for n in eighs if n > 2 * k])
    eighs.clear()
    monkeypatch.setattr(lanczos_module, "_next_check", lambda done, worst, last, tol, b: done + b)
    every = eigensolve(ops.stiffness, ops.mass, k, vectors=False)
    assert np.array_equal(skipping.values, every.values)
    assert skipped < len([n for n in eighs if n > 2 * k])


def test_the_basis_grows_to_its_capacity_keeping_its_columns():
    M = sp.identity(50, format="csc")
    basis = lanczos_module._Basis(50, 8, 20, M)
    blocks = [np.asfortranarray(np.random.default_rng(i).standard_normal((50, 4))) for i in range(4)]
    for block in blocks[:2]:
        basis.append(block)
    assert basis.Q.shape == (50, 8)  # the expected room, not the capacity
    for block in blocks[2:]:
        basis.append(block)
    assert basis.Q.shape == (50, 20)
    assert np.array_equal(basis.Q[:, : basis.d], np.hstack(blocks))


def _basis_growths(monkeypatch):
    grown = []
    real = lanczos_module._Basis.append

    def append(self, W):
        before = self.Q.shape[1]
        real(self, W)
        if self.Q.shape[1] != before:
            grown.append((before, self.Q.shape[1]))

    monkeypatch.setattr(lanczos_module._Basis, "append", append)
    return grown


def test_bones_converge_within_the_basis_first_room(monkeypatch):
    """The basis is sized for where bones converge (see _Basis: a larger array costs page faults on
    every call at 25k vertices); a 10k-vertex bone at k = 30 (block 4) never grows it."""
    grown = _basis_growths(monkeypatch)
    mesh = bone_phantom(0, level=5)
    spectrum(mesh, 30, vectors=False)
    assert grown == []


@pytest.mark.parametrize(("mesh", "k"), [(bone_phantom(0, level=5), 30), (fibonacci_sphere(3000), 100)])
def test_a_grown_basis_gives_the_same_bits(mesh, k, monkeypatch):
    """Started with room for 12 columns, the basis grows early (block 4 after three blocks, block 8
    after one; the 3k sphere restarts too), and the pairs are the same bits as with the whole
    capacity from the start: growing copies the columns and changes no arithmetic."""
    ops = laplace_beltrami(mesh.vertices, mesh.faces)
    real = lanczos_module._Basis.__init__

    def room(expected):
        def init(self, n, _expected, capacity, M):
            real(self, n, expected(capacity), capacity, M)

        return init

    grown = _basis_growths(monkeypatch)
    monkeypatch.setattr(lanczos_module._Basis, "__init__", room(lambda capacity: 12))
    early = eigensolve(ops.stiffness, ops.mass, k)
    assert grown and grown[0][0] == 12
    monkeypatch.setattr(lanczos_module._Basis, "__init__", room(lambda capacity: capacity))
    whole = eigensolve(ops.stiffness, ops.mass, k)
    assert np.array_equal(early.values, whole.values)
    assert np.array_equal(early.vectors, whole.vectors)


def test_the_solve_runs_on_one_blas_thread_unless_told_otherwise(phantom, monkeypatch):
    """spectrum() solves on one BLAS thread by default (the numbers the study's and the command line's
    processes give), on the caller's setting with threads=None, on N with threads=N."""
    from threadpoolctl import threadpool_info, threadpool_limits

    seen = []
    solve = eigen_module._solve_checked

    def recording(*args, **kwargs):
        seen.append({i["num_threads"] for i in threadpool_info() if i["user_api"] == "blas"})
        return solve(*args, **kwargs)

    monkeypatch.setattr(eigen_module, "_solve_checked", recording)
    with threadpool_limits(limits=2, user_api="blas"):
        one = spectrum(phantom, 5)
        callers = spectrum(phantom, 5, threads=None)
        two = spectrum(phantom, 5, threads=2)
    assert seen == [{1}, {2}, {2}]
    np.testing.assert_allclose(one.values, callers.values, rtol=1e-12)  # the BLAS adds in another order
    np.testing.assert_allclose(two.values, callers.values, rtol=1e-12)
    for bad in (0, -1, 1.5, "2"):
        with pytest.raises(ValueError, match="threads must be None or an integer >= 1"):
            spectrum(phantom, 5, threads=bad)


LEAK_SCRIPT = """
import gc, sys
import numpy as np, scipy.sparse as sp
import carpalspec.spectral._factor as factor_module
from carpalspec.phantoms import bone_phantom
from carpalspec.spectral import laplace_beltrami

def resident_mb():
    with open("/proc/self/status") as f:
        return next(int(line.split()[1]) for line in f if line.startswith("VmRSS")) / 1024

mesh = bone_phantom(1, level=5)  # 10242 vertices
ops = laplace_beltrami(mesh.vertices, mesh.faces)
K = sp.csc_matrix(ops.stiffness + ops.mass / ops.area)
make = factor_module._cholmod_solver
if make(K) is None:
    sys.exit(3)
block = np.ones((K.shape[0], 4))
for _ in range(10):  # the allocator's and the library's own first allocations
    make(K)(block)
gc.collect()
before = resident_mb()
for _ in range(100):
    make(K)(block)
gc.collect()
print(resident_mb() - before)
"""


@pytest.mark.skipif(not Path("/proc/self/status").is_file(), reason="reads the resident size from /proc (Linux)")
@pytest.mark.xfail(
    strict=True,
    reason="upstream: sksparse-minimal 0.3 (and cholespy 2.2) keep the dense workspace of a factor's first solve "
    "(n x columns doubles) when the factor is freed; see the benchmarks page. When this passes, the leak is fixed.",
)
def test_a_factor_and_its_solve_leave_no_memory_behind():
    """The CHOLMOD backend's memory per factorisation, measured in a fresh process (memory other tests
    freed would hide the growth): 100 factors of a 10k-vertex bone's matrix, each solving one block of
    4, may leave at most 5 MB (n x 4 doubles, 0.33 MB, were kept of each)."""
    import subprocess
    import sys

    done = subprocess.run([sys.executable, "-c", LEAK_SCRIPT], capture_output=True, text=True, timeout=300)
    if done.returncode == 3:
        pytest.skip("sksparse-minimal is not installed: the CHOLMOD backend is not used")
    assert done.returncode == 0, done.stderr
    # 5 MB: the allocator's own growth over 100 factors (glibc keeps freed chunks in its arenas), a tenth
    # of the 33 MB the kept workspaces add.
    assert float(done.stdout) < 5
