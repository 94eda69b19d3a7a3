"""Dense correspondence between two bones of one kind.

For every source vertex, a point on the target surface (triangle + barycentric coordinates):
a similarity pre-alignment (centroids, scale by sqrt(area), principal axes with every sign
choice scored, then ICP with scale, pairing points both ways), then each aligned vertex's
closest point on the target. ``refine="zoomout"`` instead takes the point map from a
functional map between the two Laplace-Beltrami eigenbases refined by ZoomOut (Melzi et al.
2019); measured on bones it is no more accurate and 1-25 times slower (README), so it is not
the default.
:func:`functional_map` gives the map between the eigenbases that a correspondence induces.
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree

from .._repr import summarised
from ..mesh import as_mesh, face_areas, require_valid, surface_area, vertex_normals
from ..spectral.surface import mesh_spectrum

K_START = 6  # eigenfunctions (beyond the constant) of the first functional map
K_FINAL = 40  # ... of the last; ZoomOut adds one a step
SAMPLES = 2000  # source vertices that drive the ZoomOut steps (the last step uses all)
ICP_STEPS = 30
TUKEY = 4.685  # biweight constant, in robust SDs of the residual distances (95% efficiency)
REFINEMENTS = ("closest", "normal", "zoomout")
NORMAL_REACH = 3.0  # a ray's hit is taken up to this many times the vertex's closest distance away


@summarised
@dataclass(frozen=True)
class Alignment:
    """The similarity ``target ~ scale * source @ rotation.T + translation``.

    Parameters
    ----------
    scale : float
    rotation : (3, 3) float array
        Orthogonal; a reflection when ``mirrored``.
    translation : (3,) float array
    mirrored : bool
        ``det(rotation) < 0``.
    distance : float
        Symmetric mean closest-vertex distance after alignment, over sqrt(target area).
    """

    scale: float
    rotation: np.ndarray
    translation: np.ndarray
    mirrored: bool
    distance: float

    def apply(self, points: np.ndarray) -> np.ndarray:
        return self.scale * points @ self.rotation.T + self.translation


@summarised
@dataclass(frozen=True)
class Correspondence:
    """Each source vertex's point on the target.

    Parameters
    ----------
    source, target : str
        The meshes' names.
    triangle : (n,) int array
        Index into the target's faces.
    barycentric : (n, 3) float array
        Coordinates in that triangle.
    points : (n, 3) float array
        The points, in target coordinates.
    alignment : Alignment
        The similarity that pre-aligned the source.
    distance : float
        Mean distance from the aligned source vertices to their points, over sqrt(target area).
    target_faces : (f, 3) int array
        The target's faces (``triangle`` indexes them).
    """

    source: str
    target: str
    triangle: np.ndarray
    barycentric: np.ndarray
    points: np.ndarray
    alignment: Alignment
    distance: float
    target_faces: np.ndarray

    def table(self):
        import pandas as pd

        b, p = self.barycentric, self.points
        return pd.DataFrame(
            {
                "source_vertex": np.arange(len(p)),
                "triangle": self.triangle,
                "b0": b[:, 0],
                "b1": b[:, 1],
                "b2": b[:, 2],
                "x": p[:, 0],
                "y": p[:, 1],
                "z": p[:, 2],
            }
        )

    def polydata(self, source):
        """The source's triangles at the mapped points, as pyvista ``PolyData`` with point arrays
        ``source_vertex`` and ``target_triangle`` (for ParaView and 3D Slicer)."""
        from ..mesh import to_polydata

        surface = to_polydata(source, self.points)
        surface.point_data["source_vertex"] = np.arange(len(self.points))
        surface.point_data["target_triangle"] = self.triangle
        return surface

    def transfer(self, values: np.ndarray) -> np.ndarray:
        """Per-vertex ``values`` of the target (n_target, ...) at the source's points."""
        values = np.asarray(values, float)
        corners = values[self.target_faces[self.triangle]]
        return np.einsum("ij,ij...->i...", self.barycentric, corners)


def _frame(V: np.ndarray, F: np.ndarray):
    """``(centroid, axes, variances, area)`` of the surface, area-weighted; axes as columns by falling
    variance."""
    a = face_areas(V, F)
    centres = V[F].mean(axis=1)
    c = a @ centres / a.sum()
    X = centres - c
    w, E = np.linalg.eigh((X * a[:, None]).T @ X / a.sum())
    return c, E[:, ::-1], w[::-1], float(a.sum())


