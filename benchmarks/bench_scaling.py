"""How time and memory grow with the mesh and with the cohort, against LaPy, and on Dask.

1. One mesh, 2k to 100k vertices (the MyoSim first metacarpal refined by Loop subdivision and
   decimated to each size): ``spectrum(k=30)`` (one BLAS thread, its default) against LaPy
   (``Solver(lump=False).eigs(31)`` on its BLAS's threads), each in a fresh process that has done
   its imports and one small solve first, in turn, ``--repeats`` times: the solve's wall and CPU
   time, and the process's peak resident memory beyond what it held before the solve (VmHWM).
2. A folder of N bones to a GPS table (``carpalspec gps DIR``, every core; the bones of
   ``bench_folder.py``, 7-25k vertices, rigidly rotated copies beyond 16) for N = 15, 60, 250, 500:
   wall, CPU (the command and its workers) and peak memory summed over its processes.
3. Dask: the 60 meshes by ``iter_gps`` on a ``LocalCluster`` of two one-thread workers against the
   same on two processes here: the same eigenvalues, bit for bit, and each run's meshes per second.

Then a figure of 1 and 2 (``--figure``, default ``docs/_static/scaling.png``).

    python benchmarks/bench_scaling.py [--repeats 2] [--data /tmp/carpalspec-bench-folder]
"""

from __future__ import annotations

import argparse
import json
import resource
import statistics
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
from bench_cohort import PeakMemory
from bench_eigensolve import bench_mesh
from bench_folder import folder
from blas_kernels import describe

SIZES = (2000, 8000, 15000, 30000, 60000, 100000)
COHORTS = (15, 60, 250, 500)

SOLVE = r"""
import json, sys, time
import numpy as np

def peak_kb():
    with open("/proc/self/status") as f:
        return next(int(line.split()[1]) for line in f if line.startswith("VmHWM"))

solver, path = sys.argv[1], sys.argv[2]
data = np.load(path)
V, F = data["V"], data["F"]
if solver == "carpalspec":
    import carpalspec as cs
    solve = lambda V, F: cs.spectrum((V, F), 30, vectors=False).values
else:
    import lapy
    solve = lambda V, F: np.sort(lapy.Solver(lapy.TriaMesh(V, F), lump=False).eigs(31)[0])[1:]
from carpalspec.phantoms import icosphere
small = icosphere(3)
solve(np.asarray(small.vertices), np.asarray(small.faces))  # the imports and a first call
before = peak_kb()
wall, cpu = time.perf_counter(), time.process_time()
values = solve(V, F)
wall, cpu = time.perf_counter() - wall, time.process_time() - cpu
print(json.dumps({"wall": wall, "cpu": cpu, "mb": (peak_kb() - before) / 1024, "lambda_30": float(values[-1])}))
"""


def mesh_sizes(data: Path, repeats: int) -> list[dict]:
    rows = []
    for target in SIZES:
        path = data / "sizes" / f"1mc-{target}.npz"
        if not path.is_file():
            path.parent.mkdir(parents=True, exist_ok=True)
            mesh = bench_mesh(target)
            np.savez(path, V=mesh.vertices, F=mesh.faces)
        n = len(np.load(path)["V"])
        runs = {"carpalspec": [], "lapy": []}
        for _ in range(repeats):
            for solver in runs:  # in turn
                out = subprocess.run([sys.executable, "-c", SOLVE, solver, str(path)], capture_output=True, text=True)
                if out.returncode:
                    sys.exit(out.stderr[-2000:])
                runs[solver].append(json.loads(out.stdout.strip().splitlines()[-1]))
        ours, lapy = runs["carpalspec"], runs["lapy"]
        row = {"vertices": n}
        for name, found in (("ours", ours), ("lapy", lapy)):
            for key in ("wall", "cpu", "mb"):
                row[f"{name}_{key}"] = statistics.median(r[key] for r in found)
        row["ratio"] = statistics.median(b["wall"] / a["wall"] for a, b in zip(ours, lapy))
        row["lambda_diff"] = abs(ours[0]["lambda_30"] - lapy[0]["lambda_30"]) / lapy[0]["lambda_30"]
        rows.append(row)
        print(f"  {n:>7} vertices: carpalspec {row['ours_wall']:.3f} s, {row['ours_mb']:.0f} MB; "
              f"LaPy {row['lapy_wall']:.3f} s, {row['lapy_mb']:.0f} MB; {row['ratio']:.2f}x", flush=True)  # fmt: skip
    return rows


