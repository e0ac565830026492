"""The diagnosis on data it was not tuned on: a small grid of regimes, protocols and noises.

Each cell is one hard case of the issue that made the grid (identification/grid.py): slow
Table 10.1 branches, another protocol, coloured noise, another sampling rate, another
form of an effect. The large grid is ``bench/bench_diagnosis.py --grid large``.
"""

import math

import cli_run
import numpy as np
import pytest

from tissue_sim_ros.core.identification.diagnosis import (
    diagnose,
    held_out_errors,
    held_out_folds,
)
from tissue_sim_ros.core.identification.effects import ModelSpec
from tissue_sim_ros.core.identification.fitting import fit
from tissue_sim_ros.core.identification.grid import (
    Cell,
    cell_data,
    cells,
    PAIR_GRID,
    PROTOCOLS,
    REGIMES,
    run_cell,
    SMALL_GRID,
    SPECIMEN_FACTOR,
    summarise,
)
from tissue_sim_ros.core.identification.synth import (
    ar1_noise,
    synthesize,
    TRUE_EFFECT_VALUES,
    true_parameters,
)
from tissue_sim_ros.core.mechanics.presets import parameter_set_named


@pytest.mark.parametrize('cell', SMALL_GRID, ids=lambda c: c.label)
def test_small_grid_cell(cell):
    row = run_cell(cell)
    if cell.effect is None:
        assert row['outcome'] == 'clean', row['explanation']
    else:
        assert row['outcome'] == 'hit', row['explanation']
        assert row['refit_over_noise'] <= 1.3


def test_the_fit_issue_case_reaches_the_noise_and_both_effects_are_named_in_two_rounds():
    """Check the fit issue's case end to end.

    Nonlinear Wiechert, lateral tension beyond an onset plus a sensor lag; three ramps to
    5 mm at 20, 100 and 750 mm/min, 62.5 Hz, 4 mN white noise.
    """
    cell = next(c for c in PAIR_GRID if c.regime == 'fast-nonlinear' and c.noise == 'white'
                and c.effect == 'lateral_tension+sensor_lag')
    row = run_cell(cell)
    assert row['outcome'] == 'hit' and len(row['rounds']) == 2, row['explanation']
    assert row['refit_over_noise'] <= 1.05  # the default fit of the true model
    assert row['refit_starts']['at_best'] >= 2
    assert row['baseline_over_noise'] > 3  # the effects are there to find


def test_grid_cells_and_summary_count_what_they_say():
    grid = cells(['seed-linear', 'fast-nonlinear'], ['seed'], ['white'])
    # nonlinear springs are already progressive: that effect is not hidden in them
    assert not any(c.effect == 'progressive_stiffness' and c.regime == 'fast-nonlinear'
                   for c in grid)
    assert sum(c.effect is None for c in grid) == 2
    rows = [
        {'effect': 'a', 'outcome': 'hit', 'refit_over_noise': 1.1, 'seconds': 3.0},
        {'effect': 'b', 'outcome': 'miss', 'refit_over_noise': 1.5, 'seconds': 5.0},
        {'effect': 'c', 'outcome': 'declared not identifiable', 'seconds': 1.0},
        {'effect': 'd', 'outcome': 'absorbed by the base', 'refit_over_noise': 1.0,
         'seconds': 2.0},
        {'effect': None, 'outcome': 'false discovery', 'seconds': 4.0},
        {'effect': None, 'outcome': 'clean', 'seconds': 6.0},
    ]
    s = summarise(rows)
    assert (s['hits'], s['judged'], s['hit_rate']) == (1, 2, 0.5)
    assert (s['false_discoveries'], s['clean'], s['clean_rate']) == (1, 2, 0.5)
    assert (s['declared_not_identifiable'], s['absorbed']) == (1, 1)
    assert s['refit_over_noise_max'] == 1.5 and s['refits_within_1.3'] == 2
    assert s['seconds_median'] == 3.5


