"""Geometry of a triangle mesh: face areas and shapes, surface area, enclosed volume.

Plain numpy, so that it cannot crash on the defective input the checks exist to detect.
"""

from __future__ import annotations

import functools

import numpy as np

from .core import as_mesh

# A face whose area is below this fraction of its longest edge squared is
# numerically degenerate: its cotangent weights overflow to ~1e12 and beyond.
ZERO_AREA_RATIO = 1e-12


def face_areas(vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """Triangle areas.

    Parameters
    ----------
    vertices : (n, 3) float array
    faces : (m, 3) int array

    Returns
    -------
    (m,) float64 array
        ``[length units]**2``.
    """
    a, b, c = corners(vertices, faces)
    return 0.5 * _cross_norm(b - a, c - a)


def corners(vertices: np.ndarray, faces: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The three corners of every face (``np.take``: 1.7x faster than ``vertices[faces[:, i]]``).

    Parameters
    ----------
    vertices : (n, 3) float array
    faces : (m, 3) int array

    Returns
    -------
    a, b, c : (m, 3) float arrays
        The positions of each face's first, second and third vertex.
    """
    take = functools.partial(np.take, vertices, axis=0)
    return take(faces[:, 0]), take(faces[:, 1]), take(faces[:, 2])


def coordinate_range(vertices: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per-axis smallest and largest coordinates (the bounding box).

    One column at a time: 20x faster than ``min(axis=0)``, which reduces the short rows of a
    C-ordered array.

    Parameters
    ----------
    vertices : (n, 3) float array
        At least one vertex.

    Returns
    -------
    lo, hi : (3,) float64 arrays
    """
    columns = [vertices[:, i] for i in range(vertices.shape[1])]
    return np.array([c.min() for c in columns]), np.array([c.max() for c in columns])


def _cross_norm(u: np.ndarray, w: np.ndarray) -> np.ndarray:
    """``|u x w|`` row by row, written out: np.cross and np.linalg.norm take 3x as long."""
    x = u[:, 1] * w[:, 2] - u[:, 2] * w[:, 1]
    y = u[:, 2] * w[:, 0] - u[:, 0] * w[:, 2]
    z = u[:, 0] * w[:, 1] - u[:, 1] * w[:, 0]
    return np.sqrt(x * x + y * y + z * z)


def _face_shape(V: np.ndarray, F: np.ndarray):
    """``(areas, longest edge squared, corner cotangents (m, 3))`` of the faces, from one set of
    edge vectors (check_mesh's hot path)."""
    a, b, c = corners(V, F)
    ab, bc, ca = b - a, c - b, a - c
    twice_area = _cross_norm(ab, ca)  # |ab x ac| with ac = -ca: the sign does not matter
    longest_squared = np.maximum(
        np.maximum(np.einsum("ij,ij->i", ab, ab), np.einsum("ij,ij->i", bc, bc)), np.einsum("ij,ij->i", ca, ca)
    )
    # Cotangent at corners a, b, c: dot of the two edges leaving the corner over twice the area
    # (inf or nan on zero-area faces, which are problems and never reach the angle quality).
    dots = np.stack(
        [-np.einsum("ij,ij->i", ab, ca), -np.einsum("ij,ij->i", bc, ab), -np.einsum("ij,ij->i", ca, bc)], axis=1
    )
    with np.errstate(divide="ignore", invalid="ignore"):
        cot = dots / twice_area[:, None]
    return 0.5 * twice_area, longest_squared, cot


def _areas_and_zero_area(V: np.ndarray, F: np.ndarray):
    """Triangle areas and which faces count as zero-area (``ZERO_AREA_RATIO``)."""
    areas, longest_squared, _ = _face_shape(V, F)
    return areas, areas <= ZERO_AREA_RATIO * longest_squared


def surface_area(mesh) -> float:
    """Total surface area.

    Parameters
    ----------
    mesh : Mesh, pyvista.PolyData or (V, F)

    Returns
    -------
    float
        ``[length units]**2``.
    """
    mesh = as_mesh(mesh)
    return float(face_areas(mesh.vertices, mesh.faces).sum())


def enclosed_volume(mesh) -> float:
    """Signed volume a closed surface encloses: a sum of signed tetrahedra (the divergence theorem).

    Parameters
    ----------
    mesh : Mesh, pyvista.PolyData or (V, F)

    Returns
    -------
    float
        ``[length units]**3``, positive when the faces are oriented outward.
    """
    mesh = as_mesh(mesh)
    a, b, c = (mesh.vertices[mesh.faces[:, i]] for i in range(3))
    return float(np.einsum("ij,ij->", a, np.cross(b, c)) / 6.0)


def vertex_normals(vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """Unit area-weighted vertex normals.

    Parameters
    ----------
    vertices : (n, 3) float array
    faces : (m, 3) int array

    Returns
    -------
    (n, 3) float64 array
        Outward for an outward-oriented closed surface.
    """
    n = np.cross(vertices[faces[:, 1]] - vertices[faces[:, 0]], vertices[faces[:, 2]] - vertices[faces[:, 0]])
    out = np.zeros_like(vertices)
    for c in range(3):
        np.add.at(out, faces[:, c], n)
    return out / np.linalg.norm(out, axis=1, keepdims=True)


def vertex_areas(vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """A third of the area of the triangles around each vertex (the barycentric lumped mass).

    Parameters
    ----------
    vertices : (n, 3) float array
    faces : (m, 3) int array

    Returns
    -------
    (n,) float64 array
        ``[length units]**2``.
    """
    return np.bincount(faces.ravel(), np.repeat(face_areas(vertices, faces) / 3, 3), minlength=len(vertices))
