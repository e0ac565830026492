"""Fitting: recovers known parameters.

Reports uncertainty, flags what the data cannot determine.
"""

import numpy as np
import pytest

from tissue_sim_ros.core.identification.effects import ModelSpec
from tissue_sim_ros.core.identification.fitting import (
    contribution_flags,
    element_contributions,
    fit,
)
from tissue_sim_ros.core.identification.synth import synthesize
from tissue_sim_ros.core.io.data import DataError, read_measurements_csv, write_measurements_csv
from tissue_sim_ros.core.mechanics.presets import parameter_set_named


def test_fit_recovers_truth_with_standard_errors():
    spec = ModelSpec('sls')
    data, truth = synthesize(spec, noise_N=0.002, seed=4)
    res = fit(spec, data, starts=2)
    assert res.rmse_N == pytest.approx(0.002, rel=0.1)
    for p in truth:
        est, se = res.params.value(p.name), res.std_error[p.name]
        assert abs(est - p.value) < 5 * se + 1e-3 * p.value, (p.name, est, p.value, se)
    assert res.correlation.shape == (3, 3)


def test_rmse_sum_cost_works_too():
    spec = ModelSpec('sls')
    data, truth = synthesize(spec, noise_N=0.002, seed=5)
    res = fit(spec, data, starts=1, cost='rmse_sum')
    assert res.rmse_N < 0.003


def test_seed_table_10_1_second_branch_is_flagged():
    """Table 10.1 (nonlinear): the k2 branch carries < 1 % of the force on the seed protocols."""
    spec = ModelSpec('wiechert-nonlinear')
    data, _ = synthesize(
        spec, noise_N=0.001, seed=1, params=parameter_set_named('takacs-nonlinear')
    )
    share = element_contributions(spec, parameter_set_named('takacs-nonlinear'), data)
    assert share['k2'] < 0.01 < share['k1']
    flags = contribution_flags(share)
    assert any(f.startswith('k2:') for f in flags) and not any(f.startswith('k1:') for f in flags)


def test_measurement_csv_roundtrip_and_errors(tmp_path):
    data, _ = synthesize(ModelSpec('sls'), noise_N=0.001, seed=2)
    p = tmp_path / 'm.csv'
    write_measurements_csv(p, data)
    back = read_measurements_csv(p)
    assert [e.name for e in back] == [e.name for e in data]
    assert [e.index_in_specimen for e in back] == [0, 1, 2, 3]
    np.testing.assert_allclose(back[2].force_N, data[2].force_N)
    p.write_text(
        'specimen,experiment,time_s,depth_m,force_N\nA,1,0,0,0\nA,1,0.1,0,0\nA,1,0.05,0,0\n'
    )
    with pytest.raises(
        DataError, match=r"m.csv:4: time 0.05 s does not increase within experiment '1'"
    ):
        read_measurements_csv(p)
    p.write_text('time_ms,depth_mm,force_mN\n0,0,0\n10,0.1,5\n20,0.2,9\n')
    e = read_measurements_csv(p)[0]
    assert e.force_N[-1] == pytest.approx(0.009) and e.depth_m[-1] == pytest.approx(2e-4)


def test_unreliable_covariance_falls_back_to_bootstrap():
    """A branch the data cannot see: the covariance is flagged and the bootstrap gives errors."""
    spec = ModelSpec('wiechert-nonlinear')
    data, _ = synthesize(
        ModelSpec('wiechert-nonlinear'),
        noise_N=0.001,
        seed=1,
        params=parameter_set_named('takacs-nonlinear'),
    )
    res = fit(
        spec,
        data[:2],
        starts=1,
        init=parameter_set_named('takacs-nonlinear').values(),
        bootstrap=6,
    )
    if res.correlation is None:
        assert any('bootstrap' in f for f in res.flags)
        assert all(np.isfinite(v) for v in res.std_error.values())
    else:  # covariance usable: then the weak branch must show a huge relative error instead
        assert any(f.startswith(('k2', 'kappa2', 'b2')) for f in res.flags), res.flags


