"""The effect catalog: named physical extensions of a model.

The effect catalog: named physical extensions of a model, composable, each with its
explanation, the residual signature it explains and a literature pointer.

An effect either transforms the element tree (structural: new or changed elements the
kernel integrates) or wraps the simulation (input shift, parameter scaling per loading,
output filter, sensor offset). The diagnosis engine only uses this interface:
``EFFECTS[id].applicable(spec)`` and ``ModelSpec(base, effects).build()``.

An effect may come in *forms*, written ``id:form`` in a spec: ``finite_strain:ogden-2``
replaces the equilibrium spring by the Ogden-2 law on the specimen's geometry (the 11
finite-strain laws are alternative forms of stiffening; the evidence picks one).
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
import re
from typing import Callable

import numpy as np

from tissue_sim_ros.core.io.experiment import Experiment
from tissue_sim_ros.core.mechanics import kernels
from tissue_sim_ros.core.mechanics.elements import (
    Damper,
    Element,
    finite_strain_springs,
    FiniteStrainSpring,
    OnsetSpring,
    Parallel,
    Series,
    Spring,
)
from tissue_sim_ros.core.mechanics.hyperelastic import LAWS
from tissue_sim_ros.core.mechanics.models import (
    compile_model,
    Model,
    register_parameter_kind,
    template_parameter,
)
from tissue_sim_ros.core.mechanics.params import parameter_set, ParameterError, ParameterSet
from tissue_sim_ros.core.mechanics.presets import FINITE_STRAIN_PREFIX, preset
from tissue_sim_ros.errors import ConfigurationError, UnknownNameError


__all__ = ['Effect', 'EFFECTS', 'EFFECT_IDS', 'ModelSpec', 'BuiltModel', 'split_effect',
           'effect_of']

# The wrapper effects' parameters (unit, lower, upper, description).
for _name, _kind in {
    'damage': (
        '-',
        0.0,
        0.95,
        'stiffness lost per earlier loading of the same specimen (fraction)',
    ),
    'offset': ('m', -0.01, 0.01, 'surface position error: contact starts at depth = offset'),
    'tau_sensor': ('s', 1e-4, 5.0, 'time constant of the force sensor (of each stage)'),
    'bias': ('N', -1000.0, 1000.0, 'force sensor offset'),
    'bias_rate': ('N/s', -10.0, 10.0, 'force sensor drift (offset change per second of an'
                  ' experiment)'),
    **{f'sscale{_i}': ('-', 0.2, 5.0, f'stiffness of specimen {_i} relative to the first')
       for _i in range(2, 65)},
}.items():
    register_parameter_kind(_name, *_kind)


@dataclass(frozen=True)
class Effect:
    """One catalog entry.

    Attributes
    ----------
    id : str
        Stable identifier (used in JSON and on the command line).
    title, physics, signature, literature : str
        What it is, why tissue does it, what it leaves in the residual, where to read.
    kind : str
        ``structural`` (changes the element tree) or ``wrapper`` (acts around the simulation).
    """

    id: str  # noqa: A003 - EFFECTS[id], the catalog's key
    title: str
    physics: str
    signature: str
    literature: str
    kind: str
    applicable: Callable[['ModelSpec'], bool] = field(repr=False, compare=False)
    forms: tuple = ()
    default_form: str = ''


def _springs(e: Element) -> list[Spring]:
    if isinstance(e, Spring):
        return [e]
    if isinstance(e, (Parallel, Series)):
        return [s for c in e.children for s in _springs(c)]
    return []


def _children(e: Element) -> tuple:
    return e.children if isinstance(e, Parallel) else (e,)


def _branches(e: Element) -> list[Series]:
    return [c for c in _children(e) if isinstance(c, Series)]


def _has_equilibrium_spring(e: Element) -> bool:
    return any(isinstance(c, Spring) for c in _children(e))


def _map(e: Element, fn) -> Element:
    e = fn(e)
    if isinstance(e, Parallel):
        return Parallel(*(_map(c, fn) for c in e.children))
    if isinstance(e, Series):
        return Series(*(_map(c, fn) for c in e.children))
    return e


def _progressive(e: Element) -> Element:
    return _map(
        e, lambda x: Spring(x.k, 'kappa' + x.k[1:]) if isinstance(x, Spring) and x.is_linear else x
    )


def _extra_branch(e: Element) -> Element:
    used = [int(m.group(1)) for s in _springs(e) if (m := re.fullmatch(r'k(\d+)', s.k))]
    i = max(used, default=0) + 1
    nonlinear = any(not s.is_linear for s in _springs(e))
    br = Series(Spring(f'k{i}', f'kappa{i}' if nonlinear else None), Damper(f'b{i}'))
    return Parallel(*_children(e), br)


def _residual_stress(e: Element) -> Element:
    nonlinear = any(not s.is_linear for s in _springs(e))
    return Parallel(Spring('k0', 'kappa0' if nonlinear else None), *_children(e))


def _lateral(e: Element) -> Element:
    return Parallel(*_children(e), OnsetSpring('klat', 'xlat'))


def _rate(e: Element) -> Element:
    return _map(
        e, lambda x: Damper(x.b, 'nrate') if isinstance(x, Damper) and x.exponent is None else x
    )


def _finite_strain(e: Element, law_id: str) -> Element:
    """Replace the linear equilibrium spring by the finite-strain law ``law_id``."""
    law_ = LAWS[law_id]
    block = FiniteStrainSpring(law_id, tuple(FINITE_STRAIN_PREFIX + n for n in law_.parameters))
    children = list(_children(e))
    i = next(j for j, c in enumerate(children) if isinstance(c, Spring) and c.is_linear)
    children[i] = block
    return Parallel(*children) if len(children) > 1 else block


def _has_linear_equilibrium_spring(e: Element) -> bool:
    return (any(isinstance(c, Spring) and c.is_linear for c in _children(e))
            and not finite_strain_springs(e))


# structural effects with forms: id -> transform(element, form)
STRUCTURAL_FORMS: dict[str, Callable[[Element, str], Element]] = {
    'finite_strain': _finite_strain,
}

STRUCTURAL: dict[str, Callable[[Element], Element]] = {
    'progressive_stiffness': _progressive,
    'extra_relaxation': _extra_branch,
    'residual_stress': _residual_stress,
    'lateral_tension': _lateral,
    'rate_dependent_damping': _rate,
}


ANY_FORM = '*'  # a form made from the data (specimen_stiffness: the specimens' names)


def _tree(spec: 'ModelSpec') -> Element:
    return spec.build().model.element


_LIT = 'Takacs, Rudas, Haidegger (seed chapter)'
EFFECTS: dict[str, Effect] = {
    e.id: e
    for e in [
        Effect(
            'progressive_stiffness',
            'Progressive (exponential) stiffness',
            'Collagen fibres are recruited as tissue is compressed, so stiffness grows with depth;'
            ' springs become k x exp(kappa |x|) (seed Eq. 10.16).',
            'Convex force-depth residual: the linear model is too stiff at small depth and too'
            ' soft at large depth, on every loading rate.',
            f'{_LIT}, Eq. 10.14-10.18; Fung, Biomechanics (1993), ch. 7.',
            'structural',
            lambda s: any(sp.is_linear for sp in _springs(_tree(s))),
        ),
        Effect(
            'extra_relaxation',
            'One more relaxation time (Maxwell branch)',
            'Tissue relaxes over several time scales (fluid flow, fibre reorientation); one more'
            ' spring-damper branch adds a time constant.',
            'Residual during holds that decays with a time constant the model lacks: a systematic'
            ' hump early in relaxation, opposite sign later.',
            f'{_LIT}, section 10.6.1 (generalized Maxwell); Fung (1993), quasi-linear'
            ' viscoelasticity.',
            'structural',
            lambda s: len(_branches(_tree(s))) < 5,
        ),
        Effect(
            'residual_stress',
            'Residual stress (equilibrium spring)',
            'A fully relaxed tissue still carries load; without a spring to ground the force'
            ' relaxes to zero.',
            'Force decays to zero in the model but not in the data: growing negative residual late'
            ' in holds.',
            f'{_LIT}, section 10.6.1 (Maxwell vs Kelvin).',
            'structural',
            lambda s: not _has_equilibrium_spring(_tree(s)),
        ),
        Effect(
            'lateral_tension',
            'Lateral tension beyond an onset depth',
            'At large indentation the surrounding surface is stretched; membrane tension adds'
            ' force that sets in at a depth (seed Fig. 10.15, region B); modelled as k_lat (x -'
            ' x_lat)^2 beyond x_lat.',
            'Residual near zero at small depth, then a steep positive residual beyond one depth,'
            ' on every rate.',
            f'{_LIT}, Fig. 10.15 and section 10.7.2.',
            'structural',
            lambda s: not any(isinstance(c, OnsetSpring) for c in _children(_tree(s))),
        ),
        Effect(
            'damage_softening',
            'Damage softening between loadings',
            'Repeated loading of a specimen breaks structure (Mullins-like softening): each'
            ' loading of the same specimen is softer by (1 - D)^n for its n-th earlier'
            ' loading; form stiffness (default): the springs soften, the dampers do not;'
            ' form force: springs and dampers alike, i.e. the whole force; form mullins:'
            ' the springs soften by 1 - D m/M, m the deepest earlier loading of the'
            ' specimen and M its deepest loading in the data (softening set by the largest'
            ' strain seen before, not by how often it was loaded).',
            'Residual whose sign changes with the loading order within a specimen: early loadings'
            ' too soft, later ones too stiff.',
            f'{_LIT}, section 10.6.2 (relaxation decreased in repeated tests); Mullins (1969).',
            'wrapper',
            lambda s: 'damage_softening' not in s.kinds,
            ('stiffness', 'force', 'mullins'),
            'stiffness',
        ),
        Effect(
            'specimen_stiffness',
            'Specimens that differ in stiffness',
            'Samples of one material are never identical (cast, cure, geometry, temperature):'
            ' each specimen has its own factor on every stiffness and damping (the first is'
            ' the reference), which scales its force; written specimen_stiffness:NAME1,NAME2,'
            '... with the specimens in the data.',
            'Residual of one sign on every loading of one specimen and of the other sign on'
            ' another, growing with the force.',
            'Any characterisation with more than one sample; Dawood et al. (2026) (A and B'
            ' samples of each phantom).',
            'wrapper',
            lambda s: 'specimen_stiffness' not in s.kinds,
            (ANY_FORM,),
        ),
        Effect(
            'contact_offset',
            'Unknown surface position (contact offset)',
            'The zero of the depth axis is not the tissue surface: contact starts later (or'
            ' earlier) than recorded, so the force is zero until depth reaches the offset.',
            'Residual concentrated at the start of every loading (toe region): model force rises'
            ' too early.',
            'Any indentation protocol with a pre-contact approach (seed: indenter started 1 mm'
            ' above).',
            'wrapper',
            lambda s: 'contact_offset' not in s.effects,
        ),
        Effect(
            'sensor_lag',
            'Force-sensor dynamics (first or second order)',
            'Force sensors and their filters low-pass the force: form first (default) a'
            ' first-order lag with time constant tau (tau df/dt = F - f); form second a'
            " critically damped second-order one, two such lags in series (tau^2 f'' +"
            " 2 tau f' + f = F).",
            'Residual after fast changes (steps, reversals): measured force lags the model, sign'
            ' following the rate of change.',
            'ATI Nano17 / DAQ filter documentation; any F/T sensor datasheet.',
            'wrapper',
            lambda s: 'sensor_lag' not in s.kinds,
            ('first', 'second'),
            'first',
        ),
        Effect(
            'force_bias',
            'Force-sensor offset',
            'An unzeroed or drifting sensor adds a force: form constant (default) an offset;'
            " form drift an offset plus a drift linear in each experiment's time (tared at"
            ' its start, drifting from there: bias + bias_rate t).',
            'Constant residual, also where the tool is out of contact (drift: growing with'
            ' time in every experiment).',
            'F/T sensor practice: tare before each experiment; thermal drift of strain gauges.',
            'wrapper',
            lambda s: 'force_bias' not in s.kinds,
            ('constant', 'drift'),
            'constant',
        ),
        Effect(
            'finite_strain',
            'Finite-strain (hyperelastic) stiffening law',
            'At tens of percent strain a soft solid stiffens by its geometry and its network'
            ' (incompressible, F = A0 sigma_eng(1 - d/H0)); each strain-energy law (Neo-Hookean,'
            ' Mooney-Rivlin, Yeoh, Ogden, Veronda-Westmann, Humphrey) is a form of this'
            " stiffening, written in the specimen's own area and height.",
            'Convex force-depth residual growing with strain on every loading, like'
            " progressive stiffness; the law that fits it names the material's kind of"
            ' stiffening.',
            'Ogden (1972); Yeoh (1993); Dawood et al. (2026), Tissue Phantom Material Database.',
            'structural',
            lambda s: _has_linear_equilibrium_spring(_tree(s)),
            tuple(LAWS),
        ),
        Effect(
            'rate_dependent_damping',
            'Rate-dependent (power-law) damping',
            'Tissue viscosity is shear-thinning: dashpot force grows like |v|^n with n < 1, not'
            ' linearly.',
            'Rate-dependent residual: the model is too soft at one loading rate and too stiff at'
            ' another.',
            'Kohandel et al. (2005), power-law viscoelasticity of soft tissue; Fung (1993).',
            'structural',
            lambda s: (
                bool(_branches(_tree(s)))
                and not any(
                    isinstance(x, Damper) and x.exponent
                    for b in _branches(_tree(s))
                    for x in b.children
                )
            ),
        ),
    ]
}
EFFECT_IDS = tuple(EFFECTS)


def split_effect(effect: str) -> tuple[str, str]:
    """``"finite_strain:ogden-2"`` -> ``("finite_strain", "ogden-2")``; no form -> ``""``."""
    base, _, form = effect.partition(':')
    return base, form


def form_of(effect: str) -> str:
    """Return the form of an effect id, the catalog's default form where none is written."""
    kind, form = split_effect(effect)
    return form or EFFECTS[kind].default_form


