"""Characterise a phantom with the 11 finite-strain laws, the database's way and ours.

The Tissue Phantom Material Database fits each law to the *mean curve* of a phantom's
tests: every test's stress interpolated onto ``N_GRID`` equally spaced strains from the
least-compressed test's largest strain magnitude to 0, then averaged; its ``S`` is
``sqrt(SSE / (n - k - 1))`` there (found here: the published ``SSE / S**2`` is exactly
``n - k - 1`` for every entry) and ``AIC = n ln(SSE / n) + 2 k`` (n = 1000). :func:`characterise`
evaluates the published parameters on that curve (reproduce), fits every law itself
(beat: linear laws in one linear solve; Ogden, Veronda-Westmann and Humphrey by variable
projection, the moduli solved linearly for each set of exponents, exponents from a grid of
starts refined by least squares), ranks the laws by AIC, refits every law on all tests in
force-depth (``F = A0 sigma_eng(1 - d / H0)``, each test its own samples), scores the
specimen effects (specimens.py: samples that differ, drift with test order) and says what
the protocol cannot identify (protocol.py). The best law is chosen by law_selection.py: the
lowest error on the test left out among the laws that are stable, do not cancel and whose
parameters the tests determine (the lowest AIC is kept as ``best_law_by_aic``).
"""

from __future__ import annotations

from dataclasses import dataclass, field
import itertools
import math
import time
from typing import Callable, Mapping, Sequence

import numpy as np
from scipy.optimize import least_squares

from tissue_sim_ros.core.identification.protocol import not_identifiable, protocol_coverage
from tissue_sim_ros.core.identification.specimens import force_depth, specimen_effects
from tissue_sim_ros.core.io.phantom import StressStrainTest
from tissue_sim_ros.core.mechanics.hyperelastic import DATABASE_NAMES, Law, LAWS
from tissue_sim_ros.errors import ConfigurationError


__all__ = ['N_GRID', 'STRESS_MEASURES', 'MeanCurve', 'mean_curve', 'LawFit', 'fit_law',
           'characterise', 'published_table']

N_GRID = 1000
STRESS_MEASURES = ('engineering', 'true')


@dataclass(frozen=True)
class MeanCurve:
    """A phantom's mean stress-strain curve on the database's grid.

    Attributes
    ----------
    strain : ndarray
        Engineering or true strain (negative in compression).
    stress_kPa : ndarray
        Mean stress of the tests (kPa, negative in compression).
    stretch : ndarray
        ``1 + strain`` (engineering) or ``exp(strain)`` (true).
    measure : str
        ``engineering`` or ``true``.
    per_test_kPa : ndarray (tests, N_GRID)
        Each test on the grid.
    """

    strain: np.ndarray
    stress_kPa: np.ndarray
    stretch: np.ndarray
    measure: str
    per_test_kPa: np.ndarray


def mean_curve(tests: Sequence[StressStrainTest], measure: str = 'engineering',
               n: int = N_GRID) -> MeanCurve:
    """Return the database's mean curve of ``tests`` for stress ``measure``."""
    if measure not in STRESS_MEASURES:
        raise ConfigurationError(f"stress measure {measure!r}; expected 'engineering' or 'true'")
    if not tests:
        raise ConfigurationError('no tests to average')
    pick = ((lambda t: (t.eng_strain, t.eng_stress_kPa)) if measure == 'engineering'
            else (lambda t: (t.true_strain, t.true_stress_kPa)))
    reach = min(float(np.max(np.abs(pick(t)[0]))) for t in tests)
    grid = np.linspace(-reach, 0.0, n)
    curves = []
    for t in tests:
        e, s = pick(t)
        order = np.argsort(e, kind='stable')
        curves.append(np.interp(grid, e[order], s[order]))
    per = np.array(curves)
    stretch = 1.0 + grid if measure == 'engineering' else np.exp(grid)
    return MeanCurve(grid, per.mean(axis=0), stretch, measure, per)


