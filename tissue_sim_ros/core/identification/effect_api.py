"""The effect API: what a physical effect is, and the one registry every tool reads.

An effect extends a model with one piece of physics. It has an id, its parameters
(:class:`EffectParameter`: name, unit, bounds, a plausible start), its text (physics,
residual signature, literature) and one of

* a **structural** change, ``transform(element, form) -> element``: a new element tree
  built from the core's elements (springs, dampers, onset and finite-strain springs,
  series, parallel), so the compiled stepper runs it unchanged;
* a **wrapper** (:class:`Wrapper`): functions around the simulation of one experiment,
  written with numpy: the depth the tissue sees, a factor on every spring modulus, and the
  measured force as a function of the simulated force history; for the 1 kHz loop
  (tissue_force_node, a bag's replay) its force hook can also be given per step
  (:class:`StepUpdate`), checked on load against the history form;
* a new **element law** (:class:`~tissue_sim_ros.core.mechanics.element_laws.ElementLaw`):
  ``force(x, v, *parameters)`` in Python, compiled with numba into the stepper and put in
  parallel with the model (checked on load for finiteness and monotonicity over its depth
  range, and against finite differences of itself).

The catalog's own entries (``effects.py``) are built with this API and registered with
:func:`register_effect` like a user's; :func:`load_effect_file` and
:func:`load_entry_point_effects` register a user's file or an installed package's
effects (entry-point group ``tissue_sim_ros.effects``). Ids live in :data:`EFFECTS`, and a
second effect under an id that is taken is refused, so a user's effect cannot replace a
catalog one.

The contract a user's wrapper keeps (checked on load on a test experiment): each hook
returns an array of the experiment's length (or, for ``stiffness_scale``, one number),
finite wherever its inputs are; hooks do not modify their inputs.
"""

from __future__ import annotations

from dataclasses import dataclass, field
import importlib.util
import math
from pathlib import Path
import re
import sys
from typing import Callable, Union

import numpy as np

from tissue_sim_ros.core.io.experiment import Experiment
from tissue_sim_ros.core.mechanics.element_laws import (
    check_law,
    ElementLaw,
    register_law,
    unregister_law,
)
from tissue_sim_ros.core.mechanics.elements import LawElement, Parallel
from tissue_sim_ros.core.mechanics.models import register_parameter_kind
from tissue_sim_ros.errors import ConfigurationError


__all__ = [
    'DataScale',
    'declared_parameter',
    'Effect',
    'EffectParameter',
    'EFFECTS',
    'ElementLaw',
    'ENTRY_POINT_GROUP',
    'KINDS',
    'load_effect_file',
    'load_effects_modules',
    'load_entry_point_effects',
    'register_effect',
    'StepUpdate',
    'try_effect',
    'unregister_effect',
    'UpdateStage',
    'WrapContext',
    'Wrapper',
]

#: the entry-point group an installed package lists its effects under (each entry: a
#: module, or an Effect, or a list of them)
ENTRY_POINT_GROUP = 'tissue_sim_ros.effects'
KINDS = ('structural', 'wrapper', 'element_law')
_ID = re.compile(r'[a-z][a-z0-9_]*\Z')
_PARAMETER = re.compile(r'[A-Za-z][A-Za-z0-9_]*\Z')


@dataclass(frozen=True)
class DataScale:
    """The scales of a data set a start value may be written in (SI units).

    Attributes
    ----------
    peak_force_N, peak_depth_m, duration_s : float
        Largest measured force (N) and depth (m) over the experiments, longest record (s).
    """

    peak_force_N: float
    peak_depth_m: float
    duration_s: float

    @classmethod
    def of(cls, experiments: list[Experiment]) -> 'DataScale':
        """Return the scales of ``experiments`` (the depth at least 10 um)."""
        return cls(
            max(float(np.max(e.force_N)) for e in experiments),
            max(max(float(np.max(e.depth_m)) for e in experiments), 1e-5),
            max(float(e.time_s[-1]) for e in experiments),
        )


