"""Multi-experiment identification of a model spec (preset + effects) from measurements.

Bounded least squares (scipy ``least_squares``, TRF) in transformed coordinates: log for
positive parameters (positivity by construction), linear for signed ones (offset, bias).
Residuals of each experiment are weighted by 1/sqrt(n_e), so every experiment counts
equally; ``cost="rmse_sum"`` minimises the seed's sum of per-experiment RMSE instead
(L-BFGS-B). Several starts (the data-scaled guess, starts chosen from the data, seeded
perturbations; starts.py has them and the stopping rule); the best wins.
:func:`check_optimum` refits from many starts and says whether a result is the best found.
Results are data (:class:`FitResult`, :class:`OptimumCheck`), not fitters.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
import logging
import math
import threading
import time
from typing import Callable

import numpy as np
from scipy.optimize import least_squares, minimize

from tissue_sim_ros.core.identification.effect_api import DataScale, declared_parameter
from tissue_sim_ros.core.identification.effects import BuiltModel, ModelSpec, parameters_for
from tissue_sim_ros.core.identification.noise import NOISE_CONSISTENT, noise_sd
from tissue_sim_ros.core.identification.parallel import (column_map, default_workers,
                                                         parallel_map, pool_available)
from tissue_sim_ros.core.identification.starts import (
    AUTO_MIN_STARTS,
    auto_start_count,
    lag_start,
    onset_profile_starts,
    relaxation_start,
    relaxation_times,
    StartLog,
)
from tissue_sim_ros.core.io.experiment import Experiment
from tissue_sim_ros.core.mechanics.params import ParameterSet
from tissue_sim_ros.core.mechanics.presets import FINITE_STRAIN_PREFIX
from tissue_sim_ros.errors import ConfigurationError


__all__ = ['fit', 'FitResult', 'initial_guess', 'element_contributions', 'check_optimum',
           'OptimumCheck', 'CHECK_STARTS', 'evaluation_seconds', 'subset_refit_starts']

log = logging.getLogger(__name__)
SIGNED = {'offset', 'bias', 'bias_rate'}
#: finite-strain law parameters (moduli and exponents may have either sign)
SIGNED_PREFIX = FINITE_STRAIN_PREFIX
GEOMETRY = ('A0_m2', 'H0_m')
#: Default largest integration step of fits (s). Linear branches are exact for the
#: piecewise-linear depth between samples at any step, exponential springs sub-step on
#: kappa |dd| and power-law dashpots on the relative deformation change; this cap bounds the
#: rest (on the bundled phantom, sampled at 2.5 Hz: 3e-8 of the peak force against a 1 ms step).
#: Data sampled faster than 10 Hz is stepped at its own sample interval.
FIT_MAX_STEP_S = 0.1
#: A least-squares fit to more than this many samples per experiment runs its starts on a
#: subsample (every m-th sample, m = ceil(n / COARSE_SAMPLES)) and refines the best start at
#: full resolution: the starts find the basin, which the protocol's shape sets, not the
#: sampling rate; the refinement finds the optimum the statistics are of. A cost choice:
#: 2000 samples keep a 30 s record at 62.5 Hz whole (such data fit as before), and put the
#: starts of a 30 s record at 1 kHz on every 15th sample.
COARSE_SAMPLES = 2000
#: model evaluations of the full-resolution refinement, per free parameter (+1)
REFINE_NFEV = 10
#: least_squares' trust-region solver of the full-resolution solves of data with a coarse
#: stage (the refinement, and the held-out refits, which start at an optimum). The exact
#: (dense SVD) solver crawls where a parameter has gone dead (k0 at 1e-18: a Jacobian
#: column of ~0): on a 1 kHz record (98 574 samples) it ran out of evaluations on 12 of 12
#: candidates of a diagnosis, 490 simulations each, where LSMR (regularised) stopped on its
#: tolerance in 1/4-1/8 of the time, at a lower cost on 9 and within 1e-4 on the other 3.
#: The starts keep the exact solver: with LSMR there too, a 250 Hz baseline whose starts
#: crawled went from 59 s to 0.3 s, but the grid's diagnoses took 1.14x as long at the
#: median (up to 2.5x on Table 10.1's linear set at 250 Hz): LSMR's two-dimensional
#: subspace steps need more iterations where the exact step is well posed.
REFINE_TR_SOLVER = 'lsmr'
#: A crawl, and the switch out of it: a solve with the exact solver that has run more than
#: CRAWL_WINDOW iterations whose last CRAWL_WINDOW together lowered the cost by less than
#: CRAWL_GAIN of itself goes on from where it is with LSMR (same tolerances, the evaluations
#: left). Where the exact step is well posed it converges before that and nothing changes;
#: where a branch has gone dead it crawls along the valley, and LSMR from the crawl's point
#: gets there sooner: a nonlinear Wiechert baseline on 1 606 samples (a 250 Hz cell's every
#: 8th, test_fitting) 41 evaluations against 76, to a lower cost; the 250 Hz baseline itself
#: 4 starts of 182-258 iterations (10 iterations gaining 3e-6-3e-5 of the cost), 28 s,
#: against the same cost to 6 digits in 5.1 s. A cost choice, not a decision about the data:
#: 1e-3, 1e-4 and 1e-5 all end at that cost (4.8, 5.1 and 9.5 s). Not in a coarse stage:
#: there the crawl walks the valley at 1/m of the full cost and LSMR, stopping sooner, left
#: the walk to the full-resolution refinement (a 1 kHz cell: 400 refinement evaluations
#: instead of 172, 167 -> 220 s serial), so the switch runs in fits without a coarse stage.
CRAWL_WINDOW = 10
CRAWL_GAIN = 1e-3
#: A stall, and the stop: a solve whose last CRAWL_WINDOW iterations together lowered the
#: cost by less than STALL_BIC_UNITS / n of itself (n: the samples of the whole data, also in
#: a coarse stage) stops there. n times the relative drop is the drop of the fit's BIC (the
#: diagnosis' scale; with white noise, the most a drop can weigh), so the walk it ends could
#: not move a comparison the verdicts make at 10 units (identifiability.BIC_SIGNIFICANT,
#: diagnosis.FORM_TIE_BIC) by more than a unit per window. It stops only where fits are
#: ranked or compared (fit's ``stall_stop``): a reported optimum stopped this way was 0.19
#: standard errors from the full walk's on a 500 Hz test. Where the exact solver's coarse
#: starts crawled (a 250 Hz baseline: 8 376 evaluations, 10 iterations gaining 0.06 of a
#: unit) that diagnosis went from 109 to 42 s on 2 cores, beside the code without the stop.
STALL_BIC_UNITS = 1.0
#: whether fits add the data-chosen starts (starts.py) by default; benches set it False to
#: run the former strategy side by side
DATA_STARTS = True
#: relative step of the finite-difference sensitivities (least_squares' diff_step, in the
#: optimiser's log coordinates); identifiability.py differentiates the base with it too
DIFF_STEP = 1e-5


def initial_guess(built: BuiltModel, experiments: list[Experiment]) -> dict:
    """Return data-scaled starting values.

    Data-scaled starting values: stiffness ~ peak force / peak depth, exponents so that
    kappa x ~ 2 at the deepest point, relaxation times spread over the record length; an
    effect's own parameters start where it declares (``EffectParameter.start``).
    """
    scale = DataScale.of(experiments)
    dmax, fmax, dur = scale.peak_depth_m, scale.peak_force_N, scale.duration_s
    k_scale = max(fmax / dmax, 1e-6)
    names = built.parameter_names
    nonlinear = any(n.startswith('kappa') for n in names)
    guess = {}
    if any(n.startswith(FINITE_STRAIN_PREFIX) for n in names):
        guess.update(finite_strain_guess(built, experiments))
    for n in names:
        if n in guess:
            continue
        declared = declared_parameter(n)
        if declared is not None:  # an effect's own parameter: its start, on these data
            guess[n] = declared.start_value(scale)
        elif n.startswith('kappa'):
            guess[n] = 2.0 / dmax
        elif n.startswith('k'):
            i = int(n[1:] or 0) if n[1:].isdigit() else 0
            guess[n] = (0.3 if i == 0 else 0.4) * k_scale * (math.exp(-2.0) if nonlinear else 1.0)
        elif n.startswith('b'):
            i = int(n[1:]) if n[1:].isdigit() else 1
            k = guess.get(f'k{i}', 0.4 * k_scale)
            tau = dur * 0.03 * 8.0 ** (i - 1)  # 3 %, 24 %, ... of the record
            guess[n] = max(k * tau, 1e-9)
    return guess


def specimen_geometry(experiments: list[Experiment]) -> dict:
    """``{"A0_m2", "H0_m"}`` shared by the experiments; a clear error if unknown or unequal."""
    geo = {(e.area_m2, e.height_m) for e in experiments}
    if any(a is None or h is None for a, h in geo):
        missing = [e.label for e in experiments if e.area_m2 is None or e.height_m is None]
        raise ConfigurationError(
            f'a finite-strain law needs the specimen area and height; unknown for {missing}')
    (a0, h0), *others = sorted(geo)
    if any(abs(a - a0) > 0.01 * a0 or abs(h - h0) > 0.01 * h0 for a, h in others):
        raise ConfigurationError(
            f'experiments of different geometry {sorted(geo)} (m^2, m): fit them separately')
    return {'A0_m2': float(a0), 'H0_m': float(h0)}


def elastic_curve(experiments: list[Experiment], geo: dict):
    """Return every in-contact sample read as elastic: a stress-strain curve (kPa, -).

    Engineering strain ``-d / H0`` and stress ``-F / A0`` (compression negative), as a
    :class:`materials.MeanCurve` the law fits take.
    """
    from tissue_sim_ros.core.identification.materials import MeanCurve

    d = np.concatenate([e.depth_m for e in experiments])
    f = np.concatenate([e.force_N for e in experiments])
    keep = (d > 0) & (d < 0.95 * geo['H0_m'])
    strain = -d[keep] / geo['H0_m']
    stress = -f[keep] / geo['A0_m2'] / 1e3
    return MeanCurve(strain, stress, 1.0 + strain, 'engineering', stress[None, :])


def finite_strain_guess(built: BuiltModel, experiments: list[Experiment]) -> dict:
    """Start values of a finite-strain law: its quasi-static fit to the loading data.

    Every sample in contact is read as elastic (stress = force / A0 at stretch 1 - d/H0)
    and the law fitted to them the database's way (materials.fit_law: linear laws exactly,
    the others by variable projection); moduli in Pa.
    """
    from tissue_sim_ros.core.identification.materials import fit_law
    from tissue_sim_ros.core.mechanics.elements import finite_strain_springs
    from tissue_sim_ros.core.mechanics.hyperelastic import LAWS

    geo = specimen_geometry(experiments)
    block = finite_strain_springs(built.model.element)[0]
    curve = elastic_curve(experiments, geo)
    law_ = LAWS[block.law]
    fitted = fit_law(law_, curve, refine=2)
    out = {**geo}
    for i, (name, value) in enumerate(zip(block.moduli, fitted.parameters.values())):
        out[name] = value * 1e3 if i < law_.n_moduli else value  # kPa -> Pa
    return out


@dataclass
class FitResult:
    """A fitted spec.

    Attributes
    ----------
    spec : ModelSpec
    params : ParameterSet
    rmse_N : float
        Mean of the per-experiment RMSE (N).
    per_experiment : list of dict
        ``{"experiment", "rmse_N", "n"}`` per experiment.
    predictions, residuals : list of ndarray
        Model force and measured - model (N) per experiment.
    std_error : dict of str to float
        Standard error of each parameter (its unit), NaN where the covariance is unreliable.
    correlation : ndarray, shape (p, p)
    flags : list of str
        Identifiability warnings.
    """

    spec: ModelSpec
    params: ParameterSet
    rmse_N: float
    per_experiment: list
    predictions: list
    residuals: list
    n_samples: int
    n_free: int
    rss: float
    std_error: dict = field(default_factory=dict)
    correlation: np.ndarray | None = None
    flags: list = field(default_factory=list)
    elapsed_s: float = 0.0
    nfev: int = 0
    success: bool = True
    coarse_every: int = 1
    #: model evaluations of the full-resolution refinement (finite differences included;
    #: 0 without a coarse stage) and its cap: a refinement that reached the cap stopped
    #: before its tolerance
    refine_nfev: int = 0
    refine_cap: int = 0
    #: what the starts found (starts.StartLog.as_dict: run, at_best, spread_factor, ...)
    starts: dict = field(default_factory=dict)

    @property
    def bic(self) -> float:
        """Bayesian information criterion of the (Gaussian, unweighted) residuals."""
        n = max(self.n_samples, 1)
        return n * math.log(max(self.rss, 1e-300) / n) + self.n_free * math.log(n)

    def to_json(self) -> dict:
        return {
            'model': self.spec.base,
            'effects': list(self.spec.effects),
            'rmse_N': self.rmse_N,
            'per_experiment': self.per_experiment,
            'params': {
                p.name: {'value': p.value, 'unit': p.unit, 'std_error': self.std_error.get(p.name)}
                for p in self.params
            },
            'bic': self.bic,
            'flags': self.flags,
            'elapsed_s': self.elapsed_s,
            'nfev': self.nfev,
            'coarse_every': self.coarse_every,
            'refine_nfev': self.refine_nfev,
            'refine_cap': self.refine_cap,
            'starts': self.starts,
        }


class _Transform:
    """Free parameters <-> optimiser coordinates (log for positive ones)."""

    def __init__(self, template: ParameterSet, free: list[str]):
        self.template = template
        self.free = free
        # log coordinates for positive parameters; a parameter whose bounds allow either
        # sign (an effect's offset, say) moves linearly
        self.log = [n not in SIGNED and not n.startswith(SIGNED_PREFIX)
                    and not template[n].lower < 0.0 for n in free]
        lo, hi = [], []
        for n, is_log in zip(free, self.log):
            p = template[n]
            if is_log:
                floor = max(p.lower, 1e-12 * max(abs(p.value), 1e-30), 1e-300)
                lo.append(math.log(floor))
                hi.append(math.log(p.upper))
            else:
                lo.append(p.lower)
                hi.append(p.upper)
        self.lo, self.hi = np.array(lo), np.array(hi)

    def to_theta(self, values: dict) -> np.ndarray:
        th = np.array(
            [
                math.log(max(values[n], math.exp(lo))) if is_log else values[n]
                for n, is_log, lo in zip(self.free, self.log, self.lo)
            ]
        )
        return np.clip(th, self.lo + 1e-12, self.hi - 1e-12)

    def to_values(self, theta: np.ndarray) -> dict:
        return {
            n: math.exp(t) if is_log else float(t)
            for n, is_log, t in zip(self.free, self.log, theta)
        }


def _mask_weights(sample_mask: list[np.ndarray]) -> list[np.ndarray]:
    """Return per-sample residual weights of a fit on ``sample_mask``.

    Samples left out weigh nothing; each experiment still counts equally (1 / sqrt of its
    samples in the mask).
    """
    return [np.asarray(m, dtype=float) / math.sqrt(max(int(np.sum(m)), 1))
            for m in sample_mask]


class _Problem:
    """Stage 1 (prepare): what the optimiser sees.

    Stage 1 (prepare): the spec built, starting values, free parameters, their transform
    and the residual functions the optimiser sees; counts model evaluations.
    """

    def __init__(
        self,
        spec: ModelSpec,
        experiments: list[Experiment],
        init: dict | None,
        fixed: dict | None,
        max_step_s: float,
        sample_mask: list[np.ndarray] | None = None,
    ) -> None:
        self.spec, self.experiments, self.max_step_s = spec, experiments, max_step_s
        #: what a worker needs to build the same problem (a start solved there: _start_job)
        self.args = (spec, experiments, init, fixed, max_step_s, sample_mask)
        self.built = spec.build()
        if GEOMETRY[0] in self.built.parameter_names:
            # the specimen's geometry is data, never a fit parameter
            fixed = {**specimen_geometry(experiments), **(fixed or {})}
        self.guess = initial_guess(self.built, experiments)
        names = set(self.built.parameter_names)
        # a warm start may come from a model with other elements (k0 replaced by a law)
        self.guess.update({k: v for k, v in (init or {}).items() if k in names})
        self.guess.update(fixed or {})
        self.template = parameters_for(self.built, self.guess)
        self.free = [n for n in self.built.parameter_names if n not in (fixed or {})]
        self.transform = _Transform(self.template, self.free)
        if sample_mask is None:
            self.weights = [1.0 / math.sqrt(e.time_s.size) for e in experiments]
        else:
            self.weights = _mask_weights(sample_mask)
        self.measured = [e.force_N for e in experiments]
        self.nfev = 0
        self._nfev_lock = threading.Lock()
        #: threads for a Jacobian's columns (least_squares' ``workers``: column_map); the
        #: fit's ``workers``
        self.threads = 1
        #: the samples a fit's BIC counts, for the stall stop (STALL_BIC_UNITS; a coarse
        #: stage's: the whole data's); 0: its solves never stop on a stall (fit() sets it)
        self.bic_samples = 0

    def params(self, theta: np.ndarray) -> ParameterSet:
        return self.template.with_values(dict(self.guess, **self.transform.to_values(theta)))

    def predictions(self, theta: np.ndarray) -> list[np.ndarray]:
        with self._nfev_lock:  # a Jacobian's columns may run on threads
            self.nfev += 1
        return self.built.simulate(self.params(theta), self.experiments, self.max_step_s)

    def weighted_residuals(self, theta: np.ndarray) -> np.ndarray:
        """Model - measured, each experiment weighted by 1/sqrt(n_e); 1e6 where the model fails."""
        try:
            res = [f - m for f, m in zip(self.predictions(theta), self.measured)]
        except (ValueError, FloatingPointError):
            return np.full(sum(m.size for m in self.measured), 1e6)
        r = np.concatenate([w * x for w, x in zip(self.weights, res)])
        return np.where(np.isfinite(r), r, 1e6)

    def rmse_sum(self, theta: np.ndarray) -> float:
        """Return the seed's cost: the sum of per-experiment RMSE (N)."""
        r = self.weighted_residuals(theta)
        total, i = 0.0, 0
        for m, w in zip(self.measured, self.weights):
            seg = r[i:i + m.size] / w
            total += math.sqrt(float(np.mean(seg**2)))
            i += m.size
        return total


