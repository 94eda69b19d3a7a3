"""The files of ``study --local`` under ``OUTPUT/local/``, cell by cell.

Per cell (bone and side) with two groups of at least two meshes: its maps (:mod:`.local`), shape
models (:mod:`.shape_models`) and differences (:mod:`.differences`). The tables are rewritten after
each cell, so an interrupted run keeps the cells it finished; a cell that cannot be mapped is a row
of ``failures.csv`` and the others go on.

Tables: ``regions.csv``, ``mean_shapes.csv`` (a row per cell), ``subjects.csv``, ``shape_modes.csv``,
``shape_scores.csv``, ``model_quality.csv``, ``discriminant.csv`` (each subject's cross-validated
projection), ``covariate_maps.csv`` (per ``--continuous`` variable), ``joint_space.csv`` and
``joint_space_tests.csv`` (with ``--joint-space``), ``gps_matched.csv``, ``table1_matched.csv``,
``failures.csv``. Meshes: ``<bone>_<side>.vtp`` (the mean bone with every map), ``_mean.ply`` and
one ``.ply`` per group (mean bones), ``_distances.vtp`` (each subject's signed distance to the mean
bone), ``_joint_<bone>.vtp``, the mode meshes. Pictures: ``<bone>_<side>.png`` (the t map),
``_difference.png`` (the groups' mean difference), ``_modes.png`` (the modes' strip),
``model_quality.png``.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .._repr import summarised
from ..mesh import Mesh
from . import differences, shape_models
from .batch import GpsParameters, study_mesh
from .local import (
    LOCAL_DIR,
    REGION_COLUMNS,
    cell_mesh,
    cell_polydata,
    cell_table_rows,
    gps_matrix,
    group_mean_mesh,
    local_cell,
    matched_rows,
    significant,
)

FAILURE_COLUMNS = ["bone", "side", "reason"]
# Each table: the LocalTables field it is read into, and its fixed columns (None: the rows' own).
TABLES = {
    "regions.csv": ("regions", REGION_COLUMNS),
    "mean_shapes.csv": ("mean_shapes", None),
    "subjects.csv": ("subjects", None),
    "shape_modes.csv": ("shape_modes", None),
    "shape_scores.csv": ("shape_scores", None),
    "model_quality.csv": ("model_quality", None),
    "discriminant.csv": ("discriminant", None),
    "covariate_maps.csv": ("covariate_maps", None),
    "joint_space.csv": ("joint_space", None),
    "joint_space_tests.csv": ("joint_space_tests", None),
    "failures.csv": ("failures", FAILURE_COLUMNS),
}


@summarised
@dataclass(frozen=True)
class LocalTables:
    """The tables of ``study --local`` (DataFrames, by the names of :data:`TABLES`), and Table 1 on the
    matched modes (``table1_matched``, None without any)."""

    regions: object
    mean_shapes: object
    subjects: object
    shape_modes: object
    shape_scores: object
    model_quality: object
    discriminant: object
    covariate_maps: object
    joint_space: object
    joint_space_tests: object
    failures: object
    table1_matched: object


def write_local(output, table, params: GpsParameters, options, *, groups, prealign: str, on_cell=None):
    """Every cell's files under ``output/local/``. Returns ``(files, LocalTables)``."""
    import pandas as pd

    from .._files import guarded, remove, write_csv, write_table
    from .analysis import cells
    from .table1 import group_tests

    folder = guarded(Path(output) / LOCAL_DIR)  # a link there is refused, never walked
    folder.mkdir(parents=True, exist_ok=True)
    for old in folder.glob("[!.]*"):  # an earlier run's maps would look like this one's
        if old.is_file() or old.is_symlink():
            remove(old)
    compared = tuple(groups[:2])
    kept: dict[str, list] = {name: [] for name in TABLES}
    matched: list = []
    by_cell = cells(table)
    for (bone, side), members in by_cell.items():
        start = time.perf_counter()
        rows = [r for r in members if r["group"] in compared]
        counts = [sum(r["group"] == g for r in rows) for g in compared]
        if len(compared) < 2 or min(counts) < 2:
            kept["failures.csv"].append(
                {"bone": bone, "side": side, "reason": f"needs two groups of >= 2 meshes, has {counts}"}
            )
        else:
            matched += _cell_files(folder, rows, by_cell, params, options, compared, prealign, kept)
        for name, (_, columns) in TABLES.items():
            if columns:
                write_csv(folder / name, kept[name], columns)
            elif kept[name]:  # a table of no rows has no columns either: none is written
                write_table(folder / name, pd.DataFrame(kept[name]))
        if on_cell is not None:
            on_cell(bone, side, time.perf_counter() - start)
    table1_matched = None
    if matched:
        write_csv(folder / "gps_matched.csv", matched)
        table1_matched, _ = group_tests(matched, options)
        write_table(folder / "table1_matched.csv", table1_matched)
    if kept["model_quality.csv"]:
        from ..viz.shape_model import plot_model_quality

        quality, modes = pd.DataFrame(kept["model_quality.csv"]), pd.DataFrame(kept["shape_modes.csv"])
        plot_model_quality(quality, modes, folder / "model_quality.png")
    files = sorted(f"{LOCAL_DIR}/{p.name}" for p in folder.iterdir() if not p.name.startswith("."))
    frames = {field: pd.DataFrame(kept[name], columns=columns) for name, (field, columns) in TABLES.items()}
    return files, LocalTables(**frames, table1_matched=table1_matched)


