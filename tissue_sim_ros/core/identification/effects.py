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

from dataclasses import dataclass, replace
from functools import cached_property
import re

import numpy as np

from tissue_sim_ros.core.identification.effect_api import (
    Effect,
    EffectParameter,
    EFFECTS,
    register_effect,
    WrapContext,
    Wrapper,
)
from tissue_sim_ros.core.identification.force_memo import FORCE_MEMO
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
    parameter_kind,
    template_parameter,
)
from tissue_sim_ros.core.mechanics.params import parameter_set, ParameterError, ParameterSet
from tissue_sim_ros.core.mechanics.presets import (
    FINITE_STRAIN_PREFIX,
    preset,
    register_model_resolver,
)
from tissue_sim_ros.core.runtime.engines import register_stage_resolver
from tissue_sim_ros.errors import ConfigurationError, UnknownNameError


__all__ = ['Effect', 'EFFECTS', 'EFFECT_IDS', 'ModelSpec', 'BuiltModel', 'split_effect',
           'effect_of', 'catalog_ids']


def _element_parameter(name: str, start) -> EffectParameter:
    """Return an element parameter the mechanics layer names (klat, xlat, nrate), declared."""
    unit, lower, upper, description = parameter_kind(name)
    return EffectParameter(name, unit, lower, upper, start, description)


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


ANY_FORM = '*'  # a form made from the data (specimen_stiffness: the specimens' names)


def _tree(spec: 'ModelSpec') -> Element:
    return spec.build().model.element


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


def _damage_count(ctx: WrapContext) -> int:
    return ctx.experiment.index_in_specimen


def _damage_stiffness_scale(ctx: WrapContext) -> float:
    """Stiffness factor of damage_softening's stiffness and mullins forms (force: 1)."""
    damage = ctx.values['damage']
    if ctx.form == 'stiffness':
        return (1.0 - damage) ** _damage_count(ctx)
    if ctx.form == 'mullins':
        if 'damage_softening' not in ctx.cache:  # once per simulation, not per experiment
            ctx.cache['damage_softening'] = _deepest_earlier(ctx.experiments)
        return 1.0 - damage * ctx.cache['damage_softening'][ctx.index]
    return 1.0


def _damage_force(force_N: np.ndarray, ctx: WrapContext) -> np.ndarray:
    """Force factor of damage_softening's force form (the others: unchanged)."""
    if ctx.form != 'force':
        return force_N
    return force_N * (1.0 - ctx.values['damage']) ** _damage_count(ctx)


def _specimen_force(force_N: np.ndarray, ctx: WrapContext) -> np.ndarray:
    # a specimen factor scales every stiffness and damping alike (area, or a uniform
    # modulus change): exactly the force, for any model in parallel form
    names = ctx.form.split(',')
    i = names.index(ctx.experiment.specimen) if ctx.experiment.specimen in names else 0
    return force_N * (1.0 if i == 0 else ctx.values[f'sscale{i + 1}'])


def _offset_depth(depth_m: np.ndarray, ctx: WrapContext) -> np.ndarray:
    return depth_m - ctx.values['offset']


def _lagged_force(force_N: np.ndarray, ctx: WrapContext) -> np.ndarray:
    t, tau = ctx.experiment.time_s, ctx.values['tau_sensor']
    f = kernels.first_order_lag(t, force_N, tau)
    return kernels.first_order_lag(t, f, tau) if ctx.form == 'second' else f


def _biased_force(force_N: np.ndarray, ctx: WrapContext) -> np.ndarray:
    if ctx.form == 'drift':
        t = ctx.experiment.time_s
        return force_N + (ctx.values['bias'] + ctx.values['bias_rate'] * (t - t[0]))
    return force_N + ctx.values['bias']


def _specimen_candidates(spec, experiments, workers: int = 1) -> list[str]:
    """``specimen_stiffness:NAME1,NAME2,...`` with the data's specimens (2 to 64 of them)."""
    from tissue_sim_ros.core.identification.diagnosis import MAX_SPECIMENS

    specimens = sorted({e.specimen for e in experiments})
    return ([f'specimen_stiffness:{",".join(specimens)}']
            if 1 < len(specimens) <= MAX_SPECIMENS else [])


def _finite_strain_candidates(spec, experiments, workers: int = 1) -> list[str]:
    """Return the laws the data rank best (diagnosis.finite_strain_forms: short fits)."""
    from tissue_sim_ros.core.identification.diagnosis import finite_strain_forms

    return finite_strain_forms(experiments, spec=spec, workers=workers)


