"""MatchedSubscribers: a publisher's subscribers from its matched events, with no poll."""

import pytest
from rclpy.parameter import Parameter
from std_msgs.msg import Float64MultiArray

from tissue_sim_ros.nodes.common.subscribers import MatchedSubscribers
from tissue_sim_ros.nodes.delay_node import DelayNode


pytestmark = pytest.mark.parametrize('ros', ['single', 'events'], indirect=True)


def test_a_subscription_that_comes_and_goes_is_followed(ros):
    owner = ros.node('owner')
    watch = MatchedSubscribers()
    owner.create_publisher(Float64MultiArray, '/watched', 10, event_callbacks=watch.callbacks())
    ros.spin_for(0.2)
    assert not watch.subscribed and watch.count == 0
    other = ros.node('other')
    first = other.create_subscription(Float64MultiArray, '/watched', lambda m: None, 10)
    assert ros.spin_until(lambda: watch.subscribed, 5.0)
    second = other.create_subscription(Float64MultiArray, '/watched', lambda m: None, 10)
    assert ros.spin_until(lambda: watch.count == 2, 5.0), watch.count
    other.destroy_subscription(first)
    assert ros.spin_until(lambda: watch.count == 1, 5.0), watch.count
    assert watch.subscribed
    other.destroy_subscription(second)
    assert ros.spin_until(lambda: not watch.subscribed, 5.0), watch.count


def test_delay_node_keeps_no_timer_but_its_diagnostics(ros):
    """No 20 Hz poll of a subscriber count: its only timer is the 1 s diagnostics.

    With the poll, a 1 kHz link lost ~330 messages at a depth-10 subscriber in 16 of 40
    runs (:mod:`tissue_sim_ros.nodes.common.subscribers` has the measurement).
    """
    node = ros.add(DelayNode(context=ros.context, parameter_overrides=[
        Parameter('input_topic', value='/a/pose'), Parameter('output_topic', value='/b/pose'),
        Parameter('message_type', value='geometry_msgs/msg/PoseStamped')]))
    assert [t.timer_period_ns for t in node.timers] == [10**9]
    probe = ros.node('events_probe')
    assert not node._events_watch.subscribed
    probe.create_subscription(Float64MultiArray, '/delay_node/events', lambda m: None, 10)
    assert ros.spin_until(lambda: node._events_watch.subscribed, 5.0)
