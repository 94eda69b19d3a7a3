"""``carpalspec invariance``: the paper's scale, rotation and translation experiment."""

from __future__ import annotations

import numpy as np

from .._files import write_csv
from ..errors import CarpalspecError
from .driver import _each_mesh, _failure, _load, _mesh_files, _refuse_output, _spectrum_options, _write_failures
from .options import add_meshes, add_solver


def run(args) -> int:
    from ..sensitivity.invariance import invariance_experiment

    rows, failures = [], []
    files = _mesh_files(args.meshes)
    out = _refuse_output("-o", args.output, files)
    for path in _each_mesh(args, files):
        try:
            mesh = _load(args, path)
            result = invariance_experiment(mesh, args.k, units=args.units, **_spectrum_options(args))
        except (CarpalspecError, ValueError) as exc:
            _failure(args, failures, path, exc)
            continue
        rows += [r.__dict__ for r in result]
        write_csv(out, rows)
        errors = np.array([r.nmse for r in result])
        print(f"{path}: NMSE mean {errors.mean():.3g}, max {errors.max():.3g} over {len(errors)} copies")
    _write_failures(out, failures)
    if rows:
        print(f"all meshes: mean NMSE {np.mean([r['nmse'] for r in rows]):.3g} (paper, section 3.2: 5e-5)")
    return 1 if failures else 0


def add_parser(sub, common) -> None:
    p = sub.add_parser("invariance", parents=[common], help="the paper's scale/rotation/translation experiment")
    add_meshes(p)
    add_solver(p)
    p.add_argument("-o", "--output", default="invariance.csv")
    p.add_argument(
        "--units",
        choices=("auto", "mm", "m"),
        default="auto",
        help="length unit of the meshes, for the mm translations (default: guessed)",
    )
    p.set_defaults(func=run)