def test_regimes_are_the_sets_they_name():
    # Table 10.1's own values, not the seed-sized ones the diagnosis was tuned on
    values = REGIMES['table10.1-nonlinear'][1]()
    assert values['b1'] / values['k1'] == pytest.approx(5073.0 / 0.438)
    assert REGIMES['table10.1-linear'][1]()['b2'] == 10464.0
    # four experiments of one specimen; the fit issue's three ramps; the seed's on two
    counts = {'three-ramps-5mm': 3, 'two-specimens': 8}
    for name, make in PROTOCOLS.items():
        protos = make()
        assert len(protos) == counts.get(name, 4), name


def test_a_two_effect_cell_hides_both_effects_on_the_specimens_it_names():
    data, truth, spec, _ = cell_data(Cell('seed-linear', 'two-specimens', 'white',
                                          'damage_softening+specimen_stiffness:S1,S2'))
    assert spec.effects == ('damage_softening', 'specimen_stiffness:S1,S2')
    assert [(e.specimen, e.index_in_specimen) for e in data] == [
        (s, i) for s in ('S1', 'S2') for i in range(4)]
    assert truth['sscale2'].value == SPECIMEN_FACTOR
    assert truth['damage'].value == TRUE_EFFECT_VALUES['damage_softening']['damage']
    assert summarise([{'effect': 'a+b', 'outcome': 'partial', 'seconds': 1.0}])['partial'] == 1


@pytest.mark.parametrize('rho', [0.0, 0.5, 0.8])
def test_ar1_noise_has_the_stated_level_and_correlation(rho):
    e = ar1_noise(np.random.default_rng(3), 200_000, 0.004, rho)
    assert np.std(e) == pytest.approx(0.004, rel=0.03)
    assert np.corrcoef(e[:-1], e[1:])[0, 1] == pytest.approx(rho, abs=0.01)
    with pytest.raises(ValueError, match='rho'):
        ar1_noise(np.random.default_rng(0), 10, 0.004, 1.0)


def test_held_out_folds_hold_out_every_sample_once_and_train_on_every_experiment():
    data, *_ = cell_data(Cell('seed-linear', 'seed', 'white', None))
    folds = held_out_folds(data)
    for i, e in enumerate(data):
        count = sum(f[i].astype(int) for f in folds)
        assert np.all(count == 1)
        for f in folds:  # every fold keeps most of every experiment for training
            assert 0.15 < f[i].mean() < 0.35
    # protocols that start alike (the seed's all load 0.3 s in) do not have their starts
    # held out together: no fold holds out the first block of every experiment
    for f in folds:
        assert not all(m[0] for m in f)
    firsts = sorted(next(k for k, f in enumerate(folds) if f[i][0]) for i in range(len(data)))
    assert firsts == list(range(len(data)))


def test_held_out_check_scores_the_effect_not_the_slow_base():
    """The issue's case: a 1 mm contact offset on Table 10.1's slow nonlinear tissue.

    Left-one-experiment-out, the right model extrapolated to the held-out kind of
    experiment 8x worse than it fitted; on interleaved time blocks the model with the true
    effect predicts held-out samples at the noise and better than the base.
    """
    base = ModelSpec('wiechert-nonlinear')
    truth_spec = base.plus('contact_offset')
    table = parameter_set_named('takacs-nonlinear').values()
    truth = true_parameters(truth_spec, base_values=table)
    truth = truth.with_values({'offset': 1e-3})
    data, _ = synthesize(truth_spec, 0.004, 11, truth)
    b = fit(base, data, starts=1, uncertainty=False)
    c = fit(truth_spec, data, starts=1, init=b.params.values(), uncertainty=False)
    cv_base, cv_effect = held_out_errors(
        [(base, b.params.values()), (truth_spec, c.params.values())], data, [], 2)
    assert cv_effect.rmse_N < cv_base.rmse_N
    assert cv_effect.rmse_N < 1.3 * 0.004
    assert cv_effect.improvement_t(cv_base) > 2.0
    d = diagnose(base, data)
    assert d.recommended == 'contact_offset', d.explanation
    assert not math.isnan(d.candidates[0]['cv_rmse_N'])


