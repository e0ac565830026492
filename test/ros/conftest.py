"""Launch-free ROS 2 test helpers: in-process contexts and spinning until a condition holds."""

from pathlib import Path
import shutil
import subprocess
import time

import pytest


rclpy = pytest.importorskip('rclpy', reason='ROS 2 tests need rclpy (the ros extra, Python 3.11)')
from rclpy.context import Context  # noqa: E402


@pytest.fixture
def ros(request):
    """Return a fresh rclpy Context with an executor; nodes added with ``ros.add(node)``.

    The executor is the nodes' default (``auto``: the EventsExecutor where rclpy has it),
    the kind an indirect parameter names (``single``, ``events``: node tests run on both)
    or the kind of a ``ros_executor(kind)`` mark (Jazzy's EventsExecutor fails on a
    callback that takes the message info). A SingleThreadedExecutor rebuilds its wait set
    on every spin: idling in ``spin_for`` beside two nodes it took 39 % of a core, the
    EventsExecutor 5 %.
    """
    from tissue_sim_ros.nodes.common.realtime import events_executor_class, make_executor

    marker = request.node.get_closest_marker('ros_executor')
    kind = getattr(request, 'param', marker.args[0] if marker else 'auto')
    if kind == 'events' and events_executor_class() is None:
        pytest.skip('this rclpy has no EventsExecutor')

    class Ros:
        def __init__(self):
            self.context = Context()
            rclpy.init(context=self.context)
            self.executor = make_executor(kind, context=self.context)
            self.nodes = []

        def add(self, node):
            self.nodes.append(node)
            self.executor.add_node(node)
            return node

        def node(self, name):
            return self.add(rclpy.create_node(name, context=self.context))

        def spin_until(self, cond, timeout_s=5.0, step_s=0.001):
            end = time.monotonic() + timeout_s
            while time.monotonic() < end:
                if cond():
                    return True
                self.executor.spin_once(timeout_sec=step_s)
            return cond()

        def spin_for(self, seconds):
            end = time.monotonic() + seconds
            while time.monotonic() < end:
                self.executor.spin_once(timeout_sec=0.0005)

    r = Ros()
    yield r
    r.executor.shutdown()
    for n in r.nodes:
        n.destroy_node()
    rclpy.try_shutdown(context=r.context)


@pytest.fixture(scope='session')
def colcon_install(tmp_path_factory):
    """Build the package with colcon into a temporary workspace; its install prefix."""
    colcon = shutil.which('colcon')
    assert colcon, 'colcon not installed (test extra: colcon-core, colcon-ros)'
    root = Path(__file__).resolve().parents[2]
    ws = tmp_path_factory.mktemp('ws')
    src = ws / 'src' / 'tissue_sim_ros'
    src.mkdir(parents=True)
    for item in (
        'package.xml',
        'setup.py',
        'setup.cfg',
        'resource',
        'config',
        'tissue_sim_ros',
        'LICENSE',
    ):
        s = root / item
        (
            shutil.copytree(s, src / item, ignore=shutil.ignore_patterns('__pycache__'))
            if s.is_dir()
            else shutil.copy(s, src / item)
        )
    r = subprocess.run(
        [
            colcon,
            '--log-base',
            str(ws / 'log'),
            'build',
            '--base-paths',
            str(ws / 'src'),
            '--build-base',
            str(ws / 'build'),
            '--install-base',
            str(ws / 'install'),
        ],
        capture_output=True,
        text=True,
        timeout=600,
        cwd=ws,
    )
    assert r.returncode == 0, r.stdout + r.stderr
    return ws / 'install' / 'tissue_sim_ros'
