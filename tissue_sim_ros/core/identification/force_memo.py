"""The tissue force of recent kernel runs, kept so an identical run is not repeated.

A fit asks the kernel for the same force history again and again: every Jacobian column
that moves only a wrapper parameter (a sensor's time constant, a bias, a lateral
tension) leaves the kernel's inputs unchanged, and a fit's statistics, its held-out
folds and the next stage's first evaluation repeat points already run, often on an
equal copy of the data (a fold, a stage's own experiments). Measured on two serial
(workers=1) 1 kHz diagnoses: a third of the kernel runs were repeats (2 537 of 7 500 on a
lateral-tension cell, 5 772 of 17 468 on a sensor-lag cell). With worker processes each
has a memo of its own, and few repeats cross between them (0.7 % of the samples of a
2-worker diagnosis had been run in another process).

A kernel run is a pure function of its inputs (parameter vector, kernel family, time and
depth arrays, largest step), so a repeat returns exactly the force the kernel would give:
fits are bit for bit what they were without the memo. A run is found by its parameter
vector and a sparse sample of its arrays, and trusted only when its time and depth arrays
equal the kept ones in full (hashing every array instead cost 8 s of a 36 s diagnosis with
2 workers: most depth arrays are a new contiguous copy each run). An entry holds the
family and the arrays it was run on, so their ids are not reused while it lives; the
arrays must not change in place once passed (experiments are immutable records; a
wrapper's shifted depth is a new array).

A run that is not a repeat may still follow one: a Jacobian column moves one parameter
from the point the optimiser evaluated just before. Where that moves only the damper, the
equilibrium part or one branch of the two, the memo replays the recorded run
(kernels.replay_history): while the surface stays at the tool, the branches the change
does not touch go through the recorded states, so only the others are integrated, and
the force is still bit for bit the kernel's. Measured on the kernels alone (1 kHz ramps,
two exponential branches): a column on the equilibrium part costs 36 % of a run, on one
branch 55-64 %; recording a run costs 5 % more (20 % on a coarse stage's data). Of the
kernel runs of a serial 1 kHz sensor-lag diagnosis, 16 740 of 26 263 moved one branch and
5 980 the equilibrium part only.
"""

from __future__ import annotations

from collections import OrderedDict
import os
import threading
import weakref

import numpy as np

from tissue_sim_ros.core.mechanics import kernels


__all__ = ['ForceMemo', 'FORCE_MEMO', 'MEMO_BYTES', 'BASE_BYTES', 'changed_branches']

# What one process keeps (bytes of force, time and depth arrays): about 28 points of a
# 100 000-sample data set of four experiments. Measured on serial diagnoses (2026-12-25),
# the share of kernel runs answered at 4 / 16 / 64 / 256 MB: 0.301 / 0.316 / 0.326 / 0.334
# on a 64 644-sample cell, 0.029 / 0.030 / 0.047 on a 98 574-sample one, so 64 MB is
# where the larger data stop losing hits; the few processes of a 2-core machine (xdist
# workers, their forked pools) hold well under a GB.
MEMO_BYTES = 64 * 2**20
# Samples of each array in a run's key; only a full comparison trusts a hit. Measured on
# three serial diagnoses: of 5 750, 10 105 and 9 128 full comparisons, 66, 0 and 66 found
# arrays the key had not told apart (each costs one run the memo could not answer).
KEY_SAMPLES = 64
# What one process keeps of recorded runs' branch states (bytes), for replays: a
# 100 000-step run of two branches records 3.2 MB, so this holds the last few, and a
# Jacobian's columns follow the point they are taken at (scipy evaluates it first).
BASE_BYTES = 32 * 2**20
# Recorded runs kept per data set (arrays and step): a Jacobian's columns follow the point
# they are taken at, the run before them. Measured on two serial diagnoses (2026-12-25):
# the run followed was the most recent one for 14 504 and 22 797 replays, the one before
# it for 434 and 913, never an older one; 4 leaves room for a solve that interleaves.
BASES_PER_DATA = 4


