"""Surfaces from a label volume land in the file's own world frame (issue #25, 1): NIfTI in RAS as
nibabel gives it, NRRD in its ``space``, MetaImage in LPS, or the frame ``--space`` names; the frame is
recorded in every mesh written (VTP field data ``SPACE``, the ``SPACE=`` tag 3D Slicer writes and
reads in legacy VTK, PLY, STL and OBJ headers, the ``space`` column of ``meshing.csv``), and a mesh
read back keeps it. Once: every surface was written in LPS, 400 mm from the lab's own mesh of the
same NIfTI mask, and said nothing of its frame."""

import nibabel
import nrrd
import numpy as np
import pandas as pd
import pytest
from conftest import RAS_TO_LPS, oblique_affine, write_mha, write_nifti, write_nrrd

from carpalspec import load_mesh, save_mesh
from carpalspec.cli import main
from carpalspec.volumes import label_surfaces, read_label_volume

VOXEL = 0.5
ORIGIN_LPS = (-133.25, -143.0, -371.76)  # the scanner origin: a frame error is hundreds of mm


@pytest.fixture(scope="module")
def ellipsoid():
    """Label 4: an off-centre ellipsoid on an oblique grid far from the origin; (labels, LPS affine)."""
    i, j, k = np.meshgrid(np.arange(30), np.arange(26), np.arange(22), indexing="ij")
    labels = (((i - 13.5) / 10) ** 2 + ((j - 12.0) / 8) ** 2 + ((k - 10.5) / 6) ** 2 <= 1).astype(np.int16) * 4
    return labels, oblique_affine(VOXEL, origin=ORIGIN_LPS)


def world_centroid(path, labels) -> np.ndarray:
    """The mask's centroid in the file's own world frame, by each format's own route (nibabel's
    affine, pynrrd's header in its declared space, the MetaImage header's numbers)."""
    index = np.argwhere(labels == 4).mean(axis=0)
    name = str(path)
    if name.endswith(".nii.gz"):
        return nibabel.affines.apply_affine(nibabel.load(name).affine, index)  # RAS, nibabel's world
    if name.endswith(".nrrd"):
        header = nrrd.read_header(name)
        return np.asarray(header["space origin"]) + index @ np.asarray(header["space directions"])
    header = dict(line.split(" = ", 1) for line in path.read_text(errors="replace").splitlines() if " = " in line)
    spacing = np.array(header["ElementSpacing"].split(), float)
    axes = np.array(header["TransformMatrix"].split(), float).reshape(3, 3)  # row a: axis a's direction
    return np.array(header["Offset"].split(), float) + (index * spacing) @ axes


@pytest.mark.parametrize("fmt, space", [("nii.gz", "RAS"), ("nrrd-ras", "RAS"), ("nrrd-lps", "LPS"), ("mha", "LPS")])
def test_a_surface_lands_where_the_file_puts_its_mask(tmp_path, ellipsoid, fmt, space):
    labels, lps = ellipsoid
    path = tmp_path / f"mask.{fmt.split('-')[0]}"
    if fmt == "nii.gz":
        write_nifti(path, labels, lps)
    elif fmt.startswith("nrrd"):
        ras = fmt.endswith("ras")
        affine = RAS_TO_LPS @ lps if ras else lps
        write_nrrd(path, labels, affine, space="right-anterior-superior" if ras else "left-posterior-superior")
    else:
        write_mha(path, labels, lps)
    volume = read_label_volume(path)
    assert volume.space == space
    (surface,) = label_surfaces(volume, {4: "bone"}, target_vertices=1500)
    assert surface.space == space and surface.row["space"] == space
    # The vertices' mean against the mask's centroid by the format's own route: a symmetric shape, so
    # they agree to a fraction of a voxel (measured < 0.05 mm); half a voxel is the bound asked.
    gap = np.linalg.norm(surface.mesh.vertices.mean(axis=0) - world_centroid(path, labels))
    assert gap < VOXEL / 2, gap
    other = "LPS" if space == "RAS" else "RAS"
    (turned,) = label_surfaces(volume, {4: "bone"}, target_vertices=1500, space=other)
    np.testing.assert_allclose(turned.mesh.vertices, surface.mesh.vertices * [-1, -1, 1], atol=1e-9)
    assert turned.space == other


@pytest.mark.parametrize("suffix", [".vtp", ".vtk", ".ply", ".stl", ".obj"])
def test_the_frame_is_written_and_read_back(tmp_path, ellipsoid, suffix):
    labels, lps = ellipsoid
    write_nifti(tmp_path / "m.nii.gz", labels, lps)
    (surface,) = label_surfaces(read_label_volume(tmp_path / "m.nii.gz"), {4: "bone"}, target_vertices=600)
    save_mesh(tmp_path / f"out{suffix}", surface.mesh)
    head = (tmp_path / f"out{suffix}").read_bytes()[:400]
    if suffix != ".vtp":  # where 3D Slicer reads it (vtkMRMLModelStorageNode); a .vtp has field data
        assert b"SPACE=RAS" in head
    back = load_mesh(tmp_path / f"out{suffix}")
    assert back.space == "RAS"

    # STL and PLY store float32: 6.1e-5 apart near 370 mm, where these vertices lie.
    from scipy.spatial import cKDTree

    # An STL is a triangle soup: its corners come back merged, in another order; so every vertex
    # is matched to the nearest one read back, and both ways (the same points, no more, no fewer).
    assert back.n_vertices == surface.mesh.n_vertices
    assert cKDTree(back.vertices).query(surface.mesh.vertices)[0].max() < 1e-4


def test_labels_to_mesh_writes_the_frame_it_is_asked(tmp_path, ellipsoid, capsys):
    labels, lps = ellipsoid
    write_nifti(tmp_path / "m.nii.gz", labels, lps)
    for space in ("file", "lps", "ras"):
        out = tmp_path / space
        argv = [str(tmp_path / "m.nii.gz"), "--labels", "4=bone", "--target-vertices", "600", "--space", space]
        assert main(["labels-to-mesh", *argv, "-q", "-o", str(out)]) == 0
        expected = "LPS" if space == "lps" else "RAS"
        assert pd.read_csv(out / "meshing.csv")["space"].tolist() == [expected]
        assert load_mesh(out / "m_bone.vtp").space == expected
    ras, lps_mesh = load_mesh(tmp_path / "file" / "m_bone.vtp"), load_mesh(tmp_path / "lps" / "m_bone.vtp")
    np.testing.assert_allclose(lps_mesh.vertices, ras.vertices * [-1, -1, 1], atol=1e-9)
    with pytest.raises(SystemExit):
        main(["labels-to-mesh", str(tmp_path / "m.nii.gz"), "--space", "ijk", "-o", str(tmp_path / "x")])
    assert "invalid choice: 'ijk'" in capsys.readouterr().err and not (tmp_path / "x").exists()
