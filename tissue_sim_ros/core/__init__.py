"""ROS-free tissue mechanics core (numpy, scipy, numba; never rclpy).

Typical use::

    from tissue_sim_ros.core import preset, parameter_set_named, simulate
    res = simulate(preset("wiechert-nonlinear"), parameter_set_named("takacs-nonlinear"), t, depth)
"""

import importlib

#: where each name of the package's front is defined. Imported on first use (PEP 562): a
#: process that needs only ``core.io`` or ``core.runtime`` (delay_node, a bag writer, the
#: recorder) does not pay numba's and scipy's ~0.5 s of start-up for the mechanics
_FRONT = {
    'tissue_sim_ros.core.mechanics.elements': ('Damper', 'Parallel', 'Series', 'Spring'),
    'tissue_sim_ros.core.mechanics.models': ('compile_model', 'CompiledModel', 'Model'),
    'tissue_sim_ros.core.mechanics.params': ('Parameter', 'ParameterError', 'ParameterSet'),
    'tissue_sim_ros.core.mechanics.presets': ('default_parameters', 'parameter_set_named',
                                              'PARAMETER_SET_NAMES', 'preset', 'PRESET_NAMES'),
    'tissue_sim_ros.core.mechanics.simulate': ('DEFAULT_STEP_S', 'InputError', 'simulate',
                                               'SimulationResult', 'Stepper'),
}
_WHERE = {name: module for module, names in _FRONT.items() for name in names}


def __getattr__(name: str):
    """Return a name of :data:`__all__` from its module, imported now (PEP 562)."""
    module = _WHERE.get(name)
    if module is None:
        raise AttributeError(f'module {__name__!r} has no attribute {name!r}')
    value = getattr(importlib.import_module(module), name)
    globals()[name] = value  # the next lookup is a plain attribute
    return value


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(_WHERE))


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
