"""The clock-driven fixed-step loop behind tissue_force_node, without ROS.

The node converts messages to numbers and calls :class:`ForceLoop`; everything that
decides a force lives here or in the stepper, so it is testable without a ROS graph:

* geometry: tool position -> penetration depth through a plane (:class:`SurfacePlane`);
* input hold: between tool samples the depth is extrapolated with the tool velocity
  (twist when fresh, else the last two poses) for at most ``extrapolate_max_s``;
* timing: every tick runs as many model steps as the clock says are due, so model time
  never drifts from the clock; a late tick catches up; after a stall of more than
  ``max_catchup_steps`` the loop resynchronises instead of bursting;
* input checks: non-finite values, stamps out of order or from the future, and jumps larger
  than ``max_jump_m`` are rejected with a reason (the model keeps its last valid input);
* input loss: ``input_timeout_s`` after the last valid pose the output fades linearly to 0
  over ``fade_s`` (no step), and fades back in over ``fade_s`` when input returns;
* output limits: finite, >= 0 along the normal, <= ``max_force_n``; between two published
  values the force changes by at most ``max_rate_n_per_s * step_s`` (also after a late tick
  that ran many steps, so a CPU stall never reaches the device as a jump).
"""

from __future__ import annotations

from dataclasses import dataclass
import math
from typing import Mapping, Protocol as TypingProtocol

import numpy as np

from tissue_sim_ros.core.runtime import step_record
from tissue_sim_ros.errors import ConfigurationError


__all__ = ['SurfacePlane', 'ForceLoop', 'TickResult', 'Engine', 'LATE_TICK_BINS']

#: Upper edges (steps due in one tick, inclusive) of the late-tick histogram: a tick that
#: runs 1 step is on time; 2 is one step (1 ms at 1 kHz) late; the last bin is everything above.
LATE_TICK_BINS = (1, 2, 3, 5, 10, 20, 50, 100, 1000)


class Engine(TypingProtocol):
    """What the loop steps.

    :class:`~tissue_sim_ros.core.mechanics.simulate.Stepper` or a distributed model.
    """

    def step(self, depth_m: float) -> float: ...

    def reset(self) -> float: ...


@dataclass(frozen=True)
class SurfacePlane:
    """Undeformed tissue surface: a point on it and its outward normal (tool side).

    Parameters
    ----------
    point_m : sequence of 3 float
        A point of the surface (m), in the tool pose's frame.
    normal : sequence of 3 float
        Outward normal (any length > 0; normalised here).
    """

    point_m: tuple = (0.0, 0.0, 0.0)
    normal: tuple = (0.0, 0.0, 1.0)

    def __post_init__(self) -> None:
        p = np.asarray(self.point_m, dtype=float)
        n = np.asarray(self.normal, dtype=float)
        if p.shape != (3,) or not np.all(np.isfinite(p)):
            raise ConfigurationError(
                f'surface point_m = {list(self.point_m)!r} must be 3 finite numbers (m)'
            )
        norm = float(np.linalg.norm(n)) if n.shape == (3,) and np.all(np.isfinite(n)) else 0.0
        if norm < 1e-12:
            raise ConfigurationError(
                f'surface normal = {list(self.normal)!r} must be 3 finite numbers, not all zero'
            )
        object.__setattr__(self, 'point_m', tuple(p))
        object.__setattr__(self, 'normal', tuple(n / norm))

    def depth_m(self, position_m) -> float:
        """Penetration (m) of a point below the surface (positive inside the tissue)."""
        p, n = self.point_m, self.normal
        return (
            (p[0] - position_m[0]) * n[0]
            + (p[1] - position_m[1]) * n[1]
            + (p[2] - position_m[2]) * n[2]
        )

    def depth_rate(self, velocity_m_per_s) -> float:
        """Rate of penetration (m/s) of a point moving with the given velocity."""
        n = self.normal
        return -(
            velocity_m_per_s[0] * n[0] + velocity_m_per_s[1] * n[1] + velocity_m_per_s[2] * n[2]
        )


