"""The model's error at the slave, fed forward to the master: a Smith-predictor term (ROS-free).

A model-mediated master displays the model's force at its own pose, ``m(t)``. Its error is
measured, one return delay late, at the slave: ``e(t_s) = f_slave(t_s) - m_slave(t_s)``,
where ``m_slave`` is the same model driven by the slave's own (delayed) tool positions. The
force displayed becomes

    f(t) = m(t) + w(lag) e(t_s),   lag = (t - t_s) + forward delay,

the structure of the Smith predictor for delayed feedback. ``lag`` is how much older the
error is than the pose it corrects: the age of the newest slave sample plus the time the
master's pose takes to reach the slave. ``w`` is computed from the error's own record: the
least-squares gain that predicts ``e(t)`` from ``e(t - lag)`` over the recent record,

    w(lag) = sum e(t_i) e(t_i - lag) / sum e(t_i - lag)^2,   clipped to [0, 1]

(a delayed error is never amplified, nor turned against itself; without a lag pair in the
record, 0 for a fitted model and 1 for a prior). At zero delay ``w = 1`` and the output is
the measured force itself; when the error is no longer correlated over the round trip (a
long delay, an error that changes faster than it returns), ``w`` falls to 0 and the output
is the model alone.

The forward delay is ``PredictorConfig.forward_delay_s`` where the link is known, else
taken equal to the return delay the samples show (their age): links alike both ways. (It was
first found by aligning the slave's tool positions with the master's history; on periodic
palpations that alignment locked onto whole cycles, 3.5-10 s for a 0.2 s link.)
"""

from __future__ import annotations

from collections import deque
import itertools
import math

import numpy as np

from tissue_sim_ros.core.mechanics.params import ParameterSet
from tissue_sim_ros.core.mechanics.simulate import Stepper
from tissue_sim_ros.core.teleop.interface import PredictorConfig


__all__ = ['MeasurementCorrection', 'lag_gain']

#: how often the error record behind ``w`` is re-read (s of slave time): the gain is a
#: property of the error's record, not of one sample. A cost choice: re-read at every
#: sample, the record's copies took 1 s of a 20 s closed loop; 0.1 s was not varied
GAIN_REFRESH_S = 0.1
#: the record ``w`` is computed on spans at least this many lags (and at least the
#: predictor's confidence window), so the regression sees several independent lag pairs;
#: an estimation choice, not varied (the whole record would need no constant)
GAIN_WINDOW_LAGS = 4.0


def lag_gain(error_N: np.ndarray, lag_steps: int, without_pairs: float = 0.0) -> float:
    """Return w: the least-squares gain predicting ``error_N[i]`` from ``error_N[i - lag]``.

    ``error_N`` is sampled uniformly (one entry per step); the gain is clipped to [0, 1]
    and is 1 at lag 0. Where the record holds no pair of an error and the error one lag
    before it (a record shorter than the lag, or no error yet one lag back) the data say
    nothing of how the error decorrelates, and the gain is ``without_pairs``: what the
    error's origin implies (see :meth:`MeasurementCorrection.rebuild`).
    """
    e = np.asarray(error_N, dtype=float)
    lag = int(lag_steps)
    if lag <= 0:
        return 1.0
    if e.size <= lag:
        return float(without_pairs)
    past, now = e[:-lag], e[lag:]
    den = float(past @ past)
    if not den > 0.0:
        return float(without_pairs)
    return min(max(float(now @ past) / den, 0.0), 1.0)


