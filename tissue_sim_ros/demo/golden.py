"""Golden bags: the real tissue_force_node (and delay_node) on scripted palpation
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

import time
from dataclasses import replace
from pathlib import Path

import numpy as np

from tissue_sim_ros.core.mechanics import trajectories as P
from tissue_sim_ros.core.io.bag_write import BagWriter

NS = 1_000_000_000
STEP_NS = 1_000_000


def scenarios() -> dict[str, tuple[P.Protocol, dict | None]]:
    """name -> (depth protocol, delay_node parameters or None)."""
    recontact = P.palpation(depth_m=3.5e-3, rate_m_per_s=8e-3, hold_s=0.3, retract_rate_m_per_s=60e-3,
                            pause_s=0.15, start_above_m=0.3e-3)
    return {
        "ramp": (P.Protocol("ramp", 0.8, np.array([0.0, 0.05, 0.8]), np.array([-2e-4, -2e-4, 4.5e-3])), None),
        "step_hold": (P.Protocol("step-hold", 1.2, np.array([0.0, 0.05, 0.1, 1.2]),
                                 np.array([-2e-4, -2e-4, 3.5e-3, 3.5e-3])), None),
        "sine": (P.sine(2.5e-3, 1.0e-3, 2.0, 1.2, ramp_in_s=0.2), None),
        "recontact": (recontact, None),
        "recontact_latency": (recontact, {"delay_s": 0.0203, "loss_probability": 0.05, "seed": 11}),
    }


def _stamp(ns: int):
    from builtin_interfaces.msg import Time

    return Time(sec=ns // NS, nanosec=ns % NS)


def record_scenario(out_dir: Path, name: str, protocol: P.Protocol, link: dict | None) -> Path:
    """Run one scenario in-process and write its bag to ``out_dir / name``."""
    import rclpy
    from geometry_msgs.msg import PoseStamped
    from rclpy.context import Context
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.parameter import Parameter
    from rclpy.qos import QoSProfile, qos_profile_sensor_data
    from rosgraph_msgs.msg import Clock

    from tissue_sim_ros.nodes.delay_node import DelayNode
    from tissue_sim_ros.nodes.tissue_force_node import TissueForceNode
    from tissue_sim_ros.nodes.common.spin import spin_until
    from tissue_sim_ros.nodes.recorder import Recorder

    ctx = Context()
    rclpy.init(context=ctx)
    ex = SingleThreadedExecutor(context=ctx)
    sim = [Parameter("use_sim_time", value=True)]
    nodes = []
    try:
        # defaults, except a 20 ms fade-in so the start-up fade is over before the tool touches
        force = TissueForceNode(context=ctx, parameter_overrides=sim + [Parameter("fade_s", value=0.02)])
        nodes.append(force)
        pose_topic = "/tool/pose"
        delay = None
        if link is not None:
            pose_topic = "/master/pose"
            delay = DelayNode(context=ctx, parameter_overrides=sim + [
                Parameter("input_topic", value="/master/pose"), Parameter("output_topic", value="/tool/pose"),
                Parameter("message_type", value="geometry_msgs/msg/PoseStamped")]
                + [Parameter(k, value=v) for k, v in link.items()])
            nodes.append(delay)
        driver = rclpy.create_node("golden_driver", context=ctx)
        nodes.append(driver)
        clock = driver.create_publisher(Clock, "/clock", 10)
        qos = qos_profile_sensor_data if link is None else QoSProfile(depth=100)
        pose_pub = driver.create_publisher(PoseStamped, pose_topic, qos)
        writer = BagWriter(out_dir / name, compression="zstd", chunk_size=1024 * 1024)  # small files: one chunk
        topics = ["/tool/pose", "/tissue/wrench"] + (["/master/pose"] if link else [])  # <= 200 kB a bag
        rec = Recorder(writer, topics, context=ctx, parameter_overrides=sim)
        nodes.append(rec)
        for n in nodes:
            ex.add_node(n)

        def wait(cond):
            spin_until(ex, cond, 5.0, what=f"the graph of golden scenario {name}")

        wait(lambda: all(t in rec._subscribed for t in ("/tool/pose", "/tissue/wrench"))
                   and pose_pub.get_subscription_count() > 0)
        t0 = 1000 * NS
        clock.publish(Clock(clock=_stamp(t0)))
        wait(lambda: force._start_ns == t0)
        n_steps = int(round(protocol.duration_s * 1000))
        pose = PoseStamped()
        pose.header.frame_id = "tissue"
        pose.pose.orientation.w = 1.0
        for k in range(1, n_steps + 1):
            tk = t0 + k * STEP_NS
            pose.header.stamp = _stamp(tk)
            pose.pose.position.z = -float(protocol.depth(k * 1e-3))
            if link is None:
                want_node, want_rec = force._loop.poses + 1, rec.counts["/tool/pose"] + 1
                pose_pub.publish(pose)
            else:
                got = delay._process.received
                pose_pub.publish(pose)
                wait(lambda: delay._process.received > got)
                half = tk - STEP_NS // 2
                due = delay._queue.count_due(half * 1e-9)
                want_node, want_rec = force._loop.poses + due, rec.counts["/tool/pose"] + due
                clock.publish(Clock(clock=_stamp(half)))  # releases what is due before step k
            wait(lambda: force._loop.poses >= want_node and rec.counts["/tool/pose"] >= want_rec)
            wrenches = rec.counts["/tissue/wrench"]
            clock.publish(Clock(clock=_stamp(tk)))
            wait(lambda: rec.counts["/tissue/wrench"] > wrenches)
        cfg = replace(force.config, start_ns=force._start_ns)
        writer.custom_data = cfg.custom_data() | {"tissue_sim_ros.scenario": name,
                                                  "tissue_sim_ros.link": repr(link)}
        writer.close()
        return out_dir / name
    finally:
        ex.shutdown()
        for n in nodes:
            n.destroy_node()
        rclpy.try_shutdown(context=ctx)


def generate(out_dir: str | Path, only: list[str] | None = None, quiet: bool = False) -> list[Path]:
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
        size = sum(f.stat().st_size for f in path.glob("*.mcap"))
        if not quiet:
            print(f"  {name:<18} {size / 1024:6.1f} kB in {time.perf_counter() - t:4.1f} s -> {path}", flush=True)
        paths.append(path)
    return paths
