"""User element laws: a force law written in Python, compiled with numba into the stepper.

An :class:`ElementLaw` is ``force(x_m, v_m_per_s, *parameters) -> N``: the force of an
equilibrium element (in parallel at the tissue surface, as the finite-strain springs are) at
deformation ``x`` (m, positive into the tissue) and rate ``v`` (m/s). :func:`register_law`
checks it and compiles it with numba; a model whose tree holds
:class:`~tissue_sim_ros.core.mechanics.elements.LawElement` s then steps in a *kernel
family*: the catalog's kernels (kernels.py) compiled again from their own source with
``user_total`` bound to these laws' sum, so every rule of the stepper (contact, branches,
sub-steps) is the catalog's. Families are cached on disk by numba under a name that holds a
hash of the kernels' and the laws' source (the law's whole file, and its module's name), so
an edited law file is compiled again and an unchanged one loads in about a second; a helper
the law imports from another file of yours is not hashed (change the law's own file too,
a comment will do).

The contract a law keeps, checked on registration over its depth range and rates:

* it compiles in numba's nopython mode (math, numpy scalars; no Python objects);
* it returns finite values, and what the compiled law returns is what Python computes;
* it does not decrease with ``x`` or with ``v`` (finite differences of itself), because the
  contact solver finds the free surface as the root of a force monotone in the surface
  position;
* where a ``stiffness`` (dF/dx) is given, it agrees with central differences of ``force``.
"""

from __future__ import annotations

from dataclasses import dataclass
import hashlib
import inspect
import math
from pathlib import Path
import types
from typing import Callable

from numba import njit
import numpy as np

from tissue_sim_ros.core.mechanics import kernels
from tissue_sim_ros.errors import ConfigurationError


__all__ = [
    'check_law',
    'ElementLaw',
    'kernels_for',
    'law_slots',
    'LAWS',
    'register_law',
    'unregister_law',
]

# The kernels compiled again per family: the functions that (transitively) call user_total.
FAMILY_FUNCTIONS = (
    '_unbranched_force', '_trial_force', 'step', 'step_through', 'step_through_forces', 'rest',
    'simulate_history', 'simulate_history_recorded', 'replay_history', 'distributed_step',
    'rest_cells', 'distributed_history',
)
# Checks on registration. CHECK_POINTS over the depth range (0.5 mm apart on the default
# 20 mm: a law that falls over a narrower span is not caught). STIFFNESS_RTOL: a declared
# stiffness against central differences of step 1e-6 of the range, relative to the largest
# slope; those differences are exact to 1e-11 (a cubic) and 1e-10 (the exponential spring,
# kappa 900/m) over 20 mm, so 1e-3 refuses a wrong formula (a wrong factor is O(1)) and
# leaves room for kinks such as max(x, 0)^n. MONOTONE_RTOL: the share of the law's force
# scale it may fall by between neighbouring points (rounding) before it counts as falling.
CHECK_POINTS = 41
STIFFNESS_RTOL = 1e-3
MONOTONE_RTOL = 1e-9


@dataclass(frozen=True)
class ElementLaw:
    """A force law of deformation and rate (see the module docstring for its contract).

    Attributes
    ----------
    force : callable
        ``force(x_m, v_m_per_s, *parameters) -> N``, plain Python with math/numpy scalars.
    stiffness : callable or None
        ``stiffness(x_m, v_m_per_s, *parameters) -> N/m`` (dF/dx), optional: checked
        against finite differences of ``force``.
    depth_range_m : tuple of float
        Depths (m) the law is checked over (default 0 to 20 mm).
    rate_range_m_per_s : float
        Rates checked: 0 and plus and minus this (m/s; default 0.1).
    """

    force: Callable
    stiffness: Callable | None = None
    depth_range_m: tuple = (0.0, 0.02)
    rate_range_m_per_s: float = 0.1


@dataclass(frozen=True)
class _Registered:
    law: ElementLaw
    parameters: tuple
    compiled: Callable
    digest: str


#: every registered law by id (its effect's id)
LAWS: dict[str, _Registered] = {}
_FAMILIES: dict[tuple, types.SimpleNamespace] = {}
_CHECKED: dict[tuple, Callable] = {}  # (id, digest, starts) -> compiled: a file loaded twice


def _source_digest(law: ElementLaw) -> str:
    """Return a hash of what the compiled law depends on: its file (or code) and the kernels."""
    h = hashlib.sha1()
    for own in (kernels.__file__, __file__):  # the kernels' source and the family's making
        h.update(Path(own).read_bytes())
    for fn in (law.force, law.stiffness):
        if fn is None:
            continue
        code = fn.__code__
        # the module's name too: a cached family refers to the law's module by it
        h.update(f'{fn.__module__}.{fn.__qualname__}'.encode())
        h.update(code.co_code + repr((code.co_consts, code.co_names)).encode())
        try:
            h.update(Path(inspect.getsourcefile(fn)).read_bytes())
        except (OSError, TypeError):  # defined in a notebook or exec: its code is hashed
            pass
    return h.hexdigest()[:16]


