"""The anisotropic operators: exact identities, a sphere's exact spectrum, invariances, LaPy's assembly."""

import math

import numpy as np
import pytest
import scipy.sparse as sp
from conftest import SHARED

from carpalspec import Mesh, load_mesh, spectrum, surface_area
from carpalspec.errors import SolverError
from carpalspec.mesh.curvature import face_frames
from carpalspec.phantoms import bone_phantom, icosphere
from carpalspec.spectral import Anisotropy, anisotropic_stiffness, laplace_beltrami
from carpalspec.spectral.anisotropy import face_diffusion, psi_values
from carpalspec.spectral.operators import cotan_and_full_mass

SETTINGS = [
    Anisotropy(),
    Anisotropy(alpha=2.0, psi="exp", theta=0.7),
    Anisotropy(alpha=1.5, curvature="mean", estimator="tensor", smoothing=0.1),
    Anisotropy(alpha=1.0, estimator="tensor", smoothing=0.0),
]
IDS = ["default", "exp-theta", "mean-tensor", "unsmoothed"]


def relative(A, B) -> float:
    return float(abs(A - B).max() / abs(B).max())


def tangent_frame(points: np.ndarray, rng) -> tuple[np.ndarray, np.ndarray]:
    """A random orthonormal tangent frame of the unit sphere at each point."""
    n = points / np.linalg.norm(points, axis=1, keepdims=True)
    a = np.cross(n, rng.standard_normal(3))
    a /= np.linalg.norm(a, axis=1, keepdims=True)
    return a, np.cross(n, a)


def test_identity_tensor_is_the_cotangent_stiffness(phantom):
    """d1 = d2 = 1 in any frame: the FEM core equals libigl's cotangent formula. 1e-12 of the
    largest entry: the two sum the same products in another order (observed 1e-15)."""
    V, F = phantom.vertices, phantom.faces
    L, _ = cotan_and_full_mass(V, F)
    u, v, _ = face_frames(V, F)
    for e1 in (u, v, (u + v) / math.sqrt(2)):
        assert relative(anisotropic_stiffness(V, F, e1, 1.0, 1.0), L) < 1e-12


@pytest.mark.parametrize("settings", SETTINGS, ids=IDS)
def test_alpha_zero_is_the_cotangent_stiffness_exactly(phantom, settings):
    from dataclasses import replace

    V, F = phantom.vertices, phantom.faces
    ops = laplace_beltrami(V, F, stiffness="anisotropic", anisotropy=replace(settings, alpha=0))
    L, M = cotan_and_full_mass(phantom.vertices, phantom.faces)
    assert (ops.stiffness != L).nnz == 0 and (ops.mass != M).nnz == 0
    assert ops.diffusion is None


@pytest.mark.parametrize("settings", SETTINGS, ids=IDS)
def test_symmetric_rows_sum_to_zero_one_zero_mode(settings):
    mesh = bone_phantom(2, level=2)
    ops = laplace_beltrami(mesh.vertices, mesh.faces, stiffness="anisotropic", anisotropy=settings)
    K = ops.stiffness.toarray()
    # Exactly symmetric: each face adds one value to (i, j) and (j, i); rows sum to rounding.
    assert np.array_equal(K, K.T)
    assert np.abs(K.sum(axis=1)).max() < 1e-13 * np.abs(K).max()
    values = np.linalg.eigvalsh(K)
    # One zero mode (rounding of a matrix of norm ~1e1), every other eigenvalue clearly positive.
    assert abs(values[0]) < 1e-12 * values[-1] and values[1] > 1e-6 * values[-1]


