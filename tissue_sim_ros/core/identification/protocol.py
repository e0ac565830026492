"""What a protocol can identify: holds, loading rates, unloading, repeated loadings.

An effect that acts only through time (relaxation, rate dependence, sensor dynamics)
leaves no trace in data that never gives it time to act: on loading-only ramps at one rate
it is *not identifiable*, which is not the same as absent. :func:`protocol_coverage` reads
the depth histories and says what the data contain; :func:`not_identifiable` lists the
catalog effects the data cannot decide, each with the experiment that would.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Sequence

import numpy as np


__all__ = ['Coverage', 'protocol_coverage', 'not_identifiable', 'NEEDS']

# a hold: depth within HOLD_BAND of the deepest point for HOLD_MIN_S at least
HOLD_MIN_S = 1.0
HOLD_RATE_FRACTION = 0.02
# unloading: depth falls by this fraction of the largest depth
UNLOAD_FRACTION = 0.2
# two loading rates differ when their ratio exceeds this
RATE_RATIO = 1.5
# a fast change (step or reversal) lasts less than this fraction of a sensor/branch time
FAST_RISE_S = 0.05


@dataclass(frozen=True)
class Coverage:
    """What the experiments contain.

    Attributes
    ----------
    holds : int
        Holds of at least HOLD_MIN_S at depth.
    loading_rates_m_per_s : tuple of float
        Distinct loading rates (m/s).
    unloadings : int
        Experiments with an unloading of at least UNLOAD_FRACTION of their depth.
    fast_changes : int
        Loadings reaching depth within FAST_RISE_S (steps) or reversing direction.
    repeated_loadings : int
        Experiments that are not the first loading of their specimen.
    """

    holds: int
    loading_rates_m_per_s: tuple
    unloadings: int
    fast_changes: int
    repeated_loadings: int

    def as_dict(self) -> dict:
        return {'holds': self.holds, 'loading_rates_m_per_s': list(self.loading_rates_m_per_s),
                'unloadings': self.unloadings, 'fast_changes': self.fast_changes,
                'repeated_loadings': self.repeated_loadings}

    def describe(self) -> str:
        rates = ', '.join(f'{r * 6e4:.3g}' for r in self.loading_rates_m_per_s) or 'none'
        return (f'{self.holds} hold(s), loading rate(s) {rates} mm/min, {self.unloadings}'
                f' unloading(s), {self.fast_changes} fast change(s), {self.repeated_loadings}'
                ' repeated loading(s)')


def _loading_rate(t: np.ndarray, d: np.ndarray) -> float:
    """Return the median rate (m/s) where the depth grows at more than 10 % of its peak rate."""
    v = np.diff(d) / np.maximum(np.diff(t), 1e-12)
    if v.size == 0 or np.max(v) <= 0:
        return 0.0
    fast = v[v > 0.1 * np.percentile(v, 95)]
    return float(np.median(fast)) if fast.size else 0.0


def _holds(t: np.ndarray, d: np.ndarray, rate: float) -> int:
    deep = d > 0.1 * np.max(d)
    v = np.abs(np.diff(d)) / np.maximum(np.diff(t), 1e-12)
    still = deep[1:] & (v < HOLD_RATE_FRACTION * max(rate, 1e-12))
    n, run_s = 0, 0.0
    for i, s in enumerate(still):
        if s:
            run_s += t[i + 1] - t[i]
            continue
        n += run_s >= HOLD_MIN_S
        run_s = 0.0
    return int(n + (run_s >= HOLD_MIN_S))


def protocol_coverage(histories: Sequence[tuple], repeated: int = 0) -> Coverage:
    """Coverage of depth histories ``[(time_s, depth_m), ...]`` (m positive into tissue).

    ``repeated`` counts experiments that are a second or later loading of a specimen.
    """
    rates, holds, unload, fast = [], 0, 0, 0
    for t, d in histories:
        t, d = np.asarray(t, float), np.asarray(d, float)
        if d.size < 3 or np.max(d) <= 0:
            continue
        rate = _loading_rate(t, d)
        if rate > 0:
            rates.append(rate)
        holds += _holds(t, d, rate)
        peak = int(np.argmax(d))
        unloaded = np.max(d) - np.min(d[peak:]) >= UNLOAD_FRACTION * np.max(d)
        unload += bool(unloaded)
        reach = t[int(np.argmax(d >= 0.9 * np.max(d)))] - t[int(np.argmax(d > 0.05 * np.max(d)))]
        fast += bool(reach <= FAST_RISE_S or unloaded)
    distinct = []
    for r in sorted(rates):
        if not distinct or r > RATE_RATIO * distinct[-1]:
            distinct.append(r)
    return Coverage(holds, tuple(distinct), unload, fast, repeated)


# effect -> (what it needs: a predicate on Coverage, the experiment that would identify it)
NEEDS = {
    'extra_relaxation': (lambda c: c.holds > 0 or len(c.loading_rates_m_per_s) > 1,
                         'a hold at depth (relaxation) or ramps at two or more rates'),
    'rate_dependent_damping': (lambda c: len(c.loading_rates_m_per_s) > 1,
                               'ramps at two or more rates'),
    'residual_stress': (lambda c: c.holds > 0,
                        'a hold long enough for the force to relax'),
    'sensor_lag': (lambda c: c.fast_changes > 0,
                   'a step or a reversal (loading then unloading) faster than the sensor'),
    'damage_softening': (lambda c: c.repeated_loadings > 0,
                         'repeated loadings of the same specimen'),
}
VISCOUS_PART = ('the viscous (rate- and time-dependent) part of the model',
                'a hold at depth, a second loading rate or an unloading ramp')


def not_identifiable(coverage: Coverage, effects: Sequence[str] = tuple(NEEDS),
                     viscous: bool = False) -> dict:
    """``{effect: experiment that would identify it}`` for effects these data cannot decide.

    With ``viscous`` (a model that has dampers), ``"viscous_part"`` comes first when the data
    have no hold, one loading rate and no unloading.
    """
    out = {e: NEEDS[e][1] for e in effects if e in NEEDS and not NEEDS[e][0](coverage)}
    timeless = not (coverage.holds or len(coverage.loading_rates_m_per_s) > 1
                    or coverage.unloadings)
    return {'viscous_part': VISCOUS_PART[1], **out} if viscous and timeless else out
