"""Where a fit starts, and when more starts stop helping.

A fit's objective is multi-modal where a parameter moves a feature in time or depth: an
onset depth (``xlat``), a contact offset (``offset``), a sensor time constant
(``tau_sensor``). A local optimiser started on the wrong side of such a feature stops in a
local minimum (lateral tension whose onset is never found). So the starts are chosen from
the data where a parameter has a natural estimate, before any random ones:

* **onset profile**: each onset-type parameter held at PROFILE_FRACTIONS of the deepest
  depth, the rest refitted briefly (PROFILE_NFEV evaluations per free parameter); the
  PROFILE_KEEP best profile points start full local fits;
* **lag from the residual**: after the first local fit, a first-order sensor lag leaves a
  residual ``r = measured - model ~ -(tau_true - tau) dF/dt``, so the residual's
  projection on the model force's rate gives the lag it lacks; a start there;
* **relaxation times from the holds**: the force of every hold at depth fitted as a
  constant plus decaying exponentials on a log-spaced grid of time constants
  (non-negative least squares, scipy's ``nnls``); the strongest time constants start the
  Maxwell branches (``b = k tau``) that the start may move.

``starts="auto"`` scales the number of local starts with the free parameters
(:func:`auto_start_count`) and stops once CONFIRMATIONS starts reached the best cost
within BEST_WITHIN (the stopping rule); :class:`StartLog` says how many starts ran, how
many found the best, and how far apart the best ones' parameters are (how sure the fit is).
"""

from __future__ import annotations

from dataclasses import dataclass, field
import math
from typing import Callable

import numpy as np
from scipy.optimize import least_squares, nnls


__all__ = ['StartLog', 'describe_starts', 'auto_start_count', 'onset_profile_starts',
           'lag_start', 'relaxation_times', 'relaxation_start', 'BEST_WITHIN',
           'ONSET_PARAMETERS']

#: parameters that move a feature in depth: their objective has one basin per side of a
#: feature of the data, so they are profiled over the depth range before the local fits
ONSET_PARAMETERS = ('xlat', 'offset')
#: where the profile holds an onset-type parameter, as fractions of the deepest depth
#: (an offset may also be negative: contact before the recorded surface)
PROFILE_FRACTIONS = {
    'xlat': (0.1, 0.25, 0.4, 0.55, 0.7, 0.85),
    'offset': (-0.15, -0.05, 0.05, 0.15, 0.3, 0.45),
}
#: model evaluations per free parameter (+1) of each profile point's brief refit: enough to
#: settle the amplitudes beside the held onset, not to converge (a cost choice: six points
#: cost ~0.6 of one local start)
PROFILE_NFEV = 3
#: profile points that go on to full local fits
PROFILE_KEEP = 2
#: a start whose cost is within this fraction of the best found it (the issue's 1 %)
BEST_WITHIN = 0.01
#: ``starts="auto"`` stops once this many starts found the best
CONFIRMATIONS = 2
#: ``starts="auto"``: at least this many local starts (the former default), and one more per
#: FREE_PER_START free parameters
AUTO_MIN_STARTS = 3
FREE_PER_START = 4
#: a hold: depth within HOLD_BAND (relative) of its value, deeper than half the deepest
#: depth, at least HOLD_MIN_SAMPLES long (shorter ones hold too few samples to resolve a
#: decay against the noise)
HOLD_BAND = 0.01
HOLD_MIN_SAMPLES = 20
#: time constants of the relaxation grid per decade, from two sample intervals to the
#: longest hold (the resolution of an exponential fit is about a factor of 2 anyway)
TAUS_PER_DECADE = 4


def auto_start_count(n_free: int) -> int:
    """Return the most local starts ``starts="auto"`` runs for ``n_free`` free parameters."""
    return AUTO_MIN_STARTS + math.ceil(max(n_free, 0) / FREE_PER_START)