class MeasurementCorrection:
    """The slave-side model error and the gain it is fed forward with (see module docstring).

    Parameters
    ----------
    config : PredictorConfig
        Its ``step_s`` (s), ``history_s`` (s of slave record kept) and
        ``confidence_window_s`` (the shortest record the gain is computed on) are used.
    """

    def __init__(self, config: PredictorConfig) -> None:
        self.step_s = config.step_s
        self.min_window_s = config.confidence_window_s
        n = max(2, int(config.history_s / config.step_s))
        self._t: deque = deque(maxlen=n)  # slave time (s)
        self._z: deque = deque(maxlen=n)  # slave tool position along the normal (m)
        self._f: deque = deque(maxlen=n)  # measured force (N)
        self._e: deque = deque(maxlen=n)  # measured - model at the slave (N)
        self._stepper: Stepper | None = None
        self._surface_m = 0.0
        self._force_scale = 1.0
        self._without_pairs = 0.0
        self._gains: dict[int, float] = {}
        self._gains_at_s = -math.inf
        self._uniform: np.ndarray | None = None
        self._window_s = 0.0

    @property
    def active(self) -> bool:
        """Return true once a model runs on the slave positions."""
        return self._stepper is not None

    @property
    def latest_time_s(self) -> float:
        """Slave time of the newest sample (s; NaN before any)."""
        return self._t[-1] if self._t else math.nan

    @property
    def latest_error_N(self) -> float:
        """Measured minus model force at the newest slave sample (N; 0 before a model)."""
        return self._e[-1] if (self._e and self.active) else 0.0

    def error_at(self, time_s: float) -> tuple[float, float]:
        """Return (slave time s, error N) of the newest sample at or before ``time_s``.

        ``(nan, 0.0)`` without a model or such a sample. Samples newer than ``time_s``
        (one that arrived in the same step it was measured) are passed over from the end.
        """
        if not self.active:
            return math.nan, 0.0
        for i in range(len(self._t) - 1, -1, -1):
            if self._t[i] <= time_s:
                return self._t[i], self._e[i]
        return math.nan, 0.0

    def add(self, time_s: float, position_m: float, force_N: float) -> None:
        """One slave sample: its time (s), tool position along the normal (m), force (N)."""
        if not (math.isfinite(time_s) and math.isfinite(position_m) and math.isfinite(force_N)):
            return
        if self._t and time_s <= self._t[-1]:
            return  # duplicates and reordered samples: the record runs forward only
        e = self._model_error(time_s, position_m, force_N) if self.active else 0.0
        self._t.append(float(time_s))
        self._z.append(float(position_m))
        self._f.append(float(force_N))
        self._e.append(e)

    def _model_error(self, time_s: float, position_m: float, force_N: float) -> float:
        """Step the slave-side model to ``time_s`` (positions interpolated over a gap)."""
        st = self._stepper
        t0, z0 = (self._t[-1], self._z[-1]) if self._t else (time_s - self.step_s, position_m)
        n = max(1, int(round((time_s - t0) / self.step_s)))
        for k in range(1, n + 1):  # a lost sample: the steps in between on the straight line
            z = z0 + (position_m - z0) * k / n
            st.step(self._surface_m - z)
        return float(force_N) - self._force_scale * st.force_N

    def rebuild(self, model, params: ParameterSet, surface_m: float,
                fitted: bool = True, force_scale: float = 1.0) -> None:
        """Run a new estimate over the slave record: the errors as that model makes them.

        From rest at depth 0, as the master's model is re-run over the master's history,
        each sample interval in whole steps (a gap's positions on the straight line).

        ``fitted``: the model was fitted to this record. Its error is then the fit's
        residual, whose lasting part the fit has taken in, so until the record holds a
        lag pair the gain is 0 (the model alone). An unfitted prior's error is a bias of
        the prior: until a pair shows it decorrelating, the gain is the Smith
        predictor's own, 1 (the measured force plus the model's change since; with 0 the
        prior would be shown uncorrected for a round trip after the slave had measured
        its error).

        ``force_scale``: the share of the model's force the master displays (a prior's
        weight, ``PredictorConfig.prior_weight``); the error is against that force.
        """
        self._stepper = Stepper(model, params, self.step_s)
        self._force_scale = float(force_scale)
        self._surface_m = float(surface_m)
        self._without_pairs = 0.0 if fitted else 1.0
        self._gains_at_s = -math.inf
        if not self._t:
            return
        t = np.fromiter(self._t, float, len(self._t))
        z = np.fromiter(self._z, float, len(self._z))
        f = np.fromiter(self._f, float, len(self._f))
        steps = np.ones(t.size, dtype=np.int64)
        steps[1:] = np.maximum(1, np.rint(np.diff(t) / self.step_s).astype(np.int64))
        sample = np.repeat(np.arange(t.size), steps)  # the sample each step ends towards
        ends = np.cumsum(steps) - 1  # the step at which each sample is reached
        frac = (np.arange(sample.size) - (ends - steps + 1)[sample] + 1) / steps[sample]
        z_prev = np.concatenate([[z[0]], z[:-1]])
        path = z_prev[sample] + (z[sample] - z_prev[sample]) * frac
        forces = self._force_scale * self._stepper.run_forces(self._surface_m - path)
        self._e.clear()
        self._e.extend((f - forces[ends]).tolist())

    def gain(self, lag_s: float) -> float:
        """Return ``w(lag)`` (see :func:`lag_gain`) from the recent error record."""
        if not self.active or not self._t or not math.isfinite(lag_s):
            return 0.0
        lag = max(0, int(round(lag_s / self.step_s)))
        if lag == 0:
            return 1.0
        now = self._t[-1]
        window = max(self.min_window_s, GAIN_WINDOW_LAGS * lag * self.step_s)
        if now - self._gains_at_s >= GAIN_REFRESH_S or window > self._window_s:
            self._gains_at_s, self._gains, self._window_s = now, {}, window
            n = min(len(self._t), int(window / self.step_s * 1.5) + 10)  # the recent samples
            t = np.fromiter(itertools.islice(reversed(self._t), n), float, n)[::-1]
            e = np.fromiter(itertools.islice(reversed(self._e), n), float, n)[::-1]
            grid = np.arange(max(t[0], now - window), now + 0.5 * self.step_s, self.step_s)
            self._uniform = np.interp(grid, t, e)
        if lag not in self._gains:
            self._gains[lag] = lag_gain(self._uniform, lag, self._without_pairs)
        return self._gains[lag]