@dataclass(frozen=True)
class EffectParameter:
    """One parameter an effect adds.

    Attributes
    ----------
    name : str
        Its name in parameter sets, fits and the node (letters, digits, ``_``).
    unit : str
        SI unit (``N``, ``m``, ``s``, ``N/m``, ``-`` for none, ...).
    lower, upper : float
        Bounds a fit keeps it in (finite, ``lower < upper``).
    start : float or callable
        A plausible start for a fit: a number, or a function of :class:`DataScale`.
    description : str
        One line: what the value means.
    """

    name: str
    unit: str
    lower: float
    upper: float
    start: Union[float, Callable[[DataScale], float]]
    description: str = ''

    def start_value(self, scale: DataScale) -> float:
        """Return the start (in its unit) on data of this scale, clipped into the bounds."""
        v = float(self.start(scale) if callable(self.start) else self.start)
        return min(max(v, self.lower), self.upper)


@dataclass(frozen=True)
class WrapContext:
    """What a wrapper hook may read about the experiment it acts on.

    Attributes
    ----------
    values : dict
        Every parameter value of the model (SI units), the wrapper's own among them.
    form : str
        The effect's form in this spec (its default form where none is written).
    experiment : Experiment
        The experiment (time_s, depth_m, specimen, index_in_specimen, ...).
    index : int
        Its position in ``experiments``.
    experiments : list of Experiment
        All experiments simulated together (e.g. for what a specimen saw earlier).
    cache : dict
        One dict shared by the hooks of one simulation of all the experiments: where a hook
        keeps what it computes once from ``experiments`` (keyed by its effect id).
    """

    values: dict
    form: str
    experiment: Experiment
    index: int
    experiments: list
    cache: dict = field(default_factory=dict)


@dataclass(frozen=True)
class StepUpdate:
    """The per-step form of a wrapper's force hook: what the 1 kHz loop calls each step.

    Attributes
    ----------
    update : callable
        ``update(force_N, depth_m, step_s, state, *parameters) -> force_N``: the measured
        force (N) from the tissue's force this step (N), the tool depth at its end (m) and
        the step (s); ``state`` is a float array of ``state_size`` it may change in place
        (zeros at rest); ``parameters`` are the wrapper's, in their declared order.
    state_size : int
        Length of ``state``.
    jit : bool
        Compile ``update`` with numba (nopython: math and numpy on scalars and the state).
    """

    update: Callable
    state_size: int = 0
    jit: bool = False


@dataclass(frozen=True)
class Wrapper:
    """A wrapper effect's hooks around the simulation of one experiment (all optional).

    Attributes
    ----------
    depth : callable or None
        ``depth(depth_m, ctx) -> depth_m``: the depth the tissue model sees (m).
    stiffness_scale : callable or None
        ``stiffness_scale(ctx) -> float``: a factor on every spring modulus for this
        experiment (dampers unchanged).
    force : callable or None
        ``force(force_N, ctx) -> force_N``: the measured force from the simulated one (N).
    order : float
        Where ``force`` runs among the wrappers of a spec, lowest first. The catalog's:
        ``sensor_lag`` 10, ``specimen_stiffness`` 20, ``damage_softening`` 30,
        ``force_bias`` 40; the default 5 acts on the tissue's force before any sensor.
    step : StepUpdate or None
        The force hook per step, for the 1 kHz loop (a wrapper with only a ``force`` hook;
        without it the loop refuses the wrapper).
    """

    depth: Callable[[np.ndarray, WrapContext], np.ndarray] | None = None
    stiffness_scale: Callable[[WrapContext], float] | None = None
    force: Callable[[np.ndarray, WrapContext], np.ndarray] | None = None
    order: float = 5.0
    step: StepUpdate | None = None


def _not_in_spec(effect_id: str) -> Callable:
    return lambda spec: effect_id not in spec.kinds