def _solve(
    problem: _Problem,
    cost: str,
    starts: int | str,
    seed: int,
    max_nfev: int | None,
    progress: Callable[[str], None] | None,
    perturb: list[str] | None = None,
    also_from: list[dict] | None = None,
    data_starts: bool = True,
    noise_N: float = math.nan,
    tr_solver: str = 'exact',
    crawl_switch: bool = True,
    finish_stalled: bool = False,
    workers: int = 1,
) -> tuple[np.ndarray, np.ndarray | None, StartLog]:
    """Stage 2 (solve): every start, the best optimum; (theta, Jacobian or None, log).

    The starts in order: the data-scaled guess, the ``also_from`` points, the data-chosen
    ones (an onset profile, the holds' relaxation times; the lag the first optimum's
    residual asks for, right after the first), then seeded perturbations of the guess.
    ``starts="auto"`` stops once the best is confirmed (starts.py) and, where the
    measured noise ``noise_N`` (N) is known, reaches it: starts that agree on an optimum
    far above the noise may share a wrong basin (three did at 47x the noise, where a
    fourth found the noise), so there every start runs. An integer n runs the guess,
    n - 1 perturbations and the others, every one. ``tr_solver``: least_squares' trust-region
    solver (``"exact"`` or ``"lsmr"``, see REFINE_TR_SOLVER); ``crawl_switch``: whether an
    exact solve that crawls goes on with LSMR (CRAWL_GAIN); ``finish_stalled``: where the
    best start stopped on a stall (``problem.bic_samples``), it goes on to the tolerance.
    ``workers``: processes for the starts of an integer ``starts`` (each start is solved
    alone; the results are read in the starts' order, so the best and the log are those of
    the serial run); ``"auto"``, whose stop depends on the starts before, runs serially.
    """
    tr, n_free = problem.transform, len(problem.free)
    rng = np.random.default_rng(seed)
    theta0 = tr.to_theta(problem.guess)
    auto = starts == 'auto'
    if not auto and (not isinstance(starts, (int, np.integer)) or isinstance(starts, bool)
                     or starts < 1):
        raise ConfigurationError(f"starts = {starts!r}; expected an integer >= 1 or 'auto'")
    n_starts = auto_start_count(n_free) if auto else int(starts)
    # which coordinates a later start moves: all (log ones), or only the named parameters
    moved = np.array([is_log and (perturb is None or n in perturb)
                      for n, is_log in zip(tr.free, tr.log)], dtype=float)
    movable = np.array([perturb is None or n in perturb for n in tr.free])
    randoms = n_starts - 1 if moved.any() else 0  # else every later start repeats the first
    random_points = [
        np.clip(theta0 + rng.normal(0.0, 0.7, theta0.size) * moved, tr.lo + 1e-9, tr.hi - 1e-9)
        for _ in range(randoms)
    ]
    queue = [('guess', theta0)] + [
        ('warm', tr.to_theta(dict(problem.guess, **{k: v for k, v in extra.items()
                                                    if k in tr.free})))
        for extra in also_from or ()]
    # data-chosen starts where more than one start is asked for (a bootstrap refit or a
    # held-out refit starts at the optimum and needs none)
    chosen = data_starts and n_starts > 1
    if chosen:
        queue += onset_profile_starts(problem, theta0, movable, progress)
        relaxed = relaxation_start(problem, theta0, movable,
                                   relaxation_times(problem.experiments))
        queue += [relaxed] if relaxed is not None else []
    queue += [(f'random {i + 1}', th) for i, th in enumerate(random_points)]
    log_, best, lag_tried = StartLog(), None, not chosen
    best_stalled = False
    minimum = min(AUTO_MIN_STARTS, len(queue))
    nfev_cap = max_nfev or (30 if cost == 'lsq' else 80) * (n_free + 1)
    options = (cost, nfev_cap, tr_solver, crawl_switch)

    def record(label, outcome, total):
        nonlocal best, best_stalled
        value, theta, jac, stalled = outcome
        log_.add(label, value, theta)
        if progress:
            progress(f'start {log_.run}/{total} ({label}): cost {value:.4g}')
        if best is None or value < best[0]:
            best = (value, theta, jac)
            best_stalled = stalled
        log_.best_over_noise = _over_noise(best[0], cost, len(problem.experiments), noise_N)

    def run_next():
        label, th = queue.pop(0)
        record(label, _run_start(problem, th, *options), log_.run + 1 + len(queue))

    def lag_next():
        nonlocal lag_tried
        lag_tried = True  # the lag the best optimum so far lacks, tried next
        extra = lag_start(problem, best[1])
        if extra is not None:
            queue.insert(0, extra)

    if not auto and len(queue) > 1 and pool_available(workers):
        if not lag_tried and 'tau_sensor' in tr.free:
            # the lag start follows from the first optimum: that one runs first
            run_next()
            lag_next()
        lag_tried = True  # lag_start gives None where tau_sensor is not free
        outcomes = parallel_map(
            _start_job, [(problem.args, problem.bic_samples, problem.threads, th, options)
                         for _, th in queue], workers)
        total = log_.run + len(queue)
        for (label, _), (outcome, nfev) in zip(queue, outcomes):
            problem.nfev += nfev
            record(label, outcome, total)
        queue = []
    while queue:
        run_next()
        if not lag_tried:
            lag_next()
        at_noise = not log_.best_over_noise > NOISE_CONSISTENT  # NaN: no yardstick
        if auto and queue and log_.run >= minimum and log_.confirmed() and at_noise:
            log_.stopped_early = True
            break
    if finish_stalled and best_stalled:
        # the stall stop spared the starts that lose their walk; the best walks on
        r = _least_squares(problem.weighted_residuals, best[1], tr, nfev_cap, tr_solver,
                           crawl_switch, threads=problem.threads)
        value = float(np.sum(r.fun**2))
        if value <= best[0]:
            best = (value, r.x, r.jac)
    return best[1], best[2], log_


