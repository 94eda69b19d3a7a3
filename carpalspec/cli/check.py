"""``carpalspec check``: the validation table of meshes, and repaired copies."""

from __future__ import annotations

from pathlib import Path

from .._files import write_csv
from ..errors import CarpalspecError, RepairError
from ..io import load_mesh, save_mesh
from ..mesh import check_mesh, repair
from .driver import _mesh_files, _refuse_output, _refuse_overwriting, _say, mesh_outcomes
from .options import OUTPUT_FOLDER, add_jobs, add_meshes, add_output


def _repair_target(folder, path: Path) -> Path:
    target = Path(folder) / path.name
    return target.with_suffix(".ply") if target.suffix.lower() == ".off" else target  # no OFF writer


def _compute(args, path: Path):
    """One mesh's report, and its repaired copy written with ``--repair-to``."""
    try:
        mesh = load_mesh(path)
    except CarpalspecError as exc:  # unreadable: a row of the table, not a failure of the command
        raise ValueError(str(exc)) from None
    said = None
    if args.repair_to is not None:
        try:
            fixed = repair(mesh)
        except RepairError as exc:  # the repair would remove too much: no copy, the reason said
            said = f"not repaired: {exc}"
        else:
            target = _repair_target(args.repair_to, path)
            save_mesh(target, fixed.mesh)
            said = f"wrote {target}: " + "; ".join(fixed.changes)
    return check_mesh(mesh), said


def run(args) -> int:
    rows, bad = [], 0
    files = _mesh_files(args.meshes)
    if args.output:
        _refuse_output("-o", args.output, files)
    if args.repair_to is not None:
        _refuse_output("--repair-to", args.repair_to, files, folder=True)
        _refuse_overwriting("--repair-to", [_repair_target(args.repair_to, f) for f in files], files)
    width = min(60, max(len(str(f)) for f in files))
    print(
        f"{'mesh':<{width}} {'verts':>7} {'faces':>7} {'comp':>4} {'bdry':>5} {'nm-e':>5} "
        f"{'genus':>5} {'units':>7}  status"
    )
    for outcome in mesh_outcomes(args, files, _compute):
        path = outcome.path
        if not outcome.ok:
            bad += 1
            rows.append({"name": str(path), "ok": False, "problems": outcome.reason})
            print(f"{str(path):<{width}} unreadable: {outcome.reason}")
            continue
        report, said = outcome.result
        if said is not None:
            _say(args, f"{path}: {said}")
        bad += not report.ok
        rows.append(report.as_row())
        status = "ok" if report.ok else "; ".join(report.problems)
        genus = "-" if report.genus is None else report.genus
        print(
            f"{str(path):<{width}} {report.n_vertices:>7} {report.n_faces:>7} {report.n_components:>4} "
            f"{report.n_boundary_edges:>5} {report.n_nonmanifold_edges:>5} {genus:>5} "
            f"{report.unit_guess:>7}  {status}"
        )
        for note in report.notes[:-1]:  # the last note is the unit guess, shown in its column
            print(f"{'':<{width}} note: {note}")
    if args.output:
        write_csv(args.output, rows, list(max(rows, key=len).keys()))
    return 1 if bad else 0


def add_options(p) -> None:
    add_meshes(p)
    add_output(p, None, folder=False, what="the full report as CSV (default: none, the table on stdout only)")
    p.add_argument("--repair-to", metavar="DIR", type=OUTPUT_FOLDER, help="write repaired copies into DIR")
    add_jobs(p)
    p.set_defaults(func=run)
