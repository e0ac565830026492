"""The real-time Stepper: same kernel as simulate(), stable for stiff branches, atomic updates."""

import math

import numpy as np
import pytest

from tissue_sim_ros.core import (
    compile_model,
    default_parameters,
    InputError,
    parameter_set_named,
    ParameterError,
    preset,
    simulate,
    Stepper,
)
from tissue_sim_ros.core.mechanics import trajectories as P
from tissue_sim_ros.core.mechanics.models import linear_foster
from tissue_sim_ros.core.mechanics.transfer import ramp_response


NONLIN = parameter_set_named('takacs-nonlinear')


def test_stepper_equals_simulate():
    proto = P.palpation()
    t, depth = proto.sample(1000.0, include_knots=False)
    res = simulate(preset('wiechert-nonlinear'), NONLIN, t, depth)
    st = Stepper(preset('wiechert-nonlinear'), NONLIN, step_s=1e-3)
    out = np.array([st.reset(depth[0])] + [st.step(d) for d in depth[1:]])
    # same kernel; only the step length differs by rounding of the sample times
    np.testing.assert_allclose(out, res.force_N, rtol=1e-12, atol=1e-15)


def test_linear_stepper_is_exact():
    compiled = compile_model(preset('wiechert-linear'), parameter_set_named('takacs-linear'))
    st = Stepper(compiled)
    v = 100 * P.MM_PER_MIN
    f = np.array([st.step(v * (i + 1) * 1e-3) for i in range(2000)])
    t = np.arange(1, 2001) * 1e-3
    np.testing.assert_allclose(f, ramp_response(linear_foster(compiled), t, v), rtol=1e-11)


@pytest.mark.parametrize('tau_s', [1e-9, 1e-12])
def test_stiff_linear_branch_is_stable(tau_s):
    """b/k far below the step: no blow-up; the branch acts as its quasi-static limit."""
    model = preset('sls')
    params = default_parameters(model).with_values({'k1': 1e6, 'b1': 1e6 * tau_s})
    st = Stepper(model, params)
    v = 0.01
    f = np.array([st.step(v * (i + 1) * 1e-3) for i in range(100)])
    assert np.all(np.isfinite(f))
    # quasi-static: branch force = b1 v, so F = k0 x + b1 v
    x = v * np.arange(1, 101) * 1e-3
    np.testing.assert_allclose(
        f[5:], params.value('k0') * x[5:] + params.value('b1') * v, rtol=1e-6
    )


def test_stiff_exponential_branch_is_stable():
    model = preset('wiechert-nonlinear')
    params = NONLIN.with_values({'b1': 1e-9, 'b2': 1e-9, 'kappa1': 5e4})
    st = Stepper(model, params)
    f = [
        st.step(d)
        for d in np.concatenate(
            [np.linspace(0, 5e-3, 50), np.full(50, 5e-3), np.linspace(5e-3, 0, 50)]
        )
    ]
    assert np.all(np.isfinite(f)) and min(f) >= 0.0
    # while holding, fast branches are relaxed: only the equilibrium spring is left
    k0, kap0 = NONLIN.value('k0'), NONLIN.value('kappa0')
    assert f[99] == pytest.approx(k0 * 5e-3 * math.exp(kap0 * 5e-3), rel=1e-6)


def test_large_kappa_x_does_not_overflow():
    params = NONLIN.with_values({'kappa0': 1e5, 'kappa1': 1e5, 'kappa2': 1e5})
    res = simulate(preset('wiechert-nonlinear'), params, [0.0, 0.01, 0.02], [0.0, 0.05, 0.1])
    assert np.all(np.isfinite(res.force_N)) and res.force_N[-1] > 1e10


def test_set_parameters_is_atomic_and_validated():
    st = Stepper(preset('wiechert-nonlinear'), NONLIN)
    for d in np.linspace(0, 3e-3, 100):
        st.step(d)
    before = st.state()
    with pytest.raises(ParameterError, match='k1'):
        st.set_parameters(NONLIN.with_values({'k1': -1.0}))
    np.testing.assert_array_equal(st.state(), before)
    stiffer = NONLIN.with_values({'k0': 4.06})
    f_old = Stepper(preset('wiechert-nonlinear'), NONLIN)
    st.set_parameters(stiffer)
    np.testing.assert_array_equal(st.state(), before)  # state kept
    assert st.step(3e-3) > 0.0
    assert st.compiled.params.value('k0') == 4.06
    del f_old


def test_nan_depth_rejected_state_kept():
    st = Stepper(preset('wiechert-nonlinear'), NONLIN)
    st.step(1e-3)
    before = st.state()
    with pytest.raises(InputError, match='not finite'):
        st.step(float('nan'))
    np.testing.assert_array_equal(st.state(), before)


def test_reset_returns_to_rest():
    st = Stepper(preset('wiechert-nonlinear'), NONLIN)
    for d in np.linspace(0, 4e-3, 500):
        st.step(d)
    st.reset()
    fresh = Stepper(preset('wiechert-nonlinear'), NONLIN)
    np.testing.assert_array_equal(st.state(), fresh.state())
    assert st.step(1e-4) == fresh.step(1e-4)


def test_run_equals_stepping_one_by_one():
    model, params = preset('wiechert-nonlinear'), parameter_set_named('takacs-nonlinear')
    depths = np.clip(np.sin(np.linspace(0, 9, 3000)) * 4e-3, -1e-3, None)
    a, b = Stepper(model, params), Stepper(model, params)
    forces = [a.step(x) for x in depths]
    assert b.run(depths) == forces[-1]
    np.testing.assert_array_equal(a.state(), b.state())
    assert b.steps == a.steps == depths.size
    with pytest.raises(InputError, match=r'depths_m\[2\]'):
        b.run(np.array([1e-3, 1e-3, np.nan]))