def test_model_spec_from_yaml(tmp_path):
    p = tmp_path / 'm.yaml'
    p.write_text('model: wiechert-linear\neffects:\n  - progressive_stiffness\n  - sensor_lag\n')
    spec = ModelSpec.from_yaml(p)
    assert spec.effects == ('progressive_stiffness', 'sensor_lag')
    p.write_text('model: wiechert-linear\neffects: [warp_drive]\n')
    with pytest.raises(KeyError, match='unknown effect'):
        ModelSpec.from_yaml(p)


def test_a_fit_of_many_samples_starts_coarse_and_ends_at_the_full_resolution_optimum(
        monkeypatch):
    # 500 Hz data: the starts run on every m-th sample, the best is refined on all; the
    # result is the full-resolution optimum (the noise reached from the data-scaled
    # guess; a full-resolution fit started there moves no parameter by a tenth of its
    # standard error and the RMSE by under 0.1 %)
    from tissue_sim_ros.core.identification import fitting as F
    from tissue_sim_ros.core.identification.grid import PROTOCOLS
    from tissue_sim_ros.core.identification.synth import true_parameters

    spec, sigma = ModelSpec('wiechert-linear', ('sensor_lag',)), 0.004
    truth = true_parameters(spec, scale={'tau_sensor': 0.12})
    data, _ = synthesize(spec, sigma, 4, truth, PROTOCOLS['sampled-steps']()[::2],
                         rate_hz=500.0)
    assert F.coarse_every(data) > 1
    multi = F.fit(spec, data, starts=2)
    assert multi.coarse_every == F.coarse_every(data)
    assert F._subsample(data[0], 7).time_s[-1] == data[0].time_s[-1]
    monkeypatch.setattr(F, 'COARSE_SAMPLES', 10**9)
    full = F.fit(spec, data, starts=1, init=multi.params.values())
    assert full.coarse_every == 1
    assert multi.rmse_N == pytest.approx(full.rmse_N, rel=1e-3)
    assert multi.rmse_N <= 1.05 * sigma
    for p in full.params:
        se = full.std_error[p.name]
        assert abs(multi.params[p.name].value - p.value) <= 0.1 * se + 1e-12, p.name


def test_the_full_resolution_refinement_stops_on_its_tolerance_where_a_parameter_is_dead(
        monkeypatch):
    # the diagnosis' 1 kHz lag cell (98 574 samples): the base fit leaves k0 near zero (a
    # Jacobian column of ~0), along which the exact trust-region solver crawls (it once ran
    # to its evaluation cap, 490 simulations, 10 s for this one candidate); the refinement
    # stops on its tolerance, at an optimum that a few exact iterations do not improve, in
    # fewer evaluations than the exact solver's refinement from the same coarse optimum
    from scipy.optimize import least_squares

    from tissue_sim_ros.core.identification import fitting as F
    from tissue_sim_ros.core.identification import grid as G
    from tissue_sim_ros.core.identification.diagnosis import _fit_candidate

    cell = G.Cell('seed-linear', 'ramps-into-hold', 'white-1kHz', 'sensor_lag',
                  effect_scale=0.4)
    data, _, truth_spec, _ = G.cell_data(cell)
    spec = ModelSpec(truth_spec.base)
    assert F.coarse_every(data) > 1
    base = F.fit(spec, data, starts=3, uncertainty=False)
    assert base.refine_nfev < base.refine_cap
    cand = _fit_candidate((spec, 'contact_offset', data, 2, base.params.values(), 'all', 1))
    assert 0 < cand.refine_nfev < cand.refine_cap, (cand.refine_nfev, cand.refine_cap)
    problem = F._Problem(cand.spec, data, cand.params.values(), None, F.FIT_MAX_STEP_S)
    theta = problem.transform.to_theta(problem.guess)
    start = float(np.sum(problem.weighted_residuals(theta) ** 2))
    again = least_squares(problem.weighted_residuals, theta, method='trf', x_scale='jac',
                          bounds=(problem.transform.lo, problem.transform.hi), max_nfev=5,
                          diff_step=F.DIFF_STEP)
    assert float(np.sum(again.fun ** 2)) >= start * (1 - 1e-5)
    monkeypatch.setattr(F, 'REFINE_TR_SOLVER', 'exact')
    exact = _fit_candidate((spec, 'contact_offset', data, 2, base.params.values(), 'all', 1))
    print(f'refinement: {cand.refine_nfev} evaluations, RMSE {cand.rmse_N:.8g} N; the exact'
          f" solver's {exact.refine_nfev}, RMSE {exact.rmse_N:.8g} N")
    assert cand.refine_nfev < exact.refine_nfev
    assert cand.rmse_N <= exact.rmse_N * (1 + 1e-4)