def _run_start(problem: _Problem, theta0: np.ndarray, cost: str, max_nfev: int,
               tr_solver: str, crawl_switch: bool) -> tuple[float, np.ndarray,
                                                            np.ndarray | None, bool]:
    """Solve one local start: (its final cost, end point, Jacobian or None, stalled)."""
    tr = problem.transform
    if cost == 'lsq':
        r = _least_squares(problem.weighted_residuals, theta0, tr, max_nfev, tr_solver,
                           crawl_switch, problem.bic_samples, problem.threads)
        return float(np.sum(r.fun**2)), r.x, r.jac, bool(r.stalled)
    r = minimize(problem.rmse_sum, theta0, method='L-BFGS-B', bounds=list(zip(tr.lo, tr.hi)),
                 options={'maxfun': max_nfev})
    return float(r.fun), r.x, None, False


def _start_job(job) -> tuple[tuple, int]:
    """One start solved in a worker (a parallel_map job): (_run_start's result, evaluations).

    The problem is built again from its arguments there (``_Problem.args``), so the start
    sees exactly what it would have seen in the calling process.
    """
    args, bic_samples, threads, theta0, options = job
    problem = _Problem(*args)
    problem.bic_samples, problem.threads = bic_samples, threads
    return _run_start(problem, theta0, *options), problem.nfev


