"""``carpalspec labels-to-mesh``: one closed surface per label of segmentation volumes."""

from __future__ import annotations

import sys
import time

from .._files import write_csv
from ..errors import CarpalspecError
from ..io import save_mesh
from ..volumes import DEFAULT_TARGET_VERTICES
from .driver import _failure, _labels_option, _refuse_output, _say, _volume_files
from .options import _at_least, _fraction, add_labels, add_output


def run(args) -> int:
    from ..volumes.meshing import label_surfaces
    from ..volumes.read import read_label_volume, volume_stem

    images = _volume_files(args.images)
    out = _refuse_output("-o", args.output, images, folder=True)
    labels = _labels_option(args)
    if args.edge_length is None:
        target = args.target_vertices or DEFAULT_TARGET_VERTICES
        _say(
            args,
            f"meshing at {target} vertices per surface"
            + (
                ""
                if args.target_vertices
                else " (the default: its tessellation error is a ninth or less of a one-voxel boundary shift's; README)"
            ),
        )
    else:
        _say(args, f"meshing at edge length {args.edge_length:g} mm")
    rows, failures = [], []
    out.mkdir(parents=True, exist_ok=True)
    for i, path in enumerate(images, 1):
        start = time.perf_counter()
        try:
            volume = read_label_volume(path)
            surfaces = label_surfaces(
                volume, labels, target_vertices=args.target_vertices, edge_length=args.edge_length
            )
        except CarpalspecError as exc:
            _failure(args, failures, path, exc)
            write_csv(out / "meshing_failures.csv", failures, ["mesh", "error", "reason"])
            continue
        for surface in surfaces:
            target = out / f"{volume_stem(path)}_{surface.bone}.{args.format}"
            save_mesh(target, surface.mesh)
            rows.append({**surface.row, "mesh": target.name})
            for note in surface.notes:
                print(f"carpalspec: {path} [{surface.bone}]: {note}", file=sys.stderr, flush=True)
            write_csv(out / "meshing.csv", rows)  # after each surface: an interrupt loses nothing
        _say(args, f"[{i}/{len(images)}] {path}: {len(surfaces)} surfaces ({time.perf_counter() - start:.1f} s)")
    print(
        f"wrote {len(rows)} surfaces and meshing.csv to {out}"
        + (f"; {len(failures)} images failed (see meshing_failures.csv)" if failures else "")
    )
    return 1 if failures else 0


def add_parser(sub, common) -> None:
    p = sub.add_parser(
        "labels-to-mesh",
        parents=[common],
        help="one closed surface per label of segmentation volumes (NIfTI, NRRD, MetaImage)",
    )
    p.add_argument(
        "images",
        nargs="+",
        metavar="IMAGE",
        help="label volumes (.nii .nii.gz .nrrd .seg.nrrd .mha .mhd) or folders of them",
    )
    add_labels(
        p,
        "labels to mesh and their bone names, e.g. 2=trapezium,3=scaphoid (default: every "
        "non-zero label, named by the file's segment names or label<N>)",
    )
    size = p.add_mutually_exclusive_group()
    size.add_argument(
        "--target-vertices",
        type=_at_least(100),
        metavar="N",
        help=f"vertices per surface, >= 100 (default {DEFAULT_TARGET_VERTICES})",
    )
    size.add_argument(
        "--edge-length",
        type=_fraction(0.0, 1e3, open_lo=True),
        metavar="MM",
        help="mean edge length in mm, in (0, 1000]",
    )
    p.add_argument("--format", choices=("vtp", "ply"), default="vtp", help="mesh files written (default %(default)s)")
    add_output(p, None, folder=True, what="<image stem>_<bone>.vtp per surface and meshing.csv", required=True)
    p.set_defaults(func=run)
