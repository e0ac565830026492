"""Model-mediated predictor: estimation, rate-limited updates and fallback.

Model-mediated predictor: the estimator recovers known parameters from delayed data,
updates never move the force faster than the configured rate, and the fallback triggers
when the slave tissue has an effect the model lacks and cannot fit.
"""

import math

from hypothesis import given, settings
from hypothesis import strategies as st
import numpy as np
import pytest

from tissue_sim_ros.core.identification.effects import ModelSpec, parameters_for
from tissue_sim_ros.core.identification.synth import SYNTH_BASE_VALUES
from tissue_sim_ros.core.io.experiment import Experiment
from tissue_sim_ros.core.mechanics.presets import parameter_set_named
from tissue_sim_ros.core.runtime.latency import LatencyConfig, LatencyProcess
from tissue_sim_ros.core.teleop.bench import reference_depth
from tissue_sim_ros.core.teleop.interface import PredictorConfig
from tissue_sim_ros.core.teleop.predictor import (
    canonical_branch_order,
    Estimate,
    ModelMediatedPredictor,
    WindowedEstimator,
)


SPEC = ModelSpec('wiechert-nonlinear', ('contact_offset',))
TRUTH = dict(
    SYNTH_BASE_VALUES['wiechert-nonlinear'], offset=-4e-4
)  # true surface 0.4 mm above nominal


def slave_record(duration_s=24.0, values=TRUTH, spec=SPEC, noise_n=0.002, seed=0):
    """Slave (time, tool position, force) at 1 kHz for the bench's palpation cycles."""
    built = spec.build()
    t = np.arange(0.0, duration_s, 1e-3)
    depth = reference_depth(t)
    ex = Experiment('', '', 0, t, depth, np.zeros_like(t))
    f = built.simulate(parameters_for(built, values), [ex], 1e-3)[0]
    f = f + np.random.default_rng(seed).normal(0.0, noise_n, f.size)
    return t, -depth, f  # the master believes the surface at 0: position = -nominal depth


def delayed(t, link_seed=3, delay_s=0.2, loss=0.05):
    """Arrival order of the samples through a jittery, lossy link: [(arrival_s, index)]."""
    link = LatencyProcess(
        LatencyConfig(
            delay_s=delay_s,
            jitter_s=0.02,
            jitter_correlation=0.5,
            loss_probability=loss,
            seed=link_seed,
        )
    )
    arrivals = [(r, i) for i in range(t.size) for r in link.on_message(t[i]).release_s]
    return sorted(arrivals)


@pytest.mark.parametrize('link_seed', [3, 11, 5])
def test_estimator_recovers_known_parameters_from_delayed_lossy_data(link_seed):
    t, pos, f = slave_record()
    est = WindowedEstimator(PredictorConfig())
    for _, i in delayed(t, link_seed):
        est.add(t[i], pos[i], f[i])
        if est.due():
            est.refit()
    e = est.refit()
    assert est.fits >= 4
    assert e.nrmse < 0.02 and e.rmse_N < 1.5 * 0.002  # at the noise level
    assert e.surface_m == pytest.approx(4e-4, abs=1.5e-4)  # surface within 0.15 mm
    values = e.params.values()
    for name in ('k0', 'kappa0', 'k1', 'kappa1', 'b1', 'k2', 'kappa2', 'b2'):
        assert values[name] == pytest.approx(TRUTH[name], rel=0.4), name  # worst measured 0.27
    # relaxation time of the fast branch (b1 / k1 at small strain), the identifiable combination
    assert values['b1'] / values['k1'] == pytest.approx(TRUTH['b1'] / TRUTH['k1'], rel=0.4)


def test_branches_are_numbered_by_relaxation_time():
    swapped = {
        'k0': 1.0,
        'k1': 1.0,
        'kappa1': 5.0,
        'b1': 60.0,
        'k2': 2.0,
        'kappa2': 9.0,
        'b2': 1.2,
        'offset': 0.1,
    }
    assert canonical_branch_order(swapped) == {
        'k0': 1.0,
        'k1': 2.0,
        'kappa1': 9.0,
        'b1': 1.2,
        'k2': 1.0,
        'kappa2': 5.0,
        'b2': 60.0,
        'offset': 0.1,
    }
    assert canonical_branch_order({'k0': 1.0}) == {'k0': 1.0}


