"""The point-contact engine a loop steps: the Stepper, and the output stages after it.

A model spec may hold wrapper effects whose force hook has a per-step form (the effect
API's ``StepUpdate``): the measured force as a function of the tissue's force this step,
the depth and a small state. :func:`point_engine` puts them after the
:class:`~tissue_sim_ros.core.mechanics.simulate.Stepper` as *stages* (a
:class:`StagedEngine`), so tissue_force_node, a bag replay and
``NodeConfig.build_loop`` build the same engine from a model and its values. Which stages a
model has is asked of the resolvers the effect layer registers
(:func:`register_stage_resolver`): this layer knows no effect.

A stage keeps this contract: ``step(force_N, depth_m) -> force_N`` once per model step,
``reset()``, ``state() -> ndarray`` and ``set_state(ndarray)`` (a record snapshot holds it
after the Stepper's state), ``set_values(values)`` for a live parameter change.
"""

from __future__ import annotations

from typing import Callable, Protocol

import numpy as np

from tissue_sim_ros.core.mechanics.models import Model
from tissue_sim_ros.core.mechanics.params import parameter_set, ParameterSet
from tissue_sim_ros.core.mechanics.simulate import InputError, Stepper


__all__ = ['point_engine', 'register_stage_resolver', 'Stage', 'StagedEngine', 'stages_for',
           'tree_parameters']


class Stage(Protocol):
    """One output stage (see the module docstring)."""

    state_size: int

    def step(self, force_N: float, depth_m: float) -> float: ...

    def reset(self) -> None: ...

    def state(self) -> np.ndarray: ...

    def set_state(self, state: np.ndarray) -> None: ...

    def set_values(self, values: dict) -> None: ...


#: resolver(model_name, values, step_s) -> list of Stage, or None when it does not know it
_RESOLVERS: list[Callable] = []


def register_stage_resolver(resolve: Callable) -> None:
    """Let :func:`point_engine` ask ``resolve(model_name, values, step_s)`` for stages."""
    if resolve not in _RESOLVERS:
        _RESOLVERS.append(resolve)


def stages_for(model_name: str, values: dict, step_s: float) -> list:
    """Return the output stages of ``model_name`` (none for a plain preset)."""
    for resolve in _RESOLVERS:
        stages = resolve(model_name, values, step_s)
        if stages is not None:
            return list(stages)
    return []


class StagedEngine:
    """A Stepper followed by output stages; the interface of the Stepper the loop uses.

    Parameters
    ----------
    stepper : Stepper
        The tissue (its parameters are the model tree's).
    stages : list of Stage
        Run in order on each step's force.
    """

    def __init__(self, stepper: Stepper, stages: list) -> None:
        self.stepper = stepper
        self.stages = list(stages)
        self.force_N = 0.0

    @property
    def compiled(self):
        return self.stepper.compiled

    @property
    def step_s(self) -> float:
        return self.stepper.step_s

    @property
    def in_contact(self) -> bool:
        return self.stepper.in_contact

    @property
    def surface_m(self) -> float:
        return self.stepper.surface_m

    def step(self, depth_m: float) -> float:
        """Advance one step to ``depth_m`` (m); return the measured force (N)."""
        f = self.stepper.step(depth_m)
        for stage in self.stages:
            f = stage.step(f, depth_m)
        self.force_N = f
        return f

    def reset(self, depth_m: float = 0.0) -> float:
        """Tissue and stages back to rest; return the tissue's force at rest (N)."""
        for stage in self.stages:
            stage.reset()
        self.force_N = self.stepper.reset(depth_m)
        return self.force_N

    def set_parameters(self, params: ParameterSet) -> None:
        """Apply new values: the tree's to the Stepper, every one to the stages."""
        self.stepper.set_parameters(tree_parameters(self.stepper.compiled.model, params))
        values = params.values()
        for stage in self.stages:
            stage.set_values(values)

    def state(self) -> np.ndarray:
        """Return the Stepper's state followed by each stage's."""
        return np.concatenate([self.stepper.state(), *(s.state() for s in self.stages)])

    def set_state(self, state) -> None:
        """Set what :meth:`state` returned."""
        new = np.asarray(state, dtype=float)
        n = self.stepper.state().size
        want = n + sum(s.state_size for s in self.stages)
        if new.shape != (want,):
            raise InputError(f'state of shape {new.shape}, expected ({want},): the Stepper'
                             f' {n} and the stages {[s.state_size for s in self.stages]};'
                             ' state kept')
        self.stepper.set_state(new[:n])
        o = n
        for stage in self.stages:
            stage.set_state(new[o:o + stage.state_size])
            o += stage.state_size


def point_engine(model: Model, params: ParameterSet, step_s: float):
    """Return the engine of a point contact: a Stepper, staged where the model has stages.

    ``params`` holds the tree's values and the stages' (a stage reads its own by name).
    """
    stages = stages_for(model.name, params.values(), step_s)
    if not stages:
        return Stepper(model, params, step_s=step_s)
    return StagedEngine(Stepper(model, tree_parameters(model, params), step_s=step_s), stages)


def tree_parameters(model: Model, params: ParameterSet) -> ParameterSet:
    """Return the part of ``params`` the model's element tree takes (not the stages')."""
    names = set(model.parameter_names)
    return parameter_set(params.name, [p for p in params if p.name in names],
                         per_area=params.per_area, source=params.source)
