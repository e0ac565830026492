"""predictor_node in a loop with tissue_force_node.

predictor_node in a loop with tissue_force_node (in one process, no delay links): it
pairs the slave's wrench and tool point, fits, switches to the model and then displays
the model force on the master's pose; the passivity energy is published and >= 0.
"""

import time

from geometry_msgs.msg import PoseStamped, WrenchStamped
import numpy as np
import pytest
from rclpy.qos import qos_profile_sensor_data
from std_msgs.msg import Float64MultiArray

from tissue_sim_ros.nodes.predictor_node import PredictorNode
from tissue_sim_ros.nodes.tissue_force_node import TissueForceNode


@pytest.mark.parametrize('layer', ['one_port', 'two_port'])
def test_predictor_node_learns_the_tissue_and_displays_the_model(ros, layer):
    from rclpy.parameter import Parameter

    # no links here: the slave's outputs are remapped onto the predictor's "delayed" inputs
    # (a relay in this probe, sharing its process with both nodes, passed only ~90 of them
    # in 12 s on a 2-core host whose Stepper.step reference is 2.5 us); the energy report
    # is the one the two-port layer spends (the one-port one ignores it)
    ros.add(TissueForceNode(context=ros.context, cli_args=[
        '--ros-args', '-r', '/tissue/wrench:=/master/wrench',
        '-r', '/tissue/tool_point:=/master/slave_point',
        '-r', '/tissue/energy:=/master/slave_energy']))
    pred = ros.add(
        PredictorNode(
            context=ros.context,
            parameter_overrides=[Parameter('refit_period_s', Parameter.Type.DOUBLE, 0.5),
                                 Parameter('passivity_layer', Parameter.Type.STRING, layer)],
        )
    )
    # on the wall clock its three 1 kHz inputs are taken raw by its loop thread, from a node
    # no executor spins
    assert pred._hot is not None and pred._hot.node not in ros.executor.get_nodes()
    assert {s.topic_name for s in pred._hot.node.subscriptions} == {
        '/master/pose', '/master/wrench', '/master/slave_point'}
    probe = ros.node('master_probe')
    felt, slave, energy = [], [], []
    probe.create_subscription(
        WrenchStamped,
        '/master/feedback_wrench',
        lambda m: felt.append((time.monotonic(), m.wrench.force.z)),
        qos_profile_sensor_data,
    )
    probe.create_subscription(
        WrenchStamped,
        '/master/wrench',
        lambda m: slave.append((time.monotonic(), m.wrench.force.z)),
        qos_profile_sensor_data,
    )
    probe.create_subscription(
        Float64MultiArray, '/predictor_node/passivity', lambda m: energy.append(list(m.data)), 50
    )
    tool = probe.create_publisher(PoseStamped, '/tool/pose', qos_profile_sensor_data)
    master = probe.create_publisher(PoseStamped, '/master/pose', qos_profile_sensor_data)
    msg = PoseStamped()
    t0 = time.monotonic()
    end = t0 + 12.0
    while time.monotonic() < end:
        t = time.monotonic() - t0
        # above the surface, then press-and-hold cycles of 3 mm: in at 6 mm/s, out at 20 mm/s
        # (no steps: a stepped pose makes the node's extrapolation overshoot, and the fit of
        # such a record is slow)
        phase = (t - 0.5) % 2.5
        depth = -1e-3 if t < 0.5 else min(-1e-3 + 6e-3 * phase, 3e-3, 3e-3 - 20e-3 * (phase - 1.5))
        depth = max(depth, -1e-3)
        msg.pose.position.z = -depth
        ns = time.time_ns()
        msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(ns, 1_000_000_000)
        tool.publish(msg)
        master.publish(msg)
        ros.spin_for(0.002)
        if pred.status()['updates'] >= 2 and t > 8.0:
            break
    st = pred.status()
    assert st['fits'] >= 2 and st['updates'] >= 1, repr(st)
    assert st['mode'] == 'model', st
    assert st['nrmse'] < 0.2
    f = np.array([x[1] for x in felt])
    # the master's feedback arrives as the slave's 1 kHz wrench does, through this same probe
    # (which, sharing its process with both nodes, takes only some of either: 553-827 of
    # ~8 000 felt on a 2-core host whose Stepper.step reference is 2.5 us)
    assert f.size > 0.5 * len(slave), (f.size, len(slave))
    assert np.all(np.isfinite(f)) and np.all(f >= 0.0) and f.max() > 0.05
    e = np.array(energy)
    assert e.shape[1] == 3 and np.all(e[:, 0] >= 0.0)
    if layer == 'two_port':  # the tissue returned energy on every retraction, and it came;
        # in predictor mode (the net budget) the operator's own work on the model counts too,
        # so the energy handed out may exceed what was received (by 3e-7 J in 1 of 40 runs,
        # which this line, then `energy_out_J <= received_J`, failed)
        pc = pred._pc
        assert pc.budget == 'net' and pc.received_J > 0.0
        assert pc.energy_out_J <= pc.received_J + pc.energy_in_J and pc.budget_J >= 0.0


