"""``study --local``: where on the bone the groups differ, per bone and side.

For each cell with two groups of at least two meshes: the template is the subject nearest the
atlas mean GPS (a choice symmetric in the subjects, so relabelling them stays exact); every
mesh is corresponded from it (:func:`carpalspec.correspondence.local.on_template`), superimposed
(:func:`carpalspec.correspondence.local.procrustes`), and the cohort is corresponded once more from that mean
(re-templating). The maps are tested per vertex (:func:`carpalspec.correspondence.local.vertex_tests`), and
each subject's modes are matched to the mean bone's (:mod:`carpalspec.correspondence.modes`). Files go to
``OUTPUT/local/``: ``<bone>_<side>.vtp`` (the mean bone and its maps), ``<bone>_<side>_mean.ply``
and ``<bone>_<side>_<group>.ply`` (mean bones), ``<bone>_<side>.png`` (the t map from two sides,
the significant region outlined), ``regions.csv``, ``mean_shapes.csv``,
``subjects.csv`` (each subject's correspondence distance, cycle error and matched modes),
``gps_matched.csv`` and ``table1_matched.csv`` (Table 1 on the matched GPS), ``failures.csv``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .._repr import summarised
from ..correspondence import local
from ..correspondence.dense import correspond, cycle_error, functional_map, unit_area_basis
from ..correspondence.local import MeanShape, VertexTests
from ..correspondence.modes import match_modes, matched_gps
from ..mesh import Mesh, vertex_areas
from ..spectral.gps import gps_values
from .analysis import LOCAL_TESTS
from .batch import GpsParameters, study_mesh

LOCAL_DIR = "local"


@summarised
@dataclass(frozen=True)
class LocalCell:
    """One bone and side on its mean bone: ``shape`` (size removed) and ``sized`` (size kept) mean
    shapes, ``displacement`` (n, m) normal displacement (size removed, mm at the mean size) and
    ``sized_displacement``; ``positions`` (n, m, 3) each subject's corresponded points in its own frame;
    ``tests`` on the size-removed one; ``matches`` per subject;
    ``resolution`` (mm) the pipeline's own reproducibility on the mean bone
    (:func:`~carpalspec.correspondence.local.pipeline_resolution`) and ``subject_sd`` (mm) the median
    over the vertices of the subjects' within-group SD of the displacement;
    ``within_resolution_area`` (mm^2) the significant area (by ``local_test``, "tfce" or "max-t", the
    test the conclusion rests on) where the groups' mean difference is within that resolution;
    ``space`` the frame its meshes share ("RAS", "LPS" or "" when not one), which the superimposition
    keeps the orientation of, so its meshes are written with it."""

    bone: str
    side: str
    groups: tuple
    template: str
    subjects: tuple
    subject_groups: tuple
    faces: np.ndarray
    positions: np.ndarray
    shape: MeanShape
    sized: MeanShape
    displacement: np.ndarray
    sized_displacement: np.ndarray
    tests: VertexTests
    regions: list
    distances: np.ndarray
    cycle_errors: np.ndarray
    matches: tuple
    mean_gps: np.ndarray
    atlas_gps: np.ndarray
    atlas_sd: float
    resolution: float
    subject_sd: float
    within_resolution_area: float
    space: str = ""
    local_test: str = "max-t"


def significant(tests: VertexTests, method: str, alpha: float) -> np.ndarray:
    """The vertices at family-wise ``p < alpha`` by ``method`` ("tfce" or "max-t")."""
    return (tests.p_tfce if method == "tfce" else tests.p_fwe) < alpha


def template_index(G: np.ndarray) -> int:
    """The row of ``G`` nearest the mean row (the atlas mean of paper eq. 9)."""
    return int(np.argmin(np.linalg.norm(G - G.mean(axis=0), axis=1)))


def local_cell(
    rows,
    params: GpsParameters,
    *,
    groups,
    n_coordinates: int,
    prealign: str = "axes",
    n_permutations: int = local.LOCAL_PERMUTATIONS,
    seed: int = 0,
    alpha: float = 0.05,
    local_test: str = "max-t",
) -> LocalCell:
    """The maps of one cell: ``rows`` its gps.csv rows (one bone and side), ``groups`` the two
    group names compared (second minus first); the regions of both family-wise tests (TFCE and
    max-t), the conclusion on ``local_test``'s."""
    if local_test not in LOCAL_TESTS:
        raise ValueError(f"local_test must be one of {LOCAL_TESTS}, not {local_test!r}")
    meshes = [study_mesh(r, params)[0] for r in rows]
    first = template_index(gps_matrix(rows, n_coordinates))
    names = [str(r["subject"]) for r in rows]
    cohort = local.on_template(meshes[first], meshes, names=names, prealign=prealign)
    mean = local.procrustes(cohort.positions)
    template = Mesh(mean.mean, cohort.faces, "mean")
    cohort = local.on_template(template, meshes, names=names, prealign=prealign)
    shape, sized = local.procrustes(cohort.positions), local.procrustes(cohort.positions, scale=False)
    faces = cohort.faces
    D, D_sized = local.normal_displacement(shape, faces), local.normal_displacement(sized, faces)
    code = np.array([groups.index(r["group"]) for r in rows])
    tests = local.vertex_tests(
        D,
        shape.aligned - shape.mean,
        code,
        faces,
        vertex_areas(shape.mean, faces),
        n_permutations=n_permutations,
        seed=seed,
    )
    regions = [
        {"method": method, **r}
        for method in LOCAL_TESTS
        for r in local.regions(significant(tests, method, alpha), tests.t, shape.mean, faces, tests.mean_difference)
    ]
    resolution = local.pipeline_resolution(shape.mean, faces, prealign=prealign)
    small = significant(tests, local_test, alpha) & (np.abs(tests.mean_difference) <= resolution)
    k = params.k
    matches, cycles, mean_gps = _matched_modes(meshes, cohort, template, shape.mean, params, prealign)
    all_gps = np.array([[float(r[f"gps_{i}"]) for i in range(1, k + 1)] for r in rows])
    atlas = all_gps.mean(axis=0)
    atlas_sd = float(np.sqrt(np.mean(np.sum((all_gps - atlas) ** 2, axis=1))))
    return LocalCell(
        rows[0]["bone"],
        rows[0]["side"],
        tuple(groups),
        names[first],
        tuple(names),
        tuple(r["group"] for r in rows),
        faces,
        cohort.positions,
        shape,
        sized,
        D,
        D_sized,
        tests,
        regions,
        cohort.distances,
        cycles,
        matches,
        mean_gps,
        atlas,
        atlas_sd,
        resolution,
        float(np.median(local.within_group_sd(D, code))),
        float(vertex_areas(shape.mean, faces)[small].sum()),
        meshes[0].space if len({m.space for m in meshes}) == 1 else "",
        local_test,
    )


