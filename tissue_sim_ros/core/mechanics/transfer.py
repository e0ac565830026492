"""Closed forms for linear models.

Closed forms for linear models: impedance, transfer-function coefficients, Foster form,
step and constant-rate responses (seed Eq. 10.4-10.13, corrected; docs/errata.md).

The impedance ``Z(s) = F(s)/U(s)`` of a linear spring-damper network is built by
rational arithmetic on the element tree (spring ``k``, damper ``b s``, parallel: sum,
series: reciprocal of the sum of reciprocals). Such a network is passive and
dissipative, so its impedance has simple real poles on the negative axis and is
realised exactly by the Foster (parallel) form

    Z(s) = c s + k_inf0 + sum_i k_i b_i s / (b_i s + k_i),

an equilibrium damper ``c``, an equilibrium spring and Maxwell branches. That form is
what the stepper integrates, so every linear topology (Maxwell-Kelvin included) runs
on the same kernel as the nonlinear Wiechert model.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.polynomial import Polynomial as P

from tissue_sim_ros.core.mechanics.elements import Damper, Element, Parallel, Spring
from tissue_sim_ros.core.mechanics.params import ParameterSet
from tissue_sim_ros.errors import ConfigurationError


__all__ = [
    'impedance',
    'FosterForm',
    'foster_form',
    'wiechert_tf_coefficients',
    'step_response',
    'ramp_response',
]


def _trim(p: P) -> P:
    c = np.array(p.coef, dtype=float)
    scale = np.max(np.abs(c)) if c.size else 0.0
    if scale == 0.0:
        return P([0.0])
    nz = np.nonzero(np.abs(c) > 1e-13 * scale)[0]
    return P(c[: nz[-1] + 1])


def impedance(element: Element, params: ParameterSet) -> tuple[P, P]:
    """Impedance of a linear element tree as ``(numerator, denominator)`` polynomials in s.

    Parameters
    ----------
    element : Element
        Tree of linear springs and dampers.
    params : ParameterSet
        Values for the tree's parameter names (N/m, N*s/m).

    Returns
    -------
    num, den : numpy.polynomial.Polynomial
        ``Z(s) = num(s) / den(s)`` in N/m; coefficients in ascending powers of s.
    """
    if isinstance(element, Spring):
        if not element.is_linear:
            raise ConfigurationError(
                f"impedance is defined for linear springs only; '{element.k}' is exponential"
            )
        return P([params.value(element.k)]), P([1.0])
    if isinstance(element, Damper):
        return P([0.0, params.value(element.b)]), P([1.0])
    parts = [impedance(c, params) for c in element.children]
    if isinstance(element, Parallel):
        num, den = parts[0]
        for n, d in parts[1:]:
            num, den = num * d + n * den, den * d
    else:  # Series: 1/Z = sum 1/Z_i
        inv_num, inv_den = parts[0][1], parts[0][0]
        for n, d in parts[1:]:
            inv_num, inv_den = inv_num * n + d * inv_den, inv_den * n
        num, den = inv_den, inv_num
    return _trim(num), _trim(den)


@dataclass(frozen=True)
class FosterForm:
    """Parallel (Foster) realisation of a linear impedance.

    Attributes
    ----------
    damper_ns_per_m : float
        Equilibrium damper c (N*s/m), the ``s`` coefficient as s -> infinity.
    spring_n_per_m : float
        Equilibrium spring (N/m), ``Z(0)``.
    branch_k_n_per_m, branch_b_ns_per_m : ndarray, shape (n,)
        Maxwell branches: spring k_i (N/m) in series with damper b_i (N*s/m).
    """

    damper_ns_per_m: float
    spring_n_per_m: float
    branch_k_n_per_m: np.ndarray
    branch_b_ns_per_m: np.ndarray


def foster_form(num: P, den: P) -> FosterForm:
    """Decompose ``num/den`` into the Foster form.

    With ``Z = c s + k_inf + sum_i res_i/(s + a_i)`` (division, then partial fractions over
    the simple poles ``-a_i``) and a Maxwell branch ``k b s/(b s + k) = k s/(s + a) =
    k - k a/(s + a)``, ``a = k/b``: each pole is a branch with ``k_i = -res_i/a_i`` and
    ``b_i = k_i/a_i``, and the equilibrium spring is ``k_inf - sum k_i = Z(0)``.
    """
    num, den = _trim(num), _trim(den)
    q, r = divmod(num, den)
    if q.degree() > 1:
        raise ConfigurationError('impedance grows faster than s: not a spring-damper network')
    qc = np.zeros(2)
    qc[: min(2, q.coef.size)] = q.coef[:2]
    c, k_inf = float(qc[1]), float(qc[0])
    if den.degree() == 0:
        return FosterForm(c, k_inf, np.zeros(0), np.zeros(0))
    dden = den.deriv()
    branch_k, branch_b = [], []
    for p in den.roots():
        scale = max(1.0, abs(p))
        if abs(p.imag) > 1e-9 * scale or p.real >= -1e-300:
            raise ConfigurationError(
                f'impedance pole {p} is not negative real: not a passive spring-damper network'
            )
        a = -float(p.real)
        res = float(r(-a) / dden(-a))
        k_i = -res / a
        if k_i < -1e-9 * max(1.0, abs(k_inf)):
            raise ConfigurationError(
                'Foster decomposition gave a negative branch stiffness: not a passive network'
            )
        if k_i > 1e-12 * max(1.0, abs(k_inf)):
            branch_k.append(k_i)
            branch_b.append(k_i / a)
    k_eq = k_inf - float(np.sum(branch_k))
    if abs(k_eq) < 1e-9 * max(1.0, abs(k_inf)):
        k_eq = 0.0  # rounding of a network with no static path (Maxwell, Maxwell-Kelvin)
    return FosterForm(c, k_eq, np.array(branch_k), np.array(branch_b))


def wiechert_tf_coefficients(
    k0: float, k1: float, k2: float, b1: float, b2: float
) -> dict[str, float]:
    """Coefficients of the linear Wiechert transfer function (Eq. 10.9, corrected).

    ``F(s)/U(s) = (A2 s^2 + A1 s + A0) / (B2 s^2 + B1 s + B0)`` with stiffness in N/m and
    damping in N*s/m. The seed prints ``A0 = k0 k1 k2 b2``; the static gain ``A0/B0`` must be
    the equilibrium stiffness ``k0``, so ``A0 = k0 k1 k2`` (docs/errata.md E1).
    """
    return {
        'A2': b1 * b2 * (k0 + k1 + k2),
        'A1': b1 * k2 * (k0 + k1) + b2 * k1 * (k0 + k2),
        'A0': k0 * k1 * k2,
        'B2': b1 * b2,
        'B1': b1 * k2 + b2 * k1,
        'B0': k1 * k2,
    }


def step_response(form: FosterForm, t_s: np.ndarray, depth_m: float) -> np.ndarray:
    """Force (N) after an ideal step of ``depth_m`` at t = 0 (corrected Eq. 10.10).

    ``F(t) = x_d (k_eq + sum_i k_i exp(-k_i t / b_i))`` for t > 0: relaxation *decays*
    (the seed prints ``1 - exp``, docs/errata.md E2). An equilibrium damper would add an
    impulse at t = 0, which is not representable and is left out.
    """
    t = np.asarray(t_s, dtype=float)
    f = np.full_like(t, form.spring_n_per_m)
    for k, b in zip(form.branch_k_n_per_m, form.branch_b_ns_per_m):
        f = f + k * np.exp(-k / b * t)
    return depth_m * f


def ramp_response(form: FosterForm, t_s: np.ndarray, rate_m_per_s: float) -> np.ndarray:
    """Force (N) for a constant compression rate from rest at t = 0 (Eq. 10.13).

    ``F(t) = v (c + k_eq t + sum_i b_i (1 - exp(-k_i t / b_i)))``.
    """
    t = np.asarray(t_s, dtype=float)
    f = form.damper_ns_per_m + form.spring_n_per_m * t
    for k, b in zip(form.branch_k_n_per_m, form.branch_b_ns_per_m):
        f = f + b * -np.expm1(-k / b * t)
    return rate_m_per_s * f