@dataclass(frozen=True)
class TickResult:
    """Outcome of one :meth:`ForceLoop.tick`.

    Attributes
    ----------
    force_N : float
        Force magnitude along the normal after limits (N).
    model_time_s : float
        Model time after the tick (s, on the caller's clock).
    steps : int
        Model steps run in this tick (0: early tick, >1: caught up).
    resynced_steps : int
        Steps skipped because the loop stalled longer than ``max_catchup_steps``.
    outputs : tuple of (float, float)
        ``(model_time_s, force_N)`` of every step to publish, in order: each due step when
        the tick ran at most ``publish_steps`` of them, else only the last.
    unpublished_steps : int
        Steps run in this tick that are not in ``outputs`` (a long catch-up).
    """

    force_N: float
    model_time_s: float
    steps: int
    resynced_steps: int
    outputs: tuple = ()
    unpublished_steps: int = 0


class ForceLoop:
    """Fixed-step tissue loop driven by a clock.

    Parameters
    ----------
    engine : Engine
        The model, stepping ``step_s`` per call.
    step_s : float
        Model step (s), equal to the engine's.
    surface : SurfacePlane
    max_force_n : float
        Output saturation (N).
    max_catchup_steps : int
        Most steps one tick may run to catch up.
    extrapolate_max_s : float
        Longest extrapolation of the depth past the last tool sample (s).
    twist_fresh_s : float
        A twist older than this (s) is not used for the velocity.
    """

    def __init__(
        self,
        engine: Engine,
        step_s: float,
        surface: SurfacePlane | None = None,
        max_force_n: float = math.inf,
        max_catchup_steps: int = 1000,
        extrapolate_max_s: float = 0.02,
        twist_fresh_s: float = 0.05,
        input_timeout_s: float = math.inf,
        fade_s: float = 0.5,
        max_rate_n_per_s: float = math.inf,
        max_jump_m: float = math.inf,
        future_tolerance_s: float = 0.05,
    ) -> None:
        if not (math.isfinite(step_s) and step_s > 0):
            raise ConfigurationError(f'step_s = {step_s!r} must be > 0 s')
        if not (max_force_n > 0):
            raise ConfigurationError(f'max_force_n = {max_force_n!r} must be > 0 N')
        self.engine = engine
        self.step_s = float(step_s)
        self.surface = surface or SurfacePlane()
        self.max_force_n = float(max_force_n)
        self.max_catchup_steps = int(max_catchup_steps)
        self.extrapolate_max_s = float(extrapolate_max_s)
        self.twist_fresh_s = float(twist_fresh_s)
        self._t0: float | None = None
        self.steps = 0
        self.ticks = 0
        self.late_ticks = 0
        self.caught_up_steps = 0
        self.resynced_steps = 0
        # ticks by steps due (see LATE_TICK_BINS); the extra last bin holds the rest
        self.due_histogram = [0] * (len(LATE_TICK_BINS) + 1)
        self.force_N = 0.0
        self._pose: tuple[float, float] | None = None  # (stamp_s, depth_m)
        self._prev_pose: tuple[float, float] | None = None
        self._twist: tuple[float, float] | None = None  # (stamp_s, depth rate m/s)
        self.last_input_s: float | None = None
        self.poses = 0  # tool poses accepted
        self.input_timeout_s = float(input_timeout_s)
        self.fade_s = max(float(fade_s), 1e-9)
        self.max_rate_n_per_s = float(max_rate_n_per_s)
        self.max_jump_m = float(max_jump_m)
        self.future_tolerance_s = float(future_tolerance_s)
        # output fade factor in [0, 1]; with a timeout, output fades in with the first input
        self.gain = 0.0 if math.isfinite(self.input_timeout_s) else 1.0
        self.rejected: dict[str, int] = {}
        self._rejected_seen = 0
        self._last_output_N = 0.0
        #: a list to append one step-record row per model step to, or None (not recording)
        self.record: list | None = None

    # ------------------------------------------------------------------ inputs
    def check_pose(self, stamp_s: float, position_m, now_s: float | None = None) -> str:
        """Why a pose would be rejected ("" if it is valid)."""
        if not (math.isfinite(stamp_s) and all(math.isfinite(float(c)) for c in position_m)):
            return 'non-finite value'
        if self._pose is not None and stamp_s < self._pose[0]:
            return 'stamp older than the previous pose'
        if now_s is not None and stamp_s > now_s + self.future_tolerance_s:
            return 'stamp in the future'
        if (
            self._pose is not None
            and abs(self.surface.depth_m(position_m) - self._pose[1]) > self.max_jump_m
        ):
            return 'jump larger than max_jump_m'
        return ''

    def on_pose(self, stamp_s: float, position_m, now_s: float | None = None) -> float | None:
        """Take a tool position sample.

        Return its depth (m), or None if rejected (counted by reason).
        """
        reason = self.check_pose(stamp_s, position_m, now_s)
        if reason:
            self.rejected[reason] = self.rejected.get(reason, 0) + 1
            return None
        d = self.surface.depth_m(position_m)
        self.poses += 1
        self._prev_pose, self._pose = self._pose, (float(stamp_s), d)
        self.last_input_s = float(stamp_s) if now_s is None else float(now_s)
        return d

    def on_twist(self, stamp_s: float, velocity_m_per_s) -> None:
        """Take a tool linear velocity sample (m/s, same frame as the surface)."""
        self._twist = (float(stamp_s), self.surface.depth_rate(velocity_m_per_s))

    def depth_rate_at(self, t_s: float) -> float:
        """Depth rate (m/s) used to extrapolate at time t_s: fresh twist, else pose difference."""
        if self._twist is not None and abs(t_s - self._twist[0]) <= self.twist_fresh_s:
            return self._twist[1]
        if self._pose is not None and self._prev_pose is not None:
            dt = self._pose[0] - self._prev_pose[0]
            if 0.0 < dt <= self.twist_fresh_s:
                return (self._pose[1] - self._prev_pose[1]) / dt
        return 0.0

    def depth_at(self, t_s: float) -> float:
        """Tool depth (m) at model time t_s; 1 m above the surface (no contact) before any pose."""
        if self._pose is None:
            return -1.0  # no tool yet: well above any surface
        ahead = min(max(t_s - self._pose[0], 0.0), self.extrapolate_max_s)
        return self._pose[1] + self.depth_rate_at(t_s) * ahead

    # ------------------------------------------------------------------ loop
    def start(self, now_s: float) -> None:
        """Anchor model time to the clock (s)."""
        self._t0 = float(now_s)
        self.steps = 0

    @property
    def model_time_s(self) -> float:
        return (self._t0 or 0.0) + self.steps * self.step_s

    def tick(self, now_s: float, publish_steps: int = 1) -> TickResult:
        """Run every model step due at clock time now_s; return the limited force.

        Parameters
        ----------
        now_s : float
            Clock time (s).
        publish_steps : int
            A tick that runs at most this many steps limits (fade, slew) and reports every
            step's force, so each can be published with its own stamp; a longer catch-up
            reports only the last, limited once: after a stall the device sees one bounded
            change, never a burst of stale values.
        """
        if self._t0 is None:
            self.start(now_s)
        self.ticks += 1
        due = int(math.floor((now_s - self._t0) / self.step_s + 1e-9)) - self.steps
        skipped = 0
        if due > self.max_catchup_steps:
            skipped = due - self.max_catchup_steps
            self.steps += skipped  # resynchronise: model time jumps with the clock
            self.resynced_steps += skipped
            due = self.max_catchup_steps
        if due > 0:
            self.due_histogram[_bin_of(due + skipped)] += 1
        if due > 1:
            self.late_ticks += 1
            self.caught_up_steps += due - 1
        each = 0 < due <= publish_steps
        outputs = []
        rec = self.record
        for k in range(max(due, 0)):
            self.steps += 1
            t = self.model_time_s
            depth = self.depth_at(t)
            f = self.engine.step(depth)
            last = k == due - 1
            if each or last:
                # fade and slew advance by one step per published value; a long catch-up
                # publishes only its last step: after a stall the device sees the same
                # bounded change per message, never a jump
                self._update_gain(now_s if last else t, self.step_s)
                self.force_N = self.output(f)
                outputs.append((t, self.force_N))
            if rec is not None:
                rec.append(self._row(t, depth, f, each or last, skipped if k == 0 else 0))
        steps = max(due, 0)
        return TickResult(self.force_N, self.model_time_s, steps, skipped, tuple(outputs),
                          steps - len(outputs))

    def _row(self, t_s: float, depth_m: float, force_model_n: float, published: bool,
             skipped: int) -> tuple:
        """One row of the step record (see core.runtime.step_record.STEP_FIELDS)."""
        flags = 0
        if self._pose is None:
            flags |= step_record.NO_INPUT
        elif t_s > self._pose[0]:
            flags |= step_record.EXTRAPOLATED
        total = sum(self.rejected.values())
        if total != self._rejected_seen:
            flags |= step_record.REJECTED
            self._rejected_seen = total
        if self.gain < 1.0:
            flags |= step_record.FADING
        if skipped:
            flags |= step_record.RESYNCED
        if published:
            flags |= step_record.PUBLISHED
        return (float(self.steps), t_s, depth_m, self.depth_rate_at(t_s), force_model_n,
                self.force_N if published else math.nan, self.gain, float(flags))

    def output(self, force_n: float) -> float:
        """Return the published force for the stepper's ``force_n``: limits, gain, slew (N)."""
        return self._slew(self.gain * self.limit(force_n), self.step_s)

    def snapshot(self) -> dict:
        """Return what the output limits carry from step to step (part of a loop snapshot)."""
        return {'gain': self.gain, 'force_N': self.force_N, 'last_output_N': self._last_output_N,
                'max_force_n': self.max_force_n}

    def restore(self, snapshot: Mapping) -> None:
        """Set the output-limit state of :meth:`snapshot` (replay from a snapshot)."""
        self.gain = float(snapshot['gain'])
        self.force_N = float(snapshot['force_N'])
        self._last_output_N = float(snapshot['last_output_N'])
        self.max_force_n = float(snapshot['max_force_n'])

    def lag_s(self, now_s: float) -> float:
        """Return how far model time trails the clock (s).

        Below step_s right after a tick when nothing drifts.
        """
        return now_s - self.model_time_s

    def late_tick_histogram(self) -> dict[str, int]:
        """Return the ticks by the number of steps they ran.

        ``{"1": on time, "2": 1 step late, ..., ">1000": ...}``.
        """
        out, lo = {}, 1
        for edge, n in zip(LATE_TICK_BINS, self.due_histogram):
            out[str(edge) if edge == lo else f'{lo}-{edge}'] = n
            lo = edge + 1
        out[f'>{LATE_TICK_BINS[-1]}'] = self.due_histogram[-1]
        return out

    def _update_gain(self, now_s: float, dt_s: float) -> None:
        """Fade out after the input timeout, back in when input returns (linear, fade_s)."""
        stale = math.isfinite(self.input_timeout_s) and (
            self.last_input_s is None or now_s - self.last_input_s > self.input_timeout_s
        )
        step = dt_s / self.fade_s
        self.gain = max(0.0, self.gain - step) if stale else min(1.0, self.gain + step)

    def _slew(self, target_n: float, dt_s: float) -> float:
        """Limit the output's rate of change to max_rate_n_per_s."""
        if math.isfinite(self.max_rate_n_per_s):
            lim = self.max_rate_n_per_s * dt_s
            target_n = min(max(target_n, self._last_output_N - lim), self._last_output_N + lim)
        target_n = min(max(target_n, 0.0), self.max_force_n)
        self._last_output_N = target_n
        return target_n

    def limit(self, force_n: float) -> float:
        """Output limits: NaN/inf or negative -> 0, saturate at max_force_n (N)."""
        if not math.isfinite(force_n) or force_n <= 0.0:
            return 0.0 if not (math.isinf(force_n) and force_n > 0) else self.max_force_n
        return min(force_n, self.max_force_n)

    def reset(self) -> None:
        """Tissue back to rest; model time keeps following the clock."""
        self.engine.reset()
        self.force_N = 0.0
        self._last_output_N = 0.0

    def input_age_s(self, now_s: float) -> float:
        """Seconds since the last tool pose (inf before any)."""
        return math.inf if self.last_input_s is None else now_s - self.last_input_s


def _bin_of(due: int) -> int:
    for i, edge in enumerate(LATE_TICK_BINS):
        if due <= edge:
            return i
    return len(LATE_TICK_BINS)