def _similarity(P: np.ndarray, Q: np.ndarray, weights: np.ndarray | None = None):
    """``(s, R, t)`` minimising ``sum w |s P R^T + t - Q|^2`` over rotations R (Umeyama 1991)."""
    w = np.full(len(P), 1.0 / len(P)) if weights is None else weights / weights.sum()
    mp, mq = w @ P, w @ Q
    A, B = P - mp, Q - mq
    U, S, Wt = np.linalg.svd((B * w[:, None]).T @ A)
    D = np.diag([1.0, 1.0, np.sign(np.linalg.det(U @ Wt))])
    R = U @ D @ Wt
    s = float(np.sum(S * np.diag(D)) / np.sum(w[:, None] * A * A))
    return s, R, mq - s * mp @ R.T


def _tukey(r: np.ndarray) -> np.ndarray:
    """Tukey biweights of residual distances ``r``, at ``TUKEY`` robust SDs (1.4826 x their median)."""
    c = TUKEY * 1.4826 * np.median(r)
    return np.where(r < c, (1 - (r / c) ** 2) ** 2, 0.0) if c > 0 else np.ones_like(r)


def _icp(P, Q, tree_q, s, R, t, steps: int, *, resistant: bool = False):
    """Similarity ICP of points ``P`` onto ``Q``, pairing each way (so the scale cannot shrink onto
    a part of the target). ``resistant``: the pairs weighted by :func:`_tukey` of their distances,
    so that a local difference (a bump) does not pull the whole alignment towards it. Returns
    ``(s, R, t, symmetric mean distance)``; R keeps its determinant."""
    flip = np.diag([1.0, 1.0, np.sign(np.linalg.det(R))])
    P = P @ flip  # ICP on the mirrored copy when R is improper, so the rotation stays proper
    R = R @ flip
    distance = np.inf
    for _ in range(steps):
        moved = s * P @ R.T + t
        d_pq, to_q = tree_q.query(moved)
        d_qp, to_p = cKDTree(moved).query(Q)
        previous, distance = distance, 0.5 * (d_pq.mean() + d_qp.mean())
        weights = _tukey(np.concatenate([d_qp, d_pq])) if resistant else None
        s, R, t = _similarity(np.vstack([P, P[to_p]]), np.vstack([Q[to_q], Q]), weights)
        if previous - distance <= 1e-4 * distance:  # settled: the mean distance moves by < 1e-4 of itself
            break
    return s, R @ flip, t, float(distance)


PREALIGN = ("axes", "none")
CLOSE_AXES = 1.3  # principal variances closer than this ratio: their axes may swap between subjects


def _candidates(Es, ws, Et, wt):
    """Rotations from the source's principal axes to the target's: every sign choice, and the swaps
    of axes whose variances are too close to order reliably."""
    orders = [(0, 1, 2)]
    for a, b in ((0, 1), (1, 2)):
        if max(ws[a] / ws[b], wt[a] / wt[b]) < CLOSE_AXES:
            orders.append(tuple(b if i == a else a if i == b else i for i in range(3)))
    for order in orders:
        for signs in itertools.product((1.0, -1.0), repeat=3):
            yield Et[:, order] @ np.diag(signs) @ Es.T