@dataclass(frozen=True)
class Effect:
    """One physical effect (see the module docstring).

    Attributes
    ----------
    id : str
        Stable identifier (lower case, digits, ``_``): used in specs (``base+id``), JSON and
        on the command line.
    title, physics, signature, literature : str
        What it is, why tissue does it, what it leaves in the residual, where to read.
    kind : str
        ``structural`` (``transform`` given), ``wrapper`` (``wrapper`` given) or
        ``element_law`` (``law`` given: its parameters are the law's, in the order it
        takes them, and the element goes in parallel with the model).
    applicable : callable
        ``applicable(spec) -> bool``: whether it can extend that ModelSpec (default: it is
        not in it yet).
    forms, default_form : tuple of str, str
        Alternative forms written ``id:form`` (``("*",)``: any text), and the form a bare id
        means (``""``: a form must be written).
    parameters : tuple of EffectParameter
        Every parameter it may add. A structural effect's are the new names of its tree;
        a wrapper adds all of them, or those ``parameters_of_form(form)`` names.
    transform : callable or None
        Structural: ``transform(element, form) -> element``.
    wrapper : Wrapper or None
        Wrapper: its hooks.
    law : ElementLaw or None
        Element law: the force law.
    parameters_of_form : callable or None
        Wrapper: ``parameters_of_form(form) -> tuple of names`` where a form adds a subset.
    candidate_forms : callable or None
        ``candidate_forms(spec, experiments, workers) -> list of "id:form"``: the forms the
        diagnosis tries on these data, where the data choose them (the specimens' names,
        the best-ranked laws); default: see :meth:`candidates`.
    source : str
        Where it was defined (``catalog``, a file path, an entry point); set on registration.
    """

    id: str  # noqa: A003 - EFFECTS[id], the registry's key
    title: str
    physics: str
    signature: str
    literature: str
    kind: str
    applicable: Callable | None = field(default=None, repr=False, compare=False)
    forms: tuple = ()
    default_form: str = ''
    parameters: tuple = ()
    transform: Callable | None = field(default=None, repr=False, compare=False)
    wrapper: Wrapper | None = field(default=None, repr=False, compare=False)
    law: ElementLaw | None = field(default=None, repr=False, compare=False)
    parameters_of_form: Callable | None = field(default=None, repr=False, compare=False)
    candidate_forms: Callable | None = field(default=None, repr=False, compare=False)
    source: str = 'catalog'

    def __post_init__(self) -> None:
        if self.applicable is None:
            object.__setattr__(self, 'applicable', _not_in_spec(self.id))

    def apply(self, element, form: str = ''):
        """Return the element tree with this (structural or element-law) effect added."""
        if self.kind == 'element_law':
            return Parallel(element, LawElement(self.id, tuple(p.name for p in self.parameters)))
        return self.transform(element, form or self.default_form)

    def parameter(self, name: str) -> EffectParameter | None:
        """Return the declared parameter ``name``, or None."""
        return next((p for p in self.parameters if p.name == name), None)

    def candidates(self, spec, experiments: list, workers: int = 1) -> list[str]:
        """Return the specs' effect names the diagnosis tries for this effect on these data.

        ``candidate_forms`` where given; else the default form under the plain id and then
        the other forms, or every form where none is the default, or the plain id.
        """
        if self.candidate_forms is not None:
            return list(self.candidate_forms(spec, experiments, workers))
        if self.default_form:
            return [self.id] + [f'{self.id}:{f}' for f in self.forms if f != self.default_form]
        if self.forms:
            return [f'{self.id}:{f}' for f in self.forms]
        return [self.id]

    def wrapper_parameters(self, form: str) -> tuple[str, ...]:
        """Return the names a wrapper of this form adds (all declared, unless per form)."""
        if self.parameters_of_form is not None:
            return tuple(self.parameters_of_form(form))
        return tuple(p.name for p in self.parameters)


#: every effect by id: the catalog's and those registered since
EFFECTS: dict[str, Effect] = {}
#: which effect declared each parameter name (a name has one unit and one pair of bounds)
PARAMETER_OWNER: dict[str, str] = {}


def declared_parameter(name: str) -> EffectParameter | None:
    """Return the EffectParameter a registered effect declares under ``name``, or None."""
    owner = PARAMETER_OWNER.get(name)
    return EFFECTS[owner].parameter(name) if owner in EFFECTS else None


def _problem(effect, where: str, text: str) -> ConfigurationError:
    eid = getattr(effect, 'id', '?')
    return ConfigurationError(f'{where}: effect {eid!r}: {text}')


