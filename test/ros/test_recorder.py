"""tissue-sim record on a live graph.

tissue-sim record on a live graph: SIGINT closes a complete bag that replays; SIGKILL leaves a
file readable up to its last flushed chunk.
"""

import json
import shutil
import signal
import subprocess
import sys
import time

from geometry_msgs.msg import PoseStamped
import numpy as np
import pytest
from rclpy.qos import qos_profile_sensor_data

from tissue_sim_ros.core import parameter_set_named
from tissue_sim_ros.core.io.bag_read import BagReader
from tissue_sim_ros.core.io.replay import replay_bag
from tissue_sim_ros.core.runtime.engines import point_engine
from tissue_sim_ros.core.runtime.step_record import STEP_FIELDS, STEP_RECORD_VERSION


def _exe(name, module):
    p = shutil.which(name)
    return [p] if p else [sys.executable, '-m', module]


def _drive(ros, seconds):
    probe = ros.node('record_driver')
    pub = probe.create_publisher(PoseStamped, '/tool/pose', qos_profile_sensor_data)
    # both the node and the recorder must be matched, else one of them misses the first poses
    assert ros.spin_until(lambda: pub.get_subscription_count() >= 2, 20.0), (
        'node/recorder not matched'
    )
    pose = PoseStamped()
    t0 = time.monotonic()
    while time.monotonic() - t0 < seconds:
        t = time.monotonic() - t0
        pose.pose.position.z = -max(0.0, 3e-3 * np.sin(np.pi * t / seconds))
        ns = time.time_ns()
        pose.header.stamp.sec, pose.header.stamp.nanosec = divmod(ns, 10**9)
        pub.publish(pose)
        ros.spin_for(0.002)


