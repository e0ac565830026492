"""Indentation protocols of the seed (section 10.6.2) and palpation trajectories.

A :class:`Protocol` is a depth history given by knots of a piecewise-linear path and/or
a smooth function. ``sample`` gives arrays for simulate(); ``depth``/``rate`` and
``breakpoints`` let an independent integrator follow exactly the same input.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Callable

import numpy as np


__all__ = ['Protocol', 'step_hold', 'ramp', 'sine', 'palpation', 'MM_PER_MIN']

MM_PER_MIN = 1e-3 / 60.0  # m/s per mm/min


@dataclass(frozen=True)
class Protocol:
    """A tool depth history.

    Attributes
    ----------
    name : str
    duration_s : float
    knots_s, knots_m : ndarray
        Piecewise-linear depth (m) at knot times (s), or empty when ``func`` is used.
    func : callable or None
        ``func(t) -> (depth_m, rate_m_per_s)`` for smooth histories.
    """

    name: str
    duration_s: float
    knots_s: np.ndarray = field(default_factory=lambda: np.zeros(0))
    knots_m: np.ndarray = field(default_factory=lambda: np.zeros(0))
    func: Callable[[np.ndarray], tuple[np.ndarray, np.ndarray]] | None = None

    def depth(self, t_s) -> np.ndarray:
        """Depth (m) at times t_s."""
        t = np.asarray(t_s, dtype=float)
        if self.func is not None:
            return self.func(t)[0]
        return np.interp(t, self.knots_s, self.knots_m)

    def rate(self, t_s) -> np.ndarray:
        """Return the depth change per second (m/s) at times t_s; right derivatives at knots."""
        t = np.asarray(t_s, dtype=float)
        if self.func is not None:
            return self.func(t)[1]
        slopes = np.diff(self.knots_m) / np.diff(self.knots_s)
        i = np.clip(np.searchsorted(self.knots_s, t, side='right') - 1, 0, slopes.size - 1)
        inside = (t >= self.knots_s[0]) & (t < self.knots_s[-1])
        return np.where(inside, slopes[i], 0.0)

    @property
    def breakpoints(self) -> np.ndarray:
        """Return times (s) where the rate jumps."""
        return self.knots_s if self.func is None else np.array([0.0, self.duration_s])

    def sample(self, rate_hz: float, include_knots: bool = True) -> tuple[np.ndarray, np.ndarray]:
        """Sample at ``rate_hz`` from 0 to duration; knots added so corners are kept."""
        n = int(round(self.duration_s * rate_hz))
        t = np.linspace(0.0, n / rate_hz, n + 1)
        if include_knots and self.knots_s.size:
            t = np.union1d(t, self.knots_s[self.knots_s <= t[-1]])
        return t, self.depth(t)


def step_hold(
    depth_m: float = 4e-3, hold_s: float = 60.0, rise_s: float = 1e-3, name: str | None = None
) -> Protocol:
    """Near-step indentation to ``depth_m`` in ``rise_s`` then hold (relaxation test)."""
    return Protocol(
        name or f'step-hold {depth_m * 1e3:g} mm, {hold_s:g} s',
        rise_s + hold_s,
        np.array([0.0, rise_s, rise_s + hold_s]),
        np.array([0.0, depth_m, depth_m]),
    )


def ramp(rate_m_per_s: float, depth_m: float = 3.6e-3, name: str | None = None) -> Protocol:
    """Constant-rate compression from rest to ``depth_m``."""
    dur = depth_m / rate_m_per_s
    label = name or f'ramp {rate_m_per_s / MM_PER_MIN:g} mm/min to {depth_m * 1e3:g} mm'
    return Protocol(label, dur, np.array([0.0, dur]), np.array([0.0, depth_m]))


def sine(
    mean_m: float = 2e-3,
    amplitude_m: float = 1e-3,
    freq_hz: float = 1.0,
    duration_s: float = 5.0,
    ramp_in_s: float = 0.5,
) -> Protocol:
    """Sinusoidal palpation about ``mean_m``; a smooth cosine ramp-in from rest."""

    def f(t):
        t = np.asarray(t, dtype=float)
        w = 2 * np.pi * freq_hz
        env = np.where(t < ramp_in_s, 0.5 - 0.5 * np.cos(np.pi * t / ramp_in_s), 1.0)
        denv = np.where(
            t < ramp_in_s, 0.5 * np.pi / ramp_in_s * np.sin(np.pi * t / ramp_in_s), 0.0
        )
        base = mean_m + amplitude_m * np.sin(w * t)
        dbase = amplitude_m * w * np.cos(w * t)
        return env * base, denv * base + env * dbase

    return Protocol(
        f'sine {mean_m * 1e3:g}+-{amplitude_m * 1e3:g} mm at {freq_hz:g} Hz', duration_s, func=f
    )


def palpation(
    depth_m: float = 4e-3,
    rate_m_per_s: float = 10e-3,
    hold_s: float = 1.0,
    retract_rate_m_per_s: float = 50e-3,
    pause_s: float = 0.3,
    start_above_m: float = 1e-3,
) -> Protocol:
    """Approach from above, ramp in, hold, fast retract above the surface, re-contact, retract."""
    pts = [(0.0, -start_above_m)]

    def go(to_m, rate):
        t0, x0 = pts[-1]
        pts.append((t0 + abs(to_m - x0) / rate, to_m))

    def wait(dt):
        t0, x0 = pts[-1]
        pts.append((t0 + dt, x0))

    go(depth_m, rate_m_per_s)
    wait(hold_s)
    go(-start_above_m, retract_rate_m_per_s)
    wait(pause_s)
    go(depth_m * 0.75, rate_m_per_s)
    wait(hold_s * 0.5)
    go(-start_above_m, retract_rate_m_per_s)
    ts, xs = zip(*pts)
    return Protocol('palpation', ts[-1], np.array(ts), np.array(xs))