class _Crawl:
    """least_squares callback: stop (StopIteration) once the solve stalls or crawls.

    ``stalled``: the last CRAWL_WINDOW iterations gained less than STALL_BIC_UNITS / n of
    the cost (``n``: the data's samples; 0: never); ``crawled`` (where ``switch``): less
    than CRAWL_GAIN of it, where the caller goes on with LSMR.
    """

    def __init__(self, n_samples: int = 0, switch: bool = True):
        self.costs: list[float] = []
        self.stall_gain = STALL_BIC_UNITS / n_samples if n_samples > 0 else 0.0
        self.switch = switch
        self.crawled = self.stalled = False

    def __call__(self, intermediate_result) -> None:
        self.costs.append(float(intermediate_result.cost))
        if len(self.costs) <= CRAWL_WINDOW:
            return
        gain = self.costs[-CRAWL_WINDOW - 1] - self.costs[-1]
        if gain < self.stall_gain * self.costs[-1]:
            self.stalled = True
            raise StopIteration
        if self.switch and gain < CRAWL_GAIN * self.costs[-1]:
            self.crawled = True
            raise StopIteration


def _least_squares(fun, theta0: np.ndarray, tr: _Transform, max_nfev: int, tr_solver: str,
                   crawl_switch: bool = True, n_samples: int = 0, threads: int = 1):
    """Solve with least_squares' trf; an exact-solver solve that crawls goes on with LSMR.

    Returns least_squares' result, ``nfev`` counting both parts, ``crawled`` set when the
    switch happened (see CRAWL_GAIN; ``crawl_switch`` False: the exact solver throughout)
    and ``stalled`` when a part stopped on STALL_BIC_UNITS (``n_samples``: the whole data's
    samples; 0: no such stop). ``threads``: for the Jacobian's columns (column_map).
    """
    options = {'bounds': (tr.lo, tr.hi), 'method': 'trf', 'x_scale': 'jac',
               'diff_step': DIFF_STEP, 'ftol': 1e-7, 'xtol': 1e-7,
               'workers': column_map(threads)}
    # LSMR's 2-d subspace needs two unknowns: with one, scipy 1.17 fails where the step
    # meets the trust region's edge (IndexError in solve_trust_region_2d), so one free
    # parameter takes the exact solver, and never switches
    if theta0.size < 2 or tr_solver != 'exact' or not crawl_switch:
        stall = _Crawl(n_samples, switch=False)
        r = least_squares(fun, theta0, max_nfev=max_nfev, callback=stall,
                          tr_solver=tr_solver if theta0.size > 1 else 'exact', **options)
        r.crawled, r.stalled = False, stall.stalled
        return r
    crawl = _Crawl(n_samples)
    r = least_squares(fun, theta0, max_nfev=max_nfev, tr_solver='exact', callback=crawl,
                      **options)
    stalled = crawl.stalled
    if crawl.crawled and r.nfev < max_nfev:
        used = r.nfev
        stall = _Crawl(n_samples, switch=False)
        r = least_squares(fun, r.x, max_nfev=max_nfev - used, tr_solver='lsmr', callback=stall,
                          **options)
        r.nfev += used
        stalled = stall.stalled
    r.crawled, r.stalled = crawl.crawled, stalled
    return r