def effect_of(effect: str) -> Effect:
    """Return the catalog entry of an effect id, with or without its form."""
    return EFFECTS[split_effect(effect)[0]]


WRAPPERS = {
    'damage_softening': 'damage',
    'contact_offset': 'offset',
    'sensor_lag': 'tau_sensor',
    'force_bias': 'bias',
}


def _wrapper_parameters(kind: str, form: str) -> tuple[str, ...]:
    """Return the parameters a wrapper effect of this form adds."""
    if kind == 'specimen_stiffness':  # a factor per specimen but the first
        return tuple(f'sscale{i}' for i in range(2, len(form.split(',')) + 1))
    if kind == 'force_bias' and form == 'drift':
        return ('bias', 'bias_rate')
    return (WRAPPERS[kind],)


def _is_stiffness(name: str) -> bool:
    """Return true for parameters a stiffness scale multiplies: k*, finite-strain moduli."""
    if name.startswith('k') and not name.startswith('kappa'):
        return True
    return (name.startswith(FINITE_STRAIN_PREFIX)
            and template_parameter(name, 1.0, False).unit == 'Pa')


def _deepest_earlier(experiments: list[Experiment]) -> list[float]:
    """Return, per experiment, the deepest earlier loading of its specimen over its deepest.

    Earlier: a smaller ``index_in_specimen`` among the experiments given (the first loading
    has 0); deepest: the largest depth of any of the specimen's loadings given (m/m).
    """
    deepest: dict = {}
    for e in experiments:
        deepest[e.specimen] = max(deepest.get(e.specimen, 0.0), float(np.max(e.depth_m)))
    out = []
    for e in experiments:
        m = max((float(np.max(o.depth_m)) for o in experiments
                 if o.specimen == e.specimen and o.index_in_specimen < e.index_in_specimen),
                default=0.0)
        out.append(m / deepest[e.specimen] if deepest[e.specimen] > 0 else 0.0)
    return out