def _check(effect: Effect, where: str) -> None:
    """Raise a ConfigurationError naming ``where`` and the effect for a malformed effect."""
    if not isinstance(effect, Effect):
        raise ConfigurationError(
            f'{where}: {effect!r} is a {type(effect).__name__}, expected an Effect (from '
            'tissue_sim_ros.core.identification.effect_api import Effect)')
    if not isinstance(effect.id, str) or not _ID.match(effect.id):
        raise _problem(effect, where, 'the id must be lower case letters, digits and _,'
                                      ' starting with a letter')
    for name in ('title', 'physics', 'signature', 'literature'):
        if not isinstance(getattr(effect, name), str) or not getattr(effect, name).strip():
            raise _problem(effect, where, f'{name} is missing (one or more sentences: the'
                                          ' report shows it)')
    if effect.kind not in KINDS:
        raise _problem(effect, where, f'kind {effect.kind!r}; expected one of {KINDS}')
    if effect.kind == 'structural' and not callable(effect.transform):
        raise _problem(effect, where, 'a structural effect needs transform(element, form)')
    if effect.kind == 'element_law' and not isinstance(effect.law, ElementLaw):
        raise _problem(effect, where, 'an element_law effect needs law=ElementLaw(force=f),'
                                      ' f(x_m, v_m_per_s, *parameters) -> N')
    if effect.kind == 'wrapper':
        w = effect.wrapper
        if not isinstance(w, Wrapper) or not any((w.depth, w.stiffness_scale, w.force)):
            raise _problem(effect, where, 'a wrapper effect needs wrapper=Wrapper(depth=...,'
                                          ' stiffness_scale=... or force=...)')
    if not callable(effect.applicable):
        raise _problem(effect, where, 'applicable must be a function of a ModelSpec')
    if effect.default_form and effect.default_form not in effect.forms:
        raise _problem(effect, where, f'default_form {effect.default_form!r} is not one of'
                                      f' its forms {effect.forms}')
    seen = set()
    for p in effect.parameters:
        if not isinstance(p, EffectParameter):
            raise _problem(effect, where, f'parameter {p!r} is not an EffectParameter')
        if not _PARAMETER.match(p.name) or p.name in seen:
            raise _problem(effect, where, f'parameter name {p.name!r}: letters, digits and _,'
                                          ' starting with a letter, once per effect')
        seen.add(p.name)
        lo, hi = p.lower, p.upper
        if not (isinstance(lo, (int, float)) and isinstance(hi, (int, float))
                and math.isfinite(lo) and math.isfinite(hi) and lo < hi):
            raise _problem(effect, where, f'parameter {p.name!r}: bounds [{lo!r}, {hi!r}] must'
                                          ' be finite numbers with lower < upper')
        if not callable(p.start):
            if not (isinstance(p.start, (int, float)) and lo <= p.start <= hi):
                raise _problem(effect, where, f'parameter {p.name!r}: start {p.start!r} is not'
                                              f' a number within its bounds [{lo}, {hi}]')
        owner = PARAMETER_OWNER.get(p.name)
        if owner is not None and owner != effect.id:
            raise _problem(effect, where, f'parameter {p.name!r} is already declared by'
                                          f' effect {owner!r}; choose another name')


def register_effect(effect: Effect, source: str = 'catalog') -> Effect:
    """Check ``effect`` and add it to :data:`EFFECTS`; returns the registered effect.

    Raises
    ------
    ConfigurationError
        Malformed (the message names ``source``, the id and what is wrong), or the id is
        taken by another effect (a catalog one included). Registering the same effect
        from the same source again is a no-op (a file loaded twice).
    """
    if source != 'catalog':
        # the catalog first (its ids are taken before any user's), and with it the presets'
        # resolver of PRESET+EFFECT names
        from tissue_sim_ros.core.identification import effects  # noqa: F401
    _check(effect, source)
    old = EFFECTS.get(effect.id)
    if old is not None:
        if old.source == source and old.title == effect.title:
            return old
        raise ConfigurationError(
            f'{source}: effect {effect.id!r} is already defined by {old.source}; an effect'
            ' cannot replace another, choose a new id')
    from dataclasses import replace

    effect = replace(effect, source=source)
    if effect.kind == 'element_law':
        register_law(effect.id, effect.law, tuple(p.name for p in effect.parameters),
                     _law_starts(effect), source)
    for p in effect.parameters:
        register_parameter_kind(p.name, p.unit, p.lower, p.upper, p.description or p.name)
        PARAMETER_OWNER[p.name] = effect.id
    EFFECTS[effect.id] = effect
    return effect


