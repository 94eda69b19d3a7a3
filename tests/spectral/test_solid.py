"""The solid spectrum: the unit ball's Neumann eigenvalues, LaPy's tetrahedral solver, the FEM
identities, exact invariances, the volume signature and the kernels of a solid."""

import numpy as np
import pytest
import scipy.optimize
import scipy.special

from carpalspec import MeshDefectError, gps_signature, shape_distance, spectrum
from carpalspec.mesh import check_tetrahedra
from carpalspec.spectral import heat_kernel_signature, shapedna, solid_spectrum, tetrahedral_operators
from carpalspec.volumes import kuhn_tetrahedra
from tests.conftest import icosphere

# Eigenvalues of two solves of the same cells in another pose or scale: the same sums in another
# rounding (observed 1e-13 at tol 1e-12); 1e-10 leaves room and fails at any real change.
EXACT_RTOL = 1e-10


def cube_ball(n: int, axes=(1.0, 1.0, 1.0)):
    """Kuhn tetrahedra of an n^3 grid of [-1, 1]^3 mapped onto the unit ball (x |x|_inf / |x|_2),
    optionally stretched to an ellipsoid."""
    corners, T = kuhn_tetrahedra(np.ones((n, n, n), dtype=bool))
    X = corners * (2.0 / n) - 1.0
    r2, rinf = np.linalg.norm(X, axis=1), np.abs(X).max(axis=1)
    scale = np.divide(rinf, r2, out=np.zeros_like(r2), where=r2 > 0)
    return X * scale[:, None] * np.asarray(axes), T


def ball_eigenvalues(count: int) -> np.ndarray:
    """The unit ball's Neumann eigenvalues with multiplicity: x^2 for the roots of j_l', 2l + 1 times."""
    values = []
    for order in range(8):
        f = lambda x, order=order: scipy.special.spherical_jn(order, x, derivative=True)  # noqa: E731
        grid = np.linspace(0.5, 12.0, 2000)
        signs = np.sign(f(grid))
        for a, b in zip(grid[:-1][signs[:-1] * signs[1:] < 0], grid[1:][signs[:-1] * signs[1:] < 0]):
            values += [scipy.optimize.brentq(f, a, b) ** 2] * (2 * order + 1)
    return np.sort(values)[:count]


def test_ball_reference_values():
    # The numbers: 4.333 three times, 11.17 five times, then 20.19 once (l = 0).
    ref = ball_eigenvalues(9)
    assert np.allclose(ref[:3], 4.3330, atol=1e-4) and np.allclose(ref[3:8], 11.1696, atol=1e-4)
    assert ref[8] == pytest.approx(20.1907, abs=1e-4)


def test_unit_ball_spectrum_converges_at_second_order():
    ref = ball_eigenvalues(9)
    errors = []
    for n in (8, 16):
        spec = solid_spectrum(tetrahedra=check_tetrahedra(*cube_ball(n)), k=9, tol=1e-10)
        errors.append(np.abs(spec.values / ref - 1))
    # Linear FEM: eigenvalue error O(h^2), so halving h divides it by ~4 (observed 3.66-3.85 for the
    # l = 1, 2 modes; the ninth, l = 0, sits 1% below seven l = 3 ones and its discrete value mixes).
    assert np.all(errors[1][:8] < errors[0][:8] / 3.5)
    # At n = 16 (4913 points): the first eight within 0.65-2.4% observed, the ninth 2.6%.
    assert errors[1][:8].max() < 0.03 and errors[1][8] < errors[0][8]
    # The mapped cube has the ball's volume to O(h^2) (0.5% at n = 16): V^(2/3) ~ (4 pi / 3)^(2/3).
    assert spec.volume == pytest.approx(4 * np.pi / 3, rel=0.01)
    assert spec.area == pytest.approx(4 * np.pi, rel=0.01)


def test_equals_lapy_tetmesh_solver():
    lapy = pytest.importorskip("lapy")
    solid = check_tetrahedra(*cube_ball(10, axes=(1.0, 1.3, 1.7)))
    ours = solid_spectrum(tetrahedra=solid, k=20, tol=1e-12)
    values, _ = lapy.Solver(lapy.TetMesh(np.array(solid.points), np.array(solid.tetrahedra)), lump=False).eigs(k=21)
    # The bound: the same linear FEM (stiffness, consistent mass); observed 2.5e-15.
    assert np.abs(values[1:] - ours.values).max() <= 1e-8 * ours.values.max()


def test_operator_identities():
    P, T = cube_ball(6, axes=(1.0, 1.3, 1.7))
    solid = check_tetrahedra(P, T)
    K, M, volume = tetrahedral_operators(solid.points, solid.tetrahedra)
    # Tolerances: sums of a few hundred products in double precision, each ~1e-16 relative.
    ones = np.ones(solid.n_points)
    scale = abs(K).sum(axis=1).max()
    assert np.abs(K @ ones).max() <= 1e-13 * scale  # constants are in the null space
    assert abs(K - K.T).max() == 0 and abs(M - M.T).max() == 0  # exactly symmetric
    assert M.sum() == pytest.approx(volume, rel=1e-14) and volume == pytest.approx(solid.volume, rel=1e-14)
    # Linear functions are in the FEM space: their energy is exactly |a|^2 V.
    a = np.array([0.3, -1.2, 0.7])
    f = solid.points @ a
    assert f @ (K @ f) == pytest.approx(a @ a * volume, rel=1e-12)


@pytest.fixture(scope="module")
def ellipsoid():
    solid = check_tetrahedra(*cube_ball(8, axes=(1.0, 1.3, 1.7)))
    return solid, solid_spectrum(tetrahedra=solid, k=12, tol=1e-12)