def _over_noise(value: float, cost: str, n_experiments: int, noise_N: float) -> float:
    """Return a cost as a multiple of the noise: the per-experiment RMS over ``noise_N``.

    ``lsq`` weighs each experiment by 1 / sqrt(n), so its cost is the sum of the
    experiments' mean squared residuals; ``rmse_sum`` is the sum of their RMSE.
    """
    if not noise_N > 0.0:
        return math.nan
    rms = math.sqrt(value / n_experiments) if cost == 'lsq' else value / n_experiments
    return rms / noise_N


def _statistics(problem: _Problem, theta: np.ndarray) -> FitResult:
    """Stage 3 (statistics): predictions, residuals and RMSE at the optimum."""
    params = problem.params(theta)
    preds = problem.built.simulate(params, problem.experiments, problem.max_step_s)
    res = [m - p for m, p in zip(problem.measured, preds)]
    per = [
        {'experiment': e.label, 'rmse_N': float(np.sqrt(np.mean(r**2))), 'n': int(r.size)}
        for e, r in zip(problem.experiments, res)
    ]
    rss = float(sum(np.sum(r**2) for r in res))
    n_samples = int(sum(r.size for r in res))
    return FitResult(
        problem.spec,
        params,
        float(np.mean([p['rmse_N'] for p in per])),
        per,
        preds,
        res,
        n_samples,
        len(problem.free),
        rss,
        nfev=problem.nfev,
    )


