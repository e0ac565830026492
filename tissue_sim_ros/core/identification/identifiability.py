"""Whether these data could show an effect: its signature beyond what the base absorbs.

An effect is worth trying only where the data could show it. That is a property of the
model, the experiments and the noise together, so it is computed, not read off a table
of protocols:

1. The effect is put into the fitted base model at a *plausible size* (:data:`PROBES`:
   the largest size the physics makes plausible, or the data-scaled start of its fit)
   and the force it changes is simulated on the experiments.
2. What the base's own parameters can absorb of that change is taken out: the change is
   projected off the base's sensitivities at its fit (one Gauss-Newton step of a refit,
   weighted as the fit weighs the experiments). A lag on a slow ramp is mostly a shift
   that softer springs absorb; after a step it is not.
3. The part left is scored on the diagnosis' own scale: the BIC change a fit of base +
   effect would show on data that carry the effect at that size,
   ``-n log(1 + chi2 / n) + k log n`` with ``chi2`` the unabsorbed signature's power over
   the noise variance and ``k`` the parameters the effect adds, times the effective-sample
   share of coloured noise. Where that does not reach the diagnosis' significance
   (:data:`~tissue_sim_ros.core.identification.diagnosis.BIC_SIGNIFICANT`) the effect is
   *not identifiable* from these data: not tried, and reported with the figure and the
   experiment that would change it (protocol.NEEDS). Where it does, the smallest size that
   would still reach it is the effect's *detection limit*.

The linearised absorption is a first step of the profile-likelihood reading (Raue et al.,
Bioinformatics 25, 2009): it can only leave more of a signature than a full refit would
(a refit moves further), so it errs towards trying an effect, never towards hiding one
the data show. The effects scored are those whose visibility depends on the protocol
(:data:`PROBES`); the others (a bias, an offset, stiffening) show on any loading.
"""

from __future__ import annotations

from dataclasses import dataclass
import math
from typing import Callable

import numpy as np

from tissue_sim_ros.core.identification.effects import EFFECTS, ModelSpec, parameters_for
from tissue_sim_ros.core.identification.fitting import (
    DIFF_STEP,
    FIT_MAX_STEP_S,
    GEOMETRY,
    initial_guess,
    SIGNED,
    SIGNED_PREFIX,
)
from tissue_sim_ros.core.identification.protocol import NEEDS
from tissue_sim_ros.core.io.experiment import Experiment


__all__ = ['Detectability', 'detectability', 'PROBES', 'expected_delta_bic']

#: the diagnosis' "very strong evidence" (Kass-Raftery), the scale every verdict is on
BIC_SIGNIFICANT = -10.0
#: the detection limit is searched down to this share of the plausible size
SMALLEST_SHARE = 2e-4
#: sizes scanned, geometrically from SMALLEST_SHARE to the plausible size (a factor 2.2)
SCAN_POINTS = 12
#: bisection steps of the detection limit between two scanned sizes: a factor 1.05
LIMIT_STEPS = 4


@dataclass(frozen=True)
class Probe:
    """One plausible size of an effect, scaled by a share ``s`` in (0, 1].

    ``values(s, start)`` returns the effect's parameters at share ``s`` of this size
    (``start``: the data-scaled start of the parameters the effect adds, as its fit
    begins); ``size(s, values)`` says the size in words and units.
    """

    values: Callable[[float, dict], dict]
    size: Callable[[float, dict], str]


def _percent(share: float) -> str:
    # 99.7 % absorbed is not 100 %: the 0.3 % left is what shows
    return f'{share * 100:.3g} %' if share > 0.99 else f'{share * 100:.0f} %'


def _ms(s: float) -> str:
    return f'{s * 1e3:.3g} ms' if s < 1.0 else f'{s:.3g} s'


#: the largest plausible size of the sensor's time constant (s): a strain-gauge load cell
#: behind a 1-2 Hz low-pass (slow DAQ filters in indentation rigs); the grid hides 0.25 s
TAU_SENSOR_PLAUSIBLE_S = 0.5
#: the most stiffness a first reloading loses in soft tissue and phantoms (Mullins
#: softening of 10-30 %); the grid hides 0.12
DAMAGE_PLAUSIBLE = 0.3
#: the most shear-thinning tissue dashpot (power-law exponents 0.2-0.5, Kohandel et al.
#: 2005); the grid hides 0.45
NRATE_PLAUSIBLE = 0.3


