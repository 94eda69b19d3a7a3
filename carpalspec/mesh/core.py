"""The triangle-mesh value and its conversions (``(V, F)``, pyvista ``PolyData``).

Conventions: ``vertices`` is ``(n, 3) float64``, ``faces`` is ``(m, 3) int64``
(indices into ``vertices``), both C-contiguous and read-only once inside a
:class:`Mesh`.
"""

from __future__ import annotations

import sys
import warnings
from dataclasses import dataclass

import numpy as np

from .._repr import summarised

# World frames a mesh may name: 3D Slicer's and DICOM's (x to the patient's right or left); "" is none.
FRAMES = ("RAS", "LPS")


@summarised
@dataclass(frozen=True, eq=False)
class Mesh:
    """A triangle surface mesh.

    Parameters
    ----------
    vertices : (n, 3) float64, [length units]
    faces : (m, 3) int64, vertex indices (0-based)
    name : str
        Used in every message about this mesh (the file path when loaded).
    space : str
        The world frame of the coordinates when known: ``"RAS"`` or ``"LPS"`` (a surface of a
        label volume, or a file tagged as 3D Slicer tags them), else ``""``. Written into every
        mesh file saved (see :func:`carpalspec.save_mesh`); the spectrum does not depend on it.
    """

    vertices: np.ndarray
    faces: np.ndarray
    name: str = "mesh"
    space: str = ""

    def __post_init__(self):
        given = np.asarray(self.vertices)
        if given.dtype.kind not in "biuf":  # complex (the imaginary part would be dropped), text, objects
            raise TypeError(f"{self.name}: vertices must be real numbers, got {given.dtype}")
        V = np.array(given, dtype=np.float64, order="C", copy=True)
        F = np.asarray(self.faces)
        if V.ndim != 2 or V.shape[1] != 3:
            raise ValueError(f"{self.name}: vertices must have shape (n, 3), got {V.shape}")
        if F.size == 0:
            F = F.reshape(0, 3)
        if F.ndim != 2 or F.shape[1] != 3:
            raise ValueError(f"{self.name}: faces must be triangles of shape (m, 3), got {F.shape}")
        if not (np.issubdtype(F.dtype, np.integer) or (F.size and np.all(F == np.round(F)))):
            raise TypeError(f"{self.name}: faces must hold integer indices, got {F.dtype}")
        F = np.array(F, dtype=np.int64, order="C", copy=True)
        if self.space not in ("", *FRAMES):
            raise ValueError(f"{self.name}: space must be one of {FRAMES} or '', got {self.space!r}")
        V.setflags(write=False)
        F.setflags(write=False)
        object.__setattr__(self, "vertices", V)
        object.__setattr__(self, "faces", F)

    @property
    def n_vertices(self) -> int:
        return self.vertices.shape[0]

    @property
    def n_faces(self) -> int:
        return self.faces.shape[0]

    def with_vertices(self, vertices: np.ndarray, name: str | None = None) -> Mesh:
        """The same connectivity with new vertex positions (e.g. a rigid motion)."""
        return Mesh(vertices, self.faces, self.name if name is None else name, self.space)


def as_mesh(obj, *, name: str | None = None) -> Mesh:
    """The one conversion of every mesh-like input to a :class:`Mesh`.

    Parameters
    ----------
    obj : Mesh, pyvista.DataSet, object with ``vertices`` and ``faces``, or (V, F)
        A ``Mesh`` as it is; a ``pyvista.PolyData`` (polygons and triangle strips triangulated on
        the way in, with a warning saying how many cells were not triangles; lines and points
        dropped) or any other pyvista data set (its outer surface); anything with ``.vertices``
        (n, 3) and ``.faces`` (m, 3) arrays (a ``trimesh.Trimesh``, ...); or a ``(V, F)`` pair of
        an (n, 3) float array and an (m, 3) integer array (arrays or lists).
    name : str, optional
        Used in every message (default: the Mesh's own, else ``"mesh"``).

    Returns
    -------
    Mesh

    Raises
    ------
    TypeError
        For anything else, saying what is accepted.
    """
    if isinstance(obj, Mesh):
        return obj if name is None or name == obj.name else Mesh(obj.vertices, obj.faces, name, obj.space)
    label = "mesh" if name is None else name
    pv = sys.modules.get("pyvista")  # a pyvista object implies pyvista is imported
    if pv is not None and isinstance(obj, pv.DataSet):
        return _from_pyvista(obj, label, pv)
    if hasattr(obj, "vertices") and hasattr(obj, "faces"):
        return Mesh(np.asarray(obj.vertices), np.asarray(obj.faces), label)
    if isinstance(obj, (tuple, list)) and len(obj) == 2:
        return Mesh(np.asarray(obj[0]), np.asarray(obj[1]), label)
    raise TypeError(
        f"expected a carpalspec.Mesh, a pyvista.PolyData, an object with .vertices and .faces "
        f"(e.g. trimesh.Trimesh) or a (V, F) pair; got {type(obj).__name__}"
    )


def to_polydata(mesh, points: np.ndarray | None = None):
    """The mesh as a ``pyvista.PolyData``.

    Parameters
    ----------
    mesh : Mesh, pyvista.PolyData or (V, F)
    points : (n, 3) float array, optional
        Replaces the vertices (e.g. a reconstruction).

    Returns
    -------
    pyvista.PolyData
    """
    import pyvista as pv

    mesh = as_mesh(mesh)
    V = mesh.vertices if points is None else points
    data = pv.PolyData.from_regular_faces(np.array(V, dtype=np.float64), np.array(mesh.faces))
    if mesh.space:  # field data "SPACE", where 3D Slicer reads a .vtp's frame
        data.field_data["SPACE"] = [mesh.space]
    return data


def _from_pyvista(data, name: str, pv) -> Mesh:
    if not isinstance(data, pv.PolyData):
        data = data.extract_surface(algorithm="dataset_surface")
    n_polys = data.n_cells - data.n_verts - data.n_lines - data.n_strips
    if n_polys + data.n_strips == 0:
        raise ValueError(f"{name}: the pyvista data holds no polygons (only points or lines, or nothing)")
    if data.n_strips or data.faces.size != 4 * n_polys:  # 4 entries a triangle: (3, a, b, c)
        before = (n_polys, data.n_strips)
        data = data.triangulate()
        warnings.warn(
            f"{name}: {before[0]} polygons and {before[1]} triangle strips, not all triangles, "
            f"were triangulated on the way in ({data.faces.size // 4} triangles)",
            stacklevel=3,
        )
    tag = data.field_data.get("SPACE")
    space = str(tag[0]).upper() if tag is not None and len(tag) else ""
    return Mesh(
        np.asarray(data.points, dtype=np.float64),
        data.faces.reshape(-1, 4)[:, 1:],
        name,
        space if space in FRAMES else "",
    )