def unregister_effect(effect_id: str) -> None:
    """Remove a user's effect (tests, notebooks); the catalog's stay."""
    e = EFFECTS.get(effect_id)
    if e is None or e.source == 'catalog':
        raise ConfigurationError(f'effect {effect_id!r}: not a registered user effect')
    del EFFECTS[effect_id]
    unregister_law(effect_id)
    for p in e.parameters:
        PARAMETER_OWNER.pop(p.name, None)


def _effects_of(obj, where: str) -> list[Effect]:
    """Return the effects a module or object offers: ``EFFECTS`` list, an Effect, a list."""
    if isinstance(obj, Effect):
        return [obj]
    if isinstance(obj, (list, tuple)):
        return list(obj)
    listed = getattr(obj, 'EFFECTS', None)
    if listed is None:
        raise ConfigurationError(
            f'{where}: defines no EFFECTS; write EFFECTS = [Effect(...), ...] at module level')
    return list(listed) if isinstance(listed, (list, tuple)) else [listed]


def load_effect_file(path) -> list[Effect]:
    """Import a user's Python file and register the effects in its ``EFFECTS`` list.

    Each effect is checked (fields, parameters) and then tried (:func:`try_effect`): a
    structural transform on the base models, a wrapper on a test experiment. Returns the
    registered effects.

    Raises
    ------
    ConfigurationError
        The file cannot be read or imported (its own error, with the line), or an effect
        is malformed: the message names the file, the effect id and what is wrong.
    """
    path = Path(path)
    where = str(path)
    if not path.is_file():
        raise ConfigurationError(f'{where}: effect file not found')
    name = 'tissue_sim_user_effects_' + re.sub(r'\W', '_', str(path.resolve()))
    spec = importlib.util.spec_from_file_location(name, path)
    if spec is None or spec.loader is None:
        raise ConfigurationError(f'{where}: not a Python file')
    module = importlib.util.module_from_spec(spec)
    sys.modules[name] = module  # dataclasses and pickling find the module by name
    try:
        spec.loader.exec_module(module)
    except Exception as exc:  # the user's code: say where it failed, whatever it raised
        sys.modules.pop(name, None)
        tb = exc.__traceback__
        line = None
        while tb is not None:
            if tb.tb_frame.f_code.co_filename == str(path):
                line = tb.tb_lineno
            tb = tb.tb_next
        at = f', line {line}' if line else ''
        raise ConfigurationError(
            f'{where}{at}: importing the effect file failed: {type(exc).__name__}: {exc}'
        ) from exc
    return _register_all(_effects_of(module, where), where)


def _register_all(effects: list, where: str) -> list[Effect]:
    from tissue_sim_ros.core.identification import effects as _catalog  # noqa: F401

    for e in effects:
        _check(e, where)
        try_effect(e, where)
    return [register_effect(e, where) for e in effects]


def load_effects_modules(text: str) -> list[Effect]:
    """Register the effects of ``"a.py, pkg.module"``: files by path, modules by name.

    What tissue_force_node's ``effects_modules`` parameter and a replay read ("" loads none).
    """
    out = []
    for item in (x.strip() for x in (text or '').split(',')):
        if not item:
            continue
        if item.endswith('.py') or '/' in item:
            out += load_effect_file(item)
            continue
        try:
            module = importlib.import_module(item)
        except Exception as exc:  # the user's module
            raise ConfigurationError(f'effects module {item!r}: cannot import it:'
                                     f' {type(exc).__name__}: {exc}') from exc
        out += _register_all(_effects_of(module, item), item)
    return out


def load_entry_point_effects() -> list[Effect]:
    """Register the effects installed packages list under :data:`ENTRY_POINT_GROUP`."""
    from importlib.metadata import entry_points

    out = []
    for ep in entry_points(group=ENTRY_POINT_GROUP):
        where = f'entry point {ep.name} = {ep.value}'
        try:
            obj = ep.load()
        except Exception as exc:  # an installed package's code
            raise ConfigurationError(f'{where}: cannot load: {type(exc).__name__}: {exc}') from exc
        out += _register_all(_effects_of(obj, where), where)
    return out


