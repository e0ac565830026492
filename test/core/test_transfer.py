"""Closed forms of the linear models, derived and checked against numerical integration.

Also pins the seed's errata (docs/errata.md): each test shows the printed formula fails
where the corrected one holds.
"""

import numpy as np
import pytest

from tissue_sim_ros.core import compile_model, default_parameters, parameter_set_named, preset
from tissue_sim_ros.core.mechanics import trajectories as P
from tissue_sim_ros.core.mechanics.models import linear_foster
from tissue_sim_ros.core.mechanics.reference import reference_maxwell_kelvin, reference_parallel
from tissue_sim_ros.core.mechanics.transfer import (
    foster_form,
    impedance,
    ramp_response,
    step_response,
    wiechert_tf_coefficients,
)


LIN = parameter_set_named('takacs-linear')
K0, K1, K2, B1, B2 = (LIN.value(n) for n in ('k0', 'k1', 'k2', 'b1', 'b2'))


def _normalised(num, den):
    c = den.coef[-1]
    return num.coef / c, den.coef / c


def test_wiechert_impedance_matches_corrected_eq_10_9():
    num, den = impedance(preset('wiechert-linear').element, LIN)
    c = wiechert_tf_coefficients(K0, K1, K2, B1, B2)
    n, d = _normalised(num, den)
    expect_n = np.array([c['A0'], c['A1'], c['A2']]) / c['B2']
    expect_d = np.array([c['B0'], c['B1'], c['B2']]) / c['B2']
    np.testing.assert_allclose(n, expect_n, rtol=1e-12)
    np.testing.assert_allclose(d, expect_d, rtol=1e-12)


def test_seed_A0W_gives_wrong_static_stiffness():
    c = wiechert_tf_coefficients(K0, K1, K2, B1, B2)
    assert c['A0'] / c['B0'] == pytest.approx(K0, rel=1e-12)  # relaxed force = k0 x
    seed_a0 = K0 * K1 * K2 * B2  # as printed in Eq. 10.9
    assert abs(seed_a0 / c['B0'] - K0) / K0 > 100  # off by the factor b2 (and dimensionally wrong)


def test_step_response_decays_and_matches_integration():
    compiled = compile_model(preset('wiechert-linear'), LIN)
    proto = P.step_hold(4e-3, 60.0, rise_s=1e-6)
    t = np.linspace(0.5, 60.0, 120)
    ref = reference_parallel(compiled, proto, t)
    closed = step_response(linear_foster(compiled), t, 4e-3)
    np.testing.assert_allclose(closed, ref, rtol=1e-4)
    assert np.all(np.diff(closed) < 0)  # relaxation: force decreases during the hold
    # Eq. 10.10 as printed (1 - exp): force would *grow* from k0 x_d towards (k0+k1+k2) x_d
    seed = 4e-3 * (K0 + K1 * (1 - np.exp(-K1 / B1 * t)) + K2 * (1 - np.exp(-K2 / B2 * t)))
    assert np.all(np.diff(seed) > 0)
    assert np.max(np.abs(seed - ref)) / ref.max() > 0.2


@pytest.mark.parametrize('rate_mm_min', [20.0, 100.0])
def test_ramp_response_eq_10_13_matches_integration(rate_mm_min):
    compiled = compile_model(preset('wiechert-linear'), LIN)
    proto = P.ramp(rate_mm_min * P.MM_PER_MIN)
    t = np.linspace(0.0, proto.duration_s, 80)
    ref = reference_parallel(compiled, proto, t)
    closed = ramp_response(linear_foster(compiled), t, rate_mm_min * P.MM_PER_MIN)
    np.testing.assert_allclose(closed, ref, rtol=1e-6, atol=1e-9)
    # the linear model is concave under a constant rate (seed Fig. 10.9)
    assert np.all(np.diff(closed, 2) <= 1e-12)


def test_maxwell_kelvin_foster_form_matches_series_integration():
    """Foster conversion is checked against the series ODEs integrated directly."""
    model = preset('maxwell-kelvin')
    params = default_parameters(model)
    compiled = compile_model(model, params)
    assert (
        compiled.n_branches == 2 and not compiled.equilibrium_springs()
    )  # no static path: F -> 0
    proto = P.ramp(2e-3, 3e-3)
    t = np.linspace(0.0, proto.duration_s, 60)
    ref = reference_maxwell_kelvin(params, proto, t)
    closed = ramp_response(linear_foster(compiled), t, 2e-3)
    np.testing.assert_allclose(closed, ref, rtol=1e-6, atol=1e-10)


def test_maxwell_kelvin_coefficients():
    """Eq. 10.8 coefficients derived in docs/errata.md (E4): B0 = k0 k1 k2, A0 = 0."""
    params = default_parameters(preset('maxwell-kelvin'))
    k0, k1, k2, b1, b2 = (params.value(n) for n in ('k0', 'k1', 'k2', 'b1', 'b2'))
    num, den = impedance(preset('maxwell-kelvin').element, params)
    n, d = _normalised(num, den)
    B2 = b1 * b2 * (k0 + k1 + k2)
    np.testing.assert_allclose(
        d,
        np.array([k0 * k1 * k2, b2 * k0 * k1 + b1 * k2 * (k0 + k1) + b2 * k1 * k2, B2]) / B2,
        rtol=1e-12,
    )
    np.testing.assert_allclose(
        n,
        np.array([0.0, k2 * b2 * k0 * k1, k2 * b2 * b1 * (k0 + k1)]) / B2,
        rtol=1e-12,
        atol=1e-15,
    )


def test_foster_of_sls_recovers_parameters():
    params = default_parameters(preset('sls'))
    form = foster_form(*impedance(preset('sls').element, params))
    assert form.spring_n_per_m == pytest.approx(params.value('k0'))
    np.testing.assert_allclose(form.branch_k_n_per_m, [params.value('k1')])
    np.testing.assert_allclose(form.branch_b_ns_per_m, [params.value('b1')])


def test_seed_table_10_2_damping_is_about_ten_times_table_10_1():
    """Erratum E3: stiffness of Table 10.2 = Table 10.1 / 400 mm^2, damping is ~10x that."""
    t1 = parameter_set_named('takacs-nonlinear')
    t2 = parameter_set_named('takacs-specific')
    a0 = 400e-6
    for n in ('k0', 'k1', 'k2'):
        assert t2.value(n) == pytest.approx(t1.value(n) / a0, rel=2e-3)
    assert t2.value('b1') / (t1.value('b1') / a0) == pytest.approx(10.0, rel=0.01)
    assert t2.value('b2') / (t1.value('b2') / a0) == pytest.approx(11.2, rel=0.01)
