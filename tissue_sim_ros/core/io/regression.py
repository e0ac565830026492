"""Turn a live recording into a regression case beside the golden bags.

A field bag (``tissue-sim record`` on a user's rig) that has the node's per-step record
replays exactly (core.io.replay, record mode). :func:`case_from_bag` checks that, keeps
what replay needs (the record and the loop events, which hold the model's and the output
force of every step; optionally a span of it),
writes it as a small zstd MCAP bag with the same configuration, and checks that the copy
replays exactly and that a 1 % change of each model constant fails it.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
import shutil

import numpy as np

from tissue_sim_ros.core.io.bag_read import BagError, BagReader
from tissue_sim_ros.core.io.bag_write import BagWriter
from tissue_sim_ros.core.io.replay import (
    LOOP_EVENTS_TOPIC, read_step_record, replay_bag, STEPS_TOPIC)
from tissue_sim_ros.core.runtime import step_record


__all__ = ['RegressionCase', 'case_from_bag', 'SENSITIVE_PARAMETERS']

#: the constants a regression case must notice a 1 % change of
SENSITIVE_PARAMETERS = ('k0', 'k1', 'kappa0', 'kappa1', 'b1')
KEPT_TOPICS = (STEPS_TOPIC, LOOP_EVENTS_TOPIC)


@dataclass
class RegressionCase:
    """A written case: where, how big, and what its checks gave.

    Attributes
    ----------
    path : Path
        The case's bag directory.
    size_bytes : int
        Its MCAP files' size.
    steps : int
        Model steps it replays.
    max_abs_N : float
        Replay difference of the copy (0.0: exact).
    perturbed_max_abs_N : dict
        Replay difference with each :data:`SENSITIVE_PARAMETERS` entry changed by 1 % (N).
    """

    path: Path
    size_bytes: int
    steps: int
    max_abs_N: float
    perturbed_max_abs_N: dict

    def summary(self) -> str:
        worst = min(self.perturbed_max_abs_N.values(), default=float('nan'))
        return (f'{self.path}: {self.steps} model steps, {self.size_bytes / 1024:.1f} kB, '
                f'replays with max |diff| {self.max_abs_N:.3g} N; the least noticed 1 % '
                f'change moves it by {worst:.3g} N')


def _span_start_step(record, span_s: float | None, start_s: float = 0.0) -> tuple[int, int]:
    """Return the first and last step kept.

    From the first replayable snapshot at or after ``start_s`` of model time (s),
    ``span_s`` long.
    """
    steps = record.rows[:, 0].astype(np.int64)
    step_s = next(e['step_s'] for e in record.events if e['kind'] == 'state')
    snaps = sorted(e['after_step'] for e in record.events
                   if e['kind'] == 'state' and 'engine_state' in e)
    first = next((s for s in snaps if s * step_s >= start_s - 1e-9 and np.any(steps == s + 1)),
                 None)
    if first is None:
        raise BagError(f'no state snapshot at or after {start_s:g} s before a recorded step: '
                       'not replayable exactly from there')
    last = int(steps.max()) if span_s is None else first + max(1, round(span_s / step_s))
    return first, last


def case_from_bag(bag: str | Path, out_dir: str | Path, name: str,
                  span_s: float | None = None, start_s: float = 0.0,
                  tolerance_N: float = 1e-9, overwrite: bool = False) -> RegressionCase:
    """Write the regression case ``out_dir/name`` from the live bag ``bag``.

    Parameters
    ----------
    bag : str or Path
        A bag with the node's per-step record (``tissue-sim record``'s default topics).
    out_dir, name : str or Path, str
        Where the case goes (e.g. ``test/data/golden``) and its name.
    span_s : float, optional
        Keep only this much model time from the first snapshot on (s), for a small case.
    start_s : float
        Start at the first state snapshot at or after this model time (s; snapshots come
        every ``snapshot_period_s`` of the node, 1 s by default).
    tolerance_N : float
        Largest replay difference the copy may show (N).
    overwrite : bool
        Replace an existing case of that name.

    Raises
    ------
    BagError
        The bag has no usable record, does not replay within ``tolerance_N``, or a 1 %
        change of a model constant goes unnoticed in the span.
    """
    res = replay_bag(bag, tolerance_N=tolerance_N, mode='record')
    if not res.passed:
        raise BagError(f'{bag}: does not replay exactly ({res.summary()}): not a regression '
                       'case; a physics change since it was recorded?')
    record = read_step_record(bag)
    first, last = _span_start_step(record, span_s, start_s)
    dest = Path(out_dir) / name
    if dest.exists():
        if not overwrite:
            raise BagError(f'{dest} exists (pass overwrite to replace it)')
        shutil.rmtree(dest)
    reader = BagReader(bag)
    writer = BagWriter(dest)
    writer.custom_data.update(reader.custom_data)
    for t in KEPT_TOPICS:
        info = reader.topics[t]
        writer.add_topic(t, info.type, info.offered_qos_profiles)
    for m in reader.messages(list(KEPT_TOPICS)):
        if m.topic == STEPS_TOPIC:
            rows = step_record.unpack_rows(m.message.data)
            if rows[:, 0].max() <= first or rows[:, 0].min() > last:
                continue
        else:
            after = step_record.decode_event(m.message.data)['after_step']
            if not first <= after < last:
                continue
        writer.write(m.topic, m.log_time_ns, m.data, m.publish_time_ns)
    writer.close()
    copy = replay_bag(dest, tolerance_N=tolerance_N, mode='record')
    if not copy.passed:
        raise BagError(f'{dest}: the copy does not replay exactly: {copy.summary()}')
    perturbed = {}
    for p in SENSITIVE_PARAMETERS:
        if p not in copy.config.params.names:
            continue
        cfg = copy.config.with_params({p: copy.config.params.value(p) * 1.01})
        r = replay_bag(dest, tolerance_N=1e-6, config=cfg, mode='record')
        perturbed[p] = r.max_abs_N
        if r.passed:
            raise BagError(f'{dest}: a 1 % change of {p} moves the replay by only '
                           f'{r.max_abs_N:.3g} N (tolerance 1e-6 N): the span does not '
                           'exercise it; record a longer or deeper run, or a larger span_s')
    size = sum(f.stat().st_size for f in dest.glob('*.mcap'))
    return RegressionCase(dest, size, int(copy.time_s.size), copy.max_abs_N, perturbed)
