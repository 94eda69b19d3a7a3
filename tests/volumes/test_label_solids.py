"""The solid of a label straight from its voxels: exact volume, the file's frame, the box's spectrum."""

import numpy as np
import pytest
from conftest import oblique_affine, write_nifti

from carpalspec.errors import MeshingError
from carpalspec.mesh import cell_volumes
from carpalspec.spectral import solid_spectrum
from carpalspec.volumes import LabelVolume, label_surfaces, label_tetrahedra, read_label_volume


def ball_labels(radius=6, pad=3):
    n = 2 * (radius + pad)
    g = np.arange(n) - (n - 1) / 2
    X, Y, Z = np.meshgrid(g, g, g, indexing="ij")
    return (X**2 + Y**2 + Z**2 <= radius**2).astype(np.uint8)


def test_volume_is_the_voxels_and_cells_are_positive_under_a_mirroring_affine():
    labels = ball_labels()
    labels[0, 0, 0] = 1  # a speck, dropped with a note
    affine = oblique_affine(0.4)  # the j axis flipped: a mirroring affine
    solid = label_tetrahedra(LabelVolume(labels, affine, source="ball.nii.gz"), 1, "lunate")
    assert solid.name == "ball.nii.gz [lunate]"
    assert np.all(cell_volumes(solid.points, solid.tetrahedra) > 0)
    assert not any("inverted" in n for n in solid.notes)  # oriented by construction, not repaired
    assert any("1 specks dropped" in n for n in solid.notes)
    voxels = int(labels.sum()) - 1
    assert solid.volume == pytest.approx(voxels * 0.4**3, rel=1e-12)  # 6 cells per voxel, summed: rounding only
    assert solid.n_cells == 6 * voxels


def test_points_land_in_the_files_frame_beside_the_surface(tmp_path):
    labels = ball_labels()
    write_nifti(tmp_path / "ball.nii.gz", labels, oblique_affine(0.5))
    volume = read_label_volume(tmp_path / "ball.nii.gz")
    assert volume.space == "RAS"
    surface = label_surfaces(volume)[0].mesh
    for space in (None, "LPS"):
        solid = label_tetrahedra(volume, 1, space=space)
        reference = surface.vertices * (1.0 if space is None else [-1.0, -1.0, 1.0])
        # Staircase corners against the blurred contour: the same box to within a voxel.
        assert np.abs(solid.points.min(axis=0) - reference.min(axis=0)).max() < 0.5
        assert np.abs(solid.points.max(axis=0) - reference.max(axis=0)).max() < 0.5
        assert np.all(cell_volumes(solid.points, solid.tetrahedra) > 0)


def test_box_spectrum_converges_to_the_analytic_one():
    # The Neumann eigenvalues of a 4 x 6 x 8 mm box: pi^2 (a^2 / 16 + b^2 / 36 + c^2 / 64).
    modes = [(a, b, c) for a in range(4) for b in range(4) for c in range(4)]
    exact = np.sort([np.pi**2 * (a * a / 16 + b * b / 36 + c * c / 64) for a, b, c in modes])[1:6]
    errors = []
    for voxel in (1.0, 0.5):
        n = np.round(np.array([4, 6, 8]) / voxel).astype(int)
        labels = np.zeros(tuple(n + 2), dtype=np.uint8)
        labels[1:-1, 1:-1, 1:-1] = 1
        solid = label_tetrahedra(LabelVolume(labels, np.diag([voxel, voxel, voxel, 1.0])), 1)
        assert solid.volume == pytest.approx(4 * 6 * 8, rel=1e-12)  # the box exactly: no staircase
        errors.append(np.abs(solid_spectrum(tetrahedra=solid, k=5, tol=1e-12).values / exact - 1))
    # O(h^2): halving the voxel divides the error by ~4 (observed 3.8-3.9); within 1.3% at 0.5 mm.
    assert np.all(errors[1] < errors[0] / 3.5) and errors[1].max() < 0.02


def test_absent_or_tiny_labels_are_refused():
    labels = np.zeros((6, 6, 6), dtype=np.uint8)
    labels[2:4, 2:4, 2] = 1
    volume = LabelVolume(labels, np.eye(4), source="wrist.nrrd")
    with pytest.raises(MeshingError, match=r"wrist.nrrd \[label7\]: label 7 is not in the volume"):
        label_tetrahedra(volume, 7)
    with pytest.raises(MeshingError, match=r"wrist.nrrd \[scaphoid\]: 4 voxels, too few for a solid"):
        label_tetrahedra(volume, 1, "scaphoid")
