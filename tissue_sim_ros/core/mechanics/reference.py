"""Independent reference integration with scipy's solve_ivp (tight tolerances).

Written separately from the kernel on purpose: states are the damper node positions
x_i of Eq. 10.17 (not spring deformations), the free surface comes from brentq on the
force balance, and Maxwell-Kelvin is integrated in its own series form, not through
the Foster conversion. Slow; for tests, benchmarks and the demo's cross-check.
"""

from __future__ import annotations

import numpy as np
from scipy.integrate import solve_ivp
from scipy.optimize import brentq

from tissue_sim_ros.core.mechanics.elements import finite_strain_springs
from tissue_sim_ros.core.mechanics.hyperelastic import strain_energy
from tissue_sim_ros.core.mechanics.models import CompiledModel
from tissue_sim_ros.core.mechanics.params import ParameterSet
from tissue_sim_ros.core.mechanics.trajectories import Protocol
from tissue_sim_ros.errors import ConfigurationError


__all__ = ['reference_parallel', 'reference_maxwell_kelvin']

RTOL = 1e-10


def _g(k: float, kappa: float, x):
    return k * x * np.exp(kappa * np.abs(x))


def _segments(protocol: Protocol, t_eval: np.ndarray):
    """Integrate between rate discontinuities so the solver never steps across one."""
    start = min(0.0, float(t_eval[0]))  # the tissue is at rest at the protocol's start
    bps = np.unique(np.concatenate([[start], protocol.breakpoints, [t_eval[-1]]]))
    bps = bps[(bps >= start) & (bps <= t_eval[-1])]
    return list(zip(bps[:-1], bps[1:]))


def _solve_segment(
    rhs, a: float, b: float, y0: np.ndarray, t_eval: np.ndarray, mask: np.ndarray, rtol: float,
    method: str = 'Radau'
):
    """States at t_eval[mask] (rows) and at the segment end (``method``: solve_ivp's)."""
    te = t_eval[mask]
    if te.size == 0 or te[-1] != b:
        te = np.append(te, b)
    sol = solve_ivp(rhs, (a, b), y0, method=method, rtol=rtol, atol=1e-16, t_eval=te)
    if not sol.success:
        raise RuntimeError(f'reference integration failed on [{a}, {b}] s: {sol.message}')
    return sol.y[:, : int(mask.sum())].T, sol.y[:, -1]


def _finite_strain_forces(compiled: CompiledModel) -> list:
    """Finite-strain elements as functions x -> force (N), from their strain energy.

    ``F = -A0 dW/dlam`` at ``lam = 1 - x / H0`` by a central difference of the energy
    (incompressible uniaxial stress: the engineering stress is dW/dlam), which shares no
    code with the kernel's stress formulas.
    """
    params = compiled.params
    out = []
    for part in finite_strain_springs(compiled.model.element):
        p = [params.value(n) for n in part.moduli]
        a0, h0 = params.value(part.area), params.value(part.height)

        def force(x, law=part.law, p=p, a0=a0, h0=h0, d=1e-5):
            lam = 1.0 - x / h0
            return -a0 * float(strain_energy(law, lam + d, p)
                               - strain_energy(law, lam - d, p)) / (2.0 * d)
        out.append(force)
    return out


