"""Two-port time-domain passivity for a delayed force-feedback channel (ROS-free).

The time-domain passivity approach for delayed channels (Ryu, Artigas, Preusche and
co-workers, 2010 onwards): the communication channel between master and slave is a two-port
network, and it is passive when the energy leaving it at each port never exceeds the energy
that has entered it at the other, as far as that port has been told. Here the channel
carries the tool's motion to the slave and the tissue's force back:

* at the **slave**, energy enters the channel when the tissue pushes the retracting tool
  back (``f v < 0``: the tissue returns stored energy); :class:`SlaveEnergyObserver` counts
  it, ``E_in_S``, and the slave sends the running total with its data;
* at the **master**, energy leaves the channel when the displayed force pushes the
  operator's retracting hand (``f v < 0``), ``E_out_M``.

:class:`TwoPortPassivity` (master side) keeps the observed energy

    E_obs(n) = E_in_S(received by step n) - E_out_M(n) >= 0

in every step: where the force the scheme wants would spend more than ``E_obs``, the force
is lowered to spend exactly what is left (a variable damping ``alpha v`` with ``v < 0``).
This is the ``split`` budget, for feedback whose force comes through the channel (delayed
direct feedback): the operator's work on the master port is then the channel's forward
flow, which the slave spends.

**The net budget, for a model on the master side** (``budget='net'``: the predictor of
model-mediated teleoperation). The force displayed is a local model's, and the operator's
work on the master port goes into that model, which stores or dissipates it: it is the
master side's to give back. (The predictor's model, once it takes over from the delayed
force, is re-run over the master's whole history, so it holds the energy of the
indentation the operator made before; the work counts from the start.) The budget is the
master port's own balance plus what the tissue has handed back,

    E_obs(n) = E_in_S(received by step n) + E_in_M(n) - E_out_M(n) >= 0,

``E_in_M`` the operator's work on the master port (``f v > 0``). The guarantee: the
operator never takes out more energy than it put in plus what the real tissue has returned
into the channel. The operator's work may be spent only in the steps whose force is the
model's (``step(..., from_model=True)``): while a predictor shows the delayed force (before
its first fit, or falling back), that force came through the channel, the operator's work
went on to the slave, and, as with the split budget, only the received energy may be
spent (the work still counts towards ``E_in_M``). Spent in those steps too, it let the
delayed force of a first hold switch between zero and its value 24 times in 0.1 s on the
bench (a tissue 1.5x the nominal one; 1.44 switches per s of contact over 30 s, 0.18 now).

With the split budget a local model must wait a round trip for the tissue's report of each
retraction before it may return the energy the operator has just stored in it; on the
bench that cost +97 % error at 50 ms and 6x on a 1 ms link, all of it in the first
palpation cycle, where the force rising at the model's takeover found the budget empty.

Unlike the one-port controller (:mod:`~tissue_sim_ros.core.teleop.passivity`), whose
budget is the master's own port energy, the budget here grows as the slave's energy
arrives, so after a first cycle the master releases the force the tissue has actually
returned, without switching between zero and the wanted force. Sign convention as in
``passivity``: ``force_N >= 0`` pushes the tool out along the normal, ``depth_rate > 0``
presses in.
"""

from __future__ import annotations

import math

from tissue_sim_ros.core.teleop.passivity import PassivityStep, PortCounters
from tissue_sim_ros.errors import ConfigurationError


__all__ = ['SlaveEnergyObserver', 'TwoPortPassivity']


def _check_dt(dt_s: float) -> None:
    if not (dt_s > 0.0 and math.isfinite(dt_s)):
        raise ConfigurationError(f'dt_s = {dt_s!r} must be > 0 s')


class SlaveEnergyObserver:
    """Slave side: the energy the tissue hands into the channel, and what it takes out.

    Attributes
    ----------
    energy_in_J : float
        Energy the tissue returned to the channel (J): sum of ``max(-f v, 0) dt``.
    energy_out_J : float
        Energy the channel put into the tissue (J): sum of ``max(f v, 0) dt``.
    """

    def __init__(self) -> None:
        self.energy_in_J = 0.0
        self.energy_out_J = 0.0
        self._depth_m: float | None = None

    def step(self, force_N: float, depth_m: float, dt_s: float) -> float:
        """Observe one slave step: its force (N) and tool depth at its end (m); E_in_S (J)."""
        _check_dt(dt_s)
        if not (math.isfinite(force_N) and math.isfinite(depth_m)):
            return self.energy_in_J  # a bad sample moves no energy
        if self._depth_m is not None:
            work = max(force_N, 0.0) * (depth_m - self._depth_m)  # f v dt
            if work < 0.0:
                self.energy_in_J -= work
            else:
                self.energy_out_J += work
        self._depth_m = float(depth_m)
        return self.energy_in_J


