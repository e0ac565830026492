"""Two-port time-domain passivity.

The observed energy never goes negative, the slave's energy is the work the tissue returns,
and on the bench the layer neither chatters nor costs the predictor a fifth of its accuracy.
"""

import math

from hypothesis import example, given, settings
from hypothesis import strategies as st
import numpy as np
import pytest

from tissue_sim_ros.core.teleop.bench import chatter_per_s, run_scheme, TeleopConfig
from tissue_sim_ros.core.teleop.two_port import SlaveEnergyObserver, TwoPortPassivity
from tissue_sim_ros.errors import ConfigurationError

_steps = st.lists(st.tuples(st.floats(-1.0, 5.0), st.floats(-0.2, 0.2),
                            st.floats(0.0, 1e-3), st.booleans()), min_size=1, max_size=300)


@settings(max_examples=200, deadline=None)
@given(steps=_steps, rise=st.sampled_from([float('inf'), 5.0, 0.5]),
       budget=st.sampled_from(TwoPortPassivity.BUDGETS))
# the operator presses into the model, then the delayed force through the channel pushes the
# hand back with nothing received (200 derandomized examples did not try this order)
@example(steps=[(1.0, 0.1, 0.0, True), (1.0, -0.1, 0.0, False)], rise=math.inf, budget='net')
def test_the_observed_energy_is_never_negative(steps, rise, budget):
    # any wanted force (N), hand rate (m/s), slave energy arriving in any increments (J),
    # and the force from the master-side model or through the channel, in any order
    pc = TwoPortPassivity(max_rise_n_per_s=rise, budget=budget)
    received = 0.0
    for f, v, de, from_model in steps:
        received += de
        pc.on_slave_energy(received)
        out_before = pc.energy_out_J
        r = pc.step(f, v, 1e-3, from_model=from_model)
        assert r.energy_J >= 0.0
        assert r.force_N >= 0.0
        # what the operator was handed: no more than the slave returned (split), or than
        # that plus the operator's own work on the master port (net)
        own = pc.energy_in_J if budget == 'net' else 0.0
        assert pc.energy_out_J <= pc.received_J + own
        if not from_model:  # a force through the channel spends only what was received
            assert pc.energy_out_J <= max(out_before, pc.received_J)
        assert r.force_N <= max(f, 0.0)  # the layer only ever lowers the force


def _spring_cycle(pc, k=200.0, d_max=4e-3, n=4000, dt=1e-3, from_model=True):
    """Press a spring f = k d in to d_max and let it push the hand back out; felt forces."""
    depth = np.concatenate([np.linspace(0.0, d_max, n), np.linspace(d_max, 0.0, n)])
    felt = [pc.step(k * d, (d - d0) / dt, dt, from_model=from_model).force_N
            for d0, d in zip(depth, depth[1:])]
    return np.asarray(felt), k * depth[1:]


def test_the_net_budget_lets_a_local_spring_return_what_the_operator_stored():
    # nothing arrives from the slave: a master-side spring may give back the k d_max^2 / 2
    # the operator pressed into it (net), never more; the split budget cuts it to zero
    net, want = _spring_cycle(TwoPortPassivity(budget='net'))
    split, _ = _spring_cycle(TwoPortPassivity(budget='split'))
    unloading = slice(4000, None)
    assert np.max(np.abs(net - want)) < 1e-9 * 200.0 * 4e-3 * 4000  # returned in full...
    assert np.max(split[unloading]) == 0.0  # ...where the split budget has nothing
    # the same force come through the channel (a predictor showing the delayed force):
    # the operator's work went on to the slave, and only what came back may be spent
    through, _ = _spring_cycle(TwoPortPassivity(budget='net'), from_model=False)
    assert np.max(through[unloading]) == 0.0
    pc = TwoPortPassivity(budget='net')
    _spring_cycle(pc)
    # the balance of an ideal spring: in = out (the rectangle rule's O(step) error apart)
    assert pc.energy_in_J == pytest.approx(0.5 * 200.0 * 4e-3**2, rel=2e-3)
    assert pc.energy_J == pytest.approx(0.0, abs=2e-3 * pc.energy_in_J)
    # and nothing beyond: pushing the hand out with no work put in is cut
    assert TwoPortPassivity(budget='net').step(1.0, -0.01, 1e-3).force_N == 0.0
    with pytest.raises(ConfigurationError, match="budget = 'both'"):
        TwoPortPassivity(budget='both')


@pytest.mark.parametrize('budget', TwoPortPassivity.BUDGETS)
def test_a_step_that_would_spend_just_over_the_budget_spends_exactly_the_budget(budget):
    # the boundary: 0.1 mJ has arrived and the wanted force would hand out 0.5 uJ more in
    # one step of a retracting hand; it is lowered to spend exactly 0.1 mJ, and no more
    pc = TwoPortPassivity(budget=budget)
    pc.on_slave_energy(1e-4)
    v, dt = -0.01, 1e-3
    r = pc.step((1e-4 + 5e-7) / (abs(v) * dt), v, dt)
    assert r.limited
    assert r.force_N * abs(v) * dt == pytest.approx(1e-4, rel=1e-12)
    assert r.energy_J == 0.0 and pc.energy_out_J == 1e-4
    # and a step within it passes unchanged
    pc = TwoPortPassivity(budget=budget)
    pc.on_slave_energy(1e-4)
    assert pc.step((1e-4 - 5e-7) / (abs(v) * dt), v, dt).force_N == (1e-4 - 5e-7) / 1e-5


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


@pytest.mark.parametrize('delay_s, stiffness', [(0.05, 1.0), (0.2, 1.0), (0.2, 1.5)],
                         ids=['50ms', '200ms', '200ms-1.5x'])
def test_on_the_bench_the_two_port_layer_on_the_predictor_neither_chatters_nor_injects(
        delay_s, stiffness):
    # 20 s closed loops (exactly repeatable): the one-port controller chattered at 200 ms
    # (26 switches between zero and the wanted force per second of contact); the two-port
    # one keeps the observed energy >= 0 with the error within 20 % of the predictor's own.
    # 50 ms is where the split budget cost +97 % (60 s runs): the force rising at the
    # model's takeover found nothing received yet. On the tissue 1.5x the nominal one the
    # delayed force of the first hold, spending the operator's work on the model that was
    # not yet shown, switched 24 times in 0.1 s (1.44 per s over 30 s)
    cfg = TeleopConfig(delay_s=delay_s, duration_s=20.0, tissue_stiffness_scale=stiffness)
    alone = run_scheme('predictor', cfg)['metrics']
    two_port = run_scheme('predictor_two_port', cfg)['metrics']
    assert two_port['observed_energy_min_J'] >= 0.0
    assert two_port['chatter_per_s'] <= 1.0
    assert two_port['rms_N'] <= 1.2 * alone['rms_N']
    assert two_port['passivity_limited_steps'] > 0 or delay_s < 0.2  # it does act at 200 ms
    if delay_s == 0.2:
        assert run_scheme('predictor_passive', cfg)['metrics']['chatter_per_s'] > 1.0
