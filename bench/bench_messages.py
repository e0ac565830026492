"""Cost of the hot-path message operations in rclpy (reported, never asserted).

Run with the venv active:

    .venv/bin/python bench/bench_messages.py [--n 20000]

* publish of one WrenchStamped, the message object reused and its stamp written in place
  (what tissue_force_node does per step), with no subscriber and with one subscriber in
  another process;
* the same with a new message and ``Time.to_msg()`` per publish (what it avoids);
* take + callback of one PoseStamped through a SingleThreadedExecutor and an
  EventsExecutor (the subscription side of the node), per message.

Medians over 5 batches, microseconds.
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import time

os.environ.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
os.environ.setdefault('ROS_DOMAIN_ID', str(100 + os.getpid() % 100))

from geometry_msgs.msg import PoseStamped, WrenchStamped  # noqa: E402
import numpy as np  # noqa: E402
import rclpy  # noqa: E402
from rclpy.executors import SingleThreadedExecutor  # noqa: E402
from rclpy.qos import qos_profile_sensor_data  # noqa: E402

from tissue_sim_ros.nodes.common.realtime import events_executor_class  # noqa: E402
from tissue_sim_ros.nodes.common.stamps import ns_to_stamp  # noqa: E402

SUBSCRIBER = (
    'import rclpy, sys\n'
    'from geometry_msgs.msg import WrenchStamped\n'
    'from rclpy.qos import qos_profile_sensor_data\n'
    'rclpy.init()\n'
    "n = rclpy.create_node('bench_msg_sub')\n"
    "n.create_subscription(WrenchStamped, '/bench/wrench', lambda m: None,\n"
    '                      qos_profile_sensor_data)\n'
    'try:\n'
    '    rclpy.spin(n)\n'
    'except Exception:\n'
    '    pass\n'
)


def _median_us(fn, n: int, batches: int = 5) -> float:
    per = []
    for _ in range(batches):
        t = time.perf_counter()
        fn(n)
        per.append((time.perf_counter() - t) / n * 1e6)
    return float(np.median(per))


def bench_publish(node, n: int) -> dict:
    pub = node.create_publisher(WrenchStamped, '/bench/wrench', qos_profile_sensor_data)
    msg = WrenchStamped()
    clock = node.get_clock()

    def reused(k):
        for i in range(k):
            ns_to_stamp(time.time_ns(), msg.header.stamp)
            msg.wrench.force.z = i * 1e-3
            pub.publish(msg)

    def fresh(k):
        for i in range(k):
            m = WrenchStamped()
            m.header.stamp = clock.now().to_msg()
            m.wrench.force.z = i * 1e-3
            pub.publish(m)

    out = {'publish_reused_no_subscriber_us': _median_us(reused, n),
           'publish_new_to_msg_no_subscriber_us': _median_us(fresh, n)}
    sub = subprocess.Popen([sys.executable, '-c', SUBSCRIBER])
    try:
        end = time.monotonic() + 20.0
        while pub.get_subscription_count() == 0 and time.monotonic() < end:
            time.sleep(0.05)
        out['publish_reused_one_subscriber_us'] = _median_us(reused, n)
        out['publish_new_to_msg_one_subscriber_us'] = _median_us(fresh, n)
    finally:
        sub.terminate()
        sub.wait(timeout=10)
    node.destroy_publisher(pub)
    return out


def bench_take(n: int, executor_class, name: str) -> float:
    """Per-message cost (us) of spinning through n queued-up PoseStamped deliveries."""
    node = rclpy.create_node(f'bench_take_{name}')
    received = []
    qos = rclpy.qos.QoSProfile(depth=n)
    node.create_subscription(PoseStamped, '/bench/pose', lambda m: received.append(1), qos)
    pub = node.create_publisher(PoseStamped, '/bench/pose', qos)
    ex = executor_class()
    ex.add_node(node)
    msg = PoseStamped()
    per = []
    try:
        for _ in range(5):
            received.clear()
            for _ in range(n):
                pub.publish(msg)
            t = time.perf_counter()
            while len(received) < n and time.perf_counter() - t < 30.0:
                ex.spin_once(timeout_sec=0.01)
            per.append((time.perf_counter() - t) / max(len(received), 1) * 1e6)
    finally:
        ex.shutdown()
        node.destroy_node()
    return float(np.median(per))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument('--n', type=int, default=20000)
    args = ap.parse_args()
    rclpy.init()
    try:
        node = rclpy.create_node('bench_messages')
        res = bench_publish(node, args.n)
        node.destroy_node()
        take_n = min(args.n, 2000)
        res['take_single_threaded_us'] = bench_take(take_n, SingleThreadedExecutor, 'single')
        events = events_executor_class()
        if events is not None:
            res['take_events_executor_us'] = bench_take(take_n, events, 'events')
    finally:
        rclpy.try_shutdown()
    for key, value in res.items():
        print(f'{key:<40} {value:8.2f} us')


if __name__ == '__main__':
    main()