@dataclass
class StartLog:
    """What the starts of one fit found.

    Attributes
    ----------
    labels : list of str
        Where each local start began (``guess``, ``warm``, ``profile xlat=1.2 mm``,
        ``lag from residual``, ``random 3``).
    costs : list of float
        Each start's final cost (the optimiser's objective).
    thetas : list of ndarray
        Each start's end point (optimiser coordinates).
    stopped_early : bool
        True when ``starts="auto"`` stopped before its largest count.
    best_over_noise : float
        The best start's RMS residual over the measured noise (NaN: not measured), which
        ``starts="auto"`` must bring within NOISE_CONSISTENT to stop early.
    """

    labels: list = field(default_factory=list)
    costs: list = field(default_factory=list)
    thetas: list = field(default_factory=list)
    stopped_early: bool = False
    best_over_noise: float = math.nan

    def add(self, label: str, cost: float, theta: np.ndarray) -> None:
        """Record one local start's end."""
        self.labels.append(label)
        self.costs.append(float(cost))
        self.thetas.append(np.array(theta, dtype=float))

    @property
    def run(self) -> int:
        """Return the number of local starts run."""
        return len(self.costs)

    @property
    def best(self) -> int:
        """Return the index of the best start."""
        return int(np.argmin(self.costs))

    def at_best(self, within: float = BEST_WITHIN) -> list[int]:
        """Return the indices of the starts whose cost is within ``within`` of the best."""
        if not self.costs:
            return []
        c = np.asarray(self.costs)
        return [int(i) for i in np.flatnonzero(c <= c.min() * (1.0 + within) + 1e-300)]

    def spread(self, within: float = BEST_WITHIN) -> float:
        """Return the largest factor between a best start's parameter and the best's.

        Over the starts within ``within`` of the best cost, each parameter compared in the
        optimiser's coordinates (log for positive parameters: a factor; signed ones as
        ``exp`` of their difference); 1.0 when one start alone found the best, or none ran
        (a refinement alone, ``fit(..., stage="refine")``).
        """
        if not self.costs:
            return 1.0
        idx = self.at_best(within)
        ref = self.thetas[self.best]
        diffs = [float(np.max(np.abs(self.thetas[i] - ref))) for i in idx if i != self.best]
        return math.exp(max(diffs)) if diffs else 1.0

    def confirmed(self, within: float = BEST_WITHIN, needed: int = CONFIRMATIONS) -> bool:
        """Return true once ``needed`` starts found the best within ``within``."""
        return len(self.at_best(within)) >= needed

    def as_dict(self) -> dict:
        """Return the figures a report prints (JSON-ready)."""
        return {
            'run': self.run,
            'at_best': len(self.at_best()),
            'within': BEST_WITHIN,
            'spread_factor': self.spread(),
            'best_start': self.labels[self.best] if self.costs else None,
            'stopped_early': self.stopped_early,
            'best_over_noise': self.best_over_noise,
            'costs': list(self.costs),
            'labels': list(self.labels),
        }

    def describe(self) -> str:
        """Return one line: how many starts found the best, and how close they agree."""
        return describe_starts(self.as_dict())


def describe_starts(figures: dict) -> str:
    """Return one line from :meth:`StartLog.as_dict` figures (a FitResult's ``starts``)."""
    if not figures.get('run'):
        return 'no start ran'
    n, run = figures['at_best'], figures['run']
    text = (f'{n} of {run} starts reached the best cost within '
            f'{figures["within"] * 100:g} % (best from {figures["best_start"]})')
    if n > 1:
        return text + f'; their parameters agree within x{figures["spread_factor"]:.3g}'
    return text + '; no other start confirms it'


def _partial_fit(fun, theta: np.ndarray, lo, hi, free: np.ndarray, max_nfev: int):
    """Return (theta, cost) of a brief least-squares fit of the ``free`` coordinates only."""
    if not free.any():
        r = fun(theta)
        return theta, float(np.sum(r * r))

    def sub(x):
        t = theta.copy()
        t[free] = x
        return fun(t)

    r = least_squares(sub, theta[free], bounds=(lo[free], hi[free]), method='trf',
                      x_scale='jac', max_nfev=max_nfev, diff_step=1e-5)
    out = theta.copy()
    out[free] = r.x
    return out, float(np.sum(r.fun ** 2))


