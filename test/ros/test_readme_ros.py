"""The guides' ROS examples, as written.

The guides' ROS examples, as written: the bag commands on a live node, and every
`ros2 run` line of the workspace block against a colcon-built workspace (what `ros2 run`
executes: the package's lib/tissue_sim_ros/<executable> with the workspace environment;
the ros2 CLI itself is not part of the pip wheels).
"""

import json
import os
from pathlib import Path
import shlex
import shutil
import signal
import subprocess
import sys
import threading
import time

from cli_run import run_cli
from geometry_msgs.msg import PoseStamped
from guides import block, commands
import numpy as np
import pytest
from rclpy.qos import qos_profile_sensor_data


ROOT = Path(__file__).resolve().parents[2]


class _LineReader:
    """Collect a process's merged output on a thread, so it can be polled while it runs."""

    def __init__(self, proc):
        self.lines = []
        self._thread = threading.Thread(target=self._read, args=(proc.stdout,), daemon=True)
        self._thread.start()

    def _read(self, stream):
        for line in stream:
            self.lines.append(line)

    def has(self, text):
        return any(text in line for line in self.lines)

    def text(self):
        self._thread.join(timeout=5.0)
        return ''.join(self.lines)


def _cli(args, cwd, timeout=600):
    exe = shutil.which('tissue-sim')
    cmd = [exe] if exe else [sys.executable, '-m', 'tissue_sim_ros.cli']
    return subprocess.run(cmd + args, cwd=cwd, capture_output=True, text=True, timeout=timeout)