def _branch_probes(experiments: list[Experiment]) -> list[Probe]:
    """Return probes of an extra Maxwell branch at relaxation times the records can show.

    From ten sample intervals to the longest record, about one a decade (2 to 8): a
    relaxation time the data can show lies in that window; the stiffness is the
    data-scaled start's, the time constant kept as the size shrinks.
    """
    dt = min(float(np.median(np.diff(e.time_s))) for e in experiments if e.time_s.size > 1)
    dur = max(float(e.time_s[-1] - e.time_s[0]) for e in experiments)
    lo, hi = 10.0 * dt, max(dur, 20.0 * dt)
    taus = np.geomspace(lo, hi, max(2, min(8, math.ceil(math.log10(hi / lo)) + 1)))

    def make(tau):
        def values(s, start):
            out = {}
            for n, k in start.items():
                if not n.startswith('k') or n.startswith('kappa'):
                    continue
                out[n] = s * k
                out['b' + n[1:]] = max(s * k * tau, 1e-12)
            return out
        return Probe(values, lambda s, v, tau=tau: f'a branch of {_ms(tau)} carrying'
                     f' {s:.2g} x the data-scaled stiffness')
    return [make(float(t)) for t in taus]


def _probes(kind: str, experiments: list[Experiment]) -> list[Probe]:
    if kind == 'sensor_lag':
        return [Probe(lambda s, g: {'tau_sensor': s * TAU_SENSOR_PLAUSIBLE_S},
                      lambda s, v: f'tau_sensor = {_ms(v["tau_sensor"])}')]
    if kind == 'damage_softening':
        return [Probe(lambda s, g: {'damage': s * DAMAGE_PLAUSIBLE},
                      lambda s, v: f'damage = {v["damage"]:.3g}')]
    if kind == 'rate_dependent_damping':
        return [Probe(lambda s, g: {'nrate': 1.0 - s * (1.0 - NRATE_PLAUSIBLE)},
                      lambda s, v: f'nrate = {v["nrate"]:.3g}')]
    if kind == 'residual_stress':
        return [Probe(lambda s, g: {'k0': s * g['k0']},
                      lambda s, v: f'k0 = {s:.2g} x the data-scaled start')]
    if kind == 'extra_relaxation':
        return _branch_probes(experiments)
    raise KeyError(kind)


#: the effects scored: those whose visibility depends on the protocol (probes: _probes)
PROBES = ('extra_relaxation', 'rate_dependent_damping', 'residual_stress', 'sensor_lag',
          'damage_softening')


def expected_delta_bic(chi2: float, n: int, added: int, bic_scale: float = 1.0) -> float:
    """Return the BIC change of base + effect where the data carry the effect's signature.

    ``chi2``: the unabsorbed signature's sum of squares over the noise variance; ``n``
    samples; ``added`` parameters; ``bic_scale``: effective samples per sample (coloured
    noise). The residual sum of squares falls from ``n sigma^2 + chi2 sigma^2`` to
    ``n sigma^2``.
    """
    return bic_scale * (-n * math.log1p(chi2 / n) + added * math.log(n))