def test_a_solve_that_crawls_goes_on_with_lsmr_to_as_low_a_cost_in_fewer_evaluations():
    # a nonlinear Wiechert baseline on 1 606 samples (a 250 Hz cell's every 8th, so a fit
    # without a coarse stage): one of its branches goes dead, and the exact trust-region
    # solver crawls along the valley (each 10 iterations gaining < 1e-3 of the cost); the
    # switch to LSMR from there ends lower, sooner
    from scipy.optimize import least_squares

    from tissue_sim_ros.core.identification import fitting as F
    from tissue_sim_ros.core.identification import grid as G

    cell = G.Cell('fast-nonlinear', 'depth-sequence', 'ar1-0.7-250Hz', 'lateral_tension')
    data, _, truth_spec, _ = G.cell_data(cell)
    data = [F._subsample(e, 8) for e in data]
    assert F.coarse_every(data) == 1
    problem = F._Problem(ModelSpec(truth_spec.base), data, None, None, F.FIT_MAX_STEP_S)
    theta = problem.transform.to_theta(problem.guess)
    cap = 30 * (theta.size + 1)
    switched = F._least_squares(problem.weighted_residuals, theta, problem.transform, cap,
                                'exact')
    exact = least_squares(problem.weighted_residuals, theta, method='trf', x_scale='jac',
                          bounds=(problem.transform.lo, problem.transform.hi), max_nfev=cap,
                          diff_step=F.DIFF_STEP, ftol=1e-7, xtol=1e-7, tr_solver='exact')
    assert exact.status > 0  # the exact solver alone converges too: the same problem
    assert switched.crawled
    assert switched.cost <= exact.cost * (1 + 1e-6), (switched.cost, exact.cost)
    assert switched.nfev < exact.nfev, (switched.nfev, exact.nfev)
    held = F._least_squares(problem.weighted_residuals, theta, problem.transform, cap, 'exact',
                            crawl_switch=False)
    assert not held.crawled and held.nfev == exact.nfev
    # where the exact step is well posed nothing switches (a linear fit of three parameters)
    sls = F._Problem(ModelSpec('sls'), synthesize(ModelSpec('sls'), 0.002, seed=4)[0], None,
                     None, F.FIT_MAX_STEP_S)
    plain = F._least_squares(sls.weighted_residuals, sls.transform.to_theta(sls.guess),
                             sls.transform, 120, 'exact')
    assert not plain.crawled and plain.status > 0


class _Step:
    def __init__(self, cost):
        self.cost = cost


def _feed(crawl, costs):
    """Feed ``costs`` to a least_squares callback; return the iteration it stopped at."""
    for i, c in enumerate(costs):
        try:
            crawl(_Step(c))
        except StopIteration:
            return i
    return None


