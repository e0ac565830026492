"""replay_history (kernels.py): a run that follows a recorded one is that run, bit for bit.

A Jacobian column moves one parameter; while the surface stays at the tool, the branches
it does not touch go through the recorded states. These tests compare the replay with
simulate_history itself (the independent figure) on protocols that leave the surface
and come back, on sampled data with sub-steps, bonded contact, power-law dashpots and a
user element law.
"""

from hypothesis import given, settings
from hypothesis import strategies as st
import numpy as np
import pytest

from tissue_sim_ros.core.identification.effect_api import (
    Effect,
    EffectParameter,
    ElementLaw,
    register_effect,
)
from tissue_sim_ros.core.identification.effects import ModelSpec, parameters_for
from tissue_sim_ros.core.identification.force_memo import changed_branches
from tissue_sim_ros.core.mechanics import kernels
from tissue_sim_ros.core.mechanics.models import compile_model
from tissue_sim_ros.core.mechanics.presets import parameter_set_named

MAX_STEP_S = 5e-3
SPECS = {
    'nonlinear': ModelSpec('wiechert-nonlinear'),
    'linear': ModelSpec('wiechert-linear'),
    'power-law dashpots': ModelSpec('wiechert-nonlinear', ('rate_dependent_damping',)),
}


def _cubic(x, v, k3_law):
    return k3_law * x * x * x if x > 0.0 else 0.0


def _compiled(name: str, contact: str = 'unilateral', spec: ModelSpec | None = None,
              **values):
    spec = spec or SPECS[name]
    built = spec.build()
    base = parameter_set_named(
        'takacs-linear' if name == 'linear' else 'takacs-nonlinear').values()
    if 'nrate' in built.parameter_names:
        values.setdefault('nrate', 0.7)
    params = parameters_for(built, {**base, **values})
    return compile_model(built.model, params, contact=contact)


def _protocol(dt_s: float, end_depth_m: float, speed_m_s: float, again: bool = False):
    """Ramp to 4 mm, hold, retract to end_depth_m (below 0: the tool leaves), hold.

    ``again``: from end_depth_m straight back to 4 mm and hold (the tool presses again).
    """
    ramp = 4e-3 / speed_m_s
    back = abs(4e-3 - end_depth_m) / speed_m_s
    times = [0.0, ramp, ramp + 0.3, ramp + 0.3 + back]
    depths = [0.0, 4e-3, 4e-3, end_depth_m]
    times += [ramp + 0.3 + 2 * back, ramp + 0.6 + 2 * back] if again else [ramp + 0.6 + back]
    depths += [4e-3, 4e-3] if again else [end_depth_m]
    t = np.arange(0.0, times[-1], dt_s)
    return t, np.ascontiguousarray(np.interp(t, times, depths))


def _direct(p, t, depth):
    f, s, c = np.empty(t.size), np.empty(t.size), np.empty(t.size)
    kernels.simulate_history(p, t, depth, MAX_STEP_S, f, s, c)
    return f, c


def _record(p, t, depth):
    n = kernels.history_steps(t, MAX_STEP_S)
    nb = int(p[1])
    f, d, e, c = np.empty(t.size), np.empty((n, nb)), np.empty((n, nb)), np.empty(n)
    kernels.simulate_history_recorded(p, t, depth, MAX_STEP_S, f, d, e, c)
    return f, (d, e, c)


def _replay(p, t, depth, changed, recorded):
    f = np.empty(t.size)
    kernels.replay_history(p, t, depth, MAX_STEP_S, np.asarray(changed, dtype=np.bool_),
                           *recorded, f)
    return f


def _moved(p, where: str, factor: float):
    """Return p with one parameter scaled: the damper, an equilibrium stiffness or a branch's."""
    q = p.copy()
    ne, nb = int(p[0]), int(p[1])
    branch = kernels.P_HEAD + 3 * ne
    slot = {'damper': 2, 'equilibrium k': kernels.P_HEAD,
            'branch 1 k': branch, 'branch 2 b': branch + 2 * nb + 1,
            'branch 1 kappa': branch + nb}[where]
    q[slot] = q[slot] * factor if q[slot] != 0.0 else factor * 10.0
    return q


def test_the_recorded_run_is_simulate_history_and_keeps_each_steps_states():
    c = _compiled('nonlinear')
    t, depth = _protocol(8e-3, -1e-3, 0.01)  # 8 ms samples: two 4 ms steps each
    f, (d, e, contact) = _record(c.vector, t, depth)
    ref, contact_samples = _direct(c.vector, t, depth)
    assert np.array_equal(f, ref)
    assert d.shape == (kernels.history_steps(t, MAX_STEP_S), 2) == (2 * (t.size - 1), 2)
    # each sample's last sub-step ends where simulate_history's sample does
    assert np.array_equal(contact[1::2], contact_samples[1:])
    kappa = c.vector[kernels.P_HEAD + 3 + 2:kernels.P_HEAD + 3 + 4]  # after ne 1's three, k1 k2
    np.testing.assert_array_equal(e, np.exp(np.minimum(kappa * np.abs(d), kernels.EXP_ARG_MAX)))
    assert 0.0 < contact.mean() < 1.0  # the tool left the surface: both kinds of step


