"""One background worker process for a node's slow jobs (the predictor's refits).

A fit next to a 1 kHz Python loop runs in a process, not a thread (the GIL slows it
10-40x). The process is spawned, because forking a process that has DDS threads is unsafe.
Unlike ``concurrent.futures.ProcessPoolExecutor``, :meth:`JobWorker.close` ends a job that is
running: the executor's exit handler waits for every running job, so Ctrl-C during a fit
waited for the fit (seconds in a freshly spawned worker that still imports and compiles).
"""

from __future__ import annotations

import multiprocessing
from typing import Any, Callable


class JobWorker:
    """Run one job at a time in a spawned worker process; poll for its result.

    The process starts with the first :meth:`submit`.
    """

    def __init__(self) -> None:
        self._pool = None
        self._running = None  # AsyncResult of the job in the worker, if any

    @property
    def busy(self) -> bool:
        """Whether a submitted job has not been taken with :meth:`result` yet."""
        return self._running is not None

    def submit(self, fn: Callable[[Any], Any], arg: Any) -> None:
        """Start ``fn(arg)`` in the worker (both picklable: ``fn`` at module level)."""
        if self._running is not None:
            raise RuntimeError('JobWorker runs one job at a time: take the result first')
        if self._pool is None:
            self._pool = multiprocessing.get_context('spawn').Pool(processes=1)
        self._running = self._pool.apply_async(fn, (arg,))

    def done(self) -> bool:
        """Whether the submitted job has finished (False with none submitted)."""
        return self._running is not None and self._running.ready()

    def result(self) -> Any:
        """Return the finished job's value (raise its exception) and free the worker."""
        running, self._running = self._running, None
        if running is None or not running.ready():
            raise RuntimeError('no finished job: check done() first')
        return running.get()

    def close(self) -> None:
        """End the worker process now, a running job with it."""
        pool, self._pool, self._running = self._pool, None, None
        if pool is not None:
            pool.terminate()
            pool.join()
