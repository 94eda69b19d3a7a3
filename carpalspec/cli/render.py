"""``carpalspec render``: a PNG per bone of reconstructions and eigenfunctions (paper fig. 2)."""

from __future__ import annotations

from pathlib import Path

from ..spectral.reconstruct import eigenbasis
from ..viz.render import render_bone
from .driver import (
    _failed,
    _load,
    _mesh_files,
    _output_names,
    _refuse_output,
    _refuse_overwriting,
    _say,
    _spectrum_options,
    _write_failures,
    mesh_outcomes,
)
from .options import _index_list, add_boundary, add_jobs, add_meshes, add_output, add_solver, add_write_vtp, default_of


def _compute(args, path: Path):
    """One mesh's figure (and ``.vtp``): in a worker process with ``--jobs``."""
    basis = eigenbasis(_load(args, path), args.eigenfunctions, boundary=args.boundary, **_spectrum_options(args))
    render_bone(basis, args.out / f"{args.names[path]}.png", modes=args.modes, recon=args.recon, title=path.name)
    if args.write_vtp:
        basis.write_vtp(Path(args.write_vtp) / f"{args.names[path]}.vtp")


def run(args) -> int:
    failures = []
    files = _mesh_files(args.meshes)
    args.out = _refuse_output("-o", args.output, files, folder=True)
    args.names = _output_names(files)
    _refuse_overwriting("render", [args.out / f"{n}.png" for n in args.names.values()], files)
    if args.write_vtp:
        _refuse_output("--write-vtp", args.write_vtp, files, folder=True)
        _refuse_overwriting("--write-vtp", [Path(args.write_vtp) / f"{n}.vtp" for n in args.names.values()], files)
    args.eigenfunctions = max(max(args.modes) + 1, max(args.recon))
    for outcome in mesh_outcomes(args, files, _compute):
        if not outcome.ok:
            _failed(failures, outcome)
    _write_failures(args.out / "render.csv", failures)
    _say(args, f"wrote {len(files) - len(failures)} images to {args.out}")
    return 1 if failures else 0


def add_options(p) -> None:
    add_meshes(p)
    add_solver(p, k=False)
    p.add_argument(
        "--modes",
        type=_index_list,
        default=default_of(render_bone, "modes"),
        help="eigenfunctions to show, e.g. 1-4 or 1-12 (default "
        + ",".join(map(str, default_of(render_bone, "modes")))
        + ")",
    )
    p.add_argument(
        "--recon",
        type=_index_list,
        default=default_of(render_bone, "recon"),
        help="reconstructions from k eigenfunctions, the constant one included (default "
        + ",".join(map(str, default_of(render_bone, "recon")))
        + ")",
    )
    add_output(p, "renders", folder=True, what="<name>.png per mesh")
    add_write_vtp(p, "<name>.vtp: each mesh with point arrays phi_i")
    add_boundary(p)
    add_jobs(p)
    p.set_defaults(func=run)