def align(
    source,
    target,
    *,
    mirror: bool | None = False,
    prealign: str = "axes",
    steps: int = ICP_STEPS,
    resistant: bool = False,
) -> Alignment:
    """The similarity taking ``source`` onto ``target``.

    ``prealign="axes"``: the principal axes under every sign choice (and swaps of axes of near-equal
    variance), each refined by ICP on a sample, the closest kept; ``"none"``: the meshes are already
    in one frame (centroids and scale only). Then ICP with scale on all vertices.

    Parameters
    ----------
    source, target : Mesh, pyvista.PolyData or (V, F)
    mirror : bool or None
        False: proper rotations; True: reflections only; None: both.
    prealign : {"axes", "none"}
    steps : int
        ICP iterations.
    resistant : bool
        Then ICP again with Tukey weights on the pair distances, so a local difference does not
        pull the fit.

    Returns
    -------
    Alignment
    """
    if prealign not in PREALIGN:
        raise ValueError(f"prealign must be one of {PREALIGN}, got {prealign!r}")
    S, T = as_mesh(source), as_mesh(target)
    cs, Es, ws, As = _frame(S.vertices, S.faces)
    ct, Et, wt, At = _frame(T.vertices, T.faces)
    scale = np.sqrt(At / As)
    wanted = {False: (1.0,), True: (-1.0,), None: (1.0, -1.0)}[mirror]
    if prealign == "none":
        rotations = [np.diag([d, 1.0, 1.0]) for d in wanted]
    else:
        rotations = [R for R in _candidates(Es, ws, Et, wt) if np.sign(np.linalg.det(R)) in wanted]
    rng = np.random.default_rng(0)
    P = S.vertices[rng.choice(len(S.vertices), min(2000, len(S.vertices)), replace=False)]
    Q = T.vertices[rng.choice(len(T.vertices), min(2000, len(T.vertices)), replace=False)]
    tree = cKDTree(Q)
    trials = (
        [_icp(P, Q, tree, scale, R, ct - scale * cs @ R.T, 15) for R in rotations]
        if len(rotations) > 1
        else [(scale, rotations[0], ct - scale * cs @ rotations[0].T, 0.0)]
    )
    best = min(trials, key=lambda trial: trial[3])
    s, R, t, distance = _icp(S.vertices, T.vertices, cKDTree(T.vertices), *best[:3], steps)
    if resistant:  # from the plain fit, which brings the pairs close enough to weigh them
        s, R, t, distance = _icp(S.vertices, T.vertices, cKDTree(T.vertices), s, R, t, steps, resistant=True)
    return Alignment(s, R, t, bool(np.linalg.det(R) < 0), distance / np.sqrt(At))


def _nearest(queries: np.ndarray, points: np.ndarray) -> np.ndarray:
    """Index of the nearest row of ``points`` for every row of ``queries`` (brute force in blocks:
    faster than a k-d tree in 20-40 dimensions)."""
    norms = np.einsum("ij,ij->i", points, points)
    out = np.empty(len(queries), dtype=np.int64)
    for a in range(0, len(queries), 2048):
        q = queries[a : a + 2048]
        out[a : a + 2048] = np.argmin(norms[None, :] - 2.0 * q @ points.T, axis=1)
    return out


def zoomout(
    Phi_s, Phi_t, mass_s, vertex, *, k_start: int = K_START, k_final: int = K_FINAL, samples: np.ndarray | None = None
):
    """ZoomOut (Melzi et al. 2019): a point map refined through functional maps of growing size.

    From the point map ``vertex``, the functional map of ``k_start`` eigenfunctions, then one more
    eigenfunction a step up to ``k_final``, the point map recomputed each step (on ``samples`` of
    the source vertices, all at the end).

    Parameters
    ----------
    Phi_s : (n_s, K) float array
        The source's basis (:func:`unit_area_basis`).
    Phi_t : (n_t, K) float array
        The target's.
    mass_s : (n_s, n_s) sparse matrix
        The source's mass.
    vertex : (n_s,) int array
        A target vertex per source vertex.
    k_start, k_final : int
    samples : (s,) int array, optional
        Source vertices the steps use.

    Returns
    -------
    C : (k_final + 1, k_final + 1) float64 array
    vertex : (n_s,) int array
    """
    rows = np.arange(len(Phi_s)) if samples is None else samples
    for k in range(k_start, k_final + 1):
        m = k + 1
        if samples is None:
            C = (mass_s @ Phi_s[:, :m]).T @ Phi_t[vertex, :m]
        else:
            C = np.linalg.lstsq(Phi_s[rows, :m], Phi_t[vertex[rows], :m], rcond=None)[0]
        if k < k_final:
            vertex = vertex.copy()
            vertex[rows] = _nearest(Phi_s[rows, : m + 1] @ _grow(C), Phi_t[:, : m + 1])
    vertex = _nearest(Phi_s[:, : k_final + 1] @ C, Phi_t[:, : k_final + 1])
    return C, vertex


def _grow(C):
    """The map of one more eigenfunction, the new one mapped to itself (ZoomOut's upsampling)."""
    m = len(C)
    G = np.zeros((m + 1, m + 1))
    G[:m, :m] = C
    G[m, m] = 1.0
    return G


