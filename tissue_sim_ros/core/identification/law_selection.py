"""Which finite-strain law a phantom's tests support: admissible, determined, best held out.

The lowest AIC on the mean curve is not a choice a reviewer accepts: with free exponents,
Ogden-3 reaches it with moduli of +-1e7 kPa that cancel to 1e-6 of their size, and such a
law says nothing beyond the curve it was fitted on. A law is chosen here in three steps,
each a figure computed from the tests:

1. **Admissible**: stable (Drucker: the tangent ``d sigma_eng / d lambda`` positive) over
   the data's stretch range and EXTRAPOLATION beyond it on both sides of the reference,
   and a positive initial modulus (``3 mu``, for Ogden ``sum mu_i alpha_i > 0``).
2. **Well conditioned**: no terms that cancel (``sum |modulus| / initial modulus`` at most
   presets_fit.MAX_CANCELLATION), and every parameter determined: its 95 % jackknife
   interval over the tests (each test left out in turn, the law refitted) does not contain
   zero. A parameter whose sign the tests do not decide is a term the data do not need.
3. **Best held out**: the error on the test left out (the law fitted to the mean curve of
   the others, evaluated on the left-out test's own curve, RMS over tests); of the
   admissible, well-conditioned laws the lowest, and among laws within one paired standard
   error of it the one with the fewest parameters (the one-standard-error rule: a
   difference smaller than its own uncertainty does not justify a parameter). The
   specimen split (fit on one sample's tests, predict the other's) is reported beside it.
"""

from __future__ import annotations

from dataclasses import dataclass, field
import math
from typing import Sequence

import numpy as np
from scipy import stats

from tissue_sim_ros.core.identification.materials import (
    evaluate,
    fit_law,
    LawFit,
    mean_curve,
    N_GRID,
)
from tissue_sim_ros.core.identification.presets_fit import cancellation_ratio, MAX_CANCELLATION
from tissue_sim_ros.core.io.phantom import StressStrainTest
from tissue_sim_ros.core.mechanics.hyperelastic import engineering_stress, LAWS


__all__ = ['EXTRAPOLATION', 'stability', 'LawVerdict', 'select_law', 'held_out']

#: stability is required this share of the data's strain range beyond it, on either side of
#: the reference state: a law used in a simulator is stepped a little past the fitted range
#: (deeper contact, a rebound into tension)
EXTRAPOLATION = 0.25
STABILITY_POINTS = 401
CONFIDENCE = 0.95


def stability(law_id: str, p: Sequence[float], strain_min: float) -> dict:
    """Return Drucker stability figures of a law over the data's range and beyond.

    ``strain_min``: the most compressive engineering strain of the data (negative).
    Returns ``{"initial_modulus_kPa", "min_tangent_kPa", "at_stretch", "stable"}``: the
    tangent ``d sigma_eng / d lambda`` at the reference and its minimum over stretches
    ``1 + (1 + EXTRAPOLATION) strain_min`` to ``1 - EXTRAPOLATION strain_min``.
    """
    p = [float(v) for v in p]
    reach = abs(float(strain_min))
    lam = np.linspace(1.0 - (1.0 + EXTRAPOLATION) * reach, 1.0 + EXTRAPOLATION * reach,
                      STABILITY_POINTS)
    lam = lam[lam > 0]
    h = 1e-6
    with np.errstate(over='ignore', invalid='ignore'):
        # central differences of the stress at every point (np.gradient's ends are one-sided)
        tangent = (engineering_stress(law_id, lam + h, p)
                   - engineering_stress(law_id, lam - h, p)) / (2 * h)
        e0 = float((engineering_stress(law_id, 1.0 + h, p)
                    - engineering_stress(law_id, 1.0 - h, p)) / (2 * h))
    finite = np.isfinite(tangent)
    i = int(np.argmin(np.where(finite, tangent, -np.inf)))
    low = float(tangent[i]) if finite.all() else -math.inf
    return {'initial_modulus_kPa': e0, 'min_tangent_kPa': low, 'at_stretch': float(lam[i]),
            'stable': bool(e0 > 0 and low > 0)}


def _curve_of(tests: Sequence[StressStrainTest], measure: str):
    return mean_curve(list(tests), measure)


def _rmse_on(law_id: str, p, tests: Sequence[StressStrainTest], measure: str) -> float:
    """RMS error (kPa) of law ``p`` on each test's own curve, over the tests."""
    errs = [evaluate(LAWS[law_id], _curve_of([t], measure), p).SSE / N_GRID for t in tests]
    return float(math.sqrt(np.mean(errs)))


@dataclass
class LawVerdict:
    """What the tests say of one law (the JSON contract's ``selection.laws`` entry)."""

    law: str
    k: int
    parameters: dict
    stability: dict
    cancellation: float
    interval: dict = field(default_factory=dict)
    held_out_kPa: float = math.nan
    held_out_per_test_kPa: list = field(default_factory=list)
    specimen_split_kPa: float = math.nan
    refused: list = field(default_factory=list)

    @property
    def admissible(self) -> bool:
        return not self.refused

    def as_dict(self) -> dict:
        return {'law': self.law, 'parameters': self.parameters, 'stability': self.stability,
                'cancellation_ratio': self.cancellation,
                'interval_95': self.interval, 'held_out_kPa': self.held_out_kPa,
                'specimen_split_kPa': self.specimen_split_kPa, 'refused': self.refused}


