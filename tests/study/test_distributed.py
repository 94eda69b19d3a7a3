"""The batch on a Dask LocalCluster: identical results, a cache any worker can fill, dead workers."""

import os
import signal
from pathlib import Path

import numpy as np
import pytest

from carpalspec.cli import main
from carpalspec.phantoms import write_phantom_cohort
from carpalspec.study.batch import GpsParameters, iter_gps
from carpalspec.study.cache import cache_entry
from carpalspec.study.cohort import cohort_from_manifest

distributed = pytest.importorskip("distributed", reason="the 'distributed' extra is not installed")


@pytest.fixture(scope="module")
def cohort(tmp_path_factory):
    folder = tmp_path_factory.mktemp("cohort")
    return cohort_from_manifest(write_phantom_cohort(folder, n_per_group=3, bones=("lunate", "hamate"), level=3))


@pytest.fixture(scope="module")
def client():
    with (
        distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=":0") as cluster,
        distributed.Client(cluster) as c,
    ):
        yield c


def by_index(results):
    return {r.index: r for r in results}


def test_cluster_results_equal_local(cohort, client, tmp_path):
    local = by_index(iter_gps(cohort.rows))
    for ship in (False, True):
        remote = by_index(iter_gps(cohort.rows, client=client, ship_meshes=ship, cache_dir=tmp_path / str(ship)))
        assert sorted(remote) == sorted(local)
        for i, r in remote.items():
            # The same code with one BLAS thread on the same machine: bit-identical.
            np.testing.assert_array_equal(r.eigenvalues, local[i].eigenvalues)
        # Workers (paths) or this process (shipped bytes) filled the cache: every mesh has an entry.
        for row in cohort.rows:
            assert cache_entry(tmp_path / str(ship), GpsParameters(), Path(row["path"]).read_bytes()).is_file()
        again = list(iter_gps(cohort.rows, client=client, ship_meshes=ship, cache_dir=tmp_path / str(ship)))
        assert all(r.cached for r in again)


def _write_repeatedly(entry, result, params, times):
    from carpalspec.study.cache import write_entry

    for _ in range(times):
        write_entry(entry, result, params)
    return times


def test_two_workers_writing_one_entry(cohort, client, tmp_path):
    """Both workers rewrite one cache entry 300 times at once while this process reads it:
    every read finds a complete entry (or none yet), and no temporary file is left behind."""
    from carpalspec.study.cache import read_entry

    result = next(iter_gps(cohort.rows[:1]))
    entry = tmp_path / "ab" / "entry.npz"
    workers = list(client.scheduler_info()["workers"])
    futures = [
        client.submit(_write_repeatedly, entry, result, GpsParameters(), 300, workers=[w], pure=False) for w in workers
    ]
    reads = 0
    while not all(f.done() for f in futures):
        if entry.exists():
            hit, problem = read_entry(entry, 30)
            assert hit is not None and not problem, f"a reader saw a torn cache entry: {problem}"
            np.testing.assert_array_equal(hit["eigenvalues"], result.eigenvalues)
            reads += 1
    assert [f.result() for f in futures] == [300, 300] and reads > 0
    assert [p.name for p in entry.parent.iterdir()] == ["entry.npz"]


def test_one_file_under_many_names(cohort, client, tmp_path):
    rows = [dict(cohort.rows[0], subject=f"T{i}") for i in range(8)]
    results = list(iter_gps(rows, client=client, cache_dir=tmp_path))
    assert all(r.ok for r in results)
    assert all(np.array_equal(r.eigenvalues, results[0].eigenvalues) for r in results)
    assert len([p for p in tmp_path.rglob("*") if p.is_file()]) == 1  # one entry, no temporary files
    assert all(r.cached for r in iter_gps(rows, client=client, cache_dir=tmp_path))


def test_a_dead_worker_loses_nothing(cohort, client):
    rows = list(cohort.rows) * 2  # 48 tasks: the kill lands while many are queued or running
    pids = list(client.run(os.getpid).values())
    seen = []
    for result in iter_gps(rows, client=client):
        seen.append(result)
        if len(seen) == 3:
            os.kill(pids[0], signal.SIGKILL)
    # Dask reruns the dead worker's tasks elsewhere: every row comes back exactly once, computed.
    assert sorted(r.index for r in seen) == list(range(len(rows)))
    assert all(r.ok for r in seen)
    client.wait_for_workers(2, timeout=60)  # the nanny restarts the worker for the next tests


def test_tasks_that_cannot_finish_are_reported(cohort, tmp_path):
    """With no retries allowed, the dead worker's tasks come back as failures that say so."""
    import dask

    with (
        dask.config.set({"distributed.scheduler.allowed-failures": 0}),
        distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=":0") as cluster,
        distributed.Client(cluster) as c,
    ):
        pids = list(c.run(os.getpid).values())
        seen = []
        for result in iter_gps(list(cohort.rows) * 2, client=c):
            seen.append(result)
            if len(seen) == 3:
                os.kill(pids[0], signal.SIGKILL)
    assert sorted(r.index for r in seen) == list(range(2 * len(cohort.rows)))
    lost = [r for r in seen if not r.ok]
    # The killed worker was running a task (one thread, 48 queued): at least that one is lost.
    assert 1 <= len(lost) < len(seen)
    assert all("lost on the cluster" in r.reason and r.row["path"] in r.reason for r in lost)


