"""What tissue_force_node runs with: one dataclass for the node, the recorder, golden and replay.

Its fields are stored in a bag's rosbag2 ``custom_data`` (``tissue_sim_ros.<field>``, strings
only), so a bag says what produced its forces and replay rebuilds the same loop.
"""

from __future__ import annotations

from dataclasses import dataclass, fields, replace
import json
import math
from typing import Mapping

from tissue_sim_ros.core.io.bag_read import BagError
from tissue_sim_ros.core.mechanics.models import template_parameter
from tissue_sim_ros.core.mechanics.params import parameter_set, ParameterSet
from tissue_sim_ros.core.mechanics.presets import preset
from tissue_sim_ros.core.runtime.engines import point_engine
from tissue_sim_ros.core.runtime.force_loop import Engine, ForceLoop, SurfacePlane


__all__ = ['CUSTOM_DATA_PREFIX', 'NodeConfig']

CUSTOM_DATA_PREFIX = 'tissue_sim_ros.'

# ROS parameter of tissue_force_node -> field, where the names differ
_ROS_NAMES = {'max_force_rate_n_per_s': 'max_rate_n_per_s'}


@dataclass(frozen=True)
class NodeConfig:
    """tissue_force_node's model, parameters and loop settings (SI units).

    Attributes
    ----------
    model : str
        Model preset name.
    params : ParameterSet
        Parameter values the model runs with.
    step_s : float
        Model step (s), ``1 / rate_hz``.
    surface_point_m, surface_normal : tuple of 3 float
        The undeformed surface plane (m; unit normal towards the tool).
    max_force_n : float
        Output saturation (N).
    extrapolate_max_s, twist_fresh_s : float
        Depth extrapolation limits (s).
    start_ns : int or None
        Clock time (ns) of model time 0; None when unknown (replay anchors on the first wrench).
    input_timeout_s, fade_s : float
        Input loss: fade the force out after this long without a valid pose, over ``fade_s`` (s).
    max_rate_n_per_s : float
        Slew limit of the output force (N/s; ROS parameter ``max_force_rate_n_per_s``).
    max_jump_m : float
        A pose farther than this from the previous one is rejected (m).
    max_catchup_steps : int
        Most model steps one late tick may run before the loop resynchronises.
    effects_modules : str
        User effect files or modules the node loaded (comma-separated; "" none): a replay
        loads them too, as the model may use their effects (``model`` ``base+effect``).
    """

    model: str
    params: ParameterSet
    step_s: float
    surface_point_m: tuple = (0.0, 0.0, 0.0)
    surface_normal: tuple = (0.0, 0.0, 1.0)
    max_force_n: float = 50.0
    extrapolate_max_s: float = 0.02
    twist_fresh_s: float = 0.05
    start_ns: int | None = None
    input_timeout_s: float = math.inf
    fade_s: float = 0.5
    max_rate_n_per_s: float = math.inf
    max_jump_m: float = math.inf
    max_catchup_steps: int = 10**9
    effects_modules: str = ''

    # ------------------------------------------------------------ building
    def build_loop(self, engine: Engine | None = None) -> ForceLoop:
        """Return the node's :class:`ForceLoop`; ``engine`` defaults to a point-contact Stepper."""
        if engine is None:
            engine = point_engine(preset(self.model), self.params, self.step_s)
        return ForceLoop(
            engine,
            self.step_s,
            SurfacePlane(self.surface_point_m, self.surface_normal),
            max_force_n=self.max_force_n,
            max_catchup_steps=self.max_catchup_steps,
            extrapolate_max_s=self.extrapolate_max_s,
            twist_fresh_s=self.twist_fresh_s,
            input_timeout_s=self.input_timeout_s,
            fade_s=self.fade_s,
            max_rate_n_per_s=self.max_rate_n_per_s,
            max_jump_m=self.max_jump_m,
        )

    def with_params(self, values: dict) -> NodeConfig:
        """Return the same configuration with some parameter values changed (e.g. perturbed)."""
        return replace(self, params=self.params.with_values(values))

    # ------------------------------------------------------- ROS parameters
    @staticmethod
    def ros_parameter_names() -> list[str]:
        """tissue_force_node parameters this configuration is made of (besides ``tissue.*``)."""
        back = {v: k for k, v in _ROS_NAMES.items()}
        names = [
            'params' if f.name == 'params' else back.get(f.name, f.name)
            for f in fields(NodeConfig)
            if f.name not in ('step_s', 'start_ns')
        ]
        return names + ['rate_hz']

    @classmethod
    def from_ros_parameters(
        cls, values: Mapping[str, object], params: ParameterSet | None = None
    ) -> NodeConfig:
        """From tissue_force_node's parameter values (``rate_hz``, ``tissue.<name>``, ...).

        ``params`` is used as it is when given; otherwise it is built from the
        ``tissue.<name>`` values.
        """
        if params is None:
            tissue = {
                n[len('tissue.'):]: float(v) for n, v in values.items() if n.startswith('tissue.')
            }
            params = parameter_set(
                str(values.get('params') or 'node'),
                [template_parameter(n, v, False) for n, v in tissue.items()],
            )
        kwargs = {}
        for f in fields(cls):
            ros = next((r for r, name in _ROS_NAMES.items() if name == f.name), f.name)
            if f.name in ('params', 'step_s', 'start_ns') or ros not in values:
                continue
            kwargs[f.name] = _convert(f.type, values[ros])
        return cls(params=params, step_s=1.0 / float(values['rate_hz']), **kwargs)

    # --------------------------------------------------------- custom_data
    def custom_data(self) -> dict[str, str]:
        """As stored in a bag's rosbag2 custom_data: ``tissue_sim_ros.<field>`` -> string."""
        out = {}
        for f in fields(self):
            value = getattr(self, f.name)
            if f.name == 'params':
                out['params'] = json.dumps(value.values())
                out['params_name'] = value.name
            elif value is not None:
                out[f.name] = (
                    json.dumps(list(value))
                    if isinstance(value, tuple)
                    else (repr(value) if isinstance(value, float) else str(value))
                )
        return {CUSTOM_DATA_PREFIX + k: v for k, v in out.items()}

    @classmethod
    def from_custom_data(cls, custom: Mapping[str, str], where: str = 'bag') -> NodeConfig:
        """Rebuild from a bag's custom_data.

        Keys missing from older bags take the field defaults; ``model``, ``params`` and
        ``step_s`` are required.

        Raises
        ------
        BagError
            Naming ``where`` and the missing or bad key.
        """

        def get(key):
            value = custom.get(CUSTOM_DATA_PREFIX + key)
            if value is None:
                raise BagError(
                    f"{where}: custom_data has no '{CUSTOM_DATA_PREFIX}{key}': not recorded by"
                    ' tissue_sim_ros (record with `tissue-sim record`, or pass the model'
                    ' explicitly)'
                )
            return value

        try:
            values = json.loads(get('params'))
            params = parameter_set(
                custom.get(CUSTOM_DATA_PREFIX + 'params_name', 'recorded'),
                [template_parameter(n, float(v), False) for n, v in values.items()],
            )
            kwargs = {}
            for f in fields(cls):
                if f.name == 'params':
                    continue
                raw = (
                    get(f.name)
                    if f.name in ('model', 'step_s')
                    else custom.get(CUSTOM_DATA_PREFIX + f.name)
                )
                if raw is not None:
                    kwargs[f.name] = _convert(
                        f.type, json.loads(raw) if f.type == 'tuple' else raw
                    )
            return cls(params=params, **kwargs)
        except (ValueError, TypeError, AttributeError) as exc:
            raise BagError(f'{where}: bad tissue_sim_ros custom_data: {exc}') from None


def _convert(type_name: str, value):
    """Return a ROS or custom_data value as the field's type (annotations are strings here)."""
    if type_name == 'tuple':
        return tuple(float(v) for v in value)
    if type_name == 'float':
        return float(value)
    if type_name in ('int', 'int | None'):
        return int(value)
    return str(value)
