"""Identifiability computed from the data: what a fit would find, not a rule of protocols.

The verdicts of ``identifiability.detectability`` are checked against what they claim:
an effect declared visible above a size is found by a fit of data that carry it at a few
times that size and not at a fraction of it; the linearised absorption agrees with a full
refit where the limit lies; an effect no plausible size of which shows is not tried by the
diagnosis and is reported with its figure; one the data show is tried and named, on the
loading-only protocols where the protocol rule never tried a lag.
"""

import math

import numpy as np
import pytest

from tissue_sim_ros.core.identification import identifiability as ident
from tissue_sim_ros.core.identification.diagnosis import diagnose
from tissue_sim_ros.core.identification.effects import ModelSpec
from tissue_sim_ros.core.identification.fitting import fit, FIT_MAX_STEP_S
from tissue_sim_ros.core.identification.grid import Cell, PROTOCOLS, run_cell
from tissue_sim_ros.core.identification.synth import load_hold, synthesize, true_parameters
from tissue_sim_ros.core.mechanics import trajectories as P


NOISE = 0.004
LINEAR = ModelSpec('wiechert-linear')


def _lag_data(tau_s: float, seed: int = 0, protocol: str = 'ramps-into-hold',
              rate_hz: float = 62.5):
    spec = LINEAR.plus('sensor_lag')
    truth = true_parameters(spec, scale={'tau_sensor': tau_s / 0.25})
    data, _ = synthesize(spec, NOISE, seed, truth, PROTOCOLS[protocol](), rate_hz=rate_hz)
    return data, truth


def _base_truth(truth) -> dict:
    return {n: truth[n].value for n in LINEAR.build().parameter_names}


def _limit_s(d: ident.Detectability) -> float:
    # 'tau_sensor = 2.21 ms' -> 0.00221
    value, unit = d.limit.split('= ')[1].split()
    return float(value) * (1e-3 if unit == 'ms' else 1.0)


def test_expected_delta_bic_is_the_bic_of_a_fit_that_removes_the_signature():
    # n log(rss1 / rss0) + k log n with rss0 = n sigma^2 + chi2 sigma^2, rss1 = n sigma^2
    n, chi2, k = 5000, 40.0, 1
    assert ident.expected_delta_bic(chi2, n, k) == pytest.approx(
        n * math.log(n / (n + chi2)) + k * math.log(n))
    assert ident.expected_delta_bic(chi2, n, k, 0.25) == pytest.approx(
        0.25 * ident.expected_delta_bic(chi2, n, k))
    assert ident.expected_delta_bic(0.0, n, k) > 0  # nothing to gain: only the penalty


def test_the_detection_limit_is_what_a_fit_of_base_plus_effect_finds():
    # data with the lag at 4x the limit: the fit's dBIC is significant; at a quarter of
    # it, not (the figure is the BIC a fit sees, within the noise of one draw)
    data, truth = _lag_data(0.03)
    d = ident.detectability(LINEAR, _base_truth(truth), data, NOISE)['sensor_lag']
    assert d.identifiable
    limit = _limit_s(d)
    assert 1e-4 < limit < 0.03
    spec = LINEAR.plus('sensor_lag')
    for factor, significant in ((4.0, True), (0.25, False)):
        truth_f = true_parameters(spec, scale={'tau_sensor': factor * limit / 0.25})
        fake, _ = synthesize(spec, NOISE, 7, truth_f, PROTOCOLS['ramps-into-hold']())
        base = fit(LINEAR, fake, starts=1, init=_base_truth(truth), uncertainty=False)
        cand = fit(spec, fake, starts=1, init=truth_f.values(), uncertainty=False)
        gain = cand.bic - base.bic
        assert (gain < ident.BIC_SIGNIFICANT) is significant, (factor, gain)


def test_the_linearised_absorption_agrees_with_a_full_refit_at_the_limit():
    # where the limit lies the signature is small and one Gauss-Newton step is the refit
    data, truth = _lag_data(0.03)
    values = _base_truth(truth)
    d = ident.detectability(LINEAR, values, data, NOISE)['sensor_lag']
    base = ident._Base(LINEAR, values, data, FIT_MAX_STEP_S)
    cand = LINEAR.plus('sensor_lag').build()
    lagged = base.simulate(cand, dict(values, tau_sensor=_limit_s(d)))
    delta = lagged - base.pred
    linear = base.unabsorbed(delta)
    full = ident._refit_left(LINEAR, base, lagged)
    assert np.sum(linear ** 2) == pytest.approx(np.sum(full ** 2), rel=0.25)
    # and the base absorbs part of it (a wrong projection that absorbs nothing goes red)
    assert np.sum(linear ** 2) < 0.9 * np.sum(delta ** 2)


