"""simulate() for depth histories and the real-time Stepper.

simulate() for arbitrary depth histories and the real-time Stepper: both call the same
compiled kernel (kernels.py), so fitting, bag replay and the node share one physics.
"""

from __future__ import annotations

from dataclasses import dataclass
import logging
import math

import numpy as np

from tissue_sim_ros.core.mechanics import kernels
from tissue_sim_ros.core.mechanics.models import compile_model, CompiledModel, Model
from tissue_sim_ros.core.mechanics.params import ParameterSet
from tissue_sim_ros.errors import TissueSimError


__all__ = ['simulate', 'SimulationResult', 'Stepper', 'InputError', 'DEFAULT_STEP_S']

log = logging.getLogger(__name__)

DEFAULT_STEP_S = 1e-3


class InputError(TissueSimError, ValueError):
    """An input trajectory is malformed (lengths, NaN, time not increasing, ...)."""


@dataclass(frozen=True)
class SimulationResult:
    """Output of :func:`simulate`.

    Attributes
    ----------
    time_s, depth_m, force_N : ndarray, shape (n,)
        Sample times, tool depth and reaction force (N, >= 0).
    surface_m : ndarray, shape (n,)
        Tissue surface deformation (m); equals depth while in contact.
    in_contact : ndarray of bool, shape (n,)
    """

    time_s: np.ndarray
    depth_m: np.ndarray
    force_N: np.ndarray
    surface_m: np.ndarray
    in_contact: np.ndarray


def _as_compiled(model: Model | CompiledModel, params: ParameterSet | None) -> CompiledModel:
    if isinstance(model, CompiledModel):
        if params is not None:
            return compile_model(model.model, params, contact=model.contact)
        return model
    if params is None:
        from tissue_sim_ros.core.mechanics.presets import default_parameters

        params = default_parameters(model)
    return compile_model(model, params)


def check_trajectory(time_s, depth_m, what: str = 'input') -> tuple[np.ndarray, np.ndarray]:
    """Validate a (time, depth) trajectory; return float arrays.

    Raises
    ------
    InputError
        With the index and value of the first offending sample.
    """
    t = np.asarray(time_s, dtype=float)
    u = np.asarray(depth_m, dtype=float)
    if t.ndim != 1 or u.ndim != 1:
        raise InputError(
            f'{what}: time_s and depth_m must be 1-D arrays, got shapes {t.shape} and {u.shape}'
        )
    if t.size != u.size:
        raise InputError(
            f'{what}: time_s has {t.size} samples but depth_m has {u.size}; lengths must match'
        )
    if t.size < 1:
        raise InputError(f'{what}: empty trajectory')
    for name, a in (('time_s', t), ('depth_m', u)):
        bad = np.flatnonzero(~np.isfinite(a))
        if bad.size:
            raise InputError(f'{what}: {name}[{bad[0]}] = {float(a[bad[0]])!r} is not finite')
    if t.size > 1:
        dt = np.diff(t)
        bad = np.flatnonzero(dt <= 0.0)
        if bad.size:
            i = bad[0] + 1
            raise InputError(
                f'{what}: time_s must increase strictly; time_s[{i}] = {float(t[i])!r} s follows '
                f'time_s[{i - 1}] = {float(t[i - 1])!r} s'
            )
    return t, u


def _check_step(step_s: float, name: str) -> float:
    if not (isinstance(step_s, (int, float)) and math.isfinite(step_s) and 0.0 < step_s <= 1.0):
        raise InputError(f'{name} = {step_s!r} s must be in (0, 1] s')
    return float(step_s)


def simulate(
    model: Model | CompiledModel,
    params: ParameterSet | None,
    time_s,
    depth_m,
    max_step_s: float = DEFAULT_STEP_S,
) -> SimulationResult:
    """Reaction force for a tool depth history, the tissue at rest at the first sample.

    Parameters
    ----------
    model : Model or CompiledModel
        Preset or compiled model.
    params : ParameterSet or None
        Values (None: the preset's default set, or the compiled model's own).
    time_s : array_like, shape (n,)
        Strictly increasing sample times (s).
    depth_m : array_like, shape (n,)
        Tool penetration below the undeformed surface (m, positive into the tissue;
        negative is above the surface). Linear between samples.
    max_step_s : float
        Largest integration step (s); sample intervals are split into equal steps.

    Returns
    -------
    SimulationResult
    """
    compiled = _as_compiled(model, params)
    t, u = check_trajectory(time_s, depth_m)
    h = _check_step(max_step_s, 'max_step_s')
    n = t.size
    force = np.empty(n)
    surface = np.empty(n)
    contact = np.empty(n)
    compiled.kernels.simulate_history(compiled.vector, t, u, h, force, surface, contact)
    return SimulationResult(t, u, force, surface, contact > 0.5)


