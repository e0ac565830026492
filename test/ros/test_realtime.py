"""The loop runners: absolute deadlines, failures survived, wake-ups, clear errors."""

from __future__ import annotations

import threading
import time

import pytest

from tissue_sim_ros.errors import ConfigurationError
from tissue_sim_ros.nodes.common.realtime import (
    cpu_list,
    DeadlineRunner,
    LoopRunner,
    make_executor,
    runner_options,
)

# deadlines timed to the millisecond: alone, after the parallel phase
pytestmark = pytest.mark.serial


def _run_for(runner, seconds: float) -> None:
    runner.start()
    try:
        time.sleep(seconds)
    finally:
        runner.stop()
    assert not runner.running


def test_loop_runner_keeps_absolute_deadlines_and_survives_failing_ticks():
    starts, deadlines = [], []

    def tick():
        starts.append(time.monotonic_ns())
        deadlines.append(runner.deadline_ns)
        if len(starts) % 50 == 0:
            raise RuntimeError('injected')  # the loop must keep its clock
        time.sleep(0.0005 if len(starts) % 7 else 0.0)  # half a period of work, now and then none

    failures = []
    runner = LoopRunner(0.002, tick, 'test-loop', on_error=failures.append)
    _run_for(runner, 1.0)
    assert runner.errors == len(failures) >= 5
    assert all(isinstance(f, RuntimeError) for f in failures)
    # absolute deadlines: every deadline on the grid of the first (no drift), never early,
    # and every grid point either served or counted as skipped (nothing lost unnoticed)
    period = 2_000_000
    assert all((d - deadlines[0]) % period == 0 for d in deadlines)
    assert all(s >= d for s, d in zip(starts, deadlines))
    # (skips counted after the last recorded tick, before stop, may add a few)
    assert 0 <= len(starts) - 1 + runner.overruns - (deadlines[-1] - deadlines[0]) // period <= 5
    # it keeps pace with the clock: the last tick served a deadline of the last few periods
    assert starts[-1] - deadlines[-1] < 10 * period
    # the work is half a period: mostly on time. Counted per tick, not by skipped deadlines:
    # one stall of the VM of 110 ms skips 55 deadlines at once (a CI host: 55 of 443), and
    # that is the loop catching up as it should, not ticks running late
    on_time = sum(s - d < period for s, d in zip(starts, deadlines))
    assert on_time >= 0.9 * len(starts), (on_time, len(starts), runner.overruns)


def test_loop_runner_does_not_burst_after_an_overrun():
    starts, deadlines = [], []

    def tick():
        starts.append(time.monotonic_ns())
        deadlines.append(runner.deadline_ns)
        if len(starts) == 5:
            time.sleep(0.05)  # 25 periods lost

    runner = LoopRunner(0.002, tick, 'test-overrun')
    _run_for(runner, 0.3)
    assert runner.overruns >= 20
    # the missed deadlines are skipped, not run back to back: the tick after the overrun
    # serves a deadline after the overrun ended; every grid point is served or counted
    period = 2_000_000
    assert deadlines[5] >= starts[4] + 50_000_000 - period
    assert all((b - a) % period == 0 for a, b in zip(deadlines, deadlines[1:]))
    assert (deadlines[5] - deadlines[4]) // period >= 25
    assert 0 <= len(starts) - 1 + runner.overruns - (deadlines[-1] - deadlines[0]) // period <= 5
    assert len(starts) <= 0.3 / 0.002 - 20  # no burst of the 25 lost ticks


def test_deadline_runner_serves_each_deadline_and_wakes_for_an_earlier_one():
    lock = threading.Lock()
    due: list[int] = []
    served: list[tuple[int, int]] = []

    def next_deadline():
        with lock:
            return min(due) if due else None

    def tick():
        now = time.monotonic_ns()
        with lock:
            for d in [d for d in due if d <= now]:
                due.remove(d)
                served.append((d, now))

    runner = DeadlineRunner(next_deadline, tick, 'test-deadline', idle_s=0.05)
    runner.start()
    try:
        t0 = time.monotonic_ns()
        with lock:
            due.append(t0 + 300_000_000)  # far: the runner sleeps towards it
        runner.wake()
        time.sleep(0.02)
        with lock:
            due.append(t0 + 60_000_000)  # earlier: must be served first, on time
        runner.wake()
        time.sleep(0.4)
    finally:
        runner.stop()
    assert [d for d, _ in served] == [t0 + 60_000_000, t0 + 300_000_000]
    assert all(now >= d for d, now in served)
    assert all(now - d < 20_000_000 for d, now in served)


def test_runner_stops_promptly_while_idle():
    runner = DeadlineRunner(lambda: None, lambda: None, 'test-idle', idle_s=10.0)
    runner.start()
    t = time.monotonic()
    runner.stop()
    assert not runner.running and time.monotonic() - t < 1.0


def test_refused_realtime_priority_warns_once_and_runs_on():
    warnings: list[str] = []
    ticks = []
    # priority 99 without CAP_SYS_NICE is refused; as root it is granted and there is nothing
    # to warn: both must leave a running loop
    runner = LoopRunner(0.002, lambda: ticks.append(1), 'test-rt', realtime_priority=99,
                        cpu_affinity=[10_000], warn=warnings.append)
    _run_for(runner, 0.1)
    assert ticks
    assert any('cpu_affinity' in w for w in warnings)  # no core 10000 on any machine here
    assert len(warnings) <= 2


def test_loop_options_give_clear_errors():
    assert cpu_list('0, 1') == [0, 1] and cpu_list('') == []
    with pytest.raises(ConfigurationError, match="cpu_affinity = 'a,b'"):
        cpu_list('a,b')
    opts = runner_options({'loop_spin_s': 1e-4, 'realtime_priority': 0, 'cpu_affinity': '1'},
                          print)
    assert opts['cpu_affinity'] == [1] and opts['spin_s'] == 1e-4
    with pytest.raises(ConfigurationError, match='executor'):
        make_executor('fast')


def test_an_overrun_shorter_than_a_period_skips_exactly_one_deadline():
    """A tick 1.5 periods long: one deadline skipped and counted, the next tick on the grid.

    Independent figure: with a 60 ms period and one 90 ms tick, the deadline after the long
    tick lies 30 ms in the past when it ends, the one after it 30 ms ahead (margins of half a
    period either way for scheduling noise).
    """
    starts, deadlines = [], []

    def tick():
        starts.append(time.monotonic_ns())
        deadlines.append(runner.deadline_ns)
        if len(starts) == 2:
            time.sleep(0.09)

    runner = LoopRunner(0.06, tick, 'test-short-overrun')
    _run_for(runner, 0.45)
    period = 60_000_000
    assert len(starts) >= 4
    assert runner.overruns == 1
    assert deadlines[2] - deadlines[1] == 2 * period  # the grid point inside the tick: skipped
    assert all(b - a == period for a, b in zip(deadlines[2:], deadlines[3:]))
    assert starts[2] >= deadlines[2]  # not run at once, late, when the long tick ended
