"""``carpalspec gps``: the GPS signature of each mesh, one row per mesh."""

from __future__ import annotations

from pathlib import Path

from ..errors import CarpalspecError
from ..spectral.eigen import spectrum
from ..spectral.gps import gps_signature
from ..spectral.signature_files import save_signatures
from .driver import (
    _each_mesh,
    _failure,
    _load,
    _mesh_files,
    _output_names,
    _refuse_output,
    _refuse_overwriting,
    _say,
    _spectrum_options,
    _write_failures,
)
from .options import add_boundary, add_meshes, add_solver


def run(args) -> int:
    signatures, failures, backends, notes = [], [], {}, {}
    files = _mesh_files(args.meshes)
    out = _refuse_output("-o", args.output, files, suffixes=(".csv", ".npz"))
    names = _output_names(files)
    if args.write_vtp:
        _refuse_output("--write-vtp", args.write_vtp, files, folder=True)
        _refuse_overwriting("--write-vtp", [Path(args.write_vtp) / f"{n}.vtp" for n in names.values()], files)
    for path in _each_mesh(args, files):
        try:
            mesh = _load(args, path)
            spec = spectrum(
                mesh, args.k, vectors=bool(args.write_vtp), boundary=args.boundary, **_spectrum_options(args)
            )
            if args.write_vtp:
                spec.write_vtp(Path(args.write_vtp) / f"{names[path]}.vtp", mesh)
        except (CarpalspecError, ValueError) as exc:
            _failure(args, failures, path, exc)
            continue
        if spec.solver_note:
            notes[str(path)] = spec.solver_note
            _say(args, f"{path}: {spec.solver_note}")
        backends[spec.backend] = backends.get(spec.backend, 0) + 1
        signatures.append(gps_signature(spec))
        provenance = {
            "tol": args.tol,
            "repair": args.repair,
            "backends": backends,
            "solver_notes": notes,
            "command": args.command_line,
        }
        # Rewritten after each mesh: an interrupt loses nothing.
        save_signatures(out, signatures, provenance=provenance)
    _write_failures(out, failures)
    _say(
        args,
        f"wrote {len(signatures)} signatures to {out}"
        + (f" (provenance in {out.with_suffix('.json').name})" if out.suffix.lower() == ".csv" else "")
        + (f"; {len(failures)} failed (see {out.stem}_failures.csv)" if failures else ""),
    )
    return 1 if failures else 0


def add_parser(sub, common) -> None:
    p = sub.add_parser("gps", parents=[common], help="GPS signature of each mesh, one CSV row per mesh")
    add_meshes(p)
    add_solver(p)
    p.add_argument("-o", "--output", default="gps.csv", help="CSV or .npz (default gps.csv)")
    add_boundary(p)
    p.add_argument(
        "--write-vtp",
        metavar="DIR",
        help="also write each mesh as DIR/<name>.vtp with point arrays phi_1..phi_k and "
        "gps_embedding_1..k (for ParaView / 3D Slicer)",
    )
    p.set_defaults(func=run)