def _model(law_: Law, curve: MeanCurve) -> Callable[[Sequence[float]], np.ndarray]:
    lam = curve.stretch
    if curve.measure == 'engineering':
        return lambda p: law_(lam, p)
    return lambda p: lam * law_(lam, p)


@dataclass
class LawFit:
    """One law on one curve.

    Attributes
    ----------
    law : str
    parameters : dict
        Name -> value (kPa for moduli, dimensionless exponents).
    S_kPa, SSE, AIC : float
        The database's S, ``sqrt(SSE / (n - k - 1))`` (kPa), the sum of squares (kPa^2) and
        its AIC.
    """

    law: str
    parameters: dict
    S_kPa: float
    SSE: float
    AIC: float


def _score(law_: Law, y: np.ndarray, pred: np.ndarray, p) -> LawFit:
    sse = float(np.sum((y - pred) ** 2))
    n = y.size
    aic = n * math.log(sse / n) + 2 * law_.k if sse > 0 else -math.inf
    return LawFit(law_.id, dict(zip(law_.parameters, (float(v) for v in p))),
                  math.sqrt(sse / (n - law_.k - 1)), sse, aic)


def evaluate(law_: Law, curve: MeanCurve, p) -> LawFit:
    """Score parameters ``p`` (database order) of ``law_`` on ``curve``."""
    return _score(law_, curve.stress_kPa, _model(law_, curve)(p), p)


def _linear_solve(columns: list[np.ndarray], y: np.ndarray) -> tuple[np.ndarray, float]:
    a = np.column_stack(columns)
    coef, *_ = np.linalg.lstsq(a, y, rcond=None)
    r = y - a @ coef
    return coef, float(r @ r)


def _moduli_for(law_: Law, curve: MeanCurve, exponents) -> tuple[np.ndarray, float]:
    """Best moduli for fixed exponents (the stress is linear in them); and the SSE."""
    model = _model(law_, curve)
    y = curve.stress_kPa
    if law_.id.startswith('ogden'):
        n = law_.n_exponents
        cols = [model([1.0 if j == i else 0.0 for j in range(n)] + list(exponents))
                for i in range(n)]
        return _linear_solve(cols, y)
    # Veronda-Westmann / Humphrey: stress = C1 * g(C2)
    col = model([1.0, exponents[0]])
    return _linear_solve([col], y)


def _exponent_starts(law_: Law) -> list[tuple]:
    if law_.id.startswith('ogden'):
        n = law_.n_exponents
        grid = {1: np.linspace(-20.0, 20.0, 81), 2: np.linspace(-16.0, 16.0, 33),
                3: np.linspace(-12.0, 12.0, 13)}[n]
        grid = grid[np.abs(grid) > 1e-9]
        # exponents in increasing order: the terms commute, the rest repeats a start
        return list(itertools.combinations(grid, n))
    return [(c,) for c in np.concatenate([-np.geomspace(5.0, 1e-3, 25),
                                          np.geomspace(1e-3, 5.0, 25)])]


