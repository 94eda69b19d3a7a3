"""Eigensolver benchmark: carpalspec vs LaPy vs plain scipy eigsh (SuperLU), interleaved.

30 non-trivial eigenpairs (31 with the zero mode) of the linear-FEM
Laplace-Beltrami operator (cotan stiffness, consistent mass) on bone meshes
of ~15k, ~21k, 25k and ~62k vertices: a real MyoSim first metacarpal
(../shared/meshes) refined by Loop subdivision and decimated back with
fast-simplification to the target size, or a generated bone phantom when the
shared meshes are absent. Each repetition runs the solvers one after the other
(so machine noise hits all of them alike); the table gives medians, the
per-repetition ratios' median in wall time and in CPU time (a process's CPU
time counts every thread, BLAS's included; each call is charged with the spin
its BLAS threads keep up after it, see ``SETTLE``), the largest relative eigenvalue
difference to LaPy, and peak memory, measured in one extra run per solver
(tracemalloc: Python-side allocations, which include numpy/scipy arrays but
not memory inside cholespy or SuperLU; tracemalloc slows allocation, so timed
runs go without it). ``carpalspec`` and ``carpalspec+check`` run on the BLAS's threads (``threads=None``),
``carpalspec+check, 1 thr`` is ``spectrum()`` at its default (one BLAS thread).

Then the same on CT-like meshes (``--ct``, default on): MyoSim bones (in mm) voxelised at
0.25 mm, blurred and contoured by marching cubes at levels off 0.5
(``carpalspec.phantoms.ct_like_surface``), 15k-21k vertices with sliver triangles
(smallest angles 1e-3 degrees, stiffness entries up to 3e4), as segmented CT masks give.

    python benchmarks/bench_eigensolve.py [--repeats 7] [--sizes 15600,21000,25000,62000] [--no-ct]
"""

from __future__ import annotations

import argparse
import time
import tracemalloc
from pathlib import Path

import numpy as np
from blas_kernels import describe

SHARED = Path(__file__).resolve().parents[1].parent / "shared" / "meshes" / "myo_sim"


def bench_mesh(target: int):
    import fast_simplification
    import igl

    from carpalspec import Mesh, load_mesh
    from carpalspec.phantoms import bone_phantom

    if (SHARED / "1mc.stl").is_file():
        base = load_mesh(SHARED / "1mc.stl")
        label = "1mc (MyoSim, refined)"
    else:
        base = bone_phantom(0, level=5)
        label = "synthetic bone phantom"
    V, F = np.array(base.vertices), np.array(base.faces)  # writable, C-ordered: fast_simplification's types
    while len(V) < 1.2 * target:
        V, F = igl.loop(V, F, 1)
    V, F = fast_simplification.simplify(V, F, target_reduction=1 - target / len(V))
    return Mesh(V, F, f"{label}, {len(V)} vertices")


# MyoSim bone, contour level, blur: 15k-21k vertices at 0.25 mm voxels, each with slivers.
CT_MESHES = (("lunate", 0.3, 1.0), ("scaphoid", 0.3, 1.0), ("capitate", 0.5, 0.7))


def ct_meshes():
    from carpalspec import load_mesh
    from carpalspec.phantoms import bone_phantom, ct_like_surface

    if not (SHARED / "lunate.stl").is_file():
        return [ct_like_surface(bone_phantom(0, level=4, size=11.0), voxel=0.4, level=0.3)]  # ~15k vertices
    out = []
    for bone, level, blur in CT_MESHES:
        source = load_mesh(SHARED / f"{bone}.stl")
        mm = source.with_vertices(source.vertices * 1000.0, name=f"{bone} (MyoSim)")
        out.append(ct_like_surface(mm, voxel=0.25, level=level, blur=blur))
    return out


def run_ours(mesh, k):
    """Operators and eigensolve: the same work as LaPy's Solver + eigs."""
    from carpalspec import eigensolve, laplace_beltrami

    ops = laplace_beltrami(mesh.vertices, mesh.faces)
    return eigensolve(ops.stiffness, ops.mass, k, area=ops.area, threads=None).values  # the BLAS's threads


def run_ours_checked(mesh, k):
    """The public one-call path: validation (check_mesh) + operators + eigensolve, on the BLAS's threads."""
    from carpalspec import spectrum

    return spectrum(mesh, k, threads=None).values


