"""Node processes end on SIGINT/SIGTERM from the main thread, and a hung teardown is bounded."""

import os
import signal
import subprocess
import sys
import time

import pytest
import rclpy

from tissue_sim_ros.nodes.common import shutdown


def test_sigint_and_sigterm_are_recorded_and_nothing_else():
    for signum in (signal.SIGINT, signal.SIGTERM):
        before = signal.getsignal(signum)
        previous = shutdown.init_with_main_thread_signals([])
        try:
            assert rclpy.ok() and not shutdown.requested()
            os.kill(os.getpid(), signum)
            end = time.monotonic() + 2.0
            while not shutdown.requested() and time.monotonic() < end:
                time.sleep(0.01)  # Python runs the handler between these bytecodes
            assert shutdown.requested(), signal.Signals(signum).name
            assert rclpy.ok()  # the handler did not call into rclpy: the spin loop does
        finally:
            shutdown.restore_signals(previous)
            rclpy.try_shutdown()
        assert signal.getsignal(signum) is before  # put back for whoever runs next


HELD_WHILE_BLOCKED = """
import os
import signal
import sys
import time
import rclpy
from tissue_sim_ros.nodes.common import shutdown

signum = getattr(signal, sys.argv[1])
signals = shutdown.init_with_signals_blocked([])
node = rclpy.create_node('held')  # the middleware's threads, started inside the block
os.kill(os.getpid(), signum)  # to the process: any thread that does not block it may take it
time.sleep(0.3)
print('before', shutdown.requested(), flush=True)
shutdown.accept_signals(signals)
end = time.monotonic() + 2.0
while not shutdown.requested() and time.monotonic() < end:
    time.sleep(0.01)
print('after', shutdown.requested(), flush=True)
node.destroy_node()
rclpy.try_shutdown()
"""


@pytest.mark.parametrize('signame', ['SIGINT', 'SIGTERM'])
def test_a_signal_sent_during_the_build_is_held_then_taken_once_accepted(signame):
    # a node process: a Ctrl-C while the node is being built is neither lost nor taken by a
    # middleware thread; the main thread takes it as soon as it accepts signals
    out = subprocess.run([sys.executable, '-c', HELD_WHILE_BLOCKED, signame],
                         capture_output=True, text=True, timeout=60)
    assert out.returncode == 0, out.stderr
    assert out.stdout.split() == ['before', 'False', 'after', 'True'], (out.stdout, out.stderr)


SIGNAL_MASKS = """
import os
import rclpy
from tissue_sim_ros.nodes.common import shutdown

signals = shutdown.init_with_signals_blocked([])
node = rclpy.create_node('masks')  # the middleware's threads for a node too
shutdown.accept_signals(signals)  # built: the main thread takes them
for tid in os.listdir('/proc/self/task'):
    with open(f'/proc/self/task/{tid}/comm') as f:
        name = f.read().strip()
    with open(f'/proc/self/task/{tid}/status') as f:
        blocked = next(int(l.split()[1], 16) for l in f if l.startswith('SigBlk'))
    print(name, int(tid) == os.getpid(), blocked & (1 << 1) > 0, blocked & (1 << 14) > 0)
node.destroy_node()
rclpy.try_shutdown()
"""


@pytest.mark.skipif(not sys.platform.startswith('linux'), reason='reads /proc')
def test_every_thread_blocks_sigint_and_sigterm_but_the_main_thread():
    # a signal the kernel gave one of the middleware's threads never reached Python's
    # handler: 2 of 29 SIGINTs lost under two CPU hogs (test below), 0 of 300 with the block
    out = subprocess.run([sys.executable, '-c', SIGNAL_MASKS], capture_output=True, text=True,
                         timeout=60, check=True).stdout.split('\n')
    threads = [line.split() for line in out if line.strip()]
    assert len(threads) >= 3, out  # the main thread and the middleware's
    for name, main, sigint_blocked, sigterm_blocked in threads:
        expected = 'False' if main == 'True' else 'True'
        assert (sigint_blocked, sigterm_blocked) == (expected, expected), (name, out)


def _interrupt_when_ready(code, ready_line, timeout_s):
    """Run ``code``; SIGINT it once it prints ``ready_line``: (exit code, stderr, seconds)."""
    proc = subprocess.Popen([sys.executable, '-c', code], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)
    try:
        assert proc.stdout.readline().strip() == ready_line, proc.stderr.read()
        t0 = time.monotonic()
        proc.send_signal(signal.SIGINT)
        _, err = proc.communicate(timeout=timeout_s)
    finally:
        if proc.poll() is None:
            proc.kill()
    return proc.returncode, err, time.monotonic() - t0


BUSY_IN_RCLPY = """
import rclpy
from tissue_sim_ros.nodes.common import shutdown

shutdown.init_with_main_thread_signals([])
print('ready', flush=True)
while not shutdown.requested():
    rclpy.ok()  # holds the context's lock most of the time
rclpy.try_shutdown()
"""


