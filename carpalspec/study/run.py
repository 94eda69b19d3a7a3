"""The population study from cohort to folder, stage by stage.

============  ==================================================  ===================================
stage         computes                                            writes (see :data:`.folder.FILES`)
============  ==================================================  ===================================
cohort        who is who (:mod:`.cohort`)                         (nothing)
spectra       the GPS of every mesh (:mod:`.spectra`, cached)     gps.csv, failures.csv, repairs.csv
tables        every statistic (:mod:`.statistics`)                table1.csv ... distance_matrices/
figures       every figure (:mod:`.figures`; ``figures=False``    figure4.png ... cohort.png
              skips it)
local         per-vertex maps (:mod:`.local`, ``options.local``)  local/
report        what was done and found (:mod:`.report_md`)         study.json, report.md, report.html
============  ==================================================  ===================================

:func:`run_study` runs the stages while it holds the output folder, every file written
atomically; :func:`carpalspec.study.read_study` reads the folder back.
"""

from __future__ import annotations

import contextlib
import dataclasses
import json
from dataclasses import dataclass
from pathlib import Path

from .._files import atomic_write, writing_into
from .._pool import worker_count
from .._repr import summarised
from ..errors import StudyBusyError
from ..mesh import REPAIR_NOTABLE
from ..provenance import package_versions
from ..tables import coordinate_count
from ..viz.figure import DEFAULT_DPI, FIGURE_FORMATS, MAX_DPI, MIN_DPI
from .analysis import StudyOptions, group_names, primary_test
from .batch import GpsParameters
from .cache import usable_cache
from .cohort import Cohort
from .figures import cohort_sheet_job, draw_figures, figure_jobs
from .folder import begin_run, end_run, names, output_lock, remove_stale
from .noise import auto_coordinates
from .progress import StudyBars, chained, step_timer
from .report_md import write_report
from .spectra import compute_spectra, write_gps_tables
from .statistics import compute_statistics, write_tables

__all__ = ["StudyBusyError", "StudyResult", "run_study"]


@summarised
@dataclass(frozen=True)
class StudyResult:
    """What a study run wrote.

    Parameters
    ----------
    output : Path
        The folder.
    n_meshes, n_failed : int
    files : tuple of str
        The files written, in :data:`FILES` order.
    notes : tuple of str
        What the user should know about the results kept (cache trouble, figures not drawn).
    statistics : StudyStatistics or None
        The tables stage's result (None when no mesh was computed).
    """

    output: Path
    n_meshes: int
    n_failed: int
    files: tuple
    notes: tuple = ()  # what the user should know about results that were kept (cache trouble)
    statistics: object = None  # the tables stage's StudyStatistics (None when no mesh was computed)


