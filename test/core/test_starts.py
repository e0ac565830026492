"""Where a fit starts (starts.py): data-chosen starts, the stopping rule, the optimum check."""

import math

import numpy as np
import pytest

from tissue_sim_ros.core.identification import synth
from tissue_sim_ros.core.identification.effects import ModelSpec, parameters_for
from tissue_sim_ros.core.identification.fitting import _Problem, check_optimum, fit
from tissue_sim_ros.core.identification.starts import (
    AUTO_MIN_STARTS,
    auto_start_count,
    describe_starts,
    lag_start,
    onset_profile_starts,
    relaxation_start,
    relaxation_times,
    StartLog,
)
from tissue_sim_ros.core.mechanics import trajectories as P
from tissue_sim_ros.errors import ConfigurationError

MM_MIN = P.MM_PER_MIN
NOISE_N = 0.004
DEPTH_M = 5e-3


def _data(spec: ModelSpec, rates=(100, 750), hold_s=2.0, noise_N=NOISE_N, **values):
    protocols = [synth.load_hold_unload(r * MM_MIN, DEPTH_M, hold_s, f'ramp{r}') for r in rates]
    truth = dict(synth.true_parameters(spec).values(), **values)
    params = parameters_for(spec.build(), truth, 'truth')
    exps, _ = synth.synthesize(spec, noise_N=noise_N, seed=0, params=params, protocols=protocols)
    return exps, truth


def test_the_best_is_counted_within_one_percent_at_its_exact_boundary():
    log = StartLog()
    log.add('guess', 1.0, np.zeros(2))
    log.add('random 1', 1.01, np.array([0.0, 0.1]))       # exactly 1 % above: counts
    log.add('random 2', 1.0101, np.array([5.0, 5.0]))     # just beyond: does not
    log.add('random 3', 2.0, np.array([9.0, 9.0]))
    assert log.at_best() == [0, 1]
    assert log.confirmed() and not log.confirmed(needed=3)
    assert log.spread() == pytest.approx(math.exp(0.1))  # only the starts at the best
    figures = log.as_dict()
    assert (figures['run'], figures['at_best'], figures['best_start']) == (4, 2, 'guess')
    assert describe_starts(figures).startswith('2 of 4 starts reached the best cost within 1 %')
    alone = StartLog()
    alone.add('guess', 1.0, np.zeros(2))
    alone.add('random 1', 1.5, np.ones(2))
    assert alone.spread() == 1.0 and not alone.confirmed()
    assert 'no other start confirms it' in alone.describe()


def test_auto_runs_more_starts_with_more_free_parameters():
    assert auto_start_count(0) == AUTO_MIN_STARTS
    assert auto_start_count(4) == AUTO_MIN_STARTS + 1
    assert auto_start_count(5) == AUTO_MIN_STARTS + 2
    assert auto_start_count(13) == AUTO_MIN_STARTS + 4


def test_a_bad_start_count_is_a_clear_error():
    exps, _ = _data(ModelSpec('sls'))
    for bad in (0, -2, 'many', 2.5):
        with pytest.raises(ConfigurationError, match='starts'):
            fit(ModelSpec('sls'), exps, starts=bad, uncertainty=False)


def test_auto_stops_once_two_starts_agree_and_an_integer_runs_every_start():
    exps, _ = _data(ModelSpec('sls'))
    auto = fit(ModelSpec('sls'), exps, uncertainty=False)
    assert auto.starts['run'] == AUTO_MIN_STARTS and auto.starts['stopped_early']
    assert auto.starts['at_best'] >= 2
    assert auto.rmse_N < 1.05 * NOISE_N
    five = fit(ModelSpec('sls'), exps, starts=5, uncertainty=False)
    # the guess, four perturbations and the one data-chosen start (the holds' relaxation)
    assert five.starts['run'] == 6 and not five.starts['stopped_early']
    assert [lab.split(' (')[0] for lab in five.starts['labels']] == [
        'guess', 'relaxation times from the holds', 'random 1', 'random 2', 'random 3',
        'random 4']
    assert five.rmse_N == pytest.approx(auto.rmse_N, rel=1e-3)


def test_the_onset_profile_escapes_the_plateau_beyond_the_deepest_depth():
    """An onset started beyond the data moves no force: the local fit cannot leave it."""
    spec = ModelSpec('sls', ('lateral_tension',))
    exps, truth = _data(spec, xlat=0.5 * DEPTH_M, klat=1e5)
    init = dict(truth, xlat=1.5 * DEPTH_M)
    local = fit(spec, exps, starts=2, init=init, perturb=['klat', 'xlat'], uncertainty=False,
                data_starts=False)
    assert local.rmse_N > 10 * NOISE_N  # stuck on the plateau: the old strategy's failure
    profiled = fit(spec, exps, starts=2, init=init, perturb=['klat', 'xlat'], uncertainty=False)
    assert profiled.rmse_N < 1.05 * NOISE_N
    assert profiled.params['xlat'].value == pytest.approx(0.5 * DEPTH_M, rel=0.05)
    assert profiled.starts['best_start'].startswith('profile xlat=')