class TwoPortPassivity(PortCounters):
    """Master side of the two-port controller (see module docstring).

    Parameters
    ----------
    enabled : bool
        False: observe only (the force passes unchanged; ``energy_J`` may go negative),
        which is how a scheme without the layer is measured.
    max_rise_n_per_s : float
        After a limited step the force comes back no faster than this (N/s).
    budget : {'split', 'net'}
        ``split``: E_in_S(received) - E_out_M, for force that comes through the channel;
        ``net``: plus the operator's work E_in_M, for a model on the master side (see the
        module docstring).
    """

    BUDGETS = ('split', 'net')

    def __init__(self, enabled: bool = True, max_rise_n_per_s: float = math.inf,
                 budget: str = 'split') -> None:
        if not max_rise_n_per_s > 0.0:
            raise ConfigurationError(f'max_rise_n_per_s = {max_rise_n_per_s!r} must be > 0 N/s')
        if budget not in self.BUDGETS:
            raise ConfigurationError(f'budget = {budget!r}; expected one of'
                                     f' {", ".join(self.BUDGETS)}')
        self.budget = budget
        self.enabled = bool(enabled)
        self.max_rise_n_per_s = float(max_rise_n_per_s)
        self._allowed_N = math.inf  # the force a limited release may rise to next step
        self.received_J = 0.0  # E_in_S as the newest slave data report it
        self.energy_out_J = 0.0  # E_out_M
        self.energy_in_J = 0.0  # E_in_M: the operator's work on the channel (reported)
        self._reset_counters()

    def on_slave_energy(self, energy_in_J: float) -> None:
        """Take the slave's running E_in_S (J) from its data; stale or bad reports are ignored."""
        if math.isfinite(energy_in_J) and energy_in_J > self.received_J:
            self.received_J = float(energy_in_J)

    @property
    def _arrived_J(self) -> float:
        """Energy the master may hand out in all (J): received, plus its own port's if net."""
        return self.received_J + (self.energy_in_J if self.budget == 'net' else 0.0)

    @property
    def budget_J(self) -> float:
        """Return E_obs (J): the energy the master may still hand the operator."""
        return self._arrived_J - self.energy_out_J

    def step(self, force_N: float, depth_rate_m_per_s: float, dt_s: float,
             from_model: bool = True) -> PassivityStep:
        """Observe (and, if enabled, limit) one master step; see ``PassivityController.step``.

        ``from_model``: this step's force is the master-side model's (with the net budget the
        operator's work may then be spent); False: it came through the channel (a
        predictor showing the delayed force), and only the received energy may be spent,
        as with the split budget. The operator's work counts in either case.
        """
        _check_dt(dt_s)
        spendable_J = (self._arrived_J if from_model else self.received_J)
        f = max(force_N, 0.0) if math.isfinite(force_N) else 0.0
        v = depth_rate_m_per_s if math.isfinite(depth_rate_m_per_s) else 0.0
        self.steps += 1
        alpha, limited = 0.0, False
        work = f * v * dt_s
        if self.enabled and f > self._allowed_N:
            # after a limited step the force comes back no faster than max_rise_n_per_s,
            # whichever way the hand moves: a force cut on retraction that returned the
            # moment the hand reversed would switch between zero and its value
            f = self._allowed_N
            work = f * v * dt_s
        if work < 0.0:  # the channel pushes the operator's hand: energy leaves at the master
            left_J = spendable_J - self.energy_out_J
            if self.enabled and -work > left_J:
                self.active_steps += 1
                self.limited_steps += 1
                limited = True
                f_out = max(left_J, 0.0) / (abs(v) * dt_s)
                alpha = (f - f_out) / abs(v)
                self.dissipated_J += (f - f_out) * abs(v) * dt_s
                f = f_out
                # exactly the budget is spent (f_out |v| dt may round above it): the total
                # itself, so that E_obs is exactly 0, never -1 ulp
                self.energy_out_J = max(self.energy_out_J, spendable_J)
            else:
                self.energy_out_J -= work
        else:
            self.energy_in_J += work
        want = max(force_N, 0.0) if math.isfinite(force_N) else 0.0
        self._allowed_N = (f + self.max_rise_n_per_s * dt_s) if f < want else math.inf
        self.energy_J = self.budget_J
        self.min_energy_J = min(self.min_energy_J, self.energy_J)
        return PassivityStep(f, self.energy_J, alpha, limited)