def _closest_on_triangles(q, A, B, C):
    """Closest point to ``q`` on triangles ``ABC`` in any dimension (Ericson's regions, dot
    products only): ``(distance^2, barycentric (m, 3))``; rows of ``q, A, B, C`` pair up."""

    def dot(u, v):
        return np.einsum("ij,ij->i", u, v)

    ab, ac, ap = B - A, C - A, q - A
    d1, d2 = dot(ab, ap), dot(ac, ap)
    bp, cp = q - B, q - C
    d3, d4, d5, d6 = dot(ab, bp), dot(ac, bp), dot(ab, cp), dot(ac, cp)
    va, vb, vc = d3 * d6 - d5 * d4, d5 * d2 - d1 * d6, d1 * d4 - d3 * d2
    with np.errstate(divide="ignore", invalid="ignore"):
        denom = va + vb + vc
        v, w = vb / denom, vc / denom
        bary = np.column_stack([1 - v - w, v, w])  # inside
        t_ab, t_ac, t_bc = d1 / (d1 - d3), d2 / (d2 - d6), (d4 - d3) / ((d4 - d3) + (d5 - d6))
    one, zero = np.ones_like(d1), np.zeros_like(d1)
    cases = [  # Ericson's order: the first region that holds wins
        ((d1 <= 0) & (d2 <= 0), (one, zero, zero)),
        ((d3 >= 0) & (d4 <= d3), (zero, one, zero)),
        ((vc <= 0) & (d1 >= 0) & (d3 <= 0), (1 - t_ab, t_ab, zero)),
        ((d6 >= 0) & (d5 <= d6), (zero, zero, one)),
        ((vb <= 0) & (d2 >= 0) & (d6 <= 0), (1 - t_ac, zero, t_ac)),
        ((va <= 0) & (d4 - d3 >= 0) & (d5 - d6 >= 0), (zero, 1 - t_bc, t_bc)),
    ]
    for mask, value in reversed(cases):
        bary = np.where(mask[:, None], np.column_stack(value), bary)
    bary = np.nan_to_num(bary, nan=1.0 / 3.0)
    point = bary[:, :1] * A + bary[:, 1:2] * B + bary[:, 2:] * C
    return np.einsum("ij,ij->i", q - point, q - point), bary


def _vertex_faces(F: np.ndarray, n: int):
    """``(offsets, faces)``: the faces around each vertex, CSR-style."""
    order = np.argsort(F.ravel(), kind="stable")
    counts = np.bincount(F.ravel(), minlength=n)
    return np.concatenate([[0], np.cumsum(counts)]), order // 3


def _on_triangles(queries, embedding, F, vertex):
    """The point of the triangles around each query's nearest vertex closest to it in ``embedding``."""
    offsets, faces = _vertex_faces(F, len(embedding))
    best_d = np.full(len(queries), np.inf)
    triangle = np.empty(len(queries), dtype=np.int64)
    bary = np.zeros((len(queries), 3))
    counts = offsets[vertex + 1] - offsets[vertex]
    for j in range(int(counts.max())):
        has = np.flatnonzero(counts > j)
        f = faces[offsets[vertex[has]] + j]
        d, b = _closest_on_triangles(queries[has], *(embedding[F[f, c]] for c in range(3)))
        better = d < best_d[has]
        i = has[better]
        best_d[i], triangle[i], bary[i] = d[better], f[better], b[better]
    return triangle, bary


def _along_normals(P, N, V, F, closest, triangle, bary):
    """Each point of ``P`` moved along its unit normal ``N`` (either way) to the nearest crossing of
    the surface ``(V, F)`` whose triangle faces the same way, within ``NORMAL_REACH`` times its
    closest distance (at least a longest edge); a point with no such crossing keeps its closest
    point ``closest`` (``triangle``, ``bary``). The crossing is sought first among the triangles
    nearest the ray's meeting with the closest point's tangent plane (exact on a flat patch), then
    among all triangles within reach for the rays that found none there."""
    A, B, C = V[F[:, 0]], V[F[:, 1]], V[F[:, 2]]
    edge = float(max(np.linalg.norm(X - Y, axis=1).max() for X, Y in ((B, A), (C, B), (A, C))))
    reach = np.maximum(NORMAL_REACH * np.linalg.norm(closest - P, axis=1), edge)
    tree = cKDTree((A + B + C) / 3)
    triangles = (A, B - A, C - A, np.cross(B - A, C - A))
    triangle, bary = triangle.copy(), bary.copy()
    estimate = P + np.einsum("ij,ij->i", closest - P, N)[:, None] * N
    f = tree.query(estimate, k=min(16, len(F)))[1].reshape(len(P), -1)
    i = np.repeat(np.arange(len(P)), f.shape[1])
    found = _crossings(P, N, triangles, reach, i, f.ravel(), triangle, bary)
    missed = np.flatnonzero(~found)
    for a in range(0, len(missed), 512):
        rows = missed[a : a + 512]
        near = tree.query_ball_point(P[rows], reach[rows] + edge)
        i = np.repeat(rows, [len(n) for n in near])
        _crossings(P, N, triangles, reach, i, np.concatenate([np.asarray(n, np.int64) for n in near]), triangle, bary)
    return triangle, bary