def _law_starts(effect: Effect) -> dict:
    """Return an element law's parameters at their starts on the test ramp (its check)."""
    scale = DataScale.of([_test_experiment()])
    return {p.name: p.start_value(scale) for p in effect.parameters}


def _test_experiment() -> Experiment:
    """Return a ramp, hold and release of 1 mm over 3 s at 100 Hz (what hooks are tried on)."""
    t = np.linspace(0.0, 3.0, 301)
    depth = np.interp(t, [0.0, 1.0, 2.0, 3.0], [0.0, 1e-3, 1e-3, 0.0])
    force = 100.0 * depth
    return Experiment('S1', 'effect-check', 0, t, depth, force, 'effect check')


def try_effect(effect: Effect, where: str) -> None:
    """Run an effect once on a test case; a ConfigurationError says what it did wrong.

    Structural: the transform of the linear and nonlinear Wiechert trees must return a
    valid element tree. Wrapper: each hook, at its parameters' starts, must return finite
    values of the right shape. Element law: it compiles and keeps its contract
    (:func:`~tissue_sim_ros.core.mechanics.element_laws.check_law`) at its starts.
    """
    ex = _test_experiment()
    scale = DataScale.of([ex])
    values = {p.name: p.start_value(scale) for p in effect.parameters}
    if effect.kind == 'element_law':
        check_law(effect.id, effect.law, _law_starts(effect), where)
        return
    form = effect.default_form or (effect.forms[0] if effect.forms else '')
    if form == '*':
        form = 'S1'
    if effect.kind == 'structural':
        from tissue_sim_ros.core.mechanics.elements import parameter_names
        from tissue_sim_ros.core.mechanics.presets import preset

        for base in ('wiechert-linear', 'wiechert-nonlinear'):
            element = preset(base).element
            try:
                tree = effect.transform(element, form)
                names = parameter_names(tree)
            except Exception as exc:  # the user's transform
                raise _problem(effect, where, f'transform failed on {base}:'
                                              f' {type(exc).__name__}: {exc}') from exc
            added = [n for n in names if n not in parameter_names(element)]
            undeclared = [n for n in added if effect.parameter(n) is None
                          and not re.match(r'(k|b|kappa)\d+\Z', n)]
            if undeclared:
                raise _problem(effect, where, f'its tree on {base} uses {undeclared}, which'
                                              ' it does not declare in parameters')
        return
    w = effect.wrapper
    ctx = WrapContext(values, form, ex, 0, [ex])
    checks = [('depth', w.depth, lambda: w.depth(ex.depth_m.copy(), ctx)),
              ('force', w.force, lambda: w.force(ex.force_N.copy(), ctx)),
              ('stiffness_scale', w.stiffness_scale, lambda: w.stiffness_scale(ctx))]
    for name, hook, call in checks:
        if hook is None:
            continue
        try:
            out = np.asarray(call(), dtype=float)
        except Exception as exc:  # the user's hook
            raise _problem(effect, where, f'wrapper.{name} failed on a test ramp:'
                                          f' {type(exc).__name__}: {exc}') from exc
        want = () if name == 'stiffness_scale' else ex.time_s.shape
        if out.shape != want:
            raise _problem(effect, where, f'wrapper.{name} returned shape {out.shape}, expected'
                                          f' {want or "one number"}')
        if not np.all(np.isfinite(out)):
            raise _problem(effect, where, f'wrapper.{name} returned NaN or inf at its'
                                          f" parameters' starts {values}")
    if w.step is not None:
        _check_step_update(effect, where, values, form)


#: a per-step update agrees with its history hook when, on the test ramp at 1 kHz (the
#: node's default rate, STEP_CHECK_S), 99 % of the steps differ by at most this share of the
#: largest force the hook adds. The other 1 % (30 steps) may differ: at the ramp's corners
#: a per-step backward difference and numpy's central one disagree on one sample each.
#: Measured on the trocar friction example: 3 of 3001 steps differ (by up to the whole
#: friction), the 99 % quantile is 1e-15 of it; a wrong update (``f + fric`` where the hook
#: adds a friction against the motion) differs by the whole friction on most steps.
STEP_AGREEMENT_RTOL = 0.02
STEP_AGREEMENT_QUANTILE = 0.99
STEP_CHECK_S = 1e-3


