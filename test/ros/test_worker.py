"""JobWorker: the predictor's refit process, which Ctrl-C can end mid-fit."""

import math
import os
import subprocess
import sys
import time

import pytest

from tissue_sim_ros.nodes.common.worker import JobWorker


def _wait_done(worker, timeout_s=60.0):
    end = time.monotonic() + timeout_s
    while not worker.done():
        assert time.monotonic() < end, 'the job did not finish'
        time.sleep(0.01)


def test_a_job_runs_in_the_worker_and_its_result_or_error_comes_back():
    worker = JobWorker()
    try:
        assert not worker.busy and not worker.done()
        worker.submit(math.sqrt, 6.25)
        assert worker.busy
        with pytest.raises(RuntimeError, match='one job at a time'):
            worker.submit(math.sqrt, 1.0)
        _wait_done(worker)
        assert worker.result() == 2.5 and not worker.busy
        worker.submit(math.sqrt, -1.0)  # the same process, a failing job
        _wait_done(worker)
        with pytest.raises(ValueError):
            worker.result()
        assert not worker.busy
    finally:
        worker.close()


def test_close_ends_a_running_job_at_once():
    worker = JobWorker()
    worker.submit(time.sleep, 60.0)
    time.sleep(0.5)
    pids = [p.pid for p in worker._pool._pool]
    t0 = time.monotonic()
    worker.close()
    assert time.monotonic() - t0 < 5.0
    for pid in pids:
        with pytest.raises(ProcessLookupError):
            os.kill(pid, 0)
    assert not worker.busy


def test_a_process_exits_promptly_with_a_job_running():
    # concurrent.futures' exit handler waits for running jobs: the predictor's Ctrl-C once
    # waited for a refit. Here the interpreter must exit while a 60 s job runs.
    code = ('import time\n'
            'from tissue_sim_ros.nodes.common.worker import JobWorker\n'
            'w = JobWorker()\n'
            'w.submit(time.sleep, 60.0)\n'
            'time.sleep(1.0)\n'
            'w.close()\n')
    t0 = time.monotonic()
    subprocess.run([sys.executable, '-c', code], check=True, timeout=30)
    assert time.monotonic() - t0 < 20.0