def fit_law(law_: Law, curve: MeanCurve, refine: int = 6,
            from_fit: LawFit | None = None) -> LawFit:
    """Least-squares fit of ``law_`` to ``curve`` (global for linear laws; multi-start else).

    Parameters
    ----------
    refine : int
        Nonlinear laws: how many of the best grid starts are refined by least squares.
    from_fit : LawFit or None
        Nonlinear laws: refine from this fit's exponents alone, no grid (a refit to a
        curve close to the one it was fitted on: the held-out refits of law_selection).
    """
    y = curve.stress_kPa
    model = _model(law_, curve)
    if law_.linear:
        cols = [model([1.0 if j == i else 0.0 for j in range(law_.k)]) for i in range(law_.k)]
        coef, _ = _linear_solve(cols, y)
        return _score(law_, y, model(coef), coef)
    starts = []
    if from_fit is not None:
        exps = list(from_fit.parameters.values())[law_.n_moduli:]
        starts, refine = [(0.0, tuple(exps))], 1
    with np.errstate(over='ignore', invalid='ignore'):
        for e in _exponent_starts(law_) if from_fit is None else ():
            _, sse = _moduli_for(law_, curve, e)
            if math.isfinite(sse):
                starts.append((sse, e))
    starts.sort(key=lambda s: s[0])
    best = None

    def resid(e):
        with np.errstate(over='ignore', invalid='ignore'):
            coef, _ = _moduli_for(law_, curve, e)
            r = y - model(_parameters(law_, coef, e))
        return np.where(np.isfinite(r), r, 1e6)

    for _, e in starts[:refine]:
        sol = least_squares(resid, np.asarray(e, dtype=float), method='lm', xtol=1e-14,
                            ftol=1e-14, gtol=1e-14, max_nfev=4000)
        coef, _ = _moduli_for(law_, curve, sol.x)
        p = _parameters(law_, coef, sol.x)
        fit = _score(law_, y, model(p), p)
        if math.isfinite(fit.SSE) and (best is None or fit.SSE < best.SSE):
            best = fit
    return best


def _parameters(law_: Law, moduli, exponents) -> list[float]:
    if law_.id.startswith('ogden'):
        return list(moduli) + list(exponents)
    return [float(moduli[0]), float(exponents[0])]


def published_table(database: Mapping, measure: str, phantom: str) -> dict:
    """``{law id: {"parameters": [...], "S", "AIC"}}`` of one phantom in the database JSON."""
    try:
        entries = database[measure][phantom]
    except KeyError:
        return {}
    return {DATABASE_NAMES[name]: v for name, v in entries.items() if name in DATABASE_NAMES}


@dataclass
class PhantomResult:
    """What :func:`characterise` found on one phantom (the JSON contract's entry)."""

    name: str
    measure: str
    laws: dict = field(default_factory=dict)
    best_law: str = ''
    best_law_published: str | None = None
    best_law_by_aic: str = ''
    selection: dict = field(default_factory=dict)
    specimens: dict = field(default_factory=dict)
    force_depth: dict = field(default_factory=dict)
    identifiability: dict = field(default_factory=dict)
    seconds: float = 0.0

    def as_dict(self) -> dict:
        return {'measure': self.measure, 'laws': self.laws, 'best_law': self.best_law,
                'best_law_published': self.best_law_published,
                'best_law_by_aic': self.best_law_by_aic, 'selection': self.selection,
                'specimens': self.specimens,
                'force_depth': self.force_depth, 'identifiability': self.identifiability,
                'seconds': self.seconds}


def fit_force_depth(tests: Sequence[StressStrainTest], law_: Law, start: Sequence[float],
                    max_nfev: int = 200) -> dict:
    """Fit ``law_`` on every sample of every test in force-depth (N), from ``start`` (kPa).

    Returns ``{"parameters", "S_N", "rmse_N", "n"}``: ``S_N = sqrt(SSE / (n - k - 1))`` over
    all tests' samples (each test with its own area and height).
    """
    data = [(1.0 + t.eng_strain, force_depth(t)[1], -1e3 * t.area_m2) for t in tests]
    y = np.concatenate([f for _, f, _ in data])

    def model(p):
        return np.concatenate([a * law_(lam, p) for lam, _, a in data])

    if law_.linear:
        cols = [model([1.0 if j == i else 0.0 for j in range(law_.k)]) for i in range(law_.k)]
        p, _ = _linear_solve(cols, y)
    else:
        def resid(p):
            with np.errstate(over='ignore', invalid='ignore'):
                r = y - model(p)
            return np.where(np.isfinite(r), r, 1e6)

        sol = least_squares(resid, np.asarray(start, dtype=float), method='lm',
                            max_nfev=max_nfev * (law_.k + 1))
        p = sol.x if np.sum(resid(sol.x) ** 2) <= np.sum(resid(start) ** 2) else start
    r = y - model(p)
    sse = float(r @ r)
    return {'parameters': dict(zip(law_.parameters, (float(v) for v in p))),
            'S_N': math.sqrt(sse / (y.size - law_.k - 1)), 'rmse_N': math.sqrt(sse / y.size),
            'n': int(y.size)}


