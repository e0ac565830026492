"""Done-when: every preset reproduces a tight-tolerance solve_ivp integration of its ODEs
to <= 1 % for ramp, step-hold and sinusoidal inputs (1 ms model step)."""

import numpy as np
import pytest

from tissue_sim_ros.core import compile_model, default_parameters, parameter_set_named, preset, simulate
from tissue_sim_ros.core import protocols as P
from tissue_sim_ros.core.reference import reference_maxwell_kelvin, reference_parallel

PRESETS = ["kelvin-voigt", "maxwell", "sls", "maxwell-kelvin", "wiechert-linear", "wiechert-nonlinear",
           "generalized-maxwell", "generalized-maxwell-5"]

PROTOCOLS = {
    "ramp": lambda: P.ramp(5e-3, 4e-3),
    "step-hold": lambda: P.step_hold(3e-3, 5.0, rise_s=2e-3),
    "sine": lambda: P.sine(2e-3, 1e-3, 1.5, 3.0),
}


def _params(name):
    model = preset(name)
    if name == "wiechert-nonlinear":
        return parameter_set_named("takacs-nonlinear")
    if name == "wiechert-linear":
        return parameter_set_named("takacs-linear")
    return default_parameters(model)


@pytest.mark.parametrize("proto_name", list(PROTOCOLS))
@pytest.mark.parametrize("name", PRESETS)
def test_preset_matches_reference(name, proto_name):
    model = preset(name)
    params = _params(name)
    proto = PROTOCOLS[proto_name]()
    # bonded contact: compares the ODEs themselves, also where a relaxing model would pull
    compiled = compile_model(model, params, contact="bonded")
    t, depth = proto.sample(1000.0)
    res = simulate(compiled, None, t, depth)
    t_check = t[1::25]
    if name == "maxwell-kelvin":
        ref = reference_maxwell_kelvin(params, proto, t_check)
    else:
        ref = reference_parallel(compiled, proto, t_check)
    sim = res.force_N[1::25]
    scale = np.max(np.abs(ref))
    assert scale > 0
    err = np.max(np.abs(sim - ref)) / scale
    assert err <= 1e-2, f"{name}/{proto_name}: max deviation {err:.2e} of peak"
    if model.is_linear and proto_name != "sine":
        assert err <= 1e-6  # exact for piecewise-linear input (only the reference's tolerance left)


def test_nonlinear_stepper_error_is_stated():
    """Stated accuracy of the nonlinear Wiechert stepper at h = 1 ms: < 1e-5 of peak force."""
    compiled = compile_model(preset("wiechert-nonlinear"), parameter_set_named("takacs-nonlinear"))
    for proto in (P.step_hold(4e-3, 60.0), P.ramp(100 * P.MM_PER_MIN), P.palpation()):
        t, depth = proto.sample(1000.0)
        res = simulate(compiled, None, t, depth)
        sel = slice(1, None, 50)
        ref = reference_parallel(compiled, proto, t[sel])
        err = np.max(np.abs(res.force_N[sel] - ref)) / ref.max()
        assert err < 1e-5, f"{proto.name}: {err:.2e}"
