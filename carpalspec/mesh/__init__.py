"""The triangle-mesh value, its validation report and an honest repair.

Conventions: ``vertices`` is ``(n, 3) float64``, ``faces`` is ``(m, 3) int64``
(indices into ``vertices``), both C-contiguous and read-only once inside a
:class:`Mesh`. Nothing here touches libigl's numerics: all topology checks are
plain numpy/scipy so that they cannot crash on the defective input they exist
to detect.
"""

from __future__ import annotations

import sys
import warnings
from dataclasses import dataclass, field
from typing import NamedTuple

import numpy as np
import scipy.sparse as sp
from scipy.sparse.csgraph import connected_components

from ..errors import MeshDefectError, RepairError

# A face whose area is below this fraction of its longest edge squared is
# numerically degenerate: its cotangent weights overflow to ~1e12 and beyond.
ZERO_AREA_RATIO = 1e-12
# Areas square the coordinates: beyond 1e150 (or extents below 1e-150) double precision
# overflows (underflows), and every face would look like a zero-area one.
COORDINATE_LIMITS = (1e-150, 1e150)
# Triangles with an angle below this many degrees are reported as slivers (a note, not a
# problem): marching cubes leaves them where the surface passes near a voxel corner.
SLIVER_DEGREES = 0.1


@dataclass(frozen=True, eq=False)
class Mesh:
    """A triangle surface mesh.

    Parameters
    ----------
    vertices : (n, 3) float64, [length units]
    faces : (m, 3) int64, vertex indices (0-based)
    name : str
        Used in every message about this mesh (the file path when loaded).
    """

    vertices: np.ndarray
    faces: np.ndarray
    name: str = "mesh"

    def __post_init__(self):
        V = np.array(self.vertices, dtype=np.float64, order="C", copy=True)
        F = np.asarray(self.faces)
        if V.ndim != 2 or V.shape[1] != 3:
            raise ValueError(f"{self.name}: vertices must have shape (n, 3), got {V.shape}")
        if F.size == 0:
            F = F.reshape(0, 3)
        if F.ndim != 2 or F.shape[1] != 3:
            raise ValueError(
                f"{self.name}: faces must be triangles of shape (m, 3), got {F.shape}"
            )
        if not (np.issubdtype(F.dtype, np.integer) or (F.size and np.all(F == np.round(F)))):
            raise TypeError(f"{self.name}: faces must hold integer indices, got {F.dtype}")
        F = np.array(F, dtype=np.int64, order="C", copy=True)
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

    def with_vertices(self, vertices: np.ndarray, name: str | None = None) -> "Mesh":
        """The same connectivity with new vertex positions (e.g. a rigid motion)."""
        return Mesh(vertices, self.faces, self.name if name is None else name)


def as_mesh(obj, *, name: str | None = None) -> Mesh:
    """The one conversion of every mesh-like input to a :class:`Mesh`.

    Accepts a ``Mesh``; a ``pyvista.PolyData`` (polygons and triangle strips triangulated
    on the way in, with a warning saying how many cells were not triangles; lines and
    points dropped) or any other pyvista data set (its outer surface); anything with
    ``.vertices`` and ``.faces`` arrays (a ``trimesh.Trimesh``, ...); or a ``(V, F)`` pair.
    ``name`` (default: the Mesh's own, else ``"mesh"``) is used in every message.
    """
    if isinstance(obj, Mesh):
        return obj if name is None or name == obj.name else Mesh(obj.vertices, obj.faces, name)
    label = "mesh" if name is None else name
    pv = sys.modules.get("pyvista")  # a pyvista object implies pyvista is imported
    if pv is not None and isinstance(obj, pv.DataSet):
        return _from_pyvista(obj, label, pv)
    if hasattr(obj, "vertices") and hasattr(obj, "faces"):
        return Mesh(np.asarray(obj.vertices), np.asarray(obj.faces), label)
    if isinstance(obj, (tuple, list)) and len(obj) == 2:
        return Mesh(np.asarray(obj[0]), np.asarray(obj[1]), label)
    raise TypeError(f"expected a carpalspec.Mesh, a pyvista.PolyData, an object with .vertices and .faces "
                    f"(e.g. trimesh.Trimesh) or a (V, F) pair; got {type(obj).__name__}")