def reference_parallel(
    compiled: CompiledModel, protocol: Protocol, t_eval: np.ndarray, rtol: float = RTOL,
    method: str = 'Radau'
) -> np.ndarray:
    """Force (N) at t_eval for a parallel-form model with unilateral (or bonded) contact.

    ``b_i dx_i/dt = g_i(x0 - x_i)`` with ``x0 = max(u, x_free)``, x_free the root of the
    force balance. An equilibrium damper is supported only while the tool stays in contact.
    ``method``: solve_ivp's. Radau by default; on a power-law dashpot with n > 1 (its rate
    ``|g|^(1/n)`` has an unbounded derivative at zero force) Radau's Newton iterations took
    31 s on a palpation where LSODA took 0.06 s, the forces the same within 1e-8 of the peak.
    """
    eq = compiled.equilibrium_springs()
    onsets = compiled.equilibrium_onsets()
    finite = _finite_strain_forces(compiled)
    br = compiled.branches()
    ns = compiled.branch_exponents()
    c = compiled.equilibrium_damper_ns_per_m()
    v_ref = 1e-3

    def eq_force(k, kap, on, x):
        if on >= 0.0:
            return k * max(x - on, 0.0) ** 2
        return _g(k, kap, x)

    def damper_velocity(g, b, n):
        return np.sign(g) * v_ref * (abs(g) / (b * v_ref)) ** (1.0 / n)

    def static_force(x0, xs):
        f = sum(eq_force(k, kap, on, x0) for (k, kap), on in zip(eq, onsets))
        f += sum(fs(x0) for fs in finite)
        return f + sum(_g(k, kap, x0 - xi) for (k, kap, _), xi in zip(br, xs))

    def surface(t, xs):
        u = float(protocol.depth(t))
        if compiled.bonded or static_force(u, xs) >= 0.0 or c > 0.0:
            return u, True
        lo, hi = u, max(u, float(np.max(xs)) if len(xs) else u) + 1e-3
        while static_force(hi, xs) < 0.0:
            hi += 2 * (hi - lo)
        return brentq(lambda x: static_force(x, xs), lo, hi, xtol=1e-16, rtol=1e-14), False

    def rhs(t, xs):
        x0, _ = surface(t, xs)
        return np.array(
            [damper_velocity(_g(k, kap, x0 - xi), b, n) for (k, kap, b), n, xi in zip(br, ns, xs)]
        )

    y = np.zeros(len(br))  # dampers at rest: springs take any initial jump
    out = np.zeros(t_eval.size)
    done = np.zeros(t_eval.size, dtype=bool)
    for a, b in _segments(protocol, t_eval):
        mask = (t_eval >= a) & (t_eval <= b) & ~done
        done |= mask
        if len(br):
            ys, y = _solve_segment(rhs, a, b, y, t_eval, mask, rtol, method)
        else:
            ys = np.zeros((int(mask.sum()), 0))
        for j, (tj, xs) in zip(np.flatnonzero(mask), zip(t_eval[mask], ys)):
            x0, contact = surface(tj, xs)
            f = static_force(x0, xs)
            if c > 0.0:
                f += c * float(protocol.rate(tj))
            out[j] = f if compiled.bonded else (max(f, 0.0) if contact else 0.0)
    return out


def reference_maxwell_kelvin(
    params: ParameterSet, protocol: Protocol, t_eval: np.ndarray, rtol: float = RTOL
) -> np.ndarray:
    """Force (N) of the Maxwell-Kelvin body integrated in series form (tool kept in contact).

    Chain: tool -> spring k2 -> damper b2 -> Kelvin body (k0 parallel to k1-b1) -> ground.
    States: s = deformation of k2, z = damper node of the k1-b1 branch; the Kelvin body's
    deformation y = (k2 s + k1 z)/(k0 + k1) follows from the force balance.
    """
    k0, k1, k2, b1, b2 = (params.value(n) for n in ('k0', 'k1', 'k2', 'b1', 'b2'))

    def rhs(t, st):
        s, z = st
        f = k2 * s
        y = (f + k1 * z) / (k0 + k1)
        zdot = k1 * (y - z) / b1
        sdot = (float(protocol.rate(t)) - k1 * zdot / (k0 + k1) - f / b2) / (1.0 + k2 / (k0 + k1))
        return [sdot, zdot]

    if float(protocol.depth(min(0.0, float(t_eval[0])))) != 0.0:
        raise ConfigurationError('reference_maxwell_kelvin starts from rest at zero depth')
    y = np.zeros(2)
    out = np.zeros(t_eval.size)
    done = np.zeros(t_eval.size, dtype=bool)
    for a, b in _segments(protocol, t_eval):
        mask = (t_eval >= a) & (t_eval <= b) & ~done
        done |= mask
        ys, y = _solve_segment(rhs, a, b, y, t_eval, mask, rtol)
        out[mask] = k2 * ys[:, 0]
    return out
