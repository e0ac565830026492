"""A depth-10 subscriber in a process of its own: the receiver a link test measures at.

``python link_receiver.py TOPIC OUT.npy``: prints ``ready`` once a publisher is matched,
then records, for every PoseStamped received, the wall clock minus the message's stamp
(ns); on SIGINT it writes them to OUT.npy and exits 0. Beside it, OUT.npy with the suffix
``.middleware.npy`` holds per message the middleware's source and reception timestamps,
the wall clock at the take (ns) and the writer's sequence number, which tell a sample the
middleware held (reception late after the source) from a receiver that stalled (the take
late after the reception). A receiver that shares its thread with the test's 1 kHz
publisher loses messages of its own (measured 13-116 of 10 000 while the link had relayed
all of them), so the link is measured here instead, at SCHED_FIFO priority 10 where the
system allows it.
"""

import os
import signal
import sys
import time

from geometry_msgs.msg import PoseStamped
import numpy as np
import rclpy
from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy
from rclpy.qos import QoSProfile
from rclpy.signals import SignalHandlerOptions


def _realtime_if_allowed() -> str:
    """Run at SCHED_FIFO priority 10 where allowed (root, or CAP_SYS_NICE): say which.

    A haptic master's receiver runs real-time; on a loaded 2-core machine an ordinary
    process can be off the CPU for more than 10 ms, and then its depth-10 queue, not the
    link, drops messages (measured in a fresh-clone CI run: 207 of 5 871 released).
    """
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(10))
        return 'SCHED_FIFO 10'
    except (AttributeError, PermissionError, OSError):
        return 'SCHED_OTHER'


def main() -> int:
    topic, out = sys.argv[1], sys.argv[2]
    policy = _realtime_if_allowed()
    rclpy.init(signal_handler_options=SignalHandlerOptions.NO)
    node = rclpy.create_node('link_receiver')
    got, middleware = [], []
    # taken here with the message info (the EventsExecutor fails on an info callback);
    # a callback that does nothing, since only this loop takes
    sub = node.create_subscription(PoseStamped, topic, lambda m: None, QoSProfile(depth=10))
    wait_set = _rclpy.WaitSet(1, 0, 0, 0, 0, 0, node.context.handle)
    stop = []
    signal.signal(signal.SIGINT, lambda *_: stop.append(1))
    ready, t0 = False, time.monotonic()
    while not stop:
        with sub.handle:
            wait_set.clear_entities()
            wait_set.add_subscription(sub.handle)
            wait_set.wait(10_000_000)  # 10 ms, so a SIGINT is seen
            while (taken := sub.handle.take_message(PoseStamped, False)) is not None:
                m, info = taken
                now_ns = time.time_ns()
                got.append(now_ns - (m.header.stamp.sec * 10**9 + m.header.stamp.nanosec))
                middleware.append((info['source_timestamp'], info['received_timestamp'], now_ns,
                                   info.get('publication_sequence_number') or 0))
        if not ready and sub.get_publisher_count() > 0:
            print('ready', flush=True)
            print(f'scheduling {policy}', file=sys.stderr, flush=True)
            ready = True
        if not ready and time.monotonic() - t0 > 30.0:
            print(f'no publisher on {topic} within 30 s', flush=True)
            return 3
    np.save(out, np.array(got, dtype=np.int64))
    np.save(out.replace('.npy', '.middleware.npy'),
            np.array(middleware, dtype=np.int64).reshape(-1, 4))
    node.destroy_node()
    rclpy.try_shutdown()
    return 0


if __name__ == '__main__':
    sys.exit(main())