def to_polydata(mesh, points: np.ndarray | None = None):
    """The mesh as a ``pyvista.PolyData`` (``points`` replaces its vertices, e.g. a reconstruction)."""
    import pyvista as pv

    mesh = as_mesh(mesh)
    V = mesh.vertices if points is None else points
    return pv.PolyData.from_regular_faces(np.array(V, dtype=np.float64), np.array(mesh.faces))


def _from_pyvista(data, name: str, pv) -> Mesh:
    if not isinstance(data, pv.PolyData):
        data = data.extract_surface(algorithm="dataset_surface")
    n_polys = data.n_cells - data.n_verts - data.n_lines - data.n_strips
    if n_polys + data.n_strips == 0:
        raise ValueError(f"{name}: the pyvista data holds no polygons (only points or lines, or nothing)")
    if data.n_strips or data.faces.size != 4 * n_polys:  # 4 entries a triangle: (3, a, b, c)
        before = (n_polys, data.n_strips)
        data = data.triangulate()
        warnings.warn(f"{name}: {before[0]} polygons and {before[1]} triangle strips, not all triangles, "
                      f"were triangulated on the way in ({data.faces.size // 4} triangles)", stacklevel=3)
    return Mesh(np.asarray(data.points, dtype=np.float64), data.faces.reshape(-1, 4)[:, 1:], name)


