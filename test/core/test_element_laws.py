"""User element laws: compiled into the stepper, checked on load, through fit and diagnose.

The reference is the law itself: with the tool glued to the surface (bonded contact) the
surface follows the tool, so a law in parallel adds exactly ``law(depth, rate)`` to the
model's force at every sample, the rate being that of the last integration step.
"""

from pathlib import Path
import sys
import textwrap

import cli_run
import numpy as np
import pytest

from tissue_sim_ros.core.identification.effect_api import (
    Effect,
    EffectParameter,
    ElementLaw,
    load_effect_file,
    register_effect,
    unregister_effect,
)
from tissue_sim_ros.core.identification.effects import EFFECTS, ModelSpec, parameters_for
from tissue_sim_ros.core.mechanics import kernels
from tissue_sim_ros.core.mechanics.element_laws import LAWS
from tissue_sim_ros.core.mechanics.models import compile_model
from tissue_sim_ros.core.mechanics.presets import parameter_set_named, preset
from tissue_sim_ros.core.mechanics.simulate import simulate, Stepper
from tissue_sim_ros.errors import ConfigurationError

ROOT = Path(__file__).resolve().parents[2]
FILM_FILE = ROOT / 'examples' / 'effects' / 'surface_viscosity.py'


def _cubic(x, v, k3_law):
    return k3_law * x * x * x if x > 0.0 else 0.0


def _cubic_effect(**law) -> Effect:
    return Effect('cubic_law', 'A cubic spring', 'p', 's', 'l', 'element_law',
                  parameters=(EffectParameter('k3_law', 'N/m^3', 0.0, 1e12, 1e6),),
                  law=ElementLaw(_cubic, **law))


def _film(x, v, eta_film, n_film):
    q = (abs(v) / 1e-3) ** n_film
    return eta_film * q if v >= 0.0 else -eta_film * q


def _params(spec: ModelSpec, **values):
    built = spec.build()
    base = parameter_set_named('takacs-nonlinear').values()
    return built.model, parameters_for(built, {**base, **values})


def _ramp():
    t = np.linspace(0.0, 1.2, 241)
    depth = np.interp(t, [0.0, 0.4, 0.6, 1.2], [0.0, 4e-3, 4e-3, 1e-3])
    return t, depth


def test_two_laws_add_exactly_their_forces_to_the_model(user_effects):
    """Bonded contact: F(with laws) - F(without) = cubic(x) + film(v), both slots right."""
    register_effect(_cubic_effect(), 'test')
    load_effect_file(FILM_FILE)
    spec = ModelSpec('wiechert-nonlinear', ('cubic_law', 'surface_viscosity'))
    model, params = _params(spec, k3_law=2e6, eta_film=0.03, n_film=0.4)
    compiled = compile_model(model, params, contact='bonded')
    assert compiled.law_ids == ('cubic_law', 'surface_viscosity')
    assert compiled.kernels is not kernels
    t, depth = _ramp()
    h = 1e-3
    with_laws = simulate(compiled, None, t, depth, h).force_N
    base = compile_model(preset('wiechert-nonlinear'), parameter_set_named('takacs-nonlinear'),
                         contact='bonded')
    plain = simulate(base, None, t, depth, h).force_N
    rate = np.concatenate([[0.0], np.diff(depth) / np.diff(t)])  # one slope per interval
    expected = np.array([_cubic(x, 0, 2e6) + _film(x, v, 0.03, 0.4)
                         for x, v in zip(depth, rate)])
    np.testing.assert_allclose(with_laws - plain, expected, rtol=1e-9, atol=1e-12)
    assert np.max(np.abs(expected)) > 0.05
    # the Stepper (the node's API) runs the same family, step for step
    st = Stepper(compiled, step_s=h)
    fine_t = np.arange(0.0, 1.2 + h / 2, h)
    fine = np.interp(fine_t, t, depth)
    stepped = st.run_forces(fine[1:])
    np.testing.assert_allclose(stepped, simulate(compiled, None, fine_t, fine, h).force_N[1:],
                               rtol=1e-12, atol=1e-12)


def test_a_catalog_model_steps_in_the_catalog_kernels():
    compiled = compile_model(preset('wiechert-nonlinear'), parameter_set_named('takacs-nonlinear'))
    assert compiled.law_ids == () and compiled.kernels is kernels


