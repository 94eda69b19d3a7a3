"""The validation report of a mesh: :func:`check_mesh` and :func:`require_valid`."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .._repr import summarised
from ..errors import MeshDefectError
from .core import Mesh, as_mesh
from .geometry import ZERO_AREA_RATIO, _face_shape, coordinate_range
from .topology import Edges, _n_components, _n_duplicate_points, _nonmanifold_vertices, undirected_edges, unique_rows

# The smallest extent and the largest coordinate the areas and operators survive in double precision.
# libigl's areas go through squared areas (lengths^4): on an icosphere 1e77 and 1e-76 work, 1e80 gives
# an infinite mass matrix and 1e-80 a zero one (every face looks like a zero-area one). 1e70 keeps a
# margin of seven orders for sums over many faces; bones are 1e-3 m to 1e2 mm.
COORDINATE_LIMITS = (1e-70, 1e70)


# Triangles with an angle below this many degrees are reported as slivers (a note, not a
# problem): marching cubes leaves them where the surface passes near a voxel corner.
SLIVER_DEGREES = 0.1


def _angle_quality(cot: np.ndarray, edges: Edges):
    """``(smallest angle [degrees], faces with an angle below SLIVER_DEGREES, negative cotan weights)``.

    ``cot`` holds the corner cotangents of faces of non-zero area (:func:`_face_shape`), ``edges``
    the half-edge sort of the same faces; the weight of an edge is the sum of the cotangents of
    the angles opposite it (half of libigl's ``cotmatrix`` entry, same sign).
    """
    # The smallest angle of a face is at its largest cotangent (always positive): the angle
    # decreases as the cotangent grows, so the thresholds compare cotangents.
    largest = np.maximum(np.maximum(cot[:, 0], cot[:, 1]), cot[:, 2])  # 20x faster than max(axis=1)
    smallest = float(np.degrees(np.arctan2(1.0, largest.max())))
    n_slivers = int(np.sum(largest > 1.0 / np.tan(np.radians(SLIVER_DEGREES))))
    # Half-edge j*m + f runs from corner j to corner j+1 of face f: corner j+2 is opposite it.
    opposite = np.concatenate([cot[:, 2], cot[:, 0], cot[:, 1]])
    weights = np.bincount(edges.inverse, weights=opposite, minlength=len(edges.edges))
    scale = np.abs(weights).mean() if len(weights) else 0.0
    n_negative = int(np.sum(weights < -1e-12 * scale))  # rounding of an exact 0 (right angles) is not negative
    return smallest, n_slivers, n_negative


def guess_units(bbox_diagonal: float) -> str:
    """Guess the length unit of a bone-sized object (1-20 cm across) from its size.

    Parameters
    ----------
    bbox_diagonal : float
        The bounding box's diagonal, in the file's units.

    Returns
    -------
    {"m", "mm", "unknown"}
    """
    if 0.005 <= bbox_diagonal <= 0.5:
        return "m"
    if 5.0 <= bbox_diagonal <= 500.0:
        return "mm"
    return "unknown"


@summarised
@dataclass(frozen=True)
class MeshReport:
    """What :func:`check_mesh` found: every defect counted. ``problems`` block a spectrum; ``notes`` do not.

    Parameters
    ----------
    name : str
        The mesh's name (its file path when loaded).
    n_vertices, n_faces : int
        Counts as given, defects included.
    n_nonfinite_vertices : int
        Vertices with a NaN or infinite coordinate.
    n_out_of_range_faces : int
        Faces with an index outside ``[0, n_vertices)``.
    n_degenerate_faces : int
        Faces repeating a vertex index.
    n_zero_area_faces : int
        Faces of (numerically) zero area.
    n_duplicate_faces : int
        Faces on the same three vertices as an earlier face.
    n_duplicate_vertices : int
        Vertices with the same coordinates as an earlier one.
    n_unreferenced_vertices : int
        Vertices no face uses.
    n_components : int
        Connected components (by shared edges).
    n_boundary_edges, n_boundary_loops : int
        Edges of one face only, and the loops they form (0 for a closed surface).
    n_nonmanifold_edges, n_nonmanifold_vertices : int
        Edges of more than two faces; vertices whose faces do not form one fan.
    n_inconsistent_edges : int
        Edges whose two faces traverse them in the same direction.
    euler_characteristic : int
        ``V - E + F``.
    genus : int or None
        Of a closed, connected, manifold surface; None otherwise.
    area : float
        Surface area, ``[length units]**2``.
    bbox_min, bbox_max : (3,) tuple of float
        Corners of the bounding box, ``[length units]``.
    unit_guess : {"mm", "m", "unknown"}
        From the bounding-box diagonal (:func:`guess_units`).
    min_angle_degrees : float
        The smallest triangle angle (NaN without valid faces).
    n_sliver_faces : int
        Triangles with an angle under :data:`SLIVER_DEGREES`.
    n_negative_cotan_weights : int
        Edges whose opposite angles sum to more than 180 degrees.
    problems : tuple of str
        The blocking defects, one sentence each.
    notes : tuple of str
        What is allowed but worth knowing (boundary, orientation, genus, slivers, units).
    """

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


def scale_problem(largest: float, extent: float) -> str:
    """Why coordinates reaching ``largest`` over an ``extent`` are out of :data:`COORDINATE_LIMITS`.

    Parameters
    ----------
    largest : float
        The largest absolute coordinate.
    extent : float
        A bounding-box size.

    Returns
    -------
    str
        The reason, or ``""`` when the scale is usable.
    """
    if not largest > COORDINATE_LIMITS[1] and not 0 < extent < COORDINATE_LIMITS[0]:
        return ""
    what = (
        f"as large as {largest:.3g} overflow"
        if largest > COORDINATE_LIMITS[1]
        else f"spanning only {extent:.3g} underflow"
    )
    return f"coordinates {what} in double precision when areas are computed: rescale the mesh (its units are wrong)"


def check_mesh(mesh) -> MeshReport:
    """Validate a mesh for spectral analysis; never raises on a defective mesh.

    Blocking defects (``report.problems``): empty mesh, non-finite coordinates, out-of-range
    indices, repeated indices in a face, zero-area faces, duplicate faces, duplicate or
    unreferenced vertices, non-manifold edges or vertices, more than one connected component.
    Notes (allowed): boundary (an open surface gets the natural Neumann condition, as in the
    paper's eq. 1), inconsistent orientation (the cotangent Laplacian and the mass matrix do not
    depend on it), genus > 0, sliver triangles and negative cotangent weights (with the smallest
    angle), the unit guess.

    Parameters
    ----------
    mesh : Mesh, pyvista.PolyData or (V, F)
        Anything :func:`as_mesh` takes.

    Returns
    -------
    MeshReport
        ``report.ok`` is True when nothing blocks a spectrum.
    """
    return _check(as_mesh(mesh))[0]


# Huge or tiny coordinates are reported as such, not as floating-point warnings.
@np.errstate(over="ignore", under="ignore", invalid="ignore")
def _check(mesh: Mesh) -> tuple[MeshReport, Edges | None]:
    """The report, and the edges of the mesh's faces when every face entered the edge checks."""
    V, F, n = mesh.vertices, mesh.faces, mesh.n_vertices
    # The whole-array tests first (row-wise all(axis=1) on (n, 3) costs 20x more, and only counts
    # the rows that fail), and no mask that keeps every row (its copy costs as much as the test).
    finite = np.ones(n, dtype=bool) if np.isfinite(V).all() else np.isfinite(V).all(axis=1)
    in_range = (
        np.ones(len(F), dtype=bool)
        if not F.size or (F.min() >= 0 and F.max() < n)
        else ((F >= 0) & (F < n)).all(axis=1)
    )
    Fv = F if in_range.all() else F[in_range]
    degenerate = (Fv[:, 0] == Fv[:, 1]) | (Fv[:, 1] == Fv[:, 2]) | (Fv[:, 2] == Fv[:, 0])
    Fg = Fv[~degenerate] if degenerate.any() else Fv  # faces with three distinct valid indices

    n_zero = 0
    area = float("nan")
    if len(Fg):
        good = np.ones(len(Fg), dtype=bool) if finite.all() else finite[Fg].all(axis=1)
        areas, longest_squared, cot = _face_shape(V, Fg if good.all() else Fg[good])
        n_zero = int(np.sum(areas <= ZERO_AREA_RATIO * longest_squared))
        area = float(areas.sum()) if good.all() else float("nan")
    elif n and len(F) == 0:
        area = 0.0

    referenced = np.zeros(n, dtype=bool)
    referenced[Fv.reshape(-1)] = True
    Vr = V[referenced]
    n_dup_vertices = _n_duplicate_points(Vr)

    n_dup_faces = 0
    topology = None
    if len(Fg):
        topology = undirected_edges(Fg)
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
        third = np.concatenate([Fg[:, 2], Fg[:, 0], Fg[:, 1]])  # the vertex opposite half-edge j*m + f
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
    if topology is not None and finite.all() and n_zero == 0:
        min_angle, n_slivers, n_negative = _angle_quality(cot, topology)

    manifold = n_nm_edges == 0 and n_nm_vertices == 0
    genus = None
    if manifold and n_components >= 1 and n_inconsistent == 0:
        twice = 2 * n_components - chi - n_loops
        genus = twice // 2 if twice % 2 == 0 else None

    if np.any(finite):
        Vf = V if finite.all() else V[finite]
        lo, hi = coordinate_range(Vf)
    else:
        lo = hi = np.full(3, np.nan)
    diagonal = float(np.linalg.norm(hi - lo))

    problems = []
    if n == 0 or len(F) == 0:
        problems.append("the mesh is empty (no vertices or no faces)")
    largest = float(np.maximum(np.abs(lo), np.abs(hi)).max()) if np.any(finite) else 0.0
    scale = scale_problem(largest, diagonal)
    if scale:
        problems.append(scale)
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
            f"{n_components} connected components (the spectrum would have {n_components} zero eigenvalues)"
        )
    notes = []
    if n_boundary:
        notes.append(
            f"open surface: {n_boundary} boundary edges in {n_loops} loops (natural Neumann boundary condition)"
        )
    if n_inconsistent:
        notes.append(f"{n_inconsistent} edges with inconsistent face orientation (does not change the Laplacian)")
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

    report = MeshReport(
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
        bbox_min=(float(lo[0]), float(lo[1]), float(lo[2])),
        bbox_max=(float(hi[0]), float(hi[1]), float(hi[2])),
        unit_guess=units,
        min_angle_degrees=min_angle,
        n_sliver_faces=n_slivers,
        n_negative_cotan_weights=n_negative,
        problems=tuple(problems),
        notes=tuple(notes),
    )
    return report, (topology if len(Fg) == len(F) else None)


def require_valid(mesh: Mesh) -> MeshReport:
    """The report of a mesh that a spectrum can be computed on.

    Parameters
    ----------
    mesh : Mesh

    Returns
    -------
    MeshReport

    Raises
    ------
    MeshDefectError
        Naming the mesh and every blocking defect.
    """
    return valid_edges(mesh)[0]


def valid_edges(mesh: Mesh) -> tuple[MeshReport, Edges]:
    """:func:`require_valid`'s report and the mesh's edges, which the check sorts anyway.

    Parameters
    ----------
    mesh : Mesh

    Returns
    -------
    report : MeshReport
    edges : Edges
        ``undirected_edges(mesh.faces)``, for :func:`carpalspec.laplace_beltrami` to reuse.

    Raises
    ------
    MeshDefectError
        Naming the mesh and every blocking defect.
    """
    mesh = as_mesh(mesh)
    report, edges = _check(mesh)
    if not report.ok:
        context = tuple(n for n in report.notes if not n.startswith("units"))
        raise MeshDefectError(mesh.name, report.problems, context)
    assert edges is not None  # a valid mesh has faces, all of them good (for mypy)
    return report, edges
