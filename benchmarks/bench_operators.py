"""The anisotropic operator's cost: building it against the 30-pair solve, and against LaPy.

For the MyoSim bones (as they are, 1.4k-3.5k vertices) and bone phantoms of 2.6k, 10k and 41k
vertices, in one process, interleaved, ``--repeats`` times (the median is printed):

- ``laplace_beltrami(stiffness="anisotropic")`` with each curvature estimator (smoothed over the
  default length), beside the isotropic operators' build;
- ``spectrum(k=30)`` of the isotropic operator, the budget the build is held to (at most half);
- LaPy's ``Solver(aniso=1)`` (its curvature, smoothing and assembly), the peer's whole build.

    python benchmarks/bench_operators.py [--repeats 5] [--meshes ../shared/meshes/myo_sim]
"""

from __future__ import annotations

import argparse
import statistics
import time
from pathlib import Path

from carpalspec import load_mesh, spectrum
from carpalspec.phantoms import bone_phantom
from carpalspec.spectral import Anisotropy, laplace_beltrami


def timed(function) -> float:
    start = time.perf_counter()
    function()
    return time.perf_counter() - start


def bench(mesh, repeats: int) -> dict:
    import lapy

    V, F = mesh.vertices, mesh.faces
    work = {
        "isotropic build": lambda: laplace_beltrami(V, F),
        "libigl build": lambda: laplace_beltrami(V, F, stiffness="anisotropic", anisotropy=Anisotropy()),
        "tensor build": lambda: laplace_beltrami(
            V, F, stiffness="anisotropic", anisotropy=Anisotropy(estimator="tensor")
        ),
        "30-pair solve": lambda: spectrum(mesh, 30, vectors=False),
        "LaPy aniso build": lambda: lapy.Solver(lapy.TriaMesh(V, F), aniso=1.0, lump=False),
    }
    for function in work.values():  # imports and first allocations
        function()
    times = {name: [] for name in work}
    for _ in range(repeats):
        for name, function in work.items():
            times[name].append(timed(function))
    return {name: statistics.median(t) for name, t in times.items()}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--meshes", type=Path, default=Path(__file__).resolve().parents[2] / "shared/meshes/myo_sim")
    args = parser.parse_args()
    meshes = [load_mesh(p) for p in sorted(args.meshes.glob("arm_r_*.stl")) if "pisiform" not in p.name]
    meshes += [bone_phantom(1, level=level) for level in (4, 5, 6)]
    print("mesh, vertices, build (libigl / tensor) over the solve, the solve (s), LaPy's build over ours (libigl)")
    for mesh in meshes:
        t = bench(mesh, args.repeats)
        extra = {e: t[f"{e} build"] - t["isotropic build"] for e in ("libigl", "tensor")}
        print(
            f"{mesh.name}, {mesh.n_vertices}, {extra['libigl'] / t['30-pair solve']:.2f} / "
            f"{extra['tensor'] / t['30-pair solve']:.2f}, {t['30-pair solve']:.3f}, "
            f"{t['LaPy aniso build'] / t['libigl build']:.2f}",
            flush=True,
        )


if __name__ == "__main__":
    main()