def step_runner(effect: Effect, values: dict, form: str = ''):
    """Return ``(update, args)``: the (compiled where asked) per-step update and its values."""
    s = effect.wrapper.step
    update = s.update
    if s.jit:
        from numba import njit

        update = njit(error_model='numpy')(update)
    return update, tuple(float(values[n]) for n in effect.wrapper_parameters(form))


def _check_step_update(effect: Effect, where: str, values: dict, form: str) -> None:
    """Raise unless the wrapper's StepUpdate reproduces its force hook on the test ramp."""
    w = effect.wrapper
    s = w.step
    if not isinstance(s, StepUpdate) or not callable(s.update):
        raise _problem(effect, where, 'wrapper.step must be StepUpdate(update=f, state_size=n)')
    if w.depth is not None or w.stiffness_scale is not None or w.force is None:
        raise _problem(effect, where, 'wrapper.step is the per-step form of a force hook: a'
                                      ' wrapper with a step update has force and no other hook')
    ex = _test_experiment()
    t = np.arange(0.0, ex.time_s[-1] + STEP_CHECK_S / 2, STEP_CHECK_S)
    fine = Experiment('S1', 'effect-check', 0, t, np.interp(t, ex.time_s, ex.depth_m),
                      np.interp(t, ex.time_s, ex.force_N), 'effect check')
    tissue = fine.force_N
    try:
        update, args = step_runner(effect, values, form)
        history = np.asarray(w.force(tissue.copy(), WrapContext(values, form, fine, 0, [fine])),
                             dtype=float)
        state = np.zeros(int(s.state_size))
        stepped = np.array([update(float(f), float(d), STEP_CHECK_S, state, *args)
                            for f, d in zip(tissue, fine.depth_m)], dtype=float)
    except Exception as exc:  # the user's update (or numba's error on it)
        raise _problem(effect, where, f'wrapper.step failed on a test ramp at 1 kHz:'
                                      f' {type(exc).__name__}: {str(exc).splitlines()[0]}'
                       ) from exc
    if not np.all(np.isfinite(stepped)):
        raise _problem(effect, where, 'wrapper.step returned NaN or inf on a test ramp')
    added = float(np.max(np.abs(history - tissue)))
    diff = float(np.quantile(np.abs(stepped - history), STEP_AGREEMENT_QUANTILE))
    if diff > STEP_AGREEMENT_RTOL * added + 1e-12:
        raise _problem(effect, where, f'wrapper.step differs from wrapper.force on a test ramp'
                                      f' at 1 kHz: by {diff:.3g} N or more at'
                                      f' {1 - STEP_AGREEMENT_QUANTILE:.0%} of the steps, against'
                                      f' the {added:.3g} N the hook adds at most (allowed'
                                      f' {STEP_AGREEMENT_RTOL:.0%}): the two forms must be one'
                                      ' physics')


class UpdateStage:
    """A wrapper's :class:`StepUpdate` as an output stage of the 1 kHz loop.

    What :func:`tissue_sim_ros.core.runtime.engines.point_engine` puts after the Stepper
    (its Stage contract): the update, compiled once where it asks, its state and values.

    Parameters
    ----------
    effect : Effect
        A wrapper with ``wrapper.step``.
    values : dict
        Parameter values by name (the wrapper's among them).
    form : str
        The effect's form in the spec.
    step_s : float
        The loop's model step (s).
    """

    def __init__(self, effect: Effect, values: dict, form: str, step_s: float) -> None:
        self.effect, self.form, self.step_s = effect, form, float(step_s)
        self.state_size = int(effect.wrapper.step.state_size)
        self._state = np.zeros(self.state_size)
        self._update, self._args = step_runner(effect, values, form)

    def step(self, force_N: float, depth_m: float) -> float:
        """Return the measured force (N) after this step's tissue force (N)."""
        return float(self._update(force_N, depth_m, self.step_s, self._state, *self._args))

    def reset(self) -> None:
        self._state[:] = 0.0

    def state(self) -> np.ndarray:
        return self._state.copy()

    def set_state(self, state) -> None:
        self._state[:] = np.asarray(state, dtype=float)

    def set_values(self, values: dict) -> None:
        self._args = tuple(float(values[n]) for n in self.effect.wrapper_parameters(self.form))
