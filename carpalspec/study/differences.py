"""``study --local``'s group differences as shapes, distance maps, covariate maps and joint spaces.

Per bone and side, on the mean bone of :mod:`.local`:

- the groups' mean difference (a displacement field) and Fisher's discriminant direction, regularised
  and cross-validated, with each subject's projection and a permutation p
  (:func:`carpalspec.correspondence.discriminant.fisher_discriminant`);
- each subject's signed distance to the mean bone, tested between the groups per vertex with the
  FWE control of the normal displacement (:mod:`carpalspec.correspondence.distance_maps`);
- per ``--continuous`` variable, its per-vertex association with the normal displacement (within the
  groups), FWE-controlled (:mod:`carpalspec.correspondence.covariate_maps`);
- with ``--joint-space A:B``, the distance from each vertex of bone A to bone B of the same subject
  and side (the frame their meshes share), tested between the groups as above.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .._repr import summarised
from ..correspondence import local
from ..correspondence.covariate_maps import covariate_map
from ..correspondence.discriminant import Discriminant, fisher_discriminant
from ..correspondence.distance_maps import distances_to_mean, joint_space
from ..correspondence.local import VertexTests
from ..mesh import vertex_areas, vertex_normals
from .local import cell_mesh, significant


@summarised
@dataclass(frozen=True)
class CellDifferences:
    """One cell's differences: ``discriminant`` (Discriminant), ``distances`` (n, m) to the mean bone and
    their ``distance_tests`` (VertexTests), ``covariates`` (CovariateMap per variable), ``skipped``
    ((variable, reason) of a variable not mapped in this cell), ``joints``
    ((JointSpace, VertexTests) per neighbouring bone)."""

    discriminant: Discriminant
    distances: np.ndarray
    distance_tests: VertexTests
    covariates: tuple
    skipped: tuple
    joints: tuple


def cell_differences(cell, rows, options, *, neighbours=None) -> CellDifferences:
    """The differences of a :class:`~carpalspec.study.local.LocalCell` (``rows`` its gps.csv rows, in its
    order); ``neighbours``: ``{bone: [mesh or None per subject]}`` for the joint spaces."""
    code = np.array([cell.groups.index(g) for g in cell.subject_groups])
    areas = vertex_areas(cell.shape.mean, cell.faces)
    permutations = options.local_permutations
    discriminant = fisher_discriminant(cell.shape.aligned, code, n_permutations=permutations, seed=options.seed)
    distances = distances_to_mean(cell.shape.aligned, cell.shape.mean, cell.faces)
    tests = local.vertex_tests(
        distances, cell.shape.aligned - cell.shape.mean, code, cell.faces, areas, n_permutations=permutations,
        seed=options.seed,
    )  # fmt: skip
    covariates, skipped = [], []
    for variable in options.continuous:
        try:
            x = np.array([float(r.get(variable)) for r in rows])
        except (TypeError, ValueError):
            x = np.array([np.nan])
        if not np.all(np.isfinite(x)):
            skipped.append((variable, "not a number for every subject of the cell"))
        elif np.ptp(x) == 0:
            skipped.append((variable, "the same for every subject of the cell"))
        else:
            covariates.append(
                covariate_map(
                    cell.displacement,
                    x,
                    group=code,
                    positions=cell.shape.aligned,
                    variable=variable,
                    n_permutations=permutations,
                    seed=options.seed,
                )  # fmt: skip
            )
    joints = []
    for bone, meshes in (neighbours or {}).items():
        have = np.array([m is not None for m in meshes])
        if min(np.sum(have & (code == 0)), np.sum(have & (code == 1))) < 2:
            continue
        space = joint_space(
            cell.positions[have], [m for m in meshes if m is not None], bone=cell.bone, to_bone=bone,
            subjects=np.array(cell.subjects)[have],
        )  # fmt: skip
        joint_tests = local.vertex_tests(
            space.distances, space.vectors, code[have], cell.faces, areas, n_permutations=permutations,
            seed=options.seed,
        )  # fmt: skip
        joints.append((space, joint_tests, tuple(np.array(cell.subject_groups)[have])))
    return CellDifferences(discriminant, distances, tests, tuple(covariates), tuple(skipped), tuple(joints))


def difference_rows(cell, diff: CellDifferences, alpha: float, local_test: str = "max-t") -> dict:
    """The tables' rows: ``summary`` (added to the cell's ``mean_shapes.csv`` row), ``discriminant``
    (per subject), ``covariates`` (per variable), ``joint_space`` (per subject and neighbour) and
    ``joint_tests`` (per neighbour); the maps' areas by ``local_test``'s family-wise p."""
    who = {"bone": cell.bone, "side": cell.side, "groups": f"{cell.groups[0]} vs {cell.groups[1]}"}
    areas = vertex_areas(cell.shape.mean, cell.faces)
    d = diff.discriminant
    summary = {
        "discriminant_separation": d.separation,
        "discriminant_p": d.p_value,
        "discriminant_shrinkage": d.shrinkage,
        "mean_difference_max_mm": float(np.linalg.norm(d.mean_difference, axis=1).max()),
        "distance_significant_area": float(areas[significant(diff.distance_tests, local_test, alpha)].sum()),
        "distance_min_p_fwe": float(diff.distance_tests.p_fwe.min()),
        "distance_min_p_tfce": float(diff.distance_tests.p_tfce.min()),
    }
    discriminant = [
        {**who, "subject": s, "group": g, "projection": float(p)}
        for s, g, p in zip(cell.subjects, cell.subject_groups, d.projections)
    ]
    covariates = [
        {
            **who,
            "variable": c.variable,
            "adjusted_for_group": c.adjusted_for_group,
            "n_subjects": len(cell.subjects),
            "max_abs_t": float(np.nanmax(np.abs(c.t))),
            "min_p_fwe": float(c.p_fwe.min()),
            "significant_area": float(areas[c.p_fwe < alpha].sum()),
            "peak_slope": float(c.slope[int(np.nanargmax(np.abs(c.t)))]),
            "permutations": c.permutations,
        }
        for c in diff.covariates
    ] + [{**who, "variable": v, "reason": reason} for v, reason in diff.skipped]
    joint_space, joint_tests = [], []
    for space, tests, groups in diff.joints:
        for s, g, row in zip(space.subjects, groups, space.distances):
            joint_space.append(
                {**who, "to_bone": space.to_bone, "subject": s, "group": g, "min_mm": float(row.min()),
                 "p5_mm": float(np.quantile(row, 0.05)), "overlap_area": float(areas[row < 0].sum())}
            )  # fmt: skip
        joint_tests.append(
            {
                **who,
                "to_bone": space.to_bone,
                "n_subjects": len(space.subjects),
                "left_out": len(cell.subjects) - len(space.subjects),  # no neighbouring bone, or none readable
                "overlapping": int(np.sum(np.any(space.distances < 0, axis=1))),  # subjects whose two bones overlap
                "min_p_fwe": float(tests.p_fwe.min()),
                "min_p_tfce": float(tests.p_tfce.min()),
                "significant_area": float(areas[significant(tests, local_test, alpha)].sum()),
                "max_abs_difference_mm": float(np.abs(tests.mean_difference).max()),
            }
        )
    return {
        "summary": summary,
        "discriminant": discriminant,
        "covariates": covariates,
        "joint_space": joint_space,
        "joint_tests": joint_tests,
    }


def normal_difference(cell, diff: CellDifferences) -> np.ndarray:
    """The groups' mean difference along the mean bone's outward normal at each vertex (mm)."""
    return np.einsum("mk,mk->m", diff.discriminant.mean_difference, vertex_normals(cell.shape.mean, cell.faces))


def add_maps(surface, cell, diff: CellDifferences) -> None:
    """The differences as point arrays of the cell's mean bone (``.vtp``)."""
    from .._files import unique_names

    normals = vertex_normals(cell.shape.mean, cell.faces)
    d = diff.discriminant
    arrays = {
        "group_difference": d.mean_difference,
        "discriminant": d.direction,
        "discriminant_normal": np.einsum("mk,mk->m", d.direction, normals),
        "distance_t": diff.distance_tests.t,
        "distance_p_fwe": diff.distance_tests.p_fwe,
        "distance_p_tfce": diff.distance_tests.p_tfce,
        "distance_difference": diff.distance_tests.mean_difference,
    }
    # Names from the data (the manifest's columns): one safe component each, never clashing.
    for c, name in zip(diff.covariates, unique_names([*arrays, *(c.variable for c in diff.covariates)])[len(arrays) :]):
        arrays.update(
            {f"{name}_t": c.t, f"{name}_p_fwe": c.p_fwe, f"{name}_slope": c.slope, f"{name}_direction": c.direction}
        )
    for name, values in arrays.items():
        surface.point_data[name] = np.ascontiguousarray(values, dtype=float)


