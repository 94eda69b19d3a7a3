"""``carpalspec gps``: the GPS signature of each mesh, one row per mesh."""

from __future__ import annotations

from pathlib import Path

from ..spectral.gps import gps_signature
from ..spectral.signature_files import save_signatures
from .driver import (
    _failed,
    _load,
    _mesh_files,
    _output_names,
    _refuse_output,
    _refuse_overwriting,
    _say,
    _spectrum_function,
    _write_failures,
    mesh_outcomes,
)
from .options import add_boundary, add_domain, add_jobs, add_meshes, add_output, add_solver, add_write_vtp


def _compute(args, path: Path):
    """One mesh's spectrum (and its ``.vtp``): in a worker process with ``--jobs``."""
    mesh = _load(args, path)
    spec = _spectrum_function(args, boundary=args.boundary)(mesh, args.k, vectors=bool(args.write_vtp))
    if args.write_vtp and spec.tetrahedra is not None:  # a solid's eigenfunctions live on its tetrahedra
        from ..spectral.export import write_vtu

        write_vtu(Path(args.write_vtp) / f"{args.vtp_names[path]}.vtu", spec)
    elif args.write_vtp:
        spec.write_vtp(Path(args.write_vtp) / f"{args.vtp_names[path]}.vtp", mesh)
    return spec


def run(args) -> int:
    signatures, failures, backends, notes = [], [], {}, {}
    files = _mesh_files(args.meshes)
    out = _refuse_output("-o", args.output, files, suffixes=(".csv", ".npz"))
    args.vtp_names = _output_names(files)
    if args.write_vtp:
        _refuse_output("--write-vtp", args.write_vtp, files, folder=True)
        suffix = ".vtu" if args.domain == "solid" else ".vtp"
        targets = [Path(args.write_vtp) / f"{n}{suffix}" for n in args.vtp_names.values()]
        _refuse_overwriting("--write-vtp", targets, files)
    for outcome in mesh_outcomes(args, files, _compute):
        if not outcome.ok:
            _failed(failures, outcome)
            continue
        spec, path = outcome.result, outcome.path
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
            "domain": args.domain,
            **({"anisotropy": args.anisotropy.settings()} if args.anisotropy else {}),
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


def add_options(p) -> None:
    add_meshes(p)
    add_solver(p)
    add_output(p, "gps.csv", folder=False, what="one row per mesh, .csv or .npz")
    add_boundary(p)
    add_domain(p)
    add_write_vtp(
        p,
        "<name>.vtp: each mesh with point arrays phi_1..k and gps_embedding_1..k "
        "(with --domain solid <name>.vtu: the tetrahedra with them)",
    )
    add_jobs(p)
    p.set_defaults(func=run)
