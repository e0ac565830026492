"""What every master-side force predictor shares: its settings, the handover and the contract.

:class:`Predictor` is the contract the closed-loop bench and predictor_node program
against; :class:`PredictorState` holds the state both implementations
(:class:`~tissue_sim_ros.core.teleop.predictor.ModelMediatedPredictor`,
:class:`~tissue_sim_ros.core.teleop.recursive.RecursivePredictor`) keep alike: the delayed
direct force, the rate-limited handover between sources, counters and warnings.
"""

from __future__ import annotations

from dataclasses import dataclass, field
import math
from typing import Protocol

from tissue_sim_ros.core.mechanics.presets import parameter_set_named, preset
from tissue_sim_ros.errors import ConfigurationError


__all__ = ['Predictor', 'PredictorConfig', 'PredictorState', 'handover_output']


@dataclass
class PredictorConfig:
    """Settings of the estimator and the predictor (SI units).

    Attributes
    ----------
    model : str
        Core preset the predictor runs (its parameters are estimated).
    nominal_surface_m : float
        Where the master believes the surface is, along the normal (m).
    refit_period_s : float
        Time between refits (s of slave-record time).
    min_contact_s : float
        Contact record needed before the first fit (s).
    max_fit_samples : int
        The record is subsampled to at most this many samples.
    max_record_s : float
        Longest record kept (s); older samples are dropped at the next out-of-contact time.
    max_nfev : int
        Least-squares iterations per refit (scipy's max_nfev; bounds its time: warm starts
        need few).
    max_refit_period_s : float
        While the fits explain the data well (NRMSE below half the fallback threshold) the
        refit period doubles up to this (s); it returns to refit_period_s otherwise.
    contact_rate_hz : float
        The fitted record keeps in-contact samples at up to this rate and out-of-contact
        samples at a tenth of it, then thins uniformly to max_fit_samples.
    fit_step_s : float
        Largest integration step of the fits (s); the record's sample spacing is split into
        steps no longer than this.
    explore_starts, explore_every : int
        The first fit, and every explore_every-th after it (0: never), is a multi-start fit
        (explore_starts starts, 5 x max_nfev) that can leave a local minimum the warm
        starts would stay in; the others refine the previous estimate.
    fallback_nrmse : float
        Above this NRMSE (over the last ``confidence_window_s`` of record in contact) the
        model is not trusted: direct (delayed) feedback instead. It is trusted again only
        below 0.8 x this (hysteresis, so the output does not flap between the two).
    confidence_window_s : float
        Recent record (s) the confidence is computed on.
    max_update_rate_n_per_s : float
        Largest rate (N/s) at which a parameter update or a mode switch may move the output.
    history_s : float
        Master depth history re-simulated on an update (s).
    contact_force_n : float
        Force above which a slave sample counts as in contact (N).
    max_force_n : float
        Output saturation (N).
    prior : dict
        Starting parameter values of the predictor's model (default: the preset's
        literature set, e.g. Table 10.1 for the nonlinear Wiechert model).
    prior_set : str
        A named parameter set (``tissue-sim`` presets' sets, e.g. ``takacs-nonlinear`` for
        Table 10.1) whose values start the model, before ``prior``; '' for the model's
        default set.
    start_with_prior : bool
        Display the prior model (at the nominal surface) from the start instead of the
        delayed force, until the first fit confirms or replaces it. The first contact is
        then felt at once, with the prior's error instead of a round trip's.
    prior_scale_range : tuple of float
        (low, high): how much softer or stiffer than the prior the real tissue may be, as
        the ratio of its force to the prior's (1 = the prior is right). The prior is shown
        weighted by :attr:`prior_weight`, the harmonic mean ``2 low high / (low + high)``:
        the weight whose worst relative error over the range is smallest,
        ``(high - low) / (high + low)`` (0.5 for the default +-50 %: a prior anywhere in its
        range errs by at most half of the force; without a prior the master shows none of it
        until the slave data return). (1, 1): the prior taken as exact.
    measurement_correction : bool
        Add the model's error measured at the slave, fed forward with the gain its own
        record gives for the round trip (``teleop.correction``: the Smith-predictor
        structure); at zero delay the output is then the measured force. False: the model
        alone.
    forward_delay_s : float or None
        Master-to-slave delay (s) the correction's lag adds to the age of the slave data;
        None: equal to that age (the return delay), i.e. links alike both ways.
    """

    model: str = 'wiechert-nonlinear'
    nominal_surface_m: float = 0.0
    refit_period_s: float = 1.0
    min_contact_s: float = 0.1
    max_fit_samples: int = 600
    max_record_s: float = 60.0
    max_nfev: int = 10
    explore_starts: int = 3
    explore_every: int = 4
    fit_step_s: float = 0.01
    fallback_nrmse: float = 0.2
    max_update_rate_n_per_s: float = 5.0
    history_s: float = 30.0
    contact_force_n: float = 0.02
    max_force_n: float = 50.0
    step_s: float = 1e-3
    prior: dict = field(default_factory=dict)
    prior_set: str = ''
    start_with_prior: bool = False
    prior_scale_range: tuple = (0.5, 1.5)
    max_refit_period_s: float = 4.0
    confidence_window_s: float = 5.0
    contact_rate_hz: float = 200.0
    measurement_correction: bool = True
    forward_delay_s: float | None = None

    def __post_init__(self) -> None:
        for name in (
            'refit_period_s',
            'min_contact_s',
            'max_record_s',
            'fallback_nrmse',
            'max_update_rate_n_per_s',
            'history_s',
            'contact_force_n',
            'max_force_n',
            'step_s',
            'fit_step_s',
            'max_refit_period_s',
            'contact_rate_hz',
            'confidence_window_s',
        ):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise ConfigurationError(f'predictor {name} = {v!r}; expected a finite number > 0')
        own = preset(self.model).parameter_names
        if 'A0_m2' in own:
            raise ConfigurationError(
                f"predictor model = {self.model!r}: a finite-strain law needs the specimen's"
                ' area and height, which a tool contact does not have; a per-depth model'
                ' (N against m), e.g. wiechert-nonlinear')
        if self.prior_set:
            named = parameter_set_named(self.prior_set)  # an unknown name fails here
            if not set(named.names) & set(own):
                # a set for another law would start the model from its defaults, silently
                raise ConfigurationError(
                    f'predictor prior_set = {self.prior_set!r} sets {", ".join(named.names)};'
                    f' the predictor model {self.model!r} has none of them'
                    f' ({", ".join(own)}): a set for {self.model}, or that set\'s model')
        try:
            low, high = (float(v) for v in self.prior_scale_range)
        except (TypeError, ValueError):
            low = high = math.nan
        if not (math.isfinite(low) and math.isfinite(high) and 0 < low <= high):
            raise ConfigurationError(
                f'predictor prior_scale_range = {self.prior_scale_range!r}; expected (low,'
                " high), 0 < low <= high: the real tissue's force as a multiple of the prior's")
        if self.forward_delay_s is not None and not (
                math.isfinite(self.forward_delay_s) and self.forward_delay_s >= 0):
            raise ConfigurationError(f'predictor forward_delay_s = {self.forward_delay_s!r};'
                                     ' expected None or a finite number >= 0 s')
        if int(self.max_fit_samples) < 20 or int(self.max_nfev) < 1:
            raise ConfigurationError(
                f'max_fit_samples = {self.max_fit_samples!r} must be >= 20 and max_nfev >= 1'
            )

    @property
    def prior_weight(self) -> float:
        """Return the weight the prior's force is shown at: the harmonic mean of its range.

        Over the range ``[low, high]`` of the real force's ratio ``s`` to the prior's, a
        prior shown with weight ``a`` errs by ``|a - s| / s`` of the real force; the largest
        of that over the range is smallest where the two ends err alike,
        ``(a - low) / low = (high - a) / high``, i.e. at ``a = 2 low high / (low + high)``.
        """
        low, high = (float(v) for v in self.prior_scale_range)
        return 2.0 * low * high / (low + high)


