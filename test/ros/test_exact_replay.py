"""A live wall-clock run, recorded by ``tissue-sim record``, replays bit for bit.

The run has what a wall-clock bag could not replay before: catch-up ticks under a CPU hog,
an input gap (fade out and back in), a rejected jump, a live parameter change and a reset.
A 1 % change of one parameter or of one recorded input must make the replay fail.
"""

import dataclasses
import shutil
import signal
import subprocess
import sys
import time

from geometry_msgs.msg import PoseStamped
import numpy as np
import pytest
from rclpy.parameter import Parameter
from rclpy.parameter_client import AsyncParameterClient
from rclpy.qos import qos_profile_sensor_data
from std_srvs.srv import Trigger

from tissue_sim_ros.core.io.replay import read_step_record, replay_bag, replay_record
from tissue_sim_ros.core.runtime import step_record as sr


K1_FACTOR = 1.2  # the live change of tissue.k1 mid-run
# one worker for the module: the live run (two CPU hogs, ~15 s) is recorded once, not once
# per worker that gets one of its tests
pytestmark = pytest.mark.xdist_group('exact_replay')


def _exe(name, module):
    p = shutil.which(name)
    return [p] if p else [sys.executable, '-m', module]


def _start_recorder(out):
    """``tissue-sim record`` with its default topics; returns once it says it records."""
    rec = subprocess.Popen(_exe('tissue-sim', 'tissue_sim_ros.cli')
                           + ['record', '--out', str(out), '--flush-period-s', '0.1',
                              # started with the node under two CPU hogs: the node may
                              # offer its parameters seconds later (2 s was flaky)
                              '--wait-node-s', '30'],
                           stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    lines = []
    end = time.monotonic() + 60.0
    while time.monotonic() < end:
        lines.append(rec.stdout.readline())
        if 'recording' in lines[-1]:
            return rec
    rec.kill()
    pytest.fail('recorder did not start: ' + ''.join(lines))


@pytest.fixture(scope='module')
def live_bag(tmp_path_factory):
    """Record one scripted live run (module scope: the tests below share it)."""
    import rclpy
    from rclpy.context import Context
    from rclpy.executors import SingleThreadedExecutor

    out = tmp_path_factory.mktemp('exact') / 'live'
    hogs = [subprocess.Popen([sys.executable, '-c', 'while True: pass']) for _ in range(2)]
    node = subprocess.Popen(_exe('tissue_force_node', 'tissue_sim_ros.nodes.tissue_force_node'),
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    rec = _start_recorder(out)
    ctx = Context()
    rclpy.init(context=ctx)
    ex = SingleThreadedExecutor(context=ctx)
    probe = rclpy.create_node('exact_replay_driver', context=ctx)
    ex.add_node(probe)

    def spin_for(seconds):
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            ex.spin_once(timeout_sec=0.0005)

    def wait(future, timeout_s=10.0):
        end = time.monotonic() + timeout_s
        while not future.done() and time.monotonic() < end:
            ex.spin_once(timeout_sec=0.01)
        assert future.done(), 'no answer from tissue_force_node'
        return future.result()

    try:
        pub = probe.create_publisher(PoseStamped, '/tool/pose', qos_profile_sensor_data)
        end = time.monotonic() + 30.0
        while pub.get_subscription_count() < 2 and time.monotonic() < end:
            spin_for(0.05)
        assert pub.get_subscription_count() >= 2, 'node/recorder not matched'
        spin_for(1.0)  # the recorder finds /tissue/steps; the node starts its record
        params = AsyncParameterClient(probe, '/tissue_force_node')
        assert params.wait_for_services(timeout_sec=10.0)
        k1 = wait(params.get_parameters(['tissue.k1'])).values[0].double_value
        reset = probe.create_client(Trigger, '/tissue_force_node/reset')
        assert reset.wait_for_service(timeout_sec=10.0)
        pose = PoseStamped()
        pose.pose.orientation.w = 1.0
        t0 = time.monotonic()
        done = set()
        while (t := time.monotonic() - t0) < 3.6:
            if 1.2 <= t < 1.5:  # input gap: the output fades out, then back in
                spin_for(0.001)
                continue
            z = -3e-3 * abs(np.sin(np.pi * t / 1.6))
            if 'jump' not in done and t >= 1.0:
                z, done = -0.05, done | {'jump'}  # 5 cm from the last pose: rejected
            if 'k1' not in done and t >= 2.0:
                params.set_parameters([Parameter('tissue.k1', value=k1 * K1_FACTOR)])
                done.add('k1')
            if 'reset' not in done and t >= 2.8:
                reset.call_async(Trigger.Request())
                done.add('reset')
            pose.pose.position.z = z
            pose.header.stamp.sec, pose.header.stamp.nanosec = divmod(time.time_ns(), 10**9)
            pub.publish(pose)
            spin_for(0.001)
        spin_for(0.3)
    finally:
        rec.send_signal(signal.SIGINT)
        rec.communicate(timeout=30)
        node.send_signal(signal.SIGINT)
        node.wait(timeout=10)
        for h in hogs:
            h.kill()
        ex.shutdown()
        probe.destroy_node()
        rclpy.try_shutdown(context=ctx)
    assert rec.returncode == 0
    return out


def test_live_run_replays_to_zero_difference(live_bag):
    res = replay_bag(live_bag, tolerance_N=1e-9)
    assert res.mode == 'record', res.summary()
    assert res.passed and res.max_abs_N <= 1e-9, res.summary()
    assert res.exact, res.summary()  # same stepper, same floats: 0.0, not merely small
    assert res.wire['n'] > 2000 and res.recorded_N.max() > 0.2, res.summary()


def test_the_run_holds_what_made_live_bags_inexact(live_bag):
    record = read_step_record(live_bag)
    flags = record.rows[:, 7].astype(int)
    assert np.any(flags & sr.FADING), 'no fade in the record'
    assert np.any(flags & sr.REJECTED), 'the rejected jump is not in the record'
    assert np.any(flags & sr.EXTRAPOLATED)
    applies = [e for e in record.events if e['kind'] == 'apply']
    assert any('params' in e for e in applies) and any(e.get('reset') for e in applies)
    k1 = [e['params']['k1'] for e in applies if 'params' in e]
    first = next(e for e in record.events if e['kind'] == 'state')['params']['k1']
    assert k1[-1] == pytest.approx(first * K1_FACTOR)
    steps = np.sort(record.rows[:, 0])
    gaps = np.flatnonzero(np.diff(steps) != 1)
    assert all(flags[np.argsort(record.rows[:, 0])][g + 1] & sr.RESYNCED for g in gaps)


@pytest.mark.parametrize('name', ['k0', 'k1', 'kappa0', 'kappa1', 'b1'])
def test_one_percent_parameter_change_fails_the_replay(live_bag, name):
    cfg = replay_bag(live_bag).config
    perturbed = cfg.with_params({name: cfg.params.value(name) * 1.01})
    res = replay_bag(live_bag, tolerance_N=1e-6, config=perturbed)
    assert res.mode == 'record' and not res.passed, res.summary()


def test_one_percent_change_of_one_recorded_input_fails_the_replay(live_bag):
    record = read_step_record(live_bag)
    cfg = replay_bag(live_bag).config
    rows = record.rows.copy()
    deep = np.flatnonzero(rows[:, 2] > 2e-3)
    rows[deep[len(deep) // 2], 2] *= 1.01  # one depth, one step
    res = replay_record(dataclasses.replace(record, rows=rows), cfg, tolerance_N=1e-6)
    assert not res.passed, res.summary()
    assert replay_record(record, cfg, tolerance_N=1e-9).passed
