"""Models: an element tree with a name, and its compilation to the kernel's parallel form.

Compilation rules (why: one kernel serves every model):

* A parallel arrangement of springs (equilibrium springs), dampers (equilibrium damper)
  and spring-damper series pairs (Maxwell branches) maps directly; springs may be
  exponential. This covers Kelvin-Voigt, Maxwell, SLS, Wiechert and generalized Maxwell.
* Any other *linear* topology (e.g. Maxwell-Kelvin) is converted exactly to the same form
  through its impedance and Foster decomposition (transfer.py).
* A nonlinear spring inside another topology has no such exact conversion and is refused
  with a clear error.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import cached_property

import numpy as np

from tissue_sim_ros.core.mechanics import kernels as _catalog_kernels
from tissue_sim_ros.core.mechanics.elements import (
    Damper,
    describe,
    Element,
    FiniteStrainSpring,
    is_linear,
    LawElement,
    OnsetSpring,
    parallel_parts,
    parameter_names,
    Series,
    Spring,
)
from tissue_sim_ros.core.mechanics.hyperelastic import kernel_coefficients
from tissue_sim_ros.core.mechanics.kernels import HYPER_SLOTS, P_HEAD
from tissue_sim_ros.core.mechanics.params import (
    damping,
    exponent,
    Parameter,
    ParameterError,
    ParameterSet,
    stiffness,
)
from tissue_sim_ros.core.mechanics.transfer import foster_form, FosterForm, impedance
from tissue_sim_ros.errors import ConfigurationError


__all__ = [
    'Model',
    'CompiledModel',
    'compile_model',
    'register_parameter_kind',
    'parameter_kind',
    'template_parameter',
]


@dataclass(frozen=True)
class Model:
    """A named element tree.

    Parameters
    ----------
    name : str
        Preset or user name (``wiechert-nonlinear``).
    element : Element
        The mechanical network between the tissue surface and ground.
    description : str
        One line for reports.
    """

    name: str
    element: Element
    description: str = ''

    @cached_property
    def parameter_names(self) -> tuple[str, ...]:
        # read on every compilation, i.e. every model evaluation of a fit: walked once
        return parameter_names(self.element)

    @property
    def is_linear(self) -> bool:
        return is_linear(self.element)

    def __str__(self) -> str:
        return f'{self.name}: {describe(self.element)}'


@dataclass(frozen=True)
class CompiledModel:
    """A model with values, in the kernel's parallel form (SI units, force in N).

    Attributes
    ----------
    model : Model
    params : ParameterSet
    vector : ndarray, shape (4 + 3 ne + 4 nb + 1 + 9 nh [+ 1 + user blocks],)
        Kernel parameter vector (layout in kernels.py).
    n_equilibrium, n_branches : int
    law_ids : tuple of str
        The user element laws its tree holds (element_laws.py), sorted; () for none.
    """

    model: Model
    params: ParameterSet
    vector: np.ndarray = field(repr=False)
    n_equilibrium: int
    n_branches: int
    law_ids: tuple = ()

    @property
    def kernels(self):
        """Return the kernels that step this model: kernels.py's, or its laws' family."""
        if not self.law_ids:
            return _catalog_kernels
        from tissue_sim_ros.core.mechanics.element_laws import kernels_for

        return kernels_for(self.law_ids)

    @property
    def bonded(self) -> bool:
        """Return true when the tool is glued to the surface (bilateral contact)."""
        return bool(self.vector[3] != 0.0)

    @property
    def contact(self) -> str:
        """``"bonded"`` or ``"unilateral"``, as given to compile_model."""
        return 'bonded' if self.bonded else 'unilateral'

    @property
    def state_size(self) -> int:
        return 2 + 4 * self.n_branches

    def equilibrium_damper_ns_per_m(self) -> float:
        return float(self.vector[2])

    def branches(self) -> list[tuple[float, float, float]]:
        """(k N/m, kappa 1/m, b N*s/m) per Maxwell branch."""
        ne, nb = self.n_equilibrium, self.n_branches
        base = P_HEAD + 3 * ne
        v = self.vector
        return [
            (float(v[base + i]), float(v[base + nb + i]), float(v[base + 2 * nb + i]))
            for i in range(nb)
        ]

    def branch_exponents(self) -> list[float]:
        """Dashpot exponent n per branch (1: linear)."""
        ne, nb = self.n_equilibrium, self.n_branches
        base = P_HEAD + 3 * ne + 3 * nb
        return [float(self.vector[base + i]) for i in range(nb)]

    def equilibrium_springs(self) -> list[tuple[float, float]]:
        """(k N/m, kappa 1/m) per equilibrium element."""
        ne = self.n_equilibrium
        return [
            (float(self.vector[P_HEAD + e]), float(self.vector[P_HEAD + ne + e]))
            for e in range(ne)
        ]

    def finite_strain_blocks(self) -> list[tuple[int, float, float, tuple]]:
        """(family, A0 m^2, H0 m, 6 coefficients) per finite-strain element (kernels.py)."""
        o = P_HEAD + 3 * self.n_equilibrium + 4 * self.n_branches
        v = self.vector
        out = []
        for j in range(int(v[o])):
            b = o + 1 + HYPER_SLOTS * j
            out.append((int(v[b]), float(v[b + 1]), float(v[b + 2]),
                        tuple(float(x) for x in v[b + 3:b + HYPER_SLOTS])))
        return out

    def equilibrium_onsets(self) -> list[float]:
        """Onset depth (m) per equilibrium element; negative for a regular spring."""
        ne = self.n_equilibrium
        return [float(self.vector[P_HEAD + 2 * ne + e]) for e in range(ne)]


# Parameters named by what they are rather than by the k/kappa/b convention:
# name -> (unit, lower, upper, description). The elements' own (lateral-tension onset spring,
# power-law dashpot) are here; higher layers add theirs with register_parameter_kind().
_NAMED_PARAMETERS = {
    'klat': (
        'N/m^2',
        0.0,
        1e12,
        'lateral-tension stiffening k (x - xlat)^2 beyond the onset depth',
    ),
    'xlat': ('m', 0.0, 0.1, 'onset depth of lateral tension'),
    'nrate': ('-', 0.2, 2.0, 'power-law exponent of the branch dashpots (1: linear)'),
}


def register_parameter_kind(
    name: str, unit: str, lower: float, upper: float, description: str
) -> None:
    """Make :func:`template_parameter` know ``name`` (unit, bounds, description).

    Used by layers above mechanics (the effect catalog's wrapper parameters) so that a
    parameter set read from a file or a bag gets their units and bounds.
    """
    _NAMED_PARAMETERS[name] = (unit, float(lower), float(upper), description)


def parameter_kind(name: str) -> tuple[str, float, float, str] | None:
    """Return ``(unit, lower, upper, description)`` of a registered name, or None."""
    return _NAMED_PARAMETERS.get(name)


def template_parameter(name: str, value: float, per_area: bool) -> Parameter:
    """Return the parameter ``name`` with its unit and bounds (k*, kappa*, b* or registered)."""
    if name in _NAMED_PARAMETERS:
        unit, lo, hi, desc = _NAMED_PARAMETERS[name]
        return Parameter(name, value, unit, lo, hi, desc)
    if name.startswith('kappa'):
        return exponent(name, value, f'spring {name[5:] or ""}'.strip())
    if name.startswith('k'):
        return stiffness(name, value, f'spring {name[1:]}', per_area)
    if name.startswith('b'):
        return damping(name, value, f'damper {name[1:]}', per_area)
    raise ParameterError(
        f"parameter name '{name}' must start with k (stiffness), kappa (exponent) or b (damping)"
    )


def _check_names(model: Model, params: ParameterSet) -> None:
    needed = model.parameter_names
    missing = [n for n in needed if n not in params]
    extra = [n for n in params.names if n not in needed]
    if missing:
        raise ParameterError(
            f"model '{model.name}' needs parameter(s) {missing}; set '{params.name}' has"
            f' {list(params.names)}'
        )
    if extra:
        raise ParameterError(
            f"parameter(s) {extra} of set '{params.name}' are not used by model '{model.name}' (it"
            f' uses {list(needed)}); a misspelt or mismatched set is refused rather than ignored'
        )


def _as_branch(element: Element) -> tuple[Spring, Damper] | None:
    if isinstance(element, Series) and len(element.children) == 2:
        a, b = element.children
        if isinstance(a, Spring) and isinstance(b, Damper):
            return a, b
        if isinstance(b, Spring) and isinstance(a, Damper):
            return b, a
    return None


NO_ONSET = -1.0  # kernel marker: a regular (ungated) equilibrium spring


def _finite_strain_block(part: FiniteStrainSpring, params: ParameterSet) -> list[float]:
    family, coef = kernel_coefficients(part.law, [params.value(n) for n in part.moduli])
    return [float(family), params.value(part.area), params.value(part.height), *coef]


def _direct_form(element: Element, params: ParameterSet):
    eq_k, eq_kappa, eq_on, c = [], [], [], 0.0
    br_k, br_kappa, br_b, br_n = [], [], [], []
    hyper, laws = [], []
    for part in parallel_parts(element):
        if isinstance(part, FiniteStrainSpring):
            hyper.append(_finite_strain_block(part, params))
        elif isinstance(part, LawElement):
            laws.append((part.law, [params.value(n) for n in part.parameters]))
        elif isinstance(part, Spring):
            eq_k.append(params.value(part.k))
            eq_kappa.append(params.value(part.kappa) if part.kappa else 0.0)
            eq_on.append(NO_ONSET)
        elif isinstance(part, OnsetSpring):
            eq_k.append(params.value(part.k))
            eq_kappa.append(0.0)
            eq_on.append(params.value(part.onset))
        elif isinstance(part, Damper):
            if part.exponent is not None:
                raise ConfigurationError(
                    'a power-law dashpot is supported inside Maxwell branches only'
                )
            c += params.value(part.b)
        else:
            pair = _as_branch(part)
            if pair is None:
                return None
            spring, damper = pair
            br_k.append(params.value(spring.k))
            br_kappa.append(params.value(spring.kappa) if spring.kappa else 0.0)
            br_b.append(params.value(damper.b))
            br_n.append(params.value(damper.exponent) if damper.exponent else 1.0)
    return eq_k, eq_kappa, eq_on, c, br_k, br_kappa, br_b, br_n, hyper, laws


def _law_blocks(laws: list) -> tuple[tuple, list]:
    """(sorted law ids, ``[nl, (slot, npar, values...) ...]``) or ((), []) for none."""
    if not laws:
        return (), []
    from tissue_sim_ros.core.mechanics.element_laws import LAWS

    for law, values in laws:
        if law not in LAWS:
            raise ConfigurationError(
                f"element law '{law}' is not registered: load the effect file that defines it"
                " (--effects FILE.py, or the node's effects_modules)")
        if len(values) != len(LAWS[law].parameters):
            raise ConfigurationError(
                f"element law '{law}' takes {len(LAWS[law].parameters)} parameters"
                f' {LAWS[law].parameters}, its element gives {len(values)}')
    ids = tuple(sorted({law for law, _ in laws}))
    out = [float(len(laws))]
    for law, values in laws:
        out += [float(ids.index(law)), float(len(values)), *values]
    return ids, out


def _pack(eq_k, eq_kappa, eq_on, c, bonded, br_k, br_kappa, br_b, br_n, hyper,
          law_block=()) -> np.ndarray:
    return np.array(
        [
            len(eq_k),
            len(br_k),
            c,
            1.0 if bonded else 0.0,
            *eq_k,
            *eq_kappa,
            *eq_on,
            *br_k,
            *br_kappa,
            *br_b,
            *br_n,
            len(hyper),
            *(v for block in hyper for v in block),
            *law_block,
        ],
        dtype=float,
    )


def compile_model(
    model: Model, params: ParameterSet, allow_per_area: bool = False, contact: str = 'unilateral'
) -> CompiledModel:
    """Validate ``params`` against ``model`` and build the kernel form.

    ``contact="unilateral"`` (default): the tissue pushes, never pulls; ``"bonded"``: the
    tool is glued to the surface and the force may be negative (grasping, tests).

    ``allow_per_area`` lets a per-m^2 set through (its forces are then N per m^2 of
    surface); the distributed model uses that, a point model must not.

    Raises
    ------
    ParameterError
        Missing, unknown or out-of-range parameters, or a per-area set used as a point model.
    ValueError
        A topology with nonlinear springs that has no parallel form.
    """
    if params.per_area and not allow_per_area:
        raise ParameterError(
            f"parameter set '{params.name}' is per m^2 of surface (N/m^3); use it with the"
            ' distributed model or scale it first: params.scaled_to_area(area_m2)'
        )
    _check_names(model, params)
    direct = _direct_form(model.element, params)
    if direct is None:
        if not model.is_linear:
            raise ConfigurationError(
                f"model '{model.name}' ({describe(model.element)}): exponential springs are"
                ' supported in parallel arrangements of springs, dampers and spring-damper'
                ' branches only, finite-strain springs as equilibrium (parallel) elements only,'
                ' and so are element laws'
            )
        form = foster_form(*impedance(model.element, params))
        direct = _from_foster(form)
    eq_k, eq_kappa, eq_on, c, br_k, br_kappa, br_b, br_n, hyper, laws = direct
    if not eq_k and not br_k and not hyper and not laws and c == 0.0:
        raise ConfigurationError(f"model '{model.name}' has no element that carries force")
    if contact not in ('unilateral', 'bonded'):
        raise ConfigurationError(f"contact = {contact!r}; expected 'unilateral' or 'bonded'")
    law_ids, law_block = _law_blocks(laws)
    vector = _pack(eq_k, eq_kappa, eq_on, c, contact == 'bonded', br_k, br_kappa, br_b, br_n,
                   hyper, law_block)
    return CompiledModel(model, params, vector, len(eq_k), len(br_k), law_ids)


def _from_foster(form: FosterForm):
    eq_k = [form.spring_n_per_m] if form.spring_n_per_m > 0.0 else []
    eq_kappa = [0.0] * len(eq_k)
    nb = form.branch_k_n_per_m.size
    return (
        eq_k,
        eq_kappa,
        [NO_ONSET] * len(eq_k),
        form.damper_ns_per_m,
        list(form.branch_k_n_per_m),
        [0.0] * nb,
        list(form.branch_b_ns_per_m),
        [1.0] * nb,
        [],
        [],
    )


def linear_foster(compiled: CompiledModel) -> FosterForm:
    """Foster form of a compiled linear model (for closed-form responses)."""
    if (
        any(kappa != 0.0 for _, kappa in compiled.equilibrium_springs())
        or any(kappa != 0.0 for _, kappa, _ in compiled.branches())
        or any(on >= 0.0 for on in compiled.equilibrium_onsets())
        or any(n != 1.0 for n in compiled.branch_exponents())
        or compiled.finite_strain_blocks()
        or compiled.law_ids
    ):
        raise ConfigurationError(
            f"model '{compiled.model.name}' is nonlinear: no closed-form response"
        )
    br = compiled.branches()
    return FosterForm(
        compiled.equilibrium_damper_ns_per_m(),
        float(sum(k for k, _ in compiled.equilibrium_springs())),
        np.array([k for k, _, _ in br]),
        np.array([b for _, _, b in br]),
    )