class ForceMemo:
    """A least-recently-used store of kernel force histories, bounded in bytes.

    Parameters
    ----------
    max_bytes : int
        The most bytes kept, counting each run's force, time and depth arrays; 0 keeps
        none (every run is integrated).
    """

    def __init__(self, max_bytes: int = MEMO_BYTES, base_bytes: int = BASE_BYTES) -> None:
        self.max_bytes = int(max_bytes)
        self.base_bytes = int(base_bytes)
        self._entries: OrderedDict = OrderedDict()
        self._bytes = 0
        self._bases: OrderedDict = OrderedDict()
        self._base_bytes_used = 0
        self._lock = threading.Lock()
        #: runs answered from the memo and runs integrated, since creation or clear();
        #: ``replays``: the integrated runs that followed a recorded one (replay_history)
        self.hits = self.misses = self.replays = 0
        if hasattr(os, 'register_at_fork'):
            # a fork (a worker pool) waits until no thread is inside the memo, so the child
            # gets a consistent memo and a free lock (as the logging module does)
            ref = weakref.ref(self)
            os.register_at_fork(before=lambda: _call(ref, 'acquire'),
                                after_in_parent=lambda: _call(ref, 'release'),
                                after_in_child=lambda: _call(ref, 'release'))

    def clear(self) -> None:
        """Forget every run (and the counts)."""
        with self._lock:
            self._entries.clear()
            self._bytes = 0
            self._bases.clear()
            self._base_bytes_used = 0
            self.hits = self.misses = self.replays = 0

    def force(self, family, p: np.ndarray, time_s: np.ndarray, depth_m: np.ndarray,
              max_step_s: float) -> np.ndarray:
        """Return the tissue's force history in N, as the family's kernel gives it here.

        Parameters
        ----------
        family : kernel family
            The compiled kernels (kernels.py, or element_laws.py's family for user laws).
        p : ndarray
            The compiled parameter vector.
        time_s, depth_m : ndarray
            Sample times (s) and tool depth (m) there (depth C-contiguous float); neither
            may change in place afterwards.
        max_step_s : float
            The kernel's largest step (s).

        Returns
        -------
        ndarray
            A new array the caller may change: the memo keeps its own copy.
        """
        if self.max_bytes <= 0:
            return self._run(family, p, time_s, depth_m, max_step_s)
        key = (id(family), float(max_step_s), p.tobytes(), _sample(time_s), _sample(depth_m))
        with self._lock:
            entry = self._entries.get(key)
            if entry is not None:
                fam, t_kept, depth_kept, f_kept = entry
                if (fam is family and (t_kept is time_s or np.array_equal(t_kept, time_s))
                        and (depth_kept is depth_m or np.array_equal(depth_kept, depth_m))):
                    self._entries.move_to_end(key)
                    self.hits += 1
                    return f_kept.copy()
        f = self._integrate(family, p, time_s, depth_m, max_step_s, key)
        # counted in full even where an array is shared with the data or another entry
        size = f.nbytes + time_s.nbytes + depth_m.nbytes
        with self._lock:
            self.misses += 1
            if size <= self.max_bytes:
                old = self._entries.pop(key, None)
                if old is not None:
                    self._bytes -= _size_of(old)
                self._entries[key] = (family, time_s, depth_m, f.copy())
                self._bytes += size
                while self._bytes > self.max_bytes:
                    _, gone = self._entries.popitem(last=False)
                    self._bytes -= _size_of(gone)
        return f

    def _integrate(self, family, p, time_s, depth_m, max_step_s, key) -> np.ndarray:
        """Integrate a run: replayed from a recorded one where one fits, else recorded.

        A recorded run on the same arrays whose parameters differ only where
        replay_history allows (``changed_branches``) gives this run's force with only the
        changed branches integrated, bit for bit; a run that follows none is recorded,
        so the Jacobian columns taken at it (each moves one parameter) can follow it.
        """
        if self.base_bytes <= 0:
            return self._run(family, p, time_s, depth_m, max_step_s)
        data_key = key[:2] + key[3:]
        found = None
        with self._lock:
            # the most recent first: a column follows the point evaluated just before it
            for base in reversed(self._bases.get(data_key, ())):
                changed = changed_branches(base[1], p)
                if (changed is not None and base[0] is family and _same(base[2], time_s)
                        and _same(base[3], depth_m)):
                    found = (base, changed)
                    break
            if found is not None:
                self._bases.move_to_end(data_key)
                self.replays += 1
        f = np.empty(time_s.size)
        if found is not None:
            (_, _, _, _, d_steps, e_steps, contact_steps), changed = found
            family.replay_history(p, time_s, depth_m, max_step_s, changed, d_steps, e_steps,
                                  contact_steps, f)
            return f
        steps = int(family.history_steps(time_s, max_step_s))
        nb = int(p[1])
        d_steps, e_steps = np.empty((steps, nb)), np.empty((steps, nb))
        contact_steps = np.empty(steps)
        family.simulate_history_recorded(p, time_s, depth_m, max_step_s, f, d_steps, e_steps,
                                         contact_steps)
        base = (family, p.copy(), time_s, depth_m, d_steps, e_steps, contact_steps)
        if _base_size(base) <= self.base_bytes:
            with self._lock:
                kept = self._bases.setdefault(data_key, [])
                self._bases.move_to_end(data_key)
                kept.append(base)
                self._base_bytes_used += _base_size(base)
                if len(kept) > BASES_PER_DATA:
                    self._base_bytes_used -= _base_size(kept.pop(0))
                while self._base_bytes_used > self.base_bytes:
                    oldest = next(iter(self._bases))
                    self._base_bytes_used -= _base_size(self._bases[oldest].pop(0))
                    if not self._bases[oldest]:
                        del self._bases[oldest]
        return f

    @staticmethod
    def _run(family, p, time_s, depth_m, max_step_s) -> np.ndarray:
        f = np.empty(time_s.size)
        surface = np.empty(time_s.size)
        contact = np.empty(time_s.size)
        family.simulate_history(p, time_s, depth_m, max_step_s, f, surface, contact)
        return f


