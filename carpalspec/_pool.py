"""Tasks on every core, the calling process one of the workers.

A worker process spends 0.4-0.5 s importing numpy and scipy before its first task, and the caller
has them already: so the caller computes tasks itself while ``jobs - 1`` workers start and take
theirs. The workers are joblib's reusable loky pool, so in a notebook or a server the next batch
finds them warm. A task runs in the caller's working folder, confined to where the caller may
write. The workers' BLAS has one thread, and the caller's solves run on one, as every solve does by
default (:func:`carpalspec.spectrum`'s ``threads``): two BLAS threads in each of two processes
would oversubscribe two cores.
"""

from __future__ import annotations

import os
from collections import deque
from concurrent.futures import FIRST_COMPLETED, wait

from ._files import confined_as, current_confinement

# Tasks handed to the workers ahead of their current one: enough that a worker that finishes while
# the caller is busy with its own task finds the next one, few enough that the caller, done with
# its own, does not wait long for the queue to drain.
QUEUED_PER_WORKER = 1

# The workers' BLAS and OpenMP pools hold one thread from the start, whatever a task does.
ONE_THREAD = {name: "1" for name in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS")}


def default_jobs() -> int:
    """The cores this process may run on."""
    return len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (os.cpu_count() or 1)


def worker_count(n_jobs: int, n_tasks: int) -> int:
    """Processes for ``n_tasks`` tasks: ``n_jobs`` (0 or -1: one per core), never more than the cores
    or the tasks (a process per requested job would only cost memory)."""
    cores = default_jobs()
    wanted = cores if n_jobs in (0, -1) else n_jobs
    if wanted < 1:
        raise ValueError(f"n_jobs must be >= 1, or 0 / -1 for one per core, got {n_jobs}")
    return max(1, min(wanted, cores, n_tasks))


def _in_worker(folder: str, confinement, function, args):
    """A task in a worker: in the caller's working folder (loky's workers keep the folder of the call
    that started them, and relative paths would be read and written elsewhere) and confinement."""
    if os.getcwd() != folder:
        os.chdir(folder)
    with confined_as(confinement):
        return function(*args)


def spread(function, tasks, jobs: int = 0, *, ordered: bool = True):
    """``function(*task)`` of each of ``tasks`` (tuples of arguments), on ``jobs`` processes (0: one
    per core): this one and ``jobs - 1`` workers, which need ``function`` and the arguments to pickle.

    Yields the results in the tasks' order (``ordered``) or as they finish. A task's exception is
    raised here once the tasks already handed out have ended (at most two per worker); interrupted,
    or closed by its consumer, it stops the workers at once. No task is left running either way.
    """
    tasks = list(tasks)
    jobs = worker_count(jobs, len(tasks))
    if jobs == 1:
        for task in tasks:
            yield function(*task)
        return
    from joblib.externals.loky import get_reusable_executor

    pool = get_reusable_executor(max_workers=jobs - 1, env=ONE_THREAD)
    folder, confinement = os.getcwd(), current_confinement()
    waiting, running, results, next_out = deque(enumerate(tasks)), {}, {}, 0
    try:
        while waiting or running or results:
            while waiting and len(running) < (jobs - 1) * (1 + QUEUED_PER_WORKER):
                i, task = waiting.popleft()
                running[pool.submit(_in_worker, folder, confinement, function, task)] = i
            for future in [f for f in running if f.done()]:
                results[running.pop(future)] = future.result()
            if ordered:
                while next_out in results:
                    yield results.pop(next_out)
                    next_out += 1
            else:
                yield from (results.pop(i) for i in list(results))
            if waiting:  # this process's own share
                i, task = waiting.popleft()
                results[i] = function(*task)
            elif running:
                wait(running, return_when=FIRST_COMPLETED)
    except Exception:  # a task failed: the few handed out end, and the pool stays warm
        wait(running)
        raise
    except BaseException:  # interrupted, or the consumer stopped: at once
        stop_workers()
        raise


def stop_workers() -> None:
    """Stop joblib's worker processes now (an interrupted batch): loky keeps them 300 s otherwise."""
    from joblib.externals.loky import reusable_executor

    executor = reusable_executor._executor  # the pool joblib used, if any; asking for it would start one
    if executor is not None:  # waiting for its own thread to wind down, not for any task
        executor.shutdown(wait=True, kill_workers=True)
