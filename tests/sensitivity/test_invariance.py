"""Exact invariances of the GPS (the paper's section 2.4.1 experiment) on generated and real bones."""

import numpy as np
import pytest
from conftest import CLEAN_BONES

from carpalspec import gps_signature, load_mesh, nmse, repair, spectrum
from carpalspec.sensitivity.invariance import invariance_experiment, rotation_matrix, transformed_copies

# The GPS of a rigidly moved or scaled copy differs only by rounding in the
# operators (~1e-16) and the Ritz tolerance (eigenvalues to ~1e-11
# relative), so NMSE ~1e-22 or less: 1e-12 is the bound.
EXACT_NMSE = 1e-12


def test_transform_list_matches_the_paper(phantom):
    copies = list(transformed_copies(phantom, units="mm"))
    kinds = [c[0] for c in copies]
    assert kinds.count("scale") == 3 and kinds.count("rotate") == 21 and kinds.count("translate") == 12
    assert sorted({c[2] for c in copies if c[0] == "translate"}) == [-50.0, -20.0, 20.0, 50.0]
    # In metres the 50 mm translation is 0.05.
    moved = [c[3] for c in transformed_copies(phantom, units="m") if c[0] == "translate" and c[2] == 50.0]
    np.testing.assert_allclose(moved[0].vertices - phantom.vertices, [[0.05, 0, 0]] * phantom.n_vertices)


def test_rotation_matrix_is_a_rotation():
    for axis in range(3):
        R = rotation_matrix(axis, 30)
        np.testing.assert_allclose(R @ R.T, np.eye(3), atol=1e-15)
        assert np.linalg.det(R) == pytest.approx(1.0)


def test_invariance_on_a_generated_shape(phantom):
    rows = invariance_experiment(phantom, 30, units="mm")
    worst = max(rows, key=lambda r: r.nmse)
    assert worst.nmse <= EXACT_NMSE, worst


@pytest.mark.parametrize("bone", ["trapezium", "hamate"])  # the bones of the paper's experiment
def test_invariance_on_real_bones(shared_meshes, bone):
    rows = invariance_experiment(load_mesh(shared_meshes / f"{bone}.stl"), 30)
    worst = max(rows, key=lambda r: r.nmse)
    assert worst.nmse <= EXACT_NMSE, worst


@pytest.mark.parametrize("bone", CLEAN_BONES + ("pisiform",))
def test_real_rigid_pose_pairs(shared_meshes, bone):
    """<bone>.stl and arm_r_<bone>.stl: the same triangles in another pose (float32-rounded)."""
    a = load_mesh(shared_meshes / f"{bone}.stl")
    b = load_mesh(shared_meshes / f"arm_r_{bone}.stl")
    if bone == "pisiform":  # the defective one: compare the repaired surfaces
        a, b = repair(a).mesh, repair(b).mesh
    # The float32 rounding of the moved copy perturbs vertices by ~1e-6 m
    # (shared/meshes/README.md): NMSE ~1e-11; 1e-9 is the bound.
    error = nmse(gps_signature(spectrum(a, 30, vectors=False)), gps_signature(spectrum(b, 30, vectors=False)))
    assert error <= 1e-9


def test_units_rejected(phantom):
    with pytest.raises(ValueError, match="units must be"):
        list(transformed_copies(phantom, units="inch"))