class Stepper:
    """Fixed-step, real-time stepping of one tissue point (the API tissue_force_node calls).

    Parameters
    ----------
    model : Model or CompiledModel
    params : ParameterSet or None
    step_s : float
        Model step h (s); default 1 ms.

    Notes
    -----
    ``step(depth_m)`` advances by exactly ``step_s`` with the depth reached linearly at
    the end of the step and returns the force (N). ``set_parameters`` swaps the
    parameter vector between two steps (the state is kept), so a live change is atomic.
    """

    def __init__(
        self,
        model: Model | CompiledModel,
        params: ParameterSet | None = None,
        step_s: float = DEFAULT_STEP_S,
    ) -> None:
        self._compiled = _as_compiled(model, params)
        self._p = self._compiled.vector
        self._k = self._compiled.kernels  # kernels.py's, or the family of its element laws
        self._h = _check_step(step_s, 'step_s')
        self._state = np.zeros(self._compiled.state_size)
        self.steps = 0
        self.force_N = 0.0
        if self._compiled.law_ids:
            # a user law's kernels compile on first call: here, not in a 1 kHz loop's first step
            self._k.step(self._p, self._state.copy(), 0.0, self._h)
        self.reset()

    @property
    def compiled(self) -> CompiledModel:
        return self._compiled

    @property
    def step_s(self) -> float:
        return self._h

    @property
    def time_s(self) -> float:
        """Model time since the last reset (s)."""
        return self.steps * self._h

    @property
    def in_contact(self) -> bool:
        return bool(self._state[kernels.STATE_CONTACT] > 0.5)

    @property
    def surface_m(self) -> float:
        """Tissue surface deformation (m)."""
        return float(self._state[kernels.STATE_X0])

    def step(self, depth_m: float) -> float:
        """Advance one step to tool depth ``depth_m`` (m); return the force (N, >= 0)."""
        if not math.isfinite(depth_m):
            raise InputError(f'depth_m = {depth_m!r} is not finite; state kept')
        self.force_N = self._k.step(self._p, self._state, depth_m, self._h)
        self.steps += 1
        return self.force_N

    def run(self, depths_m) -> float:
        """Step through a depth sequence (m) in one compiled loop; the last force (N)."""
        d = np.ascontiguousarray(depths_m, dtype=float)
        if d.size == 0:
            return self.force_N
        if not np.all(np.isfinite(d)):
            bad = int(np.flatnonzero(~np.isfinite(d))[0])
            raise InputError(f'depths_m[{bad}] = {d[bad]!r} is not finite; state kept')
        self.force_N = self._k.step_through(self._p, self._state, d, self._h)
        self.steps += d.size
        return self.force_N

    def run_forces(self, depths_m) -> np.ndarray:
        """Step through a depth sequence (m) in one compiled loop; every step's force (N)."""
        d = np.ascontiguousarray(depths_m, dtype=float)
        if not np.all(np.isfinite(d)):
            bad = int(np.flatnonzero(~np.isfinite(d))[0])
            raise InputError(f'depths_m[{bad}] = {d[bad]!r} is not finite; state kept')
        out = np.empty(d.size)
        if d.size:
            self._k.step_through_forces(self._p, self._state, d, self._h, out)
            self.force_N = float(out[-1])
            self.steps += d.size
        return out

    def reset(self, depth_m: float = 0.0) -> float:
        """Return the tissue to rest (every element undeformed) at ``depth_m``; the force (N)."""
        self._state[:] = 0.0
        self.steps = 0
        self.force_N = self._k.rest(self._p, self._state, float(depth_m))
        return self.force_N

    def set_parameters(self, params: ParameterSet) -> None:
        """Validate and apply new values for the same model; the state is kept."""
        compiled = compile_model(self._compiled.model, params, contact=self._compiled.contact)
        if compiled.state_size != self._compiled.state_size:
            raise InputError('new parameters change the number of branches; reset is required')
        self._compiled, self._p = compiled, compiled.vector

    def state(self) -> np.ndarray:
        """Return a copy of the kernel state: surface, contact flag, branch deformations."""
        return self._state.copy()

    def set_state(self, state) -> None:
        """Set the kernel state (a copy of :meth:`state`, e.g. a recorded snapshot)."""
        new = np.asarray(state, dtype=float)
        if new.shape != self._state.shape or not np.all(np.isfinite(new)):
            raise InputError(f'state of shape {new.shape} (finite values expected, shape '
                             f'{self._state.shape}); state kept')
        self._state[:] = new