@dataclass(frozen=True)
class BuiltModel:
    """A spec turned into an element tree plus the wrapper effects around it."""

    spec: 'ModelSpec'
    model: Model
    wrappers: tuple[str, ...]

    @property
    def parameter_names(self) -> tuple[str, ...]:
        return self.model.parameter_names + tuple(
            n for w in self.wrappers for n in _wrapper_parameters(*split_effect(w)))

    def specimen_scales(self, values: dict) -> dict:
        """``{specimen: force factor}`` of the specimen_stiffness effect (first = 1)."""
        for w in self.wrappers:
            base, form = split_effect(w)
            if base == 'specimen_stiffness':
                names = form.split(',')
                return {n: 1.0 if i == 0 else values[f'sscale{i + 1}']
                        for i, n in enumerate(names)}
        return {}

    def split(self, params: ParameterSet) -> tuple[ParameterSet, dict]:
        """(tree parameters, wrapper values)."""
        tree_names = set(self.model.parameter_names)
        tree = parameter_set(params.name, [p for p in params if p.name in tree_names])
        wrap = {p.name: p.value for p in params if p.name not in tree_names}
        return tree, wrap

    def simulate(
        self, params: ParameterSet, experiments: list[Experiment], max_step_s: float = 5e-3
    ) -> list[np.ndarray]:
        """Model force (N) at each experiment's samples, every effect applied."""
        tree, wrap = self.split(params)
        out = []
        damage = wrap.get('damage', 0.0)
        base_values = tree.values()
        specimen_scale = self.specimen_scales(wrap)
        forms = {split_effect(w)[0]: form_of(w) for w in self.wrappers}
        damage_form, lag_form = forms.get('damage_softening'), forms.get('sensor_lag')
        compiled_cache = {}
        earlier = _deepest_earlier(experiments) if damage_form == 'mullins' else None
        for i, ex in enumerate(experiments):
            n = ex.index_in_specimen if damage_form else 0
            force_scale = (1.0 - damage) ** n if damage_form == 'force' else 1.0
            scale = (1.0 - damage) ** n if damage_form == 'stiffness' else 1.0
            if earlier is not None:
                scale = 1.0 - damage * earlier[i]
            if scale not in compiled_cache:
                vals = {
                    k: v * scale if _is_stiffness(k) else v for k, v in base_values.items()
                }
                compiled_cache[scale] = compile_model(
                    self.model, tree.with_values(vals) if scale != 1.0 else tree
                )
            p = compiled_cache[scale].vector
            depth = ex.depth_m - wrap.get('offset', 0.0)
            f = np.empty(ex.time_s.size)
            surface = np.empty(ex.time_s.size)
            contact = np.empty(ex.time_s.size)
            kernels.simulate_history(p, ex.time_s, depth, max_step_s, f, surface, contact)
            if lag_form:
                f = kernels.first_order_lag(ex.time_s, f, wrap['tau_sensor'])
                if lag_form == 'second':
                    f = kernels.first_order_lag(ex.time_s, f, wrap['tau_sensor'])
            # a specimen factor scales every stiffness and damping alike (area, or a uniform
            # modulus change): exactly the force, for any model in parallel form
            bias = wrap.get('bias', 0.0) + wrap.get('bias_rate', 0.0) * (ex.time_s - ex.time_s[0])
            out.append(f * specimen_scale.get(ex.specimen, 1.0) * force_scale + bias)
        return out