@dataclass(frozen=True)
class Detectability:
    """Whether these data could show one effect, and the figures that say so.

    Attributes
    ----------
    effect : str
        Catalog id.
    identifiable : bool
        Some size up to the plausible one would reach BIC_SIGNIFICANT.
    delta_bic : float
        Expected BIC change at ``probe`` (diagnosis' scale).
    signature_over_noise : float
        RMS of the unabsorbed signature over the noise sd (or the base's residual RMS where
        that is larger), at ``probe``.
    absorbed : float
        Share of the signature's power the base's parameters absorb (0..1).
    probe : str
        The size the figures are of: the detection limit where the effect is identifiable,
        else its plausible size.
    limit : str
        The smallest size that reaches BIC_SIGNIFICANT ('' when not identifiable).
    needs : str
        The kind of experiment that shows the effect.
    against : str
        What the signature was scored against: 'the noise', or 'the base residual' where
        the base misfits by more than the noise.
    """

    effect: str
    identifiable: bool
    delta_bic: float
    signature_over_noise: float
    absorbed: float
    probe: str
    limit: str
    needs: str
    against: str = 'the noise'

    def describe(self) -> str:
        """Return one line: the verdict with its figure."""
        fig = (f'at {self.probe} the signature left beyond what the base absorbs'
               f' ({_percent(self.absorbed)} absorbed) is {self.signature_over_noise:.2g}'
               f' x {self.against} (RMS), expected dBIC {self.delta_bic:+.1f} (needs'
               f' {BIC_SIGNIFICANT:g})')
        if self.identifiable:
            return f'{self.effect}: identifiable from {self.limit} up; {fig}'
        return (f'{self.effect}: not identifiable even at its plausible size; {fig}; needs'
                f' {self.needs}')

    def as_dict(self) -> dict:
        return {'identifiable': self.identifiable, 'delta_bic': self.delta_bic,
                'signature_over_noise': self.signature_over_noise,
                'absorbed': self.absorbed, 'probe': self.probe,
                'detection_limit': self.limit, 'needs': self.needs,
                'scored_against': self.against}


class _Base:
    """The fitted base model's predictions and its sensitivities (per sample, N)."""

    def __init__(self, spec: ModelSpec, values: dict, experiments: list[Experiment],
                 max_step_s: float):
        self.built = spec.build()
        self.values = {n: values[n] for n in self.built.parameter_names}
        self.experiments, self.max_step_s = experiments, max_step_s
        self.pred = self.simulate(self.built, self.values)
        self.weights = np.concatenate([np.full(e.time_s.size, 1.0 / math.sqrt(e.time_s.size))
                                       for e in experiments])
        cols = []
        for n, v in self.values.items():
            if n in GEOMETRY:
                continue  # data, never fitted
            signed = n in SIGNED or n.startswith(SIGNED_PREFIX)
            h = DIFF_STEP * (max(abs(v), 1e-12) if signed else 1.0)
            moved = dict(self.values, **{n: v + h if signed else v * math.exp(h)})
            try:
                cols.append((self.simulate(self.built, moved) - self.pred) / h)
            except (ValueError, FloatingPointError):
                continue
        self.jac = np.column_stack(cols) if cols else np.zeros((self.pred.size, 0))

    def simulate(self, built, values: dict) -> np.ndarray:
        return np.concatenate(built.simulate(parameters_for(built, values), self.experiments,
                                             self.max_step_s))

    def unabsorbed(self, delta: np.ndarray) -> np.ndarray:
        """Return ``delta`` minus what a (linearised, fit-weighted) refit of the base absorbs."""
        if not self.jac.shape[1]:
            return delta
        w = self.weights[:, None]
        coef, *_ = np.linalg.lstsq(self.jac * w, delta * self.weights, rcond=None)
        return delta - self.jac @ coef


def _refit_left(spec: ModelSpec, base: _Base, target: np.ndarray,
                workers: int | None = None) -> np.ndarray:
    """Return what a full (nonlinear) refit of the base leaves of ``target`` (N, per sample).

    ``workers``: the refit's (its Jacobian's columns on as many threads).
    """
    from tissue_sim_ros.core.identification.fitting import fit

    sizes = np.cumsum([0] + [e.time_s.size for e in base.experiments])
    fake = [e.with_force(target[a:b])
            for e, a, b in zip(base.experiments, sizes[:-1], sizes[1:])]
    f = fit(spec, fake, starts=1, init=base.values, uncertainty=False,
            max_step_s=base.max_step_s, workers=workers)
    return np.concatenate(f.residuals)