def test_estimator_ignores_non_finite_and_reordered_samples():
    est = WindowedEstimator(PredictorConfig())
    est.add(0.0, 0.0, 0.0)
    est.add(0.001, float('nan'), 0.1)
    est.add(0.002, 0.0, float('inf'))
    est.add(0.003, 0.0, 0.1)
    est.add(0.001, 0.0, 0.5)  # older than the last accepted
    ex = est.experiment()
    np.testing.assert_array_equal(ex.time_s, [0.0, 0.003])
    np.testing.assert_array_equal(ex.force_N, [0.0, 0.1])


def _estimate(values, surface_m=0.0, nrmse=0.01):
    params = parameter_set_named('takacs-nonlinear').with_values(values)
    return Estimate(params, surface_m, nrmse, 0.0, 100, 1.0, 0.0)


def _pressed_predictor(rate, depth_m=3e-3, steps=500):
    p = ModelMediatedPredictor(PredictorConfig(max_update_rate_n_per_s=rate), auto_refit=False)
    p.apply(_estimate({}))
    for _ in range(steps):
        p.step(-depth_m)
    return p


@settings(max_examples=25, deadline=None)
@given(scale=st.floats(0.05, 20.0), surface_mm=st.floats(-1.5, 1.5), rate=st.floats(0.1, 50.0))
def test_parameter_updates_never_move_the_force_faster_than_the_rate(scale, surface_mm, rate):
    p = _pressed_predictor(rate)
    base = parameter_set_named('takacs-nonlinear').values()
    before = p.force_N
    p.apply(
        _estimate(
            {
                k: v * scale if k.startswith('k') and not k.startswith('kappa') else v
                for k, v in base.items()
            },
            surface_mm * 1e-3,
        )
    )
    assert p.force_N == before  # the switch itself changes nothing
    offset0 = p.status()['handover_offset_N']
    assert offset0 == pytest.approx(before - p.source_N, abs=1e-12)
    lim = rate * 1e-3  # one step of the rate limit (N)
    offset = offset0
    prev_out, prev_src = before, None
    for _ in range(3000):
        out = p.step(-3e-3)
        # the contract: the offset shrinks by exactly one rate step per step until it is gone,
        # and the output is the source plus that offset, clipped to [0, max_force_n]
        offset = 0.0 if abs(offset) <= lim else offset - math.copysign(lim, offset)
        assert p.status()['handover_offset_N'] == pytest.approx(offset, abs=1e-12)
        assert out == pytest.approx(min(max(p.source_N + offset, 0.0), 50.0), abs=1e-12)
        if prev_src is not None and 0.0 < out < 50.0 and 0.0 < prev_out < 50.0:
            # unclipped: output change = source change + at most one rate step
            assert abs((out - prev_out) - (p.source_N - prev_src)) <= lim + 1e-12
        prev_out, prev_src = out, p.source_N
    assert abs(offset) == pytest.approx(max(0.0, abs(offset0) - 3000 * lim), abs=lim + 1e-12)


def test_fallback_triggers_when_the_tissue_has_an_effect_the_model_cannot_fit():
    """Damage softening the model cannot fit makes the predictor fall back.

    Damage softening (each loading softer than the last): no constant-parameter model
    explains the record, so the predictor hands back to direct feedback and warns.
    """
    spec = ModelSpec('wiechert-nonlinear', ('contact_offset', 'damage_softening'))
    built = spec.build()
    values = dict(TRUTH, damage=0.45)
    period = 3.4  # one palpation cycle of reference_depth
    rows_t, rows_pos, rows_f = [], [], []
    for n in range(5):  # five loadings of one specimen, each from rest
        t = np.arange(0.0, period, 1e-3)
        depth = reference_depth(t)
        ex = Experiment('s', f'l{n}', n, t, depth, np.zeros_like(t))
        rows_t.append(t + n * period)
        rows_pos.append(-depth)
        rows_f.append(built.simulate(parameters_for(built, values), [ex], 1e-3)[0])
    t, pos, f = (np.concatenate(x) for x in (rows_t, rows_pos, rows_f))

    def run(force):
        p = ModelMediatedPredictor(PredictorConfig())
        out = []
        for i in range(t.size):  # 200 ms late, no loss
            j = i - 200
            if j >= 0:
                p.on_slave_sample(t[j], pos[j], force[j])
            out.append(p.step(pos[i]))
        return p, np.array(out)

    p, out = run(f)
    assert p.estimator.fits >= 3
    assert not p.using_model and p.status()['mode'] == 'direct'
    assert p.estimate.nrmse > p.config.fallback_nrmse
    assert any('does not explain' in w for w in p.warnings)
    # in fallback the output is the delayed slave force (after the rate-limited handover)
    tail = slice(-200, None)
    np.testing.assert_allclose(out[tail], np.clip(f[-400:-200], 0, None), atol=1e-9)

    # control: the same protocol without damage is explained and the model is used
    undamaged = np.concatenate([rows_f[0]] * 5)
    q, _ = run(undamaged)
    assert q.using_model and q.estimate.nrmse < 0.05