@pytest.fixture
def force_node():
    proc = subprocess.Popen(
        _exe('tissue_force_node', 'tissue_sim_ros.nodes.tissue_force_node'),
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    yield proc
    proc.send_signal(signal.SIGINT)
    proc.wait(timeout=10)


def _start_recorder(out, topics=('/tool/pose', '/tissue/wrench')):
    return subprocess.Popen(
        _exe('tissue-sim', 'tissue_sim_ros.cli')
        + ['record', '--out', str(out), '--flush-period-s', '0.1']
        + [a for t in topics for a in ('--topic', t)],
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
    )


def _wait_line(proc, needle, timeout_s=60):
    end = time.monotonic() + timeout_s
    lines = []
    while time.monotonic() < end:
        line = proc.stdout.readline()
        lines.append(line)
        if needle in line:
            return
    pytest.fail('recorder did not start: ' + ''.join(lines))


# a live wall-clock recording whose pose-only replay is compared with the node's: alone,
# after the parallel phase (next to the CPU-heavy tests the pose-only replay once diverged
# by up to 80 mN, RMS 21.7 mN: 10x the 1 % this checks, in one of four full runs). The
# other tests here replay from the node's step record, exact under any load: in phase 1
@pytest.mark.serial
def test_sigint_gives_complete_bag_that_replays_exactly(ros, force_node, tmp_path):
    rec = _start_recorder(tmp_path / 'live', topics=())  # the default topics
    _wait_line(rec, 'recording')
    time.sleep(1.0)  # discovery of the topics
    _drive(ros, 2.0)
    rec.send_signal(signal.SIGINT)
    out, _ = rec.communicate(timeout=30)
    assert rec.returncode == 0, out
    assert (tmp_path / 'live' / 'metadata.yaml').is_file()
    r = BagReader(tmp_path / 'live')
    assert r.custom_data['tissue_sim_ros.model'] == 'wiechert-nonlinear'
    layout = json.loads(r.custom_data['tissue_sim_ros/step_record'])
    assert layout['fields'] == list(STEP_FIELDS) and layout['version'] == STEP_RECORD_VERSION
    assert {'/tool/pose', '/tissue/wrench', '/tissue/steps', '/tissue/loop_events'} <= set(
        r.topics)
    res = replay_bag(tmp_path / 'live', tolerance_N=1e-9)
    # a live, wall-clock recording replays bit for bit from the node's per-step record
    assert res.mode == 'record' and res.passed and res.max_abs_N == 0.0, res.summary()
    assert res.recorded_N.max() > 0.1 and res.wire['n'] > 1000, res.summary()
    # the poses alone (what the recorder saw) give only an approximate replay, and say so
    approx = replay_bag(tmp_path / 'live', tolerance_N=1e-3, mode='approximate')
    assert approx.mode == 'approximate' and approx.rms_N < 0.01 * approx.recorded_N.max()


def test_sigkill_leaves_readable_prefix(ros, force_node, tmp_path):
    rec = _start_recorder(tmp_path / 'killed')
    _wait_line(rec, 'recording')
    time.sleep(1.0)
    _drive(ros, 1.5)
    rec.send_signal(signal.SIGKILL)
    rec.wait(timeout=10)
    r = BagReader(tmp_path / 'killed')
    msgs = list(r.messages())
    assert len(msgs) > 200 and all(m.message is not None for m in msgs)
    assert not (tmp_path / 'killed' / 'metadata.yaml').exists()
    stamps = [
        m.message.header.stamp.sec * 10**9 + m.message.header.stamp.nanosec
        for m in msgs
        if m.topic == '/tissue/wrench'
    ]
    assert stamps == sorted(stamps)


def test_a_bag_of_a_node_running_a_user_effect_replays_exactly(ros, tmp_path, user_effect_case):
    """A user effect of each kind through node, recorder and replay (--effects FILE)."""
    from tissue_sim_ros.core.identification.effect_api import load_effect_file, \
        unregister_effect
    from tissue_sim_ros.core.identification.effects import ModelSpec

    effects, effect, name, value = user_effect_case
    spec = f'wiechert-nonlinear+{effect}'
    load_effect_file(effects)  # what `tissue-sim replay BAG --effects FILE` does first
    try:
        # an element law compiles once per version of its file (numba's disk cache): here,
        # so that the node starts as fast as on a user's second run
        point_engine(ModelSpec.parse(spec).build().model, _spec_params(spec, {name: value}),
                     1e-3)
        node = subprocess.Popen(
            _exe('tissue_force_node', 'tissue_sim_ros.nodes.tissue_force_node')
            + ['--ros-args', '-p', f'effects_modules:={effects}',
               '-p', f'model:={spec}', '-p', f'tissue.{name}:={value}'],
            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        try:
            rec = _start_recorder(tmp_path / 'user', topics=())
            _wait_line(rec, 'recording')
            time.sleep(1.0)
            _drive(ros, 1.5)
            rec.send_signal(signal.SIGINT)
            out, _ = rec.communicate(timeout=30)
            assert rec.returncode == 0, out
        finally:
            node.send_signal(signal.SIGINT)
            node.wait(timeout=10)
        custom = BagReader(tmp_path / 'user').custom_data
        assert custom['tissue_sim_ros.model'] == spec
        assert custom['tissue_sim_ros.effects_modules'] == str(effects)
        assert json.loads(custom['tissue_sim_ros.params'])[name] == value
        res = replay_bag(tmp_path / 'user', tolerance_N=1e-9)
        assert res.mode == 'record' and res.passed and res.max_abs_N == 0.0, res.summary()
        assert res.recorded_N.max() > 0.1 and res.wire['n'] > 500, res.summary()
    finally:
        unregister_effect(effect)


def _spec_params(spec: str, given: dict):
    """Return the takacs-nonlinear set completed with ``given`` and the declared starts."""
    from tissue_sim_ros.core.identification.effects import loop_parameters, ModelSpec

    return loop_parameters(ModelSpec.parse(spec).build().model,
                           parameter_set_named('takacs-nonlinear'), given)
