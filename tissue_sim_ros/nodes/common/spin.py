"""Spinning an executor until a condition holds: for harnesses and tests, not for nodes."""

from __future__ import annotations

import time
from typing import Callable

from tissue_sim_ros.errors import TissueSimError


class GraphTimeout(TissueSimError, TimeoutError):
    """The ROS graph did not reach the awaited state in time."""


def spin_until(
    executor,
    condition: Callable[[], bool],
    timeout_s: float = 5.0,
    step_s: float = 0.001,
    what: str = '',
) -> bool:
    """Spin ``executor`` until ``condition()`` is true or ``timeout_s`` (s) has passed.

    Returns whether the condition holds; with ``what`` given, a timeout raises
    :class:`GraphTimeout` naming it instead.
    """
    end = time.monotonic() + timeout_s
    while not condition() and time.monotonic() < end:
        executor.spin_once(timeout_sec=step_s)
    held = bool(condition())
    if not held and what:
        raise GraphTimeout(f'timed out after {timeout_s:g} s waiting for {what}')
    return held
