"""The study's figures stage: every figure (PNG; PDF, SVG on request), drawn from the tables stage's result.

A stage of its own so that tables can be computed and checked without drawing
(``run_study(figures=False)``, ``carpalspec study --no-figures``).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..errors import CarpalspecError
from ..viz.figure import DEFAULT_DPI  # no matplotlib yet: it is imported when a figure is drawn
from .analysis import StudyOptions
from .statistics import StudyStatistics

SHEET_FACES = 1500  # triangles per mesh on the cohort sheet: a bone's outline at 0.75 inch
# The sheet's resolution at most: a contact sheet of 0.7-inch thumbnails of 1500-face meshes has no
# detail beyond ~100 pixels a bone, and at 300 dpi the main job's sheet is 18 megapixels (3 s more).
SHEET_DPI = 150


def write_figures(
    output: Path,
    stats: StudyStatistics,
    options: StudyOptions,
    *,
    gps,
    groups,
    max_k: int,
    synthetic: bool = False,
    formats=("png",),
    dpi: float = DEFAULT_DPI,
) -> tuple[list[str], list[str]]:
    """Draw the figures of ``stats`` (and of the spectra in the ``gps`` table against Weyl's law)
    into ``output``, each in every one of ``formats`` at ``dpi``; returns the names written and, for
    each figure with nothing to show (not written), a note ``"<name>.png not drawn: <why>"``.
    ``synthetic``: each figure says so on itself."""
    from ..viz.plots import (
        plot_atlas_scores,
        plot_distance_matrices,
        plot_effect_sizes,
        plot_embedding,
        plot_min_coordinates,
        plot_p_curves,
        plot_weyl,
    )

    written: list[str] = []
    notes: list[str] = []

    def save(draw, stem, empty_because=None):
        if empty_because:
            notes.append(f"{stem}.png not drawn: {empty_because}")
        else:
            written.extend(_save(draw(), output, stem, synthetic, formats, dpi))

    tested = stats.table1["permutation_p"].notna().any() if len(stats.table1) else False
    title = "Fewest leading GPS coordinates separating " + " and ".join(groups)
    save(
        lambda: plot_min_coordinates(stats.table1, max_k=max_k, alpha=options.alpha, title=title),
        "figure4",
        None if tested else "no bone and side could be tested (see Table 1's reasons)",
    )
    if tested and len(stats.p_curves):
        save(lambda: plot_p_curves(stats.p_curves, alpha=options.alpha), "p_curves")
    if len(stats.effect_sizes):
        save(lambda: plot_effect_sizes(stats.effect_sizes), "effect_sizes")
    save(lambda: plot_weyl(gps), "weyl")
    no_atlas = None if len(stats.atlas_distances) else "no bone and side has enough meshes for an atlas"
    save(lambda: plot_atlas_scores(stats.atlas_distances), "atlas_scores", no_atlas)
    save(lambda: plot_distance_matrices(stats.distance_matrices), "distance_matrices",
         None if stats.distance_matrices else "no bone and side has two meshes to compare")  # fmt: skip
    if stats.embedding:
        save(lambda: plot_embedding(stats.embedding, title="GPS shape space (PCA), per bone"), "embedding")
    return written, notes


def _save(fig, output: Path, stem: str, synthetic: bool, formats, dpi: float) -> list[str]:
    """One study figure written in each format (PNG always: the report shows it), marked synthetic
    when it is; returns the names written."""
    from ..viz.figure import mark_synthetic, save_figure

    if synthetic:
        mark_synthetic(fig)
    names = [f"{stem}.{suffix}" for suffix in dict.fromkeys(("png", *formats))]
    for name in names:
        save_figure(fig, output / name, dpi=dpi)
    return names


def write_cohort_sheet(
    output: Path, rows, results: dict, *, synthetic: bool = False, formats=("png",), dpi: float = DEFAULT_DPI
) -> list[str]:
    """``cohort.png``: every mesh of the cohort at a glance (see :func:`carpalspec.viz.plots.plot_cohort_sheet`)."""
    from ..viz.plots import plot_cohort_sheet

    sheet = plot_cohort_sheet(cohort_sheet_cells(rows, results))
    return _save(sheet, output, "cohort", synthetic, formats, min(dpi, SHEET_DPI))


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