def test_predictor_node_rejects_an_unknown_mode(ros):
    from rclpy.parameter import Parameter

    with pytest.raises(ValueError, match='mode'):
        PredictorNode(
            context=ros.context,
            parameter_overrides=[Parameter('mode', Parameter.Type.STRING, 'magic')],
        )


def test_predictor_node_starts_with_a_named_prior_at_its_ranges_weight(ros):
    from rclpy.parameter import Parameter

    pred = ros.add(PredictorNode(context=ros.context, parameter_overrides=[
        Parameter('prior_set', Parameter.Type.STRING, 'takacs-nonlinear'),
        Parameter('prior_scale_range', Parameter.Type.DOUBLE_ARRAY, [0.7, 1.3])]))
    # the model runs from the first step, before any slave data, at the harmonic mean
    assert pred.status()['mode'] == 'model'
    weight = pred._predictor.config.prior_weight
    assert weight == pytest.approx(2 * 0.7 * 1.3 / 2.0)
    # pressed 2 mm in over 0.5 s and held, with no slave: what the operator feels is the
    # prior at its weight (the core's Stepper on the same path, within 3 %, for the wall
    # clock: 0.01 % in three runs; the unweighted prior is 10 % above it)
    from tissue_sim_ros.core.mechanics.presets import parameter_set_named, preset
    from tissue_sim_ros.core.mechanics.simulate import Stepper

    probe = ros.node('prior_probe')
    felt = []
    probe.create_subscription(WrenchStamped, '/master/feedback_wrench',
                              lambda m: felt.append(m.wrench.force.z), qos_profile_sensor_data)
    master = probe.create_publisher(PoseStamped, '/master/pose', qos_profile_sensor_data)
    msg, t0 = PoseStamped(), time.monotonic()
    while (t := time.monotonic() - t0) < 1.0:
        msg.pose.position.z = -2e-3 * min(t / 0.5, 1.0)
        master.publish(msg)
        ros.spin_for(0.002)
    path = 2e-3 * np.minimum(np.arange(1000) / 500.0, 1.0)
    model = preset('wiechert-nonlinear')
    expected = Stepper(model, parameter_set_named('takacs-nonlinear'), 1e-3).run_forces(path)
    assert felt and felt[-1] == pytest.approx(weight * expected[-1], rel=0.03), (
        felt[-1], weight * expected[-1])
    with pytest.raises(ValueError, match='prior_scale_range'):
        PredictorNode(context=ros.context, parameter_overrides=[
            Parameter('prior_set', Parameter.Type.STRING, 'takacs-nonlinear'),
            Parameter('prior_scale_range', Parameter.Type.DOUBLE_ARRAY, [1.3, 0.7])])
    with pytest.raises(ValueError, match='ecoflex-00-30.*has none of'):
        PredictorNode(context=ros.context, parameter_overrides=[
            Parameter('prior_set', Parameter.Type.STRING, 'ecoflex-00-30')])