def _crossings(P, N, triangles, reach, i, f, triangle, bary) -> np.ndarray:
    """Moller-Trumbore for the pairs (ray ``i``, triangle ``f``): the nearest crossing of each ray
    within its reach by a triangle facing its way written into ``triangle`` and ``bary``; which
    rays of ``P`` found one."""
    A, e1, e2, normal = (X[f] for X in triangles)
    d = N[i]
    h = np.cross(d, e2)
    det = np.einsum("ij,ij->i", e1, h)
    with np.errstate(divide="ignore", invalid="ignore"):
        to_p = P[i] - A
        u = np.einsum("ij,ij->i", to_p, h) / det
        q = np.cross(to_p, e1)
        v = np.einsum("ij,ij->i", d, q) / det
        s = np.abs(np.einsum("ij,ij->i", e2, q) / det)
    hit = (u >= 0) & (v >= 0) & (u + v <= 1) & (s <= reach[i]) & (np.einsum("ij,ij->i", normal, d) > 0)
    i, f, u, v, s = i[hit], f[hit], u[hit], v[hit], s[hit]
    order = np.lexsort((s, i))
    i, f, u, v = i[order], f[order], u[order], v[order]
    first = np.r_[True, i[1:] != i[:-1]] if len(i) else np.zeros(0, bool)
    i, f, u, v = i[first], f[first], u[first], v[first]
    triangle[i], bary[i] = f, np.column_stack([1 - u - v, u, v])
    found = np.zeros(len(P), bool)
    found[i] = True
    return found


def correspond(
    source,
    target,
    *,
    mirror: bool | None = False,
    prealign: str = "axes",
    refine: str = "closest",
    k_final: int = K_FINAL,
    seed: int = 0,
    resistant: bool = False,
    anisotropy=None,
) -> Correspondence:
    """Every source vertex's corresponding point on ``target`` (two bones of one kind).

    Parameters
    ----------
    source, target : Mesh, pyvista.PolyData or (V, F)
        Each checked as for a spectrum (:func:`carpalspec.repair` a defective one first).
    mirror : bool or None
        False (same side), True (a left bone against a right one: the source is mirrored first)
        or None (both tried, the better alignment kept; ``alignment.mirrored`` says which).
    prealign : {"axes", "none"}
        See :func:`align`.
    refine : {"closest", "normal", "zoomout"}
        ``"closest"``: each aligned vertex's closest point on the target; ``"normal"``: the nearest
        crossing of the target along the source vertex's normal (a local feature keeps its height,
        where closest points slide off its flanks); ``"zoomout"``: the functional-map point map of
        ``k_final`` eigenfunctions (:func:`zoomout`).
    k_final : int
        Eigenfunctions of ``"zoomout"``.
    seed : int
        Of the samples ICP and ZoomOut use.
    resistant : bool
        The alignment's ICP with Tukey weights (:func:`align`).
    anisotropy : Anisotropy, optional
        ``"zoomout"``'s eigenfunctions of this anisotropic operator instead of the isotropic one.

    Returns
    -------
    Correspondence

    Raises
    ------
    MeshDefectError
        For a mesh whose spectrum would not be well defined.
    """
    import igl

    if refine not in REFINEMENTS:
        raise ValueError(f"refine must be one of {', '.join(map(repr, REFINEMENTS))}, got {refine!r}")
    if anisotropy is not None and refine != "zoomout":
        raise ValueError(f'anisotropy changes only refine="zoomout" (its eigenfunctions), got refine={refine!r}')
    S, T = as_mesh(source), as_mesh(target)
    for mesh in (S, T):
        require_valid(mesh)  # MeshDefectError naming the mesh and its defects
    alignment = align(S, T, mirror=mirror, prealign=prealign, resistant=resistant)
    moved = alignment.apply(S.vertices)
    if refine in ("closest", "normal"):
        _, triangle, points = igl.point_mesh_squared_distance(moved, T.vertices, T.faces)
        triangle = np.asarray(triangle, np.int64)
        bary = _closest_on_triangles(points, *(T.vertices[T.faces[triangle, c]] for c in range(3)))[1]
        if refine == "normal":
            normals = vertex_normals(moved, S.faces) * (-1.0 if alignment.mirrored else 1.0)  # a mirror turns the faces
            triangle, bary = _along_normals(moved, normals, T.vertices, T.faces, points, triangle, bary)
    else:
        operator = {"stiffness": "anisotropic", "anisotropy": anisotropy} if anisotropy is not None else {}
        (Phi_s, mass_s, _), (Phi_t, _, _) = (unit_area_basis(m, k_final, **operator) for m in (S, T))
        vertex = cKDTree(T.vertices).query(moved)[1]
        samples = np.random.default_rng(seed).choice(len(moved), min(SAMPLES, len(moved)), replace=False)
        C, vertex = zoomout(Phi_s, Phi_t, mass_s, vertex, k_final=k_final, samples=samples)
        triangle, bary = _on_triangles(Phi_s @ C, Phi_t, T.faces, vertex)
    points = np.einsum("ij,ijk->ik", bary, T.vertices[T.faces[triangle]])
    distance = float(np.linalg.norm(points - moved, axis=1).mean() / np.sqrt(surface_area(T)))
    return Correspondence(S.name, T.name, triangle, bary, points, alignment, distance, T.faces)


