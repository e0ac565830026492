"""Time-domain passivity observer and controller on a force-feedback port (ROS-free).

Ryu, Kwon and Hannaford (2004) style, impedance causality: the master's velocity is the
input, the feedback force the output. Sign convention of this package: ``force_N`` >= 0 is
the tissue pushing the tool back out along the surface normal, ``depth_rate_m_per_s`` > 0
is the operator pressing in, so the power the operator puts into the remote side is
``P = force_N * depth_rate_m_per_s`` and the port is passive while the observed energy

    E(n) = sum_{i <= n} f_out(i) v(i) dt  >= 0.

A delayed or model-mediated force can make E fall below zero (the remote side hands the
operator energy it never received: e.g. a retraction that feels the old, larger force).
Then the controller adds a variable damping alpha >= 0,

    f_out = f_in + alpha v,   alpha = -E_pre / (v^2 dt),  E_pre = E(n-1) + f_in v dt,

bounded by ``max_damping_ns_per_m``. When the bounded damping cannot restore E >= 0 (low
speed, large force deficit), the force is lowered just enough that E stays at zero; the
steps where that happened are counted (``limited_steps``), so the bound's cost is visible.
A tissue cannot pull, so f_out is also kept >= 0; f_out = 0 draws no energy, hence E >= 0
holds in every step by construction (E(0) = 0).
"""

from __future__ import annotations

from dataclasses import dataclass
import math

from tissue_sim_ros.errors import ConfigurationError


__all__ = ['PassivityController', 'PassivityStep', 'PortCounters']


@dataclass(frozen=True)
class PassivityStep:
    """One controller step.

    Attributes
    ----------
    force_N : float
        Output force (N), >= 0.
    energy_J : float
        Observed energy after the step (J), >= 0.
    damping_ns_per_m : float
        Damping applied in the step (N*s/m).
    limited : bool
        True when the damping bound was hit and the force was lowered beyond it.
    """

    force_N: float
    energy_J: float
    damping_ns_per_m: float
    limited: bool


class PortCounters:
    """What every passivity layer counts, read by the bench and the nodes.

    Attributes
    ----------
    energy_J, min_energy_J : float
        Observed energy after the last step and its lowest value (J).
    dissipated_J : float
        Energy the layer took out (J).
    active_steps, limited_steps, steps : int
        Steps it acted in, steps it had to lower the force beyond its normal action, all steps.
    """

    def _reset_counters(self) -> None:
        self.energy_J = 0.0
        self.min_energy_J = 0.0
        self.dissipated_J = 0.0
        self.active_steps = 0
        self.limited_steps = 0
        self.steps = 0


class PassivityController(PortCounters):
    """Passivity observer + variable-damping controller for one force-feedback port.

    Parameters
    ----------
    max_damping_ns_per_m : float
        Upper bound of the variable damping (N*s/m), > 0.
    enabled : bool
        False: observe only (the energy is still computed, the force passes unchanged),
        which is how the delayed schemes without the layer are measured.
    """

    def __init__(self, max_damping_ns_per_m: float = 200.0, enabled: bool = True) -> None:
        if not (math.isfinite(max_damping_ns_per_m) and max_damping_ns_per_m > 0.0):
            raise ConfigurationError(
                f'max_damping_ns_per_m = {max_damping_ns_per_m!r} must be a finite number > 0'
                ' N*s/m'
            )
        self.max_damping_ns_per_m = float(max_damping_ns_per_m)
        self.enabled = bool(enabled)
        self._reset_counters()

    def reset(self) -> None:
        """Forget the observed energy (e.g. after the operator released the device)."""
        self.__init__(self.max_damping_ns_per_m, self.enabled)

    def step(self, force_N: float, depth_rate_m_per_s: float, dt_s: float) -> PassivityStep:
        """Observe (and, if enabled, correct) one sample of the port.

        Parameters
        ----------
        force_N : float
            Force the scheme wants to display (N, >= 0 along the normal).
        depth_rate_m_per_s : float
            Operator's penetration rate (m/s) in the same step.
        dt_s : float
            Step (s), > 0.
        """
        if not (dt_s > 0.0 and math.isfinite(dt_s)):
            raise ConfigurationError(f'dt_s = {dt_s!r} must be > 0 s')
        f = force_N if math.isfinite(force_N) else 0.0
        v = depth_rate_m_per_s if math.isfinite(depth_rate_m_per_s) else 0.0
        self.steps += 1
        alpha, limited = 0.0, False
        e_pre = self.energy_J + f * v * dt_s
        if self.enabled and e_pre < 0.0:
            self.active_steps += 1
            v2dt = v * v * dt_s
            # v * v can underflow to 0 while f * v * dt < 0: then only the bound applies
            alpha = (
                self.max_damping_ns_per_m
                if v2dt <= 0.0
                else min(-e_pre / v2dt, self.max_damping_ns_per_m)
            )
            f_out = max(f + alpha * v, 0.0)
            if self.energy_J + f_out * v * dt_s < 0.0:
                # bounded damping is not enough: lower the force so that E stays exactly >= 0
                limited = True
                self.limited_steps += 1
                budget = abs(v) * dt_s
                f_out = max(min(f_out, self.energy_J / budget), 0.0) if budget > 0.0 else 0.0
            self.dissipated_J += (f_out - f) * v * dt_s
            f = f_out
        self.energy_J = (
            max(self.energy_J + f * v * dt_s, 0.0)
            if self.enabled
            else self.energy_J + f * v * dt_s
        )
        self.min_energy_J = min(self.min_energy_J, self.energy_J)
        return PassivityStep(f, self.energy_J, alpha, limited)
