"""The study's figures stage: every PNG of the study, drawn from the tables stage's result.

A stage of its own so that tables can be computed and checked without drawing
(``run_study(figures=False)``, ``carpalspec study --no-figures``).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..errors import CarpalspecError
from .analysis import StudyOptions
from .statistics import StudyStatistics

SHEET_FACES = 1500  # triangles per mesh on the cohort sheet: a bone's outline at 0.75 inch


def write_figures(
    output: Path, stats: StudyStatistics, options: StudyOptions, *, gps, groups, max_k: int, synthetic: bool = False
) -> list[str]:
    """Draw the figures of ``stats`` (and of the spectra in the ``gps`` table against Weyl's law)
    into ``output``; returns the names written. A figure with nothing to show is not written;
    ``synthetic``: each says so on itself."""
    from ..viz.plots import (
        plot_atlas_scores,
        plot_distance_matrices,
        plot_effect_sizes,
        plot_embedding,
        plot_min_coordinates,
        plot_p_curves,
        plot_weyl,
    )

    written = []

    def save(fig, name):
        _save(fig, output / name, synthetic)
        written.append(name)

    title = "Fewest leading GPS coordinates separating " + " and ".join(groups)
    save(plot_min_coordinates(stats.table1, max_k=max_k, alpha=options.alpha, title=title), "figure4.png")
    if len(stats.p_curves):
        save(plot_p_curves(stats.p_curves, alpha=options.alpha), "p_curves.png")
    if len(stats.effect_sizes):
        save(plot_effect_sizes(stats.effect_sizes), "effect_sizes.png")
    save(plot_weyl(gps), "weyl.png")
    save(plot_atlas_scores(stats.atlas_distances), "atlas_scores.png")
    save(plot_distance_matrices(stats.distance_matrices), "distance_matrices.png")
    if stats.embedding:
        save(plot_embedding(stats.embedding, title="GPS shape space (PCA), per bone"), "embedding.png")
    return written


def _save(fig, path: Path, synthetic: bool) -> None:
    """One study figure written (marked synthetic when it is)."""
    from ..viz.plots import mark_synthetic, save_figure

    if synthetic:
        mark_synthetic(fig)
    save_figure(fig, path)


def write_cohort_sheet(output: Path, rows, results: dict, *, synthetic: bool = False) -> list[str]:
    """``cohort.png``: every mesh of the cohort at a glance (see :func:`carpalspec.viz.plots.plot_cohort_sheet`)."""
    from ..viz.plots import plot_cohort_sheet

    _save(plot_cohort_sheet(cohort_sheet_cells(rows, results)), output / "cohort.png", synthetic)
    return ["cohort.png"]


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