@pytest.mark.parametrize("kind", ["principal", "mean"])
@pytest.mark.parametrize("psi", ["inverse", "exp"])
def test_sphere_with_exact_curvature_scales_every_eigenvalue(kind, psi):
    """On a round sphere of radius R every direction has curvature 1/R: D = psi(c / R) I, so each
    eigenvalue is the cotangent one times psi(c / R). 1e-12 relative: the two solves differ only by
    that factor (observed 4e-15)."""
    R, rng = 2.5, np.random.default_rng(3)
    mesh = Mesh(icosphere(3).vertices * R, icosphere(3).faces, "sphere")
    d1, d2 = tangent_frame(mesh.vertices, rng)
    curvature = (d1, d2, np.full(len(d1), 1 / R), np.full(len(d1), 1 / R))
    settings = Anisotropy(alpha=0.8, curvature=kind, psi=psi, theta=float(rng.uniform(0, math.pi)))
    iso = spectrum(mesh, 12, tol=1e-12)
    aniso = spectrum(mesh, 12, tol=1e-12, stiffness="anisotropic", anisotropy=settings, curvature=curvature)
    c = math.sqrt(iso.area / (4 * math.pi))
    factor = psi_values(psi, 0.8, np.array(c / R))
    assert np.abs(aniso.values / (iso.values * factor) - 1).max() < 1e-12
    assert aniso.anisotropy.estimator == "given" and "estimator=given" in aniso.operator


def rigid(V, rng, *, mirror=False, scale=1.0):
    R = np.linalg.qr(rng.standard_normal((3, 3)))[0]
    R *= np.sign(np.linalg.det(R)) * (-1 if mirror else 1)
    return scale * V @ R.T + rng.standard_normal(3) * 40


@pytest.mark.parametrize("settings", SETTINGS, ids=IDS)
def test_rigid_motion_mirror_and_scale_leave_lambda_area_unchanged(settings):
    """lambda * A to 1e-10 under rotation + translation, a mirror image (faces reversed to keep them
    outward) and scaling by 1e-3 and 250 (millimetres to metres and back): every length of the
    operator is a multiple of c. A frame turned by theta is chiral: the mirror image's operator is
    the original's at -theta. Observed: 1e-13."""
    from dataclasses import replace

    rng = np.random.default_rng(11)
    mesh = bone_phantom(4, level=3)
    turned = {sign: replace(settings, theta=sign * settings.theta) for sign in (1, -1)}
    reference = {
        sign: spectrum(mesh, 15, tol=1e-12, stiffness="anisotropic", anisotropy=a) for sign, a in turned.items()
    }
    for mirror, scale in ((False, 1.0), (True, 1.0), (False, 1e-3), (True, 250.0)):
        faces = mesh.faces[:, ::-1] if mirror else mesh.faces
        moved = Mesh(rigid(mesh.vertices, rng, mirror=mirror, scale=scale), faces, "moved")
        other = spectrum(moved, 15, tol=1e-12, stiffness="anisotropic", anisotropy=settings)
        ref = reference[-1 if mirror else 1]
        assert np.abs(other.values * other.area / (ref.values * ref.area) - 1).max() < 1e-10, (mirror, scale)


def test_a_scale_in_mesh_units_depends_on_size():
    """The LaPy convention (c in the mesh's units): the GPS then changes with size, and says so."""
    with pytest.warns(UserWarning, match="depend on each bone's size"):
        settings = Anisotropy(alpha=1.0, scale=1.0)
    assert settings.size_dependent and not Anisotropy().size_dependent
    mesh = bone_phantom(4, level=2)
    big = Mesh(mesh.vertices * 3, mesh.faces, "big")
    a, b = (spectrum(m, 5, stiffness="anisotropic", anisotropy=settings) for m in (mesh, big))
    assert np.abs(a.values * a.area / (b.values * b.area) - 1).max() > 1e-3