def test_rigid_motion_and_scaling_are_exact(ellipsoid):
    solid, base = ellipsoid
    angle = 0.7
    R = np.array([[np.cos(angle), -np.sin(angle), 0], [np.sin(angle), np.cos(angle), 0], [0, 0, 1]])
    for s in (1.0, 1e-3, 250.0):
        moved = s * solid.points @ R.T + np.array([12.0, -3.0, 40.0])
        spec = solid_spectrum(tetrahedra=(moved, solid.tetrahedra), k=12, tol=1e-12)
        assert np.abs(spec.values * s**2 / base.values - 1).max() <= EXACT_RTOL
        assert spec.volume == pytest.approx(base.volume * s**3, rel=1e-12)  # a sum of 3k cell volumes, rounded
        scaled = spec.values * spec.volume ** (2 / 3)  # lambda V^(2/3): exactly scale-invariant
        assert np.abs(scaled / (base.values * base.volume ** (2 / 3)) - 1).max() <= EXACT_RTOL
        assert np.abs(gps_signature(spec).values / gps_signature(base).values - 1).max() <= EXACT_RTOL
        # The same vectors, scaled by s^(-3/2) (M-orthonormal), up to sign: the ellipsoid's mirror
        # symmetries make the third moments that fix the signs vanish.
        a, b = spec.vectors * s**1.5, base.vectors
        sign = np.sign(np.einsum("ij,ij->j", a, b))
        assert np.abs(a * sign - b).max() <= 1e-6 * np.abs(b).max()


def test_volume_signature_and_its_provenance(ellipsoid):
    solid, spec = ellipsoid
    assert spec.domain == "solid" and spec.stiffness == "tetrahedral" and spec.volume == pytest.approx(solid.volume)
    assert spec.points is solid.points and spec.tetrahedra is solid.tetrahedra
    signature = gps_signature(spec)
    # The same formula, evaluated once more: equal to the last bit or two.
    assert np.allclose(signature.values, 1 / np.sqrt(spec.values * spec.volume ** (2 / 3)), rtol=1e-15)
    assert signature.volume == spec.volume
    assert np.allclose(shapedna(spec, "volume"), spec.values * spec.volume ** (2 / 3), rtol=1e-15)
    surface = gps_signature(spectrum(icosphere(3), 12))
    with pytest.raises(ValueError, match="stiffness tetrahedral vs cotan"):
        shape_distance(signature, surface)


def test_heat_kernel_of_a_solid_holds_its_constant_mode(ellipsoid):
    _, spec = ellipsoid
    late = heat_kernel_signature(spec, [1e4 / spec.values[0]])
    assert np.allclose(late, 1.0 / spec.volume, rtol=1e-12)  # the solid's constant mode is 1/sqrt(V), not 1/sqrt(A)
    t = 0.5 / spec.values[0]
    direct = 1.0 / spec.volume + np.square(spec.vectors) @ np.exp(-spec.values * t)
    assert np.allclose(heat_kernel_signature(spec, [t])[:, 0], direct, rtol=1e-14)  # the same sum in another order


def test_needs_a_surface_or_tetrahedra():
    with pytest.raises(TypeError, match="needs a closed surface"):
        solid_spectrum(k=5)
    with pytest.raises(TypeError, match="TetMesh, a pyvista.UnstructuredGrid"):
        solid_spectrum(tetrahedra="cells.vtu", k=5)
    with pytest.raises(MeshDefectError, match=r"tetrahedra must be an \(m, 4\) integer array"):
        solid_spectrum(tetrahedra=(np.zeros((4, 3)), np.zeros((1, 3), dtype=int)), k=1)


def test_unstructured_grid_in(ellipsoid):
    pv = pytest.importorskip("pyvista")
    solid, spec = ellipsoid
    grid = pv.UnstructuredGrid({pv.CellType.TETRA: np.array(solid.tetrahedra)}, np.array(solid.points))
    assert np.array_equal(solid_spectrum(tetrahedra=grid, k=12, tol=1e-12).values, spec.values)
    mixed = grid.merge(pv.Cube().triangulate().cast_to_unstructured_grid())
    with pytest.raises(TypeError, match="tetrahedra only"):
        solid_spectrum(tetrahedra=mixed, k=5)


def test_write_vtu_opens_with_the_eigenfunctions_on_the_tetrahedra(ellipsoid, tmp_path):
    pv = pytest.importorskip("pyvista")
    from carpalspec.spectral import write_vtu

    solid, spec = ellipsoid
    hks = heat_kernel_signature(spec, [1.0, 2.0])
    path = write_vtu(tmp_path / "solid.vtu", spec, signatures={"hks": hks})
    grid = pv.read(path)
    assert grid.n_points == solid.n_points and set(grid.cells_dict) == {pv.CellType.TETRA}
    assert np.array_equal(grid.cells_dict[pv.CellType.TETRA], solid.tetrahedra)
    assert np.array_equal(grid.point_data["phi_3"], spec.vectors[:, 2])
    assert np.array_equal(grid.point_data["hks_2"], hks[:, 1])
    assert grid.field_data["volume"][0] == spec.volume and str(grid.field_data["stiffness"][0]) == "tetrahedral"
    with pytest.raises(ValueError, match=r"written as \.vtu"):
        write_vtu(tmp_path / "solid.vtp", spec)
    with pytest.raises(ValueError, match="not a solid's spectrum"):
        write_vtu(tmp_path / "surface.vtu", spectrum(icosphere(2), 5))
    with pytest.raises(ValueError, match="without eigenvectors"):
        write_vtu(tmp_path / "novectors.vtu", solid_spectrum(tetrahedra=solid, k=3, vectors=False))
    assert sorted(p.name for p in tmp_path.iterdir()) == ["solid.vtu"]  # nothing else written
