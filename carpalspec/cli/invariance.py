"""``carpalspec invariance``: the paper's scale, rotation and translation experiment."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from .._files import write_csv
from ..sensitivity.invariance import invariance_experiment
from .driver import _domain_options, _failed, _load, _mesh_files, _refuse_output, _write_failures, mesh_outcomes
from .options import add_domain, add_jobs, add_meshes, add_output, add_solver, default_of


def _compute(args, path: Path):
    """One mesh's transformed copies against it: in a worker process with ``--jobs``."""
    return invariance_experiment(_load(args, path), args.k, units=args.units, **_domain_options(args))


def run(args) -> int:
    rows, failures = [], []
    files = _mesh_files(args.meshes)
    out = _refuse_output("-o", args.output, files)
    for outcome in mesh_outcomes(args, files, _compute):
        if not outcome.ok:
            _failed(failures, outcome)
            continue
        rows += [r.__dict__ for r in outcome.result]
        write_csv(out, rows)
        errors = np.array([r.nmse for r in outcome.result])
        print(f"{outcome.path}: NMSE mean {errors.mean():.3g}, max {errors.max():.3g} over {len(errors)} copies")
    _write_failures(out, failures)
    if rows:
        print(f"all meshes: mean NMSE {np.mean([r['nmse'] for r in rows]):.3g} (paper, section 3.2: 5e-5)")
    return 1 if failures else 0


def add_options(p) -> None:
    add_meshes(p)
    add_solver(p)
    add_domain(p)
    add_output(p, "invariance.csv", folder=False, what="one row per transformed copy")
    p.add_argument(
        "--units",
        choices=("auto", "mm", "m"),
        default=default_of(invariance_experiment, "units"),
        help="length unit of the meshes, for the mm translations; auto: guessed from the size (default %(default)s)",
    )
    add_jobs(p)
    p.set_defaults(func=run)