def test_a_signal_landing_inside_rclpy_code_does_not_deadlock():
    # A handler that called rclpy.try_shutdown() ran once inside Context.ok(), which holds
    # the context's lock, and waited for that lock for ever (a delay_node under load).
    # (and the signal is not lost: one of 50 was, with a CPU hog per core, before the
    # middleware's threads blocked it)
    for _ in range(5):
        rc, err, _ = _interrupt_when_ready(BUSY_IN_RCLPY, 'ready', timeout_s=20)
        assert rc == 0, err


HANGING_TEARDOWN = """
import time
import rclpy.node
from tissue_sim_ros.nodes.common import params, shutdown

shutdown.TEARDOWN_LIMIT_S = 1.5


class HangsOnDestroy(rclpy.node.Node):
    def __init__(self):
        super().__init__('hangs_on_destroy')
        self.timer = self.create_timer(0.05, self.once)

    def once(self):
        self.timer.cancel()
        print('spinning', flush=True)

    def destroy_node(self):
        time.sleep(60.0)  # a middleware call that never returns


raise SystemExit(params.run_node(HangsOnDestroy, 'hangs_on_destroy', args=[]))
"""


def test_a_hung_teardown_ends_the_process_with_every_stack_printed():
    rc, err, seconds = _interrupt_when_ready(HANGING_TEARDOWN, 'spinning', timeout_s=30)
    assert rc == 1, err
    assert 1.0 < seconds < 20.0
    assert 'Timeout' in err and 'destroy_node' in err, err


@pytest.mark.parametrize('signum', [signal.SIGINT, signal.SIGTERM])
def test_a_node_process_exits_0_on_sigint_and_sigterm(signum):
    proc = subprocess.Popen([sys.executable, '-m', 'tissue_sim_ros.nodes.delay_node',
                             '--ros-args', '-p', 'input_topic:=/a', '-p', 'output_topic:=/b'],
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    try:
        end = time.monotonic() + 60.0
        line = ''
        while '->' not in line and time.monotonic() < end:  # its start-up log line
            line = proc.stdout.readline()
        proc.send_signal(signum)
        out, _ = proc.communicate(timeout=20)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 0, out


SIGNAL_DURING_BUILD = """
import os, signal, time
import rclpy.node
from tissue_sim_ros.nodes.common import params


def make():
    os.kill(os.getpid(), signal.SIGINT)  # Ctrl-C while the node is being built
    time.sleep(0.2)
    return rclpy.node.Node('signalled_during_build')


raise SystemExit(params.run_node(make, 'signalled_during_build', args=[]))
"""


def test_ctrl_c_during_the_build_ends_the_node_right_after_it():
    t0 = time.monotonic()
    r = subprocess.run([sys.executable, '-c', SIGNAL_DURING_BUILD], capture_output=True,
                       text=True, timeout=60)
    assert r.returncode == 0, r.stderr
    assert 'Traceback' not in r.stderr
    assert time.monotonic() - t0 < 30.0  # it did not spin on until a timeout


def _thread_masks(pid):
    """(thread id, is the main thread, SIGINT blocked, SIGTERM blocked) per thread of ``pid``."""
    rows = []
    for tid in os.listdir(f'/proc/{pid}/task'):
        try:
            with open(f'/proc/{pid}/task/{tid}/status') as f:
                blocked = next(int(line.split()[1], 16) for line in f if line.startswith('SigBlk'))
        except (FileNotFoundError, ProcessLookupError):
            continue  # a thread that ended meanwhile
        rows.append((tid, int(tid) == pid, bool(blocked & (1 << 1)), bool(blocked & (1 << 14))))
    return rows


RUN_NODE_MAIN = """
import importlib
import os
import sys

module = importlib.import_module(sys.argv[1])
# the threads its imports started (numpy's BLAS workers): not the node's, not ours to mask
print('imported', *os.listdir('/proc/self/task'), file=sys.stderr, flush=True)
sys.argv = [sys.argv[1]]
sys.exit(module.main())
"""


@pytest.mark.skipif(not sys.platform.startswith('linux'), reason='reads /proc')
@pytest.mark.parametrize('node', ['tissue_force_node', 'delay_node', 'predictor_node'])
def test_a_running_node_takes_sigint_and_sigterm_in_its_main_thread_alone(node):
    # the node's main(), spinning: every thread started from rclpy.init on (middleware, loop,
    # release, the EventsExecutor's timers) blocks both signals, so only the main thread
    # takes Ctrl-C and the handler sees it; then it stops on SIGINT
    proc = subprocess.Popen([sys.executable, '-c', RUN_NODE_MAIN, f'tissue_sim_ros.nodes.{node}'],
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    try:
        imported = proc.stderr.readline().split()
        assert imported[:1] == ['imported'], imported
        first = proc.stderr.readline()
        assert f'[{node}]' in first, first  # its start-up line: built
        time.sleep(1.5)  # spinning, every thread of the spin started
        threads = [row for row in _thread_masks(proc.pid)
                   if row[1] or row[0] not in imported[1:]]
        proc.send_signal(signal.SIGINT)
        _, err = proc.communicate(timeout=20)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 0, first + err
    assert len(threads) >= 3, threads
    for tid, main, sigint_blocked, sigterm_blocked in threads:
        assert (sigint_blocked, sigterm_blocked) == (not main, not main), (tid, threads)