def detectability(spec: ModelSpec, base_values: dict, experiments: list[Experiment],
                  noise_N: float, noise_rho: float = 0.0, effects: list[str] | None = None,
                  max_step_s: float = FIT_MAX_STEP_S, residual_N: float = 0.0,
                  workers: int | None = None) -> dict[str, Detectability]:
    """Return, per effect of :data:`PROBES` that can extend ``spec``, whether it shows.

    The size is scanned up from SMALLEST_SHARE of the plausible one; the first that reaches
    BIC_SIGNIFICANT (refined by bisection) is the detection limit. The linearised
    absorption is exact for small signatures, which is where the limit lies; for large
    ones it overstates what the base absorbs (its straight-line moves are not all
    reachable), so an effect no scanned size shows is refitted once at its plausible size,
    the base fully refitted to the base's prediction plus the effect's change, before it
    is declared not identifiable.

    Parameters
    ----------
    spec : ModelSpec
        The base model (with the effects already added).
    base_values : dict
        Its fitted values (SI units).
    experiments : list of Experiment
    noise_N : float
        Noise standard deviation (N).
    noise_rho : float
        Lag-1 correlation of the noise (AR(1)); evidence counts (1 - rho)/(1 + rho) of the
        samples, as in the diagnosis.
    effects : list of str or None
        Effect kinds to score (None: every applicable one of PROBES).
    max_step_s : float
        Largest integration step of the simulations (s), as the fit's.
    residual_N : float
        RMS of the base fit's residual (N). A signature is scored against the larger of it
        and the noise: the diagnosis' BIC compares a candidate with the base's residual, so
        where the base misfits by 40 x the noise, a signature of 0.1 x the noise cannot
        show, however clean the sensor.
    workers : int or None
        For the full refits (the fit's own meaning; None: every core this process may use).
    """
    kinds = [k for k in (effects or PROBES) if k in PROBES and k not in spec.kinds
             and EFFECTS[k].applicable(spec)]
    if not kinds or not noise_N > 0:
        return {}
    base = _Base(spec, base_values, experiments, max_step_s)
    n = base.pred.size
    scale_N = max(noise_N, residual_N)
    against = 'the noise' if scale_N == noise_N else 'the base residual'
    bic_scale = (1.0 - noise_rho) / (1.0 + noise_rho)
    shares = np.geomspace(SMALLEST_SHARE, 1.0, SCAN_POINTS)
    out = {}
    for kind in kinds:
        cand = spec.plus(kind).build()
        guess = initial_guess(cand, experiments)
        added = [p for p in cand.parameter_names if p not in base.values]
        start = {p: guess[p] for p in added}

        def change(probe: Probe, s: float):
            vals = dict(base.values, **start)
            vals.update(probe.values(s, start))
            try:
                return base.simulate(cand, vals) - base.pred, vals
            except (ValueError, FloatingPointError):
                return np.zeros(n), vals

        def figures(delta, left):
            chi2 = float(left @ left) / scale_N ** 2
            total = float(delta @ delta)
            absorbed = 1.0 - float(left @ left) / total if total > 0 else 0.0
            return (expected_delta_bic(chi2, n, len(added), bic_scale), math.sqrt(chi2 / n),
                    min(max(absorbed, 0.0), 1.0))

        def linear(probe, s):
            delta, vals = change(probe, s)
            return figures(delta, base.unabsorbed(delta)), vals

        found = None  # (share index, probe) of the smallest size that shows
        probes = _probes(kind, experiments)
        for i, s in enumerate(shares):
            hit = [p for p in probes if linear(p, s)[0][0] < BIC_SIGNIFICANT]
            if hit:
                found = (i, hit[0])
                break
        if found is not None:
            i, probe = found
            lo = math.log(shares[i - 1]) if i else math.log(shares[0])
            hi = math.log(shares[i])
            for _ in range(LIMIT_STEPS if i else 0):
                mid = 0.5 * (lo + hi)
                lo, hi = ((lo, mid) if linear(probe, math.exp(mid))[0][0] < BIC_SIGNIFICANT
                          else (mid, hi))
            (dbic, rms, absorbed), vals = linear(probe, math.exp(hi))
            limit = probe.size(math.exp(hi), vals)
            out[kind] = Detectability(kind, True, dbic, rms, absorbed, limit, limit,
                                      NEEDS[kind][1], against)
            continue
        # no size shows in the linear reading: the full refit at the plausible size decides
        # (of the probe the linear reading finds most visible: a refit each costs a fit)
        probe = min(probes, key=lambda p: linear(p, 1.0)[0][0])
        delta, vals = change(probe, 1.0)
        left = _refit_left(spec, base, base.pred + delta, workers)
        (dbic, rms, absorbed) = figures(delta, left)
        size = probe.size(1.0, vals)
        shows = dbic < BIC_SIGNIFICANT
        out[kind] = Detectability(kind, shows, dbic, rms, absorbed, size,
                                  size if shows else '', NEEDS[kind][1], against)
    return out
