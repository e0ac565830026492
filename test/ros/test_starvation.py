"""CPU starvation of tissue_force_node.

CPU starvation of tissue_force_node: the loop catches up without drift and without a burst
of stale messages, and the degradation shows in /diagnostics.

Two ways to starve it: SIGSTOP of the node process (the worst case, deterministic: the
scheduler gives it nothing for a known time), and busy processes on every core (the real
case, whose effect depends on the scheduler, so only drift and catch-up are asserted).
"""

import os
import shutil
import signal
import subprocess
import sys
import textwrap
import time

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from geometry_msgs.msg import PoseStamped, WrenchStamped
import numpy as np
import pytest
from rclpy.qos import qos_profile_sensor_data

# stalls and CPU hogs on every core, timed at 1 kHz: alone, after the parallel phase
pytestmark = pytest.mark.serial


HOG = textwrap.dedent("""
    import time
    end = time.monotonic() + float(__import__("sys").argv[1])
    while time.monotonic() < end:
        pass
""")


def _node_cmd(*params):
    exe = shutil.which('tissue_force_node')
    cmd = [exe] if exe else [sys.executable, '-m', 'tissue_sim_ros.nodes.tissue_force_node']
    args = ['--ros-args']
    for p in ('diagnostics_rate_hz:=20.0',) + params:
        args += ['-p', p]
    return cmd + args


class Probe:
    """Publishes a held pose, records (arrival wall ns, stamp ns, force) and diagnostics."""

    def __init__(self, ros):
        self.ros = ros
        self.node = ros.node('starvation_probe')
        self.wrenches, self.diags = [], []
        self.node.create_subscription(
            WrenchStamped, '/tissue/wrench', self._on_wrench, qos_profile_sensor_data
        )
        self.node.create_subscription(DiagnosticArray, '/diagnostics', self._on_diag, 50)
        self.pub = self.node.create_publisher(PoseStamped, '/tool/pose', qos_profile_sensor_data)
        self.pose = PoseStamped()
        self.pose.pose.position.z = -3e-3
        self._next = 0.0

    def _on_wrench(self, m):
        self.wrenches.append(
            (time.time_ns(), m.header.stamp.sec * 10**9 + m.header.stamp.nanosec, m.wrench.force.z)
        )

    def _on_diag(self, m):
        st = m.status[0]
        self.diags.append(
            (time.time_ns(), st.level, st.message, {kv.key: kv.value for kv in st.values})
        )

    def run(self, seconds, during=None):
        """Spin and publish a pose every 2 ms for `seconds`; call during() once after 0.2 s."""
        end = time.monotonic() + seconds
        t_during = time.monotonic() + 0.2
        while time.monotonic() < end:
            now = time.monotonic()
            if now >= self._next:
                ns = time.time_ns()
                self.pose.header.stamp.sec, self.pose.header.stamp.nanosec = divmod(ns, 10**9)
                self.pub.publish(self.pose)
                self._next = now + 0.002
            if during is not None and now >= t_during:
                during()
                during = None
            self.ros.executor.spin_once(timeout_sec=0.0005)

    def latest(self, key):
        return next(float(d[key]) for _, _, _, d in reversed(self.diags) if key in d)


def _start(ros, *params):
    proc = subprocess.Popen(
        _node_cmd(*params), stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True
    )
    probe = Probe(ros)
    ok = ros.spin_until(lambda: len(probe.wrenches) > 50 and probe.diags, 40.0)
    if not ok:
        proc.kill()
        raise AssertionError(
            f'tissue_force_node did not come up: {proc.stderr.read() if proc.poll() else ""}'
        )
    probe.run(1.0)  # pressed in, force faded in
    return proc, probe


def _stop(proc):
    proc.send_signal(signal.SIGINT)
    try:
        return proc.communicate(timeout=10)[1]
    except subprocess.TimeoutExpired:
        proc.kill()
        return proc.communicate()[1]


