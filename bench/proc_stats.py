"""Helpers of the node benchmarks.

Where an executable is, and what a process uses (Linux /proc).
"""

from __future__ import annotations

import os
import shutil
import sys


CLK_TCK = os.sysconf('SC_CLK_TCK')


def exe(name: str, module: str) -> list[str]:
    """Command for a console script, or ``python -m module`` when it is not on PATH."""
    path = shutil.which(name)
    return [path] if path else [sys.executable, '-m', module]


def cpu_s(pid: int) -> float:
    """User + system CPU time (s) the process has used."""
    with open(f'/proc/{pid}/stat', encoding='ascii') as fh:
        fields = fh.read().rsplit(')', 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / CLK_TCK


def rss_mb(pid: int) -> float:
    """Resident set size (MB)."""
    with open(f'/proc/{pid}/status', encoding='ascii') as fh:
        for line in fh:
            if line.startswith('VmRSS:'):
                return int(line.split()[1]) / 1024.0
    return float('nan')


def thread_cpu_s(pid: int) -> dict[str, float]:
    """CPU time (s) per thread name of the process (threads of one name summed).

    Python threads carry the names the nodes give them only on the Python side; the OS name
    (``comm``) of a Python thread is the interpreter's, so the loop threads show as
    ``python``/the script name and DDS threads under their own names (e.g. ``dds.*``,
    ``FastDDS``-prefixed ones).
    """
    out: dict[str, float] = {}
    for tid in os.listdir(f'/proc/{pid}/task'):
        try:
            with open(f'/proc/{pid}/task/{tid}/stat', encoding='ascii') as fh:
                text = fh.read()
        except OSError:
            continue  # the thread ended
        name = text[text.index('(') + 1:text.rindex(')')]
        fields = text.rsplit(')', 1)[1].split()
        out[name] = out.get(name, 0.0) + (int(fields[11]) + int(fields[12])) / CLK_TCK
    return out
