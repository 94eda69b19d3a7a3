"""``carpalspec correspond``: each vertex of one bone's point on another bone of the same kind."""

from __future__ import annotations

import time
from pathlib import Path

from .._files import save_polydata, write_table
from ..correspondence.dense import REFINEMENTS, correspond
from .driver import _load, _refuse_output, _refuse_overwriting, _say
from .options import INPUT, add_operator, add_output, add_write_vtp, default_of


def run(args) -> int:
    from ..correspondence.dense import cycle_error
    from ..mesh import require_valid, surface_area

    files = [Path(args.source), Path(args.target)]
    out = _refuse_output("-o", args.output, files, suffixes=(".csv",))
    if args.write_vtp:
        _refuse_output("--write-vtp", args.write_vtp, files, folder=True)
        _refuse_overwriting("--write-vtp", [Path(args.write_vtp) / f"{out.stem}.vtp"], files)
    meshes = []
    for path in files:
        mesh = _load(args, path)
        require_valid(mesh)  # a defective mesh is named with its defects, never mapped silently
        meshes.append(mesh)
    mirror = {"no": False, "yes": True, "auto": None}[args.mirror]
    start = time.perf_counter()
    forward = correspond(*meshes, mirror=mirror, prealign=args.prealign, refine=args.refine, anisotropy=args.anisotropy)
    _say(
        args,
        f"{files[0].name} -> {files[1].name}: scale {forward.alignment.scale:.4g}"
        + (", mirrored" if forward.alignment.mirrored else "")
        + f", mean distance {forward.distance:.2e} sqrt(area) ({time.perf_counter() - start:.2f} s)",
    )
    if args.cycle:
        backward = correspond(
            meshes[1], meshes[0], mirror=mirror, prealign=args.prealign, refine=args.refine, anisotropy=args.anisotropy
        )
        error = cycle_error(forward, backward, meshes[0].vertices, surface_area(meshes[0]))
        _say(args, f"cycle {files[0].name} -> {files[1].name} -> {files[0].name}: mean error {error:.2e} sqrt(area)")
    write_table(out, forward.table())
    if args.write_vtp:
        vtp = Path(args.write_vtp) / f"{out.stem}.vtp"
        save_polydata(forward.polydata(meshes[0]), vtp)
    _say(args, f"wrote {out}" + (f" and {vtp}" if args.write_vtp else ""))
    return 0


def add_options(p) -> None:
    p.add_argument("source", type=INPUT, help="mesh whose vertices are mapped")
    p.add_argument("target", type=INPUT, help="mesh they are mapped onto")
    add_output(p, "map.csv", folder=False, what="source_vertex, triangle, b0, b1, b2, x, y, z")
    add_write_vtp(p, "<output stem>.vtp: the source's triangles at the mapped points")
    p.add_argument(
        "--mirror",
        choices=("no", "yes", "auto"),
        default="no",
        help="mirror the source first: no (same side), yes (left against right), auto (the better alignment) "
        "(default %(default)s)",
    )
    p.add_argument(
        "--prealign",
        choices=("axes", "none"),
        default=default_of(correspond, "prealign"),
        help="principal axes with every sign choice, or none: the meshes share a frame (default %(default)s)",
    )
    p.add_argument(
        "--refine",
        choices=REFINEMENTS,
        default=default_of(correspond, "refine"),
        help="closest points after alignment, points along the source's normals (keeps a local feature's "
        "height), or the ZoomOut functional-map point map (default %(default)s)",
    )
    p.add_argument(
        "--cycle",
        action="store_true",
        help="also map target -> source and report the cycle error source -> target -> source",
    )
    p.add_argument("--repair", action="store_true", help="repair each mesh first (carpalspec.repair)")
    add_operator(p)
    p.set_defaults(func=run)