def _sample(a: np.ndarray) -> bytes:
    """Return the bytes of KEY_SAMPLES evenly spaced samples of ``a`` and its last one."""
    stride = max(1, a.size // KEY_SAMPLES)
    return a[::stride].tobytes() + a[-1:].tobytes()


def changed_branches(p_recorded: np.ndarray, p: np.ndarray) -> np.ndarray | None:
    """Return the branches a run of ``p`` must integrate to follow a recorded run, or None.

    Parameters
    ----------
    p_recorded, p : ndarray
        Compiled parameter vectors (kernels.py's layout) of the recorded run and this one.

    Returns
    -------
    ndarray of bool or None
        One flag per Maxwell branch: True where any of its parameters (k, kappa, b, n)
        differ. None where replay_history cannot follow the recorded run (another layout:
        element counts or bonding differ) or gains nothing (every branch changed).
    """
    if p.size != p_recorded.size or p.size < kernels.P_HEAD:
        return None
    # as Python floats: a dozen numpy operations on a 16-entry vector cost more than the
    # comparison (5 s of a 59 s serial diagnosis, called once per base tried)
    a, b = p.tolist(), p_recorded.tolist()
    if a[0] != b[0] or a[1] != b[1] or a[3] != b[3]:
        return None
    ne, nb = int(a[0]), int(a[1])
    start = kernels.P_HEAD + 3 * ne
    changed = [False] * nb
    for i in range(4 * nb):
        if a[start + i] != b[start + i]:
            changed[i % nb] = True
    if nb == 0 or all(changed):
        return None
    return np.array(changed, dtype=np.bool_)


def _same(kept: np.ndarray, given: np.ndarray) -> bool:
    return kept is given or np.array_equal(kept, given)


def _base_size(base) -> int:
    return base[4].nbytes + base[5].nbytes + base[6].nbytes


def _size_of(entry) -> int:
    return entry[1].nbytes + entry[2].nbytes + entry[3].nbytes


def _call(ref, what: str) -> None:
    memo = ref()
    if memo is not None:
        getattr(memo._lock, what)()


#: the process's memo, used by every BuiltModel.simulate (effects.py)
FORCE_MEMO = ForceMemo()
