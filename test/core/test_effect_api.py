"""The effect API: the catalog is built with it, a user's file is loaded and checked by it.

User effects of both kinds (a wrapper: trocar friction, examples/effects; a structural one:
a dashpot parallel to the tissue) go through simulate, fit and diagnose like catalog ones.
"""

import inspect
from pathlib import Path
import re
import textwrap

import cli_run
import numpy as np
import pytest

from tissue_sim_ros.core.identification import effect_api, effects
from tissue_sim_ros.core.identification.effect_api import (
    Effect,
    EffectParameter,
    load_effect_file,
    register_effect,
    Wrapper,
)
from tissue_sim_ros.core.identification.effects import EFFECT_IDS, EFFECTS, ModelSpec
from tissue_sim_ros.core.identification.fitting import fit, initial_guess
from tissue_sim_ros.core.identification.synth import synthesize, true_parameters
from tissue_sim_ros.core.mechanics.elements import Damper, Parallel, parameter_names
from tissue_sim_ros.errors import ConfigurationError


ROOT = Path(__file__).resolve().parents[2]
FRICTION_FILE = ROOT / 'examples' / 'effects' / 'trocar_friction.py'


def _write(tmp_path, body: str, name='my_effects.py') -> Path:
    p = tmp_path / name
    p.write_text(textwrap.dedent(body), encoding='utf-8')
    return p


_HEADER = """
import numpy as np
from tissue_sim_ros.core.identification.effect_api import Effect, EffectParameter, Wrapper
from tissue_sim_ros.core.mechanics.elements import Damper, Parallel, Spring
"""


def _effect_text(eid='my_effect', kind='wrapper', params='EffectParameter("gain", "-", 0.0,'
                 ' 2.0, 0.5)', wrapper='Wrapper(force=lambda f, c: f * (1 + c.values["gain"]))',
                 transform='None', title='"A test effect"'):
    return _HEADER + f"""
EFFECTS = [Effect("{eid}", {title}, "physics text", "signature text", "literature text",
                  "{kind}", parameters=({params},), wrapper={wrapper}, transform={transform})]
"""


# -- the catalog is a user of the API --------------------------------------------------

def test_every_catalog_effect_is_an_api_effect_registered_as_catalog():
    assert len(EFFECT_IDS) == 11
    for eid in EFFECT_IDS:
        e = EFFECTS[eid]
        assert type(e) is effect_api.Effect and e.source == 'catalog'
        if e.kind == 'structural':
            assert callable(e.transform) and e.wrapper is None
        else:
            assert isinstance(e.wrapper, Wrapper) and e.transform is None


def test_the_model_building_code_names_no_effect():
    """ModelSpec.build and BuiltModel.simulate reach every effect through the API only."""
    code = inspect.getsource(effects.ModelSpec.build) + inspect.getsource(
        effects.BuiltModel.simulate) + inspect.getsource(effects.BuiltModel)
    named = [eid for eid in EFFECT_IDS if eid in code]
    assert not named, f'effect ids in the model-building code: {named}'
    assert 'tau_sensor' not in code and "'offset'" not in code and 'damage' not in code


def test_every_parameter_a_catalog_effect_adds_is_declared_by_it():
    generic = re.compile(r'(k|b|kappa)\d+\Z')  # the springs' and dampers' numbered names
    for eid in EFFECT_IDS:
        e = EFFECTS[eid]
        forms = [f for f in e.forms if f != '*'] or ['']
        if eid == 'specimen_stiffness':
            forms = ['A,B,C']
        if eid == 'finite_strain':
            continue  # the laws' moduli are the hyperelastic layer's (presets.py declares them)
        for form in forms:
            spec = ModelSpec('wiechert-linear' if eid != 'residual_stress' else 'maxwell',
                             (f'{eid}:{form}' if form else eid,))
            if not e.applicable(ModelSpec(spec.base)):
                spec = ModelSpec('wiechert-nonlinear', spec.effects)
            base = set(ModelSpec(spec.base).build().parameter_names)
            added = [n for n in spec.build().parameter_names if n not in base]
            undeclared = [n for n in added if e.parameter(n) is None and not generic.match(n)]
            assert not undeclared, (eid, form, undeclared)


