"""``--domain solid`` on the command line: the volume signature in the table, its round trip, and the
options that do not go with it refused by the parser before any work."""

import importlib.util

import numpy as np
import pandas as pd
import pytest
from conftest import run_cli

from carpalspec import load_mesh, load_signatures, save_mesh
from carpalspec.phantoms import bone_phantom, icosphere
from carpalspec.spectral import gps_signature, solid_spectrum

pytest.importorskip("gmsh")

TET_EDGE = 0.1  # of the bounding-box diagonal: coarse, for the suite's time


@pytest.fixture(scope="module")
def meshes(tmp_path_factory):
    folder = tmp_path_factory.mktemp("meshes")
    save_mesh(folder / "sphere.stl", icosphere(2))
    save_mesh(folder / "bone.stl", bone_phantom(1, level=2))
    return folder


@pytest.mark.parametrize("suffix", [".csv", ".npz"])
def test_gps_table_of_solids_holds_the_volume_signature(meshes, tmp_path, capsys, suffix):
    out = tmp_path / f"gps{suffix}"
    code, _, err = run_cli(["gps", meshes, "-k", "6", "--domain", "solid", "--tet-edge", TET_EDGE, "-o", out], capsys)
    assert code == 0, err
    signatures = {s.name.split("/")[-1]: s for s in load_signatures(out)}
    bone = signatures["bone.stl"]
    direct = gps_signature(solid_spectrum(load_mesh(meshes / "bone.stl"), 6, edge_fraction=TET_EDGE))
    # The same cells (gmsh is deterministic) and the same solve; the file keeps the shortest exact text.
    assert np.array_equal(bone.eigenvalues, direct.eigenvalues)
    assert bone.volume == direct.volume and bone.stiffness == "tetrahedral"
    assert np.allclose(bone.values, 1 / np.sqrt(bone.eigenvalues * bone.volume ** (2 / 3)), rtol=1e-15)
    if suffix == ".csv":
        table = pd.read_csv(out)
        assert list(table.columns[:4]) == ["mesh", "area", "volume", "lambda_1"]
        assert np.allclose(
            table.filter(regex=r"^gps_\d+$").to_numpy()[table.mesh.str.endswith("bone.stl")], direct.values
        )


def test_a_table_of_solids_without_volumes_is_refused(meshes, tmp_path, capsys):
    out = tmp_path / "gps.csv"
    assert run_cli(["gps", meshes, "-k", "4", "--domain", "solid", "--tet-edge", "0.2", "-o", out], capsys)[0] == 0
    pd.read_csv(out).drop(columns="volume").to_csv(out, index=False)
    with pytest.raises(ValueError, match="a table of solids .* its volumes are missing"):
        load_signatures(out)


@pytest.mark.parametrize(
    "options, message",
    [
        (["--operator", "principal"], "--operator principal does not apply"),
        (["--stiffness", "intrinsic_delaunay"], "--stiffness intrinsic_delaunay does not apply"),
        (["--mass", "voronoi"], "--mass voronoi does not apply"),
        (["--boundary", "dirichlet"], "--boundary dirichlet does not apply"),
    ],
)
def test_surface_options_are_refused_with_the_solid(meshes, tmp_path, capsys, options, message):
    code, _, err = run_cli(["gps", meshes, "--domain", "solid", *options, "-o", tmp_path / "out" / "gps.csv"], capsys)
    assert code == 2 and message in err
    assert not (tmp_path / "out").exists()


@pytest.mark.parametrize("command", ["gps", "invariance"])
def test_tet_edge_needs_the_solid(meshes, tmp_path, capsys, command):
    code, _, err = run_cli([command, meshes, "--tet-edge", "0.05", "-o", tmp_path / "out" / "t.csv"], capsys)
    assert code == 2 and "--tet-edge sets the tetrahedra of --domain solid" in err
    assert not (tmp_path / "out").exists()


def test_without_gmsh_the_parser_names_the_extra(meshes, tmp_path, capsys, monkeypatch):
    real = importlib.util.find_spec
    monkeypatch.setattr(importlib.util, "find_spec", lambda name, *a: None if name == "gmsh" else real(name, *a))
    code, _, err = run_cli(["gps", meshes, "--domain", "solid", "-o", tmp_path / "out" / "gps.csv"], capsys)
    assert code == 2 and "pip install 'carpalspec[solid]'" in err
    assert not (tmp_path / "out").exists()


def test_invariance_of_the_solid_through_its_tetrahedralisation(meshes, tmp_path, capsys):
    out = tmp_path / "inv.csv"
    code, _, err = run_cli(
        ["invariance", meshes / "bone.stl", "-k", "5", "--domain", "solid", "--tet-edge", "0.2", "-o", out], capsys
    )
    assert code == 0, err
    table = pd.read_csv(out)
    assert set(table.domain) == {"solid"} and len(table) == 36
    # Each copy is tetrahedralised anew: gmsh's cells follow the surface's frame to its own
    # tolerances (NMSE 1e-9-2e-8 observed on a phantom bone), not to rounding as the surface's.
    assert table.nmse.max() < 1e-6


def test_robustness_of_the_solid_and_its_cohort(meshes, tmp_path, capsys):
    out = tmp_path / "rob"
    argv = [
        "robustness",
        meshes / "bone.stl",
        "-k",
        "4",
        "--reductions",
        "0.5",
        "--domain",
        "solid",
        "--tet-edge",
        "0.2",
    ]
    code, _, err = run_cli([*argv, "-o", out], capsys)
    assert code == 0, err
    assert set(pd.read_csv(out / "robustness.csv").variant) == {"tetrahedral, consistent mass"}
    # A cohort of surfaces' GPS is no yardstick for the solid's noise: refused, before any work.
    surfaces = tmp_path / "surfaces.csv"
    assert run_cli(["gps", meshes, "-k", "4", "-o", surfaces], capsys)[0] == 0
    code, _, err = run_cli([*argv, "--cohort", surfaces, "-o", tmp_path / "rob2"], capsys)
    assert code == 2 and "holds surfaces' signatures: with --domain solid it must hold solids'" in err
    assert not (tmp_path / "rob2").exists()


def test_write_vtp_of_solids_writes_their_tetrahedra(meshes, tmp_path, capsys):
    pv = pytest.importorskip("pyvista")
    argv = ["gps", meshes / "bone.stl", "-k", "4", "--domain", "solid", "--tet-edge", "0.2"]
    code, _, err = run_cli([*argv, "-o", tmp_path / "gps.csv", "--write-vtp", tmp_path / "vtp"], capsys)
    assert code == 0, err
    assert sorted(p.name for p in (tmp_path / "vtp").iterdir()) == ["bone.vtu"]
    grid = pv.read(tmp_path / "vtp" / "bone.vtu")
    direct = solid_spectrum(load_mesh(meshes / "bone.stl"), 4, edge_fraction=0.2)
    assert set(grid.cells_dict) == {pv.CellType.TETRA} and grid.n_points == len(direct.points)
    assert np.array_equal(grid.point_data["phi_2"], direct.vectors[:, 1])
    assert grid.field_data["volume"][0] == direct.volume
