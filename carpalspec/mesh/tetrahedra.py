"""The tetrahedral mesh of a solid bone: the :class:`TetMesh` value, its check and repair, and the
tetrahedralisation of a closed surface.

Conventions: ``points`` is ``(n, 3) float64``, ``tetrahedra`` is ``(m, 4) int64``, every cell
positively oriented (``det[x1 - x0, x2 - x0, x3 - x0] > 0``). :func:`check_tetrahedra` repairs
what has one right answer (inverted cells reordered, coincident points merged, repeated cells and
unreferenced points dropped, each with a sentence) and refuses, naming the mesh, what has none:
bad indices or coordinates, flat cells, faces shared by more than two cells, folded cells (two
cells on the same side of the face they share), pieces that touch through no face.

:func:`tetrahedralize` fills a closed surface with gmsh (the optional ``solid`` extra; GPL-2.0 or
later, so installed only when asked). Measured on the MyoSim carpal bones (1.4k-3.5k vertices)
against the other maintained tetrahedralisers: gmsh keeps the surface's triangles (volume equal to
the surface's to 1e-6), gives the same cells bit for bit on every run and takes 0.3-2 s; fTetWild
(``pytetwild``) took 17-91 s, moves the surface (volume 0.997-0.999 of it) and gave a different
mesh on each run; TetGen (``tetgen``, AGPL-3.0) left cells of quality 1e-7 and returned 3e-5 of the
volume on one defective bone without an error.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
import scipy.sparse as sp
from scipy.sparse.csgraph import connected_components

from .._repr import summarised
from ..errors import MeshDefectError
from .topology import unique_rows

# Cell quality 6 sqrt(2) |V| / l_rms^3 (1 for the regular tetrahedron, 0 for a flat one). At or
# below FLAT_QUALITY a cell is flat to within a few orders of magnitude above rounding (the
# stiffness of a cell grows like 1 / quality): refused. Below SLIVER_QUALITY it is noted: the
# gradients across it are ill-conditioned, the spectrum still converges.
FLAT_QUALITY = 1e-8
SLIVER_QUALITY = 1e-3

# The four faces of a positively oriented cell (0, 1, 2, 3), each turning outward.
OUTWARD_FACES = np.array([[1, 2, 3], [0, 3, 2], [0, 1, 3], [0, 2, 1]])

# Largest edge inside, as a fraction of the surface's bounding-box diagonal, when not given.
# Measured on three MyoSim carpal bones (the surface's own 1.4k-2.4k vertices kept) against
# meshes of 1/125 (93k-100k points): at 1/80 (24k-26k points, 3-5 s to fill, 3 s to solve 30
# pairs) the 10th eigenvalue is within 0.26-0.29% and the 30th within 0.64-0.75%; at 1/40
# (4k-5k points) 1.5-1.7% and 3.9-4.2%, at 1/20 3.2-6.0% and 8.9-15%.
EDGE_FRACTION = 1.0 / 80.0


@summarised
@dataclass(frozen=True, eq=False)
class TetMesh:
    """A checked tetrahedral mesh (see the module: every cell positively oriented).

    Parameters
    ----------
    points : (n, 3) float64
    tetrahedra : (m, 4) int64
    name : str
        Named in every message.
    notes : tuple of str
        What :func:`check_tetrahedra` repaired or noticed, one sentence each.
    """

    points: np.ndarray
    tetrahedra: np.ndarray
    name: str = "tetrahedra"
    notes: tuple = field(default=())

    @property
    def n_points(self) -> int:
        return len(self.points)

    @property
    def n_cells(self) -> int:
        return len(self.tetrahedra)

    @property
    def volume(self) -> float:
        """The sum of the cells' volumes [length units]**3."""
        return float(cell_volumes(self.points, self.tetrahedra).sum())

    def boundary(self):
        """The bounding surface as a :class:`~carpalspec.Mesh` on ``points`` (faces turned outward).

        Returns
        -------
        Mesh
        """
        from .core import Mesh

        return Mesh(self.points, boundary_faces(self.tetrahedra), self.name)


