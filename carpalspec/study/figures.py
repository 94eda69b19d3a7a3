"""The study's figures stage: every figure (PNG; PDF, SVG on request), drawn from the tables stage's result.

A stage of its own so that tables can be computed and checked without drawing
(``run_study(figures=False)``, ``carpalspec study --no-figures``).
"""

from __future__ import annotations

import functools
import gc
import os
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .._pool import spread
from .._repr import summarised
from ..errors import CarpalspecError
from ..viz.figure import DEFAULT_DPI, MAX_DPI, MAX_PIXELS  # no matplotlib yet: it is imported when a figure is drawn
from .analysis import StudyOptions
from .statistics import StudyStatistics

SHEET_FACES = 1500  # triangles per mesh on the cohort sheet: a bone's outline at 0.75 inch
# The sheet's resolution at most: a contact sheet of 0.7-inch thumbnails of 1500-face meshes has no
# detail beyond ~100 pixels a bone, and at 300 dpi the main job's sheet is 18 megapixels (3 s more).
SHEET_DPI = 150


@summarised
@dataclass(frozen=True)
class FigureJob:
    """One figure to draw: ``plot(*args, **kwargs)`` (a module-level function, so that a worker
    process can be sent it) written as ``stem`` in every format, at most at ``max_dpi``."""

    stem: str
    plot: Callable
    args: tuple = ()
    kwargs: dict = field(default_factory=dict)
    max_dpi: float = MAX_DPI


def figure_jobs(stats: StudyStatistics, options: StudyOptions, *, gps, groups, max_k: int):
    """The figures of ``stats`` (and of the spectra in the ``gps`` table against Weyl's law), and
    for each figure with nothing to show (not drawn), a note ``"<name>.png not drawn: <why>"``."""
    from ..viz.plots import (
        plot_atlas_scores,
        plot_distance_matrices,
        plot_effect_sizes,
        plot_embedding,
        plot_min_coordinates,
        plot_p_curves,
        plot_weyl,
    )

    jobs: list[FigureJob] = []
    notes: list[str] = []

    def add(job, empty_because=None):
        if empty_because:
            notes.append(f"{job.stem}.png not drawn: {empty_because}")
        else:
            jobs.append(job)

    tested = stats.table1["permutation_p"].notna().any() if len(stats.table1) else False
    title = "Fewest leading GPS coordinates separating " + " and ".join(groups)
    add(
        FigureJob(
            "figure4", plot_min_coordinates, (stats.table1,), {"max_k": max_k, "alpha": options.alpha, "title": title}
        ),
        None if tested else "no bone and side could be tested (see Table 1's reasons)",
    )
    if tested and len(stats.p_curves):
        add(FigureJob("p_curves", plot_p_curves, (stats.p_curves,), {"alpha": options.alpha}))
    if len(stats.effect_sizes):
        add(FigureJob("effect_sizes", plot_effect_sizes, (stats.effect_sizes,)))
    add(FigureJob("weyl", plot_weyl, (gps,)))
    no_atlas = None if len(stats.atlas_distances) else "no bone and side has enough meshes for an atlas"
    add(FigureJob("atlas_scores", plot_atlas_scores, (stats.atlas_distances,)), no_atlas)
    add(FigureJob("distance_matrices", plot_distance_matrices, (stats.distance_matrices,)),
        None if stats.distance_matrices else "no bone and side has two meshes to compare")  # fmt: skip
    if stats.embedding:
        add(FigureJob("embedding", plot_embedding, (stats.embedding,), {"title": "GPS shape space (PCA), per bone"}))
    return jobs, notes


def cohort_sheet_job(rows, results: dict) -> FigureJob:
    """``cohort``: every mesh of the cohort at a glance (see :func:`carpalspec.viz.plots.plot_cohort_sheet`)."""
    return FigureJob("cohort", _cohort_sheet, (rows, results), max_dpi=SHEET_DPI)


def _cohort_sheet(rows, results: dict):
    from ..viz.plots import plot_cohort_sheet

    return plot_cohort_sheet(cohort_sheet_cells(rows, results))


