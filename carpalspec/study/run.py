"""The population study from cohort to folder: GPS of every mesh, the statistics, the files.

:func:`run_study` computes the GPS of every mesh of a cohort (see
:mod:`carpalspec.study.batch`), the statistics of :mod:`carpalspec.study.analysis` and the
shape-space map (:func:`study_tables`), and has :mod:`carpalspec.study.report_md` write
every table (CSV), figure (PNG), ``report.md``, ``report.html`` and
``study.json``, atomically, while it holds the output folder.
"""

from __future__ import annotations

import contextlib
import dataclasses
import json
import os
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .._files import atomic_write
from ..errors import CarpalspecError, OutputError
from ..mesh import REPAIR_NOTABLE
from ..provenance import package_versions
from ..stats.atlas import embed_2d
from ..tables import coordinate_count, gps_matrix
from .analysis import (
    StudyOptions,
    association,
    atlas_tables,
    auto_coordinates,
    cells,
    effect_sizes,
    group_names,
    group_tests,
    left_right,
    segmentation_noise,
)
from .batch import GpsParameters, iter_gps, usable_cache
from .report_md import (
    clear_statistics,
    write_cohort_sheet,
    write_gps_tables,
    write_report,
    write_statistics,
)


class StudyBusyError(CarpalspecError):
    """Another study holds the output folder."""


@dataclass(frozen=True)
class StudyResult:
    """What a study run wrote: the folder, mesh counts and the files."""

    output: Path
    n_meshes: int
    n_failed: int
    files: tuple
    notes: tuple = ()  # what the user should know about results that were kept (cache trouble)


def run_study(cohort, output, *, params: GpsParameters = GpsParameters(), options: StudyOptions = StudyOptions(),
              n_jobs: int = 1, cache_dir=None, client=None, ship_meshes: bool = False,
              synthetic: bool = False, on_mesh=None, command: str = "", noise=None, on_local=None) -> StudyResult:
    """GPS of every mesh of ``cohort``, the statistics, and all output files in ``output``.

    ``gps.csv`` and ``failures.csv`` are rewritten while the meshes are
    computed (and each result is in the cache as soon as it is computed), so
    an interrupted run keeps what it had. ``on_mesh(done, total, result)`` is
    called after each mesh. ``client`` (a ``dask.distributed.Client``) runs
    the meshes on its cluster (see :func:`carpalspec.study.batch.iter_gps_dask`).
    ``command``: the command line that asked for the study, recorded in ``study.json``
    and the report. ``noise``: the segmentation study of the bones
    (:func:`carpalspec.study.analysis.read_noise`), for ``segmentation_noise.csv`` and its report section.
    With ``options.local``: the per-vertex maps under ``local/`` (:mod:`carpalspec.study.local`),
    ``on_local(bone, side, seconds)`` called after each cell. :func:`read_study` reads the folder back.
    """
    output = Path(output)
    with output_lock(output):
        return _run_study(cohort, output, params, options, n_jobs, cache_dir, client, ship_meshes, synthetic,
                          on_mesh, command, noise, on_local)


LOCK_NAME = ".carpalspec-study.lock"


