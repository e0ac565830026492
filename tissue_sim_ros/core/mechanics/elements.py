"""Mechanical elements and their series/parallel composition (seed section 10.6.1).

Elements name the parameters they use; values live in a
:class:`~tissue_sim_ros.core.mechanics.params.ParameterSet`. Conventions, for a one-port
element compressed by ``x`` (m, positive into the tissue):

* :class:`Spring`: linear ``f = k x`` (Eq. 10.1) when ``kappa`` is None, else the
  exponential spring ``f = k x exp(kappa |x|)`` (Eq. 10.16 read as a secant stiffness
  ``k(x) = k exp(kappa x)``, extended odd-symmetrically to ``x < 0``; docs/errata.md E5).
* :class:`Damper`: ``f = b dx/dt`` (Eq. 10.2).
* :class:`FiniteStrainSpring`: an incompressible block of area ``A0`` and height ``H0`` in
  uniaxial compression, ``f = -A0 sigma_eng(1 - x / H0)`` with one of the 11 strain-energy
  laws of hyperelastic.py (an equilibrium element: not inside Maxwell branches).
* :class:`LawElement`: a user's force law ``f(x, dx/dt, *parameters)``, compiled with numba
  into the stepper (element_laws.py; an equilibrium element like the finite-strain one).
* :class:`Parallel`: same deformation, forces add.
* :class:`Series`: same force, deformations add.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Union

from tissue_sim_ros.errors import ConfigurationError


__all__ = [
    'Spring',
    'Damper',
    'OnsetSpring',
    'FiniteStrainSpring',
    'LawElement',
    'Parallel',
    'Series',
    'Element',
    'parameter_names',
    'parallel_parts',
    'finite_strain_springs',
    'describe',
]


@dataclass(frozen=True)
class Spring:
    """Spring with stiffness parameter ``k`` (N/m) and optional exponent ``kappa`` (1/m)."""

    k: str
    kappa: str | None = None

    @property
    def is_linear(self) -> bool:
        return self.kappa is None


@dataclass(frozen=True)
class Damper:
    """Dashpot with damping parameter ``b`` (N*s/m).

    Linear when ``exponent`` is None; else a power law ``f = b v_ref (|v|/v_ref)^n sign(v)``
    with ``n`` the named exponent parameter and v_ref = 1 mm/s (so b keeps its units and is
    the linear damping at 1 mm/s).
    """

    b: str
    exponent: str | None = None


@dataclass(frozen=True)
class OnsetSpring:
    """Stiffening that sets in at a depth: ``f = k (x - onset)^2`` for x > onset, else 0.

    ``k`` in N/m^2, ``onset`` in m (lateral tension beyond an onset depth, seed Fig. 10.15 B).
    """

    k: str
    onset: str


@dataclass(frozen=True)
class FiniteStrainSpring:
    """A finite-strain (hyperelastic) block: ``f = -A0 sigma_eng(lam)``, ``lam = 1 - x / H0``.

    ``law`` is a law id of hyperelastic.py (``ogden-3``, ``yeoh-2``, ...); ``moduli`` names
    its parameters in the law's order (Pa for moduli, dimensionless exponents); ``area``
    (m^2; 1 for a per-m^2 set) and ``height`` (m) name the block's geometry parameters.
    """

    law: str
    moduli: tuple
    area: str = 'A0_m2'
    height: str = 'H0_m'


@dataclass(frozen=True)
class LawElement:
    """A user's element law (element_laws.py): ``f = law(x, dx/dt, *parameters)`` (N).

    ``law`` is the id it is registered under (its effect's id); ``parameters`` names its
    parameters in the order the law takes them. An equilibrium element: in parallel at the
    tissue surface, not inside Maxwell branches.
    """

    law: str
    parameters: tuple = ()


@dataclass(frozen=True)
class Parallel:
    """Elements sharing one deformation; their forces add."""

    children: tuple['Element', ...]

    def __init__(self, *children: 'Element') -> None:
        _check_children('Parallel', children)
        object.__setattr__(self, 'children', tuple(children))


@dataclass(frozen=True)
class Series:
    """Elements carrying one force; their deformations add."""

    children: tuple['Element', ...]

    def __init__(self, *children: 'Element') -> None:
        _check_children('Series', children)
        object.__setattr__(self, 'children', tuple(children))


Element = Union[Spring, Damper, OnsetSpring, FiniteStrainSpring, LawElement, Parallel, Series]


def _check_children(kind: str, children: tuple) -> None:
    if len(children) < 2:
        raise ConfigurationError(f'{kind} needs at least two elements, got {len(children)}')
    for c in children:
        if not isinstance(c, (Spring, Damper, OnsetSpring, FiniteStrainSpring, LawElement,
                              Parallel, Series)):
            raise TypeError(
                f'{kind} element must be Spring, Damper, OnsetSpring, FiniteStrainSpring, '
                'LawElement, Parallel or Series, '
                f'got {type(c).__name__}'
            )


def parameter_names(element: Element) -> tuple[str, ...]:
    """All parameter names an element tree uses, in first-use order."""
    out: list[str] = []

    def visit(e: Element) -> None:
        if isinstance(e, Spring):
            out.extend(n for n in (e.k, e.kappa) if n is not None and n not in out)
        elif isinstance(e, OnsetSpring):
            out.extend(n for n in (e.k, e.onset) if n not in out)
        elif isinstance(e, Damper):
            out.extend(n for n in (e.b, e.exponent) if n is not None and n not in out)
        elif isinstance(e, FiniteStrainSpring):
            out.extend(n for n in (*e.moduli, e.area, e.height) if n not in out)
        elif isinstance(e, LawElement):
            out.extend(n for n in e.parameters if n not in out)
        else:
            for c in e.children:
                visit(c)

    visit(element)
    return tuple(out)


def parallel_parts(element: Element) -> list[Element]:
    """Return the elements a tree holds in parallel, nested Parallels flattened."""
    if isinstance(element, Parallel):
        return [p for c in element.children for p in parallel_parts(c)]
    return [element]


def finite_strain_springs(element: Element) -> list[FiniteStrainSpring]:
    """Return the finite-strain springs among a tree's parallel elements."""
    return [p for p in parallel_parts(element) if isinstance(p, FiniteStrainSpring)]


def is_linear(element: Element) -> bool:
    """Return true when every spring in the tree is linear."""
    if isinstance(element, Spring):
        return element.is_linear
    if isinstance(element, Damper):
        return element.exponent is None
    if isinstance(element, (OnsetSpring, FiniteStrainSpring, LawElement)):
        return False
    return all(is_linear(c) for c in element.children)


def describe(element: Element) -> str:
    """Return a compact one-line text of the tree, e.g. ``k0 | (k1 - b1) | (k2 - b2)``."""
    if isinstance(element, Spring):
        return element.k if element.kappa is None else f'{element.k}*exp({element.kappa})'
    if isinstance(element, Damper):
        return element.b if element.exponent is None else f'{element.b}^{element.exponent}'
    if isinstance(element, OnsetSpring):
        return f'{element.k}*(x-{element.onset})^2+'
    if isinstance(element, FiniteStrainSpring):
        return f'{element.law}({",".join(element.moduli)})'
    if isinstance(element, LawElement):
        return f'{element.law}[{",".join(element.parameters)}]'
    sep = ' | ' if isinstance(element, Parallel) else ' - '
    parts = [
        describe(c) if not isinstance(c, (Parallel, Series)) else f'({describe(c)})'
        for c in element.children
    ]
    return sep.join(parts)
