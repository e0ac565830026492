"""Distributed (nonuniform) contact, seed Eq. 10.19-10.20.

The surface under a line indenter is cut into cells of edge ``cell_m`` (default 0.1 mm).
Within ``radius_m`` of the indentation line a cell's deformation is the tool depth
times the quadratic profile ``w(y) = (1 - |y|/rho)^2`` (Eq. 10.20 integrated in time:
a constant rate gives each cell a constant rate), zero beyond. Each cell is an
independent point model with per-m^2 parameters (Table 10.2) and its own unilateral
contact; the force is the area-weighted sum (Eq. 10.19). The deformation is uniform
along the indenter, so the cells of one row are identical and the row is computed
once and weighted by the contact width; the profile is symmetric, so one side is
computed and weighted twice.

The seed does not state rho; ``DEFAULT_RADIUS_M`` is our choice (docs/errata.md).
"""

from __future__ import annotations

from dataclasses import dataclass
import math

import numpy as np

from tissue_sim_ros.core.mechanics.models import compile_model, CompiledModel, Model
from tissue_sim_ros.core.mechanics.params import ParameterError, ParameterSet
from tissue_sim_ros.core.mechanics.simulate import _check_step, check_trajectory, DEFAULT_STEP_S


__all__ = ['LineIndenter', 'DistributedModel', 'DEFAULT_RADIUS_M']

DEFAULT_RADIUS_M = 10e-3
DEFAULT_CELL_M = 0.1e-3
DEFAULT_WIDTH_M = 25e-3  # specimens were 25 mm wide under a 30 mm indenter (seed 10.7.1)


@dataclass(frozen=True)
class LineIndenter:
    """Geometry of a line-like indentation.

    Parameters
    ----------
    radius_m : float
        Reach rho of the deformation on each side of the line (m).
    width_m : float
        Contact length along the indenter (m).
    cell_m : float
        Cell edge (m).
    """

    radius_m: float = DEFAULT_RADIUS_M
    width_m: float = DEFAULT_WIDTH_M
    cell_m: float = DEFAULT_CELL_M

    def __post_init__(self) -> None:
        for name, lo, hi in (
            ('radius_m', 1e-5, 1.0),
            ('width_m', 1e-5, 1.0),
            ('cell_m', 1e-6, 1e-2),
        ):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and lo <= v <= hi):
                raise ParameterError(
                    f'indenter {name} = {v!r} m is out of range [{lo:g}, {hi:g}] m'
                )
        if self.cell_m > self.radius_m:
            raise ParameterError(
                f'indenter cell_m = {self.cell_m!r} m exceeds radius_m = {self.radius_m!r} m'
            )

    def cells(self) -> tuple[np.ndarray, np.ndarray]:
        """Depth weights (-) and areas (m^2, symmetry and width included) of one side's cells."""
        n = int(round(self.radius_m / self.cell_m))
        y = (np.arange(n) + 0.5) * self.cell_m
        weights = (1.0 - np.minimum(y / self.radius_m, 1.0)) ** 2
        areas = np.full(n, 2.0 * self.cell_m * self.width_m)
        return weights, areas


class DistributedModel:
    """A point model with per-m^2 parameters spread over a line indenter's contact.

    Parameters
    ----------
    model : Model
    params : ParameterSet
        Per-m^2 set (``per_area=True``), e.g. ``takacs-specific``.
    indenter : LineIndenter
    step_s : float
        Model step of the real-time :meth:`step` (s).
    """

    def __init__(
        self,
        model: Model,
        params: ParameterSet,
        indenter: LineIndenter | None = None,
        step_s: float = DEFAULT_STEP_S,
    ) -> None:
        if not params.per_area:
            raise ParameterError(
                'distributed contact needs a per-m^2 parameter set (N/m^3, N*s/m^3);'
                f" '{params.name}' is per specimen"
            )
        self.compiled: CompiledModel = compile_model(model, params, allow_per_area=True)
        self.indenter = indenter or LineIndenter()
        self.weights, self.areas = self.indenter.cells()
        self._states = np.zeros((self.weights.size, self.compiled.state_size))
        self._h = _check_step(step_s, 'step_s')
        self.reset()

    @property
    def n_cells(self) -> int:
        """Cells computed (one side, one row)."""
        return int(self.weights.size)

    def simulate(self, time_s, depth_m, max_step_s: float = DEFAULT_STEP_S) -> np.ndarray:
        """Total force (N) for a tool depth history (m), tissue at rest at the first sample."""
        t, u = check_trajectory(time_s, depth_m)
        h = _check_step(max_step_s, 'max_step_s')
        force = np.empty(t.size)
        self.compiled.kernels.distributed_history(
            self.compiled.vector, t, u, self.weights, self.areas, h, force)
        return force

    # Real-time stepping (node): same kernel, state kept here.
    @property
    def step_s(self) -> float:
        """Model step of :meth:`step` (s)."""
        return self._h

    def reset(self) -> float:
        """Put every cell at rest; return the force (0 N)."""
        return self.compiled.kernels.rest_cells(
            self.compiled.vector, self._states, self.weights, self.areas, 0.0
        )

    def set_parameters(self, params: ParameterSet) -> None:
        """Validate and apply new per-m^2 values (same model); cell states are kept."""
        if not params.per_area:
            raise ParameterError(
                f"distributed contact needs a per-m^2 parameter set; '{params.name}' is not"
            )
        compiled = compile_model(self.compiled.model, params, allow_per_area=True)
        if compiled.state_size != self.compiled.state_size:
            raise ParameterError('new parameters change the number of branches; reset is required')
        self.compiled = compiled

    def step(self, depth_m: float) -> float:
        """Advance all cells one step to tool depth ``depth_m`` (m); return the force (N)."""
        return self.compiled.kernels.distributed_step(
            self.compiled.vector, self._states, self.weights, self.areas, float(depth_m), self._h
        )