def _cell_files(folder, rows, by_cell, params, options, compared, prealign, kept) -> list:
    """One cell's files and table rows (into ``kept``); its matched GPS rows returned."""
    from ..errors import CarpalspecError

    bone, side = rows[0]["bone"], rows[0]["side"]
    failed = kept["failures.csv"].append
    try:
        cell = local_cell(
            rows, params, groups=compared, n_coordinates=options.n_coordinates, prealign=prealign,
            n_permutations=options.local_permutations, seed=options.seed, alpha=options.alpha,
            local_test=options.local_test,
        )  # fmt: skip
    except (CarpalspecError, ValueError, np.linalg.LinAlgError) as exc:
        failed({"bone": bone, "side": side, "reason": str(exc)})
        return []
    region_rows, shape_rows, mode_rows = cell_table_rows(cell)
    diff = None
    try:
        neighbours = _neighbours(cell, by_cell, params, options.joint_space)
        diff = differences.cell_differences(cell, rows, options, neighbours=neighbours)
    except (CarpalspecError, ValueError, np.linalg.LinAlgError) as exc:
        failed({"bone": bone, "side": side, "reason": f"group differences: {exc}"})
    else:
        found = differences.difference_rows(cell, diff, options.alpha, options.local_test)
        shape_rows[0].update(found["summary"])
        for name in ("discriminant", "covariates", "joint_space", "joint_tests"):
            kept[_DIFFERENCE_TABLES[name]] += found[name]
    _write_cell_maps(folder, cell, compared, options.alpha, diff)
    try:
        models = shape_models.cell_models(cell, gps_matrix(rows, options.n_coordinates), seed=options.seed)
    except ValueError as exc:  # a cohort whose shapes do not vary
        failed({"bone": bone, "side": side, "reason": f"shape modes: {exc}"})
    else:
        shape_models.write_mode_files(folder, models, cell.faces, options.shape_modes, space=cell.space)
        shape_rows[0].update(shape_models.modes_for_share(models))
        for name, new in zip(
            ("shape_modes.csv", "shape_scores.csv", "model_quality.csv"), shape_models.model_rows(models)
        ):
            kept[name] += new
    kept["regions.csv"] += region_rows
    kept["mean_shapes.csv"] += shape_rows
    kept["subjects.csv"] += mode_rows
    return matched_rows(cell, rows)


_DIFFERENCE_TABLES = {
    "discriminant": "discriminant.csv",
    "covariates": "covariate_maps.csv",
    "joint_space": "joint_space.csv",
    "joint_tests": "joint_space_tests.csv",
}


def _neighbours(cell, by_cell, params, pairs) -> dict:
    """``{bone: [the subject's mesh of that bone and side, or None]}`` for each ``--joint-space`` pair
    from this cell's bone."""
    from ..errors import CarpalspecError

    def mesh(row):
        try:
            return study_mesh(row, params)[0]
        except CarpalspecError:  # a neighbour that cannot be read leaves that subject out of the joint space
            return None

    out = {}
    for first, second in pairs:
        if first != cell.bone:
            continue
        other = {str(r["subject"]): r for r in by_cell.get((second, cell.side), [])}
        out[second] = [mesh(other[s]) if s in other else None for s in cell.subjects]
    return out


def _write_cell_maps(folder, cell, compared, alpha: float, diff) -> None:
    """A cell's maps on its mean bone (``.vtp``), the mean bones (``.ply``), the t map (``.png``), and
    with its differences the subjects' distances and the joint spaces (``.vtp``) and the groups' mean
    difference drawn on the mean bone (``_difference.png``, the distance map's region outlined)."""
    from .._files import save_polydata, unique_names
    from ..io import save_mesh
    from ..viz.render import render_map

    stem = f"{cell.bone}_{cell.side}"
    surface = cell_polydata(cell)
    if diff is not None:
        differences.add_maps(surface, cell, diff)
    save_polydata(surface, folder / f"{stem}.vtp")
    save_mesh(folder / f"{stem}_mean.ply", cell_mesh(cell, cell.shape.mean, "mean"))
    # Group names come from the data: one safe file-name component each, never a path.
    for g, name in zip(compared, unique_names(["mean", *compared])[1:]):
        save_mesh(folder / f"{stem}_{name}.ply", group_mean_mesh(cell, g))
    if diff is not None:
        save_polydata(differences.distances_polydata(cell, diff), folder / f"{stem}_distances.vtp")
        for space, tests, groups in diff.joints:
            surface = differences.joint_polydata(cell, space, tests, groups)
            save_polydata(surface, folder / f"{stem}_joint_{space.to_bone}.vtp")
        render_map(
            cell_mesh(cell, cell.shape.mean, "mean"),
            differences.normal_difference(cell, diff),
            folder / f"{stem}_difference.png",
            significant=significant(diff.distance_tests, cell.local_test, alpha),
            label="mm",
            title=f"{cell.bone} {cell.side}: mean difference along the normal, {compared[1]} - {compared[0]}",
        )
    render_map(
        Mesh(cell.shape.mean, cell.faces, "mean"),
        cell.tests.t,
        folder / f"{stem}.png",
        significant=significant(cell.tests, cell.local_test, alpha),
        title=f"{cell.bone} {cell.side}: t, {compared[1]} - {compared[0]} ({cell.local_test} region outlined)",
    )