def _matched_modes(meshes, cohort, template: Mesh, mean: np.ndarray, params: GpsParameters, prealign: str):
    """``(matches, cycle errors, the mean bone's GPS)``: each subject's modes matched to the mean bone's
    through its correspondence, and the cycle mean -> subject -> mean."""
    faces = cohort.faces
    options = {"mass": params.mass, "stiffness": params.stiffness, "anisotropy": params.anisotropy}
    template_basis = unit_area_basis(Mesh(mean, faces, "mean"), params.k, **options)
    matches, cycles = [], []
    for mesh, corr in zip(meshes, cohort.correspondences):
        subject_basis = unit_area_basis(mesh, params.k, **options)
        matches.append(match_modes(functional_map(corr, template_basis, subject_basis)))
        back = correspond(mesh, template, prealign=prealign)
        cycles.append(cycle_error(corr, back, template.vertices, _area(template.vertices, faces)))
    return tuple(matches), np.array(cycles), gps_values(template_basis[2], _area(mean, faces))


def gps_matrix(rows, n_coordinates: int) -> np.ndarray:
    """The rows' first ``n_coordinates`` GPS coordinates, (n, k)."""
    return np.array([[float(r[f"gps_{i}"]) for i in range(1, n_coordinates + 1)] for r in rows])


def _area(V, F) -> float:
    return float(vertex_areas(V, F).sum())


def matched_rows(cell: LocalCell, rows) -> list[dict]:
    """``gps.csv`` rows of the cell with each subject's GPS taken from its matched modes."""
    out = []
    for r, match in zip(rows, cell.matches):
        values = np.array([float(r[f"lambda_{i}"]) for i in range(1, len(match.match) + 1)])
        area = float(r["area"])
        gps = matched_gps(values, area, match)
        raw = gps_values(values[match.match - 1], area, normalize=False)
        row = {c: r[c] for c in r if not c.startswith(("gps_", "lambda_"))}
        row.update({f"lambda_{i + 1}": v for i, v in enumerate(values[match.match - 1])})
        row.update({f"gps_{i + 1}": v for i, v in enumerate(gps)})
        row.update({f"gps_raw_{i + 1}": v for i, v in enumerate(raw)})
        out.append(row)
    return out


