"""The measurement correction (Smith-predictor term) of the model-mediated predictor.

Zero delay gives the measured force itself, whatever the model's error; the gain is the
lag regression of the error's own record; and on the closed-loop bench the corrected
predictor is never worse than direct feedback without delay.
"""

import math

from hypothesis import example, given, settings
from hypothesis import strategies as st
import numpy as np
import pytest

from tissue_sim_ros.core.identification.effects import ModelSpec, parameters_for
from tissue_sim_ros.core.identification.synth import SYNTH_BASE_VALUES, TRUE_EFFECT_VALUES
from tissue_sim_ros.core.mechanics.presets import parameter_set_named
from tissue_sim_ros.core.mechanics.simulate import Stepper
from tissue_sim_ros.core.teleop.bench import reference_depth, run_scheme, TeleopConfig
from tissue_sim_ros.core.teleop.correction import lag_gain
from tissue_sim_ros.core.teleop.interface import PredictorConfig
from tissue_sim_ros.core.teleop.predictor import Estimate, ModelMediatedPredictor
from tissue_sim_ros.errors import ConfigurationError


def _real_tissue(stiffness_scale: float) -> Stepper:
    """Return a tissue the predictor's model cannot match: nonlinear Wiechert + lateral tension."""
    built = ModelSpec('wiechert-nonlinear', ('lateral_tension',)).build()
    values = dict(SYNTH_BASE_VALUES['wiechert-nonlinear'], **TRUE_EFFECT_VALUES['lateral_tension'])
    values = {k: v * stiffness_scale if k in ('k0', 'k1', 'k2') else v
              for k, v in values.items() if k in built.parameter_names}
    return Stepper(built.model, parameters_for(built, values), 1e-3)


def _worst_error_at_zero_delay(p, tissue: Stepper, steps: int, apply_at: int = -2,
                               est: Estimate | None = None) -> float:
    """Return max |output - measured| (N) of ``p`` on the bench's palpations with no delay.

    Each slave sample arrives in the step it was measured; ``est`` is applied at step
    ``apply_at`` and the steps up to the one after it are not counted.
    """
    t = np.arange(steps) * 1e-3
    depth = reference_depth(t)
    assert depth.max() > 1e-3  # the record presses in
    worst = 0.0
    for k in range(t.size):
        f = tissue.step(float(depth[k]))
        p.on_slave_sample(t[k], -depth[k], f)
        if k == apply_at:
            p.apply(est)
        out = p.step(-depth[k], t[k])
        if k > apply_at + 1:
            worst = max(worst, abs(out - f))
    return worst


@settings(max_examples=15, deadline=None)
@given(stiffness=st.floats(0.3, 3.0), model_scale=st.floats(0.2, 5.0),
       surface_mm=st.floats(-1.0, 1.0), apply_at=st.integers(200, 2500))
# found by hypothesis in a full run: the switch's offset took the newest error (a sample
# that arrived in its own step) with the model as of the step before, so it exceeded one
# rate-limit step and lasted three steps
@example(stiffness=1.0, model_scale=1.0, surface_mm=1.0, apply_at=402)
def test_at_zero_delay_the_output_is_the_measured_force(
        stiffness, model_scale, surface_mm, apply_at):
    # each slave sample arrives in the step it was measured (no delay, no loss); the
    # predictor's model is wrong in stiffness and surface, and the tissue has lateral
    # tension it lacks: the output is still the measured force, before and after the switch
    tissue = _real_tissue(stiffness)
    p = ModelMediatedPredictor(PredictorConfig(), auto_refit=False)
    base = parameter_set_named('takacs-nonlinear').values()
    wrong = {k: v * model_scale if k in ('k0', 'k1', 'k2') else v for k, v in base.items()}
    est = Estimate(parameter_set_named('takacs-nonlinear').with_values(wrong),
                   surface_mm * 1e-3, 0.01, 0.0, 100, 1.0, 0.0)
    # the switch's own offset is within one rate-limit step: from the step after it
    worst = _worst_error_at_zero_delay(p, tissue, 3400, apply_at, est)
    assert p.using_model
    assert worst <= 1e-9