def test_study_command_on_a_local_cluster(tmp_path, capsys):
    code = main(
        [
            "study",
            "--subjects",
            "3",
            "--bones",
            "lunate",
            "--coordinates",
            "3",
            "--workers",
            "48",
            "--classifier-permutations",
            "5",
            "-o",
            str(tmp_path),
        ]
    )
    assert code == 0
    out = capsys.readouterr()
    assert "12 of 12 meshes computed" in out.out
    from carpalspec._pool import default_jobs

    started = min(48, default_jobs(), 12)  # once: 48 workers started for 12 meshes on 2 cores
    assert f"--workers 48: starting {started} (one per core and mesh)" in out.err
    assert f"Dask cluster: {started} workers" in out.err


def test_unreachable_scheduler_is_a_clear_error():
    from carpalspec.errors import CarpalspecError
    from carpalspec.study.batch import dask_client

    with pytest.raises(CarpalspecError, match="cannot reach the Dask scheduler at tcp://127.0.0.1:9"):
        with dask_client("tcp://127.0.0.1:9", timeout="2s"):
            pass


def test_study_command_on_a_running_scheduler(client, tmp_path, capsys):
    code = main(
        [
            "study",
            "--subjects",
            "2",
            "--bones",
            "hamate",
            "--coordinates",
            "2",
            "--scheduler",
            client.scheduler.address,
            "--ship-meshes",
            "--classifier-permutations",
            "5",
            "-o",
            str(tmp_path),
            "-q",
        ]
    )
    assert code == 0 and "8 of 8 meshes computed" in capsys.readouterr().out
    assert len(list((tmp_path / "cache").rglob("*.npz"))) == 8  # written here, from shipped results


@pytest.mark.parametrize("suffix", [".nii.gz", ".mhd", ".nhdr"])
def test_labels_of_one_image_have_their_own_entries_on_the_cluster(client, tmp_path, suffix):
    """Two labels of one volume, computed on the cluster and read back from its cache: each its own
    spectrum (once: the Dask path keyed entries by the file's bytes alone, and a rerun served the
    first label's spectrum as the second's, exit 0). A header with its voxels in a data file beside
    it (.mhd + .raw, .nhdr + .raw) is computed on every backend, its data file counts in the key, and
    is shipped with it (once: the header alone was hashed and sent, and every row failed)."""
    from conftest import oblique_affine, write_volume

    voxel, grid = 0.5, np.indices((44, 30, 30)).transpose(1, 2, 3, 0) * 0.5
    labels = np.zeros((44, 30, 30), dtype=np.int16)
    labels[np.linalg.norm(grid - (5.5, 7.5, 7.5), axis=-1) < 4.0] = 1  # a ball of radius 4 mm
    labels[np.linalg.norm(grid - (15.5, 7.5, 7.5), axis=-1) < 5.5] = 2  # and one of 5.5 mm
    path = tmp_path / f"wrist{suffix}"
    write_volume(path, labels, oblique_affine(voxel))
    rows = [
        {"path": str(path), "subject": "s", "group": "a", "side": "right", "bone": bone, "label": label}
        for label, bone in ((1, "lunate"), (2, "scaphoid"))
    ]
    params = GpsParameters(k=6, target_vertices=600)
    local = {r.index: r.eigenvalues for r in iter_gps(rows, params, cache_dir=tmp_path / "cache-local")}
    assert local[0][0] > 1.5 * local[1][0]  # the small ball's lambda_1 is (5.5 / 4)^2 ~ 1.9 times the large one's
    for ship in (False, True):
        cache = tmp_path / f"cache-{ship}"
        for _ in range(2):  # computed, then every entry from the cache
            got = by_index(iter_gps(rows, params, client=client, ship_meshes=ship, cache_dir=cache))
            for i in (0, 1):
                # Meshing and solve are the same code on the same machine: equal to rounding of the
                # one-thread BLAS (bit-identical in practice); 1e-9 leaves room for a worker's order.
                np.testing.assert_allclose(got[i].eigenvalues, local[i], rtol=1e-9, err_msg=f"label {i + 1}")
        assert all(r.cached for r in got.values())
    if suffix != ".nii.gz":  # new voxels in the data file, the same header: computed anew, not served
        write_volume(path, np.where(labels == 2, 1, np.where(labels == 1, 2, 0)), oblique_affine(voxel))
        swapped = by_index(iter_gps(rows, params, cache_dir=tmp_path / "cache-local"))
        assert not any(r.cached for r in swapped.values())
        np.testing.assert_allclose(swapped[0].eigenvalues, local[1], rtol=1e-9)