def test_a_catalog_id_cannot_be_taken(user_effects):
    e = Effect('sensor_lag', 'mine', 'p', 's', 'l', 'wrapper',
               wrapper=Wrapper(force=lambda f, c: f))
    with pytest.raises(ConfigurationError, match='already defined by catalog'):
        register_effect(e, 'my_file.py')
    assert EFFECTS['sensor_lag'].source == 'catalog'


def test_a_signed_parameter_moves_linearly_a_positive_one_in_log(user_effects):
    """The fit's coordinates follow the declared bounds, for a user's parameters too."""
    from tissue_sim_ros.core.identification.fitting import _Transform
    from tissue_sim_ros.core.mechanics.params import parameter_set
    from tissue_sim_ros.core.mechanics.models import template_parameter

    params = (EffectParameter('shift_N', 'N', -1.0, 1.0, 0.0),
              EffectParameter('gain_x', '-', 0.0, 3.0, 1.0))
    register_effect(Effect('signed_one', 't', 'p', 's', 'l', 'wrapper', parameters=params,
                           wrapper=Wrapper(force=lambda f, c: f * c.values['gain_x'])), 'test')
    ps = parameter_set('t', [template_parameter('shift_N', 0.0, False),
                             template_parameter('gain_x', 1.0, False)])
    tr = _Transform(ps, ['shift_N', 'gain_x'])
    assert tr.log == [False, True]


# -- a user's file, checked on load ----------------------------------------------------

def test_the_example_file_loads_and_its_effect_is_registered(user_effects):
    (e,) = load_effect_file(FRICTION_FILE)
    assert e.id == 'trocar_friction' and EFFECTS['trocar_friction'] is e
    assert e.source == str(FRICTION_FILE)
    assert load_effect_file(FRICTION_FILE) == [e]  # the same file twice: no error, no copy


@pytest.mark.parametrize('body, expected', [
    (_effect_text(title='""'), 'title is missing'),
    (_effect_text(params='EffectParameter("gain", "-", 2.0, 1.0, 1.5)'),
     r'bounds \[2.0, 1.0\] must be finite numbers with lower < upper'),
    (_effect_text(params='EffectParameter("gain", "-", 0.0, 1.0, 3.0)'),
     r'start 3.0 is not a number within its bounds \[0.0, 1.0\]'),
    (_effect_text(wrapper='Wrapper(force=lambda f, c: f * np.nan)'),
     'wrapper.force returned NaN or inf'),
    (_effect_text(wrapper='Wrapper(force=lambda f, c: f[:10])'),
     r'wrapper.force returned shape \(10,\), expected \(301,\)'),
    (_effect_text(wrapper='Wrapper(force=lambda f, c: f * c.values["gian"])'),
     "wrapper.force failed on a test ramp: KeyError: 'gian'"),
    (_effect_text(wrapper='None'), 'a wrapper effect needs wrapper=Wrapper'),
    (_effect_text(kind='structural', wrapper='None',
                  transform='lambda e, form: Parallel(e, Damper("bextra"))'),
     r"uses \['bextra'\], which it does not declare"),
    (_effect_text(kind='structural', wrapper='None', transform='lambda e, form: 42'),
     'transform failed on wiechert-linear'),
    (_effect_text(eid='Bad-Id'), 'the id must be lower case'),
    (_effect_text(params='EffectParameter("tau_sensor", "s", 0.0, 1.0, 0.1)'),
     "parameter 'tau_sensor' is already declared by effect 'sensor_lag'"),
    (_effect_text(eid='sensor_lag'), "effect 'sensor_lag' is already defined by catalog"),
    (_HEADER + 'x = 1\n', 'defines no EFFECTS'),
])
def test_a_malformed_effect_file_gets_one_clear_error(tmp_path, user_effects, body, expected):
    path = _write(tmp_path, body)
    before = dict(EFFECTS)
    with pytest.raises(ConfigurationError, match=expected) as info:
        load_effect_file(path)
    assert str(path) in str(info.value)
    assert EFFECTS == before  # nothing half-registered


def test_an_error_in_the_file_itself_names_its_line(tmp_path):
    path = _write(tmp_path, _HEADER + '\n\nraise RuntimeError("my bug")\n')
    with pytest.raises(ConfigurationError, match=r'line 7: importing the effect file failed: '
                                                 'RuntimeError: my bug'):
        load_effect_file(path)
    with pytest.raises(ConfigurationError, match='effect file not found'):
        load_effect_file(tmp_path / 'missing.py')