def face_areas(vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """Triangle areas, ``(m,) float64, [length units]**2``."""
    a, b, c = (vertices[faces[:, i]] for i in range(3))
    return 0.5 * _cross_norm(b - a, c - a)


def _cross_norm(u: np.ndarray, w: np.ndarray) -> np.ndarray:
    """``|u x w|`` row by row, written out: np.cross and np.linalg.norm take 3x as long."""
    x = u[:, 1] * w[:, 2] - u[:, 2] * w[:, 1]
    y = u[:, 2] * w[:, 0] - u[:, 0] * w[:, 2]
    z = u[:, 0] * w[:, 1] - u[:, 1] * w[:, 0]
    return np.sqrt(x * x + y * y + z * z)


def _face_shape(V: np.ndarray, F: np.ndarray):
    """``(areas, longest edge squared, corner cotangents (m, 3))`` of the faces, from one set of
    edge vectors (check_mesh's hot path)."""
    a, b, c = V[F[:, 0]], V[F[:, 1]], V[F[:, 2]]
    ab, bc, ca = b - a, c - b, a - c
    twice_area = _cross_norm(ab, ca)  # |ab x ac| with ac = -ca: the sign does not matter
    longest_squared = np.maximum(np.maximum(np.einsum("ij,ij->i", ab, ab), np.einsum("ij,ij->i", bc, bc)),
                                 np.einsum("ij,ij->i", ca, ca))
    # Cotangent at corners a, b, c: dot of the two edges leaving the corner over twice the area
    # (inf or nan on zero-area faces, which are problems and never reach the angle quality).
    dots = np.stack([-np.einsum("ij,ij->i", ab, ca), -np.einsum("ij,ij->i", bc, ab),
                     -np.einsum("ij,ij->i", ca, bc)], axis=1)
    with np.errstate(divide="ignore", invalid="ignore"):
        cot = dots / twice_area[:, None]
    return 0.5 * twice_area, longest_squared, cot


def _areas_and_zero_area(V: np.ndarray, F: np.ndarray):
    """Triangle areas and which faces count as zero-area (``ZERO_AREA_RATIO``)."""
    areas, longest_squared, _ = _face_shape(V, F)
    return areas, areas <= ZERO_AREA_RATIO * longest_squared


def _angle_quality(cot: np.ndarray, edges: "_Edges"):
    """``(smallest angle [degrees], faces with an angle below SLIVER_DEGREES, negative cotan weights)``.

    ``cot`` holds the corner cotangents of faces of non-zero area (:func:`_face_shape`), ``edges``
    the half-edge sort of the same faces; the weight of an edge is the sum of the cotangents of
    the angles opposite it (half of libigl's ``cotmatrix`` entry, same sign).
    """
    # The smallest angle of a face is at its largest cotangent (always positive): the angle
    # decreases as the cotangent grows, so the thresholds compare cotangents.
    largest = cot.max(axis=1)
    smallest = float(np.degrees(np.arctan2(1.0, largest.max())))
    n_slivers = int(np.sum(largest > 1.0 / np.tan(np.radians(SLIVER_DEGREES))))
    # Half-edge j*m + f runs from corner j to corner j+1 of face f: corner j+2 is opposite it.
    opposite = np.roll(cot, -2, axis=1).T.reshape(-1)
    weights = np.bincount(edges.inverse, weights=opposite, minlength=len(edges.edges))
    scale = np.abs(weights).mean() if len(weights) else 0.0
    n_negative = int(np.sum(weights < -1e-12 * scale))  # rounding of an exact 0 (right angles) is not negative
    return smallest, n_slivers, n_negative


def surface_area(mesh) -> float:
    """Total surface area, ``[length units]**2``."""
    mesh = as_mesh(mesh)
    return float(face_areas(mesh.vertices, mesh.faces).sum())


def enclosed_volume(mesh) -> float:
    """Signed volume a closed surface encloses, ``[length units]**3`` (positive when its faces
    are oriented outward): the divergence theorem, a sum of signed tetrahedra."""
    mesh = as_mesh(mesh)
    a, b, c = (mesh.vertices[mesh.faces[:, i]] for i in range(3))
    return float(np.einsum("ij,ij->", a, np.cross(b, c)) / 6.0)


def unique_rows(A: np.ndarray):
    """Unique rows of a non-negative integer array: ``(rows, first_index, inverse, counts)``.

    Through one int64 key per row, since 1-D ``np.unique`` is ~10x faster
    than ``axis=0``; the key is exact while ``base ** ncols`` fits in int64,
    else this falls back to ``axis=0``.
    """
    A = np.asarray(A, dtype=np.int64)
    if len(A) == 0:
        empty = np.zeros(0, dtype=np.int64)
        return A, empty, empty, empty
    base = int(A.max()) + 1 if A.size else 1
    if base ** A.shape[1] >= 2**63:
        _, first, inverse, counts = np.unique(
            A, axis=0, return_index=True, return_inverse=True, return_counts=True)
    else:
        key = np.zeros(len(A), dtype=np.int64)
        for col in A.T:
            key = key * base + col
        _, first, inverse, counts = np.unique(
            key, return_index=True, return_inverse=True, return_counts=True)
    return A[first], first, inverse.reshape(-1), counts


class _Edges(NamedTuple):
    """The undirected edges of a face array, from one sort of its half-edges.

    Half-edge ``h = j * m + f`` is ``(F[f, j], F[f, (j + 1) % 3])``.
    ``edges`` (e, 2) are sorted rows ``(lo, hi)``; ``inverse`` (3m,) maps
    each half-edge to its edge; ``counts`` (e,) is the number of faces per
    edge; ``order`` (3m,) lists the half-edges edge by edge.
    """

    half: np.ndarray
    edges: np.ndarray
    inverse: np.ndarray
    counts: np.ndarray
    order: np.ndarray


def _undirected_edges(F: np.ndarray) -> _Edges:
    half = np.concatenate([F[:, [0, 1]], F[:, [1, 2]], F[:, [2, 0]]]).astype(np.int64)
    lo, hi = np.minimum(half[:, 0], half[:, 1]), np.maximum(half[:, 0], half[:, 1])
    # One int64 key per edge (exact below ~3e9 vertices): a 1-D sort is ~10x
    # faster than np.unique(axis=0); the order within an edge does not matter, so the sort need
    # not be stable (introsort: 2-3x faster than timsort here).
    key = lo * (int(hi.max(initial=0)) + 1) + hi
    order = np.argsort(key)
    sorted_key = key[order]
    start = np.flatnonzero(np.r_[True, sorted_key[1:] != sorted_key[:-1]])
    counts = np.diff(np.r_[start, len(key)])
    inverse = np.empty(len(key), dtype=np.int64)
    inverse[order] = np.repeat(np.arange(len(start)), counts)
    first = order[start]
    return _Edges(half, np.stack([lo[first], hi[first]], axis=1), inverse, counts, order)


def boundary_vertices(faces: np.ndarray) -> np.ndarray:
    """Sorted indices of the vertices on a boundary edge (an edge of one face only)."""
    F = np.asarray(faces, dtype=np.int64)
    if len(F) == 0:
        return np.zeros(0, dtype=np.int64)
    edges = _undirected_edges(F)
    return np.unique(edges.edges[edges.counts == 1])


def _n_duplicate_points(P: np.ndarray) -> int:
    """How many rows of a float array repeat an earlier row exactly (``-0.0 == 0.0``, NaN never)."""
    if len(P) < 2:
        return 0
    P = P + 0.0  # -0.0 becomes 0.0: equal points get equal bits
    # One 64-bit hash per row and an integer sort (a lexsort of three float columns costs 10x
    # more); equal points have equal hashes, so only rows whose hash repeats are compared exactly.
    bits = P.view(np.uint64)
    h = (bits[:, 0] * np.uint64(0x9E3779B97F4A7C15)) ^ (bits[:, 1] * np.uint64(0xC2B2AE3D27D4EB4F)) ^ bits[:, 2]
    order = np.argsort(h)
    tied = np.flatnonzero(h[order][1:] == h[order][:-1])
    if not len(tied):
        return 0
    S = P[np.unique(np.concatenate([order[tied], order[tied + 1]]))]
    S = S[np.lexsort(S.T[::-1])]
    return int(np.sum(np.all(S[1:] == S[:-1], axis=1)))


def _n_components(n: int, edges: np.ndarray) -> tuple[int, np.ndarray]:
    graph = sp.coo_matrix(
        (np.ones(len(edges)), (edges[:, 0], edges[:, 1])), shape=(n, n)
    )
    return connected_components(graph, directed=False)


def _nonmanifold_vertices(F: np.ndarray, edges: _Edges) -> np.ndarray:
    """Vertices whose incident faces form more than one edge-connected fan."""
    m = len(F)
    if m == 0:
        return np.zeros(0, dtype=np.int64)
    order, inverse, half = edges.order, edges.inverse, edges.half
    if np.all(edges.counts == 2):
        h1, h2 = order[0::2], order[1::2]  # the two half-edges of each edge
        if np.all(half[h1, 0] != half[h2, 0]):  # closed and consistently oriented: the common case
            return _pinched_vertices(F, half, h1, h2)
    # Half-edge h = j*m + f is the edge (F[f, j], F[f, (j+1)%3]); its two
    # corners are (f, j) and (f, (j+1)%3), numbered corner = 3*f + j.
    h = np.arange(3 * m)
    f, j = h % m, h // m
    c_start, c_end = 3 * f + j, 3 * f + (j + 1) % 3
    same = inverse[order[1:]] == inverse[order[:-1]]
    h1, h2 = order[:-1][same], order[1:][same]
    # Two half-edges of one edge join the corners that sit on the same vertex: start to end when
    # they run in opposite directions (a consistent orientation), start to start otherwise.
    parallel = half[h1, 0] == half[h2, 0]
    pairs = np.concatenate([
        np.stack([c_start[h1], np.where(parallel, c_start[h2], c_end[h2])], axis=1),
        np.stack([c_end[h1], np.where(parallel, c_end[h2], c_start[h2])], axis=1)])
    n_fans, label = _n_components(3 * m, pairs)
    # A fan's corners all sit on one vertex: count the fans per vertex.
    vertex_of_fan = np.empty(n_fans, dtype=np.int64)
    vertex_of_fan[label] = F.reshape(-1)  # the vertex of corner 3*f + j
    return np.flatnonzero(np.bincount(vertex_of_fan) > 1)


def _pinched_vertices(F: np.ndarray, half: np.ndarray, h1: np.ndarray, h2: np.ndarray) -> np.ndarray:
    """:func:`_nonmanifold_vertices` of a closed, consistently oriented, edge-manifold mesh.

    There, the half-edges leaving a vertex are permuted by ``h -> next(twin(h))`` (turning around
    the vertex face by face), and each fan is one cycle of that permutation. Each half-edge's
    cycle is labelled by its smallest member with pointer doubling (log2 of the largest valence
    steps on arrays, 4-6x faster than a graph search over all corners); a vertex with more than
    one labelled cycle is pinched.
    """
    m = len(F)
    twin = np.empty(3 * m, dtype=np.int64)
    twin[h1], twin[h2] = h2, h1
    succ = (twin + m) % (3 * m)  # next(j*m + f) = ((j+1) % 3)*m + f
    start = half[:, 0]
    label = np.arange(3 * m)
    for _ in range(int(np.ceil(np.log2(max(np.bincount(start).max(), 2))))):
        label = np.minimum(label, label[succ])
        succ = succ[succ]
    fans = np.bincount(start[label == np.arange(3 * m)], minlength=int(start.max()) + 1)
    return np.flatnonzero(fans > 1)


def guess_units(bbox_diagonal: float) -> str:
    """Guess the length unit of a bone-sized object (1-20 cm across) from its size."""
    if 0.005 <= bbox_diagonal <= 0.5:
        return "m"
    if 5.0 <= bbox_diagonal <= 500.0:
        return "mm"
    return "unknown"


@dataclass(frozen=True)
class MeshReport:
    """What :func:`check_mesh` found. ``problems`` block a spectrum; ``notes`` do not."""

    name: str
    n_vertices: int
    n_faces: int
    n_nonfinite_vertices: int
    n_out_of_range_faces: int
    n_degenerate_faces: int
    n_zero_area_faces: int
    n_duplicate_faces: int
    n_duplicate_vertices: int
    n_unreferenced_vertices: int
    n_components: int
    n_boundary_edges: int
    n_boundary_loops: int
    n_nonmanifold_edges: int
    n_nonmanifold_vertices: int
    n_inconsistent_edges: int
    euler_characteristic: int
    genus: int | None
    area: float
    bbox_min: tuple[float, float, float]
    bbox_max: tuple[float, float, float]
    unit_guess: str
    min_angle_degrees: float = float("nan")
    n_sliver_faces: int = 0
    n_negative_cotan_weights: int = 0
    problems: tuple[str, ...] = field(default=())
    notes: tuple[str, ...] = field(default=())

    @property
    def ok(self) -> bool:
        """True when a spectrum of this mesh is well defined."""
        return not self.problems

    @property
    def closed(self) -> bool:
        return self.n_boundary_edges == 0

    def as_row(self) -> dict:
        """A flat dict for one CSV row."""
        row = {k: getattr(self, k) for k in self.__dataclass_fields__}
        row["bbox_min"] = " ".join(f"{x:.6g}" for x in self.bbox_min)
        row["bbox_max"] = " ".join(f"{x:.6g}" for x in self.bbox_max)
        row["ok"] = self.ok
        row["problems"] = "; ".join(self.problems)
        row["notes"] = "; ".join(self.notes)
        return row


def check_mesh(mesh) -> MeshReport:
    """Validate a mesh for spectral analysis.

    Never raises on a defective mesh: every defect is counted in the report.
    Blocking defects (``report.problems``): empty mesh, non-finite
    coordinates, out-of-range indices, repeated indices in a face, zero-area
    faces, duplicate faces, duplicate or unreferenced vertices, non-manifold
    edges or vertices, more than one connected component. Notes (allowed):
    boundary (an open surface gets the natural Neumann condition, as in the
    paper's eq. 1), inconsistent orientation (the cotangent Laplacian and the
    mass matrix do not depend on it), genus > 0, sliver triangles and negative
    cotangent weights (with the smallest angle), the unit guess.
    ``mesh``: anything :func:`as_mesh` takes.
    """
    mesh = as_mesh(mesh)
    with np.errstate(over="ignore", under="ignore", invalid="ignore"):  # huge or tiny coordinates are
        return _check(mesh)  # reported as such, not as floating-point warnings


def _check(mesh: Mesh) -> MeshReport:
    V, F, n = mesh.vertices, mesh.faces, mesh.n_vertices
    finite = np.isfinite(V).all(axis=1)
    in_range = ((F >= 0) & (F < n)).all(axis=1)
    Fv = F[in_range]
    degenerate = (Fv[:, 0] == Fv[:, 1]) | (Fv[:, 1] == Fv[:, 2]) | (Fv[:, 2] == Fv[:, 0])
    Fg = Fv[~degenerate]  # faces with three distinct valid indices

    n_zero = 0
    area = float("nan")
    if len(Fg):
        good = finite[Fg].all(axis=1)
        areas, longest_squared, cot = _face_shape(V, Fg[good])
        n_zero = int(np.sum(areas <= ZERO_AREA_RATIO * longest_squared))
        area = float(areas.sum()) if good.all() else float("nan")
    elif n and len(F) == 0:
        area = 0.0

    referenced = np.zeros(n, dtype=bool)
    referenced[Fv.reshape(-1)] = True
    Vr = V[referenced]
    n_dup_vertices = _n_duplicate_points(Vr)

    n_dup_faces = 0
    if len(Fg):
        topology = _undirected_edges(Fg)
        half, edges, counts = topology.half, topology.edges, topology.counts
        n_boundary = int(np.sum(counts == 1))
        n_nm_edges = int(np.sum(counts > 2))
        # On a consistently oriented manifold edge the two faces traverse it in
        # opposite directions: its two half-edges (adjacent in `order`) start
        # at different vertices.
        start = np.r_[0, np.cumsum(counts)[:-1]][counts == 2]
        h1, h2 = topology.order[start], topology.order[start + 1]
        n_inconsistent = int(np.sum(half[h1, 0] == half[h2, 0]))
        # Two faces on the same three vertices share each of their edges: on an edge of two
        # faces, their third vertices are then equal. Only then (or on an edge of more than
        # two faces) is the sort of all faces needed to count them.
        third = np.roll(Fg, -2, axis=1).T.reshape(-1)  # the vertex opposite half-edge j*m + f
        if n_nm_edges or np.any(third[h1] == third[h2]):
            n_dup_faces = len(Fg) - len(unique_rows(np.sort(Fg, axis=1))[0])
        _, label = _n_components(n, edges)
        n_components = len(np.unique(label[referenced]))
        b_edges = edges[counts == 1]
        if len(b_edges):
            _, blabel = _n_components(n, b_edges)
            n_loops = len(np.unique(blabel[np.unique(b_edges)]))
        else:
            n_loops = 0
        n_nm_vertices = len(_nonmanifold_vertices(Fg, topology))
        chi = int(referenced.sum() - len(edges) + len(Fg))
    else:
        n_boundary = n_nm_edges = n_inconsistent = n_loops = n_nm_vertices = 0
        n_components, chi = 0, 0
    min_angle, n_slivers, n_negative = float("nan"), 0, 0
    if len(Fg) and finite.all() and n_zero == 0:
        min_angle, n_slivers, n_negative = _angle_quality(cot, topology)

    manifold = n_nm_edges == 0 and n_nm_vertices == 0
    genus = None
    if manifold and n_components >= 1 and n_inconsistent == 0:
        twice = 2 * n_components - chi - n_loops
        genus = twice // 2 if twice % 2 == 0 else None

    if np.any(finite):
        Vf = V if finite.all() else V[finite]
        lo, hi = Vf.min(axis=0), Vf.max(axis=0)
    else:
        lo = hi = np.full(3, np.nan)
    diagonal = float(np.linalg.norm(hi - lo))

    problems = []
    if n == 0 or len(F) == 0:
        problems.append("the mesh is empty (no vertices or no faces)")
    largest = float(np.maximum(np.abs(lo), np.abs(hi)).max()) if np.any(finite) else 0.0
    if largest > COORDINATE_LIMITS[1] or 0 < diagonal < COORDINATE_LIMITS[0]:
        what = (f"as large as {largest:.3g} overflow" if largest > COORDINATE_LIMITS[1]
                else f"spanning only {diagonal:.3g} underflow")
        problems.append(f"coordinates {what} in double precision when areas are computed: "
                        "rescale the mesh (its units are wrong)")
        n_zero = 0  # the areas are meaningless, not zero
    counted = [
        (int((~finite).sum()), "vertices with NaN or infinite coordinates"),
        (int((~in_range).sum()), "faces with out-of-range vertex indices"),
        (int(degenerate.sum()), "faces with a repeated vertex index"),
        (n_zero, "zero-area faces"),
        (n_dup_faces, "duplicate faces"),
        (n_dup_vertices, "duplicate vertices (same coordinates)"),
        (int(n - referenced.sum()), "unreferenced vertices"),
        (n_nm_edges, "non-manifold edges (shared by more than two faces)"),
        (n_nm_vertices, "non-manifold vertices"),
    ]
    problems += [f"{count} {what}" for count, what in counted if count]
    if n_components > 1:
        problems.append(
            f"{n_components} connected components (the spectrum would have "
            f"{n_components} zero eigenvalues)"
        )
    notes = []
    if n_boundary:
        notes.append(
            f"open surface: {n_boundary} boundary edges in {n_loops} loops "
            "(natural Neumann boundary condition)"
        )
    if n_inconsistent:
        notes.append(
            f"{n_inconsistent} edges with inconsistent face orientation "
            "(does not change the Laplacian)"
        )
    if genus:
        notes.append(f"genus {genus}")
    if n_slivers:
        notes.append(
            f"triangle quality: smallest angle {min_angle:.2g} degrees, {n_slivers} triangles under "
            f"{SLIVER_DEGREES:g} degrees, {n_negative} negative cotangent weights (the spectrum is "
            "solved; for a better-conditioned Laplacian use --stiffness intrinsic_delaunay, "
            "which has no negative weights, or remesh)"
        )
    units = guess_units(diagonal)
    notes.append(f"units look like {units} (bounding-box diagonal {diagonal:.4g})")

    return MeshReport(
        name=mesh.name,
        n_vertices=n,
        n_faces=len(F),
        n_nonfinite_vertices=int((~finite).sum()),
        n_out_of_range_faces=int((~in_range).sum()),
        n_degenerate_faces=int(degenerate.sum()),
        n_zero_area_faces=n_zero,
        n_duplicate_faces=int(n_dup_faces),
        n_duplicate_vertices=int(n_dup_vertices),
        n_unreferenced_vertices=int(n - referenced.sum()),
        n_components=int(n_components),
        n_boundary_edges=n_boundary,
        n_boundary_loops=int(n_loops),
        n_nonmanifold_edges=n_nm_edges,
        n_nonmanifold_vertices=int(n_nm_vertices),
        n_inconsistent_edges=n_inconsistent,
        euler_characteristic=chi,
        genus=genus,
        area=area,
        bbox_min=tuple(float(x) for x in lo),
        bbox_max=tuple(float(x) for x in hi),
        unit_guess=units,
        min_angle_degrees=min_angle,
        n_sliver_faces=n_slivers,
        n_negative_cotan_weights=n_negative,
        problems=tuple(problems),
        notes=tuple(notes),
    )


def require_valid(mesh: Mesh) -> MeshReport:
    """Return the report, or raise :class:`MeshDefectError` naming every blocking defect."""
    mesh = as_mesh(mesh)
    report = check_mesh(mesh)
    if not report.ok:
        context = tuple(n for n in report.notes if not n.startswith("units"))
        raise MeshDefectError(mesh.name, report.problems, context)
    return report


@dataclass(frozen=True, eq=False)
class RepairResult:
    """The repaired mesh, one line per change :func:`repair` made, and the share of the
    surface it removed (of the area the file's valid, distinct faces describe)."""

    mesh: Mesh
    changes: tuple[str, ...]
    report: MeshReport
    area_removed: float = 0.0


# A repair removing more than this share of the area is worth telling; more than REPAIR_REFUSED
# means what is left is a fragment (a truncated file, a bone fused to another), not the bone.
REPAIR_NOTABLE = 0.01
REPAIR_REFUSED = 0.5


def repair(
    mesh,
    *,
    merge_tolerance: float = 0.0,
    remove_nonmanifold: bool = True,
    keep_largest_component: bool = True,
    orient: bool = True,
    max_area_removed: float | None = None,
) -> RepairResult:
    """Fix what can be fixed without inventing geometry, and say what changed.

    In order: drop faces with out-of-range indices or non-finite vertices;
    merge vertices closer than ``merge_tolerance`` (0: identical coordinates);
    drop faces with a repeated index, zero area, or duplicating another face;
    drop every face on a non-manifold edge (``remove_nonmanifold``; this opens
    small holes, which the Neumann condition then treats as boundary); keep the
    component with the largest area; drop unreferenced vertices; orient faces
    consistently, outward for a closed surface. Holes are not filled: that
    would invent surface. Read ``result.report`` to see what remains.
    ``mesh``: anything :func:`as_mesh` takes. ``max_area_removed`` (a fraction,
    e.g. :data:`REPAIR_REFUSED`): raise :class:`~carpalspec.errors.MeshDefectError`
    rather than return a repair that removes more of the area than that.
    """
    mesh = as_mesh(mesh)
    V = np.array(mesh.vertices)
    F = np.array(mesh.faces)
    changes = []

    def drop(mask, why):
        nonlocal F
        if np.any(mask):
            changes.append(f"dropped {int(mask.sum())} faces: {why}")
            F = F[~mask]

    drop(~((F >= 0) & (F < len(V))).all(axis=1), "out-of-range vertex indices")
    drop(~np.isfinite(V[F]).all(axis=(1, 2)) if len(F) else np.zeros(0, bool), "non-finite vertex")

    if len(V):
        if merge_tolerance > 0:
            keys = np.round(V / merge_tolerance).astype(np.int64)
        else:
            keys = V
        _, first, inverse = np.unique(keys, axis=0, return_index=True, return_inverse=True)
        inverse = inverse.reshape(-1)
        n_merged = len(V) - len(first)
        if n_merged:
            referenced_before = len(np.unique(F))
            F = first[inverse][F]
            merged = referenced_before - len(np.unique(F))
            if merged:
                changes.append(f"merged {merged} duplicate vertices")

    drop((F[:, 0] == F[:, 1]) | (F[:, 1] == F[:, 2]) | (F[:, 2] == F[:, 0]), "repeated vertex index")
    if len(F):
        drop(_areas_and_zero_area(V, F)[1], "zero area")
        keep = unique_rows(np.sort(F, axis=1))[1]
        dup = np.ones(len(F), dtype=bool)
        dup[keep] = False
        drop(dup, "duplicate of another face")
    area_before = float(face_areas(V, F).sum()) if len(F) else 0.0

    if remove_nonmanifold and len(F):
        topology = _undirected_edges(F)
        on_nm_edge = (topology.counts[topology.inverse] > 2).reshape(3, -1).any(axis=0)
        drop(on_nm_edge, "on a non-manifold edge")
        if len(F):
            bad = np.isin(F, _nonmanifold_vertices(F, _undirected_edges(F))).any(axis=1)
            drop(bad, "at a non-manifold vertex")

    if keep_largest_component and len(F):
        _, label = _n_components(len(V), _undirected_edges(F).edges)
        face_label = label[F[:, 0]]
        area_per = np.bincount(face_label, weights=face_areas(V, F))
        if np.count_nonzero(area_per) > 1:
            drop(face_label != np.argmax(area_per), "not in the largest connected component")

    used = np.unique(F)
    if len(used) < len(V):
        changes.append(f"removed {len(V) - len(used)} unreferenced vertices")
        remap = np.full(len(V), -1, dtype=np.int64)
        remap[used] = np.arange(len(used))
        V, F = V[used], remap[F]

    if orient and len(F):
        F = _orient(V, F, changes)

    repaired = Mesh(V, F, mesh.name)
    removed = 1.0 - float(face_areas(V, F).sum()) / area_before if area_before > 0 else 0.0
    if max_area_removed is not None and removed > max_area_removed:
        raise RepairError(f"{mesh.name}: repair refused: it would remove {removed:.0%} of the surface area "
                          f"({'; '.join(changes)}), leaving a fragment, not the bone (a truncated file? "
                          "several bones in one file?)")
    if not changes:
        changes.append("nothing to repair")
    return RepairResult(repaired, tuple(changes), check_mesh(repaired), max(removed, 0.0))


def _orient(V: np.ndarray, F: np.ndarray, changes: list) -> np.ndarray:
    """Consistent orientation per component (libigl BFS); outward when closed."""
    import igl

    out, _ = igl.bfs_orient(np.ascontiguousarray(F))
    if np.all(_undirected_edges(out).counts == 2):  # closed: make the signed volume positive
        if enclosed_volume((V, out)) < 0:
            out = out[:, ::-1]
    # Count faces whose vertex cycle was reversed relative to the input.
    kept = np.zeros(len(F), dtype=bool)
    for shift in range(3):
        kept |= np.all(np.roll(out, shift, axis=1) == F, axis=1)
    flipped = int(np.sum(~kept))
    if flipped:
        changes.append(f"flipped {flipped} faces for a consistent (outward) orientation")
    return np.ascontiguousarray(out, dtype=np.int64)
