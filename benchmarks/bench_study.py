"""The study's wall time at its defaults: the main job cold and warm, a three-group study of two
bones, and ``carpalspec power`` at its defaults; each a fresh process (a CLI run is one), the
median of ``--repeats`` runs, the runs of the four interleaved (these 2-core machines are noisy).

1. ``carpalspec study -o OUT`` on an empty folder (cold: the 360 spectra computed) and again on
   the same folder (warm: every spectrum read from ``OUT/cache``).
2. A three-group study of two bones: the phantom cohort of 10 subjects per group in groups a, b
   and c (lunate, scaphoid; both sides), written once, ``study --manifest`` cold.
3. ``carpalspec power OUT/gps.csv --bone scaphoid`` (the main job's table, default effect,
   sizes and simulations).
4. Where the main job's time goes: the study run in this process (``run_study`` on the phantom
   cohort, every core), cold and then warm, with wall and CPU time per phase (the spectra; left and
   right; the atlas; Table 1; the effect sizes; the tables written; the figures; the report), CPU
   counted over this process and its workers (psutil), read at each progress callback.

    python benchmarks/bench_study.py [--repeats 3] [--work /tmp/carpalspec-bench-study]
"""

from __future__ import annotations

import argparse
import os
import shutil
import statistics
import subprocess
import sys
import time
from pathlib import Path

from blas_kernels import describe


def timed(argv) -> float:
    start = time.perf_counter()
    subprocess.run([sys.executable, "-m", "carpalspec", *argv], check=True, stdout=subprocess.DEVNULL)
    return time.perf_counter() - start


class Phases:
    """Wall and CPU seconds (this process and its children) per phase, read at each callback."""

    def __init__(self):
        import psutil

        self.process, self.rows = psutil.Process(), {}
        self.last = (time.perf_counter(), self.cpu())

    def cpu(self) -> float:
        import psutil

        total = 0.0
        for p in [self.process, *self.process.children(recursive=True)]:
            try:
                times = p.cpu_times()
            except psutil.Error:
                continue
            total += times.user + times.system
        return total

    def mark(self, phase: str) -> None:
        now = (time.perf_counter(), self.cpu())
        wall, cpu = self.rows.get(phase, (0.0, 0.0))
        self.rows[phase] = (wall + now[0] - self.last[0], cpu + now[1] - self.last[1])
        self.last = now

    def on_mesh(self, done, total, result) -> None:
        self.mark("spectra")

    def on_step(self, what, done, total, seconds) -> None:
        phase = what.split(": ")[1] if what.startswith("statistics: ") else what
        self.mark("Table 1" if phase.startswith("Table 1") else phase.split(": ")[0])


def phases(work: Path) -> None:
    """The main job in this process, cold then warm, its wall and CPU per phase."""
    from carpalspec.phantoms import write_phantom_cohort
    from carpalspec.study import cohort_from_manifest, run_study

    out = work / "phases"
    shutil.rmtree(out, ignore_errors=True)
    cohort = cohort_from_manifest(write_phantom_cohort(out / "phantom_cohort"))
    for run in ("cold", "warm"):
        timing = Phases()
        start = time.perf_counter()
        run_study(cohort, out, n_jobs=0, cache_dir=out / "cache", on_mesh=timing.on_mesh, on_step=timing.on_step)
        print(f"\nthe main job in this process, {run}: {time.perf_counter() - start:.1f} s wall, "
              f"{sum(c for _, c in timing.rows.values()):.1f} s CPU ({os.cpu_count()} cores)")  # fmt: skip
        for phase, (wall, cpu) in timing.rows.items():
            print(f"  {phase:<26} {wall:6.2f} s wall {cpu:6.2f} s CPU")


def main():
    from carpalspec.phantoms import write_phantom_cohort

    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--work", type=Path, default=Path("/tmp/carpalspec-bench-study"))
    args = parser.parse_args()
    print(describe())
    work = args.work
    shutil.rmtree(work, ignore_errors=True)
    manifest = write_phantom_cohort(work / "three", groups=("a", "b", "c"), bones=("lunate", "scaphoid"))
    times = {"main job, cold": [], "main job, warm": [], "three groups, two bones": [], "power at defaults": []}
    for r in range(args.repeats):
        out = work / f"main{r}"
        times["main job, cold"].append(timed(["study", "-q", "-o", str(out)]))
        times["main job, warm"].append(timed(["study", "-q", "-o", str(out)]))
        times["three groups, two bones"].append(
            timed(["study", "-q", "--manifest", str(manifest), "-o", str(work / f"three_out{r}")])
        )
        times["power at defaults"].append(
            timed(["power", str(out / "gps.csv"), "--bone", "scaphoid", "-q", "-o", str(work / f"power{r}")])
        )
        print(f"run {r + 1}: " + ", ".join(f"{k} {v[-1]:.1f} s" for k, v in times.items()), flush=True)
    print(f"\nmedian of {args.repeats} (wall, s):")
    for name, values in times.items():
        print(f"  {name:<26} {statistics.median(values):6.1f}   (runs: {', '.join(f'{v:.1f}' for v in values)})")
    phases(work)


if __name__ == "__main__":
    main()
