"""Record a live ROS 2 graph into a rosbag2 MCAP bag (``tissue-sim record``).

Subscribes to the tool, wrench and link topics as serialized bytes, stores them
unchanged with the core's BagWriter (log time = the node clock, so sim time works), and
puts tissue_force_node's configuration into the bag's custom_data so ``tissue-sim replay``
can rebuild it. Chunks are flushed every ``flush_period_s``: a recorder killed with
SIGKILL leaves a file readable up to its last flushed chunk.
"""

from __future__ import annotations

import time

from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy

from .core.bag_write import BagWriter, _qos_yaml
from .core.replay import NodeConfig
from .nodes.delay_node import message_class

DEFAULT_TOPICS = ("/tool/pose", "/tool/twist", "/tissue/wrench", "/master/pose", "/master/wrench",
                  "/forward_link/events", "/return_link/events", "/delay_node/events")


class Recorder(Node):
    """Writes every message of ``topics`` (types discovered from the graph) to ``writer``."""

    def __init__(self, writer: BagWriter, topics=DEFAULT_TOPICS, flush_period_s: float = 0.25, **kwargs) -> None:
        super().__init__("tissue_recorder", **kwargs)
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
            infos = self.get_publishers_info_by_topic(topic)
            q = QoSProfile(depth=1000)
            reliability, durability, type_hash = 2, 2, ""
            if infos:
                src = infos[0].qos_profile
                q.reliability, q.durability = src.reliability, src.durability
                reliability = 1 if src.reliability == ReliabilityPolicy.RELIABLE else 2
                durability = 1 if src.durability == DurabilityPolicy.TRANSIENT_LOCAL else 2
                type_hash = str(getattr(infos[0], "topic_type_hash", "") or "")
                if not type_hash.startswith("RIHS"):
                    type_hash = ""
            else:
                q.reliability = ReliabilityPolicy.BEST_EFFORT
            self._writer.add_topic(topic, type_name, _qos_yaml(reliability, durability), type_hash)
            self.create_subscription(message_class(type_name), topic, lambda data, t=topic: self._on_message(t, data),
                                     q, raw=True)
            self._subscribed.add(topic)
            self.counts[topic] = 0
        self._maybe_flush()

    def _on_message(self, topic: str, data: bytes) -> None:
        self._writer.write(topic, self.get_clock().now().nanoseconds, data)
        self.counts[topic] += 1
        self._maybe_flush()

    def _maybe_flush(self) -> None:
        if time.monotonic() - self._last_flush >= self._flush_period_s:
            self._writer.flush()
            self._last_flush = time.monotonic()


def fetch_node_config(node: Node, executor, target: str = "/tissue_force_node", timeout_s: float = 3.0):
    """tissue_force_node's configuration via its parameter services, or None if it is not up."""
    from rclpy.parameter import parameter_value_to_python
    from rclpy.parameter_client import AsyncParameterClient

    from .core.models import template_parameter
    from .core.params import parameter_set

    client = AsyncParameterClient(node, target)
    if not client.wait_for_services(timeout_sec=timeout_s):
        return None

    def call(future):
        end = time.monotonic() + timeout_s
        while not future.done() and time.monotonic() < end:
            executor.spin_once(timeout_sec=0.01)
        return future.result() if future.done() else None

    listed = call(client.list_parameters(prefixes=["tissue"], depth=0))
    names = ["model", "params", "rate_hz", "surface_point_m", "surface_normal", "max_force_n",
             "extrapolate_max_s", "twist_fresh_s", "input_timeout_s", "fade_s", "max_force_rate_n_per_s"]
    tissue = [n for n in (listed.result.names if listed else []) if n.startswith("tissue.")]
    got = call(client.get_parameters(names + tissue))
    if got is None:
        return None
    values = {n: parameter_value_to_python(v) for n, v in zip(names + tissue, got.values)}
    params = parameter_set(str(values["params"]) or "recorded",
                           [template_parameter(n[len("tissue."):], float(values[n]), False) for n in tissue])
    return NodeConfig(str(values["model"]), params, 1.0 / float(values["rate_hz"]),
                      tuple(values["surface_point_m"]), tuple(values["surface_normal"]),
                      float(values["max_force_n"]), float(values["extrapolate_max_s"]),
                      float(values["twist_fresh_s"]), None, float(values["input_timeout_s"]),
                      float(values["fade_s"]), float(values["max_force_rate_n_per_s"]))
