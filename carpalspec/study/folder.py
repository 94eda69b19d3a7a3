"""The study folder: the one list of the files a study writes, its lock, and :func:`read_study`.

:data:`FILES` names every file (or folder, ending in ``/``) a study can write, the stage that
writes it and the :class:`StudyTables` attribute a CSV is read back into. The stages write what
they write; :func:`remove_stale` removes every listed file that this run did not write (an
earlier run's would look like this one's); ``study.json`` records the files written;
:func:`read_study` reads the CSVs back by the same list.
"""

from __future__ import annotations

import io
import json
import os
from dataclasses import dataclass
from pathlib import Path

from .._files import SYNTHETIC_COLUMN, begin_marked_run, end_marked_run, folder_lock, guarded, read_regular, remove
from .._repr import summarised
from ..errors import CarpalspecError
from ..viz.figure import FIGURE_FORMATS


@summarised
@dataclass(frozen=True)
class StudyFile:
    """One output of a study.

    Parameters
    ----------
    name : str
        Its name in the folder (a folder's ends in ``/``).
    stage : {"spectra", "tables", "figures", "local", "report"}
        The stage that writes it.
    table : str, optional
        For a table that :func:`read_study` reads back, the :class:`StudyTables` attribute.
    """

    name: str
    stage: str  # "spectra", "tables", "figures", "local" or "report"
    table: str | None = None


FIGURES = ("figure4", "p_curves", "effect_sizes", "weyl", "atlas_scores", "distance_matrices", "embedding", "cohort")
FILES = (
    StudyFile("gps.csv", "spectra", "gps"),
    StudyFile("failures.csv", "spectra", "failures"),
    StudyFile("repairs.csv", "spectra", "repairs"),
    StudyFile("table1.csv", "tables", "table1"),
    StudyFile("table1.md", "tables"),
    StudyFile("p_curves.csv", "tables", "p_curves"),
    StudyFile("effect_sizes.csv", "tables", "effect_sizes"),
    StudyFile("left_right.csv", "tables", "left_right"),
    StudyFile("left_right_summary.csv", "tables", "left_right_summary"),
    StudyFile("atlas.csv", "tables", "atlas"),
    StudyFile("atlas_distances.csv", "tables", "atlas_distances"),
    StudyFile("segmentation_noise.csv", "tables", "segmentation_noise"),
    StudyFile("association.csv", "tables", "association"),
    StudyFile("distance_matrices/", "tables"),
    *(StudyFile(f"{stem}.{suffix}", "figures") for stem in FIGURES for suffix in FIGURE_FORMATS),
    StudyFile("local/", "local"),
    StudyFile("local/shape_modes.csv", "local", "shape_modes"),
    StudyFile("local/shape_scores.csv", "local", "shape_scores"),
    StudyFile("local/model_quality.csv", "local", "model_quality"),
    StudyFile("local/discriminant.csv", "local", "discriminant"),
    StudyFile("study.json", "report"),
    StudyFile("report.html", "report"),
    StudyFile("report.md", "report"),
)
STAGES = ("spectra", "tables", "figures", "local", "report")
_FOLDER_FILES = {"distance_matrices/": "[!.]*_*.csv", "local/": "[!.]*"}  # what each listed folder holds
LOCK_NAME = ".carpalspec-study.lock"
INCOMPLETE_NAME = "study.incomplete.json"  # a run in progress, or one that stopped before its end
FINISHED = ("study.json", "report.md", "report.html")  # written last: a folder with them is a finished study


def begin_run(output: Path, command: str) -> str:
    """Mark ``output`` as holding a study in progress (:func:`carpalspec._files.begin_marked_run`):
    the earlier run's record and report go. Returns a note when the earlier run had itself stopped
    before its end (its files are replaced), else ""."""
    earlier = begin_marked_run(output, INCOMPLETE_NAME, command, FINISHED)
    return f"{output} held a study that had stopped before its end; its files are replaced" if earlier else ""


def end_run(output: Path) -> None:
    """The study finished: its record and report are written, the marker goes."""
    end_marked_run(output, INCOMPLETE_NAME)


def names(stage: str | None = None) -> tuple[str, ...]:
    """The file names of one stage (all stages: ``None``), in :data:`FILES` order."""
    return tuple(f.name for f in FILES if stage is None or f.stage == stage)


def remove_stale(output: Path, written, stages=STAGES) -> None:
    """Remove what an earlier run left of these stages' files and this run did not write: a table or
    figure from another run would look like this one's. Inside a listed folder, every file of its
    kind not written now goes (``distance_matrices/<bone>_<side>.csv``, anything in ``local/``; never a
    temporary dot file, never a subfolder)."""
    written = set(written)
    for f in FILES:
        if f.stage not in stages:
            continue
        target = guarded(output / f.name.rstrip("/"))  # a listed folder that is a link: refused, not walked
        if f.name.endswith("/"):
            for old in target.glob(_FOLDER_FILES[f.name]) if target.is_dir() else ():
                if f"{f.name}{old.name}" not in written and (old.is_symlink() or old.is_file()):
                    remove(old)
        elif f.name not in written:
            remove(target)


def output_lock(output: Path):
    """Hold the output folder for this study (see :func:`carpalspec._files.folder_lock`)."""
    return folder_lock(output, LOCK_NAME, "study")


_TEXT_COLUMNS = {
    c: str
    for c in ("path", "mesh", "subject", "group", "side", "bone", "groups", "reason", "error", "changes", "space")
}