def distances_polydata(cell, diff: CellDifferences):
    """The mean bone with each subject's signed distance to it, an array per subject (named by a safe
    form of the subject's name)."""
    from .._files import unique_names
    from ..mesh import to_polydata

    surface = to_polydata(cell_mesh(cell, cell.shape.mean, "mean"))
    for name, row in zip(unique_names(cell.subjects), diff.distances):
        surface.point_data[name] = np.ascontiguousarray(row)
    return surface


def joint_polydata(cell, space, tests, groups):
    """The mean bone of ``cell`` with a joint space's maps: t, p_fwe, p_tfce, the groups' mean difference
    and each group's mean joint space (``joint_space_<group>``)."""
    from .._files import unique_names
    from ..mesh import to_polydata

    surface = to_polydata(cell_mesh(cell, cell.shape.mean, f"{cell.bone} to {space.to_bone}"))
    for name, values in (("t", tests.t), ("p_fwe", tests.p_fwe), ("p_tfce", tests.p_tfce),
                         ("mean_difference", tests.mean_difference)):  # fmt: skip
        surface.point_data[name] = np.ascontiguousarray(values, dtype=float)
    for g, name in zip(cell.groups, unique_names(cell.groups)):
        members = np.array([x == g for x in groups])
        surface.point_data[f"joint_space_{name}"] = space.distances[members].mean(axis=0)
    return surface