def functional_map(correspondence: Correspondence, source_basis, target_basis) -> np.ndarray:
    """The functional map ``C`` of a correspondence: ``Phi_target o map ~ Phi_source @ C``.

    Each target eigenfunction is carried to the source through the correspondence and expanded in
    the source's eigenbasis. Near an isometry ``C`` is near orthogonal; ``|C[i, j]|`` large: source
    mode i is target mode j.

    Parameters
    ----------
    correspondence : Correspondence
    source_basis, target_basis : tuple
        ``(Phi, M, values)`` of :func:`unit_area_basis`: row/column 0 the constant, then mode 1, 2, ...

    Returns
    -------
    (k + 1, k + 1) float64 array
    """
    Phi_s, mass_s = source_basis[:2]
    Phi_t = target_basis[0]
    return (mass_s @ Phi_s).T @ correspondence.transfer(Phi_t)


def cycle_error(
    forward: Correspondence, backward: Correspondence, source_vertices: np.ndarray, source_area: float
) -> float:
    """Mean distance between each source vertex and its image under source, target, source again.

    Parameters
    ----------
    forward, backward : Correspondence
        Source to target, and target to source.
    source_vertices : (n, 3) float array
    source_area : float

    Returns
    -------
    float
        Over sqrt(source area): 0 for a bijective pair of maps.
    """
    back = forward.transfer(backward.points)
    return float(np.linalg.norm(back - source_vertices, axis=1).mean() / np.sqrt(source_area))


def unit_area_basis(mesh, k: int = K_FINAL, *, mass: str = "voronoi", stiffness: str = "cotan", anisotropy=None):
    """The constant and the first ``k`` eigenfunctions of a mesh scaled to unit area.

    Orthonormal under the mass ``M`` of the unit-area mesh, so that bases of bones of any size
    compare (:func:`correspond`, :func:`functional_map`).

    Parameters
    ----------
    mesh : Mesh, pyvista.PolyData or (V, F)
    k : int
    mass : {"voronoi", "full", "barycentric"}
    stiffness : {"cotan", "intrinsic_delaunay", "anisotropic"}
    anisotropy : Anisotropy, optional
        The anisotropic operator's settings (``stiffness="anisotropic"``).

    Returns
    -------
    Phi : (n, k + 1) float64 array
    M : (n, n) sparse matrix
    values : (k + 1,) float64 array
    """
    spec, ops = mesh_spectrum(as_mesh(mesh), k, mass=mass, stiffness=stiffness, anisotropy=anisotropy)
    Phi = np.column_stack([np.ones(len(spec.vectors)), spec.vectors * np.sqrt(spec.area)])
    return Phi, ops.mass / spec.area, np.asarray(spec.values)
