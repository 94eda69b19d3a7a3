"""The study of solid bones (``--domain solid``): the volume signature in its tables, its own cache
entries, its report, and the cohort column it refuses."""

import csv

import numpy as np
import pytest

from carpalspec import load_mesh
from carpalspec.phantoms import write_phantom_cohort
from carpalspec.spectral import gps_signature, solid_spectrum
from carpalspec.study.analysis import StudyOptions
from carpalspec.study.batch import GpsParameters
from carpalspec.study.cohort import cohort_from_manifest
from carpalspec.study.run import run_study

pytest.importorskip("gmsh")

QUICK = StudyOptions(n_coordinates=3, n_permutations=100, classifier_permutations=10)
SOLID = GpsParameters(k=6, domain="solid", edge_fraction=0.2)  # coarse cells, for the suite's time


def read(path):
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


@pytest.fixture(scope="module")
def cohort_dir(tmp_path_factory):
    folder = tmp_path_factory.mktemp("cohort")
    write_phantom_cohort(folder, n_per_group=3, bones=("lunate",), level=2)
    return folder


def test_study_of_solids(cohort_dir, tmp_path):
    cohort = cohort_from_manifest(cohort_dir / "manifest.csv")
    cache = tmp_path / "cache"
    result = run_study(cohort, tmp_path / "a", params=SOLID, options=QUICK, cache_dir=cache, figures=False)
    assert result.n_failed == 0
    rows = read(tmp_path / "a" / "gps.csv")
    first = rows[0]
    lam = np.array([float(first[f"lambda_{i}"]) for i in range(1, 7)])
    volume = float(first["volume"])
    # The volume signature, and the same numbers as the API's solve of the same file.
    assert np.allclose(
        [float(first[f"gps_{i}"]) for i in range(1, 7)], 1 / np.sqrt(lam * volume ** (2 / 3)), rtol=1e-15
    )
    mesh = load_mesh(cohort_dir / first["path"]) if not first["path"].startswith("/") else load_mesh(first["path"])
    direct = gps_signature(solid_spectrum(mesh, 6, edge_fraction=0.2))
    assert np.array_equal(lam, direct.eigenvalues) and volume == direct.volume
    report = (tmp_path / "a" / "report.md").read_text()
    assert "the volume signature 1/sqrt(lambda V^(2/3))" in report
    # Its cache entries are the solid's: a rerun reads them, a surface study on the same cache does not.
    seen = []
    run_study(cohort, tmp_path / "b", params=SOLID, options=QUICK, cache_dir=cache, figures=False,
              on_mesh=lambda d, t, r: seen.append(r))  # fmt: skip
    assert all(r.cached for r in seen) and read(tmp_path / "b" / "gps.csv") == rows
    seen.clear()
    run_study(cohort, tmp_path / "c", params=GpsParameters(k=6), options=QUICK, cache_dir=cache, figures=False,
              on_mesh=lambda d, t, r: seen.append(r))  # fmt: skip
    assert not any(r.cached for r in seen) and "volume" not in read(tmp_path / "c" / "gps.csv")[0]
    seen.clear()  # another tetrahedralisation is another entry
    coarser = GpsParameters(k=6, domain="solid", edge_fraction=0.3)
    run_study(cohort, tmp_path / "d", params=coarser, options=QUICK, cache_dir=cache, figures=False,
              on_mesh=lambda d, t, r: seen.append(r))  # fmt: skip
    assert not any(r.cached for r in seen)


def test_a_cohort_column_named_volume_is_refused_before_any_work(cohort_dir, tmp_path):
    rows = read(cohort_dir / "manifest.csv")
    for r in rows:
        r["path"], r["volume"] = str(cohort_dir / r["path"]), "2.5"
    manifest = tmp_path / "manifest.csv"
    with open(manifest, "w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=list(rows[0]))
        writer.writeheader()
        writer.writerows(rows)
    with pytest.raises(ValueError, match="writes each bone's volume in the column 'volume'"):
        run_study(cohort_from_manifest(manifest), tmp_path / "out", params=SOLID, options=QUICK)
    assert not (tmp_path / "out").exists()