def identifiability(tests: Sequence[StressStrainTest]) -> dict:
    """Return what the tests' protocol can decide: coverage and the not-identifiable effects."""
    histories = [(t.time_s if t.time_s is not None else np.arange(t.eng_strain.size),
                  -t.eng_strain * t.height_m) for t in tests]
    cov = protocol_coverage(histories, repeated=sum(1 for t in tests if t.order > 1))
    return {'coverage': cov.as_dict(), 'protocol': cov.describe(),
            'not_identifiable': not_identifiable(cov, viscous=True)}


def characterise(tests: Sequence[StressStrainTest], measure: str = 'engineering',
                 published: Mapping | None = None, name: str | None = None,
                 with_force_depth: bool = True) -> PhantomResult:
    """Fit every law to a phantom's mean curve; compare with the published table.

    Parameters
    ----------
    tests : sequence of StressStrainTest
        All tests of one phantom.
    measure : str
        ``engineering`` or ``true`` stress.
    published : mapping, optional
        The database's ``hyperelastic_parameters.json`` (parsed).
    name : str, optional
        Phantom name (default: the tests').
    with_force_depth : bool
        Also refit every law on all tests in force-depth (engineering measure only).
    """
    t0 = time.perf_counter()
    name = name or tests[0].phantom
    curve = mean_curve(tests, measure)
    pub = published_table(published or {}, measure, name)
    res = PhantomResult(name, measure)
    fits = {}
    for law_id, law_ in LAWS.items():
        fit = fit_law(law_, curve)
        fits[law_id] = fit
        entry = {'parameters': fit.parameters, 'S_kPa': fit.S_kPa, 'AIC': fit.AIC}
        if law_id in pub:
            at = evaluate(law_, curve, pub[law_id]['parameters'])
            entry.update(S_at_published_kPa=at.S_kPa, S_published_kPa=pub[law_id]['S'],
                         AIC_published=pub[law_id]['AIC'],
                         S_ratio_to_published=fit.S_kPa / pub[law_id]['S'],
                         reproduced_ratio=at.S_kPa / pub[law_id]['S'])
        res.laws[law_id] = entry
    from tissue_sim_ros.core.identification.law_selection import select_law

    res.best_law_by_aic = min(fits, key=lambda k: fits[k].AIC)
    selection = select_law(fits, tests, measure)
    res.selection = selection.as_dict()
    res.best_law = selection.best or res.best_law_by_aic
    if pub:
        res.best_law_published = min(pub, key=lambda k: pub[k]['AIC'])
        for law_id in (res.best_law_published,):
            at = evaluate(LAWS[law_id], curve, pub[law_id]['parameters'])
            res.selection['published_choice'] = {
                'law': law_id, 'held_out_kPa': res.selection['laws'][law_id]['held_out_kPa'],
                'refused': res.selection['laws'][law_id]['refused'], 'S_kPa': at.S_kPa}
    best = fits[res.best_law]
    res.specimens = specimen_effects(tests, LAWS[res.best_law], list(best.parameters.values()))
    if measure == 'engineering' and with_force_depth:
        res.force_depth = {
            law_id: fit_force_depth(tests, LAWS[law_id], list(fits[law_id].parameters.values()))
            for law_id in LAWS}
        res.force_depth['best_law'] = min(LAWS, key=lambda k: res.force_depth[k]['S_N'])
    res.identifiability = identifiability(tests)
    res.seconds = time.perf_counter() - t0
    return res