def cell_table_rows(cell: LocalCell) -> tuple[list, list, list]:
    """``(regions, mean shape, subjects)`` rows for ``regions.csv``, ``mean_shapes.csv``, ``subjects.csv``."""

    def area(method: str) -> float:
        return float(sum(r["area"] for r in cell.regions if r["method"] == method))

    who = {"bone": cell.bone, "side": cell.side, "groups": f"{cell.groups[0]} vs {cell.groups[1]}"}
    regions = [
        {**who, "method": method, "region": i + 1, **r}
        for method in LOCAL_TESTS
        for i, r in enumerate(x for x in cell.regions if x["method"] == method)
    ]
    d = cell.mean_gps[: len(cell.atlas_gps)] - cell.atlas_gps
    shape = {
        **who,
        "template": cell.template,
        "n_subjects": len(cell.subjects),
        "n_vertices": len(cell.shape.mean),
        "area": _area(cell.shape.mean, cell.faces),
        "sized_area": _area(cell.sized.mean, cell.faces),
        "correspondence_distance_mean": float(cell.distances.mean()),
        "correspondence_distance_max": float(cell.distances.max()),
        "cycle_error_mean": float(cell.cycle_errors.mean()),
        "cycle_error_max": float(cell.cycle_errors.max()),
        "mean_shape_gps_distance": float(np.linalg.norm(d)),
        "atlas_sd": cell.atlas_sd,
        "relabellings": cell.tests.relabellings,
        "exact": cell.tests.exact,
        "local_test": cell.local_test,
        "significant_area": area(cell.local_test),
        "significant_area_tfce": area("tfce"),
        "significant_area_max_t": area("max-t"),
        "significant_area_within_resolution": cell.within_resolution_area,
        "pipeline_resolution": cell.resolution,
        "subject_sd": cell.subject_sd,
    }
    modes = [
        {
            **who,
            "subject": s,
            "group": g,
            "correspondence_distance": float(d),
            "cycle_error": float(c),
            "swapped": m.swapped,
            "first_swapped": int(np.flatnonzero(m.match != np.arange(1, len(m.match) + 1))[0] + 1) if m.swapped else 0,
            "smallest_weight": float(m.weight.min()),
            "match": " ".join(map(str, m.match)),
        }
        for s, g, d, c, m in zip(cell.subjects, cell.subject_groups, cell.distances, cell.cycle_errors, cell.matches)
    ]
    return regions, [shape], modes


def cell_polydata(cell: LocalCell):
    """The mean bone with its maps as point arrays, for ParaView and Slicer."""
    from ..mesh import to_polydata

    surface = to_polydata(cell_mesh(cell, cell.shape.mean, "mean"))
    t = cell.tests
    for name, values in (
        ("t", t.t),
        ("p_fwe", t.p_fwe),
        ("tfce", t.tfce),
        ("p_tfce", t.p_tfce),
        ("hotelling", t.hotelling),
        ("p_hotelling", t.p_hotelling),
        ("p_fdr", t.p_fdr),
        ("hedges_g", t.effect),
        ("mean_difference", t.mean_difference),
        ("beyond_resolution", np.abs(t.mean_difference) > cell.resolution),
    ):
        surface.point_data[name] = np.ascontiguousarray(values, dtype=float)
    for g in cell.groups:
        members = np.array([x == g for x in cell.subject_groups])
        surface.point_data[f"mean_displacement_{g}"] = cell.displacement[members].mean(axis=0)
        surface.point_data[f"mean_displacement_sized_{g}"] = cell.sized_displacement[members].mean(axis=0)
    return surface


def group_mean_mesh(cell: LocalCell, group: str, *, sized: bool = False) -> Mesh:
    """The mean bone of one group, in the cell's superimposition (size kept with ``sized``)."""
    shape = cell.sized if sized else cell.shape
    members = np.array([x == group for x in cell.subject_groups])
    return cell_mesh(cell, shape.aligned[members].mean(axis=0), f"{cell.bone} {cell.side} {group} mean")


def cell_mesh(cell: LocalCell, vertices: np.ndarray, name: str) -> Mesh:
    """A mesh on the cell's template, in the frame its meshes share."""
    return Mesh(vertices, cell.faces, name, space=cell.space)


REGION_COLUMNS = [
    "bone",
    "side",
    "groups",
    "method",
    "region",
    "vertices",
    "area",
    "peak_t",
    "peak_vertex",
    "peak_x",
    "peak_y",
    "peak_z",
    "peak_difference",
]
