"""Independent fits on every core: a process pool where the OS can fork, serial otherwise.

The candidate fits, held-out folds and bootstrap refits of a diagnosis are independent.
Threads do not speed them up (measured: two candidate fits on 2 threads took 1.1x the
serial time), because a model evaluation spends a third of its time in Python (parameter
sets, the optimiser) under the GIL. Forked worker processes share the compiled kernels
and the data copy-on-write, so starting them costs milliseconds, not an import.

BLAS is held to one thread while the pool runs: OpenBLAS threads in two processes on two
cores made the same four fits 1.6x *slower* than serial (measured); one each, 1.6x faster.

Within one fit, threads do help a Jacobian's columns (:func:`column_map`): each column is
one kernel run, which releases the GIL, and a long run leaves Python's share small. They
fill the core a pool leaves idle when one fit is left (a refinement or a held-out refit
that outlasts the others): the diagnosis of a 1 kHz lag cell (2 workers, alternating)
took 29.9 and 30.0 s without and 27.3 and 26.9 s with 2 threads per process, its JSON the
same; two small-data cells were not slower (5.8, 6.1 -> 5.5, 5.3 s; 9.5, 10.0 -> 9.0,
9.9 s).
"""

from __future__ import annotations

from concurrent.futures import as_completed, ProcessPoolExecutor, ThreadPoolExecutor
import multiprocessing
import os
from typing import Callable, Iterable, Sequence, TypeVar

from threadpoolctl import threadpool_limits

from tissue_sim_ros.errors import ConfigurationError


__all__ = ['parallel_map', 'default_workers', 'pool_available', 'column_map', 'WORKERS_ENV']

T = TypeVar('T')
R = TypeVar('R')

_IN_WORKER = False  # a worker maps serially: no pools inside pools


def _start_worker() -> None:
    global _IN_WORKER
    _IN_WORKER = True
    threadpool_limits(limits=1)


#: environment variable: the worker processes of a fit or diagnosis that names none (an
#: integer >= 1). The test suite sets 1: its pytest-xdist workers already fill the cores.
WORKERS_ENV = 'TISSUE_SIM_WORKERS'


def default_workers() -> int:
    """Return the worker processes of a fit or diagnosis that names none.

    ``TISSUE_SIM_WORKERS`` where it is set, otherwise the cores this process may use (its
    CPU affinity), at least 1.

    Raises
    ------
    ConfigurationError
        ``TISSUE_SIM_WORKERS`` is set to anything but an integer >= 1.
    """
    text = os.environ.get(WORKERS_ENV, '').strip()
    if text:
        try:
            n = int(text)
        except ValueError:
            n = 0
        if n < 1:
            raise ConfigurationError(
                f'{WORKERS_ENV}={os.environ[WORKERS_ENV]!r}: expected an integer >= 1 (the'
                ' worker processes of a fit or diagnosis), or leave it unset for every core')
        return n
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # not Linux
        return max(1, os.cpu_count() or 1)


_COLUMN_POOLS: dict = {}  # (pid, threads) -> this process's ThreadPoolExecutor


def column_map(threads: int):
    """Return a map over ``threads`` threads for a Jacobian's columns, or None for one.

    least_squares' ``workers``: the columns of a finite-difference Jacobian are evaluated
    as ``map(fun, points)``, and are the same whichever thread runs them (the kernel-run
    memo is thread-safe). One pool per process and size, made again in a forked child
    (threads do not survive a fork).
    """
    threads = int(threads)
    if threads <= 1:
        return None
    key = (os.getpid(), threads)
    pool = _COLUMN_POOLS.get(key)
    if pool is None:
        pool = _COLUMN_POOLS[key] = ThreadPoolExecutor(max_workers=threads,
                                                       thread_name_prefix='jacobian')
    return pool.map


def pool_available(workers: int) -> bool:
    """Return whether :func:`parallel_map` with ``workers`` would use worker processes.

    False with ``workers`` <= 1, inside a worker (no pools inside pools), in a daemonic
    process (which may not have children: a node's refit worker, nodes/common/worker.py)
    or without ``fork``: the caller then keeps its work in this process.
    """
    return (int(workers) > 1 and not _IN_WORKER
            and not multiprocessing.current_process().daemon
            and 'fork' in multiprocessing.get_all_start_methods())


def parallel_map(fn: Callable[[T], R], items: Iterable[T], workers: int,
                 on_result: Callable[[T, R], None] | None = None,
                 costs: Sequence[float] | None = None) -> list[R]:
    """Return ``[fn(x) for x in items]`` in order, on up to ``workers`` forked processes.

    ``fn`` must be a module-level function and ``items`` and the results picklable;
    ``on_result(item, result)`` is called as results arrive (progress lines; in item order
    where it runs serially). ``costs``: the expected cost of each item (any unit); the
    costliest are handed out first, so that no long job starts last while the other
    workers idle (longest-processing-time-first scheduling). With ``workers`` <= 1, a
    single item, inside a worker, or without ``fork`` (Windows, macOS defaults) it runs in
    this process, in item order.
    """
    items = list(items)
    if costs is not None and len(costs) != len(items):
        raise ValueError(f'parallel_map: {len(costs)} costs for {len(items)} items')
    n = min(max(1, int(workers)), len(items))
    if not pool_available(n):
        out = []
        for x in items:
            out.append(fn(x))
            if on_result:
                on_result(x, out[-1])
        return out
    # a stable sort: equal costs keep the items' order
    order = (sorted(range(len(items)), key=lambda i: -costs[i]) if costs is not None
             else list(range(len(items))))
    out: list = [None] * len(items)
    ctx = multiprocessing.get_context('fork')
    with threadpool_limits(limits=1), ProcessPoolExecutor(
            max_workers=n, mp_context=ctx, initializer=_start_worker) as pool:
        futures = {pool.submit(fn, items[i]): i for i in order}
        for done in as_completed(futures):
            i = futures[done]
            out[i] = done.result()
            if on_result:
                on_result(items[i], out[i])
    return out
