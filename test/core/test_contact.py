"""Unilateral contact: the tissue pushes, never pulls; a free surface recovers on its own."""

from hypothesis import given
from hypothesis import strategies as st
import numpy as np
import pytest

from tissue_sim_ros.core import (
    compile_model,
    default_parameters,
    parameter_set_named,
    preset,
    simulate,
    Stepper,
)
from tissue_sim_ros.core.mechanics import trajectories as P
from tissue_sim_ros.core.mechanics.reference import reference_parallel


NONLIN = parameter_set_named('takacs-nonlinear')
WN = preset('wiechert-nonlinear')


def test_load_hold_fast_retract_recontact_against_reference():
    proto = P.palpation(depth_m=4e-3, hold_s=2.0, retract_rate_m_per_s=0.1, pause_s=0.5)
    t, depth = proto.sample(1000.0)
    res = simulate(WN, NONLIN, t, depth)
    compiled = compile_model(WN, NONLIN)
    sel = slice(None, None, 20)
    ref = reference_parallel(compiled, proto, t[sel])
    assert np.max(np.abs(res.force_N[sel] - ref)) / ref.max() < 1e-4
    f, x0, c = res.force_N, res.surface_m, res.in_contact
    assert np.all(f >= 0.0)
    # fast retract: the tool leaves the surface, force is exactly zero while it is away
    first_touch = np.argmax(c)
    free = ~c
    free[:first_touch] = False  # the approach from above, before any contact
    assert free.sum() > 100
    assert np.all(f[free] == 0.0)
    assert np.all(depth[free] <= x0[free] + 1e-15)
    # ... and the surface lags behind the tool: it is still depressed when the tool is above it
    k = np.flatnonzero(free & (depth < 0))[0]
    assert x0[k] > 1e-5, x0[k]
    # while free the surface recovers monotonically toward rest (branch dampers relax)
    run = np.flatnonzero(free)
    first_gap = run[: np.argmax(np.diff(run) > 1) + 1] if np.any(np.diff(run) > 1) else run
    assert np.all(np.diff(x0[first_gap[5:]]) <= 1e-15)
    # re-contact: force resumes once the tool meets the recovering surface, at a depth below
    # the original surface (memory of the first indentation)
    back = first_gap[-1] + 1
    assert c[back] and f[back + 50] > 0.0
    assert depth[back] > 0.0


def test_slow_retract_keeps_contact():
    proto = P.Protocol('slow', 30.0, np.array([0.0, 1.0, 30.0]), np.array([0.0, 3e-3, 0.0]))
    t, depth = proto.sample(100.0)
    res = simulate(
        preset('kelvin-voigt'),
        default_parameters(preset('kelvin-voigt')).with_values({'b0': 1.0}),
        t,
        depth,
    )
    # k x + b v >= 0 holds while x > b |v| / k (~5 um here): contact until then, free after
    v = 3e-3 / 29.0
    assert np.all(res.in_contact[1:][depth[1:] > 1.0 * v / 20.0 * 1.01])
    assert not res.in_contact[-1]


def test_kelvin_voigt_free_surface_recovers_exponentially():
    """Retracting faster than k/b: the KV surface creeps back as x0(t) = x0(t1) exp(-k t / b)."""
    params = default_parameters(preset('kelvin-voigt')).with_values({'k0': 20.0, 'b0': 10.0})
    st = Stepper(preset('kelvin-voigt'), params)
    for d in np.linspace(1e-5, 2e-3, 200):
        st.step(d)
    for _ in range(2):  # jump away: two steps to leave
        st.step(-5e-3)
    x1 = st.surface_m
    assert not st.in_contact and st.force_N == 0.0
    for _ in range(500):
        assert st.step(-5e-3) == 0.0
    assert st.surface_m == pytest.approx(x1 * np.exp(-20.0 / 10.0 * 0.5), rel=1e-3)


def test_maxwell_surface_stays_where_it_was_left():
    """Maxwell has no restoring spring to ground: after release the dent is permanent (creep)."""
    st = Stepper(preset('maxwell'), default_parameters(preset('maxwell')))
    for d in np.linspace(0, 2e-3, 1000):
        st.step(d)
    for _ in range(100):
        st.step(-1e-3)
    dent = st.surface_m
    assert 0.0 < dent < 2e-3
    for _ in range(1000):
        st.step(-1e-3)
    assert st.surface_m == pytest.approx(dent, rel=1e-9)


depths = st.lists(st.floats(-3e-3, 6e-3, allow_nan=False), min_size=2, max_size=40)


@given(
    knots=depths,
    dt=st.floats(1e-3, 0.5),
    name=st.sampled_from(
        ['wiechert-nonlinear', 'sls', 'kelvin-voigt', 'maxwell-kelvin', 'generalized-maxwell']
    ),
)
def test_force_is_finite_nonnegative_and_zero_off_contact(knots, dt, name):
    model = preset(name)
    params = NONLIN if name == 'wiechert-nonlinear' else default_parameters(model)
    t = np.arange(len(knots)) * dt
    res = simulate(model, params, t, np.array(knots))
    assert np.all(np.isfinite(res.force_N))
    assert np.all(res.force_N >= 0.0)
    assert np.all(res.force_N[~res.in_contact] == 0.0)
    assert np.all(res.depth_m[res.in_contact] == res.surface_m[res.in_contact])


@given(d1=st.floats(1e-4, 5e-3), extra=st.floats(1e-5, 2e-3), hold=st.floats(0.01, 5.0))
def test_deeper_indentation_never_gives_less_force(d1, extra, hold):
    """Order preservation of the Wiechert dynamics: a deeper step-hold is never softer."""
    t = np.array([0.0, 0.01, 0.01 + hold])
    f1 = simulate(WN, NONLIN, t, np.array([0.0, d1, d1])).force_N
    f2 = simulate(WN, NONLIN, t, np.array([0.0, d1 + extra, d1 + extra])).force_N
    assert np.all(f2 >= f1 - 1e-12)