def test_the_profile_holds_the_onset_over_the_depth_range_and_keeps_the_best():
    spec = ModelSpec('sls', ('lateral_tension',))
    exps, truth = _data(spec, xlat=0.85 * DEPTH_M, klat=1e5)
    problem = _Problem(spec, exps, dict(truth, xlat=0.1 * DEPTH_M), None, 0.1)
    theta0 = problem.transform.to_theta(problem.guess)
    movable = np.array([n in ('klat', 'xlat') for n in problem.free])
    found = onset_profile_starts(problem, theta0, movable)
    assert len(found) == 2 and found[0][0] == 'profile xlat=4.25 mm'
    j = problem.free.index('xlat')
    assert math.exp(found[0][1][j]) == pytest.approx(0.85 * DEPTH_M)  # held, not moved
    # only what the warm start adds moves: the base's coordinates are where they began
    base = [i for i, n in enumerate(problem.free) if n not in ('klat', 'xlat')]
    assert np.array_equal(found[0][1][base], theta0[base])
    assert onset_profile_starts(_Problem(ModelSpec('sls'), exps, None, None, 0.1),
                                theta0[:3], movable[:3]) == []


def test_the_lag_start_reads_the_missing_lag_off_the_residual():
    spec = ModelSpec('sls', ('sensor_lag',))
    exps, truth = _data(spec, rates=(750,), noise_N=1e-4, tau_sensor=0.05)
    problem = _Problem(spec, exps, dict(truth, tau_sensor=0.002), None, 0.1)
    theta = problem.transform.to_theta(problem.guess)
    label, start = lag_start(problem, theta)
    tau = math.exp(start[problem.free.index('tau_sensor')])
    assert tau == pytest.approx(0.05, rel=0.25) and label.startswith('lag from residual')
    # at the truth the residual asks for no other lag: no start
    assert lag_start(_Problem(spec, exps, truth, None, 0.1),
                     problem.transform.to_theta(truth)) is None
    assert lag_start(_Problem(ModelSpec('sls'), exps, None, None, 0.1), theta[:3]) is None


def test_check_optimum_finds_a_fit_that_stopped_short_and_confirms_one_that_did_not():
    exps, _ = _data(ModelSpec('sls'))
    short = fit(ModelSpec('sls'), exps, starts=1, max_nfev=2, uncertainty=False)
    check = check_optimum(short, exps, starts=3)
    assert not check.is_optimum and check.ratio > 1.01
    assert check.describe().startswith('NOT the optimum')
    assert check.best.rmse_N < 1.05 * NOISE_N
    done = fit(ModelSpec('sls'), exps, uncertainty=False)
    again = check_optimum(done, exps, starts=3)
    assert again.is_optimum and again.ratio == pytest.approx(1.0, abs=0.01)
    assert again.as_dict()['is_optimum'] is True


def test_relaxation_times_are_read_off_the_holds():
    # the seed-sized linear tissue relaxes with 0.3 s and 100 s branches; a 8-20 s hold
    # resolves the first and shows the second only as slower than itself
    spec = ModelSpec('wiechert-linear')
    exps, _ = synth.synthesize(spec, noise_N=NOISE_N, seed=0)
    taus = relaxation_times(exps)
    longest_hold = 20.0
    assert any(0.2 < t < 0.45 for t in taus), taus
    assert max(taus) == pytest.approx(longest_hold, rel=0.05)
    ramps = [synth.load_hold_unload(100 * MM_MIN, DEPTH_M, 0.0, 'no-hold')]
    no_hold, _ = synth.synthesize(spec, noise_N=NOISE_N, seed=0, protocols=ramps)
    assert relaxation_times(no_hold) == []


def test_the_relaxation_start_places_only_the_branches_it_may_move():
    spec = ModelSpec('wiechert-linear')
    exps, truth = _data(spec)
    problem = _Problem(spec, exps, truth, None, 0.1)
    theta = problem.transform.to_theta(problem.guess)
    movable = np.array([n in ('k2', 'b2') for n in problem.free])
    tau1 = truth['b1'] / truth['k1']
    # b1's time constant is taken: the movable branch gets the time farthest from it
    label, start = relaxation_start(problem, theta, movable, [tau1 * 1.1, 40.0])
    values = problem.transform.to_values(start)
    assert values['b2'] / values['k2'] == pytest.approx(40.0)
    assert values['b1'] == pytest.approx(truth['b1']) and label.endswith('(40 s)')
    everything = np.ones(len(problem.free), dtype=bool)
    _, start = relaxation_start(problem, theta, everything, [40.0, 0.5])
    values = problem.transform.to_values(start)
    assert (values['b1'] / values['k1'], values['b2'] / values['k2']) == pytest.approx((0.5, 40))
    assert relaxation_start(problem, theta, movable, []) is None


