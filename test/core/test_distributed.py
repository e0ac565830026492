"""Distributed (nonuniform) contact, Eq. 10.19-10.20."""

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from tissue_sim_ros.core import parameter_set_named, ParameterError, preset, simulate
from tissue_sim_ros.core.mechanics import trajectories as P
from tissue_sim_ros.core.mechanics.distributed import DistributedModel, LineIndenter
from tissue_sim_ros.core.mechanics.models import template_parameter
from tissue_sim_ros.core.mechanics.params import parameter_set


SPEC = parameter_set_named('takacs-specific')
WN = preset('wiechert-nonlinear')


def _per_area(values):
    return parameter_set(
        'lin-per-m2', [template_parameter(n, v, True) for n, v in values.items()], per_area=True
    )


def test_linear_model_sums_to_point_force_times_weighted_area():
    """Linear: F = f(u) * sum(area_c * w_c).

    Sum(w dA) = width * 2 rho / 3 for the quadratic profile.
    """
    vals = {'k0': 5075.0, 'k1': 1095.0, 'k2': 255.0, 'b1': 1.27e7, 'b2': 9.8e4}
    params = _per_area(vals)
    ind = LineIndenter(radius_m=5e-3, width_m=20e-3, cell_m=0.05e-3)
    dm = DistributedModel(preset('wiechert-linear'), params, ind)
    proto = P.ramp(10e-3, 6e-3)
    t, depth = proto.sample(1000.0)
    f = dm.simulate(t, depth)
    point = simulate(preset('wiechert-linear'), params.scaled_to_area(1.0), t, depth).force_N
    w, a = ind.cells()
    eff_area = float(np.sum(w * a))
    np.testing.assert_allclose(f[1:], point[1:] * eff_area, rtol=1e-12)
    # midpoint cells integrate the profile to O((cell/rho)^2)
    assert eff_area == pytest.approx(ind.width_m * 2 * ind.radius_m / 3, rel=1e-4)


def test_nonlinear_matches_solve_ivp_over_all_cells():
    ind = LineIndenter(radius_m=2e-3, width_m=25e-3, cell_m=0.1e-3)
    dm = DistributedModel(WN, SPEC, ind)
    rate = 20e-3
    proto = P.ramp(rate, 6e-3)
    t, depth = proto.sample(1000.0)
    f = dm.simulate(t, depth)
    w, a = ind.cells()
    k0, k1, k2 = (SPEC.value(n) for n in ('k0', 'k1', 'k2'))
    q0, q1, q2 = (SPEC.value(n) for n in ('kappa0', 'kappa1', 'kappa2'))
    b1, b2 = SPEC.value('b1'), SPEC.value('b2')
    g = lambda k, q, x: k * x * np.exp(q * np.abs(x))  # noqa: E731

    def rhs(tt, y):  # damper positions of both branches in every cell (Eq. 10.17)
        x0 = rate * tt * w
        return np.concatenate([g(k1, q1, x0 - y[:w.size]) / b1, g(k2, q2, x0 - y[w.size:]) / b2])

    te = t[::10]
    sol = solve_ivp(
        rhs, (0, t[-1]), np.zeros(2 * w.size), method='LSODA', rtol=1e-10, atol=1e-14, t_eval=te
    )
    x0 = rate * te[None, :] * w[:, None]
    y1, y2 = sol.y[:w.size], sol.y[w.size:]
    ref = np.sum(a[:, None] * (g(k0, q0, x0) + g(k1, q1, x0 - y1) + g(k2, q2, x0 - y2)), axis=0)
    np.testing.assert_allclose(f[::10], ref, rtol=1e-5, atol=1e-9)


def test_cell_size_converged():
    proto = P.ramp(10e-3, 6e-3)
    t, depth = proto.sample(500.0)
    f_fine = DistributedModel(WN, SPEC, LineIndenter(cell_m=0.05e-3)).simulate(t, depth)
    f_default = DistributedModel(WN, SPEC, LineIndenter()).simulate(t, depth)
    assert abs(f_default[-1] - f_fine[-1]) / f_fine[-1] < 1e-2


def test_stepping_equals_history():
    dm = DistributedModel(WN, SPEC, LineIndenter(radius_m=3e-3))
    t = np.arange(0, 301) * 1e-3
    depth = np.minimum(t * 20e-3, 5e-3)
    f = dm.simulate(t, depth)
    dm.reset()
    steps = [dm.step(d) for d in depth[1:]]
    np.testing.assert_allclose(steps, f[1:], rtol=1e-12, atol=1e-15)


def test_distributed_errors():
    with pytest.raises(ParameterError, match='per-m\\^2'):
        DistributedModel(WN, parameter_set_named('takacs-nonlinear'))
    with pytest.raises(ParameterError, match='radius_m = -1'):
        LineIndenter(radius_m=-1)
    with pytest.raises(ParameterError, match='exceeds radius_m'):
        LineIndenter(radius_m=1e-4, cell_m=1e-3)
