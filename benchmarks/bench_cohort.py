"""Cohort-scale benchmark: a paper-sized study (360 meshes of ~15k vertices), cold and warm cache,
and the cost of one mesh over mesh sizes.

1. A synthetic cohort of 20 subjects x 9 bones x 2 sides = 360 Fibonacci-sphere
   phantoms of ``--vertices`` (15000) vertices, written once as ``.vtp`` to
   ``--data`` (reused by later runs).
2. Cold: the batch (``carpalspec.study.batch.iter_gps``: read, validate, operators,
   30 eigenpairs, cache entry) over all meshes in ``--jobs`` worker processes,
   on an empty cache. Warm: the same again, every mesh found in the cache.
   With ``--dask``, a cold run on a 2-worker ``dask.distributed.LocalCluster`` too.
   Scaling: the first ``--scaling`` (60) meshes without a cache, in one process and
   then in ``--jobs`` processes, twice in turn; the throughput ratio of each pair.
   Peak memory: the largest total resident memory (this process and its
   workers), sampled every 20 ms with psutil.
3. Per-mesh cost over sizes (2k ... 100k vertices): one mesh per size through
   ``mesh_gps`` in this process (one BLAS thread, no cache), median of
   ``--repeats``, and the peak resident memory of a fresh process computing it;
   the log-log slope of time over vertices.

    python benchmarks/bench_cohort.py [--data /tmp/carpalspec-bench] [--jobs 2] [--dask]
"""

from __future__ import annotations

import argparse
import shutil
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import numpy as np

SIZES = (2000, 8000, 15000, 30000, 60000, 100000)


class PeakMemory:
    """Peak of the summed RSS of this process and its children (sampled in a thread)."""

    def __init__(self, interval=0.02):
        import psutil

        self.proc, self.interval, self.peak = psutil.Process(), interval, 0
        self._stop = threading.Event()

    def _run(self):
        import psutil

        while not self._stop.is_set():
            total = 0
            for p in [self.proc] + self.proc.children(recursive=True):
                try:
                    total += p.memory_info().rss
                except psutil.Error:
                    pass
            self.peak = max(self.peak, total)
            time.sleep(self.interval)

    def __enter__(self):
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()
        return self

    def __exit__(self, *exc):
        self._stop.set()
        self._thread.join()


def cohort(data: Path, n_vertices: int):
    from carpalspec.phantoms import write_phantom_cohort
    from carpalspec.study.cohort import cohort_from_manifest

    manifest = data / f"cohort-{n_vertices}" / "manifest.csv"
    if not manifest.is_file():
        start = time.perf_counter()
        write_phantom_cohort(manifest.parent, n_per_group=10, n_vertices=n_vertices)
        print(f"wrote the cohort to {manifest.parent} in {time.perf_counter() - start:.0f} s", file=sys.stderr)
    return cohort_from_manifest(manifest)


def timed_batch(rows, **kwargs):
    from carpalspec.study.batch import iter_gps

    with PeakMemory() as memory:
        start = time.perf_counter()
        results = list(iter_gps(rows, **kwargs))
        wall = time.perf_counter() - start
    failed = [r for r in results if not r.ok]
    if failed:
        raise SystemExit(f"{len(failed)} meshes failed, e.g. {failed[0].reason}")
    return wall, memory.peak / 2**20, sum(r.cached for r in results)


# VmHWM, not ru_maxrss: a child's ru_maxrss starts at its parent's RSS at the fork.
_PEAK = """
import sys
def peak_kb():
    with open("/proc/self/status") as f:
        return next(int(line.split()[1]) for line in f if line.startswith("VmHWM"))
from carpalspec.study.batch import GpsParameters, mesh_gps
from carpalspec.io import save_mesh
from carpalspec.phantoms import bone_phantom
save_mesh(sys.argv[2], bone_phantom(0, level=2))
assert mesh_gps(0, {"path": sys.argv[2]}, GpsParameters()).ok  # every import and first call done
before = peak_kb()
result = mesh_gps(0, {"path": sys.argv[1]}, GpsParameters())
assert result.ok, result.reason
print(before, peak_kb())
"""


def one_mesh_peak(path: str, scratch: Path) -> tuple[float, float]:
    """Peak RSS [MB] of a fresh interpreter after its imports, and after computing one mesh."""
    out = subprocess.run(
        [sys.executable, "-c", _PEAK, path, str(scratch / "tiny.vtp")], capture_output=True, text=True, check=True
    )
    before, after = (int(x) / 1024 for x in out.stdout.split())
    return before, after


