"""Linear-FEM Laplace-Beltrami operators: stiffness ``L`` and mass ``M``.

Sign convention, used everywhere in carpalspec: ``L`` is **positive
semi-definite** (libigl's ``cotmatrix`` negated), so the eigenproblem is
``L phi = lambda M phi`` with ``0 = lambda_0 < lambda_1 <= ...``.

Mass matrices: ``"full"`` is the consistent linear-FEM mass of the paper's
eq. 8 (default); ``"voronoi"`` and ``"barycentric"`` are lumped (diagonal).
Stiffness: ``"cotan"`` on the given triangles, or ``"intrinsic_delaunay"``,
the cotangent Laplacian of the intrinsic Delaunay triangulation of the same
surface (no negative weights; robust to poor triangulations), whose mass is
then built on the intrinsic triangles too, or ``"anisotropic"``: diffusion
slowed by curvature on the given triangles (:mod:`~.anisotropy`).

The default pair (``"cotan"``, ``"full"``) is assembled here in numpy (:func:`cotan_and_full_mass`)
with libigl's formulas, equal to ``igl.cotmatrix`` and ``igl.massmatrix`` within 1e-12 of the
largest entry (a few ulps on most meshes; tested), in half their time: one edge list gives both
matrices' common pattern. The other kinds are libigl's.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
import scipy.sparse as sp

from .._repr import summarised
from ..errors import SolverError
from ..mesh import Edges, coordinate_range, corners, face_areas, scale_problem, stable_sort, undirected_edges

if TYPE_CHECKING:
    from .anisotropy import Anisotropy, FaceDiffusion

STIFFNESS_KINDS = ("cotan", "intrinsic_delaunay", "anisotropic")
MASS_KINDS = ("full", "voronoi", "barycentric")

# Relative tolerances of the sanity checks. libigl assembles each diagonal as
# minus the sum of its row, and the mass from exact per-face formulas, so all
# of these hold to a few ulps times the row length; 1e-9 leaves room for
# 1e6-vertex meshes while still catching a wrong or empty matrix.
SYMMETRY_RTOL = 1e-9
ROW_SUM_RTOL = 1e-9
AREA_RTOL = 1e-9


@summarised
@dataclass(frozen=True, eq=False)
class Operators:
    """Stiffness and mass matrices of one mesh.

    Parameters
    ----------
    stiffness : (n, n) scipy.sparse.csc_matrix, positive semi-definite, [dimensionless]
    mass : (n, n) scipy.sparse.csc_matrix, [length units]**2
    area : float, [length units]**2, equal to ``mass.sum()``
    stiffness_kind, mass_kind : str
    anisotropy : Anisotropy or None
        The anisotropic operator's settings (``stiffness_kind == "anisotropic"``).
    diffusion : FaceDiffusion or None
        Its per-face tensors and curvatures (None at ``alpha = 0``, which is the cotangent stiffness).
    """

    stiffness: sp.csc_matrix
    mass: sp.csc_matrix
    area: float
    stiffness_kind: str
    mass_kind: str
    anisotropy: Anisotropy | None = None
    diffusion: FaceDiffusion | None = None


def _mass_type(kind: str):
    import igl

    return {
        "full": igl.MASSMATRIX_TYPE_FULL,
        "voronoi": igl.MASSMATRIX_TYPE_VORONOI,
        "barycentric": igl.MASSMATRIX_TYPE_BARYCENTRIC,
    }[kind]


def laplace_beltrami(
    vertices: np.ndarray,
    faces: np.ndarray,
    *,
    stiffness: str = "cotan",
    mass: str = "full",
    name: str = "mesh",
    area: float | None = None,
    edges: Edges | None = None,
    anisotropy: Anisotropy | None = None,
    curvature=None,
) -> Operators:
    """Build and check ``(L, M)`` for a valid triangle mesh.

    Parameters
    ----------
    vertices : (n, 3) float64
    faces : (m, 3) int64
    stiffness : {"cotan", "intrinsic_delaunay", "anisotropic"}
    mass : {"full", "voronoi", "barycentric"}
    name : str
        Named in the error if a check fails.
    area : float, optional
        The surface area when the caller has it (check_mesh's report); else computed here.
        ``M.sum()`` is checked against it.
    edges : Edges, optional
        ``undirected_edges(faces)`` when the caller has it (:func:`carpalspec.mesh.valid_edges`
        returns it with the report); the default operators reuse it, the other kinds ignore it.
    anisotropy : Anisotropy, optional
        The anisotropic operator (``stiffness="anisotropic"``; default ``Anisotropy()``).
    curvature : (PD1, PD2, PV1, PV2), optional
        Per-vertex principal directions (n, 3) and curvatures (n,) to use in place of the
        estimator (``stiffness="anisotropic"``): e.g. exact ones, or another tool's.

    Returns
    -------
    Operators
        ``stiffness`` L (n, n) and ``mass`` M (n, n), CSC, with the area and their kinds.

    Raises
    ------
    ValueError
        Unknown ``stiffness`` or ``mass``; ``edges`` of other faces; ``anisotropy`` or
        ``curvature`` without ``stiffness="anisotropic"``, or of the wrong kind or shape.
    SolverError
        The matrices fail a check (shape, finiteness, symmetry, zero row sums
        of ``L``, ``M.sum()`` equal to the surface area).
    """
    import igl

    if stiffness not in STIFFNESS_KINDS:
        raise ValueError(f"stiffness must be one of {STIFFNESS_KINDS}, got {stiffness!r}")
    if mass not in MASS_KINDS:
        raise ValueError(f"mass must be one of {MASS_KINDS}, got {mass!r}")
    V = np.ascontiguousarray(vertices, dtype=np.float64)
    F = np.ascontiguousarray(faces, dtype=np.int64)
    _check_scale(V, name)
    if area is None:
        area = float(face_areas(V, F).sum())
    anisotropy, curvature = _anisotropy_arguments(stiffness, anisotropy, curvature, len(V), name)
    diffusion = None
    if stiffness == "anisotropic":
        from .anisotropy import anisotropic_stiffness, face_diffusion

        L, M_full = cotan_and_full_mass(V, F, edges)
        M = M_full if mass == "full" else igl.massmatrix(V, F, _mass_type(mass))
        if anisotropy.alpha > 0:  # alpha = 0: the cotangent stiffness, exactly, whatever the rest
            diffusion = face_diffusion(V, F, anisotropy, area, L, M_full, curvature)
            L = anisotropic_stiffness(V, F, diffusion.direction, diffusion.along, diffusion.across, name=name)
    elif stiffness == "cotan" and mass == "full":
        L, M = cotan_and_full_mass(V, F, edges)
    elif stiffness == "cotan":
        L = -igl.cotmatrix(V, F)
        M = igl.massmatrix(V, F, _mass_type(mass))
    else:
        Lneg, lengths, F_intrinsic = igl.intrinsic_delaunay_cotmatrix(V, F)
        L = -Lneg
        M = igl.massmatrix_intrinsic(lengths, F_intrinsic, _mass_type(mass))
    L, M = sp.csc_matrix(L), sp.csc_matrix(M)
    for A in (L, M):
        if A.shape[0] < len(V) and A.shape[0] == A.shape[1]:
            # libigl sizes a mass matrix by the largest index in F: vertices after it, on no face,
            # get the empty rows they have (as in cotan_and_full_mass).
            A.resize((len(V), len(V)))
        A.sort_indices()
    check_operators(L, M, area, n=len(V), name=name)
    return Operators(L, M, area, stiffness, mass, anisotropy, diffusion)


def _anisotropy_arguments(stiffness, anisotropy, curvature, n: int, name: str):
    """``(anisotropy, curvature)`` checked: the default settings for an anisotropic stiffness, and
    the caller's curvature as float64 arrays of the right shapes."""
    from .anisotropy import Anisotropy

    if stiffness != "anisotropic":
        if anisotropy is not None or curvature is not None:
            raise ValueError(f'anisotropy and curvature need stiffness="anisotropic", got stiffness={stiffness!r}')
        return None, None
    anisotropy = Anisotropy() if anisotropy is None else anisotropy
    if not isinstance(anisotropy, Anisotropy):
        raise TypeError(f"anisotropy must be a carpalspec.spectral.Anisotropy, got {type(anisotropy).__name__}")
    if curvature is None:
        return anisotropy, None
    anisotropy = dataclasses.replace(anisotropy, estimator="given")  # what the provenance says
    try:
        PD1, PD2, PV1, PV2 = (np.asarray(x, dtype=np.float64) for x in curvature)
    except (TypeError, ValueError):
        raise ValueError(f"{name}: curvature must be four arrays (PD1, PD2, PV1, PV2)") from None
    if PD1.shape != (n, 3) or PD2.shape != (n, 3) or PV1.shape != (n,) or PV2.shape != (n,):
        raise ValueError(
            f"{name}: curvature must be PD1, PD2 of shape ({n}, 3) and PV1, PV2 of shape ({n},), got "
            f"{PD1.shape}, {PD2.shape}, {PV1.shape}, {PV2.shape}"
        )
    if not all(np.all(np.isfinite(x)) for x in (PD1, PD2, PV1, PV2)):
        raise ValueError(f"{name}: curvature holds NaN or infinite values")
    return anisotropy, (PD1, PD2, PV1, PV2)


def cotan_and_full_mass(
    V: np.ndarray, F: np.ndarray, edges: Edges | None = None
) -> tuple[sp.csc_matrix, sp.csc_matrix]:
    """The cotangent stiffness (positive semi-definite) and the consistent mass of a triangle mesh.

    libigl's formulas (``cotmatrix_entries``, ``massmatrix`` FULL): squared edge lengths, twice
    the area by Kahan's stable Heron formula from the lengths, half the cotangent of a corner as
    ``(b^2 + c^2 - a^2) / (8 A)``; a face adds ``A / 12`` to each edge of the mass and ``A / 6`` to
    each diagonal entry. Both matrices share one pattern: the diagonal and each edge both ways.

    Parameters
    ----------
    V : (n, 3) float64 array
    F : (m, 3) int64 array
        Faces with indices in ``[0, n)``.
    edges : Edges, optional
        ``undirected_edges(F)`` when the caller has it (check_mesh sorts the same edges);
        computed here otherwise.

    Returns
    -------
    stiffness : (n, n) scipy.sparse.csc_matrix
        Sorted indices; a zero-area face gives infinite or NaN entries (which
        :func:`check_operators` refuses).
    mass : (n, n) scipy.sparse.csc_matrix
        The same pattern.
    """
    n = len(V)
    P = corners(V, F)
    # Edge k is opposite corner k, from corner k + 1 to corner k + 2. Per-corner columns: numpy's
    # sort and roll along the short rows of an (m, 3) array cost 15-20x more.
    edge = [P[(k + 2) % 3] - P[(k + 1) % 3] for k in range(3)]
    l2 = [np.einsum("ij,ij->i", e, e) for e in edge]
    c, b, a = _sorted3(*(np.sqrt(x) for x in l2))
    with np.errstate(divide="ignore", invalid="ignore"):
        twice_area = 0.5 * np.sqrt(np.maximum((a + (b + c)) * (c - (a - b)) * (c + (a - b)) * (a + (b - c)), 0.0))
        half_cot = [(l2[(k + 1) % 3] + l2[(k + 2) % 3] - l2[k]) / twice_area / 4.0 for k in range(3)]
    # Half-edge j * m + f runs from F[f, j] to F[f, j + 1], opposite corner j + 2.
    if edges is None:
        edges = undirected_edges(F)
    elif not (
        isinstance(edges, Edges)
        and edges.half.shape == (3 * len(F), 2)
        and np.array_equal(edges.half[: len(F)], F[:, :2])
        and np.array_equal(edges.half[len(F) : 2 * len(F), 1], F[:, 2])
    ):
        raise ValueError(f"edges must be undirected_edges(F) of these faces, got {type(edges).__name__}")
    lo, hi = edges.edges[:, 0], edges.edges[:, 1]
    weight = np.bincount(edges.inverse, np.concatenate([half_cot[2], half_cot[0], half_cot[1]]), minlength=len(lo))
    mass = np.bincount(edges.inverse, np.tile(twice_area / 24.0, 3), minlength=len(lo))
    # Column j (CSC; the matrices are symmetric): the edges (i, j) with i < j, ascending in i,
    # then the diagonal, then the edges (j, i) with i > j, ascending in i.
    below = np.bincount(hi, minlength=n)  # entries above the diagonal in column j: edges with hi == j
    above = np.bincount(lo, minlength=n)
    indptr = np.zeros(n + 1, dtype=np.int64)
    np.cumsum(below + above + 1, out=indptr[1:])
    diagonal = indptr[:-1] + below
    by_hi = stable_sort(hi)[0]  # edges are sorted by (lo, hi): lo ascends within each hi
    rank = np.arange(len(lo))
    upper = indptr[hi[by_hi]] + rank - (np.cumsum(below) - below)[hi[by_hi]]
    lower = diagonal[lo] + 1 + rank - (np.cumsum(above) - above)[lo]
    indices = np.empty(indptr[-1], dtype=np.int32)
    indices[upper], indices[diagonal], indices[lower] = lo[by_hi], np.arange(n), hi
    L = np.empty(indptr[-1])
    L[upper], L[lower] = -weight[by_hi], -weight
    L[diagonal] = np.bincount(lo, weight, n) + np.bincount(hi, weight, n)
    M = np.empty(indptr[-1])
    M[upper], M[lower] = mass[by_hi], mass
    M[diagonal] = np.bincount(F.reshape(-1), np.repeat(twice_area / 12.0, 3), n)
    indptr32 = indptr.astype(np.int32)
    return sp.csc_matrix((L, indices, indptr32), shape=(n, n)), sp.csc_matrix((M, indices, indptr32), shape=(n, n))


def _sorted3(x: np.ndarray, y: np.ndarray, z: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Element-wise ascending ``(smallest, middle, largest)`` of three arrays: a selection, exact."""
    lo, hi = np.minimum(x, y), np.maximum(x, y)
    return np.minimum(lo, z), np.maximum(lo, np.minimum(hi, z)), np.maximum(hi, z)


def _check_scale(V: np.ndarray, name: str) -> None:
    if len(V) and np.all(np.isfinite(V)):  # the mesh checks name the rest
        lo, hi = coordinate_range(V)
        problem = scale_problem(float(np.maximum(-lo, hi).max()), float(np.linalg.norm(hi - lo)))
        if problem:
            raise SolverError(f"{name}: {problem}")


def check_operators(L, M, area: float, *, n: int, name: str = "mesh") -> None:
    """Check that ``L`` and ``M`` are what they claim to be, before a solve trusts them.

    Parameters
    ----------
    L : (n, n) sparse matrix
        Stiffness: symmetric, rows summing to zero.
    M : (n, n) sparse matrix
        Mass: symmetric, summing to ``area``.
    area : float
        The surface area.
    n : int
        The number of vertices.
    name : str
        Named in the error.

    Raises
    ------
    SolverError
        Naming the first check that fails (shape, finiteness, symmetry, row sums, total mass).
    """

    def fail(what):
        raise SolverError(f"{name}: the Laplace-Beltrami operators are wrong: {what}")

    for label, A in (("stiffness", L), ("mass", M)):
        if A.shape != (n, n):
            fail(f"{label} matrix has shape {A.shape}, expected {(n, n)}")
        if A.nnz == 0:
            fail(f"{label} matrix is empty")
        if not np.all(np.isfinite(A.data)):
            fail(f"{label} matrix has NaN or infinite entries")
        scale = np.abs(A.data).max()
        # A (CSC) is symmetric when its CSR form holds the same arrays:
        # cheaper than forming A - A.T.
        A.sum_duplicates()
        R = A.tocsr()
        R.sort_indices()
        same = np.array_equal(A.indptr, R.indptr) and np.array_equal(A.indices, R.indices)
        if not same:
            fail(f"{label} matrix is not symmetric (its sparsity pattern is not)")
        asym = np.abs(A.data - R.data).max()
        if asym > SYMMETRY_RTOL * scale:
            fail(f"{label} matrix is not symmetric (max |A - A^T| = {asym:.3g})")
    diag = L.diagonal()
    if np.any(diag < 0):
        fail("stiffness matrix has a negative diagonal entry (sign convention broken)")
    row = np.abs(L @ np.ones(n)).max()
    if row > ROW_SUM_RTOL * diag.max():
        fail(f"stiffness rows do not sum to zero (max |L 1| = {row:.3g})")
    total = M.sum()
    if not abs(total - area) <= AREA_RTOL * area:
        fail(f"mass matrix sums to {total:.12g}, but the surface area is {area:.12g}")
