"""The one per-mesh driver of the commands: the mesh loop that keeps going past a failed mesh,
the failure table, outputs refused before any work, progress lines.
"""

from __future__ import annotations

import contextlib
import os
import sys
import time
from dataclasses import dataclass
from pathlib import Path

from .._files import RunNames, remove, write_csv
from .._repr import summarised
from ..errors import CarpalspecError
from ..io import FORMATS, find_mesh_files, load_mesh
from ..mesh import REPAIR_REFUSED, repair


def _usage_error(text: str):
    print(f"carpalspec: {text}", file=sys.stderr)
    raise SystemExit(2)


def _say(args, text: str) -> None:
    if not args.quiet:
        print(text, file=sys.stderr, flush=True)


def _refuse_output(option: str, path, files, *, folder: bool = False, suffixes=()) -> Path:
    """Usage error (exit 2, before any work) for an output that cannot be written where it
    is asked for, or would replace an input mesh."""
    path = Path(path)
    if folder and path.exists() and not path.is_dir():
        _usage_error(f"{option} {path}: is a file; give a folder")
    if not folder:
        if path.is_dir():
            _usage_error(f"{option} {path}: is a folder; give a file name")
        if path.suffix.lower() in FORMATS:
            _usage_error(
                f"{option} {path}: the extension says it is a mesh; results are tables "
                f"({', '.join(suffixes or ('.csv',))}), and a mesh there would be overwritten"
            )
        if suffixes and path.suffix.lower() not in suffixes:
            _usage_error(f"{option} {path}: written as {' or '.join(suffixes)}")
    for parent in path.absolute().parents:
        if parent.exists():
            if not parent.is_dir():
                _usage_error(f"{option} {path}: {parent} is a file, not a folder")
            break
    _refuse_overwriting(option, [path], files)
    return path


def _refuse_overwriting(option: str, targets, files) -> None:
    """Usage error when a file to be written is one of the input meshes (same inode: links count)."""
    inputs = {}
    for f in files:
        with contextlib.suppress(OSError):
            st = os.stat(f)
            inputs[(st.st_dev, st.st_ino)] = f
    for target in targets:
        try:
            st = os.stat(target)
        except OSError:
            continue
        if (st.st_dev, st.st_ino) in inputs:
            _usage_error(
                f"{option}: writing {target} would overwrite the input mesh "
                f"{inputs[(st.st_dev, st.st_ino)]}; choose another name"
            )


def _mesh_files(paths) -> list[Path]:
    files = find_mesh_files(paths)
    if not files:
        _usage_error("no mesh files found in the given paths")
    return files


@summarised
@dataclass(frozen=True)
class MeshOutcome:
    """What ``compute(args, path)`` gave for one mesh: its ``result``, or the ``error`` (type name)
    and ``reason`` it failed with (exceptions are carried as text: not every one survives pickling)."""

    path: Path
    result: object = None
    error: str = ""
    reason: str = ""
    seconds: float = 0.0

    @property
    def ok(self) -> bool:
        return not self.error


def _outcome(compute, args, path: Path) -> MeshOutcome:
    start = time.perf_counter()
    try:
        result = compute(args, path)
    except (CarpalspecError, ValueError) as exc:
        return MeshOutcome(path, None, type(exc).__name__, str(exc), time.perf_counter() - start)
    return MeshOutcome(path, result, seconds=time.perf_counter() - start)


def mesh_outcomes(args, files, compute):
    """Yield a :class:`MeshOutcome` per file, in the files' order: ``compute(args, path)`` (a module-level
    function) on ``--jobs`` processes, this one among them, each on one BLAS thread
    (:func:`carpalspec._pool.spread`); a progress line per mesh. A failed mesh is an outcome with its
    reason, and the others go on."""
    from .._pool import spread, worker_count

    jobs = worker_count(getattr(args, "jobs", 1), len(files))
    if len(files) > 1:
        _say(args, f"{len(files)} meshes on {jobs} process{'es' if jobs > 1 else ''}, one BLAS thread each")
    outcomes = spread(_outcome, [(compute, args, path) for path in files], jobs)
    for i, outcome in enumerate(outcomes, 1):
        _say(args, f"[{i}/{len(files)}] {outcome.path} ({outcome.seconds:.2f} s)")
        yield outcome


