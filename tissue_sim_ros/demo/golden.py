"""Golden bags: the real nodes on scripted trajectories, recorded in sim time.

Golden bags: the real tissue_force_node (and delay_node) on scripted palpation
trajectories, recorded in sim time so that every run is reproducible.

Regenerate after an intended change of physics with::

    tissue-sim golden --out test/data/golden

Protocol per model step k (t_k = k ms of sim time): the driver publishes the tool pose
stamped t_k (directly, or through a delay_node on /master/pose), advances /clock to
t_k - 0.5 ms so delayed poses due by then are released and received, then to t_k, when
the node runs step k and publishes the wrench. The recorder logs with the sim clock, so a
pose is always logged before the step that used it.
"""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path
import time

import numpy as np

from tissue_sim_ros.core.io.bag_write import BagWriter
from tissue_sim_ros.core.mechanics import trajectories as P


NS = 1_000_000_000
STEP_NS = 1_000_000


def scenarios() -> dict[str, tuple[P.Protocol, dict | None]]:
    """Name -> (depth protocol, delay_node parameters or None)."""
    recontact = P.palpation(
        depth_m=3.5e-3,
        rate_m_per_s=8e-3,
        hold_s=0.3,
        retract_rate_m_per_s=60e-3,
        pause_s=0.15,
        start_above_m=0.3e-3,
    )
    return {
        'ramp': (
            P.Protocol('ramp', 0.8, np.array([0.0, 0.05, 0.8]), np.array([-2e-4, -2e-4, 4.5e-3])),
            None,
        ),
        'step_hold': (
            P.Protocol(
                'step-hold',
                1.2,
                np.array([0.0, 0.05, 0.1, 1.2]),
                np.array([-2e-4, -2e-4, 3.5e-3, 3.5e-3]),
            ),
            None,
        ),
        'sine': (P.sine(2.5e-3, 1.0e-3, 2.0, 1.2, ramp_in_s=0.2), None),
        'recontact': (recontact, None),
        'recontact_latency': (
            recontact,
            {'delay_s': 0.0203, 'loss_probability': 0.05, 'seed': 11},
        ),
    }


