"""Ctrl-C and SIGTERM for a node process: seen by the main thread, and a bounded teardown.

rclpy's own handlers shut the context down from a thread of theirs, while the main thread
spins and then destroys the node. Under load (the README graph's five nodes started and
interrupted together with two CPU hogs on two cores) that went wrong 3 times in 161
cycles: a SIGINT left the node spinning, or the main thread span for good inside
``rcl_node_fini`` with the GIL held. Here the signal handler only records the request; the
spin loop, which returns at least every 0.1 s, sees it and shuts rclpy down itself. (The
handler must not call into rclpy: Python runs it between any two bytecodes of the main
thread, possibly inside ``Context.ok()`` holding the context's lock, and ``try_shutdown``
then waits for that lock for ever: seen once.) The teardown that follows is bounded by a
watchdog that needs no GIL (``faulthandler``): past the limit it prints every thread's
stack and exits 1. In 264 cycles of the same stress with this module: no hang for good,
one ``rcl_node_fini`` spin ended by the watchdog, and 2 SIGINTs lost by the last-started
node just after its start-up.

Those lost signals: a process-directed signal goes to any thread that does not block it,
and one that went to a thread the middleware started never reached Python's handler (a
process spinning in ``rclpy.ok()`` under two CPU hogs lost 2 of 29 SIGINTs; with the
signals blocked while rclpy started its threads, 0 of 300). So SIGINT and SIGTERM are
blocked from before ``rclpy.init`` until the node is built (every thread started in
between inherits the block), and then accepted by the main thread alone
(:func:`accept_signals`). (A thread of our own taking them with ``sigtimedwait`` was tried
first: with it, a SIGSTOP'd node in the starvation test no longer saw its stalls, for a
reason not found.)
"""

from __future__ import annotations

import contextlib
import faulthandler
import signal
import sys
import threading
from typing import Iterator

import rclpy
from rclpy.signals import SignalHandlerOptions

# a node's teardown (loop thread joined within 2 s, entities destroyed) takes well under 1 s
TEARDOWN_LIMIT_S = 10.0
SIGNALS = (signal.SIGINT, signal.SIGTERM)
_requested = threading.Event()  # set by the handler; read by the spin loop


def init_with_signals_blocked(args=None) -> dict:
    """``rclpy.init`` without rclpy's signal handlers, SIGINT/SIGTERM blocked until accepted.

    What a node process calls: the signals are blocked in the calling thread first, so
    every thread rclpy, the middleware and the node start inherits the block; call
    :func:`accept_signals` once the node is built, and the main thread alone takes them
    from there (a signal that came in between is taken then). They set :func:`requested`.
    Returns what it replaced, for :func:`accept_signals` and :func:`restore_signals`.
    """
    _requested.clear()
    old_mask = signal.pthread_sigmask(signal.SIG_BLOCK, SIGNALS)
    try:
        rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
    except BaseException:
        signal.pthread_sigmask(signal.SIG_SETMASK, old_mask)
        raise
    handlers = {signum: signal.signal(signum, _record_request) for signum in SIGNALS}
    return {'handlers': handlers, 'mask': old_mask}


def init_with_main_thread_signals(args=None) -> dict:
    """``rclpy.init`` without rclpy's signal handlers; SIGINT/SIGTERM set :func:`requested`.

    The signals are taken from the start (:func:`init_with_signals_blocked`, then
    :func:`accept_signals`). Threads started after this call do not block them, so a
    process whose middleware starts threads later (it builds a node) should call
    :func:`init_with_signals_blocked` instead, as :func:`~.params.run_node` does. Returns
    what it replaced, for :func:`restore_signals`.
    """
    previous = init_with_signals_blocked(args)
    accept_signals(previous)
    return previous


def accept_signals(previous: dict) -> None:
    """Let the calling (main) thread take SIGINT and SIGTERM; the other threads block them."""
    signal.pthread_sigmask(signal.SIG_SETMASK, previous['mask'])


def requested() -> bool:
    """Whether SIGINT or SIGTERM came since the last ``init_with_*`` call of this module."""
    return _requested.is_set()


def restore_signals(previous: dict) -> None:
    """Put back what an ``init_with_*`` call of this module replaced (handlers, mask)."""
    for signum, handler in previous['handlers'].items():
        signal.signal(signum, handler)
    signal.pthread_sigmask(signal.SIG_SETMASK, previous['mask'])


def _record_request(signum, frame) -> None:
    _requested.set()  # nothing else: see the module docstring


@contextlib.contextmanager
def bounded_teardown(limit_s: float | None = None) -> Iterator[None]:
    """Exit 1 with every thread's stack on stderr if the enclosed teardown outlasts limit_s.

    faulthandler's watchdog is a C thread: it fires even while a hung C call holds the
    GIL. Its report starts ``Timeout (h:mm:ss)!``. ``limit_s`` defaults to
    ``TEARDOWN_LIMIT_S`` (s).
    """
    limit_s = TEARDOWN_LIMIT_S if limit_s is None else limit_s
    faulthandler.dump_traceback_later(limit_s, exit=True, file=sys.stderr)
    try:
        yield
    finally:
        faulthandler.cancel_dump_traceback_later()