def test_an_unloaded_law_is_refused_with_what_to_do(user_effects):
    register_effect(_cubic_effect(), 'test')
    model, params = _params(ModelSpec('wiechert-nonlinear', ('cubic_law',)), k3_law=1e6)
    LAWS.pop('cubic_law')
    with pytest.raises(ConfigurationError, match="element law 'cubic_law' is not registered:"
                                                 ' load the effect file'):
        compile_model(model, params)


def _law_file(tmp_path, body: str, stiffness: str = 'None', header: str = '') -> Path:
    p = tmp_path / 'law.py'
    p.write_text(textwrap.dedent(f"""
        import fractions
        from tissue_sim_ros.core.identification.effect_api import (
            Effect, EffectParameter, ElementLaw)
        {header}


        def force(x, v, c_law):
            {body}


        def slope(x, v, c_law):
            return 3.0 * c_law * x * x


        EFFECTS = [Effect('my_law', 'A test law', 'physics', 'signature', 'literature',
                          'element_law',
                          parameters=(EffectParameter('c_law', 'N/m^3', 0.0, 1e9, 1e6),),
                          law=ElementLaw(force, stiffness={stiffness}))]
        """), encoding='utf-8')
    return p


@pytest.mark.parametrize('body, stiffness, expected', [
    ('return c_law / x', 'None', r'returns inf at x = 0 m, v = -0.1 m/s \(c_law=1e\+06\)'),
    ('return -c_law * x', 'None', 'decreases with depth between x = 0 and 0.0005 m'),
    ('return c_law * x - 1e3 * v', 'None', 'decreases with the rate'),
    ('return float(fractions.Fraction(1, 3)) * c_law * x', 'None',
     "does not compile with numba \\(nopython\\): TypingError: .*'fractions'"),
    ('return c_law * x ** 3', 'slope', None),
    ('return c_law * x ** 3', 'lambda x, v, c: 2.0 * c * x * x',
     r'stiffness .* N/m at x = .* m differs from finite differences of force'),
])
def test_a_malformed_law_gets_one_clear_error(tmp_path, user_effects, body, stiffness,
                                              expected):
    path = _law_file(tmp_path, body, stiffness)
    before = dict(EFFECTS)
    if expected is None:  # the well-formed law with a right stiffness loads
        (e,) = load_effect_file(path)
        assert e.kind == 'element_law' and 'my_law' in LAWS
        return
    with pytest.raises(ConfigurationError, match=expected) as info:
        load_effect_file(path)
    assert f"{path}: element law 'my_law'" in str(info.value)
    assert EFFECTS == before and 'my_law' not in LAWS  # nothing half-registered


def test_an_edited_law_is_compiled_again_not_served_from_the_cache(tmp_path, user_effects):
    """Numba's disk cache holds families by a hash of the law's file: an edit is seen.

    The edit is to a module constant the law reads (numba freezes it at compile time), not
    to the law's own code.
    """
    t, depth = _ramp()
    forces = []
    for gain in (1.0, 3.0):
        path = _law_file(tmp_path, 'return GAIN * c_law * x * x * x', header=f'GAIN = {gain}')
        load_effect_file(path)
        model, params = _params(ModelSpec('wiechert-nonlinear', ('my_law',)), c_law=1e6)
        forces.append(simulate(compile_model(model, params, contact='bonded'), None, t,
                               depth).force_N)
        unregister_effect('my_law')
    law_force = 1e6 * depth ** 3
    np.testing.assert_allclose(forces[1] - forces[0], 2.0 * law_force, rtol=1e-9, atol=1e-12)


def test_a_hidden_element_law_is_fitted_and_named_first_by_the_diagnosis(user_effects):
    from tissue_sim_ros.core.identification.diagnosis import diagnose
    from tissue_sim_ros.core.identification.fitting import fit
    from tissue_sim_ros.core.identification.synth import synthesize, true_parameters

    load_effect_file(FILM_FILE)
    spec = ModelSpec('wiechert-linear', ('surface_viscosity',))
    truth = true_parameters(spec)
    truth = truth.with_values(dict(truth.values(), eta_film=0.02, n_film=0.4))
    data, _ = synthesize(spec, noise_N=0.004, seed=1, params=truth)
    res = fit(spec, data, starts=2)
    assert res.params['n_film'].value == pytest.approx(0.4, rel=0.05)
    d = diagnose(ModelSpec('wiechert-linear'), data, starts=2, workers=2)
    assert d.recommended == 'surface_viscosity', [(c['effect'], c.get('delta_bic'))
                                                  for c in d.candidates]
    best = next(c for c in d.candidates if c['effect'] == 'surface_viscosity')
    assert best['params']['eta_film'] == pytest.approx(0.02, rel=0.1)
    assert 'Shear-thinning surface film' in d.explanation
    # the figures docs/effects.md quotes
    guide = (ROOT / 'docs' / 'effects.md').read_text(encoding='utf-8')
    rival = next(c for c in d.candidates if c['effect'] == 'rate_dependent_damping')
    quoted = (f"n = {res.params['n_film'].value:.3f}", f"dBIC \u2212{-round(best['delta_bic']):,}",
              f"\u2212{-round(rival['delta_bic']):,}", f"eta {best['params']['eta_film']:.4f} N")
    print('the figures docs/effects.md quotes:', quoted)
    for text in quoted:
        assert text.replace(',', ' ') in guide, text  # thousands apart by a space