def test_the_limit_grows_with_the_noise():
    data, truth = _lag_data(0.03)
    limits = [_limit_s(ident.detectability(LINEAR, _base_truth(truth), data, s)['sensor_lag'])
              for s in (0.002, 0.004, 0.016)]
    assert limits[0] < limits[1] < limits[2]
    # the signature grows about linearly with a small lag: 4x the noise, ~4x the limit
    assert 2.0 < limits[2] / limits[1] < 8.0


def test_a_misfit_larger_than_the_noise_hides_a_small_signature():
    # scored against the base's residual where that is larger: the diagnosis' BIC compares
    # with it, so a base 30x off cannot show a signature of a fraction of the noise
    data, truth = _lag_data(0.03)
    clean = ident.detectability(LINEAR, _base_truth(truth), data, NOISE)['sensor_lag']
    misfit = ident.detectability(LINEAR, _base_truth(truth), data, NOISE,
                                 residual_N=30 * NOISE)['sensor_lag']
    assert misfit.against == 'the base residual' and clean.against == 'the noise'
    assert _limit_s(misfit) > 5 * _limit_s(clean)


@pytest.mark.parametrize('base', ['wiechert-nonlinear', 'wiechert-linear'])
def test_a_lag_on_a_slow_ramp_sampled_far_below_it_is_not_identifiable(base):
    # one slow ramp rate, loading only, 2 Hz: even a 0.5 s lag is a depth shift the
    # springs absorb; reported with its figure and the experiment that would show it
    spec = ModelSpec(base)
    protos = [load_hold(5 * P.MM_PER_MIN, 3.6e-3, 0.0, f'slow{i}') for i in range(2)]
    truth_spec = spec.plus('sensor_lag')
    truth = true_parameters(truth_spec, scale={'tau_sensor': 0.004})  # 1 ms
    data, _ = synthesize(truth_spec, NOISE, 1, truth, protos, rate_hz=2.0)
    d = diagnose(spec, data, starts=1)
    lag = d.identifiability['sensor_lag']
    assert not lag.identifiable and lag.delta_bic > ident.BIC_SIGNIFICANT
    assert 'sensor_lag' in d.not_identifiable
    assert 'expected dBIC' in d.not_identifiable['sensor_lag']
    assert 'faster than the sensor' in d.not_identifiable['sensor_lag']
    assert not any(c['effect'].startswith('sensor_lag') for c in d.candidates)
    assert 'Not identifiable from these data' in d.explanation
    assert d.to_json()['identifiability']['sensor_lag']['identifiable'] is False


@pytest.mark.parametrize('cell', [
    # the misses: loading only, no reversal, no rise under 50 ms
    Cell('seed-linear', 'ramps-into-hold', 'white', 'sensor_lag', effect_scale=0.05 / 0.25),
    Cell('fast-nonlinear', 'sampled-steps', 'ar1-0.6-100Hz', 'sensor_lag',
         effect_scale=0.03 / 0.25),
    # a 5 ms lag: its held-out gain sits in the blocks with a corner (paired t 1.2), which
    # the gain's z over the noise sees (5.0); refused by the paired t alone before
    Cell('seed-linear', 'ramps-into-hold', 'white', 'sensor_lag', effect_scale=0.005 / 0.25),
], ids=lambda c: c.label)
def test_a_lag_the_data_show_is_tried_and_named(cell):
    row = run_cell(cell)
    assert row['outcome'] == 'hit', row['explanation']
    assert row['refit_over_noise'] <= 1.3


def test_probes_are_absent_at_zero_and_plausible_at_one():
    data, _ = _lag_data(0.03)
    starts = {'extra_relaxation': {'k3': 10.0, 'b3': 1.0}, 'residual_stress': {'k0': 5.0}}
    for kind in ident.PROBES:
        start = starts.get(kind, {})
        for probe in ident._probes(kind, data):
            tiny = probe.values(1e-12, start)
            full = probe.values(1.0, start)
            assert set(tiny) == set(full)
            for name, v in tiny.items():
                absent = 1.0 if name == 'nrate' else 0.0
                assert v == pytest.approx(absent, abs=1e-9), (kind, name)
    assert ident._probes('sensor_lag', data)[0].values(1.0, {})['tau_sensor'] == \
        ident.TAU_SENSOR_PLAUSIBLE_S


def test_effects_whose_visibility_does_not_depend_on_the_protocol_are_not_scored():
    data, truth = _lag_data(0.03)
    scores = ident.detectability(LINEAR, _base_truth(truth), data, NOISE)
    # residual_stress: the linear Wiechert model has its equilibrium spring already
    assert set(scores) == set(ident.PROBES) - {'residual_stress'}
    assert 'sensor_lag' not in ident.detectability(LINEAR.plus('sensor_lag'),
                                                   truth.values(), data, NOISE)
    assert ident.detectability(LINEAR, _base_truth(truth), data, 0.0) == {}