def run_study(
    cohort,
    output,
    *,
    params: GpsParameters = GpsParameters(),
    options: StudyOptions = StudyOptions(),
    n_jobs: int = 0,
    cache_dir=None,
    client=None,
    ship_meshes: bool = False,
    synthetic: bool | None = None,
    figures: bool = True,
    figure_formats=("png",),
    dpi: float = DEFAULT_DPI,
    on_mesh=None,
    command: str = "",
    noise=None,
    on_local=None,
    on_step=None,
    progress: bool = False,
) -> StudyResult:
    """The population study: the GPS of every mesh of a cohort, the statistics, and every output file.

    ``gps.csv`` and ``failures.csv`` are rewritten while the meshes are computed (and each result is
    in the cache as soon as it is computed), so an interrupted run keeps what it had.

    Parameters
    ----------
    cohort : Cohort
    output : str or Path
        The folder (made if needed; held by a lock while the study runs).
    params : GpsParameters
    options : StudyOptions
    n_jobs : int
        Processes for the spectra and the figures, this one among them, and threads for the
        statistics (0, the default, or -1: one per core).
    cache_dir : str or Path, optional
    client : dask.distributed.Client, optional
        Runs the meshes on its cluster (see :func:`carpalspec.study.batch.iter_gps_dask`).
    ship_meshes : bool
        Send the files' bytes to the workers.
    synthetic : bool, optional
        The meshes are phantoms: every table, figure, mesh and the report say so. By default, as the
        cohort says (:attr:`~carpalspec.study.cohort.Cohort.synthetic`: the phantom cohort's manifest
        marks its rows); a synthetic cohort cannot be declared real.
    figures : bool
        False: the tables and the report without a single figure (faster; the report says so).
    figure_formats : sequence of {"png", "pdf", "svg"}
        PNG is always written: the report shows it.
    dpi : float
        Of the PNGs (and of the images inside PDF and SVG), in [50, 1200].
    on_mesh : callable, optional
        ``on_mesh(done, total, result)`` after each mesh.
    command : str
        The command line that asked for the study, recorded in ``study.json`` and the report.
    noise : DataFrame, optional
        The segmentation study of the bones (:func:`carpalspec.study.analysis.read_noise`), for
        ``segmentation_noise.csv`` and its report section.
    on_local : callable, optional
        With ``options.local`` (the per-vertex maps under ``local/``): ``on_local(bone, side,
        seconds)`` after each cell.
    on_step : callable, optional
        ``on_step(what, done, total, seconds)`` after each step of the phases after the spectra, with
        the seconds it took: ``statistics: ...`` (those of
        :func:`carpalspec.study.statistics.compute_statistics`), ``the tables``, ``figures: <name>``,
        ``local maps`` and ``the report``.
    progress : bool
        Progress bars (``tqdm.auto``: a widget in a notebook, a bar on stderr in a terminal) over
        the meshes and the cells of Table 1, beside any callbacks given.

    Returns
    -------
    StudyResult

    Raises
    ------
    TypeError
        When ``cohort`` is not a :class:`~carpalspec.study.cohort.Cohort`.
    StudyBusyError
        When another study holds the folder.
    ValueError
        For a figure format or dpi out of range, ``options.primary="adjusted"`` without covariates,
        ``options.shape_modes`` or ``options.joint_space`` malformed,
        or a study of solids whose cohort has a column
        ``volume`` (the solids' own), before any work.
    """
    if not isinstance(cohort, Cohort):
        raise TypeError(
            "run_study takes a Cohort (carpalspec.study.cohort_from_manifest(path), cohort_from_pattern, "
            f"cohort_from_moore), not a {type(cohort).__name__}"
        )
    output = Path(output)
    _check_figure_options(figure_formats, dpi)
    # The primary test the study reports and records: with covariates the adjusted one.
    options = dataclasses.replace(options, primary=primary_test(options))
    _check_local_options(options)
    if params.domain == "solid" and any("volume" in row for row in cohort.rows):
        raise ValueError(
            f"{cohort.source}: a study of solids writes each bone's volume in the column 'volume'; "
            "the cohort has one of its own: rename it"
        )
    synthetic = bool(synthetic) or cohort.synthetic
    roots = [output] + ([Path(cache_dir)] if cache_dir is not None else [])
    bars = StudyBars() if progress else None
    if bars is not None:
        on_mesh, on_step = chained(on_mesh, bars.on_mesh), chained(on_step, bars.on_step)
    # Every file in these roots, through no link, marked synthetic when the data are.
    with writing_into(*roots, synthetic=synthetic), output_lock(output), _closing(bars):
        return _study(
            cohort,
            output,
            params=dataclasses.replace(params, mirror=cohort.mirror_left),
            options=options,
            n_jobs=n_jobs,
            cache_dir=cache_dir,
            client=client,
            ship_meshes=ship_meshes,
            synthetic=synthetic,
            figures=figures,
            figure_formats=tuple(figure_formats),
            dpi=dpi,
            on_mesh=on_mesh,
            command=command,
            noise=noise,
            on_local=on_local,
            on_step=on_step,
        )


def _study(
    cohort,
    output: Path,
    *,
    params: GpsParameters,
    options: StudyOptions,
    n_jobs: int,
    cache_dir,
    client,
    ship_meshes: bool,
    synthetic: bool,
    figures: bool,
    figure_formats: tuple,
    dpi: float,
    on_mesh,
    command: str,
    noise,
    on_local,
    on_step,
) -> StudyResult:
    rows = list(cohort.rows)
    step = step_timer(on_step)
    earlier = begin_run(output, command)  # until end_run: the folder says a run is in progress
    cache_dir, cache_note = usable_cache(cache_dir)
    notes = list(cohort.notes) + [n for n in (earlier, cache_note) if n]
    results = compute_spectra(
        rows,
        params,
        output,
        n_jobs=n_jobs,
        cache_dir=cache_dir,
        client=client,
        ship_meshes=ship_meshes,
        on_mesh=on_mesh,
    )
    written = write_gps_tables(output, results)
    table = [r.table_row() for _, r in sorted(results.items()) if r.ok]
    failures = [r for r in results.values() if not r.ok]
    notes += _mesh_notes(results)
    stats, local_files, jobs = None, [], []
    if table:
        options, stats, tables, jobs, said = _statistics(output, table, options, noise, n_jobs, figures, step)
        written, notes = written + tables, notes + said
    if results and figures:  # every figure at once, on the spectra's processes
        jobs.append(cohort_sheet_job(rows, results))
        drawn, lowered = draw_figures(
            output, jobs, synthetic=synthetic, formats=figure_formats, dpi=dpi, workers=worker_count(n_jobs, len(jobs)),
            on_figure=lambda name, done, total: step(f"figures: {name}", done, total),
        )  # fmt: skip
        written, notes = written + drawn, notes + lowered
    if table and options.local:
        from .local_files import write_local

        local_files, local = write_local(
            output, table, params, options, groups=group_names(table), prealign=options.prealign, on_cell=on_local
        )
        stats = dataclasses.replace(stats, local=local)
        step("local maps", 1, 1)
        notes += [f"local maps: {r['bone']} {r['side']}: {r['reason']}" for r in local.failures.to_dict("records")]
    if not figures:
        notes.append("figures not drawn (--no-figures)")
    remove_stale(output, written + local_files, stages=("tables", "figures", "local"))
    files = [n for n in names() if n in written] + local_files + ["study.json", "report.html"]
    record = {"format": "carpalspec study", "cohort": cohort.source, "synthetic": synthetic, "n_meshes": len(rows),
              "n_failed": len(failures), "parameters": dataclasses.asdict(params),
              "options": dataclasses.asdict(options), "versions": package_versions(), "command": command,
              "notes": notes, "files": files + ["report.md"]}  # fmt: skip
    _write_record(output, record)
    write_report(output, cohort, table, failures, stats, params, options, synthetic, files, notes, command)
    step("the report", 1, 1)
    end_run(output)
    return StudyResult(output, len(rows), len(failures), tuple(files + ["report.md"]), tuple(notes), stats)


