"""A folder of bones to a GPS table: ``carpalspec gps`` against LaPy, interleaved, wall and CPU.

The folder: the MyoSim wrist's bones (``../shared/meshes/myo_sim``, both poses, the pisiform left
out: it is not closed), refined by Loop subdivision to 7-25k vertices (once, or twice for the two
smallest), written once as binary STL to ``--data``; for ``--meshes`` above 16 the same bones again,
each rigidly rotated (a new file, the same work). Each repetition runs every configuration once, one
after the other, as a fresh process (a user's command is one), so machine noise hits them alike; the
table gives the medians and each configuration's median ratio to ``carpalspec gps`` at its default
within the same repetition. CPU is the children's user + system time (every thread and worker).

- ``carpalspec gps DIR -k 30 -o gps.csv`` at its default (every core, one BLAS thread per worker)
  and with ``--jobs 1``;
- LaPy 1.7 (``TriaMesh`` + ``Solver(lump=False).eigs(31)``, the same problem) in a plain loop, and
  in two processes of one BLAS thread each (a fork pool, its best configuration on two cores),
  each reading the same STL files (numpy) and writing its table with the csv module.

    python benchmarks/bench_folder.py [--meshes 15] [--repeats 3] [--data /tmp/carpalspec-bench-folder]
"""

from __future__ import annotations

import argparse
import os
import resource
import shutil
import statistics
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
from blas_kernels import describe

SHARED = Path(__file__).resolve().parents[1].parent / "shared" / "meshes" / "myo_sim"
BONES = ("1mc", "capitate", "hamate", "lunate", "scaphoid", "trapezium", "trapezoid", "triquetrum")

LAPY = r"""
import csv, os, sys
from pathlib import Path
import numpy as np

def read_stl(path):
    raw = Path(path).read_bytes()
    n = int.from_bytes(raw[80:84], "little")
    tri = np.frombuffer(raw, np.dtype([("n", "<f4", 3), ("v", "<f4", (3, 3)), ("a", "<u2")]), n, 84)["v"]
    V, F = np.unique(tri.reshape(-1, 3).astype(float), axis=0, return_inverse=True)
    return V, F.reshape(-1, 3)

def solve(path):
    import lapy
    V, F = read_stl(path)
    values, _ = lapy.Solver(lapy.TriaMesh(V, F), lump=False).eigs(31)
    return [str(path), *map(repr, np.sort(values)[1:])]

if __name__ == "__main__":
    files, jobs, out = sorted(Path(sys.argv[1]).glob("*.stl")), int(sys.argv[2]), sys.argv[3]
    if jobs == 1:
        rows = [solve(f) for f in files]
    else:
        import multiprocessing
        with multiprocessing.get_context("fork").Pool(jobs) as pool:
            rows = pool.map(solve, files, chunksize=1)
    with open(out, "w", newline="") as f:
        csv.writer(f).writerows(rows)
"""


def folder(data: Path, count: int) -> Path:
    """``count`` refined bones as binary STL in ``data/<count>`` (written once)."""
    import igl

    from carpalspec import Mesh, load_mesh, save_mesh

    where = data / str(count)
    if where.is_dir() and len(list(where.glob("*.stl"))) == count:
        return where
    if not (SHARED / "lunate.stl").is_file():
        sys.exit(f"the shared meshes are not at {SHARED}")
    shutil.rmtree(where, ignore_errors=True)
    where.mkdir(parents=True)
    base = []
    for bone in BONES:
        for name in (bone, f"arm_r_{bone}"):
            mesh = load_mesh(SHARED / f"{name}.stl")
            V, F = mesh.vertices * 1000.0, mesh.faces  # metres to millimetres
            V, F = igl.loop(V, F, 2 if len(V) < 1600 else 1)
            base.append((name, V, F))
    rng = np.random.default_rng(0)
    for i in range(count):
        name, V, F = base[i % len(base)]
        if i >= len(base):  # a rigid rotation: a new file, the same work
            Q, _ = np.linalg.qr(rng.standard_normal((3, 3)))
            V = V @ Q.T
        save_mesh(where / f"{i:03d}_{name}.stl", Mesh(V, F))
    return where


def timed(commands, env=None) -> tuple[float, float]:
    """(wall, CPU) seconds of child processes started together, until the last ends."""
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    start = time.perf_counter()
    children = [
        subprocess.Popen(argv, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, env=env) for argv in commands
    ]
    if any(child.wait() for child in children):
        sys.exit(f"failed: {commands}")
    wall = time.perf_counter() - start
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    return wall, (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)


def configurations(where: Path, work: Path) -> dict:
    """Each configuration's commands (run together) and environment."""
    script = work / "lapy_folder.py"
    script.write_text(LAPY)
    one_thread = {**os.environ, "OMP_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}
    gps = [sys.executable, "-m", "carpalspec", "gps", "-k", "30", "-q"]
    files = sorted(str(f) for f in where.glob("*.stl"))
    halves = [gps + files[0::2] + ["-o", str(work / "c.csv"), "--jobs", "1"],
              gps + files[1::2] + ["-o", str(work / "c2.csv"), "--jobs", "1"]]  # fmt: skip
    lapy = [sys.executable, str(script), str(where)]
    return {
        "carpalspec gps (default)": ([gps + [str(where), "-o", str(work / "a.csv")]], None),
        "carpalspec gps --jobs 1": ([gps + [str(where), "-o", str(work / "b.csv"), "--jobs", "1"]], None),
        # The ceiling of any scheduler on this machine: the folder's halves in two independent processes.
        "2 x carpalspec gps --jobs 1, half each": (halves, None),
        "LaPy, a plain loop": ([lapy + ["1", str(work / "d.csv")]], None),
        "LaPy, 2 processes of 1 thread": ([lapy + ["2", str(work / "e.csv")]], one_thread),
    }


def main():
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--meshes", type=int, default=15)
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--data", type=Path, default=Path("/tmp/carpalspec-bench-folder"))
    args = parser.parse_args()
    print(describe())
    where = folder(args.data, args.meshes)
    work = args.data / f"work{args.meshes}"
    work.mkdir(parents=True, exist_ok=True)
    configs = configurations(where, work)
    wall = {name: [] for name in configs}
    cpu = {name: [] for name in configs}
    for _ in range(args.repeats):
        for name, (commands, env) in configs.items():
            w, c = timed(commands, env)
            wall[name].append(w)
            cpu[name].append(c)
    ours = "carpalspec gps (default)"
    print(f"# {args.meshes} meshes, {args.repeats} repetitions, {os.cpu_count()} cores")
    print("| configuration | wall (s) | CPU (s) | wall / ours |")
    print("| --- | --- | --- | --- |")
    for name in configs:
        ratio = statistics.median(w / o for w, o in zip(wall[name], wall[ours]))
        print(f"| {name} | {statistics.median(wall[name]):.2f} | {statistics.median(cpu[name]):.2f} | {ratio:.2f} |")


if __name__ == "__main__":
    main()
