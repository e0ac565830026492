"""Run a batch on a ``dask.distributed`` cluster: schedule, show progress, skip what is current.

An embedded ``LocalCluster`` (one single-threaded worker process per core this process
may use, or ``workers``) unless ``scheduler`` names a running one
(``tcp://HOST:PORT``). Each input is one task (tasks.run_task); a failed input never stops
the others; an input whose record says it ran on the same bytes with the same code is
skipped and its record reused.
"""

from __future__ import annotations

from dataclasses import dataclass, field
import json
import logging
from pathlib import Path
import time
from typing import Callable

from tissue_sim_ros.batch.inputs import expand_inputs
from tissue_sim_ros.batch.tasks import code_version, input_digest, is_current, run_task, task_for
from tissue_sim_ros.errors import ConfigurationError


__all__ = ['BatchResult', 'run_batch', 'require_dask']

#: how long to try to reach a ``--scheduler`` (s): a cluster's scheduler answers in well
#: under a second on a LAN; the rest is for one that is still starting
CONNECT_TIMEOUT_S = 20.0


def require_dask():
    """Return ``dask.distributed``, or a clear error naming the extra that installs it."""
    try:
        import dask.distributed as dd
    except ImportError:
        raise ConfigurationError(
            "tissue-sim batch needs dask's distributed scheduler: pip install "
            "'tissue_sim_ros[batch]' (the README's set-up installs it)") from None
    return dd


@dataclass
class BatchResult:
    """The records of a batch (one per input, in input order) and how it ran."""

    records: list = field(default_factory=list)
    skipped: int = 0
    cluster: str = ''
    workers: int = 0
    seconds: float = 0.0

    @property
    def failed(self) -> list:
        """Return the records of failed inputs."""
        return [r for r in self.records if r['status'] == 'failed']

    @property
    def diverged(self) -> list:
        """Return the records of replays beyond their tolerance."""
        return [r for r in self.records if r['status'] == 'diverged']


def _eta(done: int, total: int, elapsed: float) -> str:
    if done == 0:
        return '?'
    return f'{elapsed / done * (total - done):.0f} s'


def run_batch(command: str, patterns: list[str], out: str | Path, extra: list[str] | None = None,
              scheduler: str | None = None, workers: int | None = None,
              progress: Callable[[str], None] | None = None) -> BatchResult:
    """Run ``tissue-sim COMMAND INPUT EXTRA...`` for every input; write ``out``/tasks etc.

    Parameters
    ----------
    command : {"diagnose", "fit", "materials", "replay"}
    patterns : list of str
        Files, folders and globs (inputs.expand_inputs).
    out : path
        The batch's folder: ``results/`` (each command's JSON), ``logs/``, ``tasks/``
        (records), ``batch.json`` (the whole run).
    extra : list of str
        Options passed to every single command (e.g. ``--model wiechert-nonlinear``).
    scheduler : str or None
        Address of a running dask scheduler; None: an embedded LocalCluster.
    workers : int or None
        LocalCluster worker processes (None: one per core this process may use).
    """
    say = progress or (lambda msg: None)
    extra = list(extra or [])
    out = Path(out)
    inputs = expand_inputs(command, patterns)
    t0 = time.perf_counter()
    version = code_version()
    tasks = [task_for(command, p, extra, out) for p in inputs]
    digests = [input_digest(p) for p in inputs]
    result = BatchResult()
    records: dict[str, dict] = {}
    todo = []
    for task, digest in zip(tasks, digests):
        if is_current(task, digest, version):
            records[task['key']] = json.loads(Path(task['record']).read_text(encoding='utf-8'))
            result.skipped += 1
        else:
            todo.append((task, digest))
    say(f'batch {command}: {len(tasks)} inputs, {result.skipped} current (skipped), '
        f'{len(todo)} to run')
    if todo:
        dd = require_dask()
        from tissue_sim_ros.core.identification.parallel import default_workers

        cluster = None
        if scheduler:
            try:
                client = dd.Client(scheduler, timeout=f'{CONNECT_TIMEOUT_S}s')
            except (OSError, TimeoutError, ValueError) as exc:
                raise ConfigurationError(
                    f'--scheduler {scheduler}: cannot reach a dask scheduler there ({exc})'
                ) from None
            result.cluster = f'scheduler {scheduler}'
        else:
            n = workers or default_workers()
            cluster = dd.LocalCluster(n_workers=n, threads_per_worker=1, processes=True,
                                      dashboard_address=None, silence_logs=logging.ERROR)
            client = dd.Client(cluster)
            result.cluster = f'embedded LocalCluster, {n} worker process(es)'
        try:
            result.workers = len(client.scheduler_info().get('workers', {}))
            say(f'{result.cluster} ({result.workers} worker(s), one task each; the per-task '
                'fork pool is off inside the workers)')
            futures = {client.submit(run_task, task, digest, version, key=f'tissue-sim-'
                                     f'{task["key"]}-{time.time_ns()}', pure=False): task
                       for task, digest in todo}
            done = failed = 0
            t_run = time.perf_counter()
            for fut in dd.as_completed(futures):
                task = futures[fut]
                try:
                    rec = fut.result()
                except Exception as exc:  # the worker died: the input still gets its row
                    rec = {**task, 'status': 'failed', 'error': f'worker lost: {exc}',
                           'seconds': float('nan')}
                records[task['key']] = rec
                done += 1
                failed += rec['status'] == 'failed'
                running = min(len(todo) - done, max(result.workers, 1))
                say(f'[{done}/{len(todo)} done, {failed} failed, {running} running, ETA '
                    f'{_eta(done, len(todo), time.perf_counter() - t_run)}] '
                    f'{Path(task["input"]).name}: {rec["status"]}'
                    + (f' ({rec["seconds"]:.1f} s)' if rec.get('seconds') == rec.get('seconds')
                       else '')
                    + (f': {rec["error"]}' if rec.get('error') else ''))
        finally:
            client.close()
            if cluster is not None:
                cluster.close()
    result.records = [records[t['key']] for t in tasks]
    result.seconds = time.perf_counter() - t0
    out.mkdir(parents=True, exist_ok=True)
    (out / 'batch.json').write_text(json.dumps({
        'command': command, 'extra': extra, 'cluster': result.cluster,
        'workers': result.workers, 'skipped': result.skipped, 'seconds': result.seconds,
        'code_version': version, 'records': result.records}, indent=1), encoding='utf-8')
    return result