def fit(
    spec: ModelSpec,
    experiments: list[Experiment],
    cost: str = 'lsq',
    starts: int | str = 'auto',
    init: dict | None = None,
    fixed: dict | None = None,
    max_step_s: float = FIT_MAX_STEP_S,
    seed: int = 0,
    max_nfev: int | None = None,
    progress: Callable[[str], None] | None = None,
    uncertainty: bool = True,
    bootstrap: int = 20,
    workers: int | None = None,
    perturb: list[str] | None = None,
    sample_mask: list[np.ndarray] | None = None,
    also_from: list[dict] | None = None,
    data_starts: bool | None = None,
    stall_stop: str = 'starts',
    stage: str = 'all',
) -> FitResult:
    """Fit ``spec`` to ``experiments``, in stages: prepare, solve, statistics, uncertainties.

    Parameters
    ----------
    spec : ModelSpec
        Base preset and effects to fit.
    experiments : list of Experiment
        Measurements, each from rest (SI units).
    cost : {"lsq", "rmse_sum"}
        Per-experiment-normalised least squares, or the seed's sum of per-experiment RMSE.
    starts : int or "auto"
        Local starts: the data-scaled guess, then the data-chosen ones (an onset profile,
        the holds' relaxation times, the lag the first optimum's residual asks for; see
        starts.py) and seeded
        perturbations of the guess. An integer n (>= 1) runs the guess and n - 1
        perturbations, plus the data-chosen ones where n > 1; ``"auto"`` (default) up to
        ``starts.auto_start_count(free parameters)``, stopping once CONFIRMATIONS starts
        reached the best within 1 % (``result.starts`` says how many did).
        With more than COARSE_SAMPLES samples per experiment (and no ``sample_mask``) they
        run on a subsample and the best is refined on every sample (``coarse_every`` of
        the result says on which).
    init, fixed : dict
        Starting values / values held fixed (by parameter name, SI units).
    max_step_s : float
        Largest integration step of the simulations (s).
    seed : int
        Seed of the start perturbations and of the bootstrap.
    max_nfev : int or None
        Model evaluations per start (default 30 x (free parameters + 1) for ``lsq``,
        80 x for ``rmse_sum``).
    progress : callable or None
        Receives one line per start and per 5 bootstrap draws.
    uncertainty : bool
        Compute standard errors, correlations and identifiability flags.
    bootstrap : int
        Residual-bootstrap refits used for the standard errors when the covariance is
        unreliable (0: none).
    workers : int or None
        Processes for the starts of an integer ``starts`` and for the bootstrap refits
        (None: every core this process may use). Each start is solved alone and the
        results are read in the starts' order, so the fit is the serial one.
    perturb : list of str or None
        Parameters the later starts perturb (None: every positive one). A warm start
        from a fitted base perturbs only what it adds.
    sample_mask : list of bool ndarray or None
        Per experiment, the samples the fit uses (held-out folds); every experiment is
        still simulated whole and the statistics are over all samples.
    also_from : list of dict or None
        Further starting points, tried after the ``starts`` (e.g. a previous fit of a
        smaller model: the best of all wins, so a warm start never costs the cold ones).
    data_starts : bool or None
        Add the data-chosen starts (onset profile, relaxation times, lag from the residual)
        where more than one start is asked for; False gives the guess and perturbations
        alone (the strategy before starts.py, kept for side-by-side benches); None: the
        module's DATA_STARTS.
    stall_stop : {"starts", "all", "none"}
        Where a solve stops once it stalls on the BIC scale (STALL_BIC_UNITS): in the
        starts of a fit of more than one start, or of its coarse stage (default: there the
        solves are ranked; the best, if it stalled, walks on to the solver's tolerance,
        and so does the full-resolution refinement), in every solve ("all": fits that are
        compared by BIC, not reported, such as the diagnosis' candidates; their parameters
        may end ~0.1 standard error from the optimum), or nowhere.
    stage : {"all", "coarse", "refine"}
        Where the data have a coarse stage (``coarse_every`` > 1): both stages ("all"),
        the coarse stage's starts alone ("coarse": the statistics are those of its optimum
        on every sample, ``refine_nfev`` 0), or the full-resolution refinement alone from
        ``init`` ("refine": ``init`` is a coarse-stage optimum). Without a coarse stage
        every value fits as "all".

    Returns
    -------
    FitResult
    """
    if cost not in ('lsq', 'rmse_sum'):
        raise ConfigurationError(f"cost = {cost!r}; expected 'lsq' or 'rmse_sum'")
    if not experiments:
        raise ConfigurationError('no experiments to fit')
    t_start = time.perf_counter()
    if sample_mask is not None and cost != 'lsq':
        raise ConfigurationError("sample_mask works with cost='lsq' only")
    if sample_mask is not None and [np.size(m) for m in sample_mask] != [
            e.time_s.size for e in experiments]:
        raise ConfigurationError('sample_mask needs one boolean array per experiment, one '
                                 'entry per sample')
    data_starts = DATA_STARTS if data_starts is None else data_starts
    if stage not in ('all', 'coarse', 'refine'):
        raise ConfigurationError(f"stage = {stage!r}; expected 'all', 'coarse' or 'refine'")
    if stall_stop not in ('starts', 'all', 'none'):
        raise ConfigurationError(f"stall_stop = {stall_stop!r}; expected 'starts', 'all' or"
                                 " 'none'")
    workers = default_workers() if workers is None else workers
    n_samples = sum(e.time_s.size for e in experiments)
    # the yardstick of starts="auto": measured on every sample (a subsample's second
    # differences carry the signal's curvature)
    noise_N = noise_sd(experiments) if starts == 'auto' else math.nan
    every = coarse_every(experiments) if cost == 'lsq' and sample_mask is None else 1
    if every > 1:
        # the starts on every m-th sample; the best refined on all of them
        if stage == 'refine':
            found, coarse_nfev, starts_log = init, 0, StartLog()
        else:
            coarse = _Problem(spec, [_subsample(e, every) for e in experiments], init, fixed,
                              max_step_s)
            coarse.bic_samples = 0 if stall_stop == 'none' else n_samples
            coarse.threads = workers
            # no crawl switch in the coarse stage: there the exact solver's crawl walks the
            # valley at 1/m of the cost, and LSMR, stopping sooner, left that walk to the
            # full-resolution refinement (CRAWL_GAIN)
            theta, _, starts_log = _solve(coarse, cost, starts, seed, max_nfev, progress,
                                          perturb, also_from, data_starts, noise_N,
                                          crawl_switch=False,
                                          finish_stalled=stall_stop == 'starts',
                                          workers=workers)
            found = dict(coarse.guess, **coarse.transform.to_values(theta))
            coarse_nfev = coarse.nfev
        problem = _Problem(spec, experiments, found, fixed, max_step_s)
        problem.bic_samples = n_samples if stall_stop == 'all' else 0
        problem.nfev = coarse_nfev  # counted as evaluations, though each costs 1/m
        problem.threads = workers
        cap = REFINE_NFEV * (len(problem.free) + 1)
        if stage == 'coarse':
            theta, jac = problem.transform.to_theta(problem.guess), None
        else:
            theta, jac, _ = _solve(problem, cost, 1, seed, cap, progress,
                                   tr_solver=REFINE_TR_SOLVER)
        refined = (problem.nfev - coarse_nfev, cap * (len(problem.free) + 1))
    else:
        problem = _Problem(spec, experiments, init, fixed, max_step_s, sample_mask)
        problem.threads = workers
        # one start (a bootstrap or held-out refit from an optimum) has nothing to rank
        ranked = stall_stop == 'starts' and (bool(also_from) or starts != 1)
        problem.bic_samples = n_samples if stall_stop == 'all' or ranked else 0
        # a held-out refit of data that would have a coarse stage: full resolution from an
        # optimum, as the refinement
        large = sample_mask is not None and cost == 'lsq' and coarse_every(experiments) > 1
        theta, jac, starts_log = _solve(problem, cost, starts, seed, max_nfev, progress,
                                        perturb, also_from, data_starts, noise_N,
                                        tr_solver=REFINE_TR_SOLVER if large else 'exact',
                                        finish_stalled=ranked, workers=workers)
    result = _statistics(problem, theta)
    result.coarse_every = every
    if every > 1:
        result.refine_nfev, result.refine_cap = refined
    result.starts = starts_log.as_dict()
    if uncertainty:
        if jac is None:
            jac = _jacobian(problem.weighted_residuals, theta, problem.transform)
        _uncertainty(result, jac, theta, problem.transform, experiments)
        if bootstrap and result.correlation is None:
            _bootstrap(result, spec, experiments, bootstrap, max_step_s, seed, progress,
                       workers)
    result.elapsed_s = time.perf_counter() - t_start
    return result


#: starts of :func:`check_optimum` (the identification issue's reference: the best of 30)
CHECK_STARTS = 30
#: a reported optimum within this factor of the best RMSE found counts as the optimum
OPTIMUM_TOLERANCE = 1.01