@contextlib.contextmanager
def output_lock(output: Path):
    """Hold the output folder for this study: a second study writing there is refused
    (it would overwrite and remove this one's files). The lock is the kernel's
    (``flock``), so a killed study leaves no stale lock behind."""
    import fcntl

    try:
        output.mkdir(parents=True, exist_ok=True)
        handle = open(output / LOCK_NAME, "a+")
    except OSError as exc:
        raise OutputError(f"cannot write to {output}: {exc.strerror or exc}") from None
    with handle:
        try:
            fcntl.flock(handle, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            handle.seek(0)
            holder = handle.read().strip() or "unknown"
            raise StudyBusyError(f"{output}: another carpalspec study is writing here (process {holder}); "
                                 "wait for it to finish or choose another -o") from None
        handle.truncate(0)
        handle.write(str(os.getpid()))
        handle.flush()
        yield  # the lock goes with the file's closing


def _run_study(cohort, output, params, options, n_jobs, cache_dir, client, ship_meshes, synthetic, on_mesh,
               command, noise, on_local):

    rows = list(cohort.rows)
    params = dataclasses.replace(params, mirror=cohort.mirror_left)
    cache_dir, cache_note = usable_cache(cache_dir)
    notes = list(cohort.notes) + ([cache_note] if cache_note else [])
    results, last_write = {}, time.monotonic()
    try:
        batch = iter_gps(rows, params, n_jobs=n_jobs, cache_dir=cache_dir, client=client, ship_meshes=ship_meshes)
        for done, result in enumerate(batch, 1):
            results[result.index] = result
            if on_mesh is not None:
                on_mesh(done, len(rows), result)
            if not result.ok or time.monotonic() - last_write > 2.0:
                write_gps_tables(output, results)
                last_write = time.monotonic()
    finally:  # also on an interrupt: the tables hold every mesh finished so far
        write_gps_tables(output, results)
    table = [r.table_row() for _, r in sorted(results.items()) if r.ok]
    failures = [r for r in results.values() if not r.ok]
    notes += [n for _, r in sorted(results.items()) for n in r.notes]
    files, tables = (["gps.csv"] if table else []) + ["failures.csv"], {}
    if any(r.repairs for r in results.values() if r.ok):
        files.append("repairs.csv")
    notes += [f"repair removed {r.area_removed:.1%} of the area of {r.row['path']}: {r.repairs}"
              for _, r in sorted(results.items()) if r.ok and r.area_removed > REPAIR_NOTABLE]
    if table and options.n_coordinates == "auto":
        chosen, why = auto_coordinates(table, noise)
        options = dataclasses.replace(options, n_coordinates=chosen, coordinates_reason=why)
        notes.append(f"coordinates tested: {why}")
    if table:
        tables = study_tables(table, options, noise)
        files += write_statistics(output, tables, options, max_k=coordinate_count(table),
                                  groups=group_names(table), gps=table)
    else:
        clear_statistics(output)
    if table and options.local:
        from .local import write_local

        local_files, tables["local"] = write_local(output, table, params, options, groups=group_names(table),
                                                   prealign=options.prealign, on_cell=on_local)
        files += local_files
        notes += [f"local maps: {r['bone']} {r['side']}: {r['reason']}" for r in tables["local"]["failures"].to_dict("records")]
    if results:
        files += write_cohort_sheet(output, cohort_sheet_cells(rows, results))
    files += ["study.json", "report.html"]
    record = {"format": "carpalspec study", "cohort": cohort.source, "synthetic": synthetic,
              "n_meshes": len(rows), "n_failed": len(failures), "parameters": dataclasses.asdict(params),
              "options": dataclasses.asdict(options), "versions": package_versions(), "command": command,
              "notes": notes, "files": files + ["report.md"]}
    with atomic_write(output / "study.json") as handle:
        json.dump(record, handle, indent=1)
        handle.write("\n")
    write_report(output, cohort, table, failures, tables, params, options, synthetic, files, notes, command)
    return StudyResult(output, len(rows), len(failures), tuple(files + ["report.md"]), tuple(notes))


def study_tables(table, options: StudyOptions, noise=None) -> dict:
    """Every statistic of the study on a GPS table: DataFrames ``table1``, ``p_curves``, ``effect_sizes``,
    ``left_right``, ``left_right_summary``, ``atlas``, ``atlas_distances``; per bone and side
    ``distance_matrices`` ``(subjects, D)``; and per bone with 3 or more meshes the 2-D
    ``embedding`` ``(coordinates, groups, sides, explained)`` for the shape-space figure; with
    ``noise`` (:func:`carpalspec.study.analysis.read_noise`), ``segmentation_noise``."""
    per_coordinate, summary = left_right(table, options, noise)
    atlas, distances, matrices = atlas_tables(table, options)
    k = min(options.n_coordinates, coordinate_count(table))
    embedding = {}
    for bone in dict.fromkeys(b for b, _ in cells(table)):
        members = [r for r in table if r["bone"] == bone]
        if len(members) >= 3 and k >= 2:  # a plane needs two coordinates
            xy, explained = embed_2d(gps_matrix(members, "gps", k))
            embedding[bone] = (xy, [r["group"] for r in members], [r["side"] for r in members], explained)
    table1, curves = group_tests(table, options)
    return {"table1": table1, "p_curves": curves, "effect_sizes": effect_sizes(table, options),
            "left_right": per_coordinate, "left_right_summary": summary, "atlas": atlas,
            "atlas_distances": distances, "distance_matrices": matrices, "embedding": embedding,
            "segmentation_noise": None if noise is None else segmentation_noise(table, noise, options.n_coordinates),
            "association": association(table, options) if options.continuous else None}


SHEET_FACES = 1500  # triangles per mesh on the cohort sheet: a bone's outline at 0.75 inch


def cohort_sheet_cells(rows, results: dict) -> list:
    """``(bone, side, subject, mesh, reason)`` for :func:`carpalspec.viz.plots.plot_cohort_sheet`:
    each computed mesh read again and simplified to about ``SHEET_FACES`` triangles; a failed
    one ``None`` with its reason (the part after the file name)."""
    import fast_simplification

    from ..io import load_mesh
    from ..mesh import Mesh
    from ..volumes.meshing import label_file_surface

    cells = []
    for i, row in enumerate(rows):
        result = results.get(i)
        if result is None:
            continue
        mesh, reason = None, result.reason.replace(str(row["path"]) + ": ", "")
        if result.ok:
            try:
                if row.get("label"):  # a label volume: meshed again, coarsely
                    mesh = label_file_surface(row["path"], row["label"], row["bone"],
                                              target_vertices=SHEET_FACES // 2).mesh
                else:
                    mesh = load_mesh(row["path"])
            except CarpalspecError as exc:  # changed or gone since it was computed
                reason = str(exc)
            else:
                if mesh.n_faces > SHEET_FACES:
                    V, F = fast_simplification.simplify(np.array(mesh.vertices), np.array(mesh.faces),  # writable
                                                        target_reduction=1 - SHEET_FACES / mesh.n_faces)
                    mesh = Mesh(V, F, mesh.name)
        cells.append((row["bone"], row["side"], row["subject"], mesh, reason))
    return cells