def run_lapy(mesh, k):
    import lapy

    values, _ = lapy.Solver(lapy.TriaMesh(mesh.vertices, mesh.faces), lump=False).eigs(k + 1)
    return np.sort(values)[1:]


def run_eigsh(mesh, k):
    import scipy.sparse.linalg as sla

    from carpalspec import laplace_beltrami

    ops = laplace_beltrami(mesh.vertices, mesh.faces)
    sigma = -1.0 / ops.area  # the same mesh-scaled shift as ours
    lu = sla.splu((ops.stiffness - sigma * ops.mass).tocsc())
    op = sla.LinearOperator(ops.stiffness.shape, matvec=lu.solve, dtype=float)
    values = sla.eigsh(
        ops.stiffness,
        k + 1,
        ops.mass,
        sigma=sigma,
        OPinv=op,
        v0=np.random.default_rng(0).standard_normal(ops.stiffness.shape[0]),
    )[0]
    return np.sort(values)[1:]


def run_ours_one_thread(mesh, k):
    """``spectrum()`` at its default: one BLAS thread."""
    from carpalspec import spectrum

    return spectrum(mesh, k).values


SOLVERS = {
    "carpalspec": run_ours,
    "carpalspec+check": run_ours_checked,
    "carpalspec+check, 1 thr": run_ours_one_thread,
    "lapy": run_lapy,
    "eigsh+superlu": run_eigsh,
}


# OpenBLAS's idle threads spin for ~0.1 s after each call before they sleep (0.100-0.105 s of CPU
# in a sleep after one product, on these machines). A pause before each timed call keeps the spin
# of the solver before out of it, and one after it charges the call with its own.
SETTLE = 0.2


def timed(fn, mesh, k):
    """``(wall s, CPU s, values)``: CPU time is the process's, every thread (BLAS's included),
    up to ``SETTLE`` after the call."""
    time.sleep(SETTLE)
    start, cpu = time.perf_counter(), time.process_time()
    values = fn(mesh, k)
    wall = time.perf_counter() - start
    time.sleep(SETTLE)
    return wall, time.process_time() - cpu, values


def peak_memory(fn, mesh, k) -> int:
    tracemalloc.start()
    fn(mesh, k)
    peak = tracemalloc.get_traced_memory()[1]
    tracemalloc.stop()
    return peak


def main():
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--repeats", type=int, default=7)
    parser.add_argument("--sizes", default="15600,21000,25000,62000")
    parser.add_argument("-k", type=int, default=30)
    parser.add_argument("--no-ct", dest="ct", action="store_false", help="skip the CT-like meshes")
    args = parser.parse_args()
    print(describe())
    print(
        f"{'mesh':<40} {'solver':<24} {'median s':>9} {'x vs lapy':>10} {'CPU s':>7} {'CPU x':>6} "
        f"{'max rel diff':>13} {'peak MB':>8}"
    )
    meshes = [bench_mesh(target) for target in map(int, args.sizes.split(",")) if target]
    for mesh in meshes + (ct_meshes() if args.ct else []):
        mesh = (
            mesh
            if len(mesh.name) <= 40
            else mesh.with_vertices(mesh.vertices, name=f"{mesh.name.split(' (')[0]}, CT-like, {mesh.n_vertices} v")
        )
        for fn in SOLVERS.values():  # warm-up: imports, caches
            fn(mesh, args.k)
        times = {name: [] for name in SOLVERS}
        cpu = {name: [] for name in SOLVERS}
        values = {}
        for _ in range(args.repeats):
            for name, fn in SOLVERS.items():
                seconds, cpu_seconds, values[name] = timed(fn, mesh, args.k)
                times[name].append(seconds)
                cpu[name].append(cpu_seconds)
        peaks = {name: peak_memory(fn, mesh, args.k) for name, fn in SOLVERS.items()}
        ref = values["lapy"]
        for name in SOLVERS:
            ratio = np.median(np.array(times["lapy"]) / np.array(times[name]))
            cpu_ratio = np.median(np.array(cpu["lapy"]) / np.array(cpu[name]))
            diff = np.max(np.abs(values[name] - ref) / ref)
            print(
                f"{mesh.name:<40} {name:<24} {np.median(times[name]):>9.3f} {ratio:>10.2f} "
                f"{np.median(cpu[name]):>7.3f} {cpu_ratio:>6.2f} {diff:>13.1e} {peaks[name] / 2**20:>8.0f}",
                flush=True,
            )


if __name__ == "__main__":
    main()
