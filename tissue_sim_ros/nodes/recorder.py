"""Record a live ROS 2 graph into a rosbag2 MCAP bag (``tissue-sim record``).

Subscribes to the tool, wrench and link topics as serialized bytes, stores them
unchanged with the core's BagWriter (log time = the node clock, so sim time works), and
puts tissue_force_node's configuration into the bag's custom_data so ``tissue-sim replay``
can rebuild it. By default it also records the node's per-step record and loop events
(``/tissue/steps``, ``/tissue/loop_events``: replay is then exact) and its markers.
Chunks are flushed every ``flush_period_s``: a recorder killed with SIGKILL leaves a file
readable up to its last flushed chunk.
"""

from __future__ import annotations

import json
import time

from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, ReliabilityPolicy

from tissue_sim_ros.core.io.bag_write import BagWriter, qos_yaml
from tissue_sim_ros.core.io.node_config import NodeConfig
from tissue_sim_ros.core.io.replay import STEPS_TOPIC
from tissue_sim_ros.core.runtime import step_record
from tissue_sim_ros.nodes.common.graph import adapted_qos, message_class
from tissue_sim_ros.nodes.common.spin import spin_until


DEFAULT_TOPICS = (
    '/tool/pose',
    '/tool/twist',
    '/tissue/wrench',
    '/tissue/steps',
    '/tissue/loop_events',
    '/tissue/markers',
    '/master/pose',
    '/master/wrench',
    '/forward_link/events',
    '/return_link/events',
    '/delay_node/events',
)


#: custom_data key of the step record's layout and version (core.runtime.step_record)
STEP_RECORD_KEY = 'tissue_sim_ros/step_record'


class Recorder(Node):
    """Writes every message of ``topics`` (types discovered from the graph) to ``writer``."""

    def __init__(
        self, writer: BagWriter, topics=DEFAULT_TOPICS, flush_period_s: float = 0.25, **kwargs
    ) -> None:
        super().__init__('tissue_recorder', **kwargs)
        self._writer = writer
        self._wanted = list(topics)
        self._subscribed: set[str] = set()
        self._flush_period_s = flush_period_s
        self._last_flush = time.monotonic()
        self.counts: dict[str, int] = {}
        self.create_timer(0.05, self._discover, clock=self._wall_clock())
        self._discover()

    def _wall_clock(self):
        from rclpy.clock import Clock, ClockType

        return Clock(clock_type=ClockType.STEADY_TIME)

    def _discover(self) -> None:
        graph = dict(self.get_topic_names_and_types())
        for topic in self._wanted:
            if topic in self._subscribed or topic not in graph or not graph[topic]:
                continue
            type_name = graph[topic][0]
            q, infos = adapted_qos(self, topic, depth=1000)
            # rosbag2's codes in offered_qos_profiles: 1 reliable / transient local, 2 the other
            reliability = 1 if q.reliability == ReliabilityPolicy.RELIABLE else 2
            durability = 1 if q.durability == DurabilityPolicy.TRANSIENT_LOCAL else 2
            type_hash = str(getattr(infos[0], 'topic_type_hash', '') or '') if infos else ''
            if not type_hash.startswith('RIHS'):
                type_hash = ''
            self._writer.add_topic(topic, type_name, qos_yaml(reliability, durability), type_hash)
            self.create_subscription(
                message_class(type_name),
                topic,
                lambda data, t=topic: self._on_message(t, data),
                q,
                raw=True,
            )
            self._subscribed.add(topic)
            self.counts[topic] = 0
            if topic == STEPS_TOPIC:  # say in the bag which layout the record has
                self._writer.custom_data[STEP_RECORD_KEY] = json.dumps(
                    step_record.describe_record())
        self._maybe_flush()

    def _on_message(self, topic: str, data: bytes) -> None:
        self._writer.write(topic, self.get_clock().now().nanoseconds, data)
        self.counts[topic] += 1
        self._maybe_flush()

    def _maybe_flush(self) -> None:
        if time.monotonic() - self._last_flush >= self._flush_period_s:
            self._writer.flush()
            self._last_flush = time.monotonic()


def fetch_node_config(
    node: Node, executor, target: str = '/tissue_force_node', timeout_s: float = 3.0
):
    """tissue_force_node's configuration via its parameter services, or None if it is not up."""
    from rclpy.parameter import parameter_value_to_python
    from rclpy.parameter_client import AsyncParameterClient

    client = AsyncParameterClient(node, target)
    if not client.wait_for_services(timeout_sec=timeout_s):
        return None

    def call(future):
        return (
            future.result() if spin_until(executor, future.done, timeout_s, step_s=0.01) else None
        )

    listed = call(client.list_parameters(prefixes=['tissue'], depth=0))
    tissue = [n for n in (listed.result.names if listed else []) if n.startswith('tissue.')]
    if not tissue:  # an unanswered listing: no partial configuration without the model's values
        return None
    names = NodeConfig.ros_parameter_names() + tissue
    got = call(client.get_parameters(names))
    if got is None:
        return None
    values = {n: parameter_value_to_python(v) for n, v in zip(names, got.values)}
    if values.get('effects_modules'):
        # the node's user effects declare the units and bounds of their parameters
        from tissue_sim_ros.core.identification.effect_api import load_effects_modules

        load_effects_modules(values['effects_modules'])
    return NodeConfig.from_ros_parameters(values)
