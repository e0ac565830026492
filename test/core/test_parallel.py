"""parallel_map: results in item order, every result reported once, costliest handed out first."""

import os
import time

import numpy as np
import pytest

from tissue_sim_ros.core.identification import parallel
from tissue_sim_ros.core.identification.parallel import parallel_map
from tissue_sim_ros.errors import ConfigurationError


def _job(item):
    """Sleep ``item`` s; return (item, start time, pid)."""
    start = time.monotonic()
    time.sleep(item)
    return item, start, os.getpid()


needs_fork = pytest.mark.skipif(
    'fork' not in parallel.multiprocessing.get_all_start_methods(), reason='no fork here')


@needs_fork
def test_the_costliest_item_is_handed_out_first_and_results_keep_the_item_order():
    items = [0.05, 0.05, 0.05, 1.0]
    seen = []
    out = parallel_map(_job, items, 2, lambda x, r: seen.append(r[0]), costs=[1, 1, 1, 8])
    assert [r[0] for r in out] == items
    assert sorted(seen) == sorted(items) and len(seen) == len(items)
    assert len({r[2] for r in out}) == 2 and os.getpid() not in {r[2] for r in out}
    # the long one went out first: at most one short one (taken by the other worker as it
    # came up) started before it
    assert out[3][1] < sorted(r[1] for r in out[:3])[1]
    # and the short ones ran beside it, on the other worker (handed out last, the long one
    # would have run after them; a second of margin for a loaded machine)
    assert all(r[2] != out[3][2] for r in out[:3])
    # results are reported as they arrive: the short ones before the long one
    assert seen[-1] == 1.0


@needs_fork
def test_without_costs_items_are_handed_out_in_their_order():
    out = parallel_map(_job, [0.2, 0.05, 0.05], 2)
    assert [r[0] for r in out] == [0.2, 0.05, 0.05]
    assert out[0][1] <= out[2][1]


def test_one_worker_runs_in_this_process_in_item_order():
    seen = []
    out = parallel_map(_job, [0.0, 0.01], 1, lambda x, r: seen.append(x), costs=[1, 5])
    assert [r[0] for r in out] == [0.0, 0.01] and seen == [0.0, 0.01]
    assert {r[2] for r in out} == {os.getpid()}


def test_costs_must_match_the_items():
    with pytest.raises(ValueError, match='2 costs for 3 items'):
        parallel_map(_job, [0.0, 0.0, 0.0], 2, costs=[1, 2])


def test_a_fits_evaluation_is_timed_with_its_free_parameters():
    from tissue_sim_ros.core.identification.effects import ModelSpec
    from tissue_sim_ros.core.identification.fitting import evaluation_seconds, fit
    from tissue_sim_ros.core.identification.synth import synthesize

    spec = ModelSpec('wiechert-linear')
    data, _ = synthesize(spec, noise_N=0.003, seed=1)
    f = fit(spec, data, starts=1, uncertainty=False, max_nfev=5)
    seconds, n_free = evaluation_seconds(spec.plus('force_bias'), data, f.params.values())
    assert n_free == f.n_free + 1 and 0.0 < seconds < 1.0


def test_a_held_out_refit_whose_linearised_start_was_refused_is_handed_out_first(monkeypatch):
    """A fold where the model is far from linear runs to its cap: it must not start last.

    On a 1 kHz lag cell that base fold ran to its cap (14 s), the others 1-3 s; its start
    is the full-data optimum itself, which is how held_out_errors tells it apart.
    """
    from tissue_sim_ros.core.identification import diagnosis as D
    from tissue_sim_ros.core.identification.effects import ModelSpec
    from tissue_sim_ros.core.identification.fitting import fit
    from tissue_sim_ros.core.identification.synth import synthesize

    spec = ModelSpec('wiechert-linear')
    data, _ = synthesize(spec, noise_N=0.003, seed=1)
    values = fit(spec, data, starts=1, uncertainty=False, max_nfev=5).params.values()

    def starts(s, e, v, masks, fixed):
        # every step taken, but the second model's third fold: that start is the optimum
        return [dict(v) if (s.effects and i == 2) else {k: x * 1.01 for k, x in v.items()}
                for i in range(len(masks))]

    monkeypatch.setattr(D, 'subset_refit_starts', starts)
    seen = {}

    def record(fn, jobs, workers, on_result=None, costs=None):
        seen.update(jobs=jobs, costs=costs)
        return [(np.array([1.0]), np.array([0.0]))] * len(jobs)

    monkeypatch.setattr(D, 'parallel_map', record)
    biased = spec.plus('force_bias')
    models = [(spec, values), (biased, {**values, 'bias': 0.01})]
    D.held_out_errors(models, data, [], workers=2)
    costs = seen['costs']
    k = D.CV_FOLDS
    assert len(costs) == len(seen['jobs']) == 2 * k
    assert int(np.argmax(costs)) == k + 2
    # the refused fold is expected to run to its cap, the others one iteration
    cap = seen['jobs'][k + 2][5]  # (spec, experiments, start, fixed, mask, cap, workers)
    assert costs[k + 2] / costs[k + 3] == pytest.approx(cap)
    # one model's folds cost alike where every step was taken
    assert len(set(costs[:k])) == 1
    # serial: no costs to compute
    D.held_out_errors(models, data, [], workers=1)
    assert seen['costs'] is None