@dataclass
class OptimumCheck:
    """Whether a fit's optimum is the best that many starts find.

    Attributes
    ----------
    reported_rmse_N, best_rmse_N : float
        The fit's RMSE and the best of the check's starts (N).
    starts : dict
        The check's :class:`~tissue_sim_ros.core.identification.starts.StartLog` figures.
    best : FitResult
        The check's best fit (the reported one where none was better).
    """

    reported_rmse_N: float
    best_rmse_N: float
    starts: dict
    best: FitResult

    @property
    def ratio(self) -> float:
        """Return the reported RMSE over the best found."""
        return self.reported_rmse_N / max(self.best_rmse_N, 1e-300)

    @property
    def is_optimum(self) -> bool:
        """Return true when no start found an RMSE OPTIMUM_TOLERANCE below the reported."""
        return self.ratio <= OPTIMUM_TOLERANCE

    def describe(self) -> str:
        """Return the verdict in one line."""
        n, run = self.starts.get('at_best', 0), self.starts.get('run', 0)
        if self.is_optimum:
            return (f'the reported optimum is the best found: {run} starts, none lower than '
                    f'{self.reported_rmse_N:.4g} N by {(OPTIMUM_TOLERANCE - 1) * 100:g} %; '
                    f'{n} of them reached it')
        moved = ', '.join(
            f'{p.name} {self.best.params[p.name].value:.4g}' for p in self.best.params
            if p.name in self.starts.get('differs', ()))
        return (f'NOT the optimum: {n} of {run} starts reached RMSE {self.best_rmse_N:.4g} N, '
                f'{self.ratio:.3g}x lower than the reported {self.reported_rmse_N:.4g} N'
                + (f' (there {moved})' if moved else ''))

    def as_dict(self) -> dict:
        """Return the check as JSON-ready data."""
        return {'reported_rmse_N': self.reported_rmse_N, 'best_rmse_N': self.best_rmse_N,
                'ratio': self.ratio, 'is_optimum': self.is_optimum, 'starts': self.starts,
                'best_params': self.best.params.values()}


def check_optimum(result: FitResult, experiments: list[Experiment],
                  starts: int = CHECK_STARTS, seed: int = 1,
                  progress: Callable[[str], None] | None = None,
                  max_step_s: float = FIT_MAX_STEP_S, cost: str = 'lsq') -> OptimumCheck:
    """Refit ``result.spec`` from ``starts`` starts and compare with ``result``.

    The starts are the data-scaled guess, the data-chosen ones and ``starts - 1``
    perturbations drawn with another ``seed`` than the fit's, plus the reported optimum
    itself (so the check never reports worse than the fit); ``cost`` as the fit's.
    """
    again = fit(result.spec, experiments, cost=cost, starts=starts, seed=seed,
                progress=progress, uncertainty=False, also_from=[result.params.values()],
                max_step_s=max_step_s)
    best = again if again.rmse_N < result.rmse_N else result
    figures = dict(again.starts)
    figures['differs'] = [
        p.name for p in best.params
        if not math.isclose(p.value, result.params[p.name].value, rel_tol=0.05, abs_tol=1e-12)]
    return OptimumCheck(result.rmse_N, best.rmse_N, figures, best)


def evaluation_seconds(spec: ModelSpec, experiments: list[Experiment],
                       init: dict | None = None, max_step_s: float = FIT_MAX_STEP_S
                       ) -> tuple[float, int]:
    """Return (seconds of one model evaluation at ``init``, free parameters) of a fit.

    Timed once, after a first evaluation that compiles what it needs: what a fit of
    ``spec`` costs per evaluation on these data, for scheduling independent fits (a power-law
    damper's evaluation took 3.3x the others' on a 1 kHz record).
    """
    problem = _Problem(spec, experiments, init, None, max_step_s)
    theta = problem.transform.to_theta(problem.guess)
    problem.weighted_residuals(theta)
    t0 = time.perf_counter()
    problem.weighted_residuals(theta)
    return time.perf_counter() - t0, len(problem.free)


def subset_refit_starts(spec: ModelSpec, experiments: list[Experiment], values: dict,
                        sample_masks: list[list[np.ndarray]], fixed: dict | None = None,
                        max_step_s: float = FIT_MAX_STEP_S) -> list[dict]:
    """Return, per subset of the samples, a start for its refit from a full-data optimum.

    Each start is the Gauss-Newton step of the subset's least squares from ``values`` with
    the full-data Jacobian (one Jacobian for every subset, the infinitesimal jackknife's
    linearisation), in the optimiser's coordinates and within its bounds; directions the
    finite-difference sensitivities do not resolve (singular values below DIFF_STEP of the
    largest, columns scaled) do not move. Where the step does not lower the subset's cost
    (a model far from linear over it), the start is ``values`` itself.

    Parameters
    ----------
    spec, experiments, values, fixed
        The model, its data, the full-data fitted values and those held fixed (SI units).
    sample_masks : list of list of bool ndarray
        Per subset, per experiment, the samples its refit uses (as ``fit``'s ``sample_mask``).

    Returns
    -------
    list of dict
        One start per subset (parameter values, SI units).

    Notes
    -----
    Measured on a 1 kHz record (4 experiments, 98 574 samples, a base without the hidden
    sensor lag, 4 held-out folds): refits from these starts reached the same held-out error
    (4 digits) in 3 folds with 68-125 evaluations instead of 75-537; in the fourth, where the
    base is far from linear, the step raised the fold's cost, so that refit started at the
    optimum as before (and ran to its cap).
    """
    problem = _Problem(spec, experiments, values, fixed, max_step_s)
    theta = problem.transform.to_theta(problem.guess)
    r_full = problem.weighted_residuals(theta)
    jac = _jacobian(problem.weighted_residuals, theta, problem.transform)
    full_w = np.concatenate([np.full(e.time_s.size, w)
                             for e, w in zip(experiments, problem.weights)])
    scale = np.linalg.norm(jac, axis=0)
    scale[scale == 0.0] = 1.0
    steps = []
    for masks in sample_masks:
        # the subset's weights (as its refit's) relative to the full data's
        rows = np.concatenate(_mask_weights(masks)) / full_w
        a = jac * rows[:, None] / scale
        step, *_ = np.linalg.lstsq(a, -r_full * rows, rcond=DIFF_STEP)
        steps.append((rows, np.clip(theta + step / scale, problem.transform.lo + 1e-12,
                                    problem.transform.hi - 1e-12)))
    out = []
    for rows, moved in steps:
        before = float(np.sum((r_full * rows) ** 2))
        after = float(np.sum((problem.weighted_residuals(moved) * rows) ** 2))
        out.append(dict(problem.guess, **problem.transform.to_values(moved))
                   if after < before else dict(values))
    return out


