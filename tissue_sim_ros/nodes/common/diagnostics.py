"""One diagnostic_msgs/DiagnosticArray from a level, a message and a dict of values."""

from __future__ import annotations

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rclpy.node import Node

from tissue_sim_ros.nodes.common.stamps import ns_to_stamp


OK, WARN = DiagnosticStatus.OK, DiagnosticStatus.WARN


def diagnostic_array(
    node: Node, name: str, level: bytes, message: str, values: dict
) -> DiagnosticArray:
    """Return a one-status DiagnosticArray stamped with the node's clock.

    Floats are written with 6 significant digits, everything else with ``str``.
    """
    status = DiagnosticStatus(
        name=name, hardware_id='tissue_sim_ros', level=level, message=message
    )
    status.values = [
        KeyValue(key=k, value=(f'{v:.6g}' if isinstance(v, float) else str(v)))
        for k, v in values.items()
    ]
    array = DiagnosticArray(status=[status])
    ns_to_stamp(node.get_clock().now().nanoseconds, array.header.stamp)
    return array