@settings(max_examples=15, deadline=None)
@given(stiffness=st.floats(0.3, 3.0), low=st.floats(0.2, 1.0), width=st.floats(0.0, 2.0))
def test_at_zero_delay_a_weighted_prior_passes_the_measured_force(stiffness, low, width):
    # the prior is shown at its weight and its error is measured against that same weighted
    # force: with no delay the output is the measured force from the first sample on
    tissue = _real_tissue(stiffness)
    cfg = PredictorConfig(start_with_prior=True, prior_set='takacs-nonlinear',
                          prior_scale_range=(low, low + width))
    p = ModelMediatedPredictor(cfg, auto_refit=False)
    worst = _worst_error_at_zero_delay(p, tissue, 2000)
    assert p.using_model
    assert worst <= 1e-9


@settings(max_examples=50, deadline=None)
@given(low=st.floats(0.05, 5.0), width=st.floats(0.0, 5.0), other=st.floats(0.01, 10.0))
def test_the_prior_weight_has_the_smallest_worst_relative_error_over_its_range(
        low, width, other):
    # shown at weight a, a prior errs by |a - s| / s of a real force s times its own; over
    # s in [low, high] the worst of that is at an end. The weight is the harmonic mean, no
    # other weight does better, and its worst error is (high - low) / (high + low)
    high = low + width
    w = PredictorConfig(prior_scale_range=(low, high)).prior_weight

    def worst(a):
        return max(abs(a - low) / low, abs(a - high) / high)

    assert worst(w) <= worst(other) + 1e-12
    assert worst(w) == pytest.approx((high - low) / (high + low), abs=1e-12)
    assert PredictorConfig(prior_scale_range=(1.0, 1.0)).prior_weight == 1.0


@pytest.mark.parametrize('bad', [(0.0, 1.5), (-1.0, 1.0), (1.5, 0.5), (0.5, math.nan),
                                 (0.5, math.inf), (0.5,), (0.5, 1.0, 1.5), 'wide', None])
def test_a_bad_prior_scale_range_is_named_with_what_is_expected(bad):
    with pytest.raises(ConfigurationError, match=r'prior_scale_range = .*0 < low <= high'):
        PredictorConfig(prior_scale_range=bad)


def test_a_prior_set_for_another_law_and_a_finite_strain_model_are_refused_up_front():
    # a set the model has no parameter of would have started it from its defaults; a
    # finite-strain law failed only at the first refit, for want of a specimen's geometry
    with pytest.raises(ConfigurationError, match=r"'ecoflex-00-30' sets h_mu1.*has none of"):
        PredictorConfig(prior_set='ecoflex-00-30', start_with_prior=True)
    with pytest.raises(ConfigurationError, match='area and height.*wiechert-nonlinear'):
        PredictorConfig(model='hyperelastic-ogden-2', prior_set='ecoflex-00-30')
    assert PredictorConfig(prior_set='takacs-nonlinear').prior_weight == 0.75


def test_the_gain_is_the_lag_regression_of_the_error_record():
    rng = np.random.default_rng(2)
    phi, n = 0.99, 200_000
    e = np.empty(n)
    e[0] = 0.0
    for i in range(1, n):
        e[i] = phi * e[i - 1] + rng.normal()
    assert lag_gain(e, 0) == 1.0
    for lag in (1, 10, 100):
        assert lag_gain(e, lag) == pytest.approx(phi ** lag, abs=0.03)
    assert lag_gain(rng.normal(size=n), 5) == pytest.approx(0.0, abs=0.01)
    # an error that reverses over the lag is not fed forward against itself
    assert lag_gain(np.sin(np.arange(n) * np.pi / 50), 50) == 0.0
    # no pair of an error and the error one lag before: the gain the caller gives for it
    # (a fitted model's residual: 0; a prior's bias: 1, the Smith predictor's own)
    for without_pairs in (0.0, 1.0):
        assert lag_gain(np.ones(10), 20, without_pairs) == without_pairs  # shorter than the lag
        assert lag_gain(np.zeros(100), 3, without_pairs) == without_pairs
        assert lag_gain(np.concatenate([np.zeros(30), -np.ones(10)]), 30,
                        without_pairs) == without_pairs
        # one such pair decides: it reverses (-1 after +1)
        assert lag_gain(np.concatenate([np.zeros(29), [1.0], np.zeros(20), -np.ones(10)]), 30,
                        without_pairs) == 0.0


