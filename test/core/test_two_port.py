"""Two-port time-domain passivity.

The observed energy never goes negative, the slave's energy is the work the tissue returns,
and on the bench the layer neither chatters nor costs the predictor a fifth of its accuracy.
"""

from hypothesis import given, settings
from hypothesis import strategies as st
import numpy as np
import pytest

from tissue_sim_ros.core.teleop.bench import chatter_per_s, run_scheme, TeleopConfig
from tissue_sim_ros.core.teleop.two_port import SlaveEnergyObserver, TwoPortPassivity

_steps = st.lists(st.tuples(st.floats(-1.0, 5.0), st.floats(-0.2, 0.2),
                            st.floats(0.0, 1e-3)), min_size=1, max_size=300)


@settings(max_examples=200, deadline=None)
@given(steps=_steps, rise=st.sampled_from([float('inf'), 5.0, 0.5]))
def test_the_observed_energy_is_never_negative(steps, rise):
    # any wanted force (N), hand rate (m/s) and slave energy arriving in any increments (J)
    pc = TwoPortPassivity(max_rise_n_per_s=rise)
    received = 0.0
    for f, v, de in steps:
        received += de
        pc.on_slave_energy(received)
        r = pc.step(f, v, 1e-3)
        assert r.energy_J >= 0.0
        assert r.force_N >= 0.0
        assert pc.energy_out_J <= pc.received_J
        assert r.force_N <= max(f, 0.0)  # the layer only ever lowers the force


def test_without_the_layer_the_same_port_goes_negative():
    pc = TwoPortPassivity(enabled=False)
    for _ in range(100):
        pc.step(1.0, -0.01, 1e-3)  # a force pushing a retracting hand, nothing received
    assert pc.energy_J == pytest.approx(-1e-3)


def test_the_slave_energy_is_the_work_a_spring_returns():
    # f = k d loaded to d_max and unloaded: the channel puts k d_max^2 / 2 into the tissue
    # and gets the same back (up to the rectangle rule's O(step) error)
    k, d_max, n = 200.0, 4e-3, 4000
    obs = SlaveEnergyObserver()
    depth = np.concatenate([np.linspace(0.0, d_max, n), np.linspace(d_max, 0.0, n)])
    for d in depth:
        obs.step(k * d, d, 1e-3)
    assert obs.energy_out_J == pytest.approx(0.5 * k * d_max**2, rel=2e-3)
    assert obs.energy_in_J == pytest.approx(0.5 * k * d_max**2, rel=2e-3)
    assert obs.step(float('nan'), 0.0, 1e-3) == obs.energy_in_J  # a bad sample moves nothing


def test_chatter_counts_switches_between_zero_and_the_wanted_force():
    wanted = np.full(1000, 0.5)
    felt = np.where((np.arange(1000) // 100) % 2 == 0, 0.5, 0.0)  # 10 blocks: 9 switches
    assert chatter_per_s(felt, wanted, 1e-3) == pytest.approx(9.0)
    assert chatter_per_s(wanted, wanted, 1e-3) == 0.0


def test_on_the_bench_the_two_port_layer_on_the_predictor_neither_chatters_nor_injects():
    # 20 s closed loops at 200 ms one way (exactly repeatable): the one-port controller
    # chattered (26 switches between zero and the wanted force per second of contact); the
    # two-port one keeps the observed energy >= 0 with the error within 20 % of the
    # predictor's own
    cfg = TeleopConfig(delay_s=0.2, duration_s=20.0)
    alone = run_scheme('predictor', cfg)['metrics']
    one_port = run_scheme('predictor_passive', cfg)['metrics']
    two_port = run_scheme('predictor_two_port', cfg)['metrics']
    assert two_port['observed_energy_min_J'] >= 0.0
    assert two_port['chatter_per_s'] <= 1.0 < one_port['chatter_per_s']
    assert two_port['rms_N'] <= 1.2 * alone['rms_N']
