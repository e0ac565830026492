"""A wrapper's per-step update in the 1 kHz loop: the engine the node and a replay build.

The reference is the wrapper's own history hook: stepping the staged engine at 1 kHz must
give what ``BuiltModel.simulate`` gives from the whole history, and a state snapshot must
restore the stages with the tissue (exact replay).
"""

from pathlib import Path
import textwrap

import numpy as np
import pytest

from tissue_sim_ros.core.identification.effect_api import load_effect_file, unregister_effect
from tissue_sim_ros.core.identification.effects import EFFECTS, loop_parameters, ModelSpec
from tissue_sim_ros.core.io.experiment import Experiment
from tissue_sim_ros.core.mechanics.presets import parameter_set_named, preset
from tissue_sim_ros.core.mechanics.simulate import Stepper
from tissue_sim_ros.core.runtime.engines import point_engine, StagedEngine
from tissue_sim_ros.errors import ConfigurationError

ROOT = Path(__file__).resolve().parents[2]
FRICTION_FILE = ROOT / 'examples' / 'effects' / 'trocar_friction.py'
SPEC = 'wiechert-nonlinear+trocar_friction'


@pytest.fixture
def friction(user_effects):
    """Register the trocar friction example for one test."""
    load_effect_file(FRICTION_FILE)


def _engine(friction_N=0.05):
    model = preset(SPEC)
    params = loop_parameters(model, parameter_set_named('takacs-nonlinear'),
                             {'friction_N': friction_N})
    return model, params, point_engine(model, params, 1e-3)


def _press(n=1500):
    t = np.arange(n) * 1e-3
    return t, np.interp(t, [0.0, 0.5, 0.8, 1.5], [0.0, 5e-3, 5e-3, -1e-3])


def test_a_plain_preset_steps_in_a_bare_stepper():
    engine = point_engine(preset('wiechert-nonlinear'), parameter_set_named('takacs-nonlinear'),
                          1e-3)
    assert type(engine) is Stepper


def test_the_staged_engine_gives_what_the_history_hook_gives(friction):
    model, params, engine = _engine()
    assert isinstance(engine, StagedEngine) and engine.stepper.compiled.model is model
    t, depth = _press()
    engine.reset(depth[0])
    stepped = np.array([engine.force_N] + [engine.step(d) for d in depth[1:]])
    ex = Experiment('S1', 'press', 0, t, depth, np.zeros_like(t), 'press')
    history = ModelSpec.parse(SPEC).build().simulate(params, [ex], 1e-3)[0]
    diff = np.abs(stepped - history)
    # one physics: equal but at the corners, where a backward and a central difference of
    # the depth disagree (one sample each)
    assert np.sum(diff > 1e-9) <= 4, np.flatnonzero(diff > 1e-9)
    tissue = Stepper(model, parameter_set_named('takacs-nonlinear'), 1e-3)
    tissue.reset(depth[0])
    plain = np.array([0.0] + [tissue.step(d) for d in depth[1:]])
    pressing, retracting = (t > 0.1) & (t < 0.45), (t > 0.9) & (t < 1.4)
    np.testing.assert_allclose((stepped - plain)[pressing], 0.05, rtol=1e-6)
    np.testing.assert_allclose((stepped - plain)[retracting], -0.05, rtol=1e-6)


def test_a_snapshot_restores_the_stages_with_the_tissue(friction):
    """What exact replay relies on: state() after the Stepper's holds each stage's."""
    _, _, engine = _engine()
    _, depth = _press()
    engine.reset(0.0)
    for d in depth[:300]:  # pressing: the friction stage holds the last depth
        engine.step(d)
    snap = engine.state()
    assert snap.size == engine.stepper.state().size + 2
    first = [engine.step(d) for d in depth[300:360]]
    engine.reset(0.0)  # a different state, stages at rest
    engine.set_state(snap)
    again = [engine.step(d) for d in depth[300:360]]
    assert again == first
    with pytest.raises(Exception, match=r'expected \(\d+,\)'):
        engine.set_state(snap[:-1])


def test_a_live_change_reaches_the_stage_and_the_tissue(friction):
    _, params, engine = _engine(0.05)
    engine.reset(0.0)
    engine.step(1e-4)
    before = engine.step(2e-4)  # pressing at 0.1 m/s: friction + tissue
    engine.reset(0.0)
    engine.set_parameters(params.with_values({**params.values(), 'friction_N': 0.2,
                                              'k0': 2 * params['k0'].value}))
    engine.step(1e-4)
    after = engine.step(2e-4)
    assert engine.stepper.compiled.params['k0'].value == 2 * params['k0'].value
    assert after - before > 0.15 - 1e-3  # 0.15 N more friction, and a stiffer tissue


def test_node_config_builds_the_staged_loop(friction):
    from tissue_sim_ros.core.io.node_config import NodeConfig

    _, params, _ = _engine()
    cfg = NodeConfig(model=SPEC, params=params, step_s=1e-3)
    assert isinstance(cfg.build_loop().engine, StagedEngine)


_UPDATE_FILE = """
import math
import numpy as np
from tissue_sim_ros.core.identification.effect_api import (
    Effect, EffectParameter, StepUpdate, Wrapper)


def force(f, ctx):
    v = np.gradient(ctx.experiment.depth_m, ctx.experiment.time_s)
    return f + ctx.values['fric'] * np.tanh(v / 2e-4)


def update(f, d, h, state, fric):
    {body}


EFFECTS = [Effect('my_step', 'A test wrapper', 'physics', 'signature', 'literature',
                  'wrapper', parameters=(EffectParameter('fric', 'N', 0.0, 1.0, 0.01),),
                  wrapper=Wrapper(force=force, step=StepUpdate(update, state_size=2),
                                  {extra}))]
"""


@pytest.mark.parametrize('body, extra, expected', [
    ('return f + fric', 'order=5.0',
     'wrapper.step differs from wrapper.force on a test ramp at 1 kHz'),
    ('return f * 1e308 * 1e308', 'order=5.0', 'wrapper.step returned NaN or inf'),
    ('return f + state[5]', 'order=5.0', 'wrapper.step failed on a test ramp at 1 kHz:'
                                         ' IndexError'),
    ('return f', 'depth=lambda d, c: d', 'a wrapper with a step update has force and no'
                                         ' other hook'),
])
def test_a_per_step_update_that_is_not_its_history_hook_is_refused(tmp_path, body, extra,
                                                                   expected):
    path = tmp_path / 'step.py'
    path.write_text(textwrap.dedent(_UPDATE_FILE).replace('{body}', body)
                    .replace('{extra}', extra), encoding='utf-8')
    before = dict(EFFECTS)
    with pytest.raises(ConfigurationError, match=expected) as info:
        load_effect_file(path)
    assert f"{path}: effect 'my_step'" in str(info.value)
    assert EFFECTS == before


def test_the_right_update_loads_and_a_history_only_wrapper_is_refused_in_the_loop(tmp_path):
    body = textwrap.dedent("""
        v = (d - state[0]) / h if state[1] > 0.0 else 0.0
            state[0] = d
            state[1] = 1.0
            return f + fric * math.tanh(v / 2e-4)""").strip()
    path = tmp_path / 'step.py'
    path.write_text(textwrap.dedent(_UPDATE_FILE).replace('{body}', body)
                    .replace('{extra}', 'order=5.0'), encoding='utf-8')
    try:
        (e,) = load_effect_file(path)
        assert e.wrapper.step.state_size == 2
    finally:
        unregister_effect('my_step')
    with pytest.raises(ConfigurationError, match='sensor_lag act on the force history only'):
        preset('wiechert-nonlinear+sensor_lag')