def test_a_solve_stops_once_a_window_gains_less_than_a_bic_unit():
    from tissue_sim_ros.core.identification import fitting as F

    n, w = 10_000, F.CRAWL_WINDOW
    unit = F.STALL_BIC_UNITS / n  # a BIC unit, as a fraction of the cost
    # a window gaining 1.5 units goes on (and is no crawl: 1.5e-4 < 1e-3 would be one)
    steady = [1.0 * (1 - 0.15 * unit) ** i for i in range(3 * w)]
    assert _feed(F._Crawl(n, switch=False), steady) is None
    # 0.5 units per window: stopped once a window has passed, as a stall, not a crawl
    slow = F._Crawl(n)
    assert _feed(slow, [1.0 * (1 - 0.05 * unit) ** i for i in range(3 * w)]) == w
    assert slow.stalled and not slow.crawled
    # a crawl (above a unit, below CRAWL_GAIN) switches where allowed and stops nothing else
    crawl = F._Crawl(n)
    crawling = [1.0 * (1 - 2e-5) ** i for i in range(3 * w)]
    assert _feed(crawl, crawling) == w and crawl.crawled and not crawl.stalled
    assert _feed(F._Crawl(n, switch=False), crawling) is None
    # no samples given: never a stall
    assert _feed(F._Crawl(0, switch=False), [1.0] * (3 * w)) is None
    # exactly a unit per window is not a stall (the stop is strict): n = 1024 makes every
    # figure exact in binary
    unit = F.STALL_BIC_UNITS / 1024
    assert _feed(F._Crawl(1024, switch=False), [1.0 + unit] + [1.0] * w) is None
    assert _feed(F._Crawl(1024, switch=False), [1.0 + unit / 2] + [1.0] * w) == w


def test_a_stalled_fit_ends_within_the_verdicts_resolution_of_the_full_walk():
    # the crawling baseline of the test above, without the LSMR switch: the exact solver
    # alone walks to its tolerance; stopped on the BIC scale it ends sooner, and the cost
    # it leaves is a few BIC units at most (the verdicts compare at 10)
    from tissue_sim_ros.core.identification import fitting as F
    from tissue_sim_ros.core.identification import grid as G

    cell = G.Cell('fast-nonlinear', 'depth-sequence', 'ar1-0.7-250Hz', 'lateral_tension')
    data, _, truth_spec, _ = G.cell_data(cell)
    data = [F._subsample(e, 8) for e in data]
    problem = F._Problem(ModelSpec(truth_spec.base), data, None, None, F.FIT_MAX_STEP_S)
    theta = problem.transform.to_theta(problem.guess)
    cap, n = 30 * (theta.size + 1), sum(e.time_s.size for e in data)
    walked = F._least_squares(problem.weighted_residuals, theta, problem.transform, cap,
                              'exact', crawl_switch=False)
    stopped = F._least_squares(problem.weighted_residuals, theta, problem.transform, cap,
                               'exact', crawl_switch=False, n_samples=n)
    left = n * (stopped.cost - walked.cost) / walked.cost
    print(f'stopped after {stopped.nfev} of {walked.nfev} evaluations, {left:.2f} BIC units'
          ' above the full walk')
    assert stopped.stalled and not walked.stalled
    assert stopped.nfev < walked.nfev
    assert -1.0 < left < 5.0


def test_a_best_start_that_stalled_walks_on_to_the_optimum_where_asked(monkeypatch):
    # finish_stalled (the default fit's coarse stage): the starts that lose stop on a stall,
    # the best walks on to where a solve without the stop ends; without it, it stays. A
    # stall made to come after 2 iterations, far from the optimum
    from tissue_sim_ros.core.identification import fitting as F

    spec = ModelSpec('sls')
    data, _ = synthesize(spec, 0.002, seed=4)
    problem = F._Problem(spec, data, None, None, F.FIT_MAX_STEP_S)

    def cost_at(n_samples, finish):
        problem.bic_samples = n_samples
        th, _, _ = F._solve(problem, 'lsq', 1, 0, None, None, data_starts=False,
                            finish_stalled=finish)
        return float(np.sum(problem.weighted_residuals(th) ** 2))

    walked = cost_at(0, False)
    monkeypatch.setattr(F, 'CRAWL_WINDOW', 2)
    monkeypatch.setattr(F, 'STALL_BIC_UNITS', 1e9)
    n = sum(e.time_s.size for e in data)
    stopped = cost_at(n, False)
    assert stopped > 1.5 * walked  # the stop came early
    assert cost_at(n, True) == pytest.approx(walked, rel=1e-4)
    assert cost_at(0, True) == pytest.approx(walked, rel=1e-12)  # no stall, nothing to finish


