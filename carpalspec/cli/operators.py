"""``carpalspec operators``: the isotropic and anisotropic operators compared on the user's meshes."""

from __future__ import annotations

import argparse
import re
from pathlib import Path

from .._files import atomic_write, synthetic_output, write_table
from .driver import _failed, _load, _mesh_files, _refuse_output, _say, _usage_error, _write_failures, mesh_outcomes
from .options import INPUT, MAX_EIGENPAIRS, _at_least, _number, add_jobs, add_meshes, add_output


def _compute(args, path: Path):
    """One mesh under every operator: in a worker process with ``--jobs``."""
    from ..sensitivity.operators import mesh_operators, operator_grid

    return mesh_operators(_load(args, path), operator_grid(args.alphas), k=args.k, eigenfunctions=args.eigenfunctions)


def file_label(path: Path) -> str:
    """A mesh's label from its file name: the first word of it that names a bone, else the whole stem."""
    from ..study.cohort import CohortError, canonical_bone

    for word in re.split(r"[^0-9A-Za-z]+", path.stem):
        try:
            return canonical_bone(word)
        except CohortError:
            continue
    return path.stem


def _group_labels(args, files) -> dict:
    """``{path: label}`` from ``--groups`` (columns mesh, group; mesh a file's name or stem)."""
    import pandas as pd

    from .._files import read_regular

    try:
        import io

        table = pd.read_csv(io.BytesIO(read_regular(args.groups, what="the groups table")), dtype=str)
    except (ValueError, OSError) as exc:
        _usage_error(f"--groups {args.groups}: {exc}")
    if not {"mesh", "group"} <= set(table.columns):
        _usage_error(f"--groups {args.groups}: needs the columns mesh and group, has {', '.join(table.columns)}")
    groups = dict(zip(table["mesh"].astype(str), table["group"].astype(str)))
    labels = {path: groups.get(path.name, groups.get(path.stem)) for path in files}
    missing = [str(path) for path, label in labels.items() if label is None]
    if missing:
        _usage_error(f"--groups {args.groups} gives no group for {', '.join(missing[:5])}")
    return labels


def run(args) -> int:

    from ..sensitivity.operators import ESTIMATOR_VARIANTS, operator_grid, summarise, verdict
    from ..viz.operators import plot_operators

    files = _mesh_files(args.meshes)
    out = _refuse_output("-o", args.output, files, folder=True)
    labels = _group_labels(args, files) if args.groups else {path: file_label(path) for path in files}
    grid = operator_grid(args.alphas)
    _say(args, f"{len(grid)} operators on each mesh: " + ", ".join(grid))
    results, kept, failures = [], [], []
    for outcome in mesh_outcomes(args, files, _compute):
        if outcome.ok:
            results.append(outcome.result)
            kept.append(outcome.path)
        else:
            _failed(failures, outcome)
    _write_failures(out / "operators.csv", failures)
    if len(results) < 2:
        _say(args, "fewer than two meshes computed: nothing to compare")
        return 1
    names = [labels[path] for path in kept]
    nmse, spectra, variants = _tables(kept, names, results)
    summary = summarise(results, names, grid, k=args.k)
    write_table(out / "operators_summary.csv", summary)
    write_table(out / "operators_nmse.csv", nmse)
    write_table(out / "operators_spectra.csv", spectra)
    if len(variants):
        write_table(out / "operators_estimator.csv", variants)
    kind = f"groups from {args.groups}" if args.groups else "bones named in the file names"
    text = verdict(summary, n_meshes=len(results), label_kind=kind)
    if synthetic_output():
        text = (
            "**SYNTHETIC DATA.** These meshes are generated phantoms: the verdict describes them, not bones.\n\n" + text
        )
    text += f"\nEstimator variants: {', '.join(ESTIMATOR_VARIANTS)}. Command: `{args.command_line}`\n"
    with atomic_write(out / "verdict.md") as handle:
        handle.write(text)
    plot_operators(summary, nmse, out / "operators.png")
    print(text)
    _say(
        args,
        f"wrote operators_summary.csv, operators_nmse.csv, operators_spectra.csv, operators.png, verdict.md to {out}",
    )
    return 1 if failures else 0


def _tables(paths, labels, results):
    """``(nmse, spectra, estimator variants)`` DataFrames, a row per mesh and operator (and variant)."""
    import pandas as pd

    def scaled(values):
        return {f"lambda_area_{i}": float(x) for i, x in enumerate(values, 1)}

    nmse = pd.DataFrame(
        [{"mesh": str(path), "operator": op, "eigenfunctions": i, "nmse": float(x)}
         for path, r in zip(paths, results) for op, curve in r.nmse.items() for i, x in enumerate(curve, 1)]
    )  # fmt: skip
    spectra = pd.DataFrame(
        [{"mesh": str(path), "label": label, "operator": op, **scaled(v)}
         for path, label, r in zip(paths, labels, results) for op, v in r.scaled.items()]
    )  # fmt: skip
    variants = pd.DataFrame(
        [{"mesh": str(path), "operator": op, "variant": variant, **scaled(v)}
         for path, r in zip(paths, results) for (op, variant), v in r.variants.items()]
    )  # fmt: skip
    return nmse, spectra, variants


def _alpha_list(text: str) -> tuple[float, ...]:
    values = tuple(_number(x, float, 0, 1e6, open_lo=True) for x in text.split(","))
    if len(set(values)) != len(values):
        raise argparse.ArgumentTypeError(f"each alpha once, got {text}")
    return values


def add_options(p) -> None:
    from ..sensitivity.operators import DEFAULT_ALPHAS

    add_meshes(p)
    add_output(p, "operators", folder=True, what="the summary, the curves, the figure and the verdict")
    p.add_argument(
        "-k", type=_at_least(1, MAX_EIGENPAIRS), default=30, help="GPS coordinates compared (default %(default)s)"
    )
    p.add_argument(
        "--eigenfunctions",
        type=_at_least(2, MAX_EIGENPAIRS),
        default=100,
        help="eigenfunctions of the reconstruction curves, the constant included (default %(default)s)",
    )
    p.add_argument(
        "--alphas",
        type=_alpha_list,
        default=DEFAULT_ALPHAS,
        metavar="A,B,...",
        help="strengths of both anisotropic forms, each > 0 (default "
        + ",".join(f"{a:g}" for a in DEFAULT_ALPHAS)
        + ")",
    )
    p.add_argument("--groups", type=INPUT, metavar="CSV", help="labels to separate: a table with columns mesh, group "
                   "(default: the bone each file name names)")  # fmt: skip
    p.add_argument("--repair", action="store_true", help="repair each mesh first (carpalspec.repair)")
    add_jobs(p)
    p.set_defaults(func=run)
