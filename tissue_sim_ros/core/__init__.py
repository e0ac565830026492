"""ROS-free tissue mechanics core (numpy, scipy, numba; never rclpy).

Typical use::

    from tissue_sim_ros.core import preset, parameter_set_named, simulate
    res = simulate(preset("wiechert-nonlinear"), parameter_set_named("takacs-nonlinear"), t, depth)
"""

from tissue_sim_ros.core.mechanics.elements import Damper, Parallel, Series, Spring
from tissue_sim_ros.core.mechanics.models import compile_model, CompiledModel, Model
from tissue_sim_ros.core.mechanics.params import Parameter, ParameterError, ParameterSet
from tissue_sim_ros.core.mechanics.presets import (
    default_parameters,
    parameter_set_named,
    PARAMETER_SET_NAMES,
    preset,
    PRESET_NAMES,
)
from tissue_sim_ros.core.mechanics.simulate import (
    DEFAULT_STEP_S,
    InputError,
    simulate,
    SimulationResult,
    Stepper,
)


__all__ = [
    'Damper',
    'Parallel',
    'Series',
    'Spring',
    'CompiledModel',
    'Model',
    'compile_model',
    'Parameter',
    'ParameterError',
    'ParameterSet',
    'PARAMETER_SET_NAMES',
    'PRESET_NAMES',
    'default_parameters',
    'parameter_set_named',
    'preset',
    'DEFAULT_STEP_S',
    'InputError',
    'SimulationResult',
    'Stepper',
    'simulate',
]