_LIT = 'Takacs, Rudas, Haidegger (seed chapter)'
_CATALOG = [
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
            transform=lambda e, form: _progressive(e),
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
            transform=lambda e, form: _extra_branch(e),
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
            transform=lambda e, form: _residual_stress(e),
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
            transform=lambda e, form: _lateral(e),
            parameters=(
                _element_parameter('klat', lambda d: 0.5 * d.peak_force_N
                                   / (0.3 * d.peak_depth_m) ** 2),
                _element_parameter('xlat', lambda d: 0.6 * d.peak_depth_m),
            ),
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
            parameters=(EffectParameter(
                'damage', '-', 0.0, 0.95, 0.05,
                'stiffness lost per earlier loading of the same specimen (fraction)'),),
            wrapper=Wrapper(stiffness_scale=_damage_stiffness_scale, force=_damage_force,
                            order=30.0),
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
            parameters=tuple(
                EffectParameter(f'sscale{i}', '-', 0.2, 5.0, 1.0,
                                f'stiffness of specimen {i} relative to the first')
                for i in range(2, 65)),
            candidate_forms=_specimen_candidates,
            # a factor per specimen but the first
            parameters_of_form=lambda form: tuple(
                f'sscale{i}' for i in range(2, len(form.split(',')) + 1)),
            wrapper=Wrapper(force=_specimen_force, order=20.0),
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
            parameters=(EffectParameter(
                'offset', 'm', -0.01, 0.01, 0.0,
                'surface position error: contact starts at depth = offset'),),
            wrapper=Wrapper(depth=_offset_depth),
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
            parameters=(EffectParameter(
                'tau_sensor', 's', 1e-4, 5.0, 0.02,
                'time constant of the force sensor (of each stage)'),),
            wrapper=Wrapper(force=_lagged_force, order=10.0),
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
            parameters=(
                EffectParameter('bias', 'N', -1000.0, 1000.0, 0.0, 'force sensor offset'),
                EffectParameter('bias_rate', 'N/s', -10.0, 10.0, 0.0,
                                'force sensor drift (offset change per second of an'
                                ' experiment)'),
            ),
            parameters_of_form=lambda form: ('bias', 'bias_rate') if form == 'drift' else
            ('bias',),
            wrapper=Wrapper(force=_biased_force, order=40.0),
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
            transform=_finite_strain,
            candidate_forms=_finite_strain_candidates,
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
            transform=lambda e, form: _rate(e),
            parameters=(_element_parameter('nrate', 0.8),),
        ),
]
for _effect in _CATALOG:
    register_effect(_effect)
#: the catalog's ids (user effects registered later are in EFFECTS, not here)
EFFECT_IDS = tuple(EFFECTS)


def catalog_ids() -> tuple[str, ...]:
    """Return every registered effect id, the catalog's first, then the users' in order."""
    return tuple(EFFECTS)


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


@dataclass(frozen=True)
class BuiltModel:
    """A spec turned into an element tree plus the wrapper effects around it."""

    spec: 'ModelSpec'
    model: Model
    wrappers: tuple[str, ...]

    @cached_property
    def parameter_names(self) -> tuple[str, ...]:
        return self.model.parameter_names + tuple(
            n for w in self.wrappers for n in effect_of(w).wrapper_parameters(form_of(w)))

    @cached_property
    def _tree_names(self) -> frozenset[str]:
        return frozenset(self.model.parameter_names)

    def split(self, params: ParameterSet) -> tuple[ParameterSet, dict]:
        """(tree parameters, wrapper values)."""
        tree_names = self._tree_names
        tree = params.subset(tree_names)
        wrap = {p.name: p.value for p in params if p.name not in tree_names}
        return tree, wrap

    def simulate(
        self, params: ParameterSet, experiments: list[Experiment], max_step_s: float = 5e-3
    ) -> list[np.ndarray]:
        """Model force (N) at each experiment's samples, every effect applied."""
        tree, wrap = self.split(params)
        out = []
        base_values = tree.values()
        values = {**base_values, **wrap}
        hooks = [(effect_of(w).wrapper, form_of(w)) for w in self.wrappers]
        forces = sorted((h for h in hooks if h[0].force), key=lambda h: h[0].order)
        compiled_cache, shared = {}, {}
        for i, ex in enumerate(experiments):
            ctxs = {form: WrapContext(values, form, ex, i, experiments, shared)
                    for _, form in hooks}
            scale = 1.0
            for w, form in hooks:
                if w.stiffness_scale:
                    scale *= float(w.stiffness_scale(ctxs[form]))
            if scale not in compiled_cache:
                scaled = tree.with_values({
                    k: v * scale for k, v in base_values.items() if _is_stiffness(k)
                }) if scale != 1.0 else tree
                compiled_cache[scale] = compile_model(self.model, scaled)
            p = compiled_cache[scale].vector
            family = compiled_cache[scale].kernels
            depth = ex.depth_m
            for w, form in hooks:
                if w.depth:
                    depth = w.depth(depth, ctxs[form])
            f = FORCE_MEMO.force(family, p, ex.time_s, np.ascontiguousarray(depth, dtype=float),
                                 max_step_s)
            for w, form in forces:  # lowest order first: the tissue's force, then the sensor's
                f = w.force(f, ctxs[form])
            out.append(f)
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
                f'unknown effect(s) {unknown}; registered: {", ".join(EFFECTS)} (a user'
                " effect is loaded with --effects FILE.py, or the node's effects_modules)"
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

    @classmethod
    def parse(cls, name: str) -> 'ModelSpec':
        """``"wiechert-nonlinear+lateral_tension+sensor_lag"`` -> the ModelSpec (its ``name``)."""
        base, *effects = name.split('+')
        return cls(base, tuple(effects))

    def plus(self, effect: str) -> 'ModelSpec':
        if split_effect(effect)[0] in self.kinds:
            raise ConfigurationError(f'effect {effect!r} is already in {self.name}')
        return replace(self, effects=self.effects + (effect,))

    def build(self) -> BuiltModel:
        element = preset(self.base).element
        wrappers = []
        for e in self.effects:
            base, form = split_effect(e)
            effect = EFFECTS[base]
            if effect.kind in ('structural', 'element_law'):
                element = effect.apply(element, form)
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