@pytest.mark.parametrize('fitted, gain', [(True, 0.0), (False, 1.0)])
def test_without_a_lag_pair_a_fitted_model_gets_gain_0_and_a_prior_1(fitted, gain):
    # 1.5 s of slave record, 0.5 s off the tissue then pressing in, against a 2 s lag: no
    # pair of an error and the error one lag before it. A fitted model's residual is fed
    # forward only once the record shows it lasting (0); a prior's bias at once (1)
    from tissue_sim_ros.core.mechanics.presets import default_parameters, preset
    from tissue_sim_ros.core.teleop.correction import MeasurementCorrection

    c = MeasurementCorrection(PredictorConfig())
    model = preset('wiechert-nonlinear')
    c.rebuild(model, default_parameters(model), 0.0, fitted=fitted)
    for i in range(1500):
        depth = max(0.0, (i - 500) * 2e-6)
        c.add(i * 1e-3, -depth, 0.5 * 1e3 * depth)  # the record's force: not the model's
    assert c.latest_error_N != 0.0
    assert c.gain(2.0) == gain
    assert c.gain(0.2) == pytest.approx(1.0, abs=0.05)  # pairs there: the regression's


def test_on_the_bench_the_corrected_predictor_is_never_worse_than_direct_feedback():
    # 20 s closed loops (exactly repeatable): without delay the corrected predictor is at
    # least as good as direct feedback (the model alone was 4x worse: it lacks the lateral
    # tension), and at 2 ms it is better than direct by a third
    rms = {}
    for delay in (0.0, 0.002):
        for scheme in ('direct', 'predictor'):
            rms[delay, scheme] = run_scheme(scheme, TeleopConfig(delay_s=delay, duration_s=20.0)
                                            )['metrics']['rms_N']
    alone = run_scheme('predictor', TeleopConfig(
        delay_s=0.0, duration_s=20.0, predictor=PredictorConfig(measurement_correction=False)))
    assert rms[0.0, 'predictor'] <= rms[0.0, 'direct']
    assert rms[0.002, 'predictor'] <= 0.7 * rms[0.002, 'direct']
    assert alone['metrics']['rms_N'] > 2 * rms[0.0, 'direct']


@pytest.mark.parametrize('stiffness', [0.5, 0.7, 1.0, 1.3, 1.5])
def test_a_prior_lowers_the_first_contact_error_and_a_wrong_one_is_no_worse_than_direct(
        stiffness):
    # 12 s closed loops at 200 ms one way on tissues 0.5x-1.5x the prior's springs (with
    # the lateral tension the prior lacks, and the surface 0.5 mm from where the master
    # believes): over the first palpation cycle the prior, shown at the weight of its
    # default +-50 % range (0.75), is at least 2x better than no prior at every stiffness
    # (0.5x-1.5x: 2.50, 5.10, 7.23, 4.40, 3.03x). Shown at full weight (a range of (1, 1))
    # it was 2.00x at 0.7x, where the prior is 1.4x too stiff, and 0.84x at 0.5x
    from tissue_sim_ros.core.identification.synth import SYNTH_BASE_VALUES

    prior = dict(SYNTH_BASE_VALUES['wiechert-nonlinear'])

    def first(scheme, **predictor):
        cfg = TeleopConfig(delay_s=0.2, duration_s=12.0, tissue_stiffness_scale=stiffness,
                           predictor=PredictorConfig(**predictor))
        return run_scheme(scheme, cfg)['metrics']['first_contact_rms_N']

    with_prior = first('predictor', start_with_prior=True, prior=prior)
    without = first('predictor')
    assert 2.0 * with_prior <= without
    assert with_prior < first('direct')