def test_auto_does_not_stop_on_starts_that_agree_far_above_the_noise():
    """The bench's miss: three starts agreed at 47x the noise; a fourth reached the noise.

    A grid cell (project synth): Table 10.1's nonlinear tissue, a depth sequence, AR(1)
    noise at 250 Hz, a 0.25 s sensor lag. The guess, the holds' relaxation start and the
    first perturbation all end with the lag at its lower bound; ``auto`` must keep going
    while the best is above the measured noise.
    """
    from tissue_sim_ros.core.identification import grid as G

    cell = G.Cell('table10.1-nonlinear', 'depth-sequence', 'ar1-0.7-250Hz', 'sensor_lag')
    data, _, spec, sigma = G.cell_data(cell)
    f = fit(spec, data, uncertainty=False)
    assert f.rmse_N < 1.05 * sigma, f.starts
    assert f.starts['best_over_noise'] <= 1.15
    assert f.starts['run'] > AUTO_MIN_STARTS  # not stopped at the three that agreed


def test_auto_keeps_going_while_its_starts_agree_far_above_the_noise():
    """The rule the test above was written for, on data that still exercise it.

    That cell's guess now reaches the noise by itself (1.06x, through the lag start), so
    it no longer fails when ``auto`` stops on any agreement (a mutant it let pass). The
    same tissue at 50 Hz fitted without the lag it has: every start ends far above the
    noise (17x), and ``auto`` runs them all.
    """
    from tissue_sim_ros.core.identification import grid as G
    from tissue_sim_ros.core.identification.effects import ModelSpec

    cell = G.Cell('table10.1-nonlinear', 'depth-sequence', 'white-50Hz', 'sensor_lag')
    data, _, spec, _sigma = G.cell_data(cell)
    f = fit(ModelSpec(spec.base), data, uncertainty=False)
    assert f.starts['best_over_noise'] > 5.0
    assert f.starts['run'] > AUTO_MIN_STARTS and not f.starts['stopped_early'], f.starts


@pytest.mark.parametrize('cost, value, expected', [
    ('lsq', 4 * 0.002 ** 2, 1.0),  # four experiments, each at the noise: mean squares
    ('lsq', 4 * (1.15 * 0.002) ** 2, 1.15),
    ('rmse_sum', 4 * 0.002 * 2.0, 2.0),  # the seed's cost: a sum of RMSE
])
def test_a_cost_is_read_as_a_multiple_of_the_noise(cost, value, expected):
    from tissue_sim_ros.core.identification.fitting import _over_noise

    assert _over_noise(value, cost, 4, 0.002) == pytest.approx(expected)
    assert math.isnan(_over_noise(value, cost, 4, math.nan))


@pytest.mark.parametrize('effects', [(), ('sensor_lag',)])
def test_starts_on_worker_processes_give_the_serial_fit(effects, monkeypatch):
    # an integer number of starts is solved on the workers and read back in the starts'
    # order: the same log (labels, costs, end points), optimum and evaluations as in this
    # process; with a free tau_sensor the lag start (here a planted one) still follows the
    # first optimum, which runs before the others
    from tissue_sim_ros.core.identification import fitting as F

    spec = ModelSpec('sls', effects)
    exps, truth = _data(spec, **({'tau_sensor': 0.05} if effects else {}))
    if effects:
        def planted(problem, theta):
            th = theta.copy()
            th[problem.free.index('tau_sensor')] += 1.0
            return ('lag from residual (planted)', th)

        monkeypatch.setattr(F, 'lag_start', planted)
    serial = fit(spec, exps, starts=3, uncertainty=False, workers=1)
    pooled_jobs, real_map = [], F.parallel_map

    def spy(fn, items, workers, *args, **kwargs):
        pooled_jobs.append((fn, len(items), workers))
        return real_map(fn, items, workers, *args, **kwargs)

    monkeypatch.setattr(F, 'parallel_map', spy)
    pooled = fit(spec, exps, starts=3, uncertainty=False, workers=2)
    assert pooled_jobs == [(F._start_job, serial.starts['run'] - (1 if effects else 0), 2)]
    assert pooled.starts['labels'] == serial.starts['labels']
    assert pooled.starts['costs'] == serial.starts['costs']
    assert pooled.rss == serial.rss and pooled.nfev == serial.nfev
    assert pooled.params.values() == serial.params.values()
    if effects:
        assert serial.starts['labels'][1] == 'lag from residual (planted)'