def loop_model(name: str) -> Model | None:
    """Return the element tree of a ``base+effect...`` spec for the 1 kHz loop, or None.

    None for a name without ``+``. Registered with the presets, so that ``preset(name)``
    (tissue_force_node, replay) knows specs of structural, element-law and wrapper effects;
    a wrapper's per-step update runs after the tree as an output stage (:func:`loop_stages`).

    Raises
    ------
    ConfigurationError
        The spec has a wrapper effect without a per-step update (``Wrapper(step=...)``).
    """
    if '+' not in name:
        return None
    built = ModelSpec.parse(name).build()
    offline = [w for w in built.wrappers if effect_of(w).wrapper.step is None]
    if offline:
        raise ConfigurationError(
            f'model {name!r}: {", ".join(offline)} act on the force history only (wrapper'
            ' effects without a per-step update): fit, diagnose and simulate take them; the'
            ' 1 kHz loop takes structural effects, element laws and wrappers given'
            ' Wrapper(step=StepUpdate(...))')
    return built.model


def loop_stages(name: str, values: dict, step_s: float) -> list | None:
    """Return the output stages of a spec's wrappers for the 1 kHz loop (their order), or None.

    Registered with the runtime's engines (:func:`~tissue_sim_ros.core.runtime.engines.
    point_engine`); None for a name without ``+`` or without wrappers.
    """
    if '+' not in name:
        return None
    built = ModelSpec.parse(name).build()
    if not built.wrappers:
        return None
    from tissue_sim_ros.core.identification.effect_api import UpdateStage

    ordered = sorted(built.wrappers, key=lambda w: effect_of(w).wrapper.order)
    return [UpdateStage(effect_of(w), values, form_of(w), step_s) for w in ordered]


def loop_parameter_names(model: Model) -> tuple[str, ...]:
    """Return every parameter a loop model takes: its tree's and its wrappers' stages'."""
    if '+' not in model.name:
        return model.parameter_names
    return ModelSpec.parse(model.name).build().parameter_names


def loop_parameters(model: Model, params: ParameterSet, given: dict | None = None
                    ) -> ParameterSet:
    """Return ``params`` completed with the declared starts of the effects' own parameters.

    For a spec model in the node: the base's set (a named set or YAML) gives what it has;
    ``given`` (the node's ``tissue.<name>`` overrides) what it lacks; an effect's parameter
    still missing takes its declared numeric start.

    Raises
    ------
    ParameterError
        A parameter has neither a value nor a numeric start (a start written as a function
        of the data): give it in the YAML set or as ``tissue.<name>``.
    """
    from tissue_sim_ros.core.identification.effect_api import declared_parameter

    names = loop_parameter_names(model)
    values = {n: params[n].value for n in names if n in params}
    for n in names:
        if n in values:
            continue
        if given and n in given:
            values[n] = float(given[n])
            continue
        declared = declared_parameter(n)
        if declared is None or callable(declared.start):
            raise ParameterError(
                f"model '{model.name}' needs a value for '{n}', which set '{params.name}' lacks"
                ' and whose effect gives no numeric start: give it as tissue.' + n
                + ' or in a YAML parameter file')
        values[n] = float(declared.start)
    return parameter_set(params.name, [template_parameter(n, v, params.per_area)
                                       for n, v in values.items()])


register_model_resolver(loop_model)
register_stage_resolver(loop_stages)
