"""Model-mediated force feedback (ROS-free).

Model-mediated force feedback: the tissue model runs on the master's pose (no delay),
its parameters and the surface position are estimated from the delayed slave data (ROS-free).

Pieces, each usable alone:

* :class:`WindowedEstimator` - refits a model spec (default nonlinear Wiechert plus the
  catalog's ``contact_offset``, i.e. the surface position) to the slave's (tool position,
  force) record with the core's :func:`~tissue_sim_ros.core.identification.fitting.fit`,
  warm-started
  from the previous estimate. The record starts with the tool off the tissue, so the model
  starts from rest as the fit assumes; it is subsampled to at most ``max_fit_samples``.
  Confidence is the fit's normalised RMSE (RMSE / RMS of the measured force in contact).
* :class:`ModelMediatedPredictor` - steps the estimated model on the master's depth every
  step; when a new estimate arrives it re-simulates the master's recent depth history
  with it (so the branch states match the new parameters) and hands over without a jump:
  the output difference at the switch becomes an offset that decays at no more than
  ``max_update_rate_n_per_s``. While no estimate explains the data (NRMSE above
  ``fallback_nrmse``) the output is the delayed slave force (direct feedback), with the
  same rate-limited handover in both directions.

Geometry is one-dimensional along the surface normal: positions are the tool's coordinate
along the outward normal in the master's frame (m); the master believes the surface is at
``nominal_surface_m`` and the estimator finds the true one (``surface_m``).
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass
import math

import numpy as np

from tissue_sim_ros.core.identification.effects import ModelSpec, parameters_for
from tissue_sim_ros.core.identification.fitting import fit, initial_guess
from tissue_sim_ros.core.io.experiment import Experiment
from tissue_sim_ros.core.mechanics.params import ParameterSet
from tissue_sim_ros.core.mechanics.presets import default_parameters, parameter_set_named, preset
from tissue_sim_ros.core.mechanics.simulate import Stepper
from tissue_sim_ros.core.teleop.correction import MeasurementCorrection
from tissue_sim_ros.core.teleop.interface import PredictorConfig, PredictorState


__all__ = [
    'Estimate',
    'WindowedEstimator',
    'ModelMediatedPredictor',
    'canonical_branch_order',
    'RefitJob',
    'run_refit_job',
]


@dataclass(frozen=True)
class Estimate:
    """One refit.

    Attributes
    ----------
    params : ParameterSet
        Tree parameters of the predictor's model (no wrapper values).
    surface_m : float
        Estimated surface position along the normal (m, master frame).
    nrmse : float
        Fit RMSE over the RMS of the measured force in contact (dimensionless).
    rmse_N : float
    samples : int
        Samples the fit used.
    record_s : float
        Length of the slave record fitted (s).
    elapsed_s : float
        Wall time of the fit (s).
    """

    params: ParameterSet
    surface_m: float
    nrmse: float
    rmse_N: float
    samples: int
    record_s: float
    elapsed_s: float


@dataclass(frozen=True)
class RefitJob:
    """Everything one refit needs (picklable)."""

    spec: ModelSpec
    experiment: Experiment
    init: dict
    starts: int
    max_nfev: int
    max_step_s: float
    seed: int


def run_refit_job(job: RefitJob) -> dict:
    """Run one refit.

    Run one refit (a module-level function, so a process pool can run it: a fit in a
    thread next to a 1 kHz Python loop is slowed 10-40x by the GIL). Returns the fitted
    values plus ``_elapsed_s``.
    """
    r = fit(
        job.spec,
        [job.experiment],
        starts=job.starts,
        init=job.init,
        uncertainty=False,
        max_nfev=job.max_nfev,
        max_step_s=job.max_step_s,
        seed=job.seed,
        # the guess and perturbations only: with the data-chosen starts (starts.py) the
        # offset profile lets the surface estimate absorb more of the lateral tension the
        # predictor's model lacks, a lower error in the window and a worse prediction
        # (bench_teleop at 0 ms: 8.05 mN against 3.0 mN)
        data_starts=False,
        # every start to its tolerance, as the teleop bench's figures were measured (the
        # stall stop in the starts moved the two-port's RMS at 200 ms by 0.1 mN; not
        # evaluated for the predictor)
        stall_stop='none',
        # in this process: a refit runs beside a 1 kHz loop, which must keep its cores
        workers=1,
    )
    return dict(r.params.values(), _elapsed_s=r.elapsed_s)


def canonical_branch_order(values: dict) -> dict:
    """Maxwell branches renumbered by relaxation time b_i / k_i, fastest first.

    The branches of a Wiechert model are interchangeable: a fit may return them in any
    order (label switching), which makes estimates hard to compare or to warm start.
    """
    idx = sorted(
        int(n[1:])
        for n in values
        if n.startswith('b') and n[1:].isdigit() and f'k{n[1:]}' in values
    )
    if len(idx) < 2:
        return dict(values)
    order = sorted(idx, key=lambda i: values[f'b{i}'] / max(values[f'k{i}'], 1e-300))
    out = dict(values)
    for new, old in zip(idx, order):
        for stem in ('k', 'kappa', 'b'):
            if f'{stem}{old}' in values:
                out[f'{stem}{new}'] = values[f'{stem}{old}']
    return out


class WindowedEstimator:
    """Refits the predictor's model to the slave record (see module docstring)."""

    def __init__(self, config: PredictorConfig) -> None:
        self.config = config
        self.spec = ModelSpec(config.model, ('contact_offset',))
        self._built = self.spec.build()
        self._t: list[float] = []
        self._pos: list[float] = []
        self._f: list[float] = []
        self._values: dict | None = dict(config.prior) or None
        self._last_fit_t = -math.inf
        self._contact_s = 0.0
        self.period_s = config.refit_period_s
        self.fits = 0
        self.latest: Estimate | None = None

    def add(self, time_s: float, position_m: float, force_N: float) -> None:
        """One slave sample: time (s), tool position along the normal (m), measured force (N)."""
        if not (math.isfinite(time_s) and math.isfinite(position_m) and math.isfinite(force_N)):
            return
        if self._t and time_s <= self._t[-1]:
            return  # duplicates or reordered samples add nothing
        if self._t and force_N > self.config.contact_force_n:
            self._contact_s += time_s - self._t[-1]
        self._t.append(float(time_s))
        self._pos.append(float(position_m))
        self._f.append(float(force_N))
        if (
            time_s - self._t[0] > self.config.max_record_s
            and force_N < self.config.contact_force_n
        ):
            # restart the record off the tissue (the fit starts it from rest)
            self._t, self._pos, self._f = [time_s], [position_m], [force_N]

    @property
    def contact_s(self) -> float:
        """Length of slave record in contact (s)."""
        return self._contact_s

    def due(self) -> bool:
        """Enough contact record and refit_period_s of new record since the last fit."""
        return bool(
            self.contact_s >= self.config.min_contact_s
            and self._t
            and self._t[-1] - self._last_fit_t >= self.period_s
        )

    def experiment(self) -> Experiment:
        """Return the record as one experiment, nominal depth, subsampled to max_fit_samples."""
        n = len(self._t)  # a snapshot: samples may be appended from another thread meanwhile
        t = np.asarray(self._t[:n])
        depth = self.config.nominal_surface_m - np.asarray(self._pos[:n])
        f = np.asarray(self._f[:n])
        # dense in contact (where the force carries information), sparse off the tissue
        contact = f > self.config.contact_force_n
        dt_in, dt_out = 1.0 / self.config.contact_rate_hz, 10.0 / self.config.contact_rate_hz
        keep, last = [0], t[0]
        for i in range(1, t.size - 1):
            if t[i] - last >= (
                dt_in if contact[i] or contact[i - 1] or contact[i + 1] else dt_out
            ):
                keep.append(i)
                last = t[i]
        keep.append(t.size - 1)
        idx = np.unique(keep)
        if idx.size > self.config.max_fit_samples:
            idx = idx[
                np.unique(
                    np.linspace(0, idx.size - 1, self.config.max_fit_samples).round().astype(int)
                )
            ]
        t, depth, f = t[idx], depth[idx], f[idx]
        return Experiment('slave', 'record', 0, t - t[0], depth, f, 'slave record')

    def refit(self) -> Estimate:
        """Fit now (warm start from the previous estimate)."""
        job = self.prepare()
        return self.accept(job, run_refit_job(job))

    def prepare(self) -> 'RefitJob':
        """Return the next fit as a self-contained job.

        Return the next fit as a self-contained job (picklable: it may run in another process,
        see :func:`run_refit_job`); counts as the fit of the record up to now.
        """
        ex = self.experiment()
        self._last_fit_t = self._t[-1]
        first = self._values is None
        init = self._first_guess(ex) if first else self._values
        # the first fit (and every explore_every-th) explores; the others refine the warm start
        explore = bool(
            first or (self.config.explore_every and self.fits % self.config.explore_every == 0)
        )
        return RefitJob(
            self.spec,
            ex,
            dict(init),
            self.config.explore_starts if explore else 1,
            self.config.max_nfev * (5 if explore else 1),
            self.config.fit_step_s,
            self.fits,
        )

    def accept(self, job: 'RefitJob', values: dict) -> Estimate:
        """Take the fitted values of ``job`` (from :func:`run_refit_job`) as the new estimate."""
        values = canonical_branch_order(values)
        self._values = values
        self.fits += 1
        params = self._built_parameters(values)
        ex = job.experiment
        residual = ex.force_N - self._built.simulate(params, [ex], job.max_step_s)[0]
        rmse = float(np.sqrt(np.mean(residual**2)))
        tree, wrap = self._built.split(params)
        est = Estimate(
            tree,
            self.config.nominal_surface_m - wrap['offset'],
            self._recent_nrmse(ex, residual),
            rmse,
            int(ex.time_s.size),
            float(ex.time_s[-1]),
            values.pop('_elapsed_s', 0.0),
        )
        self.latest = est
        good = est.nrmse < 0.5 * self.config.fallback_nrmse
        self.period_s = (
            min(2.0 * self.period_s, self.config.max_refit_period_s)
            if good
            else self.config.refit_period_s
        )
        return est

    def _built_parameters(self, values: dict) -> ParameterSet:
        return parameters_for(
            self._built, {k: v for k, v in values.items() if not k.startswith('_')}
        )

    def _recent_nrmse(self, ex: Experiment, residual: np.ndarray) -> float:
        """Return the recent normalised RMS error in contact.

        RMS residual over the RMS measured force, in contact, over the last
        confidence_window_s of the record: does the model explain what the tissue does now?
        (A whole-record figure would average a drifting tissue into looking fine.)
        """
        contact = ex.force_N > self.config.contact_force_n
        recent = ex.time_s >= ex.time_s[-1] - self.config.confidence_window_s
        sel = contact & recent
        if sel.sum() < 10:
            sel = contact
        if not sel.any():
            return 0.0
        scale = float(np.sqrt(np.mean(ex.force_N[sel] ** 2)))
        return float(np.sqrt(np.mean(residual[sel] ** 2))) / max(scale, 1e-12)

    def _first_guess(self, ex: Experiment) -> dict:
        """Data-scaled guess with the surface where the measured force first rises."""
        g = initial_guess(self._built, [ex])
        rising = np.flatnonzero(ex.force_N > self.config.contact_force_n)
        g['offset'] = float(ex.depth_m[rising[0]]) if rising.size else 0.0
        return g