@needs_fork
def test_a_fit_in_a_daemonic_worker_solves_its_starts_there():
    # a node's refit runs in a daemonic pool process (nodes/common/worker.py), which may not
    # have children: a fit of several starts there must keep them in that process, and
    # give what the same fit gives here
    import multiprocessing

    from tissue_sim_ros.core.identification.effects import ModelSpec
    from tissue_sim_ros.core.identification.fitting import fit
    from tissue_sim_ros.core.identification.synth import synthesize

    data, _ = synthesize(ModelSpec('sls'), noise_N=0.002, seed=4)
    assert parallel.pool_available(2) and not parallel.pool_available(1)
    with multiprocessing.get_context('spawn').Pool(processes=1) as pool:
        assert pool.apply(parallel.pool_available, (2,)) is False
        there = pool.apply(fit, (ModelSpec('sls'), data),
                           {'starts': 2, 'uncertainty': False, 'workers': 2})
    here = fit(ModelSpec('sls'), data, starts=2, uncertainty=False, workers=1)
    assert there.starts['costs'] == here.starts['costs'] and there.rss == here.rss


def test_the_workers_variable_sets_the_default_and_a_bad_value_says_what_was_expected(
        monkeypatch):
    monkeypatch.delenv(parallel.WORKERS_ENV, raising=False)
    assert parallel.default_workers() == len(os.sched_getaffinity(0))
    monkeypatch.setenv(parallel.WORKERS_ENV, ' 3 ')
    assert parallel.default_workers() == 3
    monkeypatch.setenv(parallel.WORKERS_ENV, '1')
    assert parallel.default_workers() == 1
    for bad in ('0', '-2', 'two', '1.5'):
        monkeypatch.setenv(parallel.WORKERS_ENV, bad)
        expected = rf"TISSUE_SIM_WORKERS='{bad}'.*integer >= 1"
        with pytest.raises(ConfigurationError, match=expected):
            parallel.default_workers()


def test_a_diagnosis_with_one_worker_stays_in_this_process(monkeypatch):
    # its candidates' fits ran their starts on a pool of the default size (the cores), so
    # a "serial" diagnosis forked; with the default at 2 any pool would show here
    from tissue_sim_ros.core.identification.diagnosis import diagnose
    from tissue_sim_ros.core.identification.effects import ModelSpec
    from tissue_sim_ros.core.identification.synth import synthesize

    monkeypatch.setenv(parallel.WORKERS_ENV, '2')
    pools = []

    class NoPool:
        def __init__(self, *args, **kwargs):
            pools.append(kwargs)
            raise AssertionError('a worker pool in a diagnosis with workers=1')

    data, _ = synthesize(ModelSpec('sls', ('extra_relaxation',)), noise_N=0.002, seed=4)
    monkeypatch.setattr(parallel, 'ProcessPoolExecutor', NoPool)
    # nor any Jacobian column threads: the held-out refits and the identifiability refits
    # took the default worker count (the cores) for theirs
    from tissue_sim_ros.core.identification import fitting

    threads = []
    monkeypatch.setattr(fitting, 'column_map', lambda n: threads.append(n) or None)
    d = diagnose(ModelSpec('sls'), data, starts=3, workers=1, effects=['extra_relaxation',
                                                                       'force_bias'])
    assert pools == [] and d.recommended == 'extra_relaxation'
    assert threads and set(threads) == {1}, sorted(set(threads))
    assert parallel.pool_available(2)  # a pool would have been taken where one was asked


def test_a_fits_jacobian_columns_run_on_threads_and_give_the_same_fit(monkeypatch):
    import threading

    from tissue_sim_ros.core.identification import force_memo
    from tissue_sim_ros.core.identification.effects import ModelSpec
    from tissue_sim_ros.core.identification.fitting import fit
    from tissue_sim_ros.core.identification.synth import synthesize

    assert parallel.column_map(1) is None and parallel.column_map(0) is None
    # one pool per process and size
    assert parallel.column_map(2).__self__ is parallel.column_map(2).__self__
    spec = ModelSpec('wiechert-nonlinear', ('sensor_lag',))
    data, _ = synthesize(spec, noise_N=0.004, seed=3)
    names = []
    run = force_memo.FORCE_MEMO.force

    def noting(*args, **kwargs):
        names.append(threading.current_thread().name)
        return run(*args, **kwargs)

    monkeypatch.setattr(force_memo.FORCE_MEMO, 'force', noting)
    one = fit(spec, data, starts=1, bootstrap=0, workers=1)
    assert names and all(n == 'MainThread' for n in names)
    names.clear()
    two = fit(spec, data, starts=1, bootstrap=0, workers=2)
    assert sum(n.startswith('jacobian') for n in names) > len(names) // 2
    assert two.nfev == one.nfev and two.rss == one.rss
    assert [q.value for q in two.params] == [q.value for q in one.params]


def test_an_identifiability_refit_takes_the_diagnosis_workers_for_its_columns(monkeypatch):
    # the full refit at an effect's plausible size took the default (the cores) for its
    # Jacobian's columns, so a diagnosis with workers=1 ran them on threads
    from tissue_sim_ros.core.identification import fitting, identifiability
    from tissue_sim_ros.core.identification.effects import ModelSpec
    from tissue_sim_ros.core.identification.fitting import FIT_MAX_STEP_S
    from tissue_sim_ros.core.identification.synth import synthesize, true_parameters

    monkeypatch.setenv(parallel.WORKERS_ENV, '2')
    spec = ModelSpec('sls')
    data, _ = synthesize(spec, noise_N=0.002, seed=4)
    base = identifiability._Base(spec, true_parameters(spec).values(), data, FIT_MAX_STEP_S)
    threads = []
    monkeypatch.setattr(fitting, 'column_map', lambda n: threads.append(n) or None)
    for workers in (1, 3):
        left = identifiability._refit_left(spec, base, base.pred * 1.01, workers)
        assert left.shape == base.pred.shape and np.all(np.isfinite(left))
        assert threads and set(threads) == {workers}, (workers, sorted(set(threads)))
        threads.clear()