@pytest.mark.parametrize('path, effect, sets, added_N', [
    # pressing at 2 mm/s: the film adds 0.04 (2)^0.5 N (the surface follows the tool)
    (FILM_FILE, 'surface_viscosity', ('eta_film=0.04', 'n_film=0.5'), 0.04 * 2 ** 0.5),
    # a structural user effect, a 40 N s/m dashpot parallel to the tissue: 0.08 N
    (ROOT / 'test' / 'data' / 'effects' / 'dashpot.py', 'node_dashpot', ('bnode=40',), 0.08),
], ids=['element_law', 'structural'])
def test_the_simulate_command_adds_a_user_effect(tmp_path, path, effect, sets, added_N):
    def run(*args):
        r = cli_run.run([sys.executable, '-m', 'tissue_sim_ros.cli', *args], cwd=tmp_path,
                        capture_output=True, text=True, timeout=300)
        assert r.returncode == 0, r.stdout + r.stderr
        return r.stdout

    t = np.linspace(0.0, 2.0, 201)
    depth = np.interp(t, [0.0, 1.0, 2.0], [0.0, 2e-3, 0.0])
    np.savetxt(tmp_path / 'traj.csv', np.column_stack([t, depth]), delimiter=',',
               header='time_s,depth_m', comments='')
    run('simulate', '--model', 'wiechert-linear', '--input', 'traj.csv', '--out', 'a.csv',
        '--effects', str(path), '--add', effect, *(x for v in sets for x in ('--set', v)))
    run('simulate', '--model', 'wiechert-linear', '--input', 'traj.csv', '--out', 'b.csv')
    a = np.genfromtxt(tmp_path / 'a.csv', delimiter=',', names=True)
    b = np.genfromtxt(tmp_path / 'b.csv', delimiter=',', names=True)
    assert a['force_N'][50] - b['force_N'][50] == pytest.approx(added_N, rel=1e-6)


def test_an_element_law_acts_in_every_cell_of_the_distributed_contact(user_effects):
    """Pressing, each cell's surface follows its depth: the law adds sum(area * law(w u))."""
    from tissue_sim_ros.core.mechanics import trajectories
    from tissue_sim_ros.core.mechanics.distributed import DistributedModel, LineIndenter
    from tissue_sim_ros.core.mechanics.models import template_parameter
    from tissue_sim_ros.core.mechanics.params import parameter_set

    register_effect(_cubic_effect(), 'test')
    spec = ModelSpec('wiechert-linear', ('cubic_law',))
    per_m2 = {'k0': 5075.0, 'k1': 1095.0, 'k2': 255.0, 'b1': 1.27e7, 'b2': 9.8e4}
    indenter = LineIndenter(radius_m=5e-3, width_m=20e-3, cell_m=0.5e-3)
    t, depth = trajectories.ramp(10e-3, 6e-3).sample(1000.0)
    forces = []
    for values, model in ((per_m2, preset('wiechert-linear')),
                          ({**per_m2, 'k3_law': 1e9}, spec.build().model)):
        params = parameter_set('per-m2', [template_parameter(n, v, True)
                                          for n, v in values.items()], per_area=True)
        forces.append(DistributedModel(model, params, indenter).simulate(t, depth))
    w, a = indenter.cells()
    law = np.array([np.sum(a * 1e9 * np.maximum(w * u, 0.0) ** 3) for u in depth])
    np.testing.assert_allclose(forces[1] - forces[0], law, rtol=1e-9, atol=1e-12)
    assert law.max() > 1e-3