def cell_volumes(points: np.ndarray, tetrahedra: np.ndarray) -> np.ndarray:
    """Signed volumes ``det[x1 - x0, x2 - x0, x3 - x0] / 6`` of the cells.

    Parameters
    ----------
    points : (n, 3) float64
    tetrahedra : (m, 4) int

    Returns
    -------
    (m,) float64
    """
    x0 = points[tetrahedra[:, 0]]
    e1, e2, e3 = (points[tetrahedra[:, j]] - x0 for j in (1, 2, 3))
    return np.einsum("ij,ij->i", e1, np.cross(e2, e3)) / 6.0


def cell_quality(points: np.ndarray, tetrahedra: np.ndarray) -> np.ndarray:
    """``6 sqrt(2) |V| / l_rms^3`` per cell: 1 for the regular tetrahedron, 0 for a flat one.

    Parameters
    ----------
    points : (n, 3) float64
    tetrahedra : (m, 4) int

    Returns
    -------
    (m,) float64
    """
    X = points[tetrahedra]
    pairs = ((0, 1), (0, 2), (0, 3), (1, 2), (1, 3), (2, 3))
    l2 = sum(np.einsum("ij,ij->i", X[:, a] - X[:, b], X[:, a] - X[:, b]) for a, b in pairs) / 6.0
    with np.errstate(divide="ignore", invalid="ignore"):
        q = 6.0 * math.sqrt(2.0) * np.abs(cell_volumes(points, tetrahedra)) / l2**1.5
    return np.nan_to_num(q, nan=0.0)


def boundary_faces(tetrahedra: np.ndarray) -> np.ndarray:
    """The faces that belong to one cell only, turned outward (cells positively oriented).

    Parameters
    ----------
    tetrahedra : (m, 4) int

    Returns
    -------
    (b, 3) int64
    """
    faces = tetrahedra[:, OUTWARD_FACES].reshape(-1, 3)
    _, _, inverse, counts = unique_rows(np.sort(faces, axis=1))
    return np.ascontiguousarray(faces[counts[inverse] == 1])


def check_tetrahedra(points, tetrahedra, name: str = "tetrahedra") -> TetMesh:
    """Check a tetrahedral mesh, repair what has one right answer, refuse the rest (see the module).

    Parameters
    ----------
    points : (n, 3) float array
    tetrahedra : (m, 4) int array
    name : str
        Named in every message.

    Returns
    -------
    TetMesh
        With a sentence in ``notes`` for each repair and for sliver cells.

    Raises
    ------
    MeshDefectError
        Naming the mesh and every defect that has no one right repair.
    """
    P = np.asarray(points)
    T = np.asarray(tetrahedra)
    shape = _shape_problem(P, T)
    if shape:
        raise MeshDefectError(name, (shape,), repairable=False)
    P, T = np.array(P, dtype=np.float64), np.array(T, dtype=np.int64)
    notes = []
    unique_points, merge = _unique_points(P)
    if len(unique_points) < len(P):
        notes.append(f"{len(P) - len(unique_points)} coincident points merged")
        P, T = unique_points, merge[T]
    sorted_cells = np.sort(T, axis=1)
    repeated = np.any(sorted_cells[:, 1:] == sorted_cells[:, :-1], axis=1)
    if repeated.any():
        raise MeshDefectError(name, (f"{int(repeated.sum())} cells with a repeated point",), repairable=False)
    _, first, _, _ = unique_rows(sorted_cells)
    if len(first) < len(T):
        notes.append(f"{len(T) - len(first)} repeated cells dropped")
        T = T[np.sort(first)]
    quality = cell_quality(P, T)
    flat = quality <= FLAT_QUALITY
    if flat.any():
        raise MeshDefectError(
            name,
            (
                f"{int(flat.sum())} flat cells (quality <= {FLAT_QUALITY:g}, zero volume to rounding): "
                "tetrahedralise the surface again",
            ),
            repairable=False,
        )
    inverted = cell_volumes(P, T) < 0
    if inverted.any():
        notes.append(f"{int(inverted.sum())} of {len(T)} cells inverted (negative orientation), reordered")
        T[inverted] = T[inverted][:, [0, 2, 1, 3]]
    problems = _face_problems(T)
    if problems:
        raise MeshDefectError(name, problems, repairable=False)
    used = np.zeros(len(P), dtype=bool)
    used[T.ravel()] = True
    if not used.all():
        notes.append(f"{int((~used).sum())} points in no cell dropped")
        index = np.cumsum(used) - 1
        P, T = P[used], index[T]
    slivers = int((quality < SLIVER_QUALITY).sum())
    if slivers:
        notes.append(
            f"{slivers} sliver cells (quality below {SLIVER_QUALITY:g}, smallest {quality.min():.2g}): "
            "their stiffness is ill-conditioned, the eigensolver's checks hold it to account"
        )
    P.setflags(write=False)
    T.setflags(write=False)
    return TetMesh(P, T, name, tuple(notes))