class Predictor(Protocol):
    """A master-side force predictor, stepped once per master step.

    Call :meth:`on_slave_sample` with every slave sample as it arrives (delayed), and
    :meth:`step` once per master step; what :meth:`step` returns is the force to display.

    Attributes
    ----------
    config : PredictorConfig
    using_model : bool
        True while the output comes from the model, False while it is the delayed force.
    force_N : float
        The last displayed force (N, in [0, ``max_force_n``]).
    source_N : float
        What the output follows (model or delayed force) before the handover offset (N).
    updates, fallbacks : int
        Model updates applied; switches back to direct feedback.
    warnings : list of str
        Why it fell back, in order.
    """

    config: PredictorConfig
    using_model: bool
    force_N: float
    source_N: float
    updates: int
    fallbacks: int
    warnings: list[str]

    def on_slave_sample(self, time_s: float, position_m: float, force_N: float) -> None:
        """One slave sample: its slave time (s), tool position along the normal (m), force (N)."""

    def on_direct_force(self, force_N: float) -> None:
        """Take the latest slave force alone (N), e.g. when its position partner was lost."""

    def step(self, master_position_m: float, time_s: float | None = None) -> float:
        """One master step at the master's tool position (m along the normal); the force (N).

        ``time_s``: the master's time (s, the clock of the slave samples' times); None
        counts ``step_s`` per step.
        """

    def status(self) -> dict:
        """Mode, estimate and counters, for diagnostics."""


