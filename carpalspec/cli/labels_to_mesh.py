"""``carpalspec labels-to-mesh``: one closed surface per label of segmentation volumes."""

from __future__ import annotations

import sys
import time

import numpy as np

from .._files import RunNames, begin_marked_run, end_marked_run, folder_lock, remove, write_csv, writing_into
from ..errors import CarpalspecError, MeshingError
from ..io import save_mesh
from ..volumes import DEFAULT_TARGET_VERTICES
from .driver import _failure, _labels_option, _refuse_output, _say, _volume_files
from .options import INPUT, MAX_VERTICES, _at_least, _fraction, add_labels, add_output

_SPACES = {"file": None, "ras": "RAS", "lps": "LPS"}  # --space: None keeps each file's own frame


def run(args) -> int:
    from ..volumes.read import volume_stem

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
    with writing_into(out), folder_lock(out, LOCK_NAME, "labels-to-mesh run"):
        # One name per surface, unique across the run: two images of one stem, or the image w with
        # label a_b and the image w_a with label b, never share a file.
        names = RunNames(reserved=("meshing.csv", "meshing_failures.csv", LOCK_NAME, INCOMPLETE_NAME))
        if begin_marked_run(out, INCOMPLETE_NAME, args.command_line, finished=("meshing.csv",)):
            print(f"carpalspec: {out} holds a labels-to-mesh run that stopped before its end; meshing.csv lists "
                  "this run's surfaces only", file=sys.stderr)  # fmt: skip
        for i, path in enumerate(images, 1):
            start = time.perf_counter()
            written = _mesh_image(args, path, volume_stem(path), labels, out, rows, failures, names)
            _say(args, f"[{i}/{len(images)}] {path}: {written} surfaces ({time.perf_counter() - start:.1f} s)")
        if not failures:  # an earlier run's failures never describe this one
            remove(out / "meshing_failures.csv")
        end_marked_run(out, INCOMPLETE_NAME)
    print(
        (f"wrote {len(rows)} surfaces and meshing.csv to {out}" if rows else f"wrote no surface to {out}")
        + (f"; {len(failures)} failed (images or labels; see meshing_failures.csv)" if failures else "")
    )
    return 1 if failures else 0


LOCK_NAME = ".carpalspec-labels-to-mesh.lock"
INCOMPLETE_NAME = "meshing.incomplete.json"  # a run in progress, or one that stopped before its end


def _mesh_image(args, path, stem: str, labels, out, rows: list, failures: list, names: RunNames) -> int:
    """Every label of one image: a surface file and a ``meshing.csv`` row each, or a failure row
    (a label that cannot be meshed does not cost the others theirs). Returns the surfaces written."""
    from ..volumes.meshing import default_labels, overlap_depths, surface_of_label, with_overlap
    from ..volumes.read import read_label_volume

    try:
        volume = read_label_volume(path)
    except CarpalspecError as exc:
        _failure(args, failures, path, exc)
        write_csv(out / "meshing_failures.csv", failures, ["mesh", "error", "reason"])
        return 0
    present = [int(v) for v in np.unique(volume.labels) if v != 0]
    wanted = default_labels(volume, present) if labels is None else labels
    if not wanted:
        _failure(args, failures, path, MeshingError(f"{path}: the volume holds no label (every voxel is 0)"))
    written, earlier = 0, []  # (surface, its row) of this image: a later label may touch it
    for value, bone in wanted.items():
        try:
            if value not in present:
                raise MeshingError(f"{path}: label {value} ({bone}) is not in the volume "
                                   f"(it holds {', '.join(map(str, present)) or 'no labels'})")  # fmt: skip
            surface = surface_of_label(volume, value, bone, target_vertices=args.target_vertices,
                                       edge_length=args.edge_length, space=_SPACES[args.space])  # fmt: skip
        except CarpalspecError as exc:
            _failure(args, failures, f"{path} [{bone}]", exc)
            continue
        for i, (other, row) in enumerate(earlier):
            into, back = overlap_depths(volume, surface, other)
            surface, other = with_overlap(surface, other.bone, into), with_overlap(other, bone, back)
            row.update(other.row)  # its row already in meshing.csv: rewritten below
            earlier[i] = (other, row)
            if back > 0:
                print(f"carpalspec: {path} [{other.bone}]: {other.notes[-1]}", file=sys.stderr, flush=True)
        target = out / names.claim(f"{stem}_{bone}", f".{args.format}")
        save_mesh(target, surface.mesh)
        rows.append({**surface.row, "mesh": target.name})
        earlier.append((surface, rows[-1]))
        written += 1
        for note in surface.notes:
            print(f"carpalspec: {path} [{surface.bone}]: {note}", file=sys.stderr, flush=True)
        write_csv(out / "meshing.csv", rows)  # after each surface: an interrupt loses nothing
    if failures:
        write_csv(out / "meshing_failures.csv", failures, ["mesh", "error", "reason"])
    return written


def add_options(p) -> None:
    p.add_argument(
        "images",
        nargs="+",
        type=INPUT,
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
        type=_at_least(100, MAX_VERTICES),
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
    p.add_argument(
        "--space",
        choices=tuple(_SPACES),
        default="file",
        help="world frame of the surfaces: the file's own (NIfTI RAS, NRRD its 'space', MetaImage LPS), "
        "ras or lps; written into each mesh as 3D Slicer tags it, and into meshing.csv (default %(default)s)",
    )
    add_output(p, None, folder=True, what="<image stem>_<bone>.vtp per surface and meshing.csv", required=True)
    p.set_defaults(func=run)