def onset_profile_starts(problem, theta0: np.ndarray, movable: np.ndarray,
                         progress: Callable[[str], None] | None = None
                         ) -> list[tuple[str, np.ndarray]]:
    """Return the PROFILE_KEEP best points of a profile over each onset-type parameter.

    Parameters
    ----------
    problem : fitting._Problem
        Its ``transform`` (free names, bounds, log flags), ``experiments`` and
        ``weighted_residuals``.
    theta0 : ndarray
        Where the profile's brief refits start (optimiser coordinates).
    movable : ndarray of bool
        The coordinates the brief refits may move (a warm start moves only what it adds);
        an onset-type parameter that may not move is not profiled.

    Returns
    -------
    list of (label, theta)
        Best first; empty when no onset-type parameter is free.
    """
    tr = problem.transform
    dmax = max(max(float(np.max(e.depth_m)) for e in problem.experiments), 1e-5)
    out = []
    for name in ONSET_PARAMETERS:
        if name not in tr.free or not movable[tr.free.index(name)]:
            continue  # a warm start's onset is already fitted: the base's own value
        j = tr.free.index(name)
        free = movable.copy()
        free[j] = False
        points = []
        for frac in PROFILE_FRACTIONS[name]:
            value = frac * dmax
            th = theta0.copy()
            th[j] = math.log(value) if tr.log[j] else value
            if not tr.lo[j] < th[j] < tr.hi[j]:
                continue
            th, cost = _partial_fit(problem.weighted_residuals, th, tr.lo, tr.hi, free,
                                    PROFILE_NFEV * (int(free.sum()) + 1))
            points.append((cost, f'profile {name}={value * 1e3:.3g} mm', th))
        points.sort(key=lambda p: p[0])
        if progress and points:
            progress(f'profile of {name}: best at {points[0][1].split("=")[1]} '
                     f'({len(points)} points)')
        out += [(label, th) for _, label, th in points[:PROFILE_KEEP]]
    return out


def lag_start(problem, theta: np.ndarray) -> tuple[str, np.ndarray] | None:
    """Return a start with the sensor lag the residual at ``theta`` asks for, or None.

    A first-order lag ``tau`` turns the force ``F`` into about ``F - tau dF/dt``; a model
    whose lag is short by ``dtau`` leaves ``r = measured - model ~ -dtau dF/dt``, so
    ``dtau = -<r, dF/dt> / <dF/dt, dF/dt>`` (each experiment weighted as the fit weighs).
    None when ``tau_sensor`` is not free or the estimate moves it by less than 10 %.
    """
    tr = problem.transform
    if 'tau_sensor' not in tr.free:
        return None
    j = tr.free.index('tau_sensor')
    preds = problem.predictions(theta)
    num = den = 0.0
    for e, f, m, w in zip(problem.experiments, preds, problem.measured, problem.weights):
        rate = np.gradient(f, e.time_s)
        ww = np.asarray(w, dtype=float) ** 2
        num += float(np.sum(ww * (m - f) * rate))
        den += float(np.sum(ww * rate * rate))
    if not den > 0.0:
        return None
    tau = math.exp(theta[j]) if tr.log[j] else float(theta[j])
    new = tau - num / den
    if not new > 0.0 or abs(new - tau) < 0.1 * tau:
        return None
    th = theta.copy()
    th[j] = np.clip(math.log(new) if tr.log[j] else new, tr.lo[j] + 1e-9, tr.hi[j] - 1e-9)
    return (f'lag from residual (tau_sensor={new * 1e3:.3g} ms)', th)