def test_a_partial_explanation_is_not_singled_out_while_the_protocol_leaves_effects_untested():
    """The grid's miss: hidden rate dependence under a one-rate protocol, softening named.

    damage_softening:force passed BIC and the held-out check but explained 14 % of the
    systematic residual; the protocol could not test rate dependence, which explains all.
    """
    from types import SimpleNamespace

    from tissue_sim_ros.core.identification.diagnosis import _recommend

    cand = {'effect': 'damage_softening:force', 'rmse_N': 0.0042, 'delta_bic': -31.7,
            'cv_rmse_N': 0.00422, 'cv_improvement_t': 2.1, 'systematic_removed': 0.14,
            'regions_cleared': 1, 'regions_cleared_where': ['S1/depth3mm hold'], 'params': {}}
    spec, base = ModelSpec('wiechert-linear'), SimpleNamespace(rmse_N=0.00422)
    untested = {'rate_dependent_damping': 'ramps at two or more rates'}
    rec, why = _recommend(spec, base, 0.004, [{}] * 3, [cand], 0.00424, untested)
    assert rec is None and 'cannot test rate dependent damping' in why and '14 %' in why
    assert _recommend(spec, base, 0.004, [{}] * 3, [cand], 0.00424, {})[0] == cand['effect']
    most = dict(cand, systematic_removed=0.8)
    assert _recommend(spec, base, 0.004, [{}] * 3, [most], 0.00424, untested)[0] == cand['effect']


def test_an_inconsistent_held_out_gain_is_not_enough():
    """A held-out gain of 1.6 % with block-by-block t = 1.4 is not a reason to recommend.

    The coloured-noise miss before this gate: force_bias:drift at dBIC -22 predicted
    held-out data 0.0031 vs 0.00315 N. A gain CV_Z_MIN noise sd beyond chance passes
    without consistency (sensor lag acts after steps only: a few blocks, by a lot); a
    large gain that noise could give does not.
    """
    from types import SimpleNamespace

    from tissue_sim_ros.core.identification.diagnosis import _recommend

    cand = {'effect': 'force_bias:drift', 'rmse_N': 0.00304, 'delta_bic': -22.0,
            'cv_rmse_N': 0.0031, 'cv_improvement_t': 1.4, 'systematic_removed': 0.6,
            'regions_cleared': 1, 'regions_cleared_where': ['x'], 'params': {}}
    spec, base = ModelSpec('wiechert-linear'), SimpleNamespace(rmse_N=0.0031)
    rec, why = _recommend(spec, base, 0.00295, [{}], [cand], 0.00315)
    assert rec is None and 't = 1.4' in why
    beyond = dict(cand, cv_improvement_z=3.0)  # exactly CV_Z_MIN passes
    assert _recommend(spec, base, 0.00295, [{}], [beyond], 0.00315)[0] == 'force_bias:drift'
    chance = dict(cand, cv_rmse_N=0.0025, cv_improvement_z=2.9)  # 20 % lower, by chance
    rec, why = _recommend(spec, base, 0.00295, [{}], [chance], 0.00315)
    assert rec is None and 'z = 2.9' in why
    steady = dict(cand, cv_improvement_t=2.5)
    assert _recommend(spec, base, 0.00295, [{}], [steady], 0.00315)[0] == 'force_bias:drift'


def test_synth_cli_draws_regime_protocol_and_coloured_noise(tmp_path):
    import sys

    from tissue_sim_ros.core.io.data import read_measurements_csv

    out = tmp_path / 'd.csv'
    cli = [sys.executable, '-m', 'tissue_sim_ros.cli', 'synth']
    r = cli_run.run(cli + ['--regime', 'table10.1-nonlinear', '--protocol', 'depth-sequence',
                           '--hidden-effect', 'sensor_lag:second', '--noise', '0.003',
                           '--noise-rho', '0.7', '--rate-hz', '100', '--out', str(out)],
                    capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    assert 'depth-sequence' in r.stdout and 'lag-1 correlation 0.7' in r.stdout
    data = read_measurements_csv(out)
    assert [round(float(e.depth_m.max()) * 1e3, 3) for e in data] == [2.0, 3.0, 4.0, 5.0]
    assert np.median(np.diff(data[0].time_s)) == pytest.approx(0.01)
    r = cli_run.run(cli + ['--regime', 'table10.1-nonlinear', '--model', 'wiechert-linear',
                           '--out', str(out)], capture_output=True, text=True, timeout=300)
    assert r.returncode == 2 and 'contradicts' in r.stderr