# -- user effects through the tools ---------------------------------------------------

def _dashpot_effect() -> Effect:
    """Return a structural user effect: a dashpot parallel to the whole tissue."""
    return Effect(
        'parallel_dashpot', 'A dashpot parallel to the tissue', 'p', 's', 'l', 'structural',
        parameters=(EffectParameter('bpar', 'N*s/m', 0.0, 1e4, 5.0),),
        transform=lambda e, form: Parallel(*(e.children if isinstance(e, Parallel) else (e,)),
                                           Damper('bpar')))


def test_a_structural_user_effect_runs_in_the_compiled_stepper_and_is_fitted(user_effects):
    register_effect(_dashpot_effect(), 'test')
    spec = ModelSpec('wiechert-linear', ('parallel_dashpot',))
    assert 'bpar' in parameter_names(spec.build().model.element)
    truth = true_parameters(spec)
    truth = truth.with_values(dict(truth.values(), bpar=40.0))
    data, _ = synthesize(spec, noise_N=0.002, seed=4, params=truth)
    # the dashpot's force is b v: the difference to the model without it while pressing
    # (retracting, the unilateral contact cuts the pull: the force is 0 either way)
    without = ModelSpec('wiechert-linear').build()
    plain = without.simulate(without_params(truth, without), data, 1e-3)
    with_ = spec.build().simulate(truth, data, 1e-3)
    for ex, a, b in zip(data, plain, with_):
        v = np.gradient(ex.depth_m, ex.time_s)
        inside = (ex.depth_m > 1e-4) & (v > 0) & (np.abs(np.diff(v, prepend=v[0])) < 1e-6)
        assert inside.sum() >= 10
        assert np.allclose((b - a)[inside], 40.0 * v[inside], rtol=0.02, atol=1e-4)
    res = fit(spec, data, starts=2)
    assert res.params['bpar'].value == pytest.approx(40.0, rel=0.1)
    assert initial_guess(spec.build(), data)['bpar'] == 5.0  # its declared start


def without_params(truth, built):
    """Return the truth without the parameters ``built`` does not have."""
    from tissue_sim_ros.core.identification.effects import parameters_for

    return parameters_for(built, truth.values(), 'truth')


def test_a_wrapper_user_effect_is_fitted_to_its_true_value(user_effects):
    load_effect_file(FRICTION_FILE)
    spec = ModelSpec('wiechert-linear', ('trocar_friction',))
    truth = true_parameters(spec)
    truth = truth.with_values(dict(truth.values(), friction_N=0.03))
    data, _ = synthesize(spec, noise_N=0.003, seed=2, params=truth)
    res = fit(spec, data, starts=2)
    assert res.params['friction_N'].value == pytest.approx(0.03, rel=0.1)
    assert res.rmse_N < 1.3 * 0.003


@pytest.mark.parametrize('seed, friction_N, protocol', [(3, 0.03, 'seed'), (5, 0.015, 'ramps')])
def test_a_hidden_user_effect_is_named_first_by_the_diagnosis(user_effects, seed, friction_N,
                                                              protocol):
    from tissue_sim_ros.core.identification import grid
    from tissue_sim_ros.core.identification.diagnosis import diagnose

    load_effect_file(FRICTION_FILE)
    spec = ModelSpec('wiechert-linear', ('trocar_friction',))
    truth = true_parameters(spec)
    truth = truth.with_values(dict(truth.values(), friction_N=friction_N))
    data, _ = synthesize(spec, noise_N=0.004, seed=seed, params=truth,
                         protocols=grid.PROTOCOLS[protocol]())
    d = diagnose(ModelSpec('wiechert-linear'), data, starts=2, workers=2)
    assert d.recommended == 'trocar_friction', [(c['effect'], c.get('delta_bic'))
                                                for c in d.candidates]
    best = next(c for c in d.candidates if c['effect'] == 'trocar_friction')
    assert best['params']['friction_N'] == pytest.approx(friction_N, rel=0.15)
    assert 'Friction of the tool shaft' in d.explanation