@dataclass(frozen=True)
class ModelSpec:
    """A base preset plus effects.

    E.g. ``ModelSpec("wiechert-linear", ("progressive_stiffness",))``.
    """

    base: str
    effects: tuple[str, ...] = ()

    def __post_init__(self) -> None:
        unknown = [e for e in self.effects if split_effect(e)[0] not in EFFECTS]
        if unknown:
            raise UnknownNameError(
                f'unknown effect(s) {unknown}; catalog: {", ".join(EFFECT_IDS)}'
            )
        for e in self.effects:
            base, form = split_effect(e)
            forms = EFFECTS[base].forms
            if form == '' and EFFECTS[base].default_form:
                continue
            if forms and form not in forms and not (forms == (ANY_FORM,) and form):
                raise UnknownNameError(
                    (f'effect {e!r}: unknown form {form!r} of {base}' if form
                     else f'effect {e!r}: {base} needs a form')
                    + f'; write {base}:FORM with FORM one of {", ".join(forms)}')
            if form and not forms:
                raise ConfigurationError(f'effect {e!r}: {base} has no forms')
        if len(self.kinds) != len(self.effects):
            raise ConfigurationError(f'effect listed twice in {self.effects}')
        preset(self.base)  # raises for an unknown preset

    @property
    def name(self) -> str:
        return self.base + ''.join(f'+{e}' for e in self.effects)

    @property
    def kinds(self) -> frozenset:
        """Return the catalog ids of the effects, without their forms."""
        return frozenset(split_effect(e)[0] for e in self.effects)

    @classmethod
    def from_yaml(cls, path) -> 'ModelSpec':
        """``model: PRESET`` and ``effects: [ID, ...]`` from a YAML file (one line per effect)."""
        import yaml

        try:
            doc = yaml.safe_load(open(path, encoding='utf-8')) or {}
        except (OSError, yaml.YAMLError) as exc:
            raise ConfigurationError(f'{path}: cannot read model spec: {exc}') from None
        if not isinstance(doc, dict) or 'model' not in doc:
            raise ConfigurationError(
                f"{path}: expected 'model: PRESET' and optionally 'effects: [ID, ...]'"
            )
        effects = doc.get('effects') or []
        if not isinstance(effects, list):
            raise ConfigurationError(f"{path}: 'effects' must be a list of effect ids")
        return cls(str(doc['model']), tuple(str(e) for e in effects))

    def plus(self, effect: str) -> 'ModelSpec':
        if split_effect(effect)[0] in self.kinds:
            raise ConfigurationError(f'effect {effect!r} is already in {self.name}')
        return replace(self, effects=self.effects + (effect,))

    def build(self) -> BuiltModel:
        element = preset(self.base).element
        wrappers = []
        for e in self.effects:
            base, form = split_effect(e)
            if base in STRUCTURAL_FORMS:
                element = STRUCTURAL_FORMS[base](element, form)
            elif e in STRUCTURAL:
                element = STRUCTURAL[e](element)
            else:
                wrappers.append(e)
        return BuiltModel(
            self,
            Model(
                self.name, element, f'{self.base} with {", ".join(self.effects) or "no effects"}'
            ),
            tuple(wrappers),
        )


def parameters_for(built: BuiltModel, values: dict, name: str = '') -> ParameterSet:
    """Return a ParameterSet of the built model's names from plain values (units by name)."""
    missing = [n for n in built.parameter_names if n not in values]
    if missing:
        raise ParameterError(f'values missing for {missing} of {built.spec.name}')
    return parameter_set(
        name or built.spec.name,
        [template_parameter(n, float(values[n]), False) for n in built.parameter_names],
    )
