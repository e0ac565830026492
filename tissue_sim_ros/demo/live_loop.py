"""The demo's live part: the nodes as real processes, recorded to a bag.

The demo's live part: tissue_force_node and two delay_node links as real processes, a
scripted palpation at 1 kHz through the forward link, everything recorded into a rosbag2
MCAP bag, then link and timing statistics read back from the bag.
"""

from __future__ import annotations

from pathlib import Path
import shutil
import signal
import subprocess
import sys
import time

import numpy as np

from tissue_sim_ros.core.io.bag_read import BagReader
from tissue_sim_ros.core.io.bag_write import BagWriter
from tissue_sim_ros.core.mechanics import trajectories as P


# What the node saw and did (its per-step record: exact replay; its markers: Foxglove), and
# what each link did (the master-side streams are left out: at 1 kHz each they would load
# the recorder and delay its log times).
LINK_TOPICS = ('/tool/pose', '/tissue/wrench', '/tissue/steps', '/tissue/loop_events',
               '/tissue/markers', '/forward_link/events', '/return_link/events')


def _exe(name: str, module: str) -> list[str]:
    path = shutil.which(name)
    return [path] if path else [sys.executable, '-m', module]


def _start(cmd: list[str]) -> subprocess.Popen:
    return subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)


def _stop(procs: list[subprocess.Popen]) -> None:
    for p in procs:
        if p.poll() is None:
            p.send_signal(signal.SIGINT)
    for p in procs:
        try:
            p.communicate(timeout=10)
        except subprocess.TimeoutExpired:
            p.kill()
            p.communicate()


#: The demo's two links: name, input, output, message type, seed.
LINKS = {
    'forward': ('forward_link', '/master/pose', '/tool/pose', 'geometry_msgs/msg/PoseStamped',
                1),
    'return': ('return_link', '/tissue/wrench', '/master/wrench',
               'geometry_msgs/msg/WrenchStamped', 2),
}


def link_ros_args(direction: str, preset: str) -> list[str]:
    """Return the ROS arguments of the demo's ``forward`` or ``return`` delay_node link."""
    name, inp, out, msg_type, seed = LINKS[direction]
    params = {'input_topic': inp, 'output_topic': out, 'message_type': msg_type,
              'preset': preset, 'seed': seed}
    return ['--ros-args', '-r', f'__node:={name}'] + [
        a for k, v in params.items() for a in ('-p', f'{k}:={v}')]


def run_live(bag_dir: Path, say, preset: str = 'intercontinental') -> dict:
    """Run the loop, record ``bag_dir``; return timing and link statistics."""
    from geometry_msgs.msg import PoseStamped
    import rclpy
    from rclpy.context import Context
    from rclpy.qos import QoSProfile

    from tissue_sim_ros.nodes.common.realtime import make_executor
    from tissue_sim_ros.nodes.recorder import fetch_node_config, Recorder

    procs = [
        _start(_exe('tissue_force_node', 'tissue_sim_ros.nodes.tissue_force_node')),
        _start(
            _exe('delay_node', 'tissue_sim_ros.nodes.delay_node')
            + link_ros_args('forward', preset)
        ),
        _start(
            _exe('delay_node', 'tissue_sim_ros.nodes.delay_node')
            + link_ros_args('return', preset)
        ),
    ]
    ctx = Context()
    rclpy.init(context=ctx)
    # the EventsExecutor where rclpy has it, as tissue-sim record: the recorder takes ~3 kHz
    # beside the three 1 kHz node processes, and a SingleThreadedExecutor rebuilds its wait
    # set on every spin of the driver's loop
    ex = make_executor('auto', context=ctx)
    writer = BagWriter(bag_dir)
    rec = driver = None
    try:
        rec = Recorder(writer, LINK_TOPICS, context=ctx)
        driver = rclpy.create_node('palpation_driver', context=ctx)
        ex.add_node(rec)
        ex.add_node(driver)
        pub = driver.create_publisher(PoseStamped, '/master/pose', QoSProfile(depth=100))
        say(
            '  starting tissue_force_node and the forward/return delay links '
            f'({preset} preset) as processes, waiting for discovery ...'
        )
        end = time.monotonic() + 60.0
        while time.monotonic() < end and not (
            pub.get_subscription_count() >= 1
            and {'/tool/pose', '/tissue/wrench'} <= rec._subscribed
        ):
            ex.spin_once(timeout_sec=0.01)
            if any(p.poll() is not None for p in procs):
                raise RuntimeError(
                    'a node exited: '
                    + ''.join(p.stdout.read() for p in procs if p.poll() is not None)
                )
        if time.monotonic() >= end:
            raise RuntimeError('nodes did not come up within 60 s')
        cfg = None
        while cfg is None and time.monotonic() < end:
            cfg = fetch_node_config(driver, ex, timeout_s=2.0)
        if cfg is None:
            raise RuntimeError("tissue_force_node's parameters could not be read")
        writer.custom_data.update(cfg.custom_data())
        proto = P.palpation()
        say(
            '  palpation (approach, ramp to 4 mm, hold, fast retract, re-contact) for'
            f' {proto.duration_s:.1f} s at 1 kHz through the forward link ...'
        )
        pose = PoseStamped()
        pose.header.frame_id = 'tissue'
        pose.pose.orientation.w = 1.0
        t0 = time.monotonic()
        k = 0
        settle = 0.6  # let the delayed messages arrive
        while True:
            now = time.monotonic() - t0
            if now > proto.duration_s + settle:
                break
            if now >= k * 1e-3 and now <= proto.duration_s:
                pose.pose.position.z = -float(proto.depth(min(now, proto.duration_s)))
                ns = time.time_ns()
                pose.header.stamp.sec, pose.header.stamp.nanosec = divmod(ns, 1_000_000_000)
                pub.publish(pose)
                k = int(now * 1e3) + 1
            ex.spin_once(timeout_sec=0.0002)
        sent = k
    finally:
        _stop(procs)
        writer.close()
        ex.shutdown()
        # destroyed here, not by the garbage collector: a demo step forked later inherits
        # any node left to it, and its collection there joined the middleware's listener
        # thread, which a forked child does not have (the phantom's diagnosis hung so)
        for node in (rec, driver):
            if node is not None:
                node.destroy_node()
        rclpy.try_shutdown(context=ctx)
    return link_statistics(bag_dir, sent)