def _holds(e) -> list[tuple[np.ndarray, np.ndarray]]:
    """Return (time from the hold's start s, force N) of every hold at depth of ``e``."""
    d, dmax = e.depth_m, float(np.max(e.depth_m))
    out, i, n = [], 0, d.size
    while i < n:
        j = i
        while j + 1 < n and abs(d[j + 1] - d[i]) <= HOLD_BAND * max(abs(d[i]), 1e-12):
            j += 1
        if j - i + 1 >= HOLD_MIN_SAMPLES and d[i] > 0.5 * dmax:
            out.append((e.time_s[i:j + 1] - e.time_s[i], e.force_N[i:j + 1]))
        i = j + 1
    return out


def relaxation_times(experiments, n: int = 4) -> list[float]:
    """Return up to ``n`` relaxation times (s) the holds show, strongest first.

    Each hold's force is fitted as ``c0 + sum_j c_j exp(-t / tau_j)`` with ``c_j >= 0`` on
    a log grid of ``tau_j`` (TAUS_PER_DECADE per decade from two sample intervals to the
    hold's length; scipy's ``nnls``); the amplitudes of every hold, each over its peak
    force, are summed per grid point, and the local maxima of that spectrum are returned.
    Empty when no experiment has a hold.
    """
    holds = [h for e in experiments for h in _holds(e)]
    if not holds:
        return []
    dt = min(float(np.median(np.diff(t))) for t, _ in holds)
    longest = max(float(t[-1]) for t, _ in holds)
    if not longest > 4 * dt:
        return []
    decades = math.log10(longest / (2 * dt))
    taus = np.logspace(math.log10(2 * dt), math.log10(longest),
                       max(2, int(decades * TAUS_PER_DECADE) + 1))
    spectrum = np.zeros(taus.size)
    for t, f in holds:
        peak = float(np.max(np.abs(f))) or 1.0
        a = np.column_stack([np.ones_like(t)] + [np.exp(-t / tau) for tau in taus])
        coef, _ = nnls(a, f / peak)
        spectrum += coef[1:]
    padded = np.concatenate([[0.0], spectrum, [0.0]])
    peaks = [i for i in range(taus.size)
             if spectrum[i] > 0 and padded[i + 1] >= padded[i] and padded[i + 1] > padded[i + 2]]
    peaks.sort(key=lambda i: -spectrum[i])
    return [float(taus[i]) for i in peaks[:n]]


def relaxation_start(problem, theta: np.ndarray, movable: np.ndarray,
                     taus: list[float]) -> tuple[str, np.ndarray] | None:
    """Return ``theta`` with the movable Maxwell branches at the holds' relaxation times.

    Branch ``i`` (parameters ``k{i}``, ``b{i}``) gets ``b_i = k_i tau`` with, branch by
    branch, the relaxation time farthest (in log) from those the fixed and already placed
    branches have; the placed times sorted to the branches in index order (the guess's
    convention: faster branches first). None without holds or movable branches.
    """
    tr = problem.transform
    values = dict(problem.guess, **tr.to_values(theta))
    branches = sorted(int(n[1:]) for n in tr.free
                      if n.startswith('b') and n[1:].isdigit() and f'k{n[1:]}' in values)
    free_b = [i for i in branches if movable[tr.free.index(f'b{i}')]]
    if not taus or not free_b:
        return None
    taken = [math.log(values[f'b{i}'] / values[f'k{i}']) for i in branches if i not in free_b
             if values[f'k{i}'] > 0]
    chosen = []
    for _ in free_b:
        left = [t for t in taus if t not in chosen]
        if not left:
            break
        pick = max(left, key=lambda t: min((abs(math.log(t) - x) for x in taken),
                                           default=math.inf))
        chosen.append(pick)
        taken.append(math.log(pick))
    th = theta.copy()
    for i, tau in zip(free_b, sorted(chosen)):
        j = tr.free.index(f'b{i}')
        b = max(values[f'k{i}'] * tau, 1e-300)
        th[j] = np.clip(math.log(b) if tr.log[j] else b, tr.lo[j] + 1e-9, tr.hi[j] - 1e-9)
    text = ', '.join(f'{t:.3g}' for t in sorted(chosen))
    return (f'relaxation times from the holds ({text} s)', th)
