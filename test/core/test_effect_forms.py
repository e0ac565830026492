"""Catalog effects made for real characterisations: specimen factors and finite-strain laws.

The specimen factor is checked against its physics (every stiffness and damping of the
specimen scaled, simulated by the kernel: the force scales exactly) and found in data made
that way, not by the effect; a finite-strain law hidden in data of a specimen with known
geometry is named by its form.
"""

from dataclasses import replace

import numpy as np
import pytest

from tissue_sim_ros.core.identification.diagnosis import (
    applicable_effects,
    diagnose,
    finite_strain_forms,
)
from tissue_sim_ros.core.identification.effects import ModelSpec, parameters_for
from tissue_sim_ros.core.identification.fitting import fit
from tissue_sim_ros.core.identification.synth import seed_experiment_protocols, synthesize
from tissue_sim_ros.core.identification.synth import true_parameters
from tissue_sim_ros.errors import ConfigurationError, UnknownNameError

BASE = ModelSpec('wiechert-linear', ('progressive_stiffness',))


def _scaled(params, factor):
    """Every stiffness and damping times ``factor`` (a specimen of another area)."""
    return params.with_values({n: v * factor if n[0] in 'kb' and not n.startswith('kappa')
                               else v for n, v in params.values().items()})


def _two_specimens(factor, noise, seed):
    truth = true_parameters(BASE)
    protos = seed_experiment_protocols()
    a, _ = synthesize(BASE, noise, seed, truth, protos[:2], specimen='S1')
    b, _ = synthesize(BASE, noise, seed + 1, _scaled(truth, factor), protos[2:], specimen='S2')
    return a + b, truth


def test_specimen_factor_is_every_stiffness_and_damping_scaled():
    data, truth = _two_specimens(1.0, 0.0, 0)
    spec = BASE.plus('specimen_stiffness:S1,S2')
    built = spec.build()
    values = dict(truth.values(), sscale2=1.13)
    got = built.simulate(parameters_for(built, values), data, 1e-3)
    plain = BASE.build().simulate(truth, data, 1e-3)
    by_kernel = BASE.build().simulate(_scaled(truth, 1.13), data, 1e-3)
    for e, g, p, k in zip(data, got, plain, by_kernel):
        np.testing.assert_allclose(g, k if e.specimen == 'S2' else p, rtol=1e-9, atol=1e-12)


def test_effect_forms_are_validated():
    with pytest.raises(UnknownNameError, match='needs a form'):
        ModelSpec('wiechert-linear', ('finite_strain',))
    with pytest.raises(UnknownNameError, match='ogden-2'):
        ModelSpec('wiechert-linear', ('finite_strain:ogden-9',))
    with pytest.raises(UnknownNameError, match="unknown form 'x' of force_bias.*drift"):
        ModelSpec('wiechert-linear', ('force_bias:x',))
    with pytest.raises(ConfigurationError, match='no forms'):
        ModelSpec('wiechert-linear', ('contact_offset:x',))
    assert ModelSpec('wiechert-linear', ('force_bias',)).build().parameter_names[-1] == 'bias'
    with pytest.raises(ConfigurationError, match='twice'):
        ModelSpec('wiechert-linear', ('finite_strain:yeoh-2', 'finite_strain:yeoh-3'))


@pytest.mark.parametrize('factor, noise, seed', [(1.08, 0.004, 3), (0.93, 0.006, 5)])
def test_specimens_that_differ_are_found_and_the_refit_reaches_the_noise(factor, noise, seed):
    data, _ = _two_specimens(factor, noise, seed)
    eff = 'specimen_stiffness:S1,S2'
    assert eff in applicable_effects(BASE, data)
    d = diagnose(BASE, data, effects=[eff, 'damage_softening', 'force_bias', 'contact_offset'],
                 starts=1)
    assert d.recommended == eff, d.explanation
    best = d.candidates[0]
    assert best['rmse_N'] <= 1.3 * noise
    assert best['params']['sscale2'] == pytest.approx(factor, rel=0.01)
    assert 'Specimens that differ' in d.explanation


def test_no_specimen_effect_when_specimens_agree():
    data, _ = _two_specimens(1.0, 0.004, 7)
    d = diagnose(BASE, data, effects=['specimen_stiffness:S1,S2', 'force_bias'], starts=1)
    assert d.recommended is None, d.explanation


def _with_geometry(exps, area, height):
    return [replace(e, area_m2=area, height_m=height) for e in exps]


LAW_CASES = {
    'yeoh-3': ({'h_C10': 14.7e3, 'h_C20': -190.0, 'h_C30': 310.0}, 0.05, 11),
    'ogden-2': ({'h_mu1': 31.5e3, 'h_mu2': 32.5e3, 'h_alpha1': -1.45, 'h_alpha2': 3.85},
                0.08, 12),
}


