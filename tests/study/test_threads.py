"""The statistics' cells on parallel threads: the same tables as on one, in order, and an early stop
that starts nothing more."""

import threading
import time

import numpy as np
import pytest

from carpalspec.study.analysis import StudyOptions
from carpalspec.study.table1 import group_tests
from carpalspec.study.threads import ordered_map


def gps_table(seed=0, per_group=6, k=12):
    rng = np.random.default_rng(seed)
    rows = []
    for bone in ("lunate", "scaphoid", "capitate"):
        for side in ("right", "left"):
            for group, shift in (("female", 0.0), ("male", 0.004)):
                for s in range(per_group):
                    gps = 1 / np.sqrt(np.arange(1, k + 1)) + 0.01 * rng.standard_normal(k) + shift
                    row = {"subject": f"{group[0]}{s}", "group": group, "side": side, "bone": bone}
                    row |= {f"gps_{i + 1}": v for i, v in enumerate(gps)}
                    row |= {f"gps_raw_{i + 1}": 30 * v for i, v in enumerate(gps)}
                    rows.append(row)
    return rows


def test_threads_give_the_tables_of_one():
    table, options = gps_table(), StudyOptions(n_coordinates=8, classifier_permutations=9)
    seen = []
    one = group_tests(table, options)
    two = group_tests(table, options, threads=2, on_cell=lambda *a: seen.append(a))
    assert one[0].equals(two[0]) and one[1].equals(two[1])
    cells = list(zip(one[0].bone, one[0].side))
    assert [(b, s, d) for b, s, d, _ in seen] == [(b, s, i) for i, (b, s) in enumerate(cells, 1)]


def test_ordered_map_keeps_the_order_of_its_items():
    def slow(i):
        time.sleep(0.02 * (5 - i % 5))  # the early items finish last
        return i, threading.current_thread().name

    out = list(ordered_map(slow, range(10), threads=2))
    assert [i for i, _ in out] == list(range(10))
    assert {name for _, name in out} == {"carpalspec-cell_0", "carpalspec-cell_1"}
    assert [name for _, name in ordered_map(slow, range(3), threads=1)] == [threading.current_thread().name] * 3


def test_a_failing_cell_starts_no_other():
    started = []

    def cell(i):
        started.append(i)
        time.sleep(0.05)
        if i == 1:
            raise ValueError("cell 1")
        return i

    with pytest.raises(ValueError, match="cell 1"):
        list(ordered_map(cell, range(20), threads=2))
    time.sleep(0.2)
    assert len(started) <= 4  # the two running and at most the two started as they ended; not 20


def test_blas_is_on_one_thread_inside_and_as_before_after():
    from threadpoolctl import threadpool_info, threadpool_limits

    def blas_threads(_=None):  # OpenMP's count is per thread: BLAS's is the process's
        return [i["num_threads"] for i in threadpool_info() if i["user_api"] == "blas"]

    with threadpool_limits(limits=2):
        before = blas_threads()
        inside = list(ordered_map(blas_threads, range(2), threads=2))
        assert before and all(n == 2 for n in before)
        assert all(n == 1 for counts in inside for n in counts)
        assert blas_threads() == before


def test_a_callback_that_raises_stops_the_cells_still_queued(monkeypatch):
    """An interrupted progress bar (the callback raises) ends the threads' work: no cell is started
    after it. Every cell but the first waits until the callback has raised and then 0.3 s more, so
    the threads cannot run ahead of the caller however the machine schedules them (under a loaded
    suite they once computed a fourth cell before the caller took the first result)."""
    import carpalspec.study.table1 as table1

    computed = []
    real = table1._cell
    stopped = threading.Event()

    def counting(*args, **kwargs):
        computed.append(args[:2])
        if len(computed) > 1:
            assert stopped.wait(30)
            time.sleep(0.3)
        return real(*args, **kwargs)

    def interrupt(bone, side, done, total):
        stopped.set()
        raise KeyboardInterrupt

    monkeypatch.setattr(table1, "_cell", counting)
    options = StudyOptions(n_coordinates=8, classifier_permutations=9)
    with pytest.raises(KeyboardInterrupt) as raised:
        group_tests(gps_table(), options, threads=2, on_cell=interrupt)
    time.sleep(0.5)
    assert len(computed) <= 3, raised  # the first, the one beside it, at most one started as it ended