def per_mesh_costs(data: Path, repeats: int):
    from carpalspec.io import save_mesh
    from carpalspec.phantoms import phantom_bone, phantom_subjects
    from carpalspec.study.batch import GpsParameters, mesh_gps

    subject = phantom_subjects(1)[0]
    rows = []
    for n in SIZES:
        path = data / "sizes" / f"capitate-{n}.vtp"
        if not path.is_file():
            save_mesh(path, phantom_bone("capitate", subject, n_vertices=n))
        row = {"path": str(path)}
        mesh_gps(0, row, GpsParameters())  # warm the imports and the file cache
        times = []
        for _ in range(repeats):
            result = mesh_gps(0, row, GpsParameters())
            times.append(result.seconds)
        rows.append((n, float(np.median(times)), *one_mesh_peak(str(path), data)))
    return rows


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--data", type=Path, default=Path(tempfile.gettempdir()) / "carpalspec-bench")
    parser.add_argument("--vertices", type=int, default=15000)
    parser.add_argument("--jobs", type=int, default=2)
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--dask", action="store_true", help="also a cold run on a 2-worker LocalCluster")
    parser.add_argument("--scaling", type=int, default=60, help="meshes for the 1-vs-N-process ratio (0: skip)")
    args = parser.parse_args()

    rows = cohort(args.data, args.vertices).rows
    cache = args.data / "cache"
    shutil.rmtree(cache, ignore_errors=True)
    cold = timed_batch(rows, n_jobs=args.jobs, cache_dir=cache)
    warm = timed_batch(rows, n_jobs=args.jobs, cache_dir=cache)
    lines = [
        f"## {len(rows)} meshes of {args.vertices} vertices, {args.jobs} worker processes",
        "",
        "| run | wall time | per mesh | peak memory (all processes) | from cache |",
        "| --- | --- | --- | --- | --- |",
        f"| cold cache | {cold[0]:.1f} s | {cold[0] / len(rows) * 1000:.0f} ms | {cold[1]:.0f} MB | {cold[2]} |",
        f"| warm cache | {warm[0]:.2f} s | {warm[0] / len(rows) * 1000:.1f} ms | {warm[1]:.0f} MB | {warm[2]} |",
    ]
    if args.dask:
        from carpalspec.study.batch import dask_client

        shutil.rmtree(cache, ignore_errors=True)
        with dask_client(workers=2) as client:
            dask_cold = timed_batch(rows, client=client, cache_dir=cache)
        lines.append(
            f"| cold cache, Dask LocalCluster (2 workers) | {dask_cold[0]:.1f} s | "
            f"{dask_cold[0] / len(rows) * 1000:.0f} ms | {dask_cold[1]:.0f} MB | {dask_cold[2]} |"
        )
    if args.scaling and args.jobs > 1:
        subset = rows[: args.scaling]
        ratios = []
        for _ in range(2):  # in turn: the machine's speed drifts within minutes
            serial = timed_batch(subset, n_jobs=1)[0]
            parallel = timed_batch(subset, n_jobs=args.jobs)[0]
            ratios.append(serial / parallel)
        lines += [
            "",
            f"{args.jobs} processes vs one, {len(subset)} meshes, no cache: "
            f"{' and '.join(f'{r:.2f}x' for r in ratios)} the throughput",
        ]
    sizes = per_mesh_costs(args.data, args.repeats)
    n, t = np.array([s[0] for s in sizes], float), np.array([s[1] for s in sizes])
    slope = np.polyfit(np.log(n), np.log(t), 1)[0]
    lines += [
        "",
        f"## One mesh (read, validate, operators, 30 eigenpairs), one process, one BLAS thread, "
        f"median of {args.repeats}",
        "",
        "| vertices | time | peak memory of the process | of which for this mesh |",
        "| --- | --- | --- | --- |",
    ]
    lines += [f"| {n_:,} | {t_:.3f} s | {after:.0f} MB | {after - before:.0f} MB |" for n_, t_, before, after in sizes]
    lines += ["", f"log-log slope of time over vertices, {SIZES[0]:,} to {SIZES[-1]:,}: {slope:.2f}"]
    print("\n".join(lines))


if __name__ == "__main__":
    main()
