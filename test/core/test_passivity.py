"""Passivity observer/controller: the observed energy never goes below zero.

Passivity observer/controller: observed energy never below zero, and it is the real sum
of displayed power (no hidden clamping); observe-only mode changes nothing.
"""

import math

from hypothesis import given, settings
from hypothesis import strategies as st
import numpy as np
import pytest

from tissue_sim_ros.core.teleop.passivity import PassivityController


@settings(max_examples=200, deadline=None)
@given(
    forces=st.lists(st.floats(0.0, 20.0), min_size=1, max_size=200),
    rates=st.lists(st.floats(-0.5, 0.5), min_size=1, max_size=200),
    dt=st.sampled_from([1e-4, 1e-3, 1e-2]),
    max_damping=st.floats(0.1, 1e4),
)
def test_energy_is_never_negative_and_is_the_displayed_energy(forces, rates, dt, max_damping):
    pc = PassivityController(max_damping)
    total = 0.0
    for i, f in enumerate(forces):
        v = rates[i % len(rates)]
        r = pc.step(f, v, dt)
        assert r.force_N >= 0.0 and math.isfinite(r.force_N)
        assert r.energy_J >= 0.0
        assert 0.0 <= r.damping_ns_per_m <= max_damping
        total += r.force_N * v * dt
        assert r.energy_J == pytest.approx(total, abs=1e-12 + 1e-9 * abs(total))
        if v > 0:  # pressing in can only be met with the full force (no energy is owed)
            assert r.force_N == f


def test_observer_only_passes_force_and_sees_the_delayed_spring_go_active():
    """A spring felt 50 ms late, pressed and released: the observer sees energy come out."""
    dt, k = 1e-3, 500.0
    t = np.arange(0, 2.0, dt)
    x = 4e-3 * np.sin(np.pi * t / 2.0) ** 2
    v = np.gradient(x, dt)
    delayed = np.concatenate([np.zeros(50), k * x[:-50]])
    obs, pc = PassivityController(enabled=False), PassivityController(max_damping_ns_per_m=1e3)
    out_obs = [obs.step(f, vi, dt).force_N for f, vi in zip(delayed, v)]
    out_pc = [pc.step(f, vi, dt).force_N for f, vi in zip(delayed, v)]
    np.testing.assert_array_equal(out_obs, delayed)
    assert obs.min_energy_J < -1e-4  # the delayed spring hands back energy it never got
    assert pc.min_energy_J >= 0.0 and pc.active_steps > 0 and pc.dissipated_J > 1e-4
    # the controller only ever lowers the force, and only while retracting
    diff = np.array(out_pc) - delayed
    assert np.all(diff <= 1e-12) and np.all(diff[v > 0] == 0.0)


def test_bad_settings_are_rejected():
    with pytest.raises(ValueError, match='max_damping_ns_per_m'):
        PassivityController(0.0)
    with pytest.raises(ValueError, match='dt_s'):
        PassivityController().step(1.0, 0.1, 0.0)
