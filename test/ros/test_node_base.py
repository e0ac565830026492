"""The node base: a failing callback or take is logged and counted, and the node spins on."""

import threading
import time

import pytest
import rclpy
from rclpy.context import Context
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor

from tissue_sim_ros.nodes.common.params import spin_resiliently


def test_a_raising_callback_is_counted_and_the_node_runs_on():
    ctx = Context()
    rclpy.init(context=ctx)
    node = rclpy.create_node('raiser', context=ctx)
    calls = []

    def tick():
        calls.append(time.monotonic())
        if len(calls) in (3, 7):
            raise RuntimeError('Unable to convert call argument to Python object (injected)')

    node.create_timer(0.005, tick)
    executor = SingleThreadedExecutor(context=ctx)
    executor.add_node(node)

    def spin():
        try:
            spin_resiliently(node, executor)
        except ExternalShutdownException:  # the shutdown below may land inside spin_once
            pass

    spinner = threading.Thread(target=spin, daemon=True)
    spinner.start()
    try:
        deadline = time.monotonic() + 10.0
        while len(calls) < 30 and time.monotonic() < deadline:
            time.sleep(0.01)
        assert spinner.is_alive(), 'the spin ended on a callback exception'
        assert len(calls) >= 30 and node.callback_errors == 2
    finally:
        rclpy.try_shutdown(context=ctx)
        spinner.join(timeout=5.0)
        executor.shutdown()
        node.destroy_node()
    assert not spinner.is_alive(), 'shutdown did not end the spin'


def test_rclpy_shut_down_while_a_node_is_built_exits_0_without_a_traceback(capsys):
    # the context shut down mid-build (rclpy's own SIGINT handler did this before the nodes
    # handled signals themselves; any other shutdown still can): the next rcl call fails
    from tissue_sim_ros.nodes.common.params import run_node

    def make():
        rclpy.shutdown()
        return rclpy.create_node('built_during_shutdown')

    assert run_node(make, 'test_node', args=[]) == 0
    assert 'interrupted during start-up' in capsys.readouterr().err


def test_a_failing_build_is_still_a_bug_with_its_traceback():
    from tissue_sim_ros.nodes.common.params import run_node

    def make():
        raise KeyError('not a start-up input problem')

    try:
        with pytest.raises(KeyError):
            run_node(make, 'test_node', args=[])
    finally:
        rclpy.try_shutdown()
