"""Compare a model with measurements, localise where it fails, find the missing effect.

1. Fit the model; estimate the measurement noise from the data alone (second differences).
2. Localise: per experiment and phase (loading / hold / unloading) RMSE, max error, bias;
   failure regions where the residual is systematic rather than noise (a moving mean beyond
   4 standard errors of the noise, plus a runs test), with time span, depth range, rate and
   sign (model too stiff / too soft).
3. For every applicable effect of the catalog: fit model + effect (warm start), score by
   BIC and, for the best, by its error on held-out samples (interleaved time blocks of
   every experiment, parameters the data do not determine kept fixed); measure how much
   of the systematic residual it removes and where.
4. Recommend the best effect only when the evidence is significant against the noise;
   otherwise say the residual is consistent with noise and recommend nothing.

Effects whose visibility depends on the protocol (relaxation, rate dependence, residual
stress, sensor dynamics, damage) are tried only where these data could show them: their
signature at a plausible size, beyond what the fitted base absorbs, is scored against the
noise on the BIC scale (identifiability.py). Those no plausible size of which would show are
not tried: they are reported as *not identifiable from these data*, with that figure and
the experiment that would identify them, never as absent.
"""

from __future__ import annotations

from dataclasses import dataclass, field
import logging
import math
import time
from typing import Callable

import numpy as np

from tissue_sim_ros.core.identification.effects import (
    effect_of,
    EFFECTS,
    form_of,
    ModelSpec,
    split_effect,
)
from tissue_sim_ros.core.identification.fitting import (
    coarse_every,
    contribution_flags,
    element_contributions,
    evaluation_seconds,
    fit,
    FitResult,
    subset_refit_starts,
)
from tissue_sim_ros.core.identification.identifiability import (
    BIC_SIGNIFICANT,
    Detectability,
    detectability,
)
from tissue_sim_ros.core.identification.noise import (
    coloured_noise,
    estimate_noise,
    NOISE_CONSISTENT,
    RHO_COLOURED,
)
from tissue_sim_ros.core.identification.parallel import default_workers, parallel_map
from tissue_sim_ros.core.identification.protocol import not_identifiable, protocol_coverage
from tissue_sim_ros.core.identification.signature import describe_shares, residual_shares
from tissue_sim_ros.core.identification.starts import describe_starts
from tissue_sim_ros.core.io.experiment import Experiment


__all__ = [
    'estimate_noise',
    'phase_labels',
    'failure_regions',
    'diagnose',
    'Diagnosis',
    'diagnose_iteratively',
    'applicable_effects',
    'protocol_limits',
]

log = logging.getLogger(__name__)

WINDOW = 25  # samples of the moving mean (0.4 s at 62.5 Hz)
REGION_SIGMAS = 4.0  # moving mean beyond this many standard errors is systematic
# candidates that get the leave-one-experiment-out check: the recommendation looks at the
# best one only, and each check is one refit per experiment (most of a round's time)
CV_TOP = 1
# iterations per start of a candidate fit, per parameter (+1): warm-started at the base's
# optimum, a candidate converges in a few; the rest is the base's undetermined parameters
# crawling along their valley (a third of a diagnosis' time at the fit's default of 30)
CANDIDATE_NFEV = 15
# residual-bootstrap refits for the baseline's standard errors where its covariance is
# unreliable: enough for the order of magnitude the report shows (fit's default is 20)
BOOTSTRAP_DRAWS = 8
# an effect is recommended only if it removes at least this fraction of the systematic
# residual power, or clears a failure region
MIN_SYSTEMATIC_REMOVED = 0.05
# ... and at least this fraction when the protocol leaves catalog effects untested
MIN_SHARE_UNTESTED = 0.5


def phase_labels(e: Experiment) -> np.ndarray:
    """Return 'loading', 'hold' or 'unloading' per sample, from the depth rate."""
    rate = np.gradient(e.depth_m, e.time_s)
    thr = max(1e-6, 0.02 * float(np.max(np.abs(rate))))
    lab = np.full(e.time_s.size, 'hold', dtype=object)
    lab[rate > thr] = 'loading'
    lab[rate < -thr] = 'unloading'
    return lab


def _moving_mean(r: np.ndarray, w: int) -> np.ndarray:
    w = max(1, min(w, r.size))
    c = np.cumsum(np.concatenate([[0.0], r]))
    mm = (c[w:] - c[:-w]) / w
    pad = w // 2
    return np.concatenate([np.full(pad, mm[0]), mm, np.full(r.size - mm.size - pad, mm[-1])])


def runs_test_z(r: np.ndarray) -> float:
    """Wald-Wolfowitz runs test on residual signs: large negative z = systematic (too few runs)."""
    s = r > 0
    n1, n2 = int(s.sum()), int((~s).sum())
    if n1 == 0 or n2 == 0:
        return -math.inf
    runs = 1 + int(np.sum(s[1:] != s[:-1]))
    mu = 2.0 * n1 * n2 / (n1 + n2) + 1.0
    var = 2.0 * n1 * n2 * (2.0 * n1 * n2 - n1 - n2) / ((n1 + n2) ** 2 * (n1 + n2 - 1))
    return (runs - mu) / math.sqrt(var) if var > 0 else 0.0


