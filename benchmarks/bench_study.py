"""The study's wall time at its defaults: the main job cold and warm, a three-group study of two
bones, and ``carpalspec power`` at its defaults; each a fresh process (a CLI run is one), the
median of ``--repeats`` runs, the runs of the four interleaved (these 2-core machines are noisy).

1. ``carpalspec study -o OUT`` on an empty folder (cold: the 360 spectra computed) and again on
   the same folder (warm: every spectrum read from ``OUT/cache``).
2. A three-group study of two bones: the phantom cohort of 10 subjects per group in groups a, b
   and c (lunate, scaphoid; both sides), written once, ``study --manifest`` cold.
3. ``carpalspec power OUT/gps.csv --bone scaphoid`` (the main job's table, default effect,
   sizes and simulations).

    python benchmarks/bench_study.py [--repeats 3] [--work /tmp/carpalspec-bench-study]
"""

from __future__ import annotations

import argparse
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


if __name__ == "__main__":
    main()