def test_a_fit_stops_on_a_stall_where_it_is_asked_to_on_the_whole_datas_samples(monkeypatch):
    # the starts of a fit of several starts are ranked, so they may stop on a stall (in a
    # coarse stage counting the whole data's samples: on every m-th sample a BIC unit is
    # still one of the whole data); a lone start and the reported optimum's refinement
    # never do by default; a fit compared by BIC ("all") stops everywhere, "none" nowhere
    from tissue_sim_ros.core.identification import fitting as F

    spec = ModelSpec('sls')
    data, _ = synthesize(spec, 0.002, seed=4)
    n = sum(e.time_s.size for e in data)
    seen, solve = [], F._least_squares

    def spy(fun, theta0, tr, max_nfev, tr_solver, crawl_switch=True, n_samples=0, threads=1):
        seen.append(n_samples)
        return solve(fun, theta0, tr, max_nfev, tr_solver, crawl_switch, n_samples, threads)

    monkeypatch.setattr(F, '_least_squares', spy)

    def counted(finish_at_end, **kw):
        # a best start that stalled walks on in one more solve, without the stop (0)
        seen.clear()
        # in this process: a spy does not see the solves of the starts' worker processes
        F.fit(spec, data, uncertainty=False, workers=1, **kw)
        body = seen[:-1] if finish_at_end and seen[-1] == 0 else seen
        return seen, set(body)

    # no coarse stage
    got, ranked = counted(True, starts=2)
    assert len(got) >= 2 and ranked == {n}
    assert counted(False, starts=1)[1] == {0}
    assert counted(False, starts=1, stall_stop='all')[1] == {n}
    assert counted(False, starts=2, stall_stop='none')[1] == {0}
    monkeypatch.setattr(F, 'COARSE_SAMPLES', 200)
    assert F.coarse_every(data) > 1
    for where, in_starts, in_refinement in (('starts', n, 0), ('all', n, n), ('none', 0, 0)):
        got, _ = counted(False, starts=2, stall_stop=where)
        assert len(got) >= 3, where
        # the refinement is the last solve; the starts' (and any finish: 0) before it
        assert set(got[:-1]) <= {in_starts, 0} and got[0] == in_starts, where
        assert got[-1] == in_refinement, where
    with pytest.raises(F.ConfigurationError, match="stall_stop = 'sometimes'"):
        F.fit(spec, data, stall_stop='sometimes')


