"""The statistics' cells on parallel threads.

The bones and sides of a study are tested independently, and the work of each is numpy on arrays of
relabellings, which runs outside the GIL: two threads on two cores take about half the time, with
no process to start and nothing to pickle. BLAS is held at one thread meanwhile (its own threads
would fight the cells' for the same cores). Each cell's numbers are those it has alone.
"""

from __future__ import annotations

from concurrent.futures import ThreadPoolExecutor


def ordered_map(function, items, threads: int = 1):
    """``function(item)`` of each of ``items``, yielded in their order, on up to ``threads`` threads.

    Stopped early (an exception, an interrupt, a consumer that breaks off), it waits only for the
    items already running and starts no others.
    """
    items = list(items)
    threads = max(1, min(int(threads), len(items)))
    if threads == 1:
        yield from map(function, items)
        return
    from threadpoolctl import threadpool_limits

    pool = ThreadPoolExecutor(threads, thread_name_prefix="carpalspec-cell")
    try:
        with threadpool_limits(limits=1):
            yield from pool.map(function, items)
    finally:
        pool.shutdown(wait=True, cancel_futures=True)