def held_out(law_id: str, tests: Sequence[StressStrainTest], measure: str = 'engineering',
             full: LawFit | None = None) -> tuple[list[float], list[LawFit]]:
    """Leave each test out: ``(its RMS error (kPa) of the law fitted to the others, fits)``.

    ``full``: the fit to all tests, where the refits start (nonlinear laws).
    """
    errs, fits = [], []
    for i, t in enumerate(tests):
        rest = [o for j, o in enumerate(tests) if j != i]
        f = fit_law(LAWS[law_id], _curve_of(rest, measure), from_fit=full)
        errs.append(_rmse_on(law_id, list(f.parameters.values()), [t], measure))
        fits.append(f)
    return errs, fits


def _specimen_split(law_id: str, tests, measure: str, full: LawFit | None = None) -> float:
    """RMS error (kPa) predicting each sample's tests from a fit to the others' (NaN: 1 sample)."""
    samples = sorted({t.sample for t in tests})
    if len(samples) < 2:
        return math.nan
    errs = []
    for s in samples:
        train = [t for t in tests if t.sample != s]
        test = [t for t in tests if t.sample == s]
        f = fit_law(LAWS[law_id], _curve_of(train, measure), from_fit=full)
        errs.append(_rmse_on(law_id, list(f.parameters.values()), test, measure) ** 2)
    return float(math.sqrt(np.mean(errs)))


def _jackknife(full: LawFit, fits: list[LawFit]) -> dict:
    """95 % jackknife intervals ``{name: [low, high]}`` of the parameters over left-out tests."""
    n = len(fits)
    out = {}
    t = stats.t.ppf(0.5 + CONFIDENCE / 2, max(n - 1, 1))
    for name, value in full.parameters.items():
        v = np.array([f.parameters[name] for f in fits])
        se = math.sqrt((n - 1) / n * float(np.sum((v - v.mean()) ** 2))) if n > 1 else math.inf
        out[name] = [value - t * se, value + t * se]
    return out


def judge(law_id: str, fit: LawFit, tests: Sequence[StressStrainTest],
          measure: str = 'engineering') -> LawVerdict:
    """Return the :class:`LawVerdict` of one fitted law (its held-out refits included)."""
    p = list(fit.parameters.values())
    strain_min = float(_curve_of(tests, measure).strain[0])
    v = LawVerdict(law_id, LAWS[law_id].k, dict(fit.parameters), stability(law_id, p, strain_min),
                   cancellation_ratio(law_id, p))
    errs, fits = held_out(law_id, tests, measure, fit)
    v.held_out_per_test_kPa = errs
    v.held_out_kPa = float(math.sqrt(np.mean(np.square(errs))))
    v.specimen_split_kPa = _specimen_split(law_id, tests, measure, fit)
    v.interval = _jackknife(fit, fits)
    st = v.stability
    if not st['initial_modulus_kPa'] > 0:
        v.refused.append(f'initial modulus {st["initial_modulus_kPa"]:.3g} kPa (needs > 0)')
    elif not st['stable']:
        v.refused.append(f'unstable: tangent {st["min_tangent_kPa"]:.3g} kPa at stretch'
                         f' {st["at_stretch"]:.3f} (Drucker: needs > 0 within'
                         f' {EXTRAPOLATION:.0%} beyond the data)')
    if not v.cancellation <= MAX_CANCELLATION:
        v.refused.append(f'terms cancel: sum |modulus| / initial modulus {v.cancellation:.3g}'
                         f' (needs <= {MAX_CANCELLATION:g})')
    undetermined = [n for n, (lo, hi) in v.interval.items()
                    if not (math.isfinite(lo) and math.isfinite(hi)) or lo <= 0.0 <= hi]
    if undetermined:
        v.refused.append(f'not determined by the tests: {", ".join(undetermined)} (95 %'
                         ' jackknife interval contains 0)')
    return v


@dataclass
class Selection:
    """The chosen law, why, and every law's verdict."""

    best: str | None
    reason: str
    laws: dict

    def as_dict(self) -> dict:
        return {'best': self.best, 'reason': self.reason,
                'laws': {k: v.as_dict() for k, v in self.laws.items()}}


def select_law(fits: dict, tests: Sequence[StressStrainTest], measure: str = 'engineering'
               ) -> Selection:
    """Choose among fitted laws ``{law id: LawFit}`` (see the module docstring)."""
    verdicts = {lid: judge(lid, f, tests, measure) for lid, f in fits.items()}
    ok = [v for v in verdicts.values() if v.admissible]
    if not ok:
        return Selection(None, 'no law is admissible and determined by these tests', verdicts)
    best = min(ok, key=lambda v: v.held_out_kPa)
    n = len(best.held_out_per_test_kPa)

    def paired_se(v: LawVerdict) -> float:
        d = np.square(v.held_out_per_test_kPa) - np.square(best.held_out_per_test_kPa)
        # on the mean squared error's scale, mapped to the RMS error's by the delta method
        return float(np.std(d, ddof=1) / math.sqrt(n) / (2 * best.held_out_kPa)) if n > 1 \
            else math.inf

    near = [v for v in ok if v.held_out_kPa - best.held_out_kPa <= paired_se(v)]
    chosen = min(near, key=lambda v: (v.k, v.held_out_kPa))
    reason = (f'{chosen.law}: held-out error {chosen.held_out_kPa:.4g} kPa (each test'
              f' predicted from the others), admissible and determined')
    if chosen is not best:
        reason += (f'; {best.law} is lower ({best.held_out_kPa:.4g} kPa) by less than the'
                   f' paired standard error, so the law with fewer parameters is kept')
    return Selection(chosen.law, reason, verdicts)