def _jit(fn: Callable) -> Callable:
    """Return ``fn`` compiled by numba (not cached on disk: the family that calls it is)."""
    return njit(error_model='numpy')(fn)


def _reason(exc: Exception) -> str:
    """Return the line of a numba error that says what is wrong (not where it happened)."""
    lines = [ln.strip() for ln in str(exc).splitlines() if ln.strip()]
    said = [ln for ln in lines if not ln.startswith(('Failed in ', 'During:', 'File ', '^'))
            and not ln.startswith('\x1b')]
    return (said or lines or [''])[0]


def _problem(where: str, law_id: str, text: str) -> ConfigurationError:
    return ConfigurationError(f'{where}: element law {law_id!r}: {text}')


def check_law(law_id: str, law: ElementLaw, starts: dict, where: str = '') -> Callable:
    """Compile ``law`` and check its contract at the parameter values ``starts``.

    Parameters
    ----------
    law_id : str
        Its id (in messages).
    law : ElementLaw
    starts : dict
        Parameter name -> value, in the order the law takes them.
    where : str
        The file or entry point it came from (in messages).

    Returns
    -------
    callable
        The numba-compiled force law.

    Raises
    ------
    ConfigurationError
        It does not compile, returns NaN or inf, differs from its Python self, decreases
        with depth or rate, or its stiffness disagrees with finite differences.
    """
    if not isinstance(law, ElementLaw) or not callable(law.force):
        raise _problem(where, law_id, 'law must be ElementLaw(force=f) with f(x, v, *parameters)')
    key = (law_id, _source_digest(law), tuple(starts.items()))
    if key in _CHECKED:
        return _CHECKED[key]
    args = tuple(float(v) for v in starts.values())
    lo, hi = (float(v) for v in law.depth_range_m)
    vmax = float(law.rate_range_m_per_s)
    if not (math.isfinite(lo) and math.isfinite(hi) and lo < hi and vmax > 0.0):
        raise _problem(where, law_id, f'depth_range_m {law.depth_range_m} must be finite with'
                                      ' lower < upper and rate_range_m_per_s > 0')
    compiled = _jit(law.force)
    depths = np.linspace(lo, hi, CHECK_POINTS)
    rates = (-vmax, 0.0, vmax)
    try:
        got = np.array([[compiled(x, v, *args) for x in depths] for v in rates], dtype=float)
    except Exception as exc:  # numba's typing error or the user's own
        raise _problem(where, law_id, f'does not compile with numba (nopython):'
                                      f' {type(exc).__name__}: {_reason(exc)}') from exc
    names = ', '.join(f'{k}={v:g}' for k, v in starts.items())
    bad = ~np.isfinite(got)
    if bad.any():
        i, j = np.argwhere(bad)[0]
        raise _problem(where, law_id, f'returns {got[i, j]} at x = {depths[j]:g} m, v ='
                                      f' {rates[i]:g} m/s ({names}): a law must be finite over'
                                      f' its depth range {law.depth_range_m}')
    ref = np.array([[float(law.force(x, v, *args)) for x in depths] for v in rates])
    scale = max(float(np.max(np.abs(ref))), 1e-300)
    if np.max(np.abs(got - ref)) > 1e-9 * scale:
        raise _problem(where, law_id, 'the numba-compiled law differs from the Python one'
                                      ' (integer division, int overflow?)')
    tol = MONOTONE_RTOL * scale
    drop_x = np.diff(got, axis=1)
    if np.min(drop_x) < -tol:
        i, j = np.argwhere(drop_x < -tol)[0]  # the first fall, at the lowest rate
        raise _problem(where, law_id, f'decreases with depth between x = {depths[j]:g} and'
                                      f' {depths[j + 1]:g} m (v = {rates[i]:g} m/s, {names}):'
                                      ' the contact solver needs a force that does not fall'
                                      ' as the surface goes deeper')
    if np.min(np.diff(got, axis=0)) < -tol:
        raise _problem(where, law_id, f'decreases with the rate ({names}): a force that falls'
                                      ' as the surface moves faster has no unique contact')
    if law.stiffness is not None:
        dx = 1e-6 * (hi - lo)
        inner = depths[1:-1]
        fd = np.array([(law.force(x + dx, 0.0, *args) - law.force(x - dx, 0.0, *args))
                       / (2.0 * dx) for x in inner])
        given = np.array([law.stiffness(x, 0.0, *args) for x in inner], dtype=float)
        err = np.abs(given - fd)
        kscale = max(float(np.max(np.abs(fd))), 1e-300)
        if not np.all(np.isfinite(given)) or np.max(err) > STIFFNESS_RTOL * kscale:
            j = int(np.argmax(np.where(np.isfinite(err), err, np.inf)))
            raise _problem(where, law_id, f'stiffness {given[j]:g} N/m at x = {inner[j]:g} m'
                                          f' differs from finite differences of force'
                                          f' ({fd[j]:g} N/m)')
    _CHECKED[key] = compiled
    return compiled


