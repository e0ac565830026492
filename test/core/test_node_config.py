"""NodeConfig: one description of tissue_force_node's loop, for node, recorder and replay."""

from dataclasses import replace
import math

import pytest

from tissue_sim_ros.core import parameter_set_named
from tissue_sim_ros.core.io.bag_read import BagError
from tissue_sim_ros.core.io.node_config import NodeConfig


def _config(**kw):
    return NodeConfig('wiechert-nonlinear', parameter_set_named('takacs-nonlinear'), 1e-3, **kw)


def test_custom_data_round_trip_keeps_every_field():
    cfg = _config(surface_point_m=(0.0, 0.0, 0.01), max_force_n=12.5, start_ns=123,
                  input_timeout_s=0.1, max_rate_n_per_s=1000.0, max_jump_m=0.01,
                  max_catchup_steps=400)
    custom = cfg.custom_data()
    assert all(isinstance(v, str) for v in custom.values())
    back = NodeConfig.from_custom_data(custom)
    # units and bounds come back by name (descriptions may differ), values exactly
    assert replace(back, params=cfg.params) == cfg
    assert back.params.values() == cfg.params.values()


def test_older_bags_without_the_new_keys_get_the_defaults():
    custom = {k: v for k, v in _config().custom_data().items()
              if not k.endswith(('max_jump_m', 'max_catchup_steps'))}
    back = NodeConfig.from_custom_data(custom)
    assert back.max_jump_m == math.inf and back.max_catchup_steps == 10**9


def test_missing_or_bad_keys_name_the_key():
    custom = _config().custom_data()
    with pytest.raises(BagError, match="no 'tissue_sim_ros.step_s'"):
        NodeConfig.from_custom_data({k: v for k, v in custom.items() if not k.endswith('step_s')},
                                    'b')
    with pytest.raises(BagError, match='b: bad tissue_sim_ros custom_data'):
        NodeConfig.from_custom_data(dict(custom, **{'tissue_sim_ros.fade_s': 'soon'}), 'b')


def test_from_ros_parameters_maps_the_node_names():
    values = {'model': 'wiechert-nonlinear', 'params': 'takacs-nonlinear', 'rate_hz': 500.0,
              'surface_point_m': [0.0, 0.0, 0.002], 'max_force_rate_n_per_s': 250.0,
              'max_catchup_steps': 10, 'qos_reliability': 'reliable'}
    table = parameter_set_named('takacs-nonlinear').values()
    values.update({f'tissue.{k}': v for k, v in table.items()})
    cfg = NodeConfig.from_ros_parameters(values)
    assert cfg.step_s == 2e-3 and cfg.max_rate_n_per_s == 250.0 and cfg.max_catchup_steps == 10
    assert cfg.surface_point_m == (0.0, 0.0, 0.002)
    assert cfg.params.values() == parameter_set_named('takacs-nonlinear').values()
    assert set(NodeConfig.ros_parameter_names()) >= {'rate_hz', 'max_force_rate_n_per_s', 'model'}
    loop = cfg.build_loop()
    assert loop.step_s == 2e-3 and loop.max_catchup_steps == 10 and loop.max_rate_n_per_s == 250.0