def _stamp(ns: int):
    from builtin_interfaces.msg import Time

    return Time(sec=ns // NS, nanosec=ns % NS)


class _Graph:
    """The in-process sim-time graph of one scenario: node, optional link, driver, recorder."""

    def __init__(self, ctx, out_dir: Path, name: str, link: dict | None) -> None:
        from geometry_msgs.msg import PoseStamped
        import rclpy
        from rclpy.parameter import Parameter
        from rclpy.qos import qos_profile_sensor_data, QoSProfile
        from rosgraph_msgs.msg import Clock

        from tissue_sim_ros.nodes.common.realtime import make_executor
        from tissue_sim_ros.nodes.delay_node import DelayNode
        from tissue_sim_ros.nodes.recorder import Recorder
        from tissue_sim_ros.nodes.tissue_force_node import TissueForceNode

        self.name, self.link = name, link
        # the EventsExecutor where rclpy has it: each step waits on the graph three times,
        # and a SingleThreadedExecutor rebuilds its wait set of every entity of the four
        # nodes on each spin (the five bags: 20.6 s instead of 6.3 s, 2026-12-25, Stepper.step
        # 0.88 us; the same messages at the same log times)
        self.executor = make_executor('auto', context=ctx)
        sim = [Parameter('use_sim_time', value=True)]
        self.nodes = []
        # defaults, except a 20 ms fade-in so the start-up fade is over before the tool touches
        self.force = self._add(
            TissueForceNode(
                context=ctx, parameter_overrides=sim + [Parameter('fade_s', value=0.02)]
            )
        )
        self.delay = None
        if link is not None:
            self.delay = self._add(
                DelayNode(
                    context=ctx,
                    parameter_overrides=sim
                    + [
                        Parameter('input_topic', value='/master/pose'),
                        Parameter('output_topic', value='/tool/pose'),
                        Parameter('message_type', value='geometry_msgs/msg/PoseStamped'),
                    ]
                    + [Parameter(k, value=v) for k, v in link.items()],
                )
            )
        driver = self._add(rclpy.create_node('golden_driver', context=ctx))
        self.clock_pub, self.Clock = driver.create_publisher(Clock, '/clock', 10), Clock
        qos = qos_profile_sensor_data if link is None else QoSProfile(depth=100)
        self.pose_pub = driver.create_publisher(
            PoseStamped, '/tool/pose' if link is None else '/master/pose', qos
        )
        self.writer = BagWriter(
            out_dir / name, compression='zstd', chunk_size=1024 * 1024
        )  # one chunk
        topics = ['/tool/pose', '/tissue/wrench'] + (
            ['/master/pose'] if link else []
        )  # <= 200 kB a bag
        self.recorder = self._add(
            Recorder(self.writer, topics, context=ctx, parameter_overrides=sim)
        )
        self.pose = PoseStamped()
        self.pose.header.frame_id = 'tissue'
        self.pose.pose.orientation.w = 1.0

    def _add(self, node):
        self.nodes.append(node)
        self.executor.add_node(node)
        return node

    def wait(self, condition) -> None:
        from tissue_sim_ros.nodes.common.spin import spin_until

        spin_until(self.executor, condition, 5.0, what=f'the graph of golden scenario {self.name}')

    def set_clock(self, ns: int) -> None:
        self.clock_pub.publish(self.Clock(clock=_stamp(ns)))

    def step(self, tk: int, depth_m: float) -> None:
        """Publish the pose of step k (stamp tk), let it reach the node, tick the node at tk."""
        force, rec = self.force, self.recorder
        self.pose.header.stamp = _stamp(tk)
        self.pose.pose.position.z = -depth_m
        if self.delay is None:
            want_node, want_rec = force._loop.poses + 1, rec.counts['/tool/pose'] + 1
            self.pose_pub.publish(self.pose)
        else:
            got = self.delay._process.received
            self.pose_pub.publish(self.pose)
            self.wait(lambda: self.delay._process.received > got)
            half = tk - STEP_NS // 2
            due = self.delay._queue.count_due(half * 1e-9)
            want_node, want_rec = force._loop.poses + due, rec.counts['/tool/pose'] + due
            self.set_clock(half)  # releases what is due before step k
        self.wait(lambda: force._loop.poses >= want_node and rec.counts['/tool/pose'] >= want_rec)
        wrenches = rec.counts['/tissue/wrench']
        self.set_clock(tk)
        self.wait(lambda: rec.counts['/tissue/wrench'] > wrenches)

    def close(self) -> None:
        self.executor.shutdown()
        for n in self.nodes:
            n.destroy_node()


def record_scenario(out_dir: Path, name: str, protocol: P.Protocol, link: dict | None) -> Path:
    """Run one scenario in-process in sim time and write its bag to ``out_dir / name``."""
    import rclpy
    from rclpy.context import Context

    ctx = Context()
    rclpy.init(context=ctx)
    graph = None
    try:
        graph = _Graph(ctx, out_dir, name, link)
        graph.wait(
            lambda: (
                all(t in graph.recorder._subscribed for t in ('/tool/pose', '/tissue/wrench'))
                and graph.pose_pub.get_subscription_count() > 0
            )
        )
        t0 = 1000 * NS
        graph.set_clock(t0)
        graph.wait(lambda: graph.force._start_ns == t0)
        for k in range(1, int(round(protocol.duration_s * 1000)) + 1):
            graph.step(t0 + k * STEP_NS, float(protocol.depth(k * 1e-3)))
        cfg = replace(graph.force.config, start_ns=graph.force._start_ns)
        graph.writer.custom_data = cfg.custom_data() | {
            'tissue_sim_ros.scenario': name,
            'tissue_sim_ros.link': repr(link),
        }
        graph.writer.close()
        return out_dir / name
    finally:
        if graph is not None:
            graph.close()
        rclpy.try_shutdown(context=ctx)


def generate(
    out_dir: str | Path, only: list[str] | None = None, quiet: bool = False
) -> list[Path]:
    """Record every scenario (or ``only`` these) into ``out_dir``; existing bags are replaced."""
    import shutil

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    paths = []
    for name, (proto, link) in scenarios().items():
        if only and name not in only:
            continue
        if (out / name).exists():
            shutil.rmtree(out / name)
        t = time.perf_counter()
        path = record_scenario(out, name, proto, link)
        size = sum(f.stat().st_size for f in path.glob('*.mcap'))
        if not quiet:
            print(
                f'  {name:<18} {size / 1024:6.1f} kB in {time.perf_counter() - t:4.1f} s ->'
                f' {path}',
                flush=True,
            )
        paths.append(path)
    return paths
