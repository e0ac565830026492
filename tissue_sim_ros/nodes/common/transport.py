"""The middleware transport of a link process: UDP, where Fast DDS would use shared memory.

``delay_node`` is a network link, and on one host Fast DDS (ROS 2 Jazzy's default
middleware) carries its traffic over shared memory. Once, about 3 s after a subscriber's
process starts (at its participant's first periodic announcement: with a 1 s announcement
period in that process the event moved to ~1 s), Fast DDS loses the samples written in a
window of 14-136 ms; the reliable reader then holds every later sample until the writer's
next heartbeat, 0.18-0.33 s on, and receives them all at once, and a depth-10 subscriber
keeps about 1 in 25 of them. (Fast DDS's shared-memory listener, for one, sleeps up to a
third of its port's 1 s health-check timeout when a wake-up is missed:
``SharedMemGlobal::Port``, 2.14.) Where inside Fast DDS the samples go was not found.

Measured (2-core host, a depth-10 receiver in a process of its own, the middleware's own
source and reception timestamps and sequence numbers; runs whose link streams across that
moment):

- the default discovery range (``ROS_AUTOMATIC_DISCOVERY_RANGE`` unset), the ``space``
  preset at 1 kHz under two CPU hogs: with the default transports 5 of 30 runs lost 151-256
  messages so; with the ``delay_node`` process on UDPv4 alone 0 of 30 (no sample over
  6.4 ms late in the middleware);
- ``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST`` (as the test suite runs), a 150 ms link at
  1 kHz: 2 of 8 runs with the default transports and 3 of 6 over UDPv4 lost 230-305;
  there the transport does not help, and a link measured from 4 s after the subscriber
  started lost none (0 of 6);
- the process's CPU time for a 50 ms link at 1 kHz, alternating: 3.63-4.34 s with shared
  memory, 3.59-4.30 s over UDP (no difference).

So a ``delay_node`` asks Fast DDS for UDPv4 only, unless the user has configured Fast DDS's
transports themselves (an environment variable or a profiles file); it says which in its
start-up line and in ``/diagnostics`` (``transport``). ``FASTDDS_BUILTIN_TRANSPORTS=DEFAULT``
gives the shared memory back. Other middlewares are left as they are. This module needs no
rclpy: it runs before ``rclpy.init``, which is when Fast DDS reads the variable.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import MutableMapping

# the ROS 2 middlewares built on Fast DDS; an unset RMW_IMPLEMENTATION means the first
FASTDDS_RMWS = ('rmw_fastrtps_cpp', 'rmw_fastrtps_dynamic_cpp')
# how a user chooses Fast DDS's transports: these variables, or a profiles file that Fast
# DDS loads from the working directory by name
FASTDDS_TRANSPORT_VARIABLES = (
    'FASTDDS_BUILTIN_TRANSPORTS', 'FASTDDS_DEFAULT_PROFILES_FILE',
    'FASTRTPS_DEFAULT_PROFILES_FILE')
FASTDDS_PROFILE_FILES = ('DEFAULT_FASTDDS_PROFILES.xml', 'DEFAULT_FASTRTPS_PROFILES.xml')
LINK_TRANSPORT = 'UDPv4'


def link_transport(environ: dict, cwd: Path) -> tuple[dict[str, str], str]:
    """Return what a link process should set before ``rclpy.init``, and what holds then.

    Parameters
    ----------
    environ : mapping
        The process's environment (not changed).
    cwd : Path
        The working directory, where Fast DDS looks for its default profiles file.

    Returns
    -------
    updates : dict
        ``{'FASTDDS_BUILTIN_TRANSPORTS': 'UDPv4'}`` where the choice is ours, else empty.
    summary : str
        One line for the start-up log and ``/diagnostics``: the transport and who chose it.
    """
    rmw = environ.get('RMW_IMPLEMENTATION') or FASTDDS_RMWS[0]
    if rmw not in FASTDDS_RMWS:
        return {}, f'{rmw}: its own transports'
    for name in FASTDDS_TRANSPORT_VARIABLES:
        if environ.get(name):
            return {}, f'Fast DDS: as {name}={environ[name]} sets'
    for name in FASTDDS_PROFILE_FILES:
        if (cwd / name).is_file():
            return {}, f'Fast DDS: as ./{name} sets'
    return ({'FASTDDS_BUILTIN_TRANSPORTS': LINK_TRANSPORT},
            f'Fast DDS over {LINK_TRANSPORT} only (the link default: over shared memory ~0.25 s'
            ' of a stream was lost once when a subscriber started; FASTDDS_BUILTIN_TRANSPORTS'
            ' chooses)')


def use_link_transport(environ: MutableMapping[str, str] | None = None,
                       cwd: Path | None = None) -> str:
    """Apply :func:`link_transport` to ``environ`` (default ``os.environ``); its summary."""
    environ = os.environ if environ is None else environ
    updates, summary = link_transport(dict(environ), Path.cwd() if cwd is None else cwd)
    environ.update(updates)
    return summary