def test_a_fit_of_one_free_parameter_works():
    # every parameter but one held (a held-out refit where the rest is undetermined), started
    # far off so that steps meet the trust region's edge: the solver must work in one
    # dimension there too (scipy's LSMR subspace step raised IndexError)
    from tissue_sim_ros.core.identification.fitting import coarse_every

    spec = ModelSpec('sls')
    data, truth = synthesize(spec, noise_N=0.002, seed=4, rate_hz=500.0)
    assert coarse_every(data) > 1  # held-out refits of such data take LSMR
    values = truth.values()
    for free in values:
        for far in (0.5, 10.0):
            # a held-out refit: every other time block (the LSMR path, from a far start)
            mask = [(np.arange(e.time_s.size) // 200) % 2 == 0 for e in data]
            res = fit(spec, data, starts=1, init={free: far * values[free]},
                      fixed={k: v for k, v in values.items() if k != free}, uncertainty=False,
                      sample_mask=mask)
            assert res.n_free == 1
            assert res.params.value(free) == pytest.approx(values[free], rel=0.05), (free, far)


def _subset_cost(result, masks):
    """Return the cost a refit on ``masks`` minimises (each experiment's mean square there)."""
    return sum(float(np.mean(r[m] ** 2)) for r, m in zip(result.residuals, masks) if m.any())


def test_a_subset_refit_starts_at_the_linearised_refit_of_that_subset(monkeypatch):
    # the infinitesimal jackknife: from the full-data optimum, one Gauss-Newton step with
    # the full-data Jacobian lands (nearly) at the subset's own optimum; a start that does
    # not lower the subset's cost (here: the step from a negated Jacobian) is not taken
    from tissue_sim_ros.core.identification import fitting as F

    spec = ModelSpec('wiechert-nonlinear')
    data, _ = synthesize(spec, noise_N=0.004, seed=2, rate_hz=200.0)
    full = fit(spec, data, starts=1, uncertainty=False)
    values = full.params.values()
    masks = [[(np.arange(e.time_s.size) // 150 + j + k) % 4 != 0 for j, e in enumerate(data)]
             for k in range(2)]
    # and a fold without the first experiment (the specimen split's kind): its rows weigh
    # nothing there, in the Jacobian as in the residual, and the others' weights change
    masks.append([np.full(e.time_s.size, j != 0) for j, e in enumerate(data)])
    starts = F.subset_refit_starts(spec, data, values, masks)
    assert len(starts) == 3
    for mask, start in zip(masks, starts):
        refit = fit(spec, data, starts=1, init=values, uncertainty=False, sample_mask=mask)
        at_start = fit(spec, data, starts=1, init=start, uncertainty=False, sample_mask=mask,
                       max_nfev=1)
        at_full = _subset_cost(full, mask)
        optimum = _subset_cost(refit, mask)
        gained = at_full - _subset_cost(at_start, mask)
        print(f'subset cost: full-data optimum {at_full:.8g}, linearised start '
              f'{_subset_cost(at_start, mask):.8g}, refit {optimum:.8g}')
        assert at_full > optimum  # the subset's optimum differs from the full data's
        assert gained >= 0.9 * (at_full - optimum)
        assert start != values
        # and it is the Gauss-Newton step of the subset's own least squares (its own
        # residual and Jacobian, the fold's weights in both), computed here independently
        own = F._Problem(spec, data, values, None, F.FIT_MAX_STEP_S, sample_mask=mask)
        tr = own.transform
        theta = tr.to_theta(own.guess)
        jac = F._jacobian(own.weighted_residuals, theta, tr)
        col = np.linalg.norm(jac, axis=0)
        step = np.linalg.lstsq(jac / col, -own.weighted_residuals(theta), rcond=None)[0] / col
        expected = np.clip(theta + step, tr.lo, tr.hi)
        moved = tr.to_theta(dict(own.guess, **start)) - theta
        # (measured 1e-14-2e-9 of the step; with the fold's weights left off the Jacobian,
        # 16 % of it, though that start still gains 91 % of what the refit gains)
        assert np.linalg.norm(moved - (expected - theta)) <= 1e-6 * np.linalg.norm(
            expected - theta), (moved, expected - theta)
    real = F._jacobian
    monkeypatch.setattr(F, '_jacobian', lambda *a: -real(*a))
    assert F.subset_refit_starts(spec, data, values, masks) == [values] * 3


def test_a_fit_in_two_calls_coarse_then_refine_is_the_fit_in_one():
    """A fit's stages one at a time end where the whole fit ends.

    stage='coarse' stops at the coarse-stage optimum; stage='refine' from it runs the
    same solve as stage='all' and only lowers the cost.
    """
    from tissue_sim_ros.core.identification import fitting as F

    spec = ModelSpec('wiechert-linear', ('force_bias',))
    data, _ = synthesize(spec, noise_N=0.003, seed=2, rate_hz=500.0)
    assert F.coarse_every(data) > 1
    kw = {'starts': 2, 'uncertainty': False, 'stall_stop': 'all'}
    whole = F.fit(spec, data, **kw)
    coarse = F.fit(spec, data, stage='coarse', **kw)
    assert coarse.refine_nfev == 0 and coarse.n_samples == whole.n_samples
    refined = F.fit(spec, data, stage='refine', init=coarse.params.values(), **kw)
    assert refined.rss == pytest.approx(whole.rss, rel=1e-12)
    assert refined.refine_nfev > 0 and refined.rss <= coarse.rss
    with pytest.raises(F.ConfigurationError, match="stage = 'fine'"):
        F.fit(spec, data, stage='fine')
