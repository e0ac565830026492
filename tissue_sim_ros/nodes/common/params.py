"""Node parameters with descriptors in one call, and the main() every node shares."""

from __future__ import annotations

import sys
from typing import Callable

from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor
import rclpy
import rclpy.executors
from rclpy.node import Node

from tissue_sim_ros.errors import TissueSimError


def declare(
    node: Node,
    name: str,
    default,
    description: str,
    read_only: bool = False,
    lo: float | None = None,
    hi: float | None = None,
):
    """Declare ``name`` with a descriptor and return its (possibly overridden) value."""
    d = ParameterDescriptor(description=description, read_only=read_only)
    if lo is not None and hi is not None:
        if isinstance(default, bool) or not isinstance(default, (int, float)):
            raise TypeError(f'range given for non-numeric parameter {name}')
        if isinstance(default, int):
            d.integer_range = [IntegerRange(from_value=int(lo), to_value=int(hi), step=1)]
        else:
            d.floating_point_range = [
                FloatingPointRange(from_value=float(lo), to_value=float(hi), step=0.0)
            ]
    return node.declare_parameter(name, default, d).value


def declare_all(node: Node, table: dict) -> dict:
    """Declare every ``name: (default, description, read_only, lo, hi)``; their values."""
    return {
        name: declare(node, name, default, desc, read_only=ro, lo=lo, hi=hi)
        for name, (default, desc, ro, lo, hi) in table.items()
    }


def run_node(make: Callable[[], Node], name: str, args=None) -> int:
    """Run one node as a process; its exit status.

    Init, build the node (bad input at start-up, a :class:`TissueSimError`: a one-line
    error and exit 2; anything else is a bug and shows its traceback), spin until Ctrl-C or
    shutdown, clean up.
    """
    rclpy.init(args=args)
    try:
        node = make()
    except TissueSimError as exc:
        print(f'{name}: error: {exc}', file=sys.stderr)
        rclpy.try_shutdown()
        return 2
    try:
        rclpy.spin(node)
    except (KeyboardInterrupt, rclpy.executors.ExternalShutdownException):
        pass
    finally:
        node.destroy_node()
        rclpy.try_shutdown()
    return 0
