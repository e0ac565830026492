"""The kernel-run memo (force_memo.py): a repeat gives the kernel's own force, nothing else."""

import os
import threading
import time

import numpy as np
import pytest

from tissue_sim_ros.core.identification import synth
from tissue_sim_ros.core.identification.effects import ModelSpec, parameters_for
from tissue_sim_ros.core.identification.fitting import fit
from tissue_sim_ros.core.identification.force_memo import FORCE_MEMO, ForceMemo
from tissue_sim_ros.core.mechanics import trajectories as P
from tissue_sim_ros.core.mechanics.kernels import P_HEAD
from tissue_sim_ros.core.mechanics.models import compile_model

MAX_STEP_S = 1e-3


def _inputs(n=400):
    spec = ModelSpec('wiechert-nonlinear')
    built = spec.build()
    params = parameters_for(built, synth.true_parameters(spec).values(), 'truth')
    compiled = compile_model(built.model, params)
    t = np.arange(n) * 1e-3
    depth = 4e-3 * np.minimum(t / 0.2, 1.0)
    return compiled.kernels, compiled.vector, t, depth


def _direct(family, p, t, depth, max_step_s=MAX_STEP_S):
    f, s, c = np.empty(t.size), np.empty(t.size), np.empty(t.size)
    family.simulate_history(p, t, depth, max_step_s, f, s, c)
    return f


def test_a_repeat_on_equal_copies_of_the_data_is_answered_with_the_kernels_own_force():
    family, p, t, depth = _inputs()
    memo = ForceMemo()
    first = memo.force(family, p, t, depth, MAX_STEP_S)
    assert np.array_equal(first, _direct(family, p, t, depth)) and memo.misses == 1
    # equal copies (a fold's or a stage's own arrays) are the same run
    again = memo.force(family, p.copy(), t.copy(), depth.copy(), MAX_STEP_S)
    assert (memo.hits, memo.misses) == (1, 1)
    assert np.array_equal(again, first) and again is not first
    # the caller owns what it gets: changing it does not change the memo's copy
    again[:] = -1.0
    assert np.array_equal(memo.force(family, p, t, depth, MAX_STEP_S), first)


@pytest.mark.parametrize('change', ['parameter', 'depth', 'one depth sample', 'time',
                                    'one sample time', 'max step'])
def test_any_change_of_the_inputs_is_a_new_run(change):
    family, p, t, depth = _inputs()
    memo = ForceMemo()
    memo.force(family, p, t, depth, MAX_STEP_S)
    p2, t2, d2, h2 = p.copy(), t.copy(), depth.copy(), MAX_STEP_S
    if change == 'parameter':
        p2[P_HEAD] *= 1.0 + 1e-12  # a Jacobian column's step on the first stiffness
    elif change == 'depth':
        d2 = d2 + 1e-4  # a contact offset
    elif change == 'one depth sample':
        d2[201] += 1e-9  # off the key's sparse sample: the full comparison must see it
    elif change == 'time':
        t2 = t2 * 1.5
    elif change == 'one sample time':
        t2[201] += 2e-4  # off the key's sparse sample, still increasing
    else:
        h2 = 2.5e-4
    got = memo.force(family, p2, t2, d2, h2)
    assert (memo.hits, memo.misses) == (0, 2)
    assert np.array_equal(got, _direct(family, p2, t2, d2, h2))


def test_the_memo_keeps_to_its_byte_bound_and_forgets_the_least_recent_first():
    family, p, t, depth = _inputs()
    one = 3 * t.size * 8  # a run's force, time and depth
    memo = ForceMemo(max_bytes=3 * one)
    runs = [p * s for s in (1.0, 1.1, 1.2)]
    for q in runs:
        memo.force(family, q, t, depth, MAX_STEP_S)
    memo.force(family, runs[0], t, depth, MAX_STEP_S)  # the first is now the most recent
    assert memo.hits == 1
    memo.force(family, p * 1.3, t, depth, MAX_STEP_S)  # a fourth: the 1.1 run goes
    assert memo._bytes == 3 * one
    hits = memo.hits
    for q in (runs[0], runs[2]):
        memo.force(family, q, t, depth, MAX_STEP_S)
    assert memo.hits == hits + 2
    memo.force(family, runs[1], t, depth, MAX_STEP_S)
    assert memo.hits == hits + 2 and memo._bytes <= 3 * one
    off = ForceMemo(max_bytes=0)
    for _ in range(2):
        off.force(family, p, t, depth, MAX_STEP_S)
    assert (off.hits, off._bytes) == (0, 0)


