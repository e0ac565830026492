"""Node parameters with descriptors in one call, and the main() and spin every node shares."""

from __future__ import annotations

import sys
from typing import Callable

from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor
import rclpy
import rclpy.executors
from rclpy.node import Node

from tissue_sim_ros.errors import TissueSimError
from tissue_sim_ros.nodes.common.shutdown import (accept_signals, bounded_teardown,
                                                  init_with_signals_blocked, requested,
                                                  restore_signals)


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

    Init (SIGINT and SIGTERM handled in the main thread: see
    :mod:`~tissue_sim_ros.nodes.common.shutdown`); build the node (bad input at start-up, a
    :class:`TissueSimError`: a one-line error and exit 2; anything else is a bug and shows
    its traceback, unless rclpy was shut down during the build: exit 0); spin until Ctrl-C or
    shutdown; clean up (within ``TEARDOWN_LIMIT_S``, else exit 1 with every thread's stack).
    """
    previous_handlers = init_with_signals_blocked(args)
    try:
        return _build_and_spin(make, name, previous_handlers)
    finally:
        restore_signals(previous_handlers)


def _build_and_spin(make: Callable[[], Node], name: str, signals: dict) -> int:
    from tissue_sim_ros.nodes.common.realtime import make_executor

    try:
        node = make()
        # nodes with an 'executor' parameter choose; the others keep the SingleThreadedExecutor
        kind = node.get_parameter('executor').value if node.has_parameter('executor') else 'single'
        executor = make_executor(kind)
    except TissueSimError as exc:
        print(f'{name}: error: {exc}', file=sys.stderr)
        rclpy.try_shutdown()
        return 2
    except Exception:
        if rclpy.ok():
            raise
        # the context was shut down while the node was being built (by rclpy's own handler
        # where a caller installed it) and the next rcl call failed: an exit was asked for
        # (a signal that came during the build ends the spin before it starts)
        print(f'{name}: interrupted during start-up', file=sys.stderr)
        return 0
    executor.add_node(node)
    # the EventsExecutor starts its timers' thread at its first spin: started here, still
    # inside the block (after accept_signals it would take signals the handler never saw)
    spin_resiliently(node, executor, once=True)
    # the node's, the executor's and the middleware's threads exist and block SIGINT/SIGTERM:
    # from here on the main thread takes them (one that came during the build is taken now)
    accept_signals(signals)
    try:
        spin_resiliently(node, executor, until=requested)
    except (KeyboardInterrupt, rclpy.executors.ExternalShutdownException):
        pass
    finally:
        with bounded_teardown():
            executor.shutdown()
            node.destroy_node()
            rclpy.try_shutdown()
    return 0


def spin_resiliently(node: Node, executor, until: Callable[[], bool] = lambda: False,
                     once: bool = False) -> None:
    """Spin ``executor`` until shutdown (or ``until()``); a failing callback is survived.

    ``once``: one spin that does not wait (what is ready now), then return.

    rclpy.spin lets an exception from a callback, or from a take that fails (seen after a
    SIGSTOP stall: ``take_message`` raising RuntimeError), end the process. Here it is
    logged (throttled), counted in ``node.callback_errors`` (the nodes report it in
    /diagnostics), and spinning goes on; only shutdown or Ctrl-C ends it. A failure while
    the context is being shut down (SIGINT races the wait set: RCLError) just ends the spin.
    """
    node.callback_errors = getattr(node, 'callback_errors', 0)
    while rclpy.ok(context=executor.context) and not until():
        try:
            executor.spin_once(timeout_sec=0.0 if once else 0.1)
        except (KeyboardInterrupt, rclpy.executors.ExternalShutdownException):
            raise
        except Exception as exc:  # noqa: BLE001 - any callback's failure: log, count, run on
            if not rclpy.ok(context=executor.context):
                return
            node.callback_errors += 1
            node.get_logger().error(
                f'a callback failed ({type(exc).__name__}: {exc}); the node runs on',
                throttle_duration_sec=1.0)
        if once:
            return