def test_a_node_configuration_with_a_user_effect_round_trips_and_builds_its_loop(user_effects):
    """What a replay does with a bag of a node that ran a structural user effect."""
    from tissue_sim_ros.core.identification.effects import loop_model, loop_parameters
    from tissue_sim_ros.core.io.node_config import NodeConfig
    from tissue_sim_ros.core.mechanics.presets import parameter_set_named, preset

    register_effect(_dashpot_effect(), 'test')
    name = 'wiechert-nonlinear+parallel_dashpot'
    model = preset(name)  # the presets know specs once the effect layer is loaded
    assert model == loop_model(name) and 'bpar' in model.parameter_names
    params = loop_parameters(model, parameter_set_named('takacs-nonlinear'))
    assert params['bpar'].value == 5.0  # its declared start
    cfg = NodeConfig(model=name, params=params, step_s=1e-3, effects_modules='my_effects.py')
    back = NodeConfig.from_custom_data(cfg.custom_data())
    assert back.effects_modules == 'my_effects.py' and back.model == name
    loop = back.build_loop()
    assert loop is not None
    with pytest.raises(ConfigurationError, match='act on the force history only'):
        loop_model('wiechert-nonlinear+sensor_lag')
    with pytest.raises(Exception, match='--effects FILE.py'):
        preset('wiechert-nonlinear+not_loaded_effect')


def test_simulate_synth_and_fit_commands_take_a_user_effect(tmp_path):
    """The command line: --effects FILE before --add / --hidden-effect, --set values."""
    import json
    import sys

    def run(*args):
        r = cli_run.run([sys.executable, '-m', 'tissue_sim_ros.cli', *args], cwd=tmp_path,
                        capture_output=True, text=True, timeout=300)
        assert r.returncode == 0, r.stdout + r.stderr
        return r.stdout

    t = np.linspace(0.0, 2.0, 201)
    depth = np.interp(t, [0.0, 1.0, 2.0], [0.0, 2e-3, 0.0])
    np.savetxt(tmp_path / 'traj.csv', np.column_stack([t, depth]), delimiter=',',
               header='time_s,depth_m', comments='')
    out = run('simulate', '--model', 'wiechert-linear', '--input', 'traj.csv', '--out', 'a.csv',
              '--effects', str(FRICTION_FILE), '--add', 'trocar_friction',
              '--set', 'friction_N=0.05')
    assert 'friction_N=0.05' in out
    run('simulate', '--model', 'wiechert-linear', '--input', 'traj.csv', '--out', 'b.csv')
    a = np.genfromtxt(tmp_path / 'a.csv', delimiter=',', names=True)
    b = np.genfromtxt(tmp_path / 'b.csv', delimiter=',', names=True)
    # the friction against the motion: +0.05 N pressing in, -0.05 N retracting (tanh ~ 1)
    assert a['force_N'][50] - b['force_N'][50] == pytest.approx(0.05, rel=1e-6)
    assert a['force_N'][150] - b['force_N'][150] == pytest.approx(-0.05, rel=1e-6)
    run('synth', '--effects', str(FRICTION_FILE), '--hidden-effect', 'trocar_friction',
        '--set', 'friction_N=0.02', '--out', 'd.csv', '--quiet')
    run('fit', 'd.csv', '--effects', str(FRICTION_FILE), '--add', 'trocar_friction',
        '--starts', '2', '--json', 'fit.json', '--quiet')

    fitted = json.loads((tmp_path / 'fit.json').read_text())['params']['friction_N']
    assert fitted['value'] == pytest.approx(0.02, rel=0.15) and fitted['unit'] == 'N'
    bad = cli_run.run([sys.executable, '-m', 'tissue_sim_ros.cli', 'simulate', '--input',
                       'traj.csv', '--out', 'c.csv', '--effects', 'missing.py'],
                      cwd=tmp_path, capture_output=True, text=True, timeout=60)
    assert bad.returncode == 2 and 'missing.py: effect file not found' in bad.stderr
    assert 'Traceback' not in bad.stderr