def handover_output(
    source_N: float, offset_N: float, config: PredictorConfig
) -> tuple[float, float]:
    """Return the displayed force after a handover and the new offset.

    Return displayed force after a handover: ``source + offset``, the offset (displayed minus
    source, set when the source changed discontinuously) first decaying by one rate-limit
    step ``max_update_rate_n_per_s * step_s``; limited to [0, max_force_n], 0 if not finite.

    Returns
    -------
    (force_N, new offset_N)
    """
    lim = config.max_update_rate_n_per_s * config.step_s
    offset_N = 0.0 if abs(offset_N) <= lim else offset_N - math.copysign(lim, offset_N)
    out = source_N + offset_N
    return min(max(out if math.isfinite(out) else 0.0, 0.0), config.max_force_n), offset_N


class PredictorState:
    """The state every predictor keeps the same way (see :class:`Predictor` for the attributes)."""

    def __init__(self, config: PredictorConfig | None = None) -> None:
        self.config = config or PredictorConfig()
        self._surface_m = self.config.nominal_surface_m
        self._offset_N = 0.0  # output - source right after a handover, decays at the rate limit
        self._direct_N = 0.0  # latest delayed slave force
        self.using_model = False
        self.estimate = None
        self.force_N = 0.0
        self.source_N = 0.0
        self.updates = 0
        self.fallbacks = 0
        self.warnings: list[str] = []

    def on_direct_force(self, force_N: float) -> None:
        """Take the latest slave force alone (N); a non-finite value is ignored."""
        if math.isfinite(force_N):
            self._direct_N = max(float(force_N), 0.0)

    def _output(self, source_N: float) -> float:
        """Display ``source_N`` through the rate-limited handover; the displayed force (N)."""
        self.source_N = source_N
        self.force_N, self._offset_N = handover_output(source_N, self._offset_N, self.config)
        return self.force_N

    def _status(self, fits: int, params: dict) -> dict:
        e = self.estimate
        return {
            'mode': 'model' if self.using_model else 'direct',
            'updates': self.updates,
            'fits': fits,
            'fallbacks': self.fallbacks,
            'nrmse': e.nrmse if e else float('nan'),
            'surface_m': e.surface_m if e else float('nan'),
            'handover_offset_N': self._offset_N,
            'params': params,
        }
