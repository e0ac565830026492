"""The real-time loop runner and executor choice the three nodes share.

An executor timer at 1 kHz costs tens to hundreds of microseconds per call in Jazzy's
SingleThreadedExecutor (wait set rebuilt, a task per callback) and drifts late under load.
:class:`LoopRunner` instead runs the loop on a thread of its own with absolute deadlines
(``next += period``, never a relative sleep that accumulates), sleeps to ``spin_s`` before
each deadline and waits the rest in a short spin; the executor (EventsExecutor where the
installed rclpy has it) runs only subscriptions, services, parameters and diagnostics.
What the loop does when it is late is the caller's: the ForceLoop runs every step due on
the clock (catch-up, then resynchronisation), so the runner never bursts missed ticks.

Hand-over between callbacks and loop: each node guards its state with one lock, taken by
the callbacks to store an input and by the loop for one tick; no physics runs in callbacks.
"""

from __future__ import annotations

import os
import sys
import threading
import time
from typing import Callable

import rclpy
import rclpy.executors

EXECUTORS = ('auto', 'events', 'single')


def events_executor_class():
    """Return rclpy's EventsExecutor, or None where the installed rclpy has none."""
    try:
        from rclpy.experimental import EventsExecutor
    except ImportError:
        return None
    return EventsExecutor


def make_executor(kind: str, context=None):
    """Return the executor ``kind`` asks for: ``events``, ``single`` or ``auto``.

    ``auto`` is the EventsExecutor where the installed rclpy has it.

    Jazzy's EventsExecutor ignores callback groups and runs async callbacks only from rclpy
    7.1.11; the nodes use neither.
    """
    from tissue_sim_ros.errors import ConfigurationError

    if kind not in EXECUTORS:
        raise ConfigurationError(f"executor = {kind!r}; expected one of {', '.join(EXECUTORS)}")
    events = events_executor_class()
    if kind == 'events' and events is None:
        raise ConfigurationError('executor = events, but this rclpy has no EventsExecutor')
    if kind in ('auto', 'events') and events is not None:
        return events(context=context)
    return rclpy.executors.SingleThreadedExecutor(context=context)


def apply_thread_settings(realtime_priority: int, cpu_affinity,
                          warn: Callable[[str], None]) -> None:
    """Set SCHED_FIFO ``realtime_priority`` (0: off) and CPU affinity of the calling thread.

    Where the OS refuses, ``warn`` gets one line and the thread runs on unchanged.
    """
    if realtime_priority > 0:
        try:
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(int(realtime_priority)))
        except (OSError, AttributeError, ValueError) as exc:
            warn(f'realtime_priority {realtime_priority}: not permitted here ({exc}); running '
                 'with normal priority')
    cpus = [int(c) for c in cpu_affinity or ()]
    if cpus:
        try:
            os.sched_setaffinity(0, cpus)
        except (OSError, AttributeError, ValueError) as exc:
            warn(f'cpu_affinity {cpus}: refused ({exc}); running on any core')


class LoopRunner:
    """Call ``tick()`` every ``period_s`` on a thread of its own, at absolute deadlines.

    Parameters
    ----------
    period_s : float
        Loop period (s).
    tick : callable
        Called once per deadline; an exception is counted in ``errors``, passed to
        ``on_error`` and the loop keeps its clock.
    name : str
        Thread name.
    spin_s : float
        Sleep until this long before a deadline, then spin (s); 0 sleeps all the way.
    realtime_priority : int
        SCHED_FIFO priority of the loop thread (0: off).
    cpu_affinity : sequence of int
        Cores the loop thread may run on (empty: any).
    on_error, warn : callable
        Receive the exception of a failed tick, and one line when the OS refuses a setting.

    Attributes
    ----------
    ticks, overruns, errors : int
        Deadlines served; deadlines skipped because a tick ran past the next one; failed ticks.
    lateness_ns : int
        How late the running tick started after its deadline (ns): a caller can anchor its
        step grid on the deadlines rather than on one tick's wake-up time.
    """

    def __init__(self, period_s: float, tick: Callable[[], None], name: str, spin_s: float = 1e-4,
                 realtime_priority: int = 0, cpu_affinity=(),
                 on_error: Callable[[BaseException], None] = lambda exc: None,
                 warn: Callable[[str], None] = lambda msg: None) -> None:
        self.period_ns = max(1, round(period_s * 1e9))
        self.spin_ns = max(0, round(spin_s * 1e9))
        self._tick, self._on_error, self._warn = tick, on_error, warn
        self._priority, self._affinity = int(realtime_priority), tuple(cpu_affinity or ())
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name=name, daemon=True)
        self.ticks = self.overruns = self.errors = 0
        self.lateness_ns = 0  # of the tick running now, after its deadline

    def start(self) -> None:
        # the loop thread shares the GIL with the executor: let it take the GIL within
        # 100 us of a deadline (Python's default hand-over interval is 5 ms)
        sys.setswitchinterval(min(sys.getswitchinterval(), 1e-4))
        self._thread.start()

    def stop(self, timeout_s: float = 2.0) -> None:
        self._stop.set()
        if self._thread.is_alive() and self._thread is not threading.current_thread():
            self._thread.join(timeout_s)

    @property
    def running(self) -> bool:
        return self._thread.is_alive()

    def _run(self) -> None:
        apply_thread_settings(self._priority, self._affinity, self._warn)
        period = self.period_ns
        deadline = time.monotonic_ns() + period
        while not self._stop.is_set():
            wait = deadline - time.monotonic_ns()
            if wait > self.spin_ns:
                time.sleep((wait - self.spin_ns) * 1e-9)
            while time.monotonic_ns() < deadline:
                pass  # the last ~100 us: sleep wake-up latency is larger than that
            self.lateness_ns = time.monotonic_ns() - deadline
            try:
                self._tick()
            except Exception as exc:  # noqa: BLE001 - one failed tick must not stop the loop
                self.errors += 1
                self._on_error(exc)
            self.ticks += 1
            deadline += period
            late = time.monotonic_ns() - deadline
            if late >= 0:  # the tick ran past the next deadline: do not burst; the loop catches up
                skipped = late // period + 1
                self.overruns += skipped
                deadline += skipped * period