def test_signs_and_order_of_the_principal_directions_change_nothing():
    """Random sign flips of PD1, PD2, and swapping the two with their curvatures, give the same
    stiffness: tensors are averaged, never directions. 1e-13: rounding of the averages."""
    rng = np.random.default_rng(5)
    mesh = Mesh(icosphere(3).vertices * np.array([1.0, 0.7, 0.45]), icosphere(3).faces, "ellipsoid")
    d1, d2 = tangent_frame(mesh.vertices, rng)
    k1, k2 = rng.uniform(0.5, 3, len(d1)), rng.uniform(-1, 0.5, len(d1))

    def stiffness(curvature):
        return laplace_beltrami(
            mesh.vertices, mesh.faces, stiffness="anisotropic", anisotropy=Anisotropy(alpha=1.3), curvature=curvature
        ).stiffness

    reference = stiffness((d1, d2, k1, k2))
    flips = rng.choice([-1.0, 1.0], size=(2, len(d1), 1))
    assert relative(stiffness((d1 * flips[0], d2 * flips[1], k1, k2)), reference) < 1e-13
    assert relative(stiffness((d2, d1, k2, k1)), reference) < 1e-13


def test_theta_quarter_turn_swaps_the_diffusivities(phantom):
    """Rotating e1 by pi/2 about the normal is the same tensor with d1 and d2 swapped (1e-13)."""
    V, F = phantom.vertices, phantom.faces
    u, v, n = face_frames(V, F)
    d1, d2 = np.linspace(0.2, 1.0, len(F)), np.linspace(1.0, 0.3, len(F))
    assert relative(anisotropic_stiffness(V, F, v, d1, d2), anisotropic_stiffness(V, F, u, d2, d1)) < 1e-13


def ellipsoid_curvature(V, axes):
    """Exact principal curvatures and directions of the ellipsoid at points on it."""
    a, b, c = axes
    g = V / np.array(axes) ** 2  # the gradient of the implicit function, along the normal
    n = g / np.linalg.norm(g, axis=1, keepdims=True)
    s = (g**2).sum(1)
    K = 1 / (a * a * b * b * c * c * s**2)
    H = np.abs((V**2).sum(1) - a * a - b * b - c * c) / (2 * a * a * b * b * c * c * s**1.5)
    root = np.sqrt(np.maximum(H * H - K, 0))
    # Directions: eigenvectors of the shape operator P Hess P / |g|, Hess = diag(2 / axes^2).
    P = np.eye(3) - np.einsum("ni,nj->nij", n, n)
    S = P @ np.diag(1 / np.array(axes) ** 2) @ P / np.sqrt(s)[:, None, None]
    w, vec = np.linalg.eigh(S)
    order = np.argsort(-np.abs(w), axis=1)[:, :2]
    pick = np.take_along_axis(vec, order[:, None, :], axis=2)
    return pick[:, :, 0], pick[:, :, 1], H + root, H - root


def test_eigenvalues_converge_as_an_ellipsoid_is_refined():
    """642 to 10k vertices with the exact curvature, and with the default estimator: the distance
    to the finest mesh's lambda * A falls at each refinement (linear FEM: about 4x per level)."""
    axes = (1.0, 0.7, 0.45)
    by_kind = {"exact": [], "estimated": []}
    for level in (3, 4, 5):
        sphere = icosphere(level)
        direction = sphere.vertices / np.linalg.norm(sphere.vertices, axis=1, keepdims=True)
        V = direction / np.sqrt(((direction / np.array(axes)) ** 2).sum(1, keepdims=True))  # on the ellipsoid
        mesh = Mesh(V, sphere.faces, f"ellipsoid {level}")
        exact = spectrum(mesh, 10, stiffness="anisotropic", curvature=ellipsoid_curvature(V, axes))
        estimated = spectrum(mesh, 10, stiffness="anisotropic")
        by_kind["exact"].append(exact.values * exact.area)
        by_kind["estimated"].append(estimated.values * estimated.area)
    for kind, (coarse, middle, fine) in by_kind.items():
        far, near = np.abs(coarse / fine - 1).max(), np.abs(middle / fine - 1).max()
        assert near < far / 2, (kind, far, near)


