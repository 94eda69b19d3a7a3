"""The study's spectra stage: the GPS of every mesh of the cohort, written as it comes.

``gps.csv``, ``failures.csv`` and ``repairs.csv`` are rewritten while the meshes are computed
(every failure at once, the rest every ``WRITE_EVERY`` seconds, and once more at the end, also
on an interrupt), so an interrupted study keeps every mesh it finished; the engine is
:mod:`carpalspec.study.batch` (joblib or Dask, cached).
"""

from __future__ import annotations

import time
from pathlib import Path

from .._files import remove, write_csv
from .batch import GpsParameters, iter_gps

FAILURE_COLUMNS = ["path", "subject", "group", "side", "bone", "error", "reason"]
REPAIR_COLUMNS = ["path", "subject", "group", "side", "bone", "area_removed", "changes"]
WRITE_EVERY = 2.0  # seconds between rewrites of the tables while meshes succeed


def compute_spectra(
    rows,
    params: GpsParameters,
    output: Path,
    *,
    n_jobs: int = 0,
    cache_dir=None,
    client=None,
    ship_meshes: bool = False,
    on_mesh=None,
) -> dict:
    """``{row index: MeshGps}`` of every row, the tables in ``output`` kept up to date meanwhile;
    ``on_mesh(done, total, result)`` is called after each mesh."""
    results, last_write = {}, time.monotonic()
    try:
        batch = iter_gps(rows, params, n_jobs=n_jobs, cache_dir=cache_dir, client=client, ship_meshes=ship_meshes)
        for done, result in enumerate(batch, 1):
            results[result.index] = result
            if on_mesh is not None:
                on_mesh(done, len(rows), result)
            if not result.ok or time.monotonic() - last_write > WRITE_EVERY:
                write_gps_tables(output, results)
                last_write = time.monotonic()
    finally:  # also on an interrupt: the tables hold every mesh finished so far
        write_gps_tables(output, results)
    return results


def write_gps_tables(output: Path, results: dict) -> list[str]:
    """``gps.csv``, ``failures.csv`` and ``repairs.csv`` of the results so far (index -> MeshGps);
    returns the names written (a table with no rows is removed, not left from an earlier run)."""
    ordered = [r for _, r in sorted(results.items())]
    ok = [r.table_row() for r in ordered if r.ok]
    written = ["failures.csv"]
    if ok:
        write_csv(output / "gps.csv", ok)
        written.insert(0, "gps.csv")
    else:
        remove(output / "gps.csv")
    write_csv(output / "failures.csv", [r.failure_row() for r in ordered if not r.ok], FAILURE_COLUMNS)
    repaired = [r.repair_row() for r in ordered if r.ok and r.repairs]
    if repaired:
        write_csv(output / "repairs.csv", repaired, REPAIR_COLUMNS)
        written.append("repairs.csv")
    else:
        remove(output / "repairs.csv")
    return written
