"""The solid of one label, tetrahedralised straight from its voxels.

The bone's voxels (:func:`~carpalspec.volumes.meshing.bone_mask`: the largest 6-connected
component, cavities filled) are each cut into the six tetrahedra of the Kuhn (Freudenthal)
subdivision, which meet face to face between neighbouring voxels; the points are the voxels'
corners, placed through the volume's affine in the file's own frame, as the surfaces are. The
solid is the segmented set itself, staircase and all: no smoothing and no library, so the
spectrum has no setting but the voxels. Its volume is the voxels' count times the voxel volume.
"""

from __future__ import annotations

import numpy as np

from ..errors import MeshingError
from ..mesh.tetrahedra import TetMesh, check_tetrahedra
from .meshing import _frame, bone_mask
from .read import as_label_volume

# The unit cube's corners, bit (1, 2, 4) for (i, j, k); the Kuhn subdivision's six cells are the
# paths from corner 0 to corner 7 that raise one index at a time, ordered to be positively oriented.
_KUHN = np.array([[0, 1, 3, 7], [0, 2, 6, 7], [0, 4, 5, 7], [0, 3, 2, 7], [0, 6, 4, 7], [0, 5, 1, 7]])
_CORNERS = np.array([[(c >> a) & 1 for a in range(3)] for c in range(8)])


def kuhn_tetrahedra(mask: np.ndarray):
    """The six Kuhn tetrahedra of every voxel of ``mask``, on the voxels' corners.

    Parameters
    ----------
    mask : (ni, nj, nk) bool array

    Returns
    -------
    corners : (n, 3) int64 array
        Corner indices ``(i, j, k)``: voxel ``v`` spans ``v`` to ``v + 1``.
    tetrahedra : (6 m, 4) int64 array
        Positively oriented in index space.
    """
    voxels = np.argwhere(mask)
    corner_of = voxels[:, None, :] + _CORNERS[None, :, :]  # (m, 8, 3)
    corners, inverse = np.unique(corner_of.reshape(-1, 3), axis=0, return_inverse=True)
    index = inverse.reshape(len(voxels), 8)
    return corners, index[:, _KUHN].reshape(-1, 4)


def label_tetrahedra(source, label: int, bone: str = "", *, space: str | None = None) -> TetMesh:
    """The tetrahedra of one label's voxels (see the module), in the file's frame or ``space``.

    Parameters
    ----------
    source : str, Path, LabelVolume, nibabel image or (labels, affine)
        As in :func:`carpalspec.volumes.label_surfaces`.
    label : int
    bone : str
        Its name, in the mesh's name and messages.
    space : {"RAS", "LPS"}, optional
        As in :func:`carpalspec.volumes.label_surfaces`.

    Returns
    -------
    TetMesh
        With the specks dropped and cavities filled in its ``notes``.

    Raises
    ------
    MeshingError
        For a label absent from the volume or of fewer than 8 voxels.
    """
    volume = as_label_volume(source)
    frame = _frame(volume, space)
    value = int(label)
    name = f"{volume.source} [{bone or f'label{value}'}]"
    if not np.any(volume.labels == value):
        raise MeshingError(f"{name}: label {value} is not in the volume")
    mask, offset, notes, _ = bone_mask(volume, value, name)
    if mask.sum() < 8:
        raise MeshingError(f"{name}: {int(mask.sum())} voxels, too few for a solid")
    corners, T = kuhn_tetrahedra(mask)
    # Voxel centres sit at integer indices, so a voxel's corners at its centre -/+ 1/2.
    points = (corners + offset - 0.5) @ volume.affine[:3, :3].T + volume.affine[:3, 3]
    if frame == "RAS":  # the affine gives LPS; RAS negates x and y, a rotation: orientation kept
        points = points * [-1.0, -1.0, 1.0]
    if np.linalg.det(volume.affine[:3, :3]) < 0:  # a mirroring affine turns every cell over
        T = T[:, [0, 2, 1, 3]]
    solid = check_tetrahedra(points, T, name)
    return TetMesh(solid.points, solid.tetrahedra, name, (*notes, *solid.notes))