def test_equals_lapy_assembly_on_the_same_frames(phantom):
    """LaPy's anisotropic FEM (its per-face frame u1 = min, u2 = max curvature, the diagonal
    aniso_mat acting on the edge components along u1, u2) is ours with e1 = u1, d1 acting along
    u1 on the gradient: d1 = aniso_mat[:, 1], d2 = aniso_mat[:, 0]. 1e-12 of the largest entry."""
    lapy = pytest.importorskip("lapy")
    from lapy import Solver, TriaMesh

    V, F = phantom.vertices, phantom.faces
    tria = TriaMesh(V, F)
    u1, u2, c1, c2 = tria.curvature_tria(smoothit=3)
    aniso = np.column_stack([np.exp(-0.7 * np.abs(c2)), np.exp(-0.7 * np.abs(c1))])
    A, _ = Solver._fem_tria_aniso(tria, u1, u2, aniso)
    ours = anisotropic_stiffness(V, F, u1, aniso[:, 1], aniso[:, 0])
    assert relative(ours, sp.csc_matrix(A)) < 1e-12
    assert lapy.__version__  # the peer ran


def test_degenerate_faces_and_bad_frames_are_refused_by_name(phantom):
    V, F = phantom.vertices.copy(), phantom.faces
    u, _, n = face_frames(V, F)
    with pytest.raises(SolverError, match="bone: face 3 has a direction e1 that is not a unit vector in its plane"):
        anisotropic_stiffness(V, F, np.where(np.arange(len(F))[:, None] == 3, n, u), 1.0, 1.0, name="bone")
    d = np.ones(len(F))
    d[7] = 0.0
    with pytest.raises(SolverError, match="face 7 has a diffusivity that is not finite and positive"):
        anisotropic_stiffness(V, F, u, d, 1.0)
    V[F[5, 2]] = V[F[5, 0]]  # face 5 collapses onto an edge
    with pytest.raises(SolverError, match="face 5 has zero area"):
        anisotropic_stiffness(V, F, np.nan_to_num(face_frames(V, F)[0]), 1.0, 1.0)


@pytest.mark.parametrize(
    "field, value",
    [("alpha", -0.1), ("alpha", math.nan), ("alpha", math.inf), ("theta", math.inf), ("smoothing", -1.0),
     ("scale", 0.0), ("scale", "volume"), ("scale", math.nan), ("psi", "gauss"), ("curvature", "gaussian"),
     ("estimator", "quadric"), ("rings", 1), ("rings", 2.5), ("alpha", True)],
)  # fmt: skip
def test_settings_out_of_range_are_refused(field, value):
    with pytest.raises(ValueError, match=f"Anisotropy: {field} must be"):
        Anisotropy(**{field: value})


def test_wrong_curvature_arrays_and_misplaced_settings_are_refused(phantom):
    n = len(phantom.vertices)
    with pytest.raises(ValueError, match=rf"bone: curvature must be PD1, PD2 of shape \({n}, 3\)"):
        spectrum(Mesh(phantom.vertices, phantom.faces, "bone"), 5, stiffness="anisotropic",
                 curvature=(np.zeros((3, 3)), np.zeros((3, 3)), np.zeros(3), np.zeros(3)))  # fmt: skip
    with pytest.raises(ValueError, match='need stiffness="anisotropic"'):
        spectrum(phantom, 5, anisotropy=Anisotropy())
    with pytest.raises(TypeError, match="anisotropy must be a carpalspec.spectral.Anisotropy"):
        spectrum(phantom, 5, stiffness="anisotropic", anisotropy={"alpha": 1})


def test_real_bones_diffusivities_stay_in_range(shared_meshes):
    """On every MyoSim carpal bone the default operator's diffusivities lie in (0, 1] and the
    dimensionless curvature c |k| stays below 20 (the figures the module's docstring quotes)."""
    for path in sorted(shared_meshes.glob("arm_r_*.stl")):
        mesh = load_mesh(path)
        L, M = cotan_and_full_mass(mesh.vertices, mesh.faces)
        d = face_diffusion(mesh.vertices, mesh.faces, Anisotropy(), surface_area(mesh), L, M)
        for x in (d.along, d.across):
            assert np.all((x > 0) & (x <= 1)), path.name
        assert np.abs(np.r_[d.k_max, d.k_min]).max() * d.scale < 20, path.name
    assert SHARED == shared_meshes
