"""Recursive estimator for model-mediated feedback: the literature's baseline (ROS-free).

Model-mediated teleoperation schemes in the literature mostly identify a simple contact
model online with recursive least squares (Kelvin-Voigt or Hunt-Crossley). This is that
baseline, so that :mod:`~tissue_sim_ros.core.teleop.predictor`'s windowed Wiechert refits can be
compared with it on the same closed loop (``teleop-bench --scheme predictor_recursive``):

    f = theta0 + theta1 d + theta2 d^2 + theta3 d' + theta4 d d'

a Hunt-Crossley-like polynomial, linear in theta, with d the depth below the surface found
at contact onset (the slave position where the force first exceeds ``contact_force_n``;
theta0 absorbs the detection offset) and d' its rate. RLS with exponential forgetting,
updated on every in-contact slave sample; confidence is the exponentially weighted NRMSE
of the a-priori prediction errors. Output handling is the predictor's: parameter changes
and mode switches reach the output at most at ``max_update_rate_n_per_s``, and above
``fallback_nrmse`` the delayed force is shown instead.
"""

from __future__ import annotations

from dataclasses import dataclass
import math

import numpy as np

from tissue_sim_ros.core.teleop.interface import PredictorConfig, PredictorState
from tissue_sim_ros.errors import ConfigurationError


__all__ = ['RecursivePredictor', 'RecursiveEstimate']


@dataclass(frozen=True)
class RecursiveEstimate:
    """Current state of the recursive estimator (what :func:`teleop` reads from an estimate)."""

    theta: tuple
    surface_m: float
    nrmse: float


def _regressor(depth_m: float, rate_m_per_s: float) -> np.ndarray:
    return np.array([1.0, depth_m, depth_m * depth_m, rate_m_per_s, depth_m * rate_m_per_s])


# Regressor scales (1, m, m^2, m/s, m^2/s at a few mm and ~10 mm/s): RLS runs on scaled
# regressors so that the initial covariance means the same for every coefficient.
_SCALE = np.array([1.0, 1e-3, 1e-6, 1e-2, 1e-5])


class RecursivePredictor(PredictorState):
    """RLS-identified polynomial contact model on the master's pose (see module docstring).

    Parameters
    ----------
    config : PredictorConfig
        Shared settings (``step_s``, ``contact_force_n``, ``fallback_nrmse``,
        ``max_update_rate_n_per_s``, ``max_force_n``, ``nominal_surface_m``).
    forgetting : float
        RLS forgetting factor per slave sample, in (0, 1]; 0.9995 at 1 kHz forgets with a
        2 s time constant.
    min_contact_samples : int
        In-contact samples before the model may be used.
    """

    def __init__(
        self,
        config: PredictorConfig | None = None,
        forgetting: float = 0.9995,
        min_contact_samples: int = 100,
    ) -> None:
        if not (0.0 < forgetting <= 1.0):
            raise ConfigurationError(f'forgetting = {forgetting!r}; expected a factor in (0, 1]')
        super().__init__(config)
        self.forgetting = float(forgetting)
        self.min_contact_samples = int(min_contact_samples)
        self._theta = np.zeros(5)  # in scaled regressor units
        self._P = np.eye(5) * 1e3
        self._prev: tuple | None = None  # last slave sample (t, position, force)
        self._rate = 0.0
        self._in_contact = False
        self._err2 = 0.0
        self._f2 = 0.0
        self._contact_samples = 0
        self._master_prev: float | None = None
        self._theta_used = self._theta.copy()

    # ----------------------------------------------------------- inputs
    def on_slave_sample(self, time_s: float, position_m: float, force_N: float) -> None:
        """One (delayed) slave sample.

        Its time (s), tool position along the normal (m), force (N).
        """
        if not (math.isfinite(time_s) and math.isfinite(position_m) and math.isfinite(force_N)):
            return
        if self._prev is not None and time_s <= self._prev[0]:
            return
        self._direct_N = max(float(force_N), 0.0)
        contact = force_N > self.config.contact_force_n
        if self._prev is not None:
            dt = time_s - self._prev[0]
            # depth rate from slave positions (the slave reports where its tool was)
            self._rate = 0.8 * self._rate + 0.2 * (-(position_m - self._prev[1]) / dt)
            if contact and not self._in_contact:
                self._surface_m = self._prev[1]  # onset: the last position without force
        self._in_contact = contact
        self._prev = (float(time_s), float(position_m), float(force_N))
        if contact:
            self._update(self._surface_m - position_m, self._rate, force_N)

    def _update(self, depth_m: float, rate: float, force_N: float) -> None:
        phi = _regressor(depth_m, rate) / _SCALE
        err = force_N - float(phi @ self._theta)
        lam = self.forgetting
        Pphi = self._P @ phi
        gain = Pphi / (lam + float(phi @ Pphi))
        self._theta = self._theta + gain * err
        self._P = (self._P - np.outer(gain, Pphi)) / lam
        a = 1.0 - 1.0 / 500.0  # confidence averages the last ~0.5 s of contact samples
        self._err2 = a * self._err2 + (1 - a) * err * err
        self._f2 = a * self._f2 + (1 - a) * force_N * force_N
        self._contact_samples += 1
        self.updates += 1
        nrmse = math.sqrt(self._err2 / max(self._f2, 1e-18))
        self.estimate = RecursiveEstimate(tuple(self._theta / _SCALE), self._surface_m, nrmse)

    # ----------------------------------------------------------- the loop
    def _model_force(self, theta: np.ndarray, depth_m: float, rate: float) -> float:
        if depth_m <= 0.0:
            return 0.0
        return max(float((_regressor(depth_m, rate) / _SCALE) @ theta), 0.0)

    def step(self, master_position_m: float, time_s: float | None = None) -> float:
        """One master step at the master's tool position (m along the normal); the force (N).

        ``time_s`` (the master's time) is not used: the polynomial has no delayed term.
        """
        if not math.isfinite(master_position_m):
            return self.force_N
        rate = (
            0.0
            if self._master_prev is None
            else -(master_position_m - self._master_prev) / self.config.step_s
        )
        self._master_prev = master_position_m
        depth = self._surface_m - master_position_m
        ready = self._contact_samples >= self.min_contact_samples and self.estimate is not None
        limit = self.config.fallback_nrmse * (1.0 if self.using_model else 0.8)
        want_model = ready and self.estimate.nrmse <= limit
        if self.using_model:
            # continuity across the parameter change since the last step
            self._offset_N += self._model_force(self._theta_used, depth, rate) - self._model_force(
                self._theta, depth, rate
            )
        self._theta_used = self._theta.copy()
        if want_model != self.using_model:
            before = (
                self._model_force(self._theta, depth, rate) if self.using_model else self._direct_N
            )
            after = self._model_force(self._theta, depth, rate) if want_model else self._direct_N
            self._offset_N += before - after
            if not want_model:
                self.fallbacks += 1
                self.warnings.append(
                    'recursive model does not explain the slave data (NRMSE '
                    f'{self.estimate.nrmse:.2f}): direct delayed feedback'
                )
            self.using_model = want_model
        return self._output(
            self._model_force(self._theta, depth, rate) if self.using_model else self._direct_N
        )

    def status(self) -> dict:
        """Mode, estimate and counters, for diagnostics (each RLS update counts as a fit)."""
        e = self.estimate
        return self._status(
            self.updates, {f'theta{i}': v for i, v in enumerate(e.theta)} if e else {}
        )