def failure_regions(
    e: Experiment, residual: np.ndarray, noise_N: float, window: int = WINDOW
) -> list[dict]:
    """Spans where the residual (measured - model) is systematic."""
    mm = _moving_mean(residual, window)
    thr = REGION_SIGMAS * noise_N / math.sqrt(window)
    bad = np.abs(mm) > thr
    out = []
    i = 0
    rate = np.gradient(e.depth_m, e.time_s)
    phases = phase_labels(e)
    while i < bad.size:
        if not bad[i]:
            i += 1
            continue
        j = i
        while j + 1 < bad.size and bad[j + 1] and np.sign(mm[j + 1]) == np.sign(mm[i]):
            j += 1
        if j - i + 1 >= max(3, window // 2):
            sl = slice(i, j + 1)
            mean = float(np.mean(residual[sl]))
            ph, counts = np.unique(phases[sl], return_counts=True)
            out.append(
                {
                    'experiment': e.label,
                    't_start_s': float(e.time_s[i]),
                    't_end_s': float(e.time_s[j]),
                    'depth_min_m': float(np.min(e.depth_m[sl])),
                    'depth_max_m': float(np.max(e.depth_m[sl])),
                    'rate_m_per_s': float(np.median(rate[sl])),
                    'phase': str(ph[np.argmax(counts)]),
                    'mean_residual_N': mean,
                    'sign': 'model too soft' if mean > 0 else 'model too stiff',
                }
            )
        i = j + 1
    return out


def regions_cleared(failures: list[dict], experiments: list[Experiment],
                    residuals: list[np.ndarray], noise_N: float) -> list[dict]:
    """Return the regions of ``failures`` that no failure region of ``residuals`` overlaps.

    ``residuals``: a candidate's (measured - model, N), one array per experiment; regions
    of the same experiment overlap when their time spans do.
    """
    # the candidate's regions once per experiment: computed per baseline region, a 1 kHz
    # cell with 113 regions and 12 candidates spent 46 of its 71 s here
    theirs: dict[str, list] = {}
    for e, r in zip(experiments, residuals):  # (labels can repeat)
        theirs.setdefault(e.label, []).extend(failure_regions(e, r, noise_N))
    return [reg for reg in failures
            if not any(r2['t_start_s'] <= reg['t_end_s'] and r2['t_end_s'] >= reg['t_start_s']
                       for r2 in theirs.get(reg['experiment'], ()))]


def phase_table(experiments: list[Experiment], residuals: list[np.ndarray]) -> list[dict]:
    """RMSE, max |error| and bias per experiment and phase."""
    rows = []
    for e, r in zip(experiments, residuals):
        lab = phase_labels(e)
        for ph in ('loading', 'hold', 'unloading'):
            m = lab == ph
            if m.sum() >= 3:
                rows.append(
                    {
                        'experiment': e.label,
                        'phase': ph,
                        'n': int(m.sum()),
                        'rmse_N': float(np.sqrt(np.mean(r[m] ** 2))),
                        'max_abs_N': float(np.max(np.abs(r[m]))),
                        'bias_N': float(np.mean(r[m])),
                    }
                )
    return rows


def systematic_rms(experiments: list[Experiment], residuals: list[np.ndarray]) -> float:
    """RMS of the moving-mean residual: the part that is not noise (N)."""
    sq = [np.mean(_moving_mean(r, WINDOW) ** 2) for r in residuals]
    return float(math.sqrt(np.mean(sq)))


def protocol_limits(spec: ModelSpec, experiments: list[Experiment]) -> dict:
    """``{"viscous_part": experiment that would identify it}`` where the data have no time.

    The protocol's own reading (protocol.py: no hold, one loading rate, no unloading), for
    the dampers a model already has; the catalog effects are judged by
    :func:`identifiability_limits`, from the data.
    """
    cov = protocol_coverage([(e.time_s, e.depth_m) for e in experiments],
                            repeated=sum(1 for e in experiments if e.index_in_specimen > 0))
    viscous = any(n.startswith('b') for n in spec.build().model.parameter_names)
    return not_identifiable(cov, (), viscous)


def identifiability_limits(spec: ModelSpec, base: FitResult, experiments: list[Experiment],
                           noise_N: float, noise_rho: float = 0.0, workers: int | None = None
                           ) -> tuple[dict, dict[str, Detectability]]:
    """Return ``({effect or "viscous_part": why not identifiable}, {effect: Detectability})``.

    Each effect whose visibility depends on the protocol is scored from the fitted base
    (:func:`identifiability.detectability`); the text of one that these data cannot show
    gives the figure and the experiment that would.
    """
    scores = detectability(spec, base.params.values(), experiments, noise_N, noise_rho,
                           residual_N=math.sqrt(base.rss / max(base.n_samples, 1)),
                           workers=workers)
    limits = protocol_limits(spec, experiments)
    limits.update({k: _limit_text(d) for k, d in scores.items() if not d.identifiable})
    return limits, scores


def _limit_text(d: Detectability) -> str:
    return (f'{d.needs}; at {d.probe} a refit of the base leaves'
            f' {d.signature_over_noise:.2g} x {d.against} of its signature, expected dBIC'
            f' {d.delta_bic:+.1f} against {BIC_SIGNIFICANT:g}')


FORMS_TRIED = 2  # finite-strain laws fitted in full (the most promising ones)
MAX_SPECIMENS = 64  # specimen_stiffness has a factor sscale2..sscale64 (effects.py)
SHORT_FIT_NFEV = 40  # model evaluations of the short fit that ranks the forms


def finite_strain_forms(experiments: list[Experiment], n: int = FORMS_TRIED,
                        spec: ModelSpec | None = None, workers: int = 1) -> list[str]:
    """Return the ``n`` most promising finite-strain laws (forms) for these data.

    Every law is fitted to the loading data read as elastic (the database's way); laws
    whose moduli cancel (presets_fit.cancellation_ratio) are left out, as they fit by
    cancellation and extrapolate badly. With ``spec``, the rest are ranked by a short fit
    of ``spec`` + the law (the viscous part shares the force, so the elastic reading alone
    ranks laws wrongly on rate-dependent data). Empty when the specimen geometry is unknown.
    """
    from tissue_sim_ros.core.identification.fitting import elastic_curve, specimen_geometry
    from tissue_sim_ros.core.identification.materials import fit_law
    from tissue_sim_ros.core.identification.presets_fit import cancellation_ratio, MAX_CANCELLATION
    from tissue_sim_ros.core.mechanics.hyperelastic import LAWS
    from tissue_sim_ros.errors import ConfigurationError

    try:
        geo = specimen_geometry(experiments)
    except ConfigurationError:
        return []
    curve = elastic_curve(experiments, geo)
    scored = []
    for law_id, law_ in LAWS.items():
        fitted = fit_law(law_, curve, refine=2)
        if cancellation_ratio(law_id, list(fitted.parameters.values())) <= MAX_CANCELLATION:
            scored.append((fitted.AIC, law_id))
    ranked = sorted(scored)
    if spec is not None and len(ranked) > n:
        laws = [law_id for _, law_id in ranked]
        rss = parallel_map(_short_fit_rss, [(spec.plus(f'finite_strain:{law_id}'), experiments,
                                             workers) for law_id in laws], workers)
        ranked = sorted(zip(rss, laws))
    return [f'finite_strain:{law_id}' for _, law_id in ranked[:n]]


def _short_fit_rss(job) -> float:
    """Residual sum of squares of a short fit of (spec, experiments) (a parallel_map job)."""
    spec, experiments, workers = job
    return fit(spec, experiments, starts=1, max_nfev=SHORT_FIT_NFEV, uncertainty=False,
               workers=workers).rss


def applicable_effects(spec: ModelSpec, experiments: list[Experiment],
                       workers: int = 1, limits: dict | None = None,
                       only: frozenset | None = None,
                       skip: frozenset | None = None) -> list[str]:
    """Return the effects (with their forms) that can extend ``spec``, but those in ``limits``.

    The catalog's and the user's alike (effect_api.EFFECTS). ``workers``: processes for the
    short fits that rank the finite-strain laws; ``limits``: effects these data cannot
    identify (:func:`identifiability_limits`); ``only``/``skip``: ids to keep to / leave out.
    """
    limits = limits or {}
    have = spec.kinds
    out = []
    for eid, eff in EFFECTS.items():
        if eid in have or not eff.applicable(spec) or eid in limits:
            continue
        if (only is not None and eid not in only) or (skip and eid in skip):
            continue
        out += eff.candidates(spec, experiments, workers)
    return out


@dataclass
class Diagnosis:
    """Everything the diagnosis found (see ``to_json`` for the CLI contract)."""

    spec: ModelSpec
    baseline: FitResult
    noise_N: float
    phases: list
    failures: list
    runs_z: dict
    candidates: list
    recommended: str | None
    explanation: str
    fits: dict = field(default_factory=dict, repr=False)
    elapsed_s: float = 0.0
    not_identifiable: dict = field(default_factory=dict)
    noise_rho: float = 0.0
    identifiability: dict = field(default_factory=dict)
    residual_signature: list = field(default_factory=list)

    def to_json(self) -> dict:
        return {
            'model': self.spec.base,
            'effects': list(self.spec.effects),
            'baseline': {
                'rmse_N': self.baseline.rmse_N,
                'bic': self.baseline.bic,
                'per_experiment': self.baseline.per_experiment,
                'flags': self.baseline.flags,
                'params': {p.name: p.value for p in self.baseline.params},
            },
            'noise_N': self.noise_N,
            'noise_lag1_correlation': self.noise_rho,
            'phases': self.phases,
            'failures': self.failures,
            'runs_test_z': self.runs_z,
            'candidates': self.candidates,
            'recommended': self.recommended,
            'explanation': self.explanation,
            'not_identifiable': self.not_identifiable,
            'identifiability': {k: d.as_dict() for k, d in self.identifiability.items()},
            'residual_signature': self.residual_signature,
            'elapsed_s': self.elapsed_s,
        }


def _fit_candidate(job) -> FitResult:
    """Fit ``spec`` + one effect, warm-started from the baseline (a parallel_map job).

    ``stage``: as :func:`~tissue_sim_ros.core.identification.fitting.fit`'s ("refine":
    ``init`` is the candidate's own coarse-stage optimum); ``workers``: the diagnosis', for
    the fit's starts where the candidate runs in the calling process (a worker of a pool
    solves its starts itself), so a diagnosis with ``workers=1`` stays in one process.
    """
    spec, eid, experiments, starts, init, stage, workers = job
    cspec = spec.plus(eid)
    names = cspec.build().parameter_names
    added = [n for n in names if n not in init]
    # compared by BIC, not reported: every solve may stop on a stall (fitting.STALL_BIC_UNITS)
    return fit(cspec, experiments, starts=starts, init=init, uncertainty=False,
               perturb=added, max_nfev=CANDIDATE_NFEV * (len(names) + 1), stall_stop='all',
               stage=stage, workers=workers)


def refined_candidates(coarse: dict, bic_scale: float) -> list[str]:
    """Return the candidates whose coarse-stage fit is refined at full resolution.

    ``coarse``: effect id -> its coarse-stage FitResult (statistics on every sample). Every
    form of the effect whose coarse optimum has the lowest BIC is refined, and every
    candidate within REFINE_BEHIND_BIC of it (on the diagnosis' BIC scale); the rest keep
    their coarse optimum, which a refinement could not bring near the best.
    """
    best = min(coarse, key=lambda e: coarse[e].bic)
    kind, floor = split_effect(best)[0], coarse[best].bic
    return [e for e, f in coarse.items()
            if split_effect(e)[0] == kind or (f.bic - floor) * bic_scale <= REFINE_BEHIND_BIC]


def _candidate_cost(spec: ModelSpec, eid: str, experiments: list[Experiment],
                    init: dict) -> float:
    """Return a candidate fit's expected cost (s): one evaluation's time x (parameters + 1).

    The schedule's figure (parallel_map ``costs``): on a 1 kHz lag cell the candidate with a
    power-law damper (43 ms per evaluation, the others 13-16 ms) was handed out last and ran
    27 s alone while the other core idled.
    """
    seconds, n_free = evaluation_seconds(spec.plus(eid), experiments, init)
    return seconds * (n_free + 1)


# a candidate this far behind the best at its coarse-stage optimum (both evaluated on every
# sample, diagnosis BIC units) is not refined at full resolution: over 28 grid cells with a
# coarse stage (250 Hz-1 kHz) a refinement lowered a candidate's BIC by 292 units at most,
# and the kinds of effect that were not best were 810-42 800 units behind (the clean cells:
# everything within 20 units, so everything refined); over 13 more cells (docs/diagnosis.md)
# another kind's refinement gained 480 units at most (about 320 on a coloured-noise scale
# where it gained 1 827 unscaled), and no other kind stood between 1 000 and 4 000 behind
REFINE_BEHIND_BIC = 1000.0
CV_FOLDS = 4  # held-out folds; each holds out every 4th time block of every experiment
CV_BLOCK_WINDOWS = 2  # a block lasts at least this many moving-mean windows
# a parameter whose relative standard error exceeds this is not determined by the data: the
# held-out refits keep it at its full-data value (else the check scores its wandering)
CV_FIX_RELATIVE_SE = 1.0
# the held-out gain must be consistent over the blocks (paired t, HeldOut.improvement_t)
# or beyond what the noise gives (HeldOut.improvement_z): an effect acting after steps
# only (sensor lag) wins a few blocks by a lot, which the paired t cannot see (5 ms lags
# with dBIC -236 to -5549 and 34-76 % of the systematic residual removed had t = 1.2-1.4)
CV_T_MIN = 2.0
# z of the held-out gain over its noise sd: 3 sd (one-sided p = 0.13 %), so that a noise
# estimate 30 % low (z inflated 1.4x) still keeps a chance gain below 2.1 sd
CV_Z_MIN = 3.0


def held_out_folds(experiments: list[Experiment], folds: int = CV_FOLDS) -> list[list[np.ndarray]]:
    """Return, per fold, per experiment, the held-out samples (boolean masks).

    Interleaved time blocks (block ``i`` of experiment ``j`` is held out in fold ``(i + j)
    mod folds``), so every fold trains on every experiment, kind of loading and phase: the
    check asks whether a model predicts unseen samples, not whether a fit on three kinds
    of experiment extrapolates to a fourth (which, with slow branches, fails for the right
    model too). Blocks of at least ``CV_BLOCK_WINDOWS`` moving-mean windows keep
    correlated noise from leaking across a fold's edges.
    """
    out: list[list[np.ndarray]] = [[] for _ in range(folds)]
    for j, e in enumerate(experiments):
        n = e.time_s.size
        block = max(CV_BLOCK_WINDOWS * WINDOW, math.ceil(n / (10 * folds)))
        # shifted by the experiment's index: protocols start alike (a step 0.3 s in), and
        # without the shift one fold held out every experiment's step, so its refit never
        # saw one (a lag it then could not predict failed the check)
        which = (np.arange(n) // block + j) % folds
        for k in range(folds):
            out[k].append(which == k)
    return out


def undetermined(result: FitResult) -> list[str]:
    """Return the positive parameters of a fit whose relative standard error exceeds 1."""
    out = []
    for p in result.params:
        se = result.std_error.get(p.name, math.nan)
        if p.value > 0 and math.isfinite(se) and se > CV_FIX_RELATIVE_SE * p.value:
            out.append(p.name)
    return out


def _held_out_job(job) -> tuple[np.ndarray, np.ndarray]:
    """Fit one fold's training samples; return its held-out blocks' errors and residuals.

    A parallel_map job: (mean squared error of each held-out block, N^2; the held-out
    residuals, N), both in experiment order, then time order.
    """
    spec, experiments, start, fixed, held_out, max_nfev, workers = job
    f = fit(spec, experiments, starts=1, init=start, fixed=fixed, max_nfev=max_nfev,
            uncertainty=False, sample_mask=[~m for m in held_out], workers=workers)
    out = []
    for r, m in zip(f.residuals, held_out):
        edges = np.flatnonzero(np.diff(np.concatenate([[0], m.astype(np.int8), [0]])))
        out += [float(np.mean(r[i:j] ** 2)) for i, j in zip(edges[::2], edges[1::2])]
    return np.array(out), np.concatenate([r[m] for r, m in zip(f.residuals, held_out)])


@dataclass(frozen=True)
class HeldOut:
    """A model's error on held-out samples.

    Attributes
    ----------
    rmse_N : float
        Root mean square error over all held-out blocks (N).
    block_mse_N2 : ndarray
        Mean squared error of each held-out block (N^2), the same blocks for every model.
    """

    rmse_N: float
    block_mse_N2: np.ndarray
    residuals_N: np.ndarray | None = None

    def improvement_t(self, other: 'HeldOut') -> float:
        """Paired t statistic of how much better this model predicts the blocks than ``other``.

        Blocks are the units (each a fresh part of the record the fit did not see): the
        mean per-block drop of the squared error over its standard error. Large and
        positive only when the improvement is consistent, not one lucky block.
        """
        d = other.block_mse_N2 - self.block_mse_N2
        if d.size < 2:
            return math.nan
        sd = float(np.std(d, ddof=1))
        if sd == 0.0:
            return math.inf if float(np.mean(d)) > 0 else 0.0
        return float(np.mean(d)) / (sd / math.sqrt(d.size))

    def improvement_z(self, other: 'HeldOut', noise_N: float, rho: float = 0.0) -> float:
        """How far this model's held-out gain over ``other`` lies above what noise gives.

        With ``r = y - m`` on held-out samples, the gain ``sum(r_o^2 - r^2)`` is the true
        gain plus ``2 sum(delta eps)`` (``delta = r_o - r``, the models' difference), whose
        sd is ``2 sigma sqrt(sum delta^2 (1 + rho) / (1 - rho))`` for AR(1) noise the fits
        never saw. Returns the gain in those sd: a z score of "this model predicts better".
        """
        if self.residuals_N is None or other.residuals_N is None or not noise_N > 0.0:
            return math.nan
        delta = other.residuals_N - self.residuals_N
        spread = float(np.sum(delta * delta)) * (1.0 + rho) / (1.0 - rho)
        if spread == 0.0:
            return 0.0
        gain = float(np.sum(other.residuals_N ** 2 - self.residuals_N ** 2))
        return gain / (2.0 * noise_N * math.sqrt(spread))


def _held_out_costs(spec: ModelSpec, experiments: list[Experiment], values: dict,
                    starts: list[dict], cap: int) -> list[float]:
    """Return the expected cost (s) of each fold refit of one model, for parallel_map.

    One evaluation's time x (parameters + 1) per solver iteration; a refit whose
    linearised start was refused (``start == values``: the model is far from linear over
    that fold) is expected to run to its ``cap`` of iterations, the others to stop within
    one or a few. On a 1 kHz lag cell such a base fold ran to its cap (14 s) while the
    others took 1-3 s, so it must not be handed out last.
    """
    seconds, n_free = evaluation_seconds(spec, experiments, values)
    return [seconds * (n_free + 1) * (cap if start == values else 1) for start in starts]


def held_out_errors(models: list[tuple[ModelSpec, dict]], experiments: list[Experiment],
                    fixed_names: list[str], workers: int) -> list[HeldOut]:
    """Return each model's :class:`HeldOut` error on the folds of :func:`held_out_folds`.

    ``models``: (spec, full-data fitted values); every model is refitted on the same
    folds, with ``fixed_names`` kept at its values, each refit started from the
    linearised refit (:func:`~tissue_sim_ros.core.identification.fitting.subset_refit_starts`,
    one Jacobian per model): a 1 kHz base's fold refit took 1.3 s from there and 10.6 s
    from the full-data values, to the same held-out error. The refits whose linearised
    step was refused go to the workers first (:func:`_held_out_costs`).
    """
    folds = held_out_folds(experiments)
    jobs, costs = [], []
    for s_, v_ in models:
        fixed = {n: v_[n] for n in fixed_names if n in v_}
        starts = subset_refit_starts(s_, experiments, v_, [[~m for m in mask] for mask in folds],
                                     fixed)
        cap = 10 * (len(v_) + 1)
        jobs += [(s_, experiments, start, fixed, mask, cap, workers)
                 for start, mask in zip(starts, folds)]
        if workers > 1:
            costs += _held_out_costs(s_, experiments, v_, starts, cap)
    blocks = parallel_map(_held_out_job, jobs, workers, costs=costs or None)
    k = len(folds)
    out = []
    for i in range(len(models)):
        mine = blocks[i * k:(i + 1) * k]
        mse = np.concatenate([b for b, _ in mine])
        out.append(HeldOut(float(math.sqrt(np.mean(mse))), mse,
                           np.concatenate([r for _, r in mine])))
    return out


def diagnose(
    spec: ModelSpec,
    experiments: list[Experiment],
    effects: list[str] | None = None,
    starts: int = 3,
    progress: Callable[[str], None] | None = None,
    workers: int | None = None,
    init: dict | None = None,
    only: frozenset | None = None,
    skip: frozenset | None = None,
) -> Diagnosis:
    """Diagnose ``spec`` on ``experiments`` against the registered effects (or ``effects``).

    ``workers``: processes for the independent fits (None: every core this process may use);
    ``init``: a further start of the baseline fit (the previous round's winning candidate),
    tried besides the data-scaled ones; ``only``/``skip``: effect ids to keep to / leave out.
    """
    t0 = time.perf_counter()
    workers = default_workers() if workers is None else workers
    say = progress or (lambda msg: None)
    noise = estimate_noise(experiments)
    say(
        f'fitting {spec.name} ({starts} starts) to {len(experiments)} experiments, '
        f'{sum(e.time_s.size for e in experiments)} samples; noise estimate {noise:.3g} N'
    )
    # a later round's baseline starts where the previous round's winning candidate ended,
    # whose own fit had the data-chosen starts: they are not run again (a demo round took
    # 10 s with them and 4.5 s without, with the same verdicts)
    base = fit(spec, experiments, starts=starts, bootstrap=BOOTSTRAP_DRAWS, workers=workers,
               also_from=[init] if init else None, data_starts=False if init else None)
    contrib = element_contributions(spec, base.params, experiments)
    base.flags.extend(contribution_flags(contrib))
    # coloured sensor noise: the second-difference estimate is too low, a moving mean of
    # correlated noise wanders further, and BIC counts correlated samples as independent
    sigma_r, rho = coloured_noise(experiments, base.residuals)
    if rho > RHO_COLOURED and sigma_r > noise:
        say(f'coloured noise: lag-1 correlation {rho:.2f}, noise {sigma_r:.3g} N (white-noise'
            f' estimate {noise:.3g} N); evidence counted on {(1 - rho) / (1 + rho):.2f} of the'
            ' samples')
        noise = sigma_r
    else:
        rho = 0.0
    region_noise = noise * math.sqrt((1.0 + rho) / (1.0 - rho))
    bic_scale = (1.0 - rho) / (1.0 + rho)
    failures = [
        f for e, r in zip(experiments, base.residuals)
        for f in failure_regions(e, r, region_noise)
    ]
    runs = {e.label: runs_test_z(r) for e, r in zip(experiments, base.residuals)}
    phases = phase_table(experiments, base.residuals)
    base_sys = systematic_rms(experiments, base.residuals)
    limits, scores = identifiability_limits(spec, base, experiments, noise, rho, workers)
    for d in scores.values():
        say('  ' + d.describe())
    candidates_ids = [
        e for e in (effects or applicable_effects(spec, experiments, workers, limits,
                                                  only, skip))
        if e not in spec.effects
    ]
    say(
        f'baseline RMSE {base.rmse_N:.4g} N ({base.rmse_N / noise:.2f}x noise), {len(failures)}'
        f' failure regions; trying {len(candidates_ids)} effects'
    )

    def report(job, f, where=''):
        say(f'  + {job[1]:<24} RMSE {f.rmse_N:.4g} N, dBIC {(f.bic - base.bic) * bic_scale:+.1f}'
            f' ({f.starts.get("at_best", 0)} of {f.starts.get("run", 0)} starts at its best'
            f'{where})')

    costs = ([_candidate_cost(spec, eid, experiments, base.params.values())
              for eid in candidates_ids] if workers > 1 and len(candidates_ids) > 1 else None)
    # data with a coarse stage: every candidate's starts there, then the full-resolution
    # refinement only where it could matter (refined_candidates)
    staged = coarse_every(experiments) > 1 and bool(candidates_ids)
    jobs = [(spec, eid, experiments, max(1, starts - 1), base.params.values(),
             'coarse' if staged else 'all', workers) for eid in candidates_ids]
    # in the candidates' order, whatever order they finished in
    fits = dict(zip(candidates_ids, parallel_map(_fit_candidate, jobs, workers,
                                                 None if staged else report, costs=costs)))
    if staged:
        keep = refined_candidates(fits, bic_scale)
        for eid in candidates_ids:
            if eid not in keep:
                report((spec, eid), fits[eid], ', coarse stage')

        def report_refined(job, f):
            f.starts = fits[job[1]].starts  # the starts ran in the coarse stage
            report(job, f)

        jobs = [(spec, eid, experiments, 1, fits[eid].params.values(), 'refine', workers)
                for eid in keep]
        refined = parallel_map(_fit_candidate, jobs, workers, report_refined,
                               costs=[costs[candidates_ids.index(e)] for e in keep]
                               if costs and len(keep) > 1 else None)
        fits.update(zip(keep, refined))
        if len(keep) < len(candidates_ids):
            say(f'  {len(candidates_ids) - len(keep)} candidates more than'
                f' {REFINE_BEHIND_BIC:g} BIC units behind at their coarse-stage optimum were'
                ' not refined')
    cands = []
    for eid, f in fits.items():
        remaining = systematic_rms(experiments, f.residuals)
        removed = 1.0 - (remaining / base_sys) ** 2 if base_sys > 0 else 0.0
        cleared = regions_cleared(failures, experiments, f.residuals, region_noise)
        cands.append(
            {
                'effect': eid,
                'rmse_N': f.rmse_N,
                'cv_rmse_N': math.nan,
                'cv_improvement_t': math.nan,
                'cv_improvement_z': math.nan,
                'delta_bic': (f.bic - base.bic) * bic_scale,
                'systematic_removed': removed,
                'regions_cleared': len(cleared),
                'regions_cleared_where': sorted(
                    {c['experiment'] + ' ' + c['phase'] for c in cleared}
                ),
                'params': {p.name: p.value for p in f.params},
                'starts': {k: v for k, v in f.starts.items() if k not in ('costs', 'labels')},
                'starts_at_best': f'{f.starts.get("at_best", 0)}/{f.starts.get("run", 0)}',
                # False: left at its coarse-stage optimum (refined_candidates); its figures
                # are then an upper bound of what a refinement would give
                'refined': f.coarse_every == 1 or f.refine_nfev > 0,
            }
        )
    cands.sort(key=lambda c: c['delta_bic'])
    base_cv = math.nan
    form_note = ''
    if cands and cands[0]['delta_bic'] < BIC_SIGNIFICANT:
        fixed_names = undetermined(base)
        top = cands[:CV_TOP]
        simpler = [c for c in simpler_forms(cands[0], cands) if c not in top]
        checked = top + simpler
        say(f'held-out check of the best {len(top)} candidate(s)'
            + (f' and its simpler form(s) {", ".join(c["effect"] for c in simpler)}'
               if simpler else '')
            + f': {CV_FOLDS} folds of interleaved time blocks'
            + (f', {", ".join(fixed_names)} kept (not determined)' if fixed_names else ''))
        models = [(spec, base.params.values())] + [
            (spec.plus(c['effect']), c['params']) for c in checked]
        cvs = held_out_errors(models, experiments, fixed_names, workers)
        base_cv = cvs[0].rmse_N
        held = {}
        for c, cv in zip(checked, cvs[1:]):
            c['cv_rmse_N'] = cv.rmse_N
            c['cv_improvement_t'] = cv.improvement_t(cvs[0])
            c['cv_improvement_z'] = cv.improvement_z(cvs[0], noise, rho)
            held[c['effect']] = cv
        cands, form_note = _prefer_simpler_form(cands, simpler, held, noise, rho)
    recommended, why = _recommend(spec, base, noise, failures, cands, base_cv, limits)
    if recommended and form_note:
        why += form_note
    if recommended:  # how sure its fit is: how many starts found that optimum
        chosen = next(c for c in cands if c['effect'] == recommended)
        why += f' Its fit: {describe_starts(chosen["starts"])}.'
    if rho:
        why = (f'Noise is coloured (lag-1 correlation {rho:.2f}, {noise:.3g} N): regions and'
               f' BIC account for it ({bic_scale:.2f} effective samples per sample). ' + why)
    signature = residual_shares(experiments, base.residuals)
    if recommended is None and failures:
        # nothing explains the misfit: say what it follows, for an effect of one's own
        why += ' ' + describe_shares(signature)
    if limits:
        why += (' Not identifiable from these data (not tried, not absent): '
                + '; '.join(f'{k.replace("_", " ")} (needs {v})' for k, v in limits.items())
                + '.')
    say(why)
    return Diagnosis(
        spec,
        base,
        noise,
        phases,
        failures,
        runs,
        cands,
        recommended,
        why,
        fits,
        time.perf_counter() - t0,
        limits,
        rho,
        scores,
        signature,
    )


def simpler_forms(best: dict, cands: list) -> list:
    """Return the candidates of the best's effect in a form with fewer parameters, fewest first.

    Only those with significant evidence themselves (a form the data do not support is no
    alternative): e.g. ``force_bias`` (constant) when ``force_bias:drift`` is best.
    """
    kind = split_effect(best['effect'])[0]
    out = [c for c in cands if c is not best and split_effect(c['effect'])[0] == kind
           and len(c['params']) < len(best['params']) and c['delta_bic'] < BIC_SIGNIFICANT]
    return sorted(out, key=lambda c: (len(c['params']), c['delta_bic']))


def _prefer_simpler_form(cands: list, simpler: list, held: dict, noise_N: float = math.nan,
                         rho: float = 0.0) -> tuple[list, str]:
    """Put a simpler form first where the best does not predict held-out data better.

    The best form must beat the simpler one on the held-out blocks as a candidate must
    beat the base (paired t >= CV_T_MIN, or a gain CV_Z_MIN noise sd above chance with
    noise ``noise_N`` (N) of lag-1 correlation ``rho``); otherwise its extra parameters
    are not what the data show, and the simpler form is kept. Returns the reordered
    candidates and a sentence for the verdict ('' when nothing changed).
    """
    if not simpler or cands[0]['effect'] not in held:
        return cands, ''
    best = cands[0]
    for c in simpler:
        t = held[best['effect']].improvement_t(held[c['effect']])
        z = held[best['effect']].improvement_z(held[c['effect']], noise_N, rho)
        if not (t >= CV_T_MIN or z >= CV_Z_MIN):
            note = (f' Simpler form kept: {c["effect"]} over {best["effect"]}, whose extra'
                    f' parameter(s) do not predict held-out blocks better, neither'
                    f' consistently (paired t = {t:.1f}, needs {CV_T_MIN:g}) nor beyond'
                    f' chance (z = {z:.1f}, needs {CV_Z_MIN:g}; held-out'
                    f' {held[best["effect"]].rmse_N:.3g} vs {held[c["effect"]].rmse_N:.3g} N).')
            return [c] + [x for x in cands if x is not c], note
    return cands, ''


FORM_TIE_BIC = 10.0  # other forms within this BIC of the best are not ruled out


def _rival_forms(best: dict, cands: list) -> str:
    """Say which form of the winning effect won, and which others the data cannot rule out."""
    kind = split_effect(best['effect'])[0]
    form = form_of(best['effect'])
    rivals = [c for c in cands if c is not best and split_effect(c['effect'])[0] == kind]
    if not form or not rivals:
        return ''
    tied = [c for c in rivals if c['delta_bic'] - best['delta_bic'] < FORM_TIE_BIC]
    text = ', '.join(f"{form_of(c['effect'])} (dBIC"
                     f" {c['delta_bic'] - best['delta_bic']:+.1f}, RMSE {c['rmse_N']:.3g} N)"
                     for c in rivals)
    if tied:
        return (f' Form: {form}; the data do not rule out '
                + ', '.join(form_of(c['effect']) for c in tied)
                + f' (within {FORM_TIE_BIC:g} of its BIC). Other forms tried: {text}.')
    return f' Form: {form}, ahead of {text}.'


def _recommend(spec, base, noise, failures, cands, base_cv, untested=None):
    ratio = base.rmse_N / noise if noise > 0 else math.inf
    best = cands[0] if cands else None
    significant = best is not None and best['delta_bic'] < BIC_SIGNIFICANT
    if not significant and (ratio <= NOISE_CONSISTENT and not failures or best is None):
        return (
            None,
            (
                f'The residual of {spec.name} is consistent with noise (RMSE {base.rmse_N:.3g} N ='
                f' {ratio:.2f}x the estimated noise {noise:.3g} N, no systematic region, no effect'
                ' with significant evidence): nothing to add.'
            ),
        )
    # held-out samples must be predicted better too, and consistently over the blocks
    # (guards against fitting noise: a marginal effect wins a few blocks by chance)
    cv_t = best.get('cv_improvement_t', math.nan)
    cv_z = best.get('cv_improvement_z', math.nan)
    cv_better = (math.isnan(best['cv_rmse_N']) or math.isnan(base_cv)
                 or best['cv_rmse_N'] < base_cv)
    cv_consistent = math.isnan(cv_t) or cv_t >= CV_T_MIN or cv_z >= CV_Z_MIN
    cv_ok = cv_better and cv_consistent
    # and the effect must explain a part of what is systematic: with a residual far above
    # the noise and correlated, BIC finds "very strong" evidence for a change of nothing
    material = (best['systematic_removed'] >= MIN_SYSTEMATIC_REMOVED
                or best['regions_cleared'] > 0)
    if significant and cv_ok and not material:
        return (
            None,
            (
                f'{best["effect"]} passes BIC (dBIC {best["delta_bic"]:+.1f}) and the held-out'
                f' check, but removes only {best["systematic_removed"] * 100:.1f} % of the'
                f' systematic residual and clears no failure region (RMSE {base.rmse_N:.3g} ->'
                f' {best["rmse_N"]:.3g} N): not recommended. The residual of {spec.name}'
                f' ({base.rmse_N / noise:.1f}x the noise estimate) is systematic and correlated,'
                ' so BIC overstates the evidence for any small change; what remains needs an'
                ' effect that is not in the catalog.'
            ),
        )
    # where the protocol cannot test some effects, one that explains a minor part of the
    # systematic residual is not singled out: an untested one may explain all of it
    partial = [k for k in (untested or {}) if k in EFFECTS]
    if significant and cv_ok and partial and best['systematic_removed'] < MIN_SHARE_UNTESTED:
        return (
            None,
            (
                f'{best["effect"]} passes BIC (dBIC {best["delta_bic"]:+.1f}) and the held-out'
                f' check but explains only {best["systematic_removed"] * 100:.0f} % of the'
                f' systematic residual (RMSE {base.rmse_N:.3g} -> {best["rmse_N"]:.3g} N, noise'
                f' {noise:.3g} N), and this protocol cannot test'
                f' {", ".join(k.replace("_", " ") for k in partial)}, which may explain the rest'
                ' or all of it: not recommended. Run the experiment named below, then'
                ' diagnose again.'
            ),
        )
    if significant and cv_ok:
        eff = effect_of(best['effect'])
        where = ', '.join(best['regions_cleared_where'][:4]) or 'throughout'
        cv = (
            f'; held-out prediction error {best["cv_rmse_N"]:.3g} N vs {base_cv:.3g} N'
            + (f' (block by block t = {cv_t:.1f}; the gain {cv_z:.1f} noise sd above chance)'
               if math.isfinite(cv_t) and math.isfinite(cv_z) else
               f' (better block by block, t = {cv_t:.1f})' if math.isfinite(cv_t) else '')
            if not math.isnan(best['cv_rmse_N'])
            else ''
        )
        return (
            best['effect'],
            (
                f'Missing effect: {best["effect"]} ({eff.title}). Adding it lowers RMSE from'
                f' {base.rmse_N:.3g} N to {best["rmse_N"]:.3g} N (noise {noise:.3g} N), BIC by'
                f' {-best["delta_bic"]:.0f}{cv}, removes {best["systematic_removed"] * 100:.0f} %'
                f' of the systematic residual and clears {best["regions_cleared"]} of'
                f' {len(failures)} failure regions ({where}). Why: {eff.physics} Signature:'
                f' {eff.signature}{_rival_forms(best, cands)}'
            ),
        )
    if significant and cv_better:  # the evidence disagrees: say which check failed
        return (
            None,
            (
                f'{best["effect"]} has strong evidence on the fitted data (dBIC'
                f' {best["delta_bic"]:+.1f}, RMSE {base.rmse_N:.3g} -> {best["rmse_N"]:.3g} N) and'
                f' predicts held-out time blocks a little better ({best["cv_rmse_N"]:.3g} N vs'
                f' {base_cv:.3g} N), but neither consistently (block by block the gain has t ='
                f' {cv_t:.1f}, needs {CV_T_MIN:g}) nor beyond chance (the gain is z ='
                f' {cv_z:.1f} noise sd, needs {CV_Z_MIN:g}),'
                ' so it is not recommended. A small gain won on a few blocks is what fitting'
                ' noise looks like.'
            ),
        )
    if significant:
        return (
            None,
            (
                f'{best["effect"]} has strong evidence on the fitted data (dBIC'
                f' {best["delta_bic"]:+.1f}, RMSE {base.rmse_N:.3g} -> {best["rmse_N"]:.3g} N) but'
                ' fails the held-out check: refitted without every 4th time block of each'
                f' experiment, it predicts those samples worse ({best["cv_rmse_N"]:.3g} N)'
                f' than {spec.name} does ({base_cv:.3g} N), so it is not recommended: it fits'
                ' the noise of the samples it sees, not a trend the others share.'
            ),
        )
    return (
        None,
        (
            f'{spec.name} leaves RMSE {base.rmse_N:.3g} N ({ratio:.2f}x noise) but no catalog'
            f' effect improves it significantly (best {best["effect"]}: dBIC'
            f' {best["delta_bic"]:+.1f}); the residual may need an effect that is not in the'
            ' catalog.'
        ),
    )


def diagnose_iteratively(
    spec: ModelSpec,
    experiments: list[Experiment],
    max_rounds: int = 4,
    starts: int | str = 3,
    progress: Callable[[str], None] | None = None,
    workers: int | None = None,
    only: frozenset | None = None,
    skip: frozenset | None = None,
) -> list[Diagnosis]:
    """Diagnose, add the recommended effect, repeat until nothing is recommended."""
    rounds = []
    init = None
    for _ in range(max_rounds):
        d = diagnose(spec, experiments, starts=starts, progress=progress, init=init,
                     workers=workers, only=only, skip=skip)
        rounds.append(d)
        if d.recommended is None:
            break
        spec = spec.plus(d.recommended)
        # the next baseline also starts where the winning candidate ended (the data-scaled
        # starts alone landed above that candidate's error on EF30_25T)
        init = next(c['params'] for c in d.candidates if c['effect'] == d.recommended)
    return rounds