def _step_counts(bag_dir: Path) -> dict:
    """Model steps, resynchronised (skipped) and unpublished steps, from the step record."""
    from tissue_sim_ros.core.io.replay import read_step_record
    from tissue_sim_ros.core.runtime.step_record import PUBLISHED

    rows = read_step_record(bag_dir).rows
    steps = np.unique(rows[:, 0].astype(np.int64))
    flags = rows[:, 7].astype(np.int64)
    return {
        'model_steps': int(steps.size),
        'resynced_steps': int(np.sum(np.diff(steps) - 1)) if steps.size > 1 else 0,
        'unpublished_steps': int(np.sum((flags & PUBLISHED) == 0)),
    }


def link_statistics(bag_dir: Path, sent: int) -> dict:
    """Achieved rate and period jitter of the wrench stream, and the delays each link applied."""
    r = BagReader(bag_dir)
    wrench_t, stamps, fwd, ret = [], [], [], []
    for m in r.messages(
        [
            t
            for t in ('/tissue/wrench', '/forward_link/events', '/return_link/events')
            if t in r.topics
        ]
    ):
        if m.topic == '/tissue/wrench':
            wrench_t.append(m.log_time_ns)
            stamps.append(m.message.header.stamp.sec * 10**9 + m.message.header.stamp.nanosec)
        elif m.topic == '/forward_link/events':
            fwd.append(list(m.message.data))
        else:
            ret.append(list(m.message.data))
    wt = np.array(wrench_t, dtype=np.int64)
    gaps_ms = np.diff(wt) / 1e6
    st = np.array(stamps, dtype=np.int64)
    steps = _step_counts(bag_dir) if '/tissue/steps' in r.topics else {}

    def link(ev):
        a = np.array(ev) if ev else np.zeros((0, 6))
        kept = a[a[:, 3] == 0] if a.size else a
        return {
            'messages': int(a.shape[0]),
            'dropped': int(a[:, 3].sum()) if a.size else 0,
            'delay_ms_mean': float(np.mean(kept[:, 2]) * 1e3) if kept.size else float('nan'),
            'delay_ms_sd': float(np.std(kept[:, 2]) * 1e3) if kept.size else float('nan'),
            'delay_ms_p99': (
                float(np.percentile(kept[:, 2], 99) * 1e3) if kept.size else float('nan')
            ),
        }

    return {
        'poses_sent': sent,
        'wrenches': int(wt.size),
        'rate_hz': float((st.size - 1) / ((st[-1] - st[0]) * 1e-9)) if st.size > 1 else 0.0,
        'arrival_rate_hz': (
            float((wt.size - 1) / ((wt[-1] - wt[0]) * 1e-9)) if wt.size > 1 else 0.0
        ),
        'period_ms_p50': float(np.percentile(gaps_ms, 50)) if gaps_ms.size else float('nan'),
        'period_ms_p99': float(np.percentile(gaps_ms, 99)) if gaps_ms.size else float('nan'),
        'period_ms_sd': float(np.std(gaps_ms)) if gaps_ms.size else float('nan'),
        'gaps_ms': gaps_ms,
        **steps,
        'forward': link(fwd),
        'return': link(ret),
    }
