"""Where on the bone: a cohort on one template, mean shapes, per-vertex group maps.

Every subject's bone is mapped onto one template (:func:`carpalspec.correspond`, template ->
subject), so vertex ``v`` of the template has a corresponding point on every subject. The
corresponded positions are superimposed by generalised Procrustes analysis (with scale, or
without for the size-inclusive version), giving a mean bone in template connectivity; the
mean is then taken as the template once more (re-templating) so that no subject's
tessellation is favoured. Each subject's signed normal displacement from the mean is tested
between the groups at every vertex (Welch t; Hotelling's T^2 on the 3-D displacement), with
family-wise error control by the maximum over the vertices under relabelling, and
threshold-free cluster enhancement (TFCE, Smith and Nichols 2009) on the mesh.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp
from scipy.sparse.csgraph import connected_components

from .. import stats
from .._repr import summarised
from ..mesh import as_mesh, simplify, undirected_edges, vertex_areas, vertex_normals
from .dense import _similarity, _tukey, correspond

PROCRUSTES_STEPS = 20
TFCE_E, TFCE_H = 1.0, 2.0  # extent and height exponents of TFCE for surfaces (Smith and Nichols 2009)
TFCE_DH = 0.2  # threshold step of TFCE, in t: one for every relabelling, so the statistic is one function
LOCAL_PERMUTATIONS = 1000


@summarised
@dataclass(frozen=True)
class OnTemplate:
    """A cohort of one bone in template connectivity.

    Parameters
    ----------
    template : str
        The template mesh's name.
    faces : (f, 3) int array
        The template's faces.
    positions : (n, m, 3) float array
        ``positions[i]``: subject ``subjects[i]``'s point for each template vertex, in its own frame.
    subjects : tuple of str
    distances : (n,) float array
        Each correspondence's mean distance, over sqrt(area).
    correspondences : tuple of Correspondence
    """

    template: str
    faces: np.ndarray
    positions: np.ndarray
    subjects: tuple
    distances: np.ndarray
    correspondences: tuple


@summarised
@dataclass(frozen=True)
class MeanShape:
    """Generalised Procrustes of corresponded positions.

    Parameters
    ----------
    mean : (m, 3) float array
        The mean shape (the template's connectivity).
    aligned : (n, m, 3) float array
        Each subject superimposed on it.
    sizes : (n,) float array
        Each subject's centroid size.
    scale : bool
        Whether every shape was brought to the mean size (size removed, mm at the mean size).
    """

    mean: np.ndarray
    aligned: np.ndarray
    sizes: np.ndarray
    scale: bool


def on_template(template, meshes, *, names=None, prealign: str = "axes", refine: str = "normal") -> OnTemplate:
    """Map a template onto each of ``meshes`` (same bone and side): their points per template vertex.

    Parameters
    ----------
    template : Mesh, pyvista.PolyData or (V, F)
    meshes : sequence of Mesh, pyvista.PolyData or (V, F)
    names : sequence of str, optional
        The subjects (default the meshes' names).
    prealign : {"axes", "none"}
    refine : {"closest", "normal", "zoomout"}
        As in :func:`~carpalspec.correspondence.dense.correspond`.

    Returns
    -------
    OnTemplate
    """
    template = as_mesh(template)
    names = tuple(names or (as_mesh(m).name for m in meshes))
    maps = tuple(correspond(template, mesh, prealign=prealign, refine=refine, resistant=True) for mesh in meshes)
    return OnTemplate(
        template.name,
        template.faces,
        np.array([c.points for c in maps]),
        names,
        np.array([c.distance for c in maps]),
        maps,
    )


def _resistant_fit(shape, mean, scale: bool, steps: int = 10):
    """``shape`` superimposed on ``mean`` by a similarity (rotation only when ``scale`` is False)
    fitted with Tukey biweights on the residual distances, so that a local difference (a larger
    bump) is not spread over the whole bone by the centroid and the size shifting towards it."""
    w = np.ones(len(shape))
    for _ in range(steps):
        s, R, t = _similarity(shape, mean, w)
        s = s if scale else 1.0
        if not scale:
            t = (w @ mean - w @ shape @ R.T) / w.sum()
        moved = s * shape @ R.T + t
        r = np.linalg.norm(moved - mean, axis=1)
        if np.median(r) <= 0:
            break
        w, previous = _tukey(r), w
        if np.max(np.abs(w - previous)) < 1e-3:  # the weights have settled
            break
    return moved


def procrustes(positions: np.ndarray, *, scale: bool = True, steps: int = PROCRUSTES_STEPS) -> MeanShape:
    """Generalised Procrustes analysis of corresponded positions.

    Each shape is superimposed on the running mean (rotation and translation, and scale with
    ``scale``) by a resistant fit until the mean settles; the mean keeps the mean centroid size.

    Parameters
    ----------
    positions : (n, m, 3) float array
    scale : bool
    steps : int
        Iterations at most.

    Returns
    -------
    MeanShape
    """
    X = np.asarray(positions, float) - positions.mean(axis=1, keepdims=True)
    sizes = np.sqrt(np.sum(X**2, axis=(1, 2)))
    size = sizes.mean()
    mean = X[0] * size / sizes[0]
    for _ in range(steps):
        aligned = np.array([_resistant_fit(shape, mean, scale) for shape in X])
        new = aligned.mean(axis=0)
        new = (new - new.mean(axis=0)) * size / np.sqrt(np.sum((new - new.mean(axis=0)) ** 2))
        # 1e-5 of the size (0.3 um on a 30 mm bone): below any displacement read off, and above the slow
        # turn of the whole superimposition that Procrustes leaves free (~1e-6 of the size a step)
        if np.max(np.abs(new - mean)) < 1e-5 * size:
            break
        mean = new
    return MeanShape(mean, aligned, sizes, scale)


def normal_displacement(shape: MeanShape, faces: np.ndarray) -> np.ndarray:
    """Each subject's signed displacement from the mean along the mean's outward normal.

    Parameters
    ----------
    shape : MeanShape
    faces : (f, 3) int array

    Returns
    -------
    (n, m) float64 array
    """
    normals = vertex_normals(shape.mean, faces)
    return np.einsum("nmk,mk->nm", shape.aligned - shape.mean, normals)


RESOLUTION_REDUCTIONS = (0.2, 0.4)  # shares of the mean bone's faces removed in the copies that measure the pipeline
RESOLUTION_QUANTILE = 0.95


def pipeline_resolution(mean: np.ndarray, faces: np.ndarray, *, prealign: str = "axes") -> float:
    """The pipeline's own reproducibility (mesh units): the ``RESOLUTION_QUANTILE`` quantile over the
    vertices of the normal displacement that remeshed copies of the mean bone get from the mean bone
    through the correspondence and the resistant superimposition the subjects go through. The mean
    bone does not differ from its copies, so a displacement this small may be the pipeline's own
    change (of the tessellations, the alignment, the fit) rather than the bones'."""
    template = as_mesh((mean, faces))
    normals = vertex_normals(mean, faces)
    displacements = []
    for reduction in RESOLUTION_REDUCTIONS:
        copy = simplify(template, reduction)
        points = correspond(template, copy, prealign=prealign, refine="normal", resistant=True).points
        moved = _resistant_fit(points - points.mean(axis=0), mean - mean.mean(axis=0), scale=True)
        displacements.append(np.einsum("mk,mk->m", moved - (mean - mean.mean(axis=0)), normals))
    return float(np.quantile(np.abs(np.concatenate(displacements)), RESOLUTION_QUANTILE))


def within_group_sd(D: np.ndarray, code: np.ndarray) -> np.ndarray:
    """The pooled within-group SD of each column of ``D`` (n, m) for 0/1 ``code``: how much the
    subjects of one group vary at each vertex."""
    code = np.asarray(code)
    groups = [D[code == g] for g in (0, 1)]
    dof = sum(len(x) - 1 for x in groups)
    return np.sqrt(sum((len(x) - 1) * x.var(axis=0, ddof=1) for x in groups) / dof)


def tfce(values: np.ndarray, edges: np.ndarray, areas: np.ndarray, *, dh: float = TFCE_DH) -> np.ndarray:
    """Threshold-free cluster enhancement of per-vertex maps, signed.

    For positive and negative values apart, ``sum_h e(h)^E h^H dh`` over thresholds
    ``h = dh, 2 dh, ...`` up to each map's largest ``|value|``, ``e(h)`` the area of the vertex's
    connected region above ``h``. ``dh`` is fixed, not a share of the observed map's largest value:
    a step that depended on the labelling would make the observed and the relabelled maps'
    statistics different functions, and the permutation test inexact. The b maps are one
    block-diagonal graph per threshold.

    Parameters
    ----------
    values : (m,) or (b, m) float array
        One map, or b maps at once.
    edges : (e, 2) int array
    areas : (m,) float array
        Each vertex's area.
    dh : float
        The threshold step.

    Returns
    -------
    (m,) or (b, m) float64 array
    """
    X = np.atleast_2d(np.asarray(values, float))
    b, n = X.shape
    top = float(np.max(np.abs(X)))
    out = np.zeros((b, n))
    if top <= 0:
        return out.reshape(np.shape(values))
    offset = (np.arange(b) * n)[:, None]
    area = np.tile(areas, b)
    for sign in (1.0, -1.0):
        for h in dh * np.arange(1, int(np.floor(top / dh * (1 + 1e-12))) + 1):
            above = (sign * X >= h).ravel()
            if not above.any():
                break
            keep = above.reshape(b, n)[:, edges[:, 0]] & above.reshape(b, n)[:, edges[:, 1]]
            row, e = np.nonzero(keep)
            graph = sp.coo_matrix(
                (np.ones(len(e)), (edges[e, 0] + offset[row, 0], edges[e, 1] + offset[row, 0])), shape=(b * n, b * n)
            )
            _, label = connected_components(graph, directed=False)
            extent = np.bincount(label[above], area[above])
            out.ravel()[above] += sign * extent[label[above]] ** TFCE_E * h**TFCE_H * dh
    return out.reshape(np.shape(values))


SE_FLOOR_QUANTILE = 0.5  # of the standard errors over the vertices, added to each (see welch_t)


def welch_t(D: np.ndarray, codes: np.ndarray) -> np.ndarray:
    """Welch t per column for every relabelling, group 1 minus group 0, with a floor on the standard error.

    ``(m1 - m0) / sqrt(se^2 + s0^2)``, ``s0`` the ``SE_FLOOR_QUANTILE`` quantile of the map's
    standard errors (Tusher et al. 2001's fudge factor). Where the subjects barely vary (a node of
    the shape variation) a tiny difference would otherwise give an enormous t, and the largest t
    would be found there, not where the groups differ most.

    Parameters
    ----------
    D : (n, m) float array
    codes : (b, n) int array
        0/1 group codes, a relabelling per row.

    Returns
    -------
    (b, m) float64 array
    """
    codes = np.atleast_2d(codes).astype(float)
    n1 = codes.sum(axis=1, keepdims=True)
    n0 = codes.shape[1] - n1
    s1, s0 = codes @ D, (1 - codes) @ D
    q1, q0 = codes @ D**2, (1 - codes) @ D**2
    m1, m0 = s1 / n1, s0 / n0
    v1, v0 = (q1 - n1 * m1**2) / (n1 - 1), (q0 - n0 * m0**2) / (n0 - 1)
    se2 = np.maximum(v1, 0) / n1 + np.maximum(v0, 0) / n0
    floor = np.quantile(np.sqrt(se2), SE_FLOOR_QUANTILE, axis=1, keepdims=True) ** 2 if SE_FLOOR_QUANTILE else 0.0
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.nan_to_num((m1 - m0) / np.sqrt(se2 + floor))


def hotelling_vertices(A: np.ndarray, codes: np.ndarray) -> np.ndarray:
    """Two-sample Hotelling T^2 per vertex of 3-D displacements with pooled covariance, per relabelling.

    The total cross-products are shared by all rows of ``codes``.

    Parameters
    ----------
    A : (n, m, 3) float array
        Each subject's displacement at each vertex.
    codes : (b, n) int array
        0/1 group codes, a relabelling per row.

    Returns
    -------
    (b, m) float64 array
    """
    codes = np.atleast_2d(codes).astype(float)
    n = A.shape[0]
    n1 = codes.sum(axis=1)[:, None, None]
    n0 = n - n1
    flat = A.reshape(n, -1)
    m1 = (codes @ flat).reshape(len(codes), *A.shape[1:]) / n1
    m0 = ((1 - codes) @ flat).reshape(len(codes), *A.shape[1:]) / n0
    total = np.einsum("nmi,nmj->mij", A, A)
    S = (
        total - n1[..., None] * np.einsum("bmi,bmj->bmij", m1, m1) - n0[..., None] * np.einsum("bmi,bmj->bmij", m0, m0)
    ) / (n - 2)
    S += np.eye(3) * 1e-12 * np.trace(S, axis1=2, axis2=3)[..., None, None]  # a flat direction: no inverse
    d = m1 - m0
    return (n1 * n0 / n)[..., 0] * np.einsum("bmi,bmi->bm", d, np.linalg.solve(S, d[..., None])[..., 0])


@summarised
@dataclass(frozen=True)
class VertexTests:
    """Per-vertex group maps on the mean shape.

    Parameters
    ----------
    t : (m,) float array
        Welch t, group 2 minus group 1.
    p_fwe : (m,) float array
        Family-wise p against the maximum ``|t|`` over vertices.
    tfce : (m,) float array
        Threshold-free cluster enhancement of t.
    p_tfce : (m,) float array
        Against the maximum ``|TFCE|``.
    hotelling : (m,) float array
        T^2 of the 3-D displacement.
    p_hotelling : (m,) float array
        Against the maximum T^2.
    p_fdr : (m,) float array
        Benjamini-Hochberg of each vertex's own permutation p.
    effect : (m,) float array
        Hedges' g per vertex.
    mean_difference : (m,) float array
        The groups' mean difference of normal displacement, mm.
    relabellings : int
    exact : bool
        As in the global tests.
    """

    t: np.ndarray
    p_fwe: np.ndarray
    tfce: np.ndarray
    p_tfce: np.ndarray
    hotelling: np.ndarray
    p_hotelling: np.ndarray
    p_fdr: np.ndarray
    effect: np.ndarray
    mean_difference: np.ndarray
    relabellings: int
    exact: bool


def vertex_tests(
    D: np.ndarray,
    A: np.ndarray,
    code: np.ndarray,
    faces: np.ndarray,
    areas: np.ndarray,
    *,
    n_permutations: int = LOCAL_PERMUTATIONS,
    seed: int = 0,
) -> VertexTests:
    """Group tests at every vertex of normal and 3-D displacements.

    Relabellings as :func:`carpalspec.stats.permutation_test` draws them (all when there are at
    most ``n_permutations``); FWE p-values are ``(b + 1) / (m + 1)`` against the maximum over
    vertices (the identity counted once when exact).

    Parameters
    ----------
    D : (n, m) float array
        Normal displacements.
    A : (n, m, 3) float array
        3-D displacements.
    code : (n,) int array
        0/1 per subject.
    faces : (f, 3) int array
    areas : (m,) float array
    n_permutations : int
    seed : int

    Returns
    -------
    VertexTests
    """
    code = np.asarray(code, int)
    sizes = (int(np.sum(code == 0)), int(np.sum(code == 1)))
    if min(sizes) < 2:
        raise ValueError(f"per-vertex tests need two groups of at least 2 subjects, have {sizes[0]} and {sizes[1]}")
    edges = undirected_edges(faces).edges
    order = np.argsort(code, kind="stable")  # relabelling codes index subjects group 0 first
    D, A, code = D[order], A[order], code[order]
    t = welch_t(D, code)[0]
    observed_tfce = tfce(t, edges, areas)
    T2 = hotelling_vertices(A, code)[0]
    chunks, exact, count = stats.relabellings(sizes, n_permutations, seed, max_exact=n_permutations)
    max_t, max_tfce, max_h = [], [], []
    exceed = np.zeros(D.shape[1])
    for chunk in chunks:
        for a in range(0, len(chunk), 100):  # 100 maps at a time: memory ~ 100 x vertices
            codes = chunk[a : a + 100]
            T = welch_t(D, codes)
            max_t.append(np.max(np.abs(T), axis=1))
            exceed += np.sum(np.abs(T) >= np.abs(t) * (1 - 1e-12), axis=0)
            max_tfce.append(np.max(np.abs(tfce(T, edges, areas)), axis=1))
            max_h.append(np.max(hotelling_vertices(A, codes), axis=1))
    max_t, max_tfce, max_h = np.concatenate(max_t), np.concatenate(max_tfce), np.concatenate(max_h)

    def fwe(observed, null):
        hits = np.sum(null[None, :] >= observed[:, None] * (1 - 1e-12), axis=1)
        return hits / count if exact else (hits + 1) / (count + 1)

    p_raw = exceed / count if exact else (exceed + 1) / (count + 1)
    n1, n0 = sizes[1], sizes[0]
    pooled = within_group_sd(D, code)
    difference = D[code == 1].mean(axis=0) - D[code == 0].mean(axis=0)
    with np.errstate(divide="ignore", invalid="ignore"):
        g = np.nan_to_num(difference / pooled) * (1 - 3 / (4 * (n1 + n0) - 9))
    return VertexTests(
        t,
        fwe(np.abs(t), max_t),
        observed_tfce,
        fwe(np.abs(observed_tfce), max_tfce),
        T2,
        fwe(T2, max_h),
        stats.benjamini_hochberg(p_raw),
        g,
        difference,
        count,
        exact,
    )


def regions(
    significant: np.ndarray, t: np.ndarray, vertices: np.ndarray, faces: np.ndarray, difference=None
) -> list[dict]:
    """Connected regions of significant vertices on the mesh, largest first.

    Parameters
    ----------
    significant : (m,) bool array
    t : (m,) float array
    vertices : (m, 3) float array
    faces : (f, 3) int array
    difference : (m,) float array, optional
        The groups' mean difference, reported at each peak.

    Returns
    -------
    list of dict
        Per region: its vertices, area (of their lumped areas), peak ``|t|``, its vertex and
        position, and the difference there.
    """
    n = len(vertices)
    edges = undirected_edges(faces).edges
    keep = significant[edges[:, 0]] & significant[edges[:, 1]]
    graph = sp.coo_matrix((np.ones(keep.sum()), (edges[keep, 0], edges[keep, 1])), shape=(n, n))
    _, label = connected_components(graph, directed=False)
    areas = vertex_areas(vertices, faces)
    out = []
    for lab in np.unique(label[significant]):
        members = np.flatnonzero((label == lab) & significant)
        peak = members[np.argmax(np.abs(t[members]))]
        out.append(
            {
                "vertices": len(members),
                "area": float(areas[members].sum()),
                "peak_t": float(t[peak]),
                "peak_vertex": int(peak),
                "peak_x": float(vertices[peak, 0]),
                "peak_y": float(vertices[peak, 1]),
                "peak_z": float(vertices[peak, 2]),
                **({} if difference is None else {"peak_difference": float(difference[peak])}),
            }
        )
    return sorted(out, key=lambda r: -r["area"])
