"""Finding a topic's type and a QoS that matches every publisher on it (like topic_tools).

A relay or recorder subscribes to topics it did not create: it learns the type from the
graph and offers a QoS that every current publisher can serve: reliable only when all of
them publish reliably, transient-local only when all of them do (rosbag2 and topic_tools
adapt the same way).
"""

from __future__ import annotations

import importlib

from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy

from tissue_sim_ros.errors import ConfigurationError


__all__ = ['adapted_qos', 'message_class', 'topic_type']


def message_class(type_name: str):
    """``pkg/msg/Name`` (or ``pkg/Name``) -> the Python message class."""
    parts = type_name.split('/')
    if len(parts) == 2:
        parts = [parts[0], 'msg', parts[1]]
    if len(parts) != 3 or not all(parts):
        raise ConfigurationError(f"message_type = {type_name!r}; expected 'package/msg/Name'")
    try:
        return getattr(importlib.import_module(f'{parts[0]}.{parts[1]}'), parts[2])
    except (ImportError, AttributeError):
        raise ConfigurationError(
            f'message type {type_name!r} is not installed (no module {parts[0]}.{parts[1]})'
        ) from None


def topic_type(node: Node, topic: str) -> str | None:
    """Return the type of ``topic`` on the graph (the first of several), or None while absent."""
    for name, types in node.get_topic_names_and_types():
        if name == topic and types:
            return types[0]
    return None


def adapted_qos(node: Node, topic: str, depth: int) -> tuple[QoSProfile, list]:
    """Return a subscription QoS every publisher of ``topic`` can serve, and their infos.

    With no publisher yet: best effort and volatile, which any publisher matches.
    """
    infos = list(node.get_publishers_info_by_topic(topic))
    qos = QoSProfile(depth=depth)
    offered = [i.qos_profile for i in infos]
    all_reliable = bool(offered) and all(
        q.reliability == ReliabilityPolicy.RELIABLE for q in offered
    )
    all_latched = bool(offered) and all(
        q.durability == DurabilityPolicy.TRANSIENT_LOCAL for q in offered
    )
    qos.reliability = ReliabilityPolicy.RELIABLE if all_reliable else ReliabilityPolicy.BEST_EFFORT
    qos.durability = DurabilityPolicy.TRANSIENT_LOCAL if all_latched else DurabilityPolicy.VOLATILE
    return qos, infos