def cohort_sizes(data: Path) -> list[dict]:
    rows = []
    for count in COHORTS:
        where = folder(data, count)
        out = data / f"scaling-{count}.csv"
        before = resource.getrusage(resource.RUSAGE_CHILDREN)
        with PeakMemory() as memory:
            start = time.perf_counter()
            subprocess.run([sys.executable, "-m", "carpalspec", "gps", str(where), "-q", "-o", str(out)], check=True)
            wall = time.perf_counter() - start
        after = resource.getrusage(resource.RUSAGE_CHILDREN)
        cpu = after.ru_utime - before.ru_utime + after.ru_stime - before.ru_stime
        rows.append({"meshes": count, "wall": wall, "cpu": cpu, "mb": memory.peak / 2**20})
        print(f"  {count:>4} meshes: {wall:.1f} s wall, {cpu:.1f} s CPU, {memory.peak / 2**20:.0f} MB", flush=True)
    return rows


def on_dask(data: Path) -> dict:
    from carpalspec.study.batch import dask_client, iter_gps

    rows = [{"path": str(p)} for p in sorted(folder(data, 60).glob("*.stl"))]
    start = time.perf_counter()
    here = {r.index: r.eigenvalues for r in iter_gps(rows, n_jobs=2)}
    local = time.perf_counter() - start
    with dask_client(workers=2) as client:
        list(iter_gps(rows[:2], client=client))  # the workers' imports, not timed
        start = time.perf_counter()
        there = {r.index: r.eigenvalues for r in iter_gps(rows, client=client)}
        dask = time.perf_counter() - start
    same = all(np.array_equal(here[i], there[i]) for i in here)
    return {"meshes": len(rows), "local_rate": len(rows) / local, "dask_rate": len(rows) / dask, "same": same}


def figure(sizes, cohorts, path: Path) -> None:
    from carpalspec.viz.figure import _figure, save_figure

    fig = _figure(figsize=(10, 3.8), constrained_layout=True)
    left, right = fig.subplots(1, 2)
    n = [r["vertices"] for r in sizes]
    left.loglog(n, [r["ours_wall"] for r in sizes], "o-", label="carpalspec spectrum(), wall")
    left.loglog(n, [r["lapy_wall"] for r in sizes], "s--", label="LaPy, wall")
    left.loglog(n, [r["ours_cpu"] for r in sizes], "o:", color="tab:blue", alpha=0.6, label="carpalspec, CPU")
    left.loglog(n, [r["lapy_cpu"] for r in sizes], "s:", color="tab:orange", alpha=0.6, label="LaPy, CPU")
    left.set(xlabel="vertices", ylabel="seconds (30 eigenpairs)", title="one mesh")
    left.legend(fontsize=8)
    m = [r["meshes"] for r in cohorts]
    right.plot(m, [r["wall"] for r in cohorts], "o-", label="wall")
    right.plot(m, [r["cpu"] for r in cohorts], "o:", label="CPU")
    right.set(xlabel="meshes (7-25k vertices)", ylabel="seconds", title="carpalspec gps DIR, 2 cores")
    memory = right.twinx()
    memory.plot(m, [r["mb"] for r in cohorts], "^-", color="tab:green", label="peak memory")
    memory.set_ylabel("MB (all processes)")
    memory.set_ylim(0, max(r["mb"] for r in cohorts) * 1.3)
    handles = right.get_legend_handles_labels()[0] + memory.get_legend_handles_labels()[0]
    right.legend(handles, [h.get_label() for h in handles], fontsize=8, loc="upper left")
    save_figure(fig, path, dpi=150)


def main():
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--repeats", type=int, default=2)
    parser.add_argument("--data", type=Path, default=Path("/tmp/carpalspec-bench-folder"))
    parser.add_argument("--figure", type=Path, default=Path(__file__).resolve().parents[1] / "docs/_static/scaling.png")
    args = parser.parse_args()
    print(describe())
    print("one mesh:")
    sizes = mesh_sizes(args.data, args.repeats)
    print("a folder:")
    cohorts = cohort_sizes(args.data)
    dask = on_dask(args.data)
    print(f"Dask, {dask['meshes']} meshes: {dask['dask_rate']:.2f} meshes/s on a 2-worker LocalCluster, "
          f"{dask['local_rate']:.2f} on two processes here; the same eigenvalues: {dask['same']}")  # fmt: skip
    print(json.dumps({"sizes": sizes, "cohorts": cohorts, "dask": dask}))
    args.figure.parent.mkdir(parents=True, exist_ok=True)
    figure(sizes, cohorts, args.figure)
    print(f"wrote {args.figure}")


if __name__ == "__main__":
    main()