def _statistics(output: Path, table, options: StudyOptions, noise, n_jobs: int, figures: bool, step):
    """``(options, statistics, tables written, figure jobs, notes)`` of a GPS table: the coordinates
    chosen (``auto``), the statistics on as many threads as the spectra had processes, their tables."""
    notes = []
    if options.n_coordinates == "auto":
        chosen, why = auto_coordinates(table, noise)
        options = dataclasses.replace(options, n_coordinates=chosen, coordinates_reason=why)
        notes.append(f"coordinates tested: {why}")
    said = lambda what, *rest: step(f"statistics: {what}", *rest)  # noqa: E731
    stats = compute_statistics(table, options, noise, on_step=said, threads=worker_count(n_jobs, len(table)))
    written = write_tables(output, stats, options)
    step("the tables", 1, 1)
    jobs = []
    if figures:
        jobs, not_drawn = figure_jobs(
            stats, options, gps=table, groups=group_names(table), max_k=coordinate_count(table)
        )
        notes += not_drawn
    return options, stats, written, jobs, notes


def _write_record(output: Path, record: dict) -> None:
    with atomic_write(output / "study.json") as handle:
        json.dump(record, handle, indent=1)
        handle.write("\n")


@contextlib.contextmanager
def _closing(bars):
    """The bars closed however the study ends (an error, Ctrl-C), so a notebook's widget stops."""
    try:
        yield
    finally:
        if bars is not None:
            bars.close()


def _check_local_options(options: StudyOptions) -> None:
    """The shape models' and joint spaces' options, before any work."""
    from .analysis import LOCAL_TESTS

    if options.local_test not in LOCAL_TESTS:
        raise ValueError(f"options.local_test must be one of {LOCAL_TESTS}, not {options.local_test!r}")
    modes = options.shape_modes
    if isinstance(modes, bool) or not isinstance(modes, int) or modes < 0:
        raise ValueError(f"options.shape_modes must be an integer >= 0, not {modes!r}")
    for pair in options.joint_space:
        if not (isinstance(pair, tuple) and len(pair) == 2 and all(isinstance(b, str) and b for b in pair)):
            raise ValueError(f"options.joint_space holds (bone, bone) pairs, not {pair!r}")
        if pair[0] == pair[1]:
            raise ValueError(f"options.joint_space: {pair!r} pairs a bone with itself")


def _check_figure_options(formats, dpi) -> None:
    """Refused before any work: a format matplotlib would guess from a typo, a dpi that is no resolution."""
    unknown = [f for f in formats if f not in FIGURE_FORMATS]
    if unknown:
        raise ValueError(f"figure formats are {', '.join(FIGURE_FORMATS)}, not {', '.join(map(repr, unknown))}")
    if not MIN_DPI <= dpi <= MAX_DPI:
        raise ValueError(f"dpi must be in [{MIN_DPI}, {MAX_DPI}], not {dpi!r}")


def _mesh_notes(results: dict) -> list[str]:
    """What the user should know of the meshes that were computed: cache trouble, large repairs."""
    ordered = [r for _, r in sorted(results.items())]
    return [n for r in ordered for n in r.notes] + [
        f"repair removed {r.area_removed:.1%} of the area of {r.row['path']}: {r.repairs}"
        for r in ordered
        if r.ok and r.area_removed > REPAIR_NOTABLE
    ]
