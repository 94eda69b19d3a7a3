"""The pool every per-mesh command and the study run their tasks on (carpalspec._pool.spread): the
caller is one of the processes, the workers' BLAS has one thread, every task runs in the caller's
working folder and confined where the caller may write; a failure is raised once the tasks handed out
have ended, an interrupt stops the workers at once."""

import os
import time

import pytest

from carpalspec._files import atomic_write, writing_into
from carpalspec._pool import spread, worker_count
from carpalspec.errors import OutputError


def where_and_threads(i):
    """(i, the process, its working folder, its BLAS threads)."""
    from threadpoolctl import threadpool_info

    threads = {info["num_threads"] for info in threadpool_info() if info["user_api"] == "blas"}
    return i, os.getpid(), os.getcwd(), threads


def fails_at(i, bad):
    if i == bad:
        raise ValueError(f"task {i} failed")
    return i


def writes_unless(path, bad):
    if path.stem == str(bad):
        raise ValueError(f"task {bad} failed")
    time.sleep(0.05)
    return writes(path)


def writes(path):
    with atomic_write(path) as f:
        f.write("x")
    return path


needs_two_cores = pytest.mark.skipif(worker_count(2, 2) < 2, reason="one core: every task runs in this process")


@needs_two_cores
def test_the_caller_works_too_in_its_folder_and_the_workers_on_one_blas_thread(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    results = list(spread(where_and_threads, [(i,) for i in range(8)], 2))
    assert [r[0] for r in results] == list(range(8))  # in the tasks' order
    processes = {r[1] for r in results}
    assert os.getpid() in processes and len(processes) == 2  # this process and one worker
    assert {r[2] for r in results} == {str(tmp_path)}
    assert all(r[3] == {1} for r in results if r[1] != os.getpid())  # the caller's solves limit themselves


@needs_two_cores
def test_unordered_results_are_every_task_once():
    results = list(spread(fails_at, [(i, -1) for i in range(9)], 2, ordered=False))
    assert sorted(results) == list(range(9))


@pytest.mark.parametrize("jobs", [1, 2])
def test_a_failed_task_is_raised_here_and_nothing_goes_on(jobs, tmp_path):
    tasks = [(tmp_path / f"{i}.txt", 3) for i in range(8)]
    with pytest.raises(ValueError, match="task 3 failed"):
        list(spread(writes_unless, tasks, jobs))
    started = sorted(p.name for p in tmp_path.iterdir())
    time.sleep(0.5)
    assert sorted(p.name for p in tmp_path.iterdir()) == started  # nothing still running writes later
    assert "3.txt" not in started and len(started) <= 3 + 2  # the ones before it, and at most two handed out


@needs_two_cores
def test_an_interrupted_batch_stops_its_workers_at_once():
    from joblib.externals.loky import reusable_executor

    outcomes = spread(fails_at, [(i, -1) for i in range(8)], 2)
    next(outcomes)
    workers = list(reusable_executor._executor._processes.values())  # the pool the batch started
    outcomes.close()  # what an interrupt at the consumer's yield does
    for worker in workers:
        worker.join(5)
    assert workers and not any(w.is_alive() for w in workers)


@needs_two_cores
def test_a_worker_writes_only_where_its_caller_may(tmp_path):
    inside, outside = tmp_path / "out", tmp_path / "elsewhere"
    inside.mkdir()
    outside.mkdir()
    with writing_into(inside):
        written = list(spread(writes, [(inside / f"{i}.txt",) for i in range(4)], 2))
        assert sorted(p.name for p in inside.iterdir()) == [p.name for p in written]
        with pytest.raises(OutputError):
            list(spread(writes, [(outside / f"{i}.txt",) for i in range(4)], 2))
    assert not list(outside.iterdir())


@needs_two_cores
def test_a_folder_gives_the_same_bits_on_one_process_and_on_every_core(tmp_path, monkeypatch):
    """Every solve runs on one BLAS thread wherever it runs, so the table does not depend on --jobs."""
    import pandas as pd

    from carpalspec import save_mesh
    from carpalspec.cli import main
    from carpalspec.phantoms import bone_phantom

    monkeypatch.chdir(tmp_path)
    for i in range(5):
        save_mesh(tmp_path / "in" / f"bone{i}.stl", bone_phantom(i, level=3))
    assert main(["gps", "in", "-k", "8", "-q", "-o", "one.csv", "--jobs", "1"]) == 0
    assert main(["gps", "in", "-k", "8", "-q", "-o", "all.csv"]) == 0
    pd.testing.assert_frame_equal(pd.read_csv("one.csv"), pd.read_csv("all.csv"), check_exact=True)
