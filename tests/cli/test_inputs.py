"""Every mesh a user holds works in every public function: Mesh, pyvista PolyData (triangulated
on the way in), trimesh-like objects with .vertices and .faces, and (V, F) pairs."""

import types

import numpy as np
import pytest

from carpalspec import Mesh, as_mesh, check_mesh, repair, spectrum, surface_area
from carpalspec.io import load_mesh, save_mesh
from carpalspec.mesh import to_polydata
from carpalspec.phantoms import bone_phantom
from carpalspec.sensitivity.invariance import invariance_experiment
from carpalspec.sensitivity.tessellation import robustness_study
from carpalspec.spectral.reconstruct import eigenbasis
from carpalspec.viz.render import render_bone


@pytest.fixture(scope="module")
def bone():
    return bone_phantom(4, level=3)


def _forms(bone):
    V, F = np.asarray(bone.vertices), np.asarray(bone.faces)
    return {
        "Mesh": bone,
        "PolyData": to_polydata(bone),
        "trimesh-like": types.SimpleNamespace(vertices=V, faces=F),
        "(V, F) tuple": (V, F),
        "[V, F] list": [V.tolist(), F.tolist()],
    }


FORMS = ["Mesh", "PolyData", "trimesh-like", "(V, F) tuple", "[V, F] list"]


@pytest.mark.parametrize("form", FORMS)
def test_spectrum_check_repair_and_area_take_every_form(bone, form):
    obj = _forms(bone)[form]
    reference = spectrum(bone, 10).values
    np.testing.assert_array_equal(spectrum(obj, 10).values, reference)  # the same arrays in, bit for bit
    report = check_mesh(obj)
    assert report.ok and report.n_vertices == bone.n_vertices and report.area == check_mesh(bone).area
    np.testing.assert_array_equal(repair(obj).mesh.faces, repair(bone).mesh.faces)
    assert surface_area(obj) == surface_area(bone)


@pytest.mark.parametrize("form", FORMS)
def test_eigenbasis_invariance_and_robustness_take_every_form(bone, form):
    obj = _forms(bone)[form]
    assert eigenbasis(obj, K=8).reconstruction_error()[-1] == eigenbasis(bone, K=8).reconstruction_error()[-1]
    rows = invariance_experiment(obj, 5)
    assert max(r.nmse for r in rows) < 1e-12  # exact invariance, as for a Mesh
    study, failures = robustness_study(obj, 5, reductions=(0.5,), variants={"cotan": {}})
    assert not failures and [r.reduction for r in study] == [0.0, 0.5]


def test_render_bone_takes_a_polydata(bone, tmp_path):
    path = render_bone(to_polydata(bone), tmp_path / "bone.png", modes=(1, 2), recon=(5,))
    assert path.stat().st_size > 1000


def test_save_mesh_takes_a_pair(bone, tmp_path):
    save_mesh(tmp_path / "b.ply", (bone.vertices, bone.faces))
    np.testing.assert_array_equal(load_mesh(tmp_path / "b.ply").faces, bone.faces)


def test_polydata_with_quads_and_strips_is_triangulated_with_a_warning():
    import pyvista as pv

    cube = pv.Cube().clean()  # 6 quads
    with pytest.warns(UserWarning, match="6 polygons and 0 triangle strips.*12 triangles"):
        mesh = as_mesh(cube, name="cube")
    assert mesh.n_faces == 12 and check_mesh(mesh).ok and mesh.name == "cube"
    sphere = pv.Sphere()
    strips = sphere.strip()
    assert strips.n_strips > 0 and strips.faces.size == 0
    with pytest.warns(UserWarning, match="triangle strips"):
        mesh = as_mesh(strips)
    assert mesh.n_faces == sphere.n_cells  # no triangle lost (VTK's reader of a file lost them: issue 13)
    np.testing.assert_allclose(surface_area(mesh), sphere.area, rtol=1e-12)


def test_other_pyvista_data_gives_its_surface():
    import pyvista as pv

    grid = pv.ImageData(dimensions=(3, 3, 3)).cast_to_unstructured_grid()
    with pytest.warns(UserWarning, match="24 polygons"):  # its surface is quads
        mesh = as_mesh(grid)
    assert check_mesh(mesh).closed and mesh.n_faces == 6 * 4 * 2


@pytest.mark.parametrize(
    "obj, message",
    [
        (42, "got int"),
        ({"vertices": 1}, "got dict"),
        ((np.zeros((3, 3)),), "got tuple"),
        ((np.zeros((3, 2)), np.array([[0, 1, 2]])), r"vertices must have shape \(n, 3\)"),
    ],
)
def test_other_objects_are_refused_saying_what_is_accepted(obj, message):
    with pytest.raises((TypeError, ValueError), match=message):
        spectrum(obj, 5)


def test_pyvista_data_without_polygons_is_refused():
    import pyvista as pv

    with pytest.raises(ValueError, match="holds no polygons"):
        as_mesh(pv.PolyData(np.eye(3)))


def test_names_follow_the_mesh():
    mesh = as_mesh((bone_phantom(0, level=1).vertices, bone_phantom(0, level=1).faces), name="lunate L")
    assert isinstance(mesh, Mesh) and mesh.name == "lunate L"
    assert as_mesh(mesh) is mesh
