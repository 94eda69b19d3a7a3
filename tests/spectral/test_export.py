"""Results out to ParaView and 3D Slicer (.vtp with eigenfunctions) and provenance of GPS tables."""

import json

import numpy as np
import pytest

from carpalspec import (
    gps_signature,
    laplace_beltrami,
    load_signatures,
    save_mesh,
    save_signatures,
    shape_distance,
    spectrum,
)
from carpalspec.cli import main
from carpalspec.phantoms import bone_phantom, unit_square
from carpalspec.spectral.reconstruct import eigenbasis


def _read(path):
    import pyvista as pv

    return pv.read(path)


@pytest.fixture(scope="module")
def bone():
    return bone_phantom(3, level=3)


def test_vtp_holds_the_eigenfunctions_and_they_are_m_orthonormal(bone, tmp_path):
    spec = spectrum(bone, 12)
    spec.write_vtp(tmp_path / "bone.vtp", bone)
    back = _read(tmp_path / "bone.vtp")
    np.testing.assert_array_equal(back.points, bone.vertices)  # float64 in VTK XML: exact
    np.testing.assert_array_equal(back.regular_faces, bone.faces)
    Phi = np.column_stack([back.point_data[f"phi_{i}"] for i in range(1, 13)])
    np.testing.assert_allclose(Phi, spec.vectors, atol=1e-12)  # the bar
    embedding = np.column_stack([back.point_data[f"gps_embedding_{i}"] for i in range(1, 13)])
    np.testing.assert_allclose(embedding, spec.vectors / np.sqrt(spec.values), atol=1e-12)
    np.testing.assert_allclose(back.field_data["eigenvalues"], spec.values, rtol=1e-15)
    assert back.field_data["area"][0] == spec.area
    assert back.field_data["stiffness"][0] == "cotan" and back.field_data["boundary"][0] == "neumann"
    assert back.field_data["k"][0] == 12 and back.field_data["backend"][0] == spec.backend
    # Phi^T M Phi = I from the file alone: its points, faces and the mass it names.
    M = laplace_beltrami(back.points, back.regular_faces, mass=str(back.field_data["mass"][0])).mass
    # Eigenvectors are M-orthonormal to ~1e-13 (orthonormality_error); 1e-10 leaves room.
    np.testing.assert_allclose(Phi.T @ M @ Phi, np.eye(12), atol=1e-10)


def test_eigenbasis_writes_its_reconstruction(bone, tmp_path):
    basis = eigenbasis(bone, K=10)
    basis.write_vtp(tmp_path / "k5.vtp", k=5)
    back = _read(tmp_path / "k5.vtp")
    np.testing.assert_allclose(back.points, basis.reconstruct_mesh(5).vertices, atol=1e-12)
    np.testing.assert_allclose(back.point_data["phi_9"], basis.spectrum.vectors[:, 8], atol=1e-12)


def test_vtp_refusals(bone, tmp_path):
    with pytest.raises(ValueError, match="without eigenvectors"):
        spectrum(bone, 5, vectors=False).write_vtp(tmp_path / "a.vtp", bone)
    with pytest.raises(ValueError, match=r"written as \.vtp"):
        spectrum(bone, 5).write_vtp(tmp_path / "a.ply", bone)
    with pytest.raises(ValueError, match="eigenvector entries for"):
        spectrum(bone, 5).write_vtp(tmp_path / "a.vtp", bone_phantom(0, level=2))


def test_gps_command_writes_vtp_and_provenance(tmp_path):
    folder = tmp_path / "meshes"
    for s in (1, 2):  # one stem in two folders: the names must not collide
        save_mesh(folder / f"S0{s}" / "lunate.stl", bone_phantom(s, level=3))
    assert (
        main(
            ["gps", str(folder), "-k", "8", "-o", str(tmp_path / "gps.csv"), "--write-vtp", str(tmp_path / "vtp"), "-q"]
        )
        == 0
    )
    assert sorted(p.name for p in (tmp_path / "vtp").iterdir()) == ["S01_lunate.vtp", "S02_lunate.vtp"]
    back = _read(tmp_path / "vtp" / "S01_lunate.vtp")
    assert back.field_data["eigenvalues"].shape == (8,)
    record = json.loads((tmp_path / "gps.json").read_text())
    assert record["k"] == 8 and record["stiffness"] == "cotan" and record["mass"] == "full"
    assert record["boundary"] == "neumann" and record["tol"] == 1e-6 and record["repair"] is False
    assert sum(record["backends"].values()) == 2 and "numpy" in record["versions"]
    assert record["command"].startswith("carpalspec gps")
    import pandas as pd

    table = pd.read_csv(tmp_path / "gps.csv")  # the table itself stays plain CSV: no header lines
    assert len(table) == 2 and table["lambda_8"].dtype == np.float64 and table["mesh"].str.endswith(".stl").all()
    sigs = load_signatures(tmp_path / "gps.csv")
    assert {(s.stiffness, s.mass, s.boundary) for s in sigs} == {("cotan", "full", "neumann")}


def test_npz_keeps_provenance(bone, tmp_path):
    sig = gps_signature(spectrum(bone, 5, mass="voronoi"))
    save_signatures(tmp_path / "g.npz", [sig], provenance={"tol": 1e-6})
    back = load_signatures(tmp_path / "g.npz")[0]
    assert back.mass == "voronoi" and back.stiffness == "cotan"
    np.testing.assert_array_equal(back.values, sig.values)


def test_shape_distance_refuses_other_operators_or_conditions(bone):
    a = gps_signature(spectrum(bone, 5))
    b = gps_signature(spectrum(bone, 5, mass="voronoi"))
    with pytest.raises(ValueError, match="mass full vs voronoi"):
        shape_distance(a, b)
    square = unit_square(24)
    n = gps_signature(spectrum(square, 5))
    d = gps_signature(spectrum(square, 5, boundary="dirichlet"))
    with pytest.raises(ValueError, match="boundary neumann vs dirichlet"):
        shape_distance(n, d)
    assert shape_distance(a, a) == 0.0


def test_one_table_holds_one_kind_of_signature(bone, tmp_path):
    a = gps_signature(spectrum(bone, 5))
    b = gps_signature(spectrum(bone, 5, stiffness="intrinsic_delaunay"))
    with pytest.raises(ValueError, match="different stiffness"):
        save_signatures(tmp_path / "g.csv", [a, b])


def test_render_and_reconstruct_write_vtp(tmp_path):
    save_mesh(tmp_path / "m" / "b.stl", bone_phantom(5, level=3))
    assert (
        main(
            [
                "render",
                str(tmp_path / "m"),
                "--modes",
                "1-2",
                "--recon",
                "5",
                "-o",
                str(tmp_path / "r"),
                "--write-vtp",
                str(tmp_path / "r"),
                "-q",
            ]
        )
        == 0
    )
    assert "phi_2" in _read(tmp_path / "r" / "b.vtp").point_data
    assert (
        main(
            [
                "reconstruct",
                str(tmp_path / "m"),
                "--eigenfunctions",
                "8",
                "-o",
                str(tmp_path / "recon.csv"),
                "--write-k",
                "4",
                "--format",
                "vtp",
                "--write-dir",
                str(tmp_path / "k"),
                "-q",
            ]
        )
        == 0
    )
    assert "phi_7" in _read(tmp_path / "k" / "b_k4.vtp").point_data
