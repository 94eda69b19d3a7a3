"""Distance maps on a cohort's mean bone: each subject's signed distance to the mean bone, and the
joint space, the distance from each vertex of one bone to a neighbouring bone of the same wrist.

Both are values per template vertex, so they go through the correspondence into the same per-vertex
statistics as the normal displacement (:func:`~carpalspec.correspondence.local.vertex_tests`). The
distance to a surface is to its nearest point (libigl's ``signed_distance``, signed by the
pseudonormal: positive outside, negative inside; a negative joint space is two bones overlapping, a
segmentation that needs a look).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .._repr import summarised
from ..mesh import as_mesh


def surface_distance(points, mesh) -> tuple[np.ndarray, np.ndarray]:
    """Signed distance of each point to a closed surface, and the nearest point on it.

    Parameters
    ----------
    points : (p, 3) float array
    mesh : Mesh, pyvista.PolyData or (V, F)

    Returns
    -------
    distances : (p,) float array
        Positive outside, negative inside.
    nearest : (p, 3) float array
    """
    import igl

    mesh = as_mesh(mesh)
    P = np.ascontiguousarray(points, dtype=float)
    if P.ndim != 2 or P.shape[1] != 3 or not np.all(np.isfinite(P)):
        raise ValueError(f"surface_distance needs finite (p, 3) points, got shape {P.shape}")
    S, _, C, _ = igl.signed_distance(
        P,
        np.ascontiguousarray(mesh.vertices, dtype=float),
        np.ascontiguousarray(mesh.faces, dtype=np.int64),
        sign_type=igl.SignedDistanceType.SIGNED_DISTANCE_TYPE_PSEUDONORMAL,
    )
    return S, C


def distances_to_mean(aligned: np.ndarray, mean: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """Each subject's signed distance to the mean bone at each template vertex.

    Parameters
    ----------
    aligned : (n, m, 3) float array
        Superimposed positions (a :class:`~carpalspec.correspondence.local.MeanShape`'s ``aligned``).
    mean : (m, 3) float array
        The mean bone's vertices.
    faces : (f, 3) int array

    Returns
    -------
    (n, m) float array
        Positive outside the mean bone.
    """
    return np.array([surface_distance(points, (mean, faces))[0] for points in aligned])


@summarised
@dataclass(frozen=True)
class JointSpace:
    """The distance from each template vertex of one bone to a neighbouring bone, per subject.

    Parameters
    ----------
    bone, to_bone : str
    distances : (n, m) float array
        Signed (negative: the bones overlap), in the meshes' units.
    vectors : (n, m, 3) float array
        From each vertex to its nearest point on the other bone.
    subjects : tuple of str
    """

    bone: str
    to_bone: str
    distances: np.ndarray
    vectors: np.ndarray
    subjects: tuple


def joint_space(positions, others, *, bone: str = "", to_bone: str = "", subjects=()) -> JointSpace:
    """The joint space of each subject: from its corresponded points of one bone, in the frame its
    meshes share (``positions``, (n, m, 3): an :class:`~carpalspec.correspondence.local.OnTemplate`'s
    ``positions``), to its neighbouring bone (``others``, one mesh per subject, the same frame).

    Parameters
    ----------
    positions : (n, m, 3) float array
    others : sequence of Mesh, pyvista.PolyData or (V, F)
    bone, to_bone : str
        The two bones' names.
    subjects : sequence of str

    Returns
    -------
    JointSpace
    """
    positions = np.asarray(positions, dtype=float)
    if positions.ndim != 3 or positions.shape[2] != 3 or len(others) != len(positions):
        raise ValueError(
            f"joint_space needs (n, m, 3) positions and one neighbouring mesh per subject, got {positions.shape} "
            f"and {len(others)} meshes"
        )
    found = [surface_distance(points, other) for points, other in zip(positions, others)]
    return JointSpace(
        bone,
        to_bone,
        np.array([d for d, _ in found]),
        np.array([c for _, c in found]) - positions,
        tuple(str(s) for s in subjects),
    )
