"""Correspondence against known truth: a bone against a decimated, moved, rescaled, shuffled copy of
itself; phantoms that share one template; the closest-point kernel against libigl's."""

import csv

import igl
import numpy as np
import pytest
from conftest import CLEAN_BONES, moved_copy

from carpalspec import Mesh
from carpalspec.cli import main
from carpalspec.correspondence.dense import (
    _closest_on_triangles,
    align,
    correspond,
    cycle_error,
    functional_map,
    unit_area_basis,
)
from carpalspec.io import load_mesh, save_mesh
from carpalspec.mesh import surface_area
from carpalspec.phantoms import phantom_bone, phantom_subjects


def relative_error(corr, truth, target):
    return np.linalg.norm(corr.points - truth, axis=1) / np.sqrt(surface_area(target))


@pytest.mark.parametrize("bone", CLEAN_BONES)
def test_a_bone_finds_itself_in_a_decimated_moved_copy(shared_meshes, bone):
    """Truth: each vertex's closest point on the copy after the known similarity. Measured mean
    error 3e-4 to 8e-4 sqrt(area) (the copy is half as fine, so its surface departs from the
    original's by that much); asserted below 2e-3, and the cycle error below 3e-3."""
    mesh = load_mesh(shared_meshes / f"arm_r_{bone}.stl")
    copy, transform = moved_copy(mesh, np.random.default_rng(3))
    corr = correspond(mesh, copy)
    _, _, truth = igl.point_mesh_squared_distance(transform(mesh.vertices), copy.vertices, copy.faces)
    assert relative_error(corr, truth, copy).mean() < 2e-3
    # The scale is fitted to a copy half as fine, so it is 1.3 to the surfaces' difference (< 1%).
    assert not corr.alignment.mirrored and corr.alignment.scale == pytest.approx(1.3, rel=0.01)
    assert cycle_error(corr, correspond(copy, mesh), mesh.vertices, surface_area(mesh)) < 3e-3
    np.testing.assert_allclose(corr.barycentric.sum(axis=1), 1.0, atol=1e-12)  # rounding of 1 - v - w
    assert corr.barycentric.min() >= -1e-12


def test_a_mirrored_copy_is_found_and_said(shared_meshes):
    mesh = load_mesh(shared_meshes / "arm_r_scaphoid.stl")
    copy, transform = moved_copy(mesh, np.random.default_rng(4), mirror=True)
    _, _, truth = igl.point_mesh_squared_distance(transform(mesh.vertices), copy.vertices, copy.faces)
    for mirror in (True, None):
        corr = correspond(mesh, copy, mirror=mirror)
        assert corr.alignment.mirrored and relative_error(corr, truth, copy).mean() < 2e-3
    # Forced to the same side, the best proper rotation is far off.
    assert relative_error(correspond(mesh, copy, mirror=False), truth, copy).mean() > 2e-2


def test_phantoms_sharing_a_template():
    """Phantom bones are one sphere deformed, so vertex i of one is vertex i of another. Left vs
    right of one subject (a tenth of the between-subject variation): measured mean error 0.02-0.10%
    of sqrt(area), asserted < 1% (the issue's aim). Between subjects (5% axes, bump heights) the
    template's vertex is not the anatomical closest point, so the truth itself is blurred: measured
    0.6-2.4% over the nine phantom bones (2562 vertices), asserted < 4%. The meshes share a frame
    (prealign="none"): these smooth blobs are near-symmetric, so principal axes cannot orient them."""
    subjects = phantom_subjects(3)
    for bone in ("scaphoid", "lunate", "hamate"):
        right, left = (phantom_bone(bone, subjects[0], side, level=4) for side in ("right", "left"))
        corr = correspond(right, left, prealign="none")
        assert relative_error(corr, left.vertices, left).mean() < 0.01, bone
        other = phantom_bone(bone, subjects[4], level=4)
        assert relative_error(correspond(right, other, prealign="none"), other.vertices, other).mean() < 0.04, bone


def test_functional_map_of_a_self_map_is_orthogonal(phantom):
    """A mesh onto itself: the map between its own eigenbases is orthogonal (C^T C = I to the
    mass-lumping error of transferring at vertices, exactly here since points are vertices)."""
    corr = correspond(phantom, phantom)
    basis = unit_area_basis(phantom, 12)
    C = functional_map(corr, basis, basis)
    np.testing.assert_allclose(C.T @ C, np.eye(13), atol=1e-8)  # the eigensolver's orthonormality (~1e-10)
    assert abs(C[0, 0]) == pytest.approx(1.0, abs=1e-12)


