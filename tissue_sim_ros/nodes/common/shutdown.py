"""Ctrl-C and SIGTERM for a node process: handled in the main thread, and a bounded teardown.

rclpy's own handlers shut the context down from a thread of theirs, while the main thread
spins and then destroys the node. Under load (five nodes started together on two cores,
all interrupted at once) that went wrong about once in fifty start-stop cycles: a SIGINT
left the node spinning, or the main thread span for good inside ``rcl_node_fini`` with the
GIL held. Here the signal only calls ``rclpy.try_shutdown()`` in the main thread, between
two of its own steps, and the teardown that follows is bounded by a watchdog that needs no
GIL (``faulthandler``): past the limit it prints every thread's stack and exits 1.
"""

from __future__ import annotations

import contextlib
import faulthandler
import signal
import sys
from typing import Iterator

import rclpy
from rclpy.signals import SignalHandlerOptions

# a node's teardown (loop thread joined within 2 s, entities destroyed) takes well under 1 s
TEARDOWN_LIMIT_S = 10.0


SIGNALS = (signal.SIGINT, signal.SIGTERM)


def init_with_main_thread_signals(args=None) -> dict:
    """``rclpy.init`` without rclpy's signal handlers; SIGINT/SIGTERM shut rclpy down.

    The handlers run in the main thread (Python delivers signals there, between bytecodes):
    a spin that returns at least every 0.1 s sees the shutdown within that time. Returns
    the handlers replaced, for :func:`restore_signals`.
    """
    rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
    return {signum: signal.signal(signum, _shut_down) for signum in SIGNALS}


def restore_signals(previous: dict) -> None:
    """Put back the handlers :func:`init_with_main_thread_signals` replaced."""
    for signum, handler in previous.items():
        signal.signal(signum, handler)


def _shut_down(signum, frame) -> None:
    rclpy.try_shutdown()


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
