"""``carpalspec reconstruct``: NMSE of the surface rebuilt from the first k eigenfunctions (paper fig. 3)."""

from __future__ import annotations

from pathlib import Path

from .._files import write_csv
from ..errors import CarpalspecError
from ..io import save_mesh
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
    _usage_error,
    _write_failures,
)
from .options import _at_least, _index_list, add_boundary, add_meshes, add_solver


def run(args) -> int:
    from ..spectral.reconstruct import eigenbasis
    from ..viz.plots import fewest_eigenfunctions, plot_reconstruction_curves

    if args.write_k and max(args.write_k) > args.K:
        _usage_error(f"--write-k {max(args.write_k)} exceeds -K {args.K}")
    rows, failures, curves = [], [], {}
    files = _mesh_files(args.meshes)
    out = _refuse_output("-o", args.output, files)
    if args.plot:
        _refuse_output("--plot", args.plot, files, suffixes=(".png",))
    names = _output_names(files)
    if args.write_k:
        _refuse_output("--write-dir", args.write_dir, files, folder=True)
        _refuse_overwriting(
            "--write-k",
            [Path(args.write_dir) / f"{n}_k{k}.{args.format}" for n in names.values() for k in args.write_k],
            files,
        )
    for path in _each_mesh(args, files):
        try:
            mesh = _load(args, path)
            basis = eigenbasis(mesh, args.K, boundary=args.boundary, **_spectrum_options(args))
        except (CarpalspecError, ValueError) as exc:
            _failure(args, failures, path, exc)
            continue
        curve = basis.reconstruction_error()
        curves[names[path]] = curve
        rows += [{"mesh": str(path), "k": k, "nmse": repr(float(e))} for k, e in enumerate(curve, 1)]
        write_csv(out, rows, ["mesh", "k", "nmse"])
        k = fewest_eigenfunctions(curve)
        print(f"{path}: NMSE {curve[-1]:.3g} at k={len(curve)}; below 1% from k = {k if k else '> ' + str(len(curve))}")
        for k in args.write_k or ():
            target = Path(args.write_dir) / f"{names[path]}_k{k}.{args.format}"
            if args.format == "vtp":  # the rebuilt surface carrying the eigenfunctions
                basis.write_vtp(target, k=k)
            else:
                save_mesh(target, basis.reconstruct_mesh(k))
            _say(args, f"wrote {target}")
    _write_failures(out, failures)
    if args.plot and curves:
        plot_reconstruction_curves(curves, args.plot)
        _say(args, f"wrote {args.plot}")
    return 1 if failures else 0


def add_parser(sub, common) -> None:
    p = sub.add_parser(
        "reconstruct",
        parents=[common],
        help="NMSE of the surface rebuilt from the first k eigenfunctions (paper fig. 3)",
    )
    add_meshes(p)
    add_solver(p, k=False)
    p.add_argument(
        "-K", type=_at_least(2), default=100, help="largest number of eigenfunctions, zero mode included (default 100)"
    )
    p.add_argument("-o", "--output", default="recon.csv", help="CSV of mesh, k, nmse (default recon.csv)")
    p.add_argument("--plot", metavar="PNG", help="also plot all curves on one log-scale figure")
    p.add_argument(
        "--write-k",
        type=_index_list,
        metavar="K,...",
        help="write the surfaces rebuilt from these k (PLY, or VTP with the eigenfunctions)",
    )
    p.add_argument("--write-dir", default=".", metavar="DIR", help="folder for --write-k (default .)")
    p.add_argument(
        "--format",
        choices=("ply", "vtp"),
        default="ply",
        help="file format of --write-k: ply (default) or vtp (with point arrays phi_i)",
    )
    add_boundary(p)
    p.set_defaults(func=run)