def test_closest_point_on_triangles_equals_libigl():
    rng = np.random.default_rng(5)
    A, B, C = (rng.standard_normal((500, 3)) for _ in range(3))
    q = 2 * rng.standard_normal((500, 3))
    d, bary = _closest_on_triangles(q, A, B, C)
    for i in range(0, 500, 7):
        V = np.array([A[i], B[i], C[i]])
        d_igl, _, point = igl.point_mesh_squared_distance(q[i : i + 1], V, np.array([[0, 1, 2]]))
        # Two formulas of one point in double precision on coordinates of size ~2: 1e-9 is rounding.
        assert d[i] == pytest.approx(d_igl[0], rel=1e-9, abs=1e-12)
        np.testing.assert_allclose(bary[i] @ V, point[0], atol=1e-9)


def test_align_rejects_unknown_prealignment(phantom):
    with pytest.raises(ValueError, match="prealign must be one of"):
        align(phantom, phantom, prealign="pca")


def test_command_line(tmp_path, phantom, capsys):
    source, target = tmp_path / "a b é.ply", tmp_path / "target.vtp"
    save_mesh(source, phantom)
    copy, _ = moved_copy(phantom, np.random.default_rng(6), reduction=0.3)
    save_mesh(target, copy)
    out = tmp_path / "out" / "map.csv"
    assert (
        main(["correspond", str(source), str(target), "-o", str(out), "--write-vtp", str(out.parent), "--cycle"]) == 0
    )
    err = capsys.readouterr().err
    assert "cycle" in err and "mean error" in err
    with open(out, newline="") as f:
        rows = list(csv.DictReader(f))
    assert list(rows[0]) == ["source_vertex", "triangle", "b0", "b1", "b2", "x", "y", "z"]
    assert len(rows) == len(phantom.vertices)
    points = np.array([[float(r[c]) for c in "xyz"] for r in rows])
    mapped = load_mesh(out.with_suffix(".vtp"))
    np.testing.assert_allclose(mapped.vertices, points, rtol=1e-6)  # the .vtp keeps float32 points
    np.testing.assert_array_equal(mapped.faces, phantom.faces)


@pytest.mark.parametrize(
    "argv, message",
    [
        (["-o", "map.stl"], "the extension says it is a mesh"),
        (["-o", "map.txt"], "written as .csv"),
        (["--mirror", "maybe"], "invalid choice"),
    ],
)
def test_refused_options(tmp_path, phantom, capsys, argv, message):
    path = tmp_path / "a.ply"
    save_mesh(path, phantom)
    with pytest.raises(SystemExit) as info:
        main(["correspond", str(path), str(path), *argv])
    assert info.value.code == 2 and message in capsys.readouterr().err


def test_defective_and_missing_meshes_are_named(tmp_path, phantom, capsys):
    good, bad = tmp_path / "good.ply", tmp_path / "bad.ply"
    save_mesh(good, phantom)
    F = np.vstack([phantom.faces, phantom.faces[:1]])  # a duplicate face
    save_mesh(bad, Mesh(phantom.vertices, F, "bad"))
    out = tmp_path / "map.csv"
    assert main(["correspond", str(good), str(bad), "-o", str(out)]) == 1
    err = capsys.readouterr().err
    assert "bad" in err and "duplicate faces" in err and not out.exists()
    assert main(["correspond", str(good), str(tmp_path / "nope.ply"), "-o", str(out)]) == 1
    assert "nope.ply" in capsys.readouterr().err and not out.exists()
    assert main(["correspond", str(good), str(bad), "-o", str(out), "--repair"]) == 0


def test_zoomout_option_on_phantoms_sharing_a_template():
    """refine="zoomout": left against right of one phantom subject, measured 0.024% (hamate) and
    0.018% (capitate) of sqrt(area), asserted < 1% as the default's; an unknown refinement is refused."""
    subjects = phantom_subjects(1)
    for bone in ("hamate", "capitate"):
        right, left = (phantom_bone(bone, subjects[0], side, level=4) for side in ("right", "left"))
        corr = correspond(right, left, prealign="none", refine="zoomout")
        assert relative_error(corr, left.vertices, left).mean() < 0.01, bone
        np.testing.assert_allclose(corr.barycentric.sum(axis=1), 1.0, atol=1e-12)
    with pytest.raises(ValueError, match="refine must be"):
        correspond(right, left, refine="icp")
