"""tissue_force_node's /tissue/markers: what RViz and Foxglove draw of the tissue."""

from builtin_interfaces.msg import Time
from geometry_msgs.msg import PoseStamped, WrenchStamped
import numpy as np
import pytest
from rclpy.parameter import Parameter
from rclpy.qos import qos_profile_sensor_data
from rosgraph_msgs.msg import Clock
from visualization_msgs.msg import Marker, MarkerArray

from tissue_sim_ros.nodes.tissue_force_node import TissueForceNode

NS = 1_000_000_000
SCALE_M_PER_N = 0.02


def _run(ros, markers_on=True, seconds=1.0):
    """Sim time: press 3 mm (tilted surface) for ``seconds``; the wrenches and markers."""
    normal = np.array([0.0, 0.6, 0.8])
    point = np.array([0.01, 0.0, 0.002])
    node = ros.add(TissueForceNode(context=ros.context, parameter_overrides=[
        Parameter('use_sim_time', value=True),
        Parameter('markers', value=markers_on),
        Parameter('marker_scale_m_per_n', value=SCALE_M_PER_N),
        Parameter('surface_point_m', value=point.tolist()),
        Parameter('surface_normal', value=normal.tolist()),
    ]))
    probe = ros.node('marker_probe')
    clock = probe.create_publisher(Clock, '/clock', 10)
    pose_pub = probe.create_publisher(PoseStamped, '/tool/pose', qos_profile_sensor_data)
    wrenches, arrays = {}, []
    probe.create_subscription(
        WrenchStamped, '/tissue/wrench',
        lambda m: wrenches.__setitem__(m.header.stamp.sec * NS + m.header.stamp.nanosec, m),
        qos_profile_sensor_data)
    probe.create_subscription(MarkerArray, '/tissue/markers', arrays.append, 10)
    assert ros.spin_until(lambda: pose_pub.get_subscription_count() > 0
                          and probe.count_publishers('/tissue/markers') > 0, 5.0)
    t0 = 50 * NS
    clock.publish(Clock(clock=Time(sec=50)))
    assert ros.spin_until(lambda: node._start_ns == t0, 5.0)
    ros.spin_for(0.1)  # the node sees the marker subscription (checked at 20 Hz)
    steps = round(seconds * 1000)
    for k in range(1, steps + 1):
        ns = t0 + k * 1_000_000
        depth = 3e-3 * min(1.0, k / 300)
        tool = point + np.array([0.004, 0.0, 0.0]) - depth * normal  # off the surface point
        pose = PoseStamped()
        pose.header.stamp = Time(sec=ns // NS, nanosec=ns % NS)
        pose.header.frame_id = 'tissue'
        pose.pose.position.x, pose.pose.position.y, pose.pose.position.z = tool.tolist()
        pose_pub.publish(pose)
        ros.spin_until(lambda: node._loop.poses >= k, 1.0, 0.0)
        clock.publish(Clock(clock=Time(sec=ns // NS, nanosec=ns % NS)))
        assert ros.spin_until(lambda: ns in wrenches, 2.0)
    ros.spin_for(0.2)
    return normal, point, wrenches, arrays


def test_markers_count_frame_and_arrow_equal_to_force_times_scale(ros):
    normal, point, wrenches, arrays = _run(ros)
    assert 20 <= len(arrays) <= 32  # <= 30 Hz of (sim) time over 1 s
    for a in arrays:
        assert [m.id for m in a.markers] == [0, 1, 2]
        assert {m.header.frame_id for m in a.markers} == {'tissue'}  # the wrench's frame
    in_contact = 0
    for a in arrays:
        surface, dent, arrow = a.markers
        st = arrow.header.stamp
        w = wrenches[st.sec * NS + st.nanosec]  # a wrench of the same stamp exists
        assert w.header.frame_id == arrow.header.frame_id
        f = w.wrench.force
        force = np.linalg.norm([f.x, f.y, f.z])
        tail, head = (np.array([p.x, p.y, p.z]) for p in arrow.points)
        assert np.linalg.norm(head - tail) == pytest.approx(force * SCALE_M_PER_N, rel=1e-12)
        if force > 0:
            np.testing.assert_allclose((head - tail) / np.linalg.norm(head - tail), normal,
                                       atol=1e-12)  # along the outward normal
        np.testing.assert_allclose([surface.pose.position.x, surface.pose.position.y,
                                    surface.pose.position.z], point)
        if dent.action == Marker.ADD:
            in_contact += 1
            # the cylinder spans the depth between the undeformed surface and the tool tip
            depth = np.dot(point - tail, normal)
            assert dent.scale.z == pytest.approx(depth, rel=1e-9)
    assert in_contact >= len(arrays) - 2 and arrays[-1].markers[1].scale.z == pytest.approx(
        3e-3, rel=1e-6)


def test_markers_off_by_parameter(ros):
    _, _, wrenches, arrays = _run(ros, markers_on=False, seconds=0.2)
    assert wrenches and not arrays
