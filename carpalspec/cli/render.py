"""``carpalspec render``: a PNG per bone of reconstructions and eigenfunctions (paper fig. 2)."""

from __future__ import annotations

from ..errors import CarpalspecError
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
from .options import _index_list, add_boundary, add_meshes, add_solver


def run(args) -> int:
    from ..spectral.reconstruct import eigenbasis
    from ..viz.render import render_bone

    failures = []
    files = _mesh_files(args.meshes)
    out = _refuse_output("-o", args.output, files, folder=True)
    names = _output_names(files)
    _refuse_overwriting("render", [out / f"{n}.{x}" for n in names.values() for x in ("png", "vtp")], files)
    K = max(max(args.modes) + 1, max(args.recon))
    for path in _each_mesh(args, files):
        try:
            mesh = _load(args, path)
            basis = eigenbasis(mesh, K, boundary=args.boundary, **_spectrum_options(args))
            render_bone(basis, out / f"{names[path]}.png", modes=args.modes, recon=args.recon, title=path.name)
            if args.write_vtp:
                basis.write_vtp(out / f"{names[path]}.vtp")
        except (CarpalspecError, ValueError) as exc:
            _failure(args, failures, path, exc)
    _write_failures(out / "render.csv", failures)
    _say(args, f"wrote {len(files) - len(failures)} images to {out}")
    return 1 if failures else 0


def add_parser(sub, common) -> None:
    p = sub.add_parser(
        "render", parents=[common], help="PNG per bone: reconstructions and eigenfunctions (paper fig. 2)"
    )
    add_meshes(p)
    add_solver(p, k=False)
    p.add_argument(
        "--modes", type=_index_list, default=(1, 2, 3, 4), help="eigenfunctions to show, e.g. 1-4 (default) or 1-12"
    )
    p.add_argument(
        "--recon", type=_index_list, default=(5, 20, 50), help="reconstructions from k eigenfunctions (default 5,20,50)"
    )
    p.add_argument("-o", "--output", default="renders", help="output folder (default renders/)")
    p.add_argument(
        "--write-vtp",
        action="store_true",
        help="also write <name>.vtp beside each PNG, with point arrays phi_i (ParaView / 3D Slicer)",
    )
    add_boundary(p)
    p.set_defaults(func=run)