def test_config_rejects_bad_values_by_name():
    with pytest.raises(ValueError, match='fallback_nrmse'):
        PredictorConfig(fallback_nrmse=-1.0)
    with pytest.raises(ValueError, match='max_update_rate_n_per_s'):
        PredictorConfig(max_update_rate_n_per_s=math.inf)


# ----------------------------------------------------------------- recursive baseline
from tissue_sim_ros.core.teleop.recursive import RecursivePredictor  # noqa: E402


def test_recursive_estimator_recovers_a_polynomial_contact_law():
    """The recursive (RLS) baseline finds a polynomial contact law from slave data.

    Slave data from f = 0.02 + 300 d + 4e4 d^2 + 2 d' (d below a surface at +0.5 mm): RLS
    finds the law (up to the onset offset its intercept absorbs) and predicts new depths.
    """
    p = RecursivePredictor(PredictorConfig(contact_force_n=1e-4), forgetting=1.0)
    t = np.arange(0.0, 6.0, 1e-3)
    depth = np.clip(3e-3 * np.sin(2 * np.pi * 0.4 * t) ** 2 - 2e-4, -2e-4, None)
    rate = np.gradient(depth, 1e-3)
    f = np.where(depth > 0, 0.02 + 300 * depth + 4e4 * depth**2 + 2.0 * rate, 0.0)
    f = np.clip(f, 0.0, None)
    surface = 5e-4
    for k in range(t.size):
        p.on_slave_sample(t[k], surface - depth[k], f[k])
    e = p.estimate
    assert e.nrmse < 0.02 and abs(e.surface_m - surface) < 5e-5
    d = surface - e.surface_m  # prediction at a new depth, at rest
    probe = 2.5e-3
    theta = np.array(e.theta)
    x = probe + d
    want = 0.02 + 300 * probe + 4e4 * probe**2
    got = theta[0] + theta[1] * x + theta[2] * x * x
    assert got == pytest.approx(want, rel=0.03)


def test_recursive_parameter_changes_reach_the_output_rate_limited():
    """A sudden stiffening at the slave moves the displayed force at the rate limit only.

    The master holds still while the slave tissue turns 3x stiffer: the estimate jumps,
    the displayed force may move by at most max_update_rate_n_per_s x step per step.
    """
    rate = 2.0
    p = RecursivePredictor(
        PredictorConfig(max_update_rate_n_per_s=rate, fallback_nrmse=10.0), min_contact_samples=10
    )
    prev, steps_in_model, moved = None, 0, 0.0
    for k in range(8000):
        t = k * 1e-3
        stiff = 300.0 if t < 1.5 else 900.0
        d = 1e-3 + 1e-3 * np.sin(2 * np.pi * 2.0 * t) ** 2
        p.on_slave_sample(t, -d, stiff * d)
        out = p.step(-2e-3)
        if prev is not None and p.using_model and prev[1]:
            assert abs(out - prev[0]) <= rate * 1e-3 + 1e-12
            steps_in_model += 1
            moved += abs(out - prev[0])
        prev = (out, p.using_model)
    assert steps_in_model > 7500
    assert out == pytest.approx(900.0 * 2e-3, rel=0.05)  # and it gets there
    assert moved > 0.9 * (900.0 - 300.0) * 2e-3