def draw_figures(
    output: Path,
    jobs,
    *,
    synthetic: bool = False,
    formats=("png",),
    dpi: float = DEFAULT_DPI,
    workers: int = 1,
    on_figure=None,
) -> list[str]:
    """Draw and write every job into ``output``, each in every one of ``formats`` at ``dpi`` (at
    most its own ``max_dpi``); returns the names written. ``synthetic``: each figure says so on
    itself. With ``workers`` > 1 the figures are drawn here and on the worker processes the spectra
    used (:func:`carpalspec._pool.spread`: matplotlib holds the GIL while it draws, so threads would
    not help), the longest first; a figure's error is raised here, as it would be drawn here.
    ``on_figure(name, done, total)`` as each is written (progress; ``name`` its first file)."""
    jobs = sorted(jobs, key=lambda job: job.stem != "cohort")  # the cohort sheet takes longest
    draw = functools.partial(_draw, output=Path(os.path.abspath(output)), synthetic=synthetic, formats=formats, dpi=dpi)
    drawn = []
    for names, notes in spread(draw, [(job,) for job in jobs], max(1, min(workers, len(jobs))), ordered=False):
        drawn.append((names, notes))
        if on_figure is not None:
            on_figure(names[0], len(drawn), len(jobs))
    return [n for names, _ in drawn for n in names], [n for _, notes in drawn for n in notes]


def _draw(job: FigureJob, *, output: Path, synthetic: bool, formats, dpi: float) -> tuple[list[str], list[str]]:
    """One figure drawn and written (here or in a worker process, whose files go through the same
    guarded layer, confined to ``output``), marked synthetic when it is; returns the names written
    and a note when its resolution had to be lowered."""
    from .._files import writing_into
    from ..viz.figure import save_figure

    with writing_into(output, synthetic=synthetic):  # save_figure marks a synthetic figure
        fig = job.plot(*job.args, **job.kwargs)
        names = [f"{job.stem}.{suffix}" for suffix in dict.fromkeys(("png", *formats))]
        asked = min(dpi, job.max_dpi)
        used = min(save_figure(fig, output / name, dpi=asked) for name in names)
        # A figure holds its raster (up to 0.2 GB at 1200 dpi) in reference cycles, freed only when the
        # collector runs: a study's eight figures held together took 1.1 GB.
        fig.clear()
        del fig
        gc.collect()
    note = f"{job.stem}: drawn at {used:.0f} dpi, not {asked:g}: its raster holds at most {MAX_PIXELS / 1e6:.0f} Mpx"
    return names, ([note] if used < asked - 0.5 else [])


def cohort_sheet_cells(rows, results: dict) -> list:
    """``(bone, side, subject, mesh, reason)`` for :func:`carpalspec.viz.plots.plot_cohort_sheet`:
    each computed mesh read again and simplified to about ``SHEET_FACES`` triangles; a failed
    one ``None`` with its reason (the part after the file name)."""
    import fast_simplification

    from ..io import load_mesh
    from ..mesh import Mesh
    from ..volumes import label_file_surface

    cells = []
    for i, row in enumerate(rows):
        result = results.get(i)
        if result is None:
            continue
        mesh, reason = None, result.reason.replace(str(row["path"]) + ": ", "")
        if result.ok:
            try:
                if row.get("label"):  # a label volume: meshed again, coarsely
                    mesh = label_file_surface(
                        row["path"], row["label"], row["bone"], target_vertices=SHEET_FACES // 2
                    ).mesh
                else:
                    mesh = load_mesh(row["path"])
            except CarpalspecError as exc:  # changed or gone since it was computed
                reason = str(exc)
            else:
                if mesh.n_faces > SHEET_FACES:
                    V, F = fast_simplification.simplify(
                        np.array(mesh.vertices),
                        np.array(mesh.faces),  # writable
                        target_reduction=1 - SHEET_FACES / mesh.n_faces,
                    )
                    mesh = Mesh(V, F, mesh.name)
        cells.append((row["bone"], row["side"], row["subject"], mesh, reason))
    return cells
