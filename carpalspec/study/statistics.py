"""The study's tables stage: every statistic of a GPS table in one typed result, and its CSV files.

:func:`compute_statistics` runs the analyses of :mod:`carpalspec.study.analysis` on a GPS table;
:func:`write_tables` writes the tables it holds (CSV, ``table1.md``, ``distance_matrices/``).
The figures are drawn from the same result by :mod:`carpalspec.study.figures`, a stage of its own.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from .._files import atomic_write, synthetic_output, write_table
from .._repr import summarised
from ..stats.atlas import bone_embeddings
from ..viz.figure import SYNTHETIC_MARK
from .analysis import StudyOptions, association, atlas_tables, effect_sizes
from .left_right import left_right
from .noise import segmentation_noise
from .progress import step_timer
from .table1 import group_tests


@summarised
@dataclass(frozen=True)
class StudyStatistics:
    """Every statistic of a study, as computed (the tables are pandas DataFrames).

    Parameters
    ----------
    table1, p_curves, effect_sizes, left_right, left_right_summary, atlas, atlas_distances : DataFrame
    distance_matrices : dict
        ``(bone, side)`` to ``(subjects, D)``, ``D`` the (n, n) distances between the subjects' GPS.
    embedding : dict
        Per bone with 3 or more meshes: ``(xy, groups, sides, explained)`` of the 2-D PCA, ``xy``
        an (n, 2) array.
    segmentation_noise : DataFrame or None
        With the segmentation study of the bones: noise against the spread per coordinate.
    association : DataFrame or None
        With ``options.continuous``: each variable's association with the GPS.
    local : LocalTables or None
        With ``options.local``: the per-vertex maps' tables (:mod:`carpalspec.study.local_files`).
    """

    table1: object
    p_curves: object
    effect_sizes: object
    left_right: object
    left_right_summary: object
    atlas: object
    atlas_distances: object
    distance_matrices: dict
    embedding: dict
    segmentation_noise: object = None
    association: object = None
    local: object = None


def compute_statistics(table, options: StudyOptions, noise=None, *, on_step=None, threads: int = 1) -> StudyStatistics:
    """Every statistic of the study on a GPS table.

    Parameters
    ----------
    table : sequence of dict or DataFrame
        The GPS table.
    options : StudyOptions
    noise : DataFrame, optional
        :func:`carpalspec.study.analysis.read_noise`: the segmentation noise against the spread.
    on_step : callable, optional
        ``on_step(what, done, total, seconds)`` as the work goes (progress), with the seconds since
        the previous call: after left/right and the atlas, after each bone and side of Table 1, and
        after the effect sizes.
    threads : int
        Table 1's bones and sides computed at once on parallel threads (the numbers are the same as on one).

    Returns
    -------
    StudyStatistics
    """
    say = step_timer(on_step)
    per_coordinate, summary = left_right(table, options, noise)
    say("left and right", 1, 1)
    atlas, distances, matrices = atlas_tables(table, options)
    embedding = bone_embeddings(table, options.n_coordinates)
    say("the atlas", 1, 1)
    table1, curves = group_tests(
        table,
        options,
        on_cell=lambda bone, side, done, total: say(f"Table 1: {bone} {side}", done, total),
        threads=threads,
    )
    effects = effect_sizes(table, options)
    say("effect sizes", 1, 1)
    return StudyStatistics(
        table1=table1,
        p_curves=curves,
        effect_sizes=effects,
        left_right=per_coordinate,
        left_right_summary=summary,
        atlas=atlas,
        atlas_distances=distances,
        distance_matrices=matrices,
        embedding=embedding,
        segmentation_noise=None if noise is None else segmentation_noise(table, noise, options.n_coordinates),
        association=association(table, options) if options.continuous else None,
    )


def write_tables(output: Path, stats: StudyStatistics, options: StudyOptions) -> list[str]:
    """Write the tables of ``stats`` into ``output``; returns the names written."""
    import pandas as pd

    from .report_md import table1_markdown

    written = ["table1.csv", "table1.md", "p_curves.csv", "effect_sizes.csv"]
    write_table(output / "table1.csv", stats.table1)
    with atomic_write(output / "table1.md") as handle:
        if synthetic_output():  # the table travels without its report
            handle.write(f"**{SYNTHETIC_MARK}**\n\n")
        handle.write(table1_markdown(stats.table1, options))
    write_table(output / "p_curves.csv", stats.p_curves)
    effects = stats.effect_sizes
    write_table(
        output / "effect_sizes.csv", effects if len(effects) else pd.DataFrame({"note": ["fewer than 2 groups"]})
    )
    for name in ("left_right", "left_right_summary", "atlas", "atlas_distances", "segmentation_noise", "association"):
        frame = getattr(stats, name)
        if frame is not None:
            write_table(output / f"{name}.csv", frame)
            written.append(f"{name}.csv")
    written.append("distance_matrices/")
    for (bone, side), (subjects, D) in stats.distance_matrices.items():
        frame = pd.DataFrame(D, columns=subjects)
        frame.insert(0, "subject", subjects)
        write_table(output / "distance_matrices" / f"{bone}_{side}.csv", frame)
        written.append(f"distance_matrices/{bone}_{side}.csv")
    return written