@summarised
@dataclass(frozen=True)
class StudyTables:
    """A finished study folder read back (:func:`read_study`): every table a DataFrame.

    A table the folder does not have is None (e.g. no statistics when no mesh was computed).

    Parameters
    ----------
    folder : Path
    gps, failures, repairs : DataFrame
        The spectra stage's tables.
    table1, effect_sizes, p_curves : DataFrame
        Table 1, Hedges' g per coordinate, and the permutation p of every number of leading
        coordinates, per bone and side.
    left_right, left_right_summary : DataFrame
    atlas, atlas_distances : DataFrame
    segmentation_noise : DataFrame or None
        With ``--segmentation-noise``: noise against the spread per coordinate.
    association : DataFrame or None
        With ``--continuous``: each variable's association with the GPS.
    shape_modes, shape_scores, model_quality, discriminant : DataFrame or None
        With ``--local``: per bone, side, space (``shape``: size removed, ``form``: size kept, ``gps``)
        and mode its variance and share; each subject's scores; per number of modes the model's
        compactness, generalisation and specificity (:mod:`carpalspec.study.shape_models`); each
        subject's cross-validated projection on the groups' discriminant (:mod:`carpalspec.study.differences`).
    distance_matrices : dict
        ``(bone, side)`` to a DataFrame of distances, indexed and labelled by subject.
    record : dict
        ``study.json``: parameters, options, versions, command, notes, files.
    """

    folder: Path
    gps: object
    failures: object
    table1: object
    effect_sizes: object
    left_right: object
    left_right_summary: object
    atlas: object
    atlas_distances: object
    repairs: object
    p_curves: object  # permutation p for every number of leading coordinates, per bone and side
    segmentation_noise: object  # with --segmentation-noise: noise against spread per coordinate
    association: object  # with --continuous: each variable's association with the GPS
    shape_modes: object  # with --local: variance of each mode per bone, side and space
    shape_scores: object  # with --local: each subject's score on each mode
    model_quality: object  # with --local: compactness, generalisation, specificity per number of modes
    discriminant: object  # with --local: each subject's cross-validated projection on the discriminant
    distance_matrices: dict  # (bone, side) -> DataFrame of distances, indexed and labelled by subject
    record: dict  # study.json: parameters, options, versions, command, notes


def read_study(folder, *, allow_incomplete: bool = False) -> StudyTables:
    """Load a study folder written by ``carpalspec study`` (or :func:`run_study`) into DataFrames.

    p-values and statistics are floats (NaN where a cell could not be tested), counts integers,
    names text (``subject`` "007" stays "007").

    Parameters
    ----------
    folder : str or Path
    allow_incomplete : bool
        Read the tables of a study that stopped before its end (an interrupt, a full disk): what its
        spectra stage kept (``gps.csv`` is written as the meshes finish), without its record.

    Returns
    -------
    StudyTables

    Raises
    ------
    CarpalspecError
        When the folder holds no study, or one that stopped before its end (unless allowed).
    """
    import pandas as pd

    from ..tables import typed

    folder = Path(folder)
    if (folder / INCOMPLETE_NAME).is_file() and not allow_incomplete:
        raise CarpalspecError(
            f"{folder}: the study that writes here stopped before its end (or is still running): its tables "
            "may mix two runs. Run it again, or read what it wrote with read_study(folder, allow_incomplete=True)"
        )
    if not (folder / "report.md").is_file() and not (allow_incomplete and (folder / INCOMPLETE_NAME).is_file()):
        raise CarpalspecError(f"{folder}: not a carpalspec study folder (no report.md)")

    def csv(path, **options):
        """A table of the folder, a regular file parsed whole, or a sentence naming it."""
        try:
            data = read_regular(path, what="the table")
            return pd.read_csv(io.BytesIO(data), encoding="utf-8", encoding_errors="surrogateescape", **options)
        except (OSError, ValueError, UnicodeDecodeError) as exc:  # a FIFO, torn, foreign, not CSV
            raise CarpalspecError(f"{path}: not a table of a study ({getattr(exc, 'strerror', None) or exc})") from None

    def table(name):
        path = folder / name
        if not os.path.lexists(path):
            return None
        frame = csv(path, dtype=_TEXT_COLUMNS, keep_default_na=False, na_values=[""])
        for c in frame.columns.intersection(list(_TEXT_COLUMNS)):
            frame[c] = frame[c].fillna("")
        return typed(frame)

    matrices = {}
    for path in sorted((folder / "distance_matrices").glob("[!.]*_*.csv")):
        bone, _, side = path.stem.rpartition("_")
        frame = csv(path, dtype={"subject": str}, keep_default_na=False)
        frame = frame.drop(columns=[SYNTHETIC_COLUMN], errors="ignore")  # the mark, not a subject
        if "subject" not in frame or list(frame.columns[1:].astype(str)) != list(frame["subject"]):
            raise CarpalspecError(f"{path}: not a distance matrix (its columns are not its rows' subjects)")
        frame = frame.set_index("subject")
        frame.columns = frame.columns.astype(str)
        matrices[(bone, side)] = frame
    record_path = folder / "study.json"
    try:
        record = json.loads(read_regular(record_path, what="the study record")) if record_path.exists() else {}
    except (OSError, ValueError, RecursionError, UnicodeDecodeError) as exc:  # torn, foreign, nested beyond reading
        raise CarpalspecError(f"{record_path}: not a study record ({type(exc).__name__})") from None
    if not isinstance(record, dict):
        raise CarpalspecError(f"{record_path}: not a study record (a JSON {type(record).__name__}, not an object)")
    return StudyTables(
        folder, **{f.table: table(f.name) for f in FILES if f.table}, distance_matrices=matrices, record=record
    )