@settings(max_examples=60, deadline=None)
@given(name=st.sampled_from(sorted(SPECS)), dt_s=st.sampled_from([1e-3, 4e-3, 16e-3]),
       end_depth_m=st.floats(-2e-3, 3e-3), speed=st.floats(2e-3, 0.08),
       where=st.sampled_from(['damper', 'equilibrium k', 'branch 1 k', 'branch 2 b',
                              'branch 1 kappa']),
       factor=st.floats(0.3, 3.0), bonded=st.booleans(), again=st.booleans())
def test_a_replayed_run_is_bit_for_bit_the_run_itself(name, dt_s, end_depth_m, speed, where,
                                                      factor, bonded, again):
    c = _compiled(name, 'bonded' if bonded else 'unilateral')
    t, depth = _protocol(dt_s, end_depth_m, speed, again)
    _, recorded = _record(c.vector, t, depth)
    q = _moved(c.vector, where, factor)
    changed = changed_branches(c.vector, q)
    assert changed is not None and changed.sum() == where.startswith('branch')
    ref, _ = _direct(q, t, depth)
    assert np.array_equal(_replay(q, t, depth, changed, recorded), ref)


@pytest.mark.parametrize('recorded_b1, replayed_b1, free_alone', [
    (1.0, 0.1, 'replay'), (0.1, 1.0, 'recorded')])
def test_a_replay_whose_surface_parts_from_the_recorded_ones_steps_every_branch(
        recorded_b1, replayed_b1, free_alone):
    """The tool retracts to 0.1 mm and presses again: one run's surface parts alone.

    Branch 1's damping (x 0.1) decides whether the surface comes free for a while. After
    the runs part, the unchanged branch has another history in each, so the replay must
    step every branch to the end, through the second indentation.
    """
    c = _compiled('nonlinear')
    t, depth = _protocol(1e-3, 1e-4, 0.002, again=True)
    b1 = kernels.P_HEAD + 3 + 4
    p_rec, q = c.vector.copy(), c.vector.copy()
    p_rec[b1] *= recorded_b1
    q[b1] *= replayed_b1
    rec_f, recorded = _record(p_rec, t, depth)
    ref, contact_q = _direct(q, t, depth)
    contact_rec = recorded[2]  # one step per 1 ms sample
    alone = {'replay': np.sum((contact_rec == 1.0) & (contact_q[1:] == 0.0)),
             'recorded': np.sum((contact_rec == 0.0) & (contact_q[1:] == 1.0))}
    assert alone[free_alone] > 50 and sum(alone.values()) == alone[free_alone]
    assert not np.any((contact_rec == 0.0) & (contact_q[1:] == 0.0))  # never both free
    assert contact_rec[-1] == contact_q[-1] == 1.0  # both back at the tool
    assert np.array_equal(_replay(q, t, depth, [True, False], recorded), ref)
    assert not np.array_equal(ref, rec_f)


def test_a_user_element_law_family_replays_bit_for_bit(user_effects):
    register_effect(Effect('replay_cubic', 'A cubic spring', 'p', 's', 'l', 'element_law',
                           parameters=(EffectParameter('k3_law', 'N/m^3', 0.0, 1e12, 1e6),),
                           law=ElementLaw(_cubic)), 'test')
    spec = ModelSpec('wiechert-nonlinear', ('replay_cubic',))
    c = _compiled('nonlinear', spec=spec, k3_law=2e6)
    assert c.kernels is not kernels
    t, depth = _protocol(4e-3, -1e-3, 0.02)
    n = c.kernels.history_steps(t, MAX_STEP_S)
    f0, d, e, con = np.empty(t.size), np.empty((n, 2)), np.empty((n, 2)), np.empty(n)
    c.kernels.simulate_history_recorded(c.vector, t, depth, MAX_STEP_S, f0, d, e, con)
    law_slot = c.vector.size - 1  # the law's k3 is the vector's last entry
    assert c.vector[law_slot] == 2e6
    for slot in (law_slot, kernels.P_HEAD + 3 + 1):  # the law's k3, then branch 2's k
        q = c.vector.copy()
        q[slot] *= 1.7
        ref, s, cc = np.empty(t.size), np.empty(t.size), np.empty(t.size)
        c.kernels.simulate_history(q, t, depth, MAX_STEP_S, ref, s, cc)
        out = np.empty(t.size)
        c.kernels.replay_history(q, t, depth, MAX_STEP_S, changed_branches(c.vector, q),
                                 d, e, con, out)
        assert np.array_equal(out, ref) and not np.array_equal(ref, f0)


def test_changed_branches_names_the_branches_a_replay_integrates():
    p = _compiled('nonlinear').vector  # ne 1, nb 2: k_e kappa_e onset_e, k1 k2 kappa1 ...
    branch = kernels.P_HEAD + 3
    assert changed_branches(p, p.copy()).tolist() == [False, False]
    for slot, expected in [(2, [False, False]), (kernels.P_HEAD + 1, [False, False]),
                           (branch, [True, False]), (branch + 1, [False, True]),
                           (branch + 2, [True, False]), (branch + 5, [False, True]),
                           (branch + 6, [True, False])]:  # k1, k2, kappa1, b2, n1
        q = p.copy()
        q[slot] += 0.5
        assert changed_branches(p, q).tolist() == expected, slot
    both = p.copy()
    both[[branch, branch + 1]] *= 2.0
    assert changed_branches(p, both) is None  # every branch integrated: nothing to gain
    for slot in (0, 1, 3):  # element counts, bonding: another layout
        q = p.copy()
        q[slot] += 1.0
        assert changed_branches(p, q) is None
    assert changed_branches(p, p[:-1]) is None
