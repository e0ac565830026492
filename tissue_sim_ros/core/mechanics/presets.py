"""Named model presets and the seed's parameter sets, as data.

Named model presets (seed section 10.6.1, Fig. 10.3-10.4, 10.12) and the seed's
parameter sets (Tables 10.1 and 10.2) as data.

Parameter naming: ``k<i>`` spring stiffness (N/m), ``kappa<i>`` exponent of an
exponential spring (1/m; the seed's k_i in Eq. 10.16-10.18 and Table 10.1), ``b<i>``
damping (N*s/m). Index 0 is the equilibrium (parallel) element, 1, 2, ... the Maxwell
branches, as in the seed.
"""

from __future__ import annotations

import json
from pathlib import Path
import re

from tissue_sim_ros.core.mechanics.elements import (
    Damper,
    FiniteStrainSpring,
    Parallel,
    Series,
    Spring,
)
from tissue_sim_ros.core.mechanics.hyperelastic import LAWS
from tissue_sim_ros.core.mechanics.models import Model, register_parameter_kind, template_parameter
from tissue_sim_ros.core.mechanics.params import parameter_set, ParameterError, ParameterSet
from tissue_sim_ros.errors import ConfigurationError, UnknownNameError


__all__ = [
    'PRESET_NAMES',
    'PARAMETER_SET_NAMES',
    'preset',
    'parameter_set_named',
    'default_parameters',
    'model_for_set',
    'ecoflex_presets',
    'finite_strain',
]

SEED = 'Takacs, Rudas, Haidegger: Models for safe and efficient tool-tissue interactions'
SPECIMEN_AREA_M2 = 400e-6  # A0 = 20 x 20 mm, the seed's reference surface (Eq. 10.11)


def _branch(i: int, nonlinear: bool = False) -> Series:
    return Series(Spring(f'k{i}', f'kappa{i}' if nonlinear else None), Damper(f'b{i}'))


def generalized_maxwell(n_branches: int) -> Model:
    """Equilibrium spring k0 in parallel with ``n_branches`` Maxwell branches."""
    if n_branches < 1:
        raise ConfigurationError(f'generalized-maxwell needs at least 1 branch, got {n_branches}')
    return Model(
        f'generalized-maxwell-{n_branches}',
        Parallel(Spring('k0'), *(_branch(i) for i in range(1, n_branches + 1))),
        f'linear spring k0 parallel to {n_branches} Maxwell branches',
    )


# Finite-strain laws: parameter h_<name> of the database's name (moduli in Pa, exponents -),
# and the block's geometry.
FINITE_STRAIN_PREFIX = 'h_'
for _law in LAWS.values():
    for _i, _name in enumerate(_law.parameters):
        _exponent = _i >= _law.n_moduli
        register_parameter_kind(
            FINITE_STRAIN_PREFIX + _name, '-' if _exponent else 'Pa',
            -100.0 if _exponent else -1e9, 100.0 if _exponent else 1e9,
            'finite-strain law exponent' if _exponent else 'finite-strain law modulus')
register_parameter_kind('A0_m2', 'm^2', 1e-8, 10.0,
                        'loaded area of the finite-strain block (1 for a per-m^2 set)')
register_parameter_kind('H0_m', 'm', 1e-4, 1.0, 'height (thickness) of the finite-strain block')


def finite_strain(law_id: str) -> Model:
    """Return a finite-strain block alone: ``hyperelastic-<law id>`` (elastic; no viscous part)."""
    law_ = LAWS[law_id]
    return Model(
        f'hyperelastic-{law_id}',
        FiniteStrainSpring(law_id, tuple(FINITE_STRAIN_PREFIX + n for n in law_.parameters)),
        f'{law_id} finite-strain block of area A0_m2 and height H0_m: {law_.formula}',
    )