def test_sigstop_stall_catches_up_without_drift_or_stale_burst(ros):
    proc, probe = _start(ros, 'max_catchup_steps:=400', 'max_force_rate_n_per_s:=1000.0')
    stalls = []

    def stall(seconds):
        def do():
            t0 = time.time_ns()
            os.kill(proc.pid, signal.SIGSTOP)
            time.sleep(seconds)
            os.kill(proc.pid, signal.SIGCONT)
            stalls.append((t0, time.time_ns()))

        return do

    try:
        before = float(probe.latest('caught_up_steps'))
        probe.run(1.0, during=stall(0.25))  # 250 steps behind: caught up
        caught = float(probe.latest('caught_up_steps')) - before
        assert float(probe.latest('resynced_steps')) == 0
        probe.run(1.2, during=stall(0.7))  # 700 steps > max_catchup_steps 400: resynchronised
        resynced = float(probe.latest('resynced_steps'))
        hist_big = float(probe.latest('ticks running 101-1000 steps'))
        probe.run(1.0)  # and after it, ~20 diagnostics periods of ordinary running
    finally:
        stderr = _stop(proc)
    assert proc.returncode == 0, stderr
    assert caught >= 200, (caught, stderr)  # the 250 ms stall (plus any ordinary late ticks)
    assert 250 <= resynced <= 700, resynced  # ~700 - 400, plus scheduling slack
    assert hist_big >= 2  # both stalls are in the late-tick histogram
    assert 'skipped' in stderr and 'model steps' in stderr  # the resync was warned about

    arrive = np.array([w[0] for w in probe.wrenches], dtype=np.int64)
    stamp = np.array([w[1] for w in probe.wrenches], dtype=np.int64)
    force = np.array([w[2] for w in probe.wrenches])
    assert np.all(np.diff(stamp) > 0)
    # the step grid: every stamp is a whole number of 1 ms steps after the first (no drift)
    offsets = (stamp - stamp[0]) % 1_000_000
    assert np.all(np.minimum(offsets, 1_000_000 - offsets) < 1_000), offsets.max()
    # the node's ordinary lag from stamp to this probe's arrival, on this host, in the
    # 0.7 s before the first stall (3.2-4.5 ms measured on a 2-core host whose Stepper.step
    # reference is 2.8 us, where the old fixed bound of 3 ms failed: the transport and this
    # Python probe's wake-up)
    before = (arrive > stalls[0][0] - 700_000_000) & (arrive < stalls[0][0])
    ordinary_lag_ms = np.median((arrive[before] - stamp[before]) / 1e6)
    for t0, t1 in stalls:
        # nothing is stamped inside a stall: no stale values computed late and sent in a burst
        inside = (stamp > t0 + 5_000_000) & (stamp < t1 - 5_000_000)
        assert not inside.any(), (stamp[inside] - t0) / 1e6
        # right after it, stamps are back on the clock: the lag is the ordinary one, not the
        # stall's 250-700 ms nor a slow catch-up's tens of ms
        after = (arrive > t1 + 50_000_000) & (arrive < t1 + 200_000_000)
        # enough for a median: of the 150 sent, this Python probe (5 deep, as a haptic
        # master reads) took 49-150 on a 2-core host whose Stepper.step reference is 2.8 us
        assert after.sum() > 20, after.sum()
        lag_ms = (arrive[after] - stamp[after]) / 1e6
        assert np.median(lag_ms) < ordinary_lag_ms + 5.0, (np.median(lag_ms), ordinary_lag_ms)
        # and the output moved by at most one rate-limit step per message across the stall
        k = np.searchsorted(stamp, t1 - 5_000_000)
        assert abs(force[k] - force[k - 1]) <= 1000.0 * 1e-3 + 1e-9
    # degradation visible: WARN with the reason during the stalls' diagnostics periods
    warn = [msg for _, level, msg, _ in probe.diags if level == DiagnosticStatus.WARN]
    assert any('catch-up' in m for m in warn), warn
    assert any('skipped' in m for m in warn), warn
    # and after the last stall, no more skipped steps reported, and healthy again as before
    # it: on a 2-core host whose Stepper.step reference is 2.8 us, 28-41 of 50 steps of an
    # ordinary period ran as catch-up in about half the periods ('loop late', rightly WARN),
    # so OK is asked for where the periods before the first stall had it
    recovered = [(level, m) for t, level, m, _ in probe.diags if t > stalls[-1][1] + 200_000_000]
    assert len(recovered) >= 10 and not any('skipped' in m for _, m in recovered), recovered
    ordinary = [level for t, level, _, _ in probe.diags if t < stalls[0][0]]
    if DiagnosticStatus.OK in ordinary:
        assert DiagnosticStatus.OK in [level for level, _ in recovered], recovered


def test_cpu_hogs_on_every_core_do_not_make_the_model_drift(ros):
    proc, probe = _start(ros)
    hogs = []
    try:
        steps0 = float(probe.latest('steps'))
        t0 = time.monotonic()
        hogs = [
            subprocess.Popen([sys.executable, '-c', HOG, '2.0'])
            for _ in range(2 * (os.cpu_count() or 2))
        ]
        probe.run(2.5)
        for h in hogs:
            h.wait(timeout=10)
        probe.diags.clear()
        probe.run(0.3)
        lag_ms = probe.latest('model_lag_ms')
        steps = float(probe.latest('steps')) - steps0
        elapsed = time.monotonic() - t0
    finally:
        for h in hogs:
            if h.poll() is None:
                h.kill()
        stderr = _stop(proc)
    assert proc.returncode == 0, stderr
    assert float(probe.latest('resynced_steps')) == 0
    # model time follows the clock: steps ~ elapsed s x 1 kHz (diagnostics are <= 50 ms old)
    assert abs(steps - elapsed * 1000) < 120, (steps, elapsed)
    assert abs(lag_ms) < 50, lag_ms
    stamp = np.array([w[1] for w in probe.wrenches], dtype=np.int64)
    assert np.all(np.diff(stamp) > 0)