def coarse_every(experiments: list[Experiment]) -> int:
    """Return m: a fit's starts run on every m-th sample (1: on all; see COARSE_SAMPLES)."""
    n = max(e.time_s.size for e in experiments)
    return max(1, math.ceil(n / COARSE_SAMPLES))


def _subsample(e: Experiment, every: int) -> Experiment:
    """Return every ``every``-th sample of ``e``, its first and last kept."""
    idx = np.unique(np.concatenate([np.arange(0, e.time_s.size, every), [e.time_s.size - 1]]))
    return replace(e, time_s=e.time_s[idx], depth_m=e.depth_m[idx], force_N=e.force_N[idx])


def _jacobian(fun, theta, tr) -> np.ndarray:
    f0 = fun(theta)
    jac = np.empty((f0.size, theta.size))
    for j in range(theta.size):
        h = 1e-5 * max(1.0, abs(theta[j]))
        t = theta.copy()
        t[j] += h
        jac[:, j] = (fun(t) - f0) / h
    return jac


def _uncertainty(
    result: FitResult,
    jac: np.ndarray,
    theta: np.ndarray,
    tr: _Transform,
    experiments: list[Experiment],
) -> None:
    """Stage 4 (uncertainties): covariance, correlations and identifiability flags.

    Covariance from the Jacobian (delta method back to parameter units), correlations,
    and identifiability flags.
    """
    # the residuals were weighted by 1/sqrt(n_e): undo it so s^2 is the per-sample variance
    row_w = np.concatenate([np.full(e.time_s.size, math.sqrt(e.time_s.size)) for e in experiments])
    j = jac * row_w[:, None]
    dof = max(result.n_samples - result.n_free, 1)
    s2 = result.rss / dof
    jtj = j.T @ j
    cond = np.linalg.cond(jtj) if jtj.size else 0.0
    if not np.isfinite(cond) or cond > 1e14:
        result.flags.append(
            f'covariance unreliable (condition number {cond:.1e}): some parameters are not '
            'identifiable from these data; standard errors set to NaN'
        )
        result.std_error = {n: math.nan for n in tr.free}
        result.correlation = None
        return
    cov = s2 * np.linalg.inv(jtj)
    sd = np.sqrt(np.clip(np.diag(cov), 0.0, None))
    result.correlation = cov / np.outer(np.where(sd > 0, sd, 1), np.where(sd > 0, sd, 1))
    for n, is_log, t, s in zip(tr.free, tr.log, theta, sd):
        value = math.exp(t) if is_log else float(t)
        se = value * s if is_log else s
        result.std_error[n] = float(se)
        if is_log and s > 1.0:
            result.flags.append(
                f'{n}: relative standard error {s * 100:.0f} % - not identifiable from these data'
            )
    if result.correlation is not None:
        c = result.correlation
        for a in range(len(tr.free)):
            for b in range(a + 1, len(tr.free)):
                if abs(c[a, b]) > 0.99:
                    result.flags.append(
                        f'{tr.free[a]} and {tr.free[b]} correlate ({c[a, b]:+.3f}): only their '
                        'combination is determined'
                    )


def _bootstrap_refit(job) -> FitResult:
    """One bootstrap refit (spec, resampled experiments, init, max_step_s, max_nfev)."""
    spec, fake, init, max_step_s, max_nfev = job
    return fit(spec, fake, starts=1, init=init, max_step_s=max_step_s, uncertainty=False,
               max_nfev=max_nfev)


def _bootstrap(
    result: FitResult,
    spec: ModelSpec,
    experiments: list[Experiment],
    n: int,
    max_step_s: float,
    seed: int,
    progress,
    workers: int = 2,
) -> None:
    """Set standard errors from a residual bootstrap.

    Standard errors from refits to the model plus resampled residuals (where the
    covariance cannot be trusted); spreads of log-parameters beyond 1 decade are flagged.
    """
    rng = np.random.default_rng(seed + 1)
    # every resampled data set drawn first, in order, so the result does not depend on how
    # the refits are scheduled (they run on the worker processes: parallel_map)
    fakes = [
        [e.with_force(pred + rng.choice(res, res.size, replace=True))
         for e, pred, res in zip(experiments, result.predictions, result.residuals)]
        for _ in range(n)
    ]

    init, nfev = result.params.values(), 8 * (len(result.params) + 1)
    done = []

    def report(job, f):
        done.append(f)
        if progress and len(done) % 5 == 0:
            progress(f'bootstrap {len(done)}/{n}')

    refits = parallel_map(_bootstrap_refit, [(spec, fake, init, max_step_s, nfev)
                                             for fake in fakes], workers, report)
    draws = {p.name: [f.params[p.name].value for f in refits] for p in result.params}
    result.std_error = {k: float(np.std(v, ddof=1)) for k, v in draws.items()}
    result.flags.append(f'standard errors from a {n}-draw residual bootstrap')
    for k, v in draws.items():
        v = np.asarray(v)
        if np.all(v > 0) and np.std(np.log10(v)) > 1.0:
            result.flags.append(
                f'{k}: bootstrap spread over more than a decade - not identifiable'
            )


def element_contributions(
    spec: ModelSpec,
    params: ParameterSet,
    experiments: list[Experiment],
    max_step_s: float = FIT_MAX_STEP_S,
) -> dict:
    """Return the share of the peak force each spring-bearing element carries.

    Share of the peak force carried by each spring-bearing element: the largest change of
    force when its stiffness is set to zero, over the largest force (fraction).
    """
    built = spec.build()
    full = built.simulate(params, experiments, max_step_s)
    peak = max(float(np.max(np.abs(f))) for f in full) or 1.0
    out = {}
    for p in params:
        if p.name.startswith('k') and not p.name.startswith('kappa') and p.value > 0:
            without = built.simulate(params.with_values({p.name: 0.0}), experiments, max_step_s)
            out[p.name] = max(float(np.max(np.abs(a - b))) for a, b in zip(full, without)) / peak
    return out


def contribution_flags(contrib: dict, threshold: float = 0.01) -> list[str]:
    """Return flags for elements that carry less than ``threshold`` of the force."""
    return [
        f'{name}: its element carries {share * 100:.2f} % of the peak force (< {threshold * 100:g}'
        ' %): not identifiable; consider removing it'
        for name, share in contrib.items()
        if share < threshold
    ]
