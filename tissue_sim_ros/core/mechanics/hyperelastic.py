"""Finite-strain spring laws: incompressible hyperelastic solids in uniaxial stress.

For an incompressible solid stretched (or compressed) along one axis by ``lam`` (stretch
ratio, < 1 in compression) the invariants are ``I1 = lam**2 + 2 / lam`` and
``I2 = 2 lam + lam**-2``; with a strain energy ``W(I1, I2)`` the engineering (nominal)
stress is ``sigma_eng = 2 (lam - lam**-2) (dW/dI1 + dW/dI2 / lam)``, and the Ogden laws,
written in principal stretches, give ``sigma_eng = sum mu_i (lam**(alpha_i - 1) -
lam**(-alpha_i / 2 - 1))``. The true (Cauchy) stress is ``lam * sigma_eng``. On a
cylinder of area ``A0`` and height ``H0`` pressed by ``d``: ``lam = 1 - d / H0`` and the
force is ``A0 * sigma_eng`` (compression: both negative).

The 11 laws, their parameter order and names follow the Tissue Phantom Material Database
(which does not document the order; SOURCE.md of its folder records how it was found).
Parameters are in the stress unit of the data (the database uses kPa); the exponents
(``alpha_i``, Veronda-Westmann/Humphrey ``C2``) are dimensionless.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import numpy as np

from tissue_sim_ros.core.mechanics import kernels
from tissue_sim_ros.errors import ConfigurationError, UnknownNameError


__all__ = ['Law', 'LAWS', 'law', 'invariants', 'engineering_stress', 'true_stress',
           'strain_energy', 'kernel_coefficients', 'DATABASE_NAMES']


def invariants(lam):
    """(I1, I2) of incompressible uniaxial stretch ``lam``."""
    lam = np.asarray(lam, dtype=float)
    return lam**2 + 2.0 / lam, 2.0 * lam + lam**-2


def _from_energy(w1: Callable, w2: Callable) -> Callable:
    """Engineering stress of an invariant-based energy with derivatives ``w1``, ``w2``."""

    def stress(lam, p):
        lam = np.asarray(lam, dtype=float)
        i1, i2 = invariants(lam)
        return 2.0 * (lam - lam**-2) * (w1(i1, i2, p) + w2(i1, i2, p) / lam)

    return stress


def _yeoh_w1(i1, i2, p):
    x = i1 - 3.0
    return sum((k + 1) * c * x**k for k, c in enumerate(p))


def _ogden(lam, p):
    lam = np.asarray(lam, dtype=float)
    n = len(p) // 2
    return sum(mu * (lam ** (a - 1.0) - lam ** (-a / 2.0 - 1.0))
               for mu, a in zip(p[:n], p[n:]))


def _zero(i1, i2, p):
    return 0.0


@dataclass(frozen=True)
class Law:
    """One strain-energy law in uniaxial incompressible stress.

    Attributes
    ----------
    id : str
        ``neo-hookean``, ``mooney-rivlin-2``, ... (see :data:`LAWS`).
    parameters : tuple of str
        Names in order.
    formula : str
        The strain energy, for reports.
    stress : callable
        ``stress(lam, p)``: engineering stress, in the unit of the moduli.
    linear : bool
        Stress linear in every parameter (a least-squares fit is one linear solve).
    n_exponents : int
        Ogden: how many parameters are exponents (the last ones).
    """

    id: str  # noqa: A003 - the law's id, as in the JSON contract
    parameters: tuple
    formula: str
    stress: Callable
    linear: bool
    n_exponents: int = 0

    @property
    def k(self) -> int:
        return len(self.parameters)

    @property
    def n_moduli(self) -> int:
        """How many leading parameters are moduli (stress unit); the rest are exponents."""
        if self.n_exponents:
            return self.k - self.n_exponents
        return 1 if self.id in ('veronda-westmann', 'humphrey') else self.k

    def __call__(self, lam, p) -> np.ndarray:
        return self.stress(lam, tuple(float(v) for v in p))


def _ogden_law(n: int) -> Law:
    names = tuple(f'mu{i}' for i in range(1, n + 1)) + tuple(f'alpha{i}' for i in range(1, n + 1))
    return Law(f'ogden-{n}', names,
               'W = sum mu_i / alpha_i (l1^a_i + l2^a_i + l3^a_i - 3) (database scaling: '
               'sigma_eng = sum mu_i (lam^(a_i-1) - lam^(-a_i/2-1)))', _ogden, False, n)


LAWS: dict[str, Law] = {law_.id: law_ for law_ in (
    Law('neo-hookean', ('mu',), 'W = mu/2 (I1 - 3)',
        _from_energy(lambda i1, i2, p: 0.5 * p[0], _zero), True),
    Law('mooney-rivlin-2', ('C10', 'C01'), 'W = C10 (I1 - 3) + C01 (I2 - 3)',
        _from_energy(lambda i1, i2, p: p[0], lambda i1, i2, p: p[1]), True),
    Law('mooney-rivlin-3', ('C10', 'C01', 'C20'),
        'W = C10 (I1 - 3) + C01 (I2 - 3) + C20 (I1 - 3)^2',
        _from_energy(lambda i1, i2, p: p[0] + 2.0 * p[2] * (i1 - 3.0),
                     lambda i1, i2, p: p[1]), True),
    Law('yeoh-1', ('C10',), 'W = C10 (I1 - 3)', _from_energy(_yeoh_w1, _zero), True),
    Law('yeoh-2', ('C10', 'C20'), 'W = C10 (I1 - 3) + C20 (I1 - 3)^2',
        _from_energy(_yeoh_w1, _zero), True),
    Law('yeoh-3', ('C10', 'C20', 'C30'), 'W = C10 (I1 - 3) + C20 (I1 - 3)^2 + C30 (I1 - 3)^3',
        _from_energy(_yeoh_w1, _zero), True),
    _ogden_law(1), _ogden_law(2), _ogden_law(3),
    Law('veronda-westmann', ('C1', 'C2'), 'W = C1 (exp(C2 (I1 - 3)) - 1) - C1 C2 / 2 (I2 - 3)',
        _from_energy(lambda i1, i2, p: p[0] * p[1] * np.exp(p[1] * (i1 - 3.0)),
                     lambda i1, i2, p: -0.5 * p[0] * p[1]), False),
    Law('humphrey', ('C1', 'C2'), 'W = C1 (exp(C2 (I1 - 3)) - 1)',
        _from_energy(lambda i1, i2, p: p[0] * p[1] * np.exp(p[1] * (i1 - 3.0)), _zero), False),
)}

#: the database's law names -> ours
DATABASE_NAMES = {
    'Neo Hookean': 'neo-hookean', 'Mooney Rivlin_o1': 'mooney-rivlin-2',
    'Mooney Rivlin_o2': 'mooney-rivlin-3', 'Yeoh_o1': 'yeoh-1', 'Yeoh_o2': 'yeoh-2',
    'Yeoh_o3': 'yeoh-3', 'Ogden_o1': 'ogden-1', 'Ogden_o2': 'ogden-2', 'Ogden_o3': 'ogden-3',
    'Veronda Westmann': 'veronda-westmann', 'Humphrey': 'humphrey',
}


def law(law_id: str) -> Law:
    """Return the law of id ``law_id``; a clear error naming the ids otherwise."""
    try:
        return LAWS[law_id]
    except KeyError:
        raise UnknownNameError(
            f'unknown law {law_id!r}; expected one of {", ".join(LAWS)}') from None


def engineering_stress(law_id: str, lam, p) -> np.ndarray:
    """Engineering stress of ``law_id`` at stretch ``lam`` (unit of the moduli)."""
    return law(law_id)(lam, p)


def true_stress(law_id: str, lam, p) -> np.ndarray:
    """Return the true (Cauchy) stress ``lam * sigma_eng`` of ``law_id`` at ``lam``."""
    return np.asarray(lam, dtype=float) * law(law_id)(lam, p)


def strain_energy(law_id: str, lam, p) -> np.ndarray:
    """Strain energy density W (unit of the moduli) at uniaxial stretch ``lam``.

    Written from each law's energy, not from its stress, so that ``dW/dlam`` (which is the
    engineering stress in incompressible uniaxial stress) is an independent check of
    :func:`engineering_stress` and of the kernel.
    """
    lam = np.asarray(lam, dtype=float)
    p = [float(v) for v in p]
    i1, i2 = invariants(lam)
    x, y = i1 - 3.0, i2 - 3.0
    if law_id == 'neo-hookean':
        return 0.5 * p[0] * x
    if law_id.startswith('mooney-rivlin'):
        return p[0] * x + p[1] * y + (p[2] * x**2 if law_id.endswith('3') else 0.0)
    if law_id.startswith('yeoh'):
        return sum(c * x ** (k + 1) for k, c in enumerate(p))
    if law_id.startswith('ogden'):
        n = len(p) // 2
        return sum(mu / a * (lam**a + 2.0 * lam ** (-a / 2.0) - 3.0)
                   for mu, a in zip(p[:n], p[n:]))
    if law_id == 'veronda-westmann':
        return p[0] * (np.exp(p[1] * x) - 1.0) - 0.5 * p[0] * p[1] * y
    if law_id == 'humphrey':
        return p[0] * (np.exp(p[1] * x) - 1.0)
    law(law_id)  # raises for an unknown id
    raise AssertionError(law_id)


def kernel_coefficients(law_id: str, p) -> tuple[int, list[float]]:
    """Return the kernel's (family, 6 coefficients) of ``law_id`` with parameters ``p`` (Pa, -).

    Families and coefficient order are those of ``kernels.hyper_stress``.
    """
    p = [float(v) for v in p]
    law_ = law(law_id)
    if len(p) != law_.k:
        raise ConfigurationError(
            f'{law_id} takes {law_.k} parameters {law_.parameters}, got {len(p)}')
    c = [0.0] * 6
    if law_id.startswith('ogden'):
        n = law_.n_exponents
        c[:n], c[3:3 + n] = p[:n], p[n:]
        return kernels.FAMILY_OGDEN, c
    if law_id in ('veronda-westmann', 'humphrey'):
        c[:3] = p[0], p[1], 1.0 if law_id == 'veronda-westmann' else 0.0
        return kernels.FAMILY_EXPONENTIAL, c
    named = dict(zip(law_.parameters, p))
    if law_id == 'neo-hookean':
        named = {'C10': 0.5 * p[0]}
    c[:4] = (named.get('C10', 0.0), named.get('C01', 0.0), named.get('C20', 0.0),
             named.get('C30', 0.0))
    return kernels.FAMILY_INVARIANT, c
