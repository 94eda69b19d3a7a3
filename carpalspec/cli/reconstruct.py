"""``carpalspec reconstruct``: NMSE of the surface rebuilt from the first k eigenfunctions (paper fig. 3)."""

from __future__ import annotations

from pathlib import Path

from .._files import write_csv
from ..io import save_mesh
from ..spectral.reconstruct import eigenbasis
from .driver import (
    _failed,
    _load,
    _mesh_files,
    _output_names,
    _refuse_output,
    _refuse_overwriting,
    _say,
    _spectrum_options,
    _usage_error,
    _write_failures,
    mesh_outcomes,
)
from .options import (
    MAX_EIGENPAIRS,
    OUTPUT_FOLDER,
    OUTPUT_TABLE,
    _at_least,
    _index_list,
    add_boundary,
    add_jobs,
    add_meshes,
    add_output,
    add_renamed,
    add_solver,
    default_of,
)


def _compute(args, path: Path):
    """One mesh's NMSE curve, and its rebuilt surfaces written: in a worker process with ``--jobs``."""
    basis = eigenbasis(_load(args, path), args.eigenfunctions, boundary=args.boundary, **_spectrum_options(args))
    written = []
    for k in args.write_k or ():
        target = Path(args.write_dir) / f"{args.names[path]}_k{k}.{args.format}"
        if args.format == "vtp":  # the rebuilt surface carrying the eigenfunctions
            basis.write_vtp(target, k=k)
        else:
            save_mesh(target, basis.reconstruct_mesh(k))
        written.append(target)
    return basis.reconstruction_error(), written


def run(args) -> int:
    from ..spectral.reconstruct import fewest_eigenfunctions
    from ..viz.curves import plot_reconstruction_curves
    from ..viz.figure import FIGURE_FORMATS

    if args.write_k and max(args.write_k) > args.eigenfunctions:
        _usage_error(f"--write-k {max(args.write_k)} exceeds --eigenfunctions {args.eigenfunctions}")
    rows, failures, curves = [], [], {}
    files = _mesh_files(args.meshes)
    out = _refuse_output("-o", args.output, files)
    if args.plot:
        _refuse_output("--plot", args.plot, files, suffixes=tuple(f".{f}" for f in FIGURE_FORMATS))
    args.names = _output_names(files)
    if args.write_k:
        _refuse_output("--write-dir", args.write_dir, files, folder=True)
        targets = [Path(args.write_dir) / f"{n}_k{k}.{args.format}" for n in args.names.values() for k in args.write_k]
        _refuse_overwriting("--write-k", targets, files)
    for outcome in mesh_outcomes(args, files, _compute):
        if not outcome.ok:
            _failed(failures, outcome)
            continue
        (curve, written), path = outcome.result, outcome.path
        curves[args.names[path]] = curve
        rows += [{"mesh": str(path), "k": k, "nmse": repr(float(e))} for k, e in enumerate(curve, 1)]
        write_csv(out, rows, ["mesh", "k", "nmse"])
        k = fewest_eigenfunctions(curve)
        print(f"{path}: NMSE {curve[-1]:.3g} at k={len(curve)}; below 1% from k = {k if k else '> ' + str(len(curve))}")
        for target in written:
            _say(args, f"wrote {target}")
    _write_failures(out, failures)
    if args.plot and curves:
        plot_reconstruction_curves(curves, args.plot)
        _say(args, f"wrote {args.plot}")
    return 1 if failures else 0


def add_options(p) -> None:
    add_meshes(p)
    add_solver(p, k=False)
    p.add_argument(
        "--eigenfunctions",
        type=_at_least(2, MAX_EIGENPAIRS),
        default=default_of(eigenbasis, "K"),
        metavar="K",
        help="largest number of eigenfunctions, the constant one included (the paper's k; default %(default)s)",
    )
    add_renamed(p, "-K", "--eigenfunctions")
    add_output(p, "recon.csv", folder=False, what="CSV of mesh, k, nmse")
    p.add_argument(
        "--plot",
        metavar="FIGURE",
        type=OUTPUT_TABLE,
        help="also plot all curves on one log-scale figure (.png, .pdf or .svg, 300 dpi)",
    )
    p.add_argument(
        "--write-k",
        type=_index_list,
        metavar="K,...",
        help="write the surfaces rebuilt from these k (PLY, or VTP with the eigenfunctions)",
    )
    p.add_argument(
        "--write-dir", default=".", metavar="DIR", type=OUTPUT_FOLDER, help="folder for --write-k (default %(default)s)"
    )
    p.add_argument(
        "--format",
        choices=("ply", "vtp"),
        default="ply",
        help="file format of --write-k: ply, or vtp with point arrays phi_i (default %(default)s)",
    )
    add_boundary(p)
    add_jobs(p)
    p.set_defaults(func=run)