def _load(args, path):
    mesh = load_mesh(path)
    if getattr(args, "repair", False):
        fixed = repair(mesh, max_area_removed=REPAIR_REFUSED)
        if fixed.changes != ("nothing to repair",):
            _say(args, f"{path}: repaired ({fixed.area_removed:.1%} of the area removed): " + "; ".join(fixed.changes))
        mesh = fixed.mesh
    return mesh


def _failure(args, failures, path, exc) -> None:
    failures.append({"mesh": str(path), "error": type(exc).__name__, "reason": str(exc)})
    print(f"carpalspec: {exc}", file=sys.stderr, flush=True)


def _failed(failures, outcome: MeshOutcome) -> None:
    """A failed outcome: a row of the failure table and its sentence on stderr."""
    failures.append({"mesh": str(outcome.path), "error": outcome.error, "reason": outcome.reason})
    print(f"carpalspec: {outcome.reason}", file=sys.stderr, flush=True)


def _write_failures(out: Path, failures) -> None:
    """``<out stem>_failures.csv``, or none: a failure table an earlier run left beside ``out`` is
    removed, never left to describe this run."""
    table = out.with_name(out.stem + "_failures.csv")
    if failures:
        write_csv(table, failures, ["mesh", "error", "reason"])
    else:
        remove(table)


def _spectrum_function(args, **surface_only):
    """``compute(mesh, k, vectors=...)`` as the options ask: :func:`~carpalspec.spectrum` with the
    surface's operators (and ``surface_only`` settings), or :func:`~carpalspec.solid_spectrum`."""
    import functools

    from ..spectral.domain import domain_spectrum

    return functools.partial(domain_spectrum, **_domain_options(args, **surface_only))


def _domain_options(args, **surface_only) -> dict:
    """:func:`~carpalspec.spectral.domain_spectrum`'s options from the command line's."""
    if getattr(args, "domain", "surface") == "solid":
        return {"domain": "solid", "tol": args.tol, "edge_fraction": args.tet_edge}
    return {"domain": "surface", **_spectrum_options(args), **surface_only}


def _spectrum_options(args) -> dict:
    if args.anisotropy is not None:
        return {"stiffness": "anisotropic", "mass": args.mass, "tol": args.tol, "anisotropy": args.anisotropy}
    return {"stiffness": args.stiffness, "mass": args.mass, "tol": args.tol}


def _output_names(files) -> dict:
    """Output name (PNG, VTP) per mesh file, unique across the run: its stem, or, where two stems
    collide, its path below the files' common folder with '_' for '/' (S01/LeftIV/sca.iv ->
    S01_LeftIV_sca), and ``-2``, ``-3`` where even those collide (``sca.stl`` beside ``sca.ply``)."""
    names = RunNames()
    stems = [f.stem for f in files]
    # Absolute, not resolved: naming follows no link (a link loop among the inputs is that mesh's failure).
    root = Path(os.path.commonpath([os.path.dirname(os.path.abspath(f)) for f in files])) if files else Path()
    out = {}
    for f in files:
        if stems.count(f.stem) == 1:
            out[f] = names.claim(f.stem)
        else:
            out[f] = names.claim("_".join(Path(os.path.abspath(f)).relative_to(root).with_suffix("").parts))
    return out


def _volume_files(paths, option: str = "") -> list[Path]:
    """The label volumes in ``paths`` (folders searched), or a usage error."""
    from ..volumes.read import VOLUME_SUFFIXES, find_volume_files, is_volume_path

    where = f"{option}: " if option else ""
    images = find_volume_files(paths)
    if not images:
        _usage_error(f"{where}no label volumes ({' '.join(VOLUME_SUFFIXES)}) found in the given paths")
    unknown = [str(p) for p in images if not is_volume_path(p)]
    if unknown:
        _usage_error(f"{where}not a label volume (by its suffix): {', '.join(unknown)}")
    return images


def _labels_option(args) -> dict | None:
    """The label-to-bone map of --labels or --label-table (a usage error when unreadable)."""
    from ..volumes.meshing import read_label_table

    if getattr(args, "label_table", None):
        try:
            return read_label_table(args.label_table)
        except ValueError as exc:
            _usage_error(f"--label-table {exc}")
    return getattr(args, "labels", None)
