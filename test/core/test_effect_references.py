"""Effects checked against something other than themselves.

``synth`` and ``fit`` share ``BuiltModel.simulate``, so a wrong effect formula would be
self-consistent and fitted away. Here each wrapper effect is compared with the physics its
docstring states, integrated or evaluated independently.
"""

import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from tissue_sim_ros.core.identification.effects import ModelSpec, parameters_for
from tissue_sim_ros.core.io.experiment import Experiment


TAU_S = 0.2
VALUES = {'k0': 500.0, 'b0': 1.0}


def _ramp_hold():
    t = np.linspace(0.0, 2.0, 2001)
    depth = np.where(t < 0.01, t / 0.01 * 1e-3, 1e-3)  # 1 mm in 10 ms, then held
    return Experiment('s', 'ramp-hold', 0, t, depth, np.zeros_like(t))


def _force(effects, values, experiments):
    built = ModelSpec('kelvin-voigt', effects).build()
    return built.simulate(parameters_for(built, values), experiments, 1e-3)


def test_sensor_lag_is_the_first_order_ode_it_states():
    """Tau dy/dt = F - y.

    Against solve_ivp, and the step response 1 - exp(-t/tau) during the hold.
    """
    ex = _ramp_hold()
    (f_true,) = _force((), VALUES, [ex])
    (f_lag,) = _force(('sensor_lag',), dict(VALUES, tau_sensor=TAU_S), [ex])
    ref = solve_ivp(
        lambda s, y: (np.interp(s, ex.time_s, f_true) - y) / TAU_S,
        (0.0, 2.0),
        [f_true[0]],
        t_eval=ex.time_s,
        rtol=1e-10,
        atol=1e-12,
        max_step=1e-3,
    )
    assert np.max(np.abs(f_lag - ref.y[0])) < 1e-6 * f_true.max()
    hold = ex.time_s >= 0.011  # from the first sample after the damper force has gone: F constant
    t1 = ex.time_s[hold][0]
    y1, f_hold = f_lag[hold][0], f_true[hold][-1]
    expected = f_hold + (y1 - f_hold) * np.exp(-(ex.time_s[hold] - t1) / TAU_S)
    assert f_lag[hold] == pytest.approx(expected, abs=1e-9)
    k = int(np.argmin(np.abs(ex.time_s - (t1 + TAU_S))))
    assert (f_lag[k] - y1) / (f_hold - y1) == pytest.approx(1.0 - math.exp(-1.0), abs=1e-6)


def test_force_bias_adds_a_constant_also_out_of_contact():
    ex = _ramp_hold()
    (f0,) = _force((), VALUES, [ex])
    (fb,) = _force(('force_bias',), dict(VALUES, bias=0.07), [ex])
    assert fb - f0 == pytest.approx(np.full_like(f0, 0.07), abs=1e-12)


def test_contact_offset_shifts_the_depth_where_contact_starts():
    """offset: contact starts at depth = offset, i.e. the model sees depth - offset."""
    ex = _ramp_hold()
    shifted = Experiment('s', 'shifted', 0, ex.time_s, ex.depth_m - 0.3e-3, ex.force_N)
    (f_ref,) = _force((), VALUES, [shifted])
    (f_off,) = _force(('contact_offset',), dict(VALUES, offset=0.3e-3), [ex])
    assert f_off == pytest.approx(f_ref, abs=1e-12)
    assert np.all(f_off[ex.depth_m <= 0.3e-3] == 0.0)


def test_damage_softening_scales_each_later_loading_by_its_stated_factor():
    """Damage softening scales every stiffness of loading n by (1 - damage)^n.

    Stiffness lost per earlier loading of the same specimen: in loading n every stiffness
    is (1 - damage)^n of the first's; dampers keep theirs.
    """
    ex = _ramp_hold()
    loadings = [Experiment('s', f'l{n}', n, ex.time_s, ex.depth_m, ex.force_N) for n in range(3)]
    out = _force(('damage_softening',), dict(VALUES, damage=0.2), loadings)
    for n, f in enumerate(out):
        (softer,) = _force((), dict(VALUES, k0=VALUES['k0'] * 0.8**n), [ex])
        assert f == pytest.approx(softer, rel=1e-12, abs=1e-15)


def test_second_order_sensor_lag_is_the_critically_damped_ode_it_states():
    """tau^2 y'' + 2 tau y' + y = F: against solve_ivp and its step response.

    During the hold F is constant, so y approaches it as 1 - (1 + s/tau) exp(-s/tau) (s the
    time since the step; 1 - 2/e at s = tau), not as a first-order 1 - exp(-s/tau).
    """
    ex = _ramp_hold()
    (f_true,) = _force((), VALUES, [ex])
    (f_lag,) = _force(('sensor_lag:second',), dict(VALUES, tau_sensor=TAU_S), [ex])

    def rhs(s, y):
        force = np.interp(s, ex.time_s, f_true)
        return [y[1], (force - y[0] - 2.0 * TAU_S * y[1]) / TAU_S**2]

    ref = solve_ivp(rhs, (0.0, 2.0), [f_true[0], 0.0], t_eval=ex.time_s, rtol=1e-10,
                    atol=1e-12, max_step=1e-3)
    assert np.max(np.abs(f_lag - ref.y[0])) < 1e-5 * f_true.max()
    # a unit force step from rest (1 N reached over the first 1 ms sample interval, i.e. a
    # step 0.5 ms late to second order): 1 - 2/e of the way at t = tau
    t = np.linspace(0.0, 1.0, 1001)
    step = Experiment('s', 'step', 0, t, np.where(t > 0, 1e-3, 0.0), np.zeros_like(t))
    built = ModelSpec('kelvin-voigt', ('sensor_lag:second',)).build()
    (unit,) = built.simulate(
        parameters_for(built, {'k0': 1000.0, 'b0': 1e-9, 'tau_sensor': TAU_S}), [step], 1e-3)
    s = t - 0.5e-3
    expected = 1.0 - (1.0 + s / TAU_S) * np.exp(-s / TAU_S)
    assert unit[1:] == pytest.approx(expected[1:], abs=2e-5)
    at_tau = np.interp(TAU_S + 0.5e-3, t, unit)  # linear between samples: O(1e-6) here
    assert at_tau == pytest.approx(1.0 - 2.0 / math.e, abs=2e-5)


def test_mullins_softening_follows_the_deepest_earlier_loading():
    """Form mullins: loading n's springs are 1 - D m/M of the virgin ones.

    m the deepest earlier loading of the specimen, M its deepest loading: a sequence of
    2, 4, 3 and 4 mm loadings softens by 0, D 2/4, D and D (not (1 - D)^n).
    """
    ex = _ramp_hold()
    depths = [2e-3, 4e-3, 3e-3, 4e-3]
    loadings = [Experiment('s', f'l{n}', n, ex.time_s, ex.depth_m / 1e-3 * d, ex.force_N)
                for n, d in enumerate(depths)]
    damage = 0.3
    out = _force(('damage_softening:mullins',), dict(VALUES, damage=damage), loadings)
    for f, lo, factor in zip(out, loadings, [1.0, 1.0 - damage * 0.5, 0.7, 0.7]):
        (softer,) = _force((), dict(VALUES, k0=VALUES['k0'] * factor), [lo])
        assert f == pytest.approx(softer, rel=1e-12, abs=1e-15)