def _unique_points(P: np.ndarray):
    """``(rows, inverse)``: the distinct rows of a float array (exact equality) in their order of
    first occurrence, and the distinct row of each row.

    Parameters
    ----------
    P : (n, 3) float64

    Returns
    -------
    rows : (u, 3) float64
    inverse : (n,) int64
    """
    _, first, inverse = np.unique(P, axis=0, return_index=True, return_inverse=True)
    order = np.argsort(first)  # keep the points' own order
    rank = np.empty_like(order)
    rank[order] = np.arange(len(order))
    return P[first[order]], rank[inverse.reshape(-1)]


def _shape_problem(P: np.ndarray, T: np.ndarray) -> str:
    real = np.issubdtype(P.dtype, np.floating) or np.issubdtype(P.dtype, np.integer)  # not complex, not text
    if P.ndim != 2 or P.shape[1] != 3 or not real or not len(P):
        return f"points must be an (n, 3) array of real numbers, got shape {P.shape} of {P.dtype}"
    if T.ndim != 2 or T.shape[1] != 4 or not len(T) or not np.issubdtype(T.dtype, np.integer):
        return f"tetrahedra must be an (m, 4) integer array of point indices, got shape {T.shape} of {T.dtype}"
    if not np.all(np.isfinite(P)):
        return f"{int((~np.isfinite(P)).any(axis=1).sum())} points with non-finite coordinates"
    if T.min() < 0 or T.max() >= len(P):
        return f"point indices must be in [0, {len(P)}), got [{T.min()}, {T.max()}]"
    return ""


def _face_problems(T: np.ndarray) -> tuple[str, ...]:
    """Faces of more than two cells, folds, pieces: what no reordering repairs (cells positive)."""
    faces = T[:, OUTWARD_FACES].reshape(-1, 3)
    order = np.argsort(faces, axis=1)
    # The parity of the sort: two cells that share a face from opposite sides turn it opposite ways.
    a, b, c = order.T
    parity = ((a > b).astype(int) + (a > c) + (b > c)) % 2
    _, _, inverse, counts = unique_rows(np.take_along_axis(faces, order, axis=1))
    problems = []
    if np.any(counts > 2):
        problems.append(f"{int((counts > 2).sum())} faces shared by more than two cells (overlapping cells)")
    shared = counts[inverse] == 2
    if shared.any():
        turn = np.zeros(len(counts), dtype=np.int64)
        np.add.at(turn, inverse[shared], parity[shared])
        folded = int((turn[counts == 2] != 1).sum())
        if folded:
            problems.append(f"{folded} interior faces with both cells on the same side (folded cells)")
    cell = np.repeat(np.arange(len(T)), 4)[shared]
    pairs = inverse[shared]
    graph = sp.coo_matrix((np.ones(len(cell)), (cell, pairs)), shape=(len(T), len(counts))).tocsr()
    n_pieces, _ = connected_components(graph @ graph.T, directed=False)
    if n_pieces > 1:
        problems.append(f"{n_pieces} pieces that share no face: spectra are of one connected solid")
    return tuple(problems)


