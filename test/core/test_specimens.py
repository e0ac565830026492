"""Specimen effects and protocol identifiability, on synthetic phantoms with hidden effects.

Tests are made from a law with a known scale per sample and per test order, plus noise;
the scoring must recover the effect that was put in (and nothing on clean data), over
several seeds, laws and noise levels.
"""

import math

import numpy as np
import pytest

from tissue_sim_ros.core.identification.materials import characterise, fit_force_depth
from tissue_sim_ros.core.identification.protocol import not_identifiable, protocol_coverage
from tissue_sim_ros.core.identification.specimens import specimen_effects
from tissue_sim_ros.core.io.phantom import StressStrainTest
from tissue_sim_ros.core.mechanics.hyperelastic import LAWS

LAW_PARAMS = {'yeoh-3': [14.7, -0.19, 0.31], 'ogden-2': [31.5, 32.5, -1.45, 3.85]}
SPEED = 10e-3 / 60.0


def _phantom(law_id, scale_of, noise_kpa, seed, n=600):
    rng = np.random.default_rng(seed)
    law_ = LAWS[law_id]
    tests = []
    for sample in 'AB':
        for order in range(1, 6):
            strain = np.linspace(0.0, -0.667, n)
            stress = scale_of(sample, order) * law_(1.0 + strain, LAW_PARAMS[law_id])
            stress = stress + rng.normal(0.0, noise_kpa, n)
            lam = 1.0 + strain
            tests.append(StressStrainTest(
                f'SYN_{sample}{order}', 'SYN', sample, order, strain, stress, np.log(lam),
                lam * stress, 0.05, 0.03, -strain * 0.03 / SPEED))
    return tests


CASES = {
    'none': lambda s, o: 1.0,
    'specimen': lambda s, o: 0.96 if s == 'A' else 1.04,
    'order_trend': lambda s, o: 1.06 - 0.02 * o,
    'mullins': lambda s, o: 1.08 if o == 1 else 1.0,
}


@pytest.mark.parametrize('law_id', list(LAW_PARAMS))
@pytest.mark.parametrize('hidden', list(CASES))
@pytest.mark.parametrize('seed', [1, 2])
def test_hidden_specimen_effect_is_recovered(law_id, hidden, seed):
    # per-test jitter of 0.3 % on top of the hidden effect: real tests never repeat exactly
    jitter = np.random.default_rng(100 + seed).normal(1.0, 0.003, (2, 6))
    scale = (lambda s, o: CASES[hidden](s, o) * jitter['AB'.index(s), o])
    tests = _phantom(law_id, scale, 0.2, seed)
    res = specimen_effects(tests, LAWS[law_id], LAW_PARAMS[law_id])
    assert res['recommended'] == hidden or (hidden == 'order_trend'
                                            and res['recommended'] == 'specimen+order_trend')
    if hidden == 'specimen':
        a, b = res['samples']['A'], res['samples']['B']
        assert a['ci95'][0] <= 0.96 <= a['ci95'][1] and b['ci95'][0] <= 1.04 <= b['ci95'][1]
        assert res['cv_percent'] == pytest.approx(100 * 0.08 / math.sqrt(2), rel=0.1)
        assert 'specimen' in res['summary'] and 'differ by 8.' in res['summary']


def test_force_depth_fit_on_all_tests_reaches_the_noise():
    noise_kpa = 0.3
    tests = _phantom('ogden-2', CASES['none'], noise_kpa, 3)
    start = [30.0, 30.0, -1.0, 3.0]
    fit = fit_force_depth(tests, LAWS['ogden-2'], start)
    noise_n = noise_kpa * 1e3 * math.pi * 0.025**2
    assert fit['S_N'] == pytest.approx(noise_n, rel=0.05)
    # Ogden moduli and exponents trade off; the curve they make is what must be right
    lam = np.linspace(0.34, 1.0, 50)
    law_ = LAWS['ogden-2']
    np.testing.assert_allclose(law_(lam, list(fit['parameters'].values())),
                               law_(lam, LAW_PARAMS['ogden-2']), atol=noise_kpa / 3)


def _ramp(rate, depth, hold_s=0.0, unload=False, hz=10.0):
    t_ramp = depth / rate
    knots_t, knots_d = [0.0, t_ramp], [0.0, depth]
    if hold_s:
        knots_t.append(t_ramp + hold_s)
        knots_d.append(depth)
    if unload:
        knots_t.append(knots_t[-1] + t_ramp)
        knots_d.append(0.0)
    t = np.arange(0.0, knots_t[-1] + 1e-9, 1.0 / hz)
    return t, np.interp(t, knots_t, knots_d)


def test_protocol_says_what_it_cannot_identify():
    one_rate = [_ramp(SPEED, 0.02), _ramp(SPEED, 0.02)]
    missing = not_identifiable(protocol_coverage(one_rate))
    assert set(missing) == {'extra_relaxation', 'rate_dependent_damping', 'residual_stress',
                            'sensor_lag', 'damage_softening'}
    assert 'hold' in missing['residual_stress'] and 'rates' in missing['rate_dependent_damping']
    with_hold = not_identifiable(protocol_coverage([_ramp(SPEED, 0.02, hold_s=60.0)],
                                                   repeated=1))
    assert set(with_hold) == {'rate_dependent_damping', 'sensor_lag'}
    two_rates = protocol_coverage([_ramp(SPEED, 0.02), _ramp(10 * SPEED, 0.02, hz=100.0)])
    assert len(two_rates.loading_rates_m_per_s) == 2
    assert 'rate_dependent_damping' not in not_identifiable(two_rates)
    cycle = protocol_coverage([_ramp(SPEED, 0.02, unload=True)])
    assert cycle.unloadings == 1 and 'sensor_lag' not in not_identifiable(cycle)


def test_characterisation_reports_specimens_force_depth_and_identifiability():
    tests = _phantom('yeoh-3', CASES['specimen'], 0.2, 4)
    res = characterise(tests, 'engineering').as_dict()
    assert res['specimens']['recommended'] == 'specimen'
    assert res['force_depth']['yeoh-3']['S_N'] < 0.5 * res['force_depth']['neo-hookean']['S_N']
    assert 'viscous_part' in res['identifiability']['not_identifiable']
    assert res['identifiability']['coverage']['repeated_loadings'] == 8