def register_law(law_id: str, law: ElementLaw, parameters: tuple, starts: dict,
                 where: str = '') -> None:
    """Check and compile ``law`` (:func:`check_law`) and register it under ``law_id``."""
    old = LAWS.get(law_id)
    digest = _source_digest(law)
    if old is not None and old.digest == digest and old.parameters == tuple(parameters):
        return
    compiled = check_law(law_id, law, starts, where)
    LAWS[law_id] = _Registered(law, tuple(parameters), compiled, digest)


def unregister_law(law_id: str) -> None:
    """Remove a law (its effect was unregistered)."""
    LAWS.pop(law_id, None)
    for key in [k for k in _FAMILIES if law_id in k]:
        del _FAMILIES[key]


def law_slots(law_ids) -> tuple:
    """Return the family key of a model's laws: their distinct ids, sorted."""
    return tuple(sorted(set(law_ids)))


def _dispatch(laws: tuple) -> Callable:
    """Return ``user_total(p, x, v)`` summing the user blocks of p with these laws."""
    env = {'njit': njit, 'P_HEAD': kernels.P_HEAD, 'HYPER_SLOTS': kernels.HYPER_SLOTS}
    calls = []
    for i, law_id in enumerate(laws):
        reg = LAWS[law_id]
        env[f'law{i}'] = reg.compiled
        args = ', '.join(f'p[o + 2 + {j}]' for j in range(len(reg.parameters)))
        calls.append(f'        {"if" if i == 0 else "elif"} slot == {i}:\n'
                     f'            f += law{i}(x, v{", " if args else ""}{args})\n')
    src = (
        "@njit(inline='always', error_model='numpy')\n"
        'def user_total(p, x, v):\n'
        '    o = P_HEAD + 3 * int(p[0]) + 4 * int(p[1])\n'
        '    o += 1 + HYPER_SLOTS * int(p[o])\n'
        '    f = 0.0\n'
        '    if o >= p.size:\n'
        '        return f\n'
        '    n = int(p[o])\n'
        '    o += 1\n'
        '    for _ in range(n):\n'
        '        slot = int(p[o])\n'
        + ''.join(calls)
        + '        o += 2 + int(p[o + 1])\n'
        '    return f\n'
    )
    exec(compile(src, f'<user_total of {", ".join(laws)}>', 'exec'), env)  # noqa: S102
    return env['user_total']


def kernels_for(law_ids) -> types.SimpleNamespace:
    """Return the kernel family for these laws (``kernels`` itself for none).

    The family has kernels.py's stepping functions (``step``, ``rest``,
    ``simulate_history``, ...), compiled on first call and cached on disk by numba.

    Raises
    ------
    ConfigurationError
        A law is not registered (its effect file was not loaded).
    """
    key = law_slots(law_ids)
    if not key:
        return kernels
    missing = [k for k in key if k not in LAWS]
    if missing:
        raise ConfigurationError(
            f'element law(s) {missing} are not registered: load the effect file that defines'
            " them (--effects FILE.py, or the node's effects_modules)")
    family = _FAMILIES.get(key)
    if family is None:
        tag = hashlib.sha1('|'.join(f'{k}:{LAWS[k].digest}' for k in key).encode()).hexdigest()
        namespace = dict(kernels.__dict__)
        namespace['user_total'] = _dispatch(key)
        family = types.SimpleNamespace(**{k: getattr(kernels, k) for k in dir(kernels)
                                          if not k.startswith('__')})
        for name in FAMILY_FUNCTIONS:
            base = getattr(kernels, name)
            fn = types.FunctionType(base.py_func.__code__, namespace, name,
                                    base.py_func.__defaults__)
            # a name of its own: numba's cache is keyed by it, and must not serve the catalog's
            fn.__qualname__ = f'{name}__laws_{tag[:16]}'
            fn.__module__ = kernels.__name__
            options = {k: v for k, v in base.targetoptions.items() if k != 'nopython'}
            namespace[name] = njit(cache=True, **options)(fn)
            setattr(family, name, namespace[name])
        _FAMILIES[key] = family
    return family