_PRESETS = {
    'kelvin-voigt': Model(
        'kelvin-voigt',
        Parallel(Spring('k0'), Damper('b0')),
        'spring k0 parallel to damper b0 (Eq. 10.3-10.4)',
    ),
    'maxwell': Model('maxwell', _branch(1), 'spring k1 in series with damper b1 (Eq. 10.5)'),
    'sls': Model(
        'sls',
        Parallel(Spring('k0'), _branch(1)),
        'Kelvin / standard linear solid: k0 parallel to Maxwell branch k1-b1 (Eq. 10.6-10.7)',
    ),
    'maxwell-kelvin': Model(
        'maxwell-kelvin',
        Series(Spring('k2'), Damper('b2'), Parallel(Spring('k0'), _branch(1))),
        'Maxwell body k2-b2 in series with a Kelvin (SLS) body k0 | k1-b1 (Eq. 10.8)',
    ),
    'wiechert-linear': Model(
        'wiechert-linear',
        Parallel(Spring('k0'), _branch(1), _branch(2)),
        'linear spring k0 parallel to two Maxwell branches (Eq. 10.9)',
    ),
    'wiechert-nonlinear': Model(
        'wiechert-nonlinear',
        Parallel(Spring('k0', 'kappa0'), _branch(1, True), _branch(2, True)),
        'exponential springs k*x*exp(kappa*|x|), two Maxwell branches (Eq. 10.16-10.18)',
    ),
}

_PRESETS.update({f'hyperelastic-{law_id}': finite_strain(law_id) for law_id in LAWS})

PRESET_NAMES = tuple(_PRESETS) + ('generalized-maxwell-<N>',)


#: functions name -> Model or None that higher layers register (the effect catalog's
#: ``base+effect`` specs): tried in order for a name that is no preset
_RESOLVERS: list = []


def register_model_resolver(resolve) -> None:
    """Make :func:`preset` also know the names ``resolve(name)`` returns a Model for."""
    if resolve not in _RESOLVERS:
        _RESOLVERS.append(resolve)


def preset(name: str) -> Model:
    """Return the preset model ``name``.

    ``generalized-maxwell`` (3 branches) or ``generalized-maxwell-<N>``; a name a registered
    resolver knows (``wiechert-nonlinear+lateral_tension`` once the effect layer is loaded).
    """
    if name in _PRESETS:
        return _PRESETS[name]
    m = re.fullmatch(r'generalized-maxwell(?:-(\d+))?', name)
    if m:
        return generalized_maxwell(int(m.group(1) or 3))
    for resolve in _RESOLVERS:
        model = resolve(name)
        if model is not None:
            return model
    raise UnknownNameError(f"unknown model preset '{name}'; presets: {', '.join(PRESET_NAMES)}")


def _set(name: str, values: dict[str, float], per_area: bool, source: str) -> ParameterSet:
    return parameter_set(
        name,
        (template_parameter(n, v, per_area) for n, v in values.items()),
        per_area=per_area,
        source=source,
    )


_TABLE_10_1_LINEAR = {'k0': 4.86, 'k1': 57.81, 'k2': 53.32, 'b1': 9987.0, 'b2': 10464.0}
_TABLE_10_1_NONLINEAR = {
    'k0': 2.03,
    'k1': 0.438,
    'k2': 0.102,
    'b1': 5073.0,
    'b2': 39.24,
    'kappa0': 909.9,
    'kappa1': 1522.0,
    'kappa2': 81.18,
}
# Table 10.2 as printed: its dampers are ~10x Table 10.1 / A0 (docs/errata.md E3).
_TABLE_10_2 = {
    'k0': 5075.0,
    'k1': 1095.0,
    'k2': 255.0,
    'b1': 127e6,
    'b2': 1.1e6,
    'kappa0': 909.9,
    'kappa1': 1522.0,
    'kappa2': 81.189,
}

_SETS = {
    'takacs-linear': lambda: _set(
        'takacs-linear',
        _TABLE_10_1_LINEAR,
        False,
        f'{SEED}, Table 10.1 (linear), per 20x20 mm specimen',
    ),
    'takacs-nonlinear': lambda: _set(
        'takacs-nonlinear',
        _TABLE_10_1_NONLINEAR,
        False,
        f'{SEED}, Table 10.1 (nonlinear), per 20x20 mm specimen',
    ),
    'takacs-specific': lambda: _set(
        'takacs-specific', _TABLE_10_2, True, f'{SEED}, Table 10.2 as printed, per m^2'
    ),
    'takacs-specific-from-table1': lambda: _set(
        'takacs-specific-from-table1',
        {
            n: v if n.startswith('kappa') else v / SPECIMEN_AREA_M2
            for n, v in _TABLE_10_1_NONLINEAR.items()
        },
        True,
        f'{SEED}, Table 10.1 (nonlinear) divided by A0 = 400 mm^2 (Eq. 10.11-10.12), per m^2',
    ),
}

