"""tissue_force_node in-process: pose -> wrench equals core simulate().

Parameters; reset; diagnostics.
"""


from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import PoseStamped, WrenchStamped
import numpy as np
import pytest
from rclpy.parameter import Parameter
from rclpy.qos import qos_profile_sensor_data
from rosgraph_msgs.msg import Clock
from std_srvs.srv import Trigger

from tissue_sim_ros.core import parameter_set_named, preset, simulate, Stepper
from tissue_sim_ros.nodes.common.stamps import stamp_to_ns
from tissue_sim_ros.nodes.tissue_force_node import TissueForceNode

# every test here runs on both executors the node supports
pytestmark = pytest.mark.parametrize('ros', ['single', 'events'], indirect=True)


NS = 1_000_000_000


def _stamp(ns):
    from builtin_interfaces.msg import Time

    return Time(sec=ns // NS, nanosec=ns % NS)


def _drive_in_sim_time(ros, node, depth):
    """Publish ``depth[1:]`` one pose per sim-time millisecond; the wrench of each step."""
    probe = ros.node('probe')
    clock_pub = probe.create_publisher(Clock, '/clock', 10)
    pose_pub = probe.create_publisher(PoseStamped, '/tool/pose', qos_profile_sensor_data)
    got = {}
    probe.create_subscription(
        WrenchStamped,
        '/tissue/wrench',
        lambda m: got.__setitem__(
            m.header.stamp.sec * NS + m.header.stamp.nanosec, m.wrench.force.z
        ),
        qos_profile_sensor_data,
    )
    t0 = 100 * NS
    ros.spin_until(
        lambda: (
            pose_pub.get_subscription_count() > 0 and probe.count_publishers('/tissue/wrench') > 0
        )
    )
    clock_pub.publish(Clock(clock=_stamp(t0)))
    assert ros.spin_until(lambda: node._start_ns == t0, 5.0), (
        'the first sim-time tick did not anchor model time'
    )
    n = depth.size - 1
    for k in range(1, n + 1):
        ns = t0 + k * 1_000_000
        pose = PoseStamped()
        pose.header.stamp = _stamp(ns)
        pose.header.frame_id = 'tissue'
        pose.pose.position.z = -depth[k]
        pose_pub.publish(pose)
        ros.executor.spin_once(timeout_sec=0.0)
        ros.spin_until(lambda: node._loop.poses >= k, 1.0, 0.0)
        clock_pub.publish(Clock(clock=_stamp(ns)))
        assert ros.spin_until(lambda: ns in got, 2.0), f'no wrench stamped at step {k}'
    return np.array([got[t0 + k * 1_000_000] for k in range(1, n + 1)])


@pytest.mark.parametrize('hot_path', ['raw', 'objects'])
def test_sim_time_pose_to_wrench_matches_core_simulate(ros, hot_path):
    # fade-in over one step and no slew limit: the raw physics, comparable with simulate();
    # the same through the CDR codec (raw bytes in and out) and through rclpy's objects
    node = ros.add(
        TissueForceNode(
            context=ros.context,
            parameter_overrides=[
                Parameter('use_sim_time', value=True),
                Parameter('hot_path', value=hot_path),
                Parameter('fade_s', value=1e-3),
                Parameter('max_force_rate_n_per_s', value=1e9),
            ],
        )
    )
    n = 600
    t = np.arange(n + 1) * 1e-3
    depth = np.clip(4e-3 * np.sin(np.pi * t / 0.6), -1e-3, None) - 2e-4
    out = _drive_in_sim_time(ros, node, depth)
    # the node starts at rest at t0 with no tool: the same as simulate() from a free start
    ref = simulate(
        preset('wiechert-nonlinear'),
        parameter_set_named('takacs-nonlinear'),
        t,
        np.concatenate([[-1.0], depth[1:]]),
    ).force_N
    assert out.max() > 0.3
    np.testing.assert_allclose(out, ref[1:], rtol=1e-9, atol=1e-12)


def test_live_parameters_validated_and_applied(ros):
    node = ros.add(TissueForceNode(context=ros.context))
    bad = node.set_parameters([Parameter('tissue.k1', value=-1.0)])[0]
    assert not bad.successful and 'tissue.k1' in bad.reason and '-1.0' in bad.reason
    assert node.get_parameter('tissue.k1').value == pytest.approx(0.438)
    ro = node.set_parameters([Parameter('rate_hz', value=10.0)])[0]
    assert not ro.successful  # read-only
    ok = node.set_parameters(
        [Parameter('tissue.k0', value=4.06), Parameter('max_force_n', value=5.0)]
    )[0]
    assert ok.successful
    ros.spin_for(0.05)  # applied between steps, on the next tick
    assert node.config.params.value('k0') == 4.06 and node._loop.max_force_n == 5.0
    unrelated = node.set_parameters([Parameter('use_sim_time', value=False)])[0]
    assert unrelated.successful


def test_reset_service_and_diagnostics(ros):
    node = ros.add(TissueForceNode(context=ros.context))
    probe = ros.node('probe')
    pose_pub = probe.create_publisher(PoseStamped, '/tool/pose', qos_profile_sensor_data)
    diags = []
    probe.create_subscription(DiagnosticArray, '/diagnostics', diags.append, 10)
    pose = PoseStamped()
    pose.pose.position.z = -3e-3

    def press():
        pose_pub.publish(pose)
        return node._loop.force_N > 0.2

    assert ros.spin_until(press, 5.0)
    pose.pose.position.z = 1e-3  # lift the tool: no force, but the surface is still dented
    assert ros.spin_until(lambda: pose_pub.publish(pose) or node._loop.force_N == 0.0, 2.0)
    ros.spin_for(0.05)
    assert node._loop.engine.surface_m > 0.0
    client = probe.create_client(Trigger, '/tissue_force_node/reset')
    assert client.wait_for_service(timeout_sec=5.0)
    future = client.call_async(Trigger.Request())
    assert ros.spin_until(future.done, 5.0) and future.result().success
    ros.spin_for(0.05)  # applied on the next tick
    assert node._loop.engine.surface_m == 0.0 and node._loop.force_N == 0.0
    assert ros.spin_until(lambda: len(diags) > 0, 3.0)
    keys = {kv.key for kv in diags[-1].status[0].values}
    assert {'rate_hz', 'late_ticks', 'caught_up_steps', 'input_age_s', 'in_contact'} <= keys


def test_distributed_contact_node(ros):
    node = ros.add(
        TissueForceNode(
            context=ros.context,
            parameter_overrides=[
                Parameter('contact', value='distributed'),
                Parameter('indenter_radius_m', value=0.005),
            ],
        )
    )
    probe = ros.node('probe')
    pub = probe.create_publisher(PoseStamped, '/tool/pose', qos_profile_sensor_data)
    pose = PoseStamped()
    pose.pose.position.z = -4e-3

    def press():
        pub.publish(pose)
        return node._loop.force_N > 0.05

    assert ros.spin_until(press, 5.0)
    assert node.config.params.per_area and node._loop.engine.n_cells == 50
    bad = node.set_parameters([Parameter('tissue.k0', value=-5.0)])[0]
    assert not bad.successful


def test_real_material_preset_runs_by_its_name_alone(ros):
    # `-p params:=ecoflex-00-30` picks its model (the fitted finite-strain law); the model
    # parameter holds the resolved name, which is what a recorder stores
    node = ros.add(TissueForceNode(context=ros.context, parameter_overrides=[
        Parameter('params', value='ecoflex-00-30'), Parameter('max_force_n', value=500.0),
        Parameter('max_force_rate_n_per_s', value=1e6)]))
    assert node.get_parameter('model').value == 'hyperelastic-ogden-2'
    assert node.config.model == 'hyperelastic-ogden-2'
    assert node.config.params.value('H0_m') == pytest.approx(0.03)
    probe = ros.node('probe')
    pub = probe.create_publisher(PoseStamped, '/tool/pose', qos_profile_sensor_data)
    pose = PoseStamped()
    pose.pose.position.z = -6e-3  # 20 % strain of the 30 mm cylinder
    stepper = Stepper(preset('hyperelastic-ogden-2'), parameter_set_named('ecoflex-00-30'))
    expect = stepper.step(6e-3)

    def pressed():
        pub.publish(pose)
        return abs(node._loop.force_N - expect) < 1e-6 * expect

    assert ros.spin_until(pressed, 5.0), (node._loop.force_N, expect)
    assert 30.0 < expect < 80.0  # the phantom's own load at 6 mm is ~50 N


def test_a_forward_step_of_the_system_clock_is_followed_and_named_not_called_a_stall(ros):
    # NTP or a resumed VM sets the system clock: the ROS clock leaps, the monotonic one does
    # not. Model time follows the ROS clock (the stamps stay ROS time), and the warning and
    # diagnostics say the clock jumped rather than that the loop stalled.
    from rclpy.time import Time

    node = ros.add(TissueForceNode(context=ros.context))
    real_clock = node.get_clock()
    offset_ns = [0]

    class SteppedClock:
        def now(self):
            return Time(nanoseconds=real_clock.now().nanoseconds + offset_ns[0],
                        clock_type=real_clock.clock_type)

    node.get_clock = SteppedClock
    probe = ros.node('probe')
    stamps, diags = [], []
    probe.create_subscription(WrenchStamped, '/tissue/wrench',
                              lambda m: stamps.append(stamp_to_ns(m.header.stamp)),
                              qos_profile_sensor_data)
    probe.create_subscription(DiagnosticArray, '/diagnostics', diags.append, 10)
    assert ros.spin_until(lambda: len(stamps) > 50, 5.0)
    offset_ns[0] = 2_000_000_000
    ros.spin_for(0.3)
    assert node.clock_jumps == 1
    # the 2000 steps due: max_catchup_steps run at once (the usual catch-up), the rest skipped
    skipped = node.clock_jump_steps + node._loop.max_catchup_steps
    assert 1900 <= skipped <= 2100, node.clock_jump_steps
    gaps = np.diff(stamps)
    assert 1.9e9 < gaps.max() < 2.1e9  # the stamps leap with the clock ...
    assert np.all(gaps > 0)  # ... forward only, once
    assert ros.spin_until(lambda: any('system clock jumped' in d.status[0].message
                                      for d in diags), 3.0)
    assert not any('stalled' in d.status[0].message for d in diags)
    values = {kv.key: kv.value for kv in diags[-1].status[0].values}
    assert int(values['clock_jump_steps']) == node.clock_jump_steps


def test_bytes_that_are_no_pose_are_rejected_and_the_node_runs_on(ros):
    """Garbage on /tool/pose (raw hot path): named in the log, counted, the loop goes on."""
    node = ros.add(TissueForceNode(context=ros.context, parameter_overrides=[
        Parameter('hot_path', value='raw')]))
    probe = ros.node('probe')
    pose_pub = probe.create_publisher(PoseStamped, '/tool/pose', qos_profile_sensor_data)
    got = []
    probe.create_subscription(WrenchStamped, '/tissue/wrench', lambda m: got.append(m),
                              qos_profile_sensor_data)
    assert ros.spin_until(lambda: pose_pub.get_subscription_count() > 0 and got, 10.0)
    for junk in (b'\x00\x01\x00\x00\x01', b'\x07\x07' + bytes(60)):
        pose_pub.publish(junk)
    assert ros.spin_until(lambda: node._rejected_inputs >= 2, 5.0)
    n = len(got)
    assert ros.spin_until(lambda: len(got) > n + 50, 5.0)  # still publishing
    good = PoseStamped()
    good.header.frame_id = 'tissue'
    pose_pub.publish(good)
    assert ros.spin_until(lambda: node._loop.poses >= 1, 5.0)


def test_on_the_wall_clock_the_hot_path_is_in_no_executor(ros):
    """Raw poses on the loop thread: their subscriptions sit on a node no executor spins.

    The executor has the control node (parameters, services, diagnostics); the pose and
    twist subscriptions are on ``tissue_force_node_hot``, which it does not have, and poses
    still reach the loop (taken by the loop thread at each tick).
    """
    node = ros.add(TissueForceNode(context=ros.context))
    hot = node._hot.node
    assert hot is not None and hot.get_name() == 'tissue_force_node_hot'
    assert node in ros.executor.get_nodes() and hot not in ros.executor.get_nodes()
    assert not node.subscriptions or all(
        s.topic_name not in ('/tool/pose', '/tool/twist') for s in node.subscriptions)
    assert {s.topic_name for s in hot.subscriptions} == {'/tool/pose', '/tool/twist'}
    probe = ros.node('probe')
    pose_pub = probe.create_publisher(PoseStamped, '/tool/pose', qos_profile_sensor_data)
    assert ros.spin_until(lambda: pose_pub.get_subscription_count() > 0, 10.0)
    for _ in range(20):
        pose_pub.publish(PoseStamped())
        ros.spin_for(0.005)
    assert ros.spin_until(lambda: node._loop.poses >= 10, 5.0), node._loop.poses


def test_a_user_effect_runs_in_the_node_as_in_the_core(ros, user_effect_case):
    """effects_modules + model PRESET+EFFECT: the node steps the user's effect, live value.

    One user effect of each kind (``user_effect_case``, test/conftest.py).

    The core's reference is the engine a replay builds (point_engine): the Stepper, and a
    wrapper's per-step update after it; the node publishes it limited to [0, max_force].
    """
    from tissue_sim_ros.core.identification.effect_api import unregister_effect
    from tissue_sim_ros.core.identification.effects import ModelSpec
    from tissue_sim_ros.core.runtime.engines import point_engine

    path, effect, name, value = user_effect_case
    spec = f'wiechert-nonlinear+{effect}'
    try:
        node = ros.add(TissueForceNode(context=ros.context, parameter_overrides=[
            Parameter('use_sim_time', value=True),
            Parameter('effects_modules', value=str(path)),
            Parameter('model', value=spec),
            Parameter(f'tissue.{name}', value=value),
            Parameter('fade_s', value=1e-3),
            Parameter('max_force_rate_n_per_s', value=1e9),
        ]))
        assert node.get_parameter(f'tissue.{name}').value == value
        assert node.config.model == spec
        n = 400
        t = np.arange(n + 1) * 1e-3
        depth = np.clip(4e-3 * np.sin(np.pi * t / 0.4), -1e-3, None) - 2e-4
        out = _drive_in_sim_time(ros, node, depth)
        model = ModelSpec.parse(spec).build().model
        params = parameter_set_named('takacs-nonlinear')
        from tissue_sim_ros.core.identification.effects import loop_parameters

        full = loop_parameters(model, params, {name: value})
        engine = point_engine(model, full, 1e-3)
        engine.reset(-1.0)
        ref = np.array([engine.step(d) for d in depth[1:]])
        np.testing.assert_allclose(out, np.clip(ref, 0.0, None), rtol=1e-9, atol=1e-12)
        plain = simulate(preset('wiechert-nonlinear'), params, t,
                         np.concatenate([[-1.0], depth[1:]])).force_N
        # the effect is felt: a 40 N s/m dashpot, a 0.05 N film or a 0.1 N friction at up to
        # 31 mm/s
        assert np.max(np.abs(ref - plain[1:])) > 0.05
    finally:
        unregister_effect(effect)


def test_a_wrapper_effect_in_the_node_model_is_refused_with_the_reason(ros):
    with pytest.raises(Exception, match='act on the force history only .wrapper effects'
                                        ' without a per-step update'):
        TissueForceNode(context=ros.context, parameter_overrides=[
            Parameter('model', value='wiechert-nonlinear+sensor_lag')])
