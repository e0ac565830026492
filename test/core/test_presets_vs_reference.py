"""Every preset against a tight-tolerance solve_ivp integration of its ODEs.

Done-when: every preset reproduces a tight-tolerance solve_ivp integration of its ODEs
to <= 1 % for ramp, step-hold and sinusoidal inputs (1 ms model step).
"""

import numpy as np
import pytest

from tissue_sim_ros.core import (
    compile_model,
    default_parameters,
    parameter_set_named,
    preset,
    simulate,
)
from tissue_sim_ros.core.mechanics import trajectories as P
from tissue_sim_ros.core.mechanics.reference import reference_maxwell_kelvin, reference_parallel


PRESETS = [
    'kelvin-voigt',
    'maxwell',
    'sls',
    'maxwell-kelvin',
    'wiechert-linear',
    'wiechert-nonlinear',
    'generalized-maxwell',
    'generalized-maxwell-5',
]

PROTOCOLS = {
    'ramp': lambda: P.ramp(5e-3, 4e-3),
    'step-hold': lambda: P.step_hold(3e-3, 5.0, rise_s=2e-3),
    'sine': lambda: P.sine(2e-3, 1e-3, 1.5, 3.0),
}


def _params(name):
    model = preset(name)
    if name == 'wiechert-nonlinear':
        return parameter_set_named('takacs-nonlinear')
    if name == 'wiechert-linear':
        return parameter_set_named('takacs-linear')
    return default_parameters(model)


@pytest.mark.parametrize('proto_name', list(PROTOCOLS))
@pytest.mark.parametrize('name', PRESETS)
def test_preset_matches_reference(name, proto_name):
    model = preset(name)
    params = _params(name)
    proto = PROTOCOLS[proto_name]()
    # bonded contact: compares the ODEs themselves, also where a relaxing model would pull
    compiled = compile_model(model, params, contact='bonded')
    t, depth = proto.sample(1000.0)
    res = simulate(compiled, None, t, depth)
    t_check = t[1::25]
    if name == 'maxwell-kelvin':
        ref = reference_maxwell_kelvin(params, proto, t_check)
    else:
        ref = reference_parallel(compiled, proto, t_check)
    sim = res.force_N[1::25]
    scale = np.max(np.abs(ref))
    assert scale > 0
    err = np.max(np.abs(sim - ref)) / scale
    assert err <= 1e-2, f'{name}/{proto_name}: max deviation {err:.2e} of peak'
    if model.is_linear and proto_name != 'sine':
        assert (
            err <= 1e-6
        )  # exact for piecewise-linear input (only the reference's tolerance left)


def test_nonlinear_stepper_error_is_stated():
    """Stated accuracy of the nonlinear Wiechert stepper at h = 1 ms: < 1e-5 of peak force."""
    compiled = compile_model(preset('wiechert-nonlinear'), parameter_set_named('takacs-nonlinear'))
    for proto in (P.step_hold(4e-3, 60.0), P.ramp(100 * P.MM_PER_MIN), P.palpation()):
        t, depth = proto.sample(1000.0)
        res = simulate(compiled, None, t, depth)
        sel = slice(1, None, 50)
        ref = reference_parallel(compiled, proto, t[sel])
        err = np.max(np.abs(res.force_N[sel] - ref)) / ref.max()
        assert err < 1e-5, f'{proto.name}: {err:.2e}'


@pytest.mark.parametrize('n_rate', [0.5, 1.0, 1.6])
def test_onset_spring_and_power_law_dashpots_match_reference(n_rate):
    """The effect elements: gated quadratic stiffening and power-law dashpots, vs solve_ivp."""
    from tissue_sim_ros.core.mechanics.elements import (
        Damper,
        OnsetSpring,
        Parallel,
        Series,
        Spring,
    )
    from tissue_sim_ros.core.mechanics.models import Model, template_parameter
    from tissue_sim_ros.core.mechanics.params import parameter_set

    model = Model(
        'test',
        Parallel(
            Spring('k0', 'kappa0'),
            OnsetSpring('klat', 'xlat'),
            Series(Spring('k1', 'kappa1'), Damper('b1', 'nrate')),
            Series(Spring('k2'), Damper('b2', 'nrate')),
        ),
    )
    vals = {
        'k0': 2.0,
        'kappa0': 900.0,
        'klat': 4e4,
        'xlat': 2.5e-3,
        'k1': 5.0,
        'kappa1': 600.0,
        'b1': 300.0,
        'nrate': n_rate,
        'k2': 20.0,
        'b2': 40.0,
    }
    params = parameter_set('t', [template_parameter(k, v, False) for k, v in vals.items()])
    compiled = compile_model(model, params)
    for proto in (
        P.ramp(5e-3, 4e-3),
        P.step_hold(3.5e-3, 3.0, rise_s=0.05),
        P.palpation(hold_s=0.5),
    ):
        t, depth = proto.sample(1000.0)
        res = simulate(compiled, None, t, depth)
        sel = slice(1, None, 20)
        # LSODA: Radau took 31 s on the palpation at n = 1.6 (reference.reference_parallel)
        ref = reference_parallel(compiled, proto, t[sel], rtol=1e-7, method='LSODA')
        err = np.max(np.abs(res.force_N[sel] - ref)) / ref.max()
        assert err < 1e-3, f'{proto.name}, n = {n_rate}: {err:.2e}'
    # the onset element adds nothing below its onset
    low = simulate(compiled, None, [0.0, 1.0], [0.0, 2e-3]).force_N[-1]
    no_lat = compile_model(model, params.with_values({'klat': 0.0}))
    assert low == pytest.approx(
        simulate(no_lat, None, [0.0, 1.0], [0.0, 2e-3]).force_N[-1], rel=1e-12
    )


@pytest.mark.parametrize('n_rate', [0.8, 1.0 + 1e-9, 1.6])
def test_a_power_law_branch_of_negligible_size_relaxes_at_its_own_rate(n_rate):
    """A branch with k and b ~ 1e-12 (where fits wander) relaxes at k / b, as any branch.

    The damper law's regularisation was a force floor of 1e-12 N alone: such a branch's
    damper then moved at ~1 m/s, its spring collapsed in one step, and every step cost the
    sub-step cap (one candidate fit took 60x longer); the floor is now capped relative to
    the branch. The reference is the same branch at 1e12 times the size (the law is
    homogeneous in k and b), which no floor touches.
    """
    from tissue_sim_ros.core.mechanics.kernels import branch_advance

    d0, h = 1e-3, 0.016
    tiny = branch_advance(d0, 1.0, 0.0, h, 5e-12, 0.0, 1.25e-12, n_rate)[0]
    sized = branch_advance(d0, 1.0, 0.0, h, 5.0, 0.0, 1.25, n_rate)[0]
    assert tiny == pytest.approx(sized, rel=1e-9)
    assert 0.5 * d0 < tiny < d0  # relaxing, not collapsed: tau = b / k = 0.25 s >> h