@pytest.mark.parametrize('law_id', list(LAW_CASES))
def test_hidden_finite_strain_law_is_named_by_its_form(law_id):
    law_values, noise, seed = LAW_CASES[law_id]
    area, height = np.pi * 0.025**2, 0.03
    spec = ModelSpec('wiechert-linear', (f'finite_strain:{law_id}',))
    built = spec.build()
    base_truth = true_parameters(ModelSpec('wiechert-linear')).values()
    values = {**base_truth, **law_values,
              'A0_m2': area, 'H0_m': height, 'k1': 300.0, 'b1': 300.0 * 2.0,
              'k2': 200.0, 'b2': 200.0 * 60.0}
    truth = parameters_for(built, values)
    from tissue_sim_ros.core.mechanics import trajectories as P
    protos = [P.ramp(2e-3, 12e-3), P.step_hold(8e-3, 20.0, rise_s=0.5), P.ramp(8e-3, 15e-3)]
    data, _ = synthesize(spec, noise, seed, truth, protos, specimen='S1', rate_hz=50.0)
    data = _with_geometry(data, area, height)
    forms = finite_strain_forms(data, spec=ModelSpec('wiechert-linear'))
    assert f'finite_strain:{law_id}' in forms
    refit = fit(spec, data, starts=1, uncertainty=False)
    assert refit.params.value('A0_m2') == area and refit.rmse_N <= 1.3 * noise
    d = diagnose(ModelSpec('wiechert-linear'), data,
                 effects=forms + ['progressive_stiffness'], starts=1)
    # the law that explains the data; another form only where the data cannot tell them
    # apart (within the noise: Mooney-Rivlin-3 follows Ogden-2 to 50 % strain)
    assert d.recommended.startswith('finite_strain:'), d.explanation
    by = {c['effect']: c for c in d.candidates}
    true_c, won = by[f'finite_strain:{law_id}'], by[d.recommended]
    assert won['rmse_N'] <= 1.3 * noise
    if d.recommended != f'finite_strain:{law_id}':
        assert true_c['delta_bic'] - won['delta_bic'] < 10.0
        assert law_id in d.explanation.split('do not rule out')[1]
    assert f'Form: {d.recommended.split(":")[1]}' in d.explanation
    # without the geometry the law cannot be written in force: no form is offered
    assert finite_strain_forms([replace(e, area_m2=None) for e in data]) == []


def test_damage_force_form_scales_the_whole_force_per_loading():
    # stated physics: the n-th loading's force is (1 - D)^n of the undamaged one, springs
    # and dampers alike; checked against the kernel with every k and b scaled
    data, truth = _two_specimens(1.0, 0.0, 0)
    spec = BASE.plus('damage_softening:force')
    built = spec.build()
    got = built.simulate(parameters_for(built, dict(truth.values(), damage=0.1)), data, 1e-3)
    for e, g in zip(data, got):
        ref = BASE.build().simulate(_scaled(truth, 0.9 ** e.index_in_specimen), [e], 1e-3)[0]
        np.testing.assert_allclose(g, ref, rtol=1e-9, atol=1e-12)


@pytest.mark.parametrize('factor, seed', [(0.88, 21), (0.92, 22)])
def test_softening_of_the_whole_force_is_named_by_its_form(factor, seed):
    # the case: a constant force factor per loading, made here by scaling each
    # loading's simulated force (not by the effect); the stiffness-only form cannot reach
    # the noise, the force form does, and the verdict says which form won
    truth = true_parameters(BASE)
    clean, _ = synthesize(BASE, 0.0, seed, truth)
    rng = np.random.default_rng(seed)
    noise = 0.004
    data = [e.with_force(e.force_N * factor ** e.index_in_specimen
                         + rng.normal(0.0, noise, e.force_N.size)) for e in clean]
    forms = [c for c in applicable_effects(BASE, data) if c.startswith('damage_softening')]
    assert forms == ['damage_softening', 'damage_softening:force', 'damage_softening:mullins']
    d = diagnose(BASE, data, effects=forms + ['force_bias'], starts=1)
    assert d.recommended == 'damage_softening:force', d.explanation
    by = {c['effect']: c for c in d.candidates}
    assert by['damage_softening:force']['rmse_N'] <= 1.3 * noise
    assert by['damage_softening:force']['params']['damage'] == pytest.approx(1 - factor, rel=0.05)
    assert 'Form: force, ahead of stiffness' in d.explanation


def test_drift_form_of_the_force_bias():
    # stated physics: bias + bias_rate * t from each experiment's start, also off contact
    data, truth = _two_specimens(1.0, 0.0, 0)
    built = BASE.plus('force_bias:drift').build()
    got = built.simulate(parameters_for(built, dict(truth.values(), bias=0.01,
                                                    bias_rate=2e-4)), data, 1e-3)
    plain = BASE.build().simulate(truth, data, 1e-3)
    for e, g, p in zip(data, got, plain):
        np.testing.assert_allclose(g - p, 0.01 + 2e-4 * (e.time_s - e.time_s[0]), atol=1e-12)


def test_drifting_sensor_is_named_by_its_form():
    truth = true_parameters(BASE)
    clean, _ = synthesize(BASE, 0.0, 31, truth)
    rng = np.random.default_rng(31)
    noise, rate = 0.004, 3e-4  # 3 mN per 10 s
    data = [e.with_force(e.force_N + 0.005 + rate * (e.time_s - e.time_s[0])
                         + rng.normal(0.0, noise, e.force_N.size)) for e in clean]
    d = diagnose(BASE, data, effects=['force_bias', 'force_bias:drift', 'contact_offset'],
                 starts=1)
    assert d.recommended == 'force_bias:drift', d.explanation
    best = d.candidates[0]
    assert best['rmse_N'] <= 1.3 * noise
    assert best['params']['bias_rate'] == pytest.approx(rate, rel=0.1)
    assert 'Form: drift, ahead of constant' in d.explanation