class ModelMediatedPredictor(PredictorState):
    """Master-side force: the estimated model on the master's pose, or direct feedback.

    Call :meth:`on_slave_sample` with every (delayed) slave sample, :meth:`step` once per
    master step, and :meth:`update` (or let :meth:`step` do it with ``auto_refit``) to
    refit; the result of :meth:`step` is the force to display (N, >= 0).
    """

    def __init__(self, config: PredictorConfig | None = None, auto_refit: bool = True) -> None:
        super().__init__(config)
        self.estimator = WindowedEstimator(self.config)
        self.auto_refit = auto_refit
        self._stepper: Stepper | None = None
        self._history: deque = deque(
            maxlen=max(2, int(self.config.history_s / self.config.step_s))
        )
        self._time_s = -self.config.step_s  # the master's time of the last step (s)
        self.correction = MeasurementCorrection(self.config)
        self._model_scale = 1.0  # the displayed share of the model's force (a prior's weight)
        if self.config.start_with_prior:
            params = default_parameters(self._model())
            if self.config.prior_set:
                named = parameter_set_named(self.config.prior_set).values()
                params = params.with_values({k: v for k, v in named.items() if k in params.names})
            if self.config.prior:
                params = params.with_values(
                    {k: v for k, v in self.config.prior.items() if k in params.names}
                )
            self._stepper = Stepper(self._model(), params, self.config.step_s)
            # bounded by its uncertainty: shown at the weight whose worst error over the
            # stated range of the real tissue is smallest (PredictorConfig.prior_weight)
            self._model_scale = self.config.prior_weight
            self.using_model = True
            if self.config.measurement_correction:
                # the prior's error is measured as the slave data arrive: the output is the
                # delayed force plus the prior's change since (w = 1 while the error grows),
                # so a wrong prior errs only on the change over one round trip
                self.correction.rebuild(self._model(), params, self._surface_m,
                                        fitted=False, force_scale=self._model_scale)

    # ----------------------------------------------------------- inputs
    def on_slave_sample(self, time_s: float, position_m: float, force_N: float) -> None:
        """Take a slave sample as it arrives at the master (delayed).

        Its slave time (s), tool position along the normal (m) and force (N).
        """
        self.on_direct_force(force_N)
        self.estimator.add(time_s, position_m, force_N)
        if self.config.measurement_correction:
            self.correction.add(time_s, position_m, force_N)

    # ----------------------------------------------------------- updates
    def update(self) -> Estimate:
        """Refit and apply the estimate (or fall back); the output never jumps."""
        est = self.estimator.refit()
        self.apply(est)
        return est

    def apply(self, est: Estimate) -> None:
        """Switch to an estimate: rebuild the model state from the master history, hand over."""
        before = self.force_N
        self.estimate = est
        limit = self.config.fallback_nrmse * (1.0 if self.using_model else 0.8)
        if est.nrmse > limit:
            if self.using_model:
                self.warnings.append(
                    f'model does not explain the slave data (NRMSE {est.nrmse:.2f} > {limit:.2g}):'
                    ' direct delayed feedback'
                )
            self.fallbacks += int(self.using_model)
            self.using_model = False
            self._stepper = None
            source = self._direct_N
        else:
            stepper = Stepper(self._model(), est.params, self.config.step_s)
            # branch states consistent with the new parameters
            stepper.run(est.surface_m - np.fromiter(self._history, float, len(self._history)))
            self._stepper = stepper
            self._surface_m = est.surface_m
            self._model_scale = 1.0
            self.using_model = True
            self.updates += 1
            if self.config.measurement_correction:
                self.correction.rebuild(self._model(), est.params, est.surface_m)
            # the new source as of the last step (the model has run the history up to it):
            # its error at that step too, not a sample that arrived after it
            source = stepper.force_N + self._correction_N(as_of_last_step=True)
        self.source_N = source
        self._offset_N = before - source  # continuity at the switch

    def _model(self):
        return preset(self.config.model)

    def _correction_N(self, as_of_last_step: bool = False) -> float:
        """Return w(lag) times the newest slave-side model error (N; 0 without one).

        ``as_of_last_step``: the newest error measured at or before the last master step
        (what a source evaluated for that step uses), not one that arrived after it.
        """
        c = self.correction
        if not (self.config.measurement_correction and c.active):
            return 0.0
        sample_s, error_N = (c.error_at(self._time_s) if as_of_last_step
                             else (c.latest_time_s, c.latest_error_N))
        if not math.isfinite(sample_s):
            return 0.0
        age = max(self._time_s - sample_s, 0.0)  # the return delay, as it arrives
        forward = self.config.forward_delay_s
        lag = age + (age if forward is None else forward)
        return c.gain(lag) * error_N

    # ----------------------------------------------------------- the loop
    def step(self, master_position_m: float, time_s: float | None = None) -> float:
        """One master step at the master's tool position (m along the normal); the force (N).

        ``time_s``: the master's time (s, on the clock of the slave samples' times); None
        counts ``step_s`` per step.
        """
        if not math.isfinite(master_position_m):
            return self.force_N  # keep the last output; the caller's input checks report it
        # an update re-simulates the history up to the last step; this step follows it
        if self.auto_refit and self.estimator.due():
            self.update()
        self._time_s = (self._time_s + self.config.step_s if time_s is None
                        else float(time_s))
        self._history.append(float(master_position_m))
        if self.using_model and self._stepper is not None:
            source = (self._model_scale * self._stepper.step(self._surface_m - master_position_m)
                      + self._correction_N())
        else:
            source = self._direct_N
        return self._output(source)

    def status(self) -> dict:
        """Mode, estimate and counters, for diagnostics."""
        return self._status(
            self.estimator.fits, self.estimate.params.values() if self.estimate else {}
        )