def test_a_run_that_moves_one_branch_or_the_equilibrium_follows_the_recorded_run():
    family, p, t, depth = _inputs()
    depth = np.ascontiguousarray(np.where(t > 0.3, 4e-3 - 0.06 * (t - 0.3), depth))
    assert depth.min() < 0.0  # the tool leaves: free steps in every run
    memo = ForceMemo()
    memo.force(family, p, t, depth, MAX_STEP_S)
    branch = P_HEAD + 3 * int(p[0])
    for n, slot in enumerate([branch, branch + 3, P_HEAD, 2], start=1):  # k1, kappa2, k_e, c
        q = p.copy()
        q[slot] = q[slot] * 1.3 if q[slot] else 0.05
        got = memo.force(family, q, t, depth.copy(), MAX_STEP_S)
        assert memo.replays == n
        assert np.array_equal(got, _direct(family, q, t, depth))
    # not followed: every branch moved, another layout, other depths: each recorded
    both = p.copy()
    both[[branch, branch + 1]] *= 1.1
    bonded = p.copy()
    bonded[3] = 1.0
    for q, d in [(both, depth), (bonded, depth), (p * 1.0, depth + 1e-5)]:
        got = memo.force(family, q, t, d, MAX_STEP_S)
        assert memo.replays == 4 and np.array_equal(got, _direct(family, q, t, d))
    # the byte bound of the recorded runs and their count per data set
    steps = t.size - 1
    small = ForceMemo(base_bytes=2 * 5 * steps * 8)  # two runs of two branches' d, e, contact
    for s in (1.0, 1.1, 1.2):
        small.force(family, p * s, t, depth, MAX_STEP_S)
    assert small._base_bytes_used == 2 * 5 * steps * 8
    assert len(small._bases) == 1 and len(next(iter(small._bases.values()))) == 2
    off = ForceMemo(base_bytes=0)
    off.force(family, p, t, depth, MAX_STEP_S)
    q = p.copy()
    q[branch] *= 1.3
    off.force(family, q, t, depth, MAX_STEP_S)
    assert off.replays == 0 and not off._bases


def test_a_fit_with_a_wrapper_effect_is_bit_for_bit_the_fit_without_the_memo():
    spec = ModelSpec('wiechert-nonlinear', ('sensor_lag',))
    truth = dict(synth.true_parameters(spec).values())
    protocols = [synth.load_hold_unload(r * P.MM_PER_MIN, 4e-3, 1.0, f'ramp{r}')
                 for r in (100, 750)]
    exps, _ = synth.synthesize(spec, noise_N=0.004, seed=3,
                               params=parameters_for(spec.build(), truth, 'truth'),
                               protocols=protocols)
    kept = FORCE_MEMO.max_bytes
    try:
        FORCE_MEMO.clear()
        FORCE_MEMO.max_bytes = 0
        plain = fit(spec, exps, starts=1, bootstrap=0, workers=1)
        FORCE_MEMO.max_bytes = kept
        memo = fit(spec, exps, starts=1, bootstrap=0, workers=1)
        # the lag's Jacobian column leaves the kernel's inputs as they were; a branch's
        # column follows the run it is taken at
        assert FORCE_MEMO.hits >= memo.nfev // 10 > 0
        assert FORCE_MEMO.replays >= memo.nfev // 4 > 0
    finally:
        FORCE_MEMO.max_bytes = kept
        FORCE_MEMO.clear()
    assert memo.nfev == plain.nfev and memo.rss == plain.rss
    assert [q.value for q in memo.params] == [q.value for q in plain.params]


@pytest.mark.skipif(not hasattr(os, 'fork'), reason='no fork here')
def test_a_fork_while_another_thread_is_inside_the_memo_waits_for_it():
    family, p, t, depth = _inputs()
    memo = ForceMemo()
    memo.force(family, p, t, depth, MAX_STEP_S)
    inside, leave = threading.Event(), threading.Event()

    def hold():
        with memo._lock:  # a thread in the middle of an update
            inside.set()
            leave.wait(5.0)

    holder = threading.Thread(target=hold)
    holder.start()
    inside.wait(5.0)
    threading.Timer(0.3, leave.set).start()
    started = time.monotonic()
    pid = os.fork()
    if pid == 0:  # the child: its lock must be free, its memo whole
        ok = memo._lock.acquire(timeout=2.0)
        if ok:
            memo._lock.release()
        os._exit(0 if ok and memo.force(family, p, t, depth, MAX_STEP_S) is not None
                 and memo.hits == 1 else 1)
    waited = time.monotonic() - started
    _, status = os.waitpid(pid, 0)
    holder.join()
    assert os.waitstatus_to_exitcode(status) == 0
    assert waited >= 0.25  # the fork waited for the holder to leave