def test_the_sensor_bias_is_added_after_the_specimen_factor():
    """Force hooks run in their order: a specimen factor scales the tissue, not the bias."""
    spec = ModelSpec('wiechert-linear', ('specimen_stiffness:S1,S2', 'force_bias'))
    truth = true_parameters(spec)
    truth = truth.with_values(dict(truth.values(), sscale2=2.0, bias=0.03))
    data, _ = synthesize(spec, noise_N=0.0, seed=1, params=truth, specimens=['S1', 'S2'] * 2)
    for ex in data:
        free = ex.depth_m <= 0  # out of contact: the tissue's force is 0, the bias remains
        assert free.sum() > 5
        np.testing.assert_allclose(ex.force_N[free], 0.03, rtol=1e-12)


def test_the_effects_command_lists_and_checks_a_file(tmp_path):
    import sys

    def run(*args):
        return cli_run.run([sys.executable, '-m', 'tissue_sim_ros.cli', 'effects', *args],
                           cwd=tmp_path, capture_output=True, text=True, timeout=120)

    r = run()
    assert r.returncode == 0 and r.stdout.count('(structural, catalog)') == 6
    assert r.stdout.count('(wrapper, catalog)') == 5
    r = run('--user', '--effects', str(FRICTION_FILE))
    assert r.returncode == 0, r.stderr
    assert r.stdout.startswith(f'trocar_friction (wrapper, {FRICTION_FILE})')
    assert 'friction_N [N] in [0, 5], start from the data' in r.stdout
    bad = tmp_path / 'bad.py'
    bad.write_text(_effect_text(params='EffectParameter("gain", "-", 0.0, 1.0, 3.0)'))
    r = run('--effects', str(bad))
    assert r.returncode == 2 and 'start 3.0 is not a number within its bounds' in r.stderr


@pytest.mark.parametrize('seed, bpar', [(1, 40.0), (2, 20.0)])
def test_a_hidden_structural_user_effect_is_named_first(user_effects, seed, bpar):
    """A dashpot parallel to the tissue: named ahead of the Maxwell branch that mimics it."""
    from tissue_sim_ros.core.identification.diagnosis import diagnose

    register_effect(_dashpot_effect(), 'test')
    spec = ModelSpec('wiechert-linear', ('parallel_dashpot',))
    truth = true_parameters(spec)
    truth = truth.with_values(dict(truth.values(), bpar=bpar))
    data, _ = synthesize(spec, noise_N=0.004, seed=seed, params=truth)
    d = diagnose(ModelSpec('wiechert-linear'), data, starts=2, workers=2)
    assert d.recommended == 'parallel_dashpot', [(c['effect'], c['delta_bic'])
                                                 for c in d.candidates]
    best = next(c for c in d.candidates if c['effect'] == 'parallel_dashpot')
    assert best['params']['bpar'] == pytest.approx(bpar, rel=0.1)


def test_the_forms_a_diagnosis_tries_come_from_the_effect():
    """Default form first, every form without one, the data's own forms where it says so."""
    from tissue_sim_ros.core.identification.diagnosis import applicable_effects

    w = Wrapper(force=lambda f, c: f)
    plain = Effect('e_plain', 't', 'p', 's', 'l', 'wrapper', wrapper=w)
    forms = Effect('e_forms', 't', 'p', 's', 'l', 'wrapper', wrapper=w, forms=('a', 'b'))
    default = Effect('e_default', 't', 'p', 's', 'l', 'wrapper', wrapper=w, forms=('a', 'b'),
                     default_form='b')
    data_made = Effect('e_data', 't', 'p', 's', 'l', 'wrapper', wrapper=w, forms=('*',),
                       candidate_forms=lambda spec, exps, workers: [f'e_data:{len(exps)}'])
    spec = ModelSpec('wiechert-linear')
    assert plain.candidates(spec, []) == ['e_plain']
    assert forms.candidates(spec, []) == ['e_forms:a', 'e_forms:b']
    assert default.candidates(spec, []) == ['e_default', 'e_default:a']
    assert data_made.candidates(spec, [1, 2, 3]) == ['e_data:3']
    data, _ = synthesize(spec, seed=1, specimens=['A', 'B', 'A', 'B'])
    # the catalog's data-made forms reach the diagnosis through the same method
    assert 'specimen_stiffness:A,B' in applicable_effects(spec, data)
    assert not [e for e in applicable_effects(spec, data[:1]) if 'specimen' in e]