def tetrahedralize(mesh, *, edge_fraction: float = EDGE_FRACTION) -> TetMesh:
    """Fill a closed surface with tetrahedra (gmsh; the surface's triangles are kept as the boundary).

    Parameters
    ----------
    mesh : Mesh, pyvista.PolyData or (V, F)
        A closed, connected, manifold surface (checked first, as for a spectrum).
    edge_fraction : float
        Largest edge inside, as a fraction of the surface's bounding-box diagonal (so that a bone
        gets the same cells in any unit and size), in (0, 0.5]; default ``EDGE_FRACTION``.

    Returns
    -------
    TetMesh

    Raises
    ------
    MeshDefectError
        For a surface that does not close or that the spectrum refuses, or when gmsh fails.
    ImportError
        When gmsh is not installed, naming the extra that installs it.
    """
    from .check import valid_edges
    from .core import as_mesh

    mesh = as_mesh(mesh)
    report, _ = valid_edges(mesh)
    if not report.closed:
        raise MeshDefectError(
            mesh.name, (f"the surface does not close ({report.n_boundary_edges} boundary edges): it bounds no solid",)
        )
    if not (isinstance(edge_fraction, (int, float)) and 0 < edge_fraction <= 0.5):  # NaN fails too
        raise ValueError(f"edge_fraction must be a number in (0, 0.5], got {edge_fraction!r}")
    diagonal = float(np.linalg.norm(np.subtract(report.bbox_max, report.bbox_min)))
    h = float(edge_fraction) * diagonal
    P, T = _gmsh_fill(np.asarray(mesh.vertices, dtype=np.float64), np.asarray(mesh.faces), h, mesh.name)
    return check_tetrahedra(P, T, mesh.name)


def _gmsh_fill(V: np.ndarray, F: np.ndarray, h: float, name: str):
    try:
        import gmsh
    except ImportError:
        raise ImportError(
            "tetrahedralising a surface needs gmsh (GPL-2.0+): pip install 'carpalspec[solid]', "
            "or pass your own tetrahedra"
        ) from None
    # Not interruptible: gmsh's own SIGINT handler would kill the process outright; with Python's, a
    # Ctrl-C waits for the filling to end (seconds) and is a KeyboardInterrupt like any other.
    gmsh.initialize(["-noenv"], readConfigFiles=False, interruptible=False)
    try:
        for option, value in (("General.Terminal", 0), ("General.NumThreads", 1), ("Mesh.MeshSizeMax", h)):
            gmsh.option.setNumber(option, value)
        gmsh.model.add("bone")
        gmsh.model.addDiscreteEntity(2, 1)
        gmsh.model.mesh.addNodes(2, 1, np.arange(1, len(V) + 1), V.ravel())
        gmsh.model.mesh.addElementsByType(1, 2, [], (F + 1).ravel())
        gmsh.model.mesh.createTopology()
        loop = gmsh.model.geo.addSurfaceLoop([1])
        gmsh.model.geo.addVolume([loop])
        gmsh.model.geo.synchronize()
        gmsh.model.mesh.generate(3)
        tags, coords, _ = gmsh.model.mesh.getNodes()
        _, cells = gmsh.model.mesh.getElementsByType(4)
    except Exception as exc:  # gmsh raises a bare Exception with its log's last line
        raise MeshDefectError(name, (f"gmsh could not fill the surface ({exc})",), repairable=False) from None
    finally:
        gmsh.finalize()
    lookup = np.zeros(int(tags.max()) + 1, dtype=np.int64)
    lookup[tags.astype(np.int64)] = np.arange(len(tags))
    return coords.reshape(-1, 3), lookup[cells.astype(np.int64).reshape(-1, 4)]
