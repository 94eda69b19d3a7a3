"""Shape-model benchmark: the cost of each step ``study --local`` adds after the correspondence, on one
cell of phantom hamates (the template sphere's 2,562 vertices), against the cell's own maps.

Steps, each the median of ``--repeats`` runs: the cell itself (correspondences, superimposition,
per-vertex tests with ``--permutations`` relabellings, matched modes: the baseline), shape modes of
the three spaces, the model's quality, Fisher's discriminant, the distance maps and their tests, one
covariate's map, and a joint space to a copy of the bone moved beside it.

    python benchmarks/shape_models.py [--subjects 10] [--permutations 1000] [--repeats 3]
"""

from __future__ import annotations

import argparse
import statistics
import tempfile
import time
from pathlib import Path

import numpy as np


def timed(function, repeats: int) -> float:
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        function()
        times.append(time.perf_counter() - start)
    return statistics.median(times)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--subjects", type=int, default=10, help="per group")
    parser.add_argument("--permutations", type=int, default=1000)
    parser.add_argument("--repeats", type=int, default=3)
    args = parser.parse_args()

    from carpalspec.correspondence import (
        covariate_map,
        distances_to_mean,
        fisher_discriminant,
        joint_space,
        model_quality,
        shape_modes,
        vertex_tests,
    )
    from carpalspec.mesh import vertex_areas
    from carpalspec.phantoms import write_phantom_cohort
    from carpalspec.study.batch import GpsParameters, iter_gps
    from carpalspec.study.cohort import cohort_from_manifest
    from carpalspec.study.local import local_cell

    folder = Path(tempfile.mkdtemp(prefix="carpalspec-bench-"))
    manifest = write_phantom_cohort(
        folder, n_per_group=args.subjects, bones=("hamate",), sides=("right",), shape_effect=0.0, local_effect=0.2
    )
    params = GpsParameters(k=20)
    rows = [r.table_row() for r in iter_gps(cohort_from_manifest(manifest).rows, params)]
    cell = None

    def baseline():
        nonlocal cell
        cell = local_cell(
            rows, params, groups=("female", "male"), n_coordinates=10, prealign="none", n_permutations=args.permutations
        )

    results = {"the cell's maps (baseline)": timed(baseline, 1)}
    aligned, mean, faces = cell.shape.aligned, cell.shape.mean, cell.faces
    code = np.array([g == "male" for g in cell.subject_groups], dtype=int)
    gps = np.array([[float(r[f"gps_{i}"]) for i in range(1, 11)] for r in rows])
    areas = vertex_areas(mean, faces)
    distances = distances_to_mean(aligned, mean, faces)
    age = np.array([float(r["age"]) for r in rows])
    beside = [(p + [2.2 * np.ptp(p[:, 0]), 0, 0], faces) for p in cell.positions]
    steps = {
        "shape modes (shape, form, GPS)": lambda: [shape_modes(x) for x in (aligned, cell.sized.aligned, gps)],
        "model quality (shape and form)": lambda: [model_quality(x) for x in (aligned, cell.sized.aligned)],
        "discriminant": lambda: fisher_discriminant(aligned, code, n_permutations=args.permutations),
        "distances to the mean": lambda: distances_to_mean(aligned, mean, faces),
        "distance map tests": lambda: vertex_tests(
            distances, aligned - mean, code, faces, areas, n_permutations=args.permutations
        ),
        "one covariate's map": lambda: covariate_map(
            cell.displacement, age, group=code, positions=aligned, n_permutations=args.permutations
        ),
        "joint space (distances)": lambda: joint_space(cell.positions, beside),
    }
    for name, step in steps.items():
        results[name] = timed(step, args.repeats)
    base = results["the cell's maps (baseline)"]
    print(f"{2 * args.subjects} subjects, {len(mean)} vertices, {args.permutations} relabellings")
    print(f"{'step':34s} {'seconds':>8s} {'of the baseline':>16s}")
    for name, seconds in results.items():
        print(f"{name:34s} {seconds:8.3f} {seconds / base:16.2f}")


if __name__ == "__main__":
    main()