def test_readme_bag_commands_run_as_written(ros, tmp_path):
    cmds = commands(block('docs/bags.md', '# Bags (rosbag2 MCAP)'))
    assert [shlex.split(c)[1] for c in cmds] == ['record', 'replay', 'golden', 'golden']
    exe = shutil.which('tissue_force_node')
    node = subprocess.Popen(
        [exe] if exe else [sys.executable, '-m', 'tissue_sim_ros.nodes.tissue_force_node'],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    cli = shutil.which('tissue-sim')
    rec = subprocess.Popen(
        ([cli] if cli else [sys.executable, '-m', 'tissue_sim_ros.cli'])
        + shlex.split(cmds[0])[1:],
        cwd=tmp_path,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
    )
    try:
        probe = ros.node('readme_driver')
        pub = probe.create_publisher(PoseStamped, '/tool/pose', qos_profile_sensor_data)
        assert ros.spin_until(lambda: pub.get_subscription_count() >= 2, 30.0), (
            'node/recorder not matched'
        )
        pose = PoseStamped()
        t0 = time.monotonic()
        while rec.poll() is None and time.monotonic() - t0 < 60:
            t = time.monotonic() - t0
            pose.pose.position.z = -max(0.0, 3e-3 * np.sin(np.pi * t / 4.0))
            pose.header.stamp.sec, pose.header.stamp.nanosec = divmod(time.time_ns(), 10**9)
            pub.publish(pose)
            ros.spin_for(0.002)
        out = rec.communicate(timeout=30)[0]
        assert rec.returncode == 0, out
    finally:
        if rec.poll() is None:
            rec.kill()
        node.send_signal(signal.SIGINT)
        node.wait(timeout=10)
    # replay and golden --from in this process (test/cli_run.py); the sim-time graph of
    # golden --out as the console script: its EventsExecutor enables faulthandler on the
    # real stderr, which a captured one is not
    r = run_cli(shlex.split(cmds[1])[1:], tmp_path)
    assert r.returncode == 0, r.stdout + r.stderr
    assert 'record mode' in r.stdout and 'exact' in r.stdout, r.stdout
    assert (tmp_path / 'r.png').is_file()
    assert json.loads((tmp_path / 'r.json').read_text())['mode'] == 'record'
    r = run_cli(shlex.split(cmds[2])[1:], tmp_path)  # the live bag as a regression case
    assert r.returncode == 0, r.stdout + r.stderr
    r = _cli(shlex.split(cmds[3])[1:], tmp_path)
    assert r.returncode == 0, r.stdout + r.stderr
    golden = tmp_path / 'test' / 'data' / 'golden'
    assert len(list(golden.glob('*/metadata.yaml'))) == 6 and (golden / 'my_rig').is_dir()
    # regenerated in sim time, each bag holds the checked-in one's messages: the same
    # bytes at the same log times on every topic (the graph's executor and its chunking
    # may differ; what the suite replays may not)
    from tissue_sim_ros.demo.golden import scenarios

    for name in scenarios():
        assert _messages(golden / name) == _messages(ROOT / 'test/data/golden' / name), name


def _messages(bag_dir):
    """Return {topic: [(log time ns, CDR bytes), ...]} of the MCAP file in ``bag_dir``."""
    from mcap.reader import make_reader

    (path,) = Path(bag_dir).glob('*.mcap')
    out = {}
    with open(path, 'rb') as fh:
        for _, channel, message in make_reader(fh).iter_messages(log_time_order=False):
            out.setdefault(channel.topic, []).append((message.log_time, bytes(message.data)))
    assert out and all(out.values()), f'{path}: no messages'
    return out


@pytest.mark.xdist_group('colcon')  # one worker: one colcon build per run
def test_readme_workspace_ros2_run_lines_start_the_installed_executables(colcon_install, tmp_path):
    runs = [c for c in commands(block('docs/nodes.md', '## In a ROS 2 workspace'))
            if c.startswith('ros2 run ')]
    assert len(runs) == 5 and any('predictor_node' in c for c in runs)
    prefix = colcon_install
    site = next((prefix / 'lib').glob('python3*/site-packages'))
    env = dict(
        os.environ,
        PYTHONPATH=f'{site}{os.pathsep}{os.environ.get("PYTHONPATH", "")}',
        AMENT_PREFIX_PATH=str(prefix),
    )
    cfg = str(prefix / 'share' / 'tissue_sim_ros' / 'config')
    procs, readers, hung = [], [], []
    try:
        for line in runs:
            args = shlex.split(line.replace('$cfg', cfg))
            assert args[:3] == ['ros2', 'run', 'tissue_sim_ros'], line
            script = prefix / 'lib' / 'tissue_sim_ros' / args[3]
            assert script.is_file(), f'ros2 run would not find {args[3]}'
            procs.append(
                (
                    line,
                    subprocess.Popen(
                        [sys.executable, str(script), *args[4:]],
                        env=env,
                        cwd=tmp_path,
                        stdout=subprocess.PIPE,
                        stderr=subprocess.STDOUT,
                        text=True,
                    ),
                )
            )
            readers.append(_LineReader(procs[-1][1]))
        # every node up (its start-up line logged) and the links relaying, before Ctrl-C:
        # this checks the running graph; start-up under load takes 2-10 s on 2 cores
        end = time.monotonic() + 60.0
        while time.monotonic() < end and not all(r.has('[INFO]') for r in readers):
            time.sleep(0.1)
        relaying = [r for r in readers if r.has('relaying')]
        while time.monotonic() < end and len(relaying) < 3:
            time.sleep(0.1)
            relaying = [r for r in readers if r.has('relaying')]
        time.sleep(1.0)
        for (line, p), r in zip(procs, readers):
            assert p.poll() is None, f'{line}\nexited {p.returncode}: {r.text()}'
    finally:
        # one node at a time, last started first. Interrupted all at once, a node's
        # rcl_node_fini span inside Fast DDS about once in 300 stress cycles (known issue in
        # docs/reliability.md; the node's teardown watchdog then exits 1 after 10 s with stacks).
        for _, p in reversed(procs):
            if p.poll() is None:
                p.send_signal(signal.SIGINT)
            try:
                p.wait(timeout=15)
            except subprocess.TimeoutExpired:
                hung.append(p)  # killed, not left running; reported below with its log
                p.kill()
                p.wait()
        logs = {line: r.text() for (line, _), r in zip(procs, readers)}
    for line, p in procs:
        assert p not in hung, f'did not exit within 15 s of SIGINT: {line}\n{logs[line]}'
    for line, p in procs:
        assert p.returncode == 0, f'{line}\n{logs[line]}'
    by_exe = {}
    for line, log in logs.items():
        by_exe.setdefault(shlex.split(line)[3], []).append((line, log))
    force_log = by_exe['tissue_force_node'][0][1]
    assert "wiechert-nonlinear with 'takacs-nonlinear' (point contact) at 1000 Hz" in force_log, (
        force_log
    )
    # every link found its input topic on the graph (published by tissue_force_node, or
    # subscribed by predictor_node), learnt its type and relays it
    relays = {line.split('input_topic:=')[1].split()[0]: log for line, log in by_exe['delay_node']}
    assert (
        'relaying geometry_msgs/msg/WrenchStamped /tissue/wrench -> /master/wrench'
        in relays['/tissue/wrench']
    )
    assert (
        'relaying geometry_msgs/msg/PointStamped /tissue/tool_point -> /master/slave_point'
        in relays['/tissue/tool_point']
    )
    assert (
        'relaying geometry_msgs/msg/PoseStamped /master/pose -> /tool/pose'
        in relays['/master/pose']
    )