# Real materials (scripts/fit_presets.py, from the bundled phantom curves): a finite-strain
# law per pure Ecoflex grade, per specimen (the 50 x 30 mm cylinder under a platen) and per
# m^2 of a 30 mm thick block (distributed contact).
ECOFLEX_FILE = Path(__file__).resolve().parent.parent.parent / 'data' / 'presets' / 'ecoflex.json'
_SET_MODELS: dict[str, str] = {}


def ecoflex_presets() -> dict:
    """Return the ``ecoflex-*`` descriptions (law, parameters, fit error, scatter, provenance)."""
    return json.loads(ECOFLEX_FILE.read_text(encoding='utf-8'))


def _ecoflex(name: str, entry: dict, per_area: bool):
    values = entry['parameters_per_m2' if per_area else 'parameters']
    basis = ('per m^2 of a block of thickness H0_m (A0_m2 = 1)' if per_area
             else 'per specimen: the 50 x 30 mm cylinder under a flat platen')
    return lambda: _set(
        name, values, per_area,
        f"{entry['law']} fitted to {entry['phantom']} of the Tissue Phantom Material Database"
        f" (CC BY 4.0), {basis}; S {entry['S_kPa']:.3g} kPa, samples differ by"
        f" {entry['sample_scale_cv_percent']:.2g} % (CV); viscous part {entry['viscous']}")


for _name, _entry in ecoflex_presets().items():
    for _suffix, _per_area in (('', False), ('-per-m2', True)):
        _SETS[_name + _suffix] = _ecoflex(_name + _suffix, _entry, _per_area)
        _SET_MODELS[_name + _suffix] = _entry['model']

PARAMETER_SET_NAMES = tuple(_SETS)

# Which set a preset uses when none is given.
_DEFAULT_SET = {'wiechert-linear': 'takacs-linear', 'wiechert-nonlinear': 'takacs-nonlinear'}
for _set_name, _model in _SET_MODELS.items():
    if not _set_name.endswith('-per-m2'):
        _DEFAULT_SET.setdefault(_model, _set_name)


def model_for_set(name: str, default: str | None = None) -> str | None:
    """Return the model preset a named parameter set is made for (``ecoflex-*``), else default."""
    return _SET_MODELS.get(name, default)


def parameter_set_named(name: str) -> ParameterSet:
    """Return the named parameter set.

    One of (``takacs-linear``, ``takacs-nonlinear``, ``takacs-specific``, ...).
    """
    try:
        return _SETS[name]()
    except KeyError:
        raise ParameterError(
            f"unknown parameter set '{name}'; sets: {', '.join(PARAMETER_SET_NAMES)}"
        ) from None


def default_parameters(model: Model) -> ParameterSet:
    """Sensible values for any preset: the seed's set where one fits, else soft-tissue scale.

    The generic values (k ~ 50 N/m, b ~ 1e3 N*s/m, kappa ~ 500 1/m) give forces of order
    1 N at a few mm on a 20x20 mm specimen, like Table 10.1.
    """
    if model.name in _DEFAULT_SET:
        return parameter_set_named(_DEFAULT_SET[model.name])
    if model.name.startswith('hyperelastic-'):
        raise ParameterError(
            f"no default parameters for '{model.name}'; the real-material sets are "
            + ', '.join(f'{s} ({m})' for s, m in _SET_MODELS.items() if not s.endswith('-per-m2'))
            + '; fit another law with `tissue-sim materials`')
    values = {}
    for i, n in enumerate(model.parameter_names):
        if n.startswith('kappa'):
            values[n] = 500.0
        elif n.startswith('k'):
            values[n] = 20.0 if n == 'k0' else 50.0
        else:
            # spread branch time constants over decades so branches are distinguishable
            idx = int(n[1:] or 1)
            values[n] = 50.0 * 10.0 ** (idx - 1) * 10.0
    return _set(f'{model.name}-default', values, False, 'generic soft-tissue scale defaults')
