"""Model parameters: value, SI unit, bounds and meaning, validated at the boundary.

A :class:`ParameterSet` is plain data (like lmfit's ``Parameters``): each
:class:`Parameter` carries its value, unit, bounds, a ``fixed`` flag for fitting
and a description. Everything downstream (compilation to kernels, fitting,
the node) reads values from a validated set, so a bad value is reported once,
with the parameter's name, value and valid range.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
import math
from typing import Container, Iterable, Iterator, Mapping

from tissue_sim_ros.errors import TissueSimError


__all__ = ['Parameter', 'ParameterSet', 'ParameterError', 'stiffness', 'exponent', 'damping']

# Generous physical bounds: wide enough for any soft tissue or phantom, narrow
# enough to catch unit mistakes (mm given as m, N/mm given as N/m, ...).
STIFFNESS_MAX_N_PER_M = 1.0e9
EXPONENT_MAX_PER_M = 1.0e5
DAMPING_MIN_NS_PER_M = 1.0e-12
DAMPING_MAX_NS_PER_M = 1.0e12


class ParameterError(TissueSimError, ValueError):
    """A parameter value is missing, non-finite or outside its valid range."""


@dataclass(frozen=True)
class Parameter:
    """One model parameter.

    Parameters
    ----------
    name : str
        Identifier used in presets, YAML files and JSON reports (``k0``, ``kappa1``, ``b2``).
    value : float
        Value in ``unit``.
    unit : str
        SI unit of ``value`` (``N/m``, ``1/m``, ``N*s/m``; per-area sets use ``N/m^3``,
        ``N*s/m^3``).
    lower, upper : float
        Inclusive bounds of the valid range, in ``unit``.
    description : str
        What the parameter is, for error messages and reports.
    fixed : bool
        If true, fitting keeps the value.
    """

    name: str
    value: float
    unit: str
    lower: float
    upper: float
    description: str = ''
    fixed: bool = False

    def validated(self) -> 'Parameter':
        """Return self if the value is finite and within bounds, else raise ParameterError."""
        v = self.value
        try:
            v = float(v)
        except (TypeError, ValueError):
            raise ParameterError(
                f"parameter '{self.name}' = {self.value!r} is not a number (expected a float in"
                f' [{self.lower:g}, {self.upper:g}] {self.unit}; {self.description})'
            ) from None
        if not math.isfinite(v) or v < self.lower or v > self.upper:
            raise ParameterError(
                f"parameter '{self.name}' = {v!r} {self.unit} is out of range "
                f'[{self.lower:g}, {self.upper:g}] {self.unit} ({self.description})'
            )
        return self if v == self.value else replace(self, value=v)

    def with_value(self, value: float) -> 'Parameter':
        """Return a copy holding ``value``, validated (:meth:`validated`'s errors)."""
        out = object.__new__(type(self))
        out.__dict__.update(self.__dict__)
        out.__dict__['value'] = value
        return out.validated()


def stiffness(name: str, value: float, what: str, per_area: bool = False) -> Parameter:
    """Return a spring stiffness parameter (N/m, or N/m^3 per m^2 of surface)."""
    unit = 'N/m^3' if per_area else 'N/m'
    return Parameter(name, value, unit, 0.0, STIFFNESS_MAX_N_PER_M, f'stiffness of {what}')


def exponent(name: str, value: float, what: str) -> Parameter:
    """Return an exponential-spring progressivity exponent kappa (1/m), Eq. 10.16."""
    return Parameter(
        name, value, '1/m', 0.0, EXPONENT_MAX_PER_M, f'progressivity exponent of {what}'
    )


def damping(name: str, value: float, what: str, per_area: bool = False) -> Parameter:
    """Return a linear damping coefficient (N*s/m, or N*s/m^3 per m^2 of surface)."""
    unit = 'N*s/m^3' if per_area else 'N*s/m'
    return Parameter(
        name,
        value,
        unit,
        DAMPING_MIN_NS_PER_M,
        DAMPING_MAX_NS_PER_M,
        f'damping coefficient of {what}',
    )


@dataclass(frozen=True)
class ParameterSet:
    """An ordered, validated collection of parameters.

    Parameters
    ----------
    name : str
        Name of the set (``takacs-nonlinear``), or ``""`` for an ad-hoc set.
    parameters : tuple of Parameter
        The parameters, each validated on construction.
    per_area : bool
        True when stiffness and damping are per m^2 of contact surface (Table 10.2);
        such a set is scaled by a contact area before it describes a force in N.
    source : str
        Where the numbers come from (citation), for reports.
    """

    name: str
    parameters: tuple[Parameter, ...]
    per_area: bool = False
    source: str = ''
    _index: Mapping[str, int] = field(default_factory=dict, repr=False, compare=False)

    def __post_init__(self) -> None:
        checked = tuple(p.validated() for p in self.parameters)
        object.__setattr__(self, 'parameters', checked)
        index: dict[str, int] = {}
        for i, p in enumerate(checked):
            if p.name in index:
                raise ParameterError(f"parameter '{p.name}' appears twice in set '{self.name}'")
            index[p.name] = i
        object.__setattr__(self, '_index', index)

    def __iter__(self) -> Iterator[Parameter]:
        return iter(self.parameters)

    def __len__(self) -> int:
        return len(self.parameters)

    def __contains__(self, name: object) -> bool:
        return name in self._index

    def __getitem__(self, name: str) -> Parameter:
        try:
            return self.parameters[self._index[name]]
        except KeyError:
            raise ParameterError(
                f"parameter '{name}' is not in set '{self.name}' (it has: {', '.join(self.names)})"
            ) from None

    @property
    def names(self) -> tuple[str, ...]:
        """Parameter names in order."""
        return tuple(p.name for p in self.parameters)

    def value(self, name: str) -> float:
        """Value of parameter ``name`` in its unit."""
        return self[name].value

    def values(self) -> dict[str, float]:
        """All values as a plain ``{name: value}`` dict."""
        return {p.name: p.value for p in self.parameters}

    def with_values(self, new_values: Mapping[str, float]) -> 'ParameterSet':
        """Return a copy with some values replaced; validates them and rejects unknown names."""
        unknown = set(new_values) - set(self._index)
        if unknown:
            raise ParameterError(
                f"unknown parameter(s) {sorted(unknown)} for set '{self.name}' (it has:"
                f' {", ".join(self.names)})'
            )
        params = list(self.parameters)
        for name, v in new_values.items():
            i = self._index[name]
            if v is not params[i].value:
                params[i] = params[i].with_value(v)
        return self._trusted(tuple(params), self._index)

    def subset(self, names: Container[str]) -> 'ParameterSet':
        """Return the set of the parameters whose name is in ``names``, in this set's order."""
        params = tuple(p for p in self.parameters if p.name in names)
        return self._trusted(params, {p.name: i for i, p in enumerate(params)})

    def _trusted(self, params: tuple[Parameter, ...], index: Mapping[str, int]
                 ) -> 'ParameterSet':
        # a fit builds sets per model evaluation (a third of a candidate fit's time went to
        # re-validating and re-indexing unchanged parameters): every parameter here is
        # validated already and its name unique, so construction is only assignment
        out = object.__new__(type(self))
        for name, value in (('name', self.name), ('parameters', params),
                            ('per_area', self.per_area), ('source', self.source),
                            ('_index', index)):
            object.__setattr__(out, name, value)
        return out

    def scaled_to_area(self, area_m2: float) -> 'ParameterSet':
        """Turn a per-m^2 set into one for a contact patch of ``area_m2`` (force in N).

        Stiffness and damping scale with area (seed Eq. 10.11-10.12); exponents do not.
        """
        if not self.per_area:
            raise ParameterError(
                f"parameter set '{self.name}' is not per unit area; it cannot be scaled by area"
            )
        if not (math.isfinite(area_m2) and area_m2 > 0.0):
            raise ParameterError(f'contact area_m2 = {area_m2!r} must be a finite value > 0 m^2')
        params = []
        for p in self.parameters:
            if p.unit in ('N/m^3', 'N*s/m^3'):
                unit = p.unit.replace('^3', '')
                bound = STIFFNESS_MAX_N_PER_M if unit == 'N/m' else DAMPING_MAX_NS_PER_M
                params.append(
                    replace(
                        p,
                        value=p.value * area_m2,
                        unit=unit,
                        upper=bound,
                        lower=p.lower if unit == 'N/m' else DAMPING_MIN_NS_PER_M,
                    )
                )
            else:
                params.append(p)
        return ParameterSet(
            f'{self.name}@{area_m2:g}m2', tuple(params), per_area=False, source=self.source
        )


def parameter_set(
    name: str, params: Iterable[Parameter], per_area: bool = False, source: str = ''
) -> ParameterSet:
    """Build a :class:`ParameterSet` from any iterable of parameters."""
    return ParameterSet(name, tuple(params), per_area=per_area, source=source)
