"""The per-step record of what the loop consumed and produced, and its exact replay.

A live recording of tool poses cannot replay a wall-clock run exactly: the recorder sees the
poses at other times than the node, and the node's catch-up ticks, extrapolation,
rejections, fade and slew are not in the topics. The loop therefore records, for every
model step, the input it actually fed to the stepper and what came out
(:data:`STEP_FIELDS`), and, as *loop events*, whatever changed between steps: a snapshot of
its state, live parameter changes and resets, each with the step it preceded.
:func:`replay_steps` drives the same stepper and output limits with those inputs; with the
same physics every force comes out bit for bit.

The wire format is ROS-free here (a flat float list and a JSON text); tissue_force_node
publishes them as ``std_msgs/Float64MultiArray`` on ``/tissue/steps`` and
``std_msgs/String`` on ``/tissue/loop_events`` (README, Bags).
"""

from __future__ import annotations

from dataclasses import dataclass, field
import json
import math
from typing import Callable, Iterable, Mapping

import numpy as np

from tissue_sim_ros.errors import TissueSimError


__all__ = [
    'STEP_RECORD_VERSION', 'STEP_FIELDS', 'FLAGS', 'EXTRAPOLATED', 'NO_INPUT', 'REJECTED',
    'FADING', 'RESYNCED', 'PUBLISHED', 'StepRecordError', 'pack_rows', 'unpack_rows',
    'layout_label', 'encode_event', 'decode_event', 'state_event', 'apply_event', 'StepReplay',
    'replay_steps',
    'describe_record',
]

STEP_RECORD_VERSION = 1
#: one row per model step, in this order
STEP_FIELDS = (
    'step',  # model step index since the loop started (1 = first step)
    'model_time_s',  # model time at the end of the step (s, since the loop started)
    'depth_m',  # depth fed to the stepper (m; -1 before any pose)
    'depth_rate_m_per_s',  # depth rate used to extrapolate to it (m/s)
    'force_model_N',  # the stepper's force before any limit (N)
    'force_out_N',  # force after limits, fade and slew (N); NaN where none was computed
    'gain',  # output fade factor in [0, 1] used for force_out_N
    'flags',  # sum of the flag bits below
)
N_FIELDS = len(STEP_FIELDS)

EXTRAPOLATED = 1  # depth extrapolated past the last pose
NO_INPUT = 2  # no pose yet: the tool is held far above the surface
REJECTED = 4  # a pose was rejected since the previous step
FADING = 8  # output gain below 1 (input loss fade out / fade in)
RESYNCED = 16  # model steps were skipped right before this one (stall longer than catch-up)
PUBLISHED = 32  # force_out_N went to the wire with this step's stamp
FLAGS = {'extrapolated': EXTRAPOLATED, 'no_input': NO_INPUT, 'rejected': REJECTED,
         'fading': FADING, 'resynced': RESYNCED, 'published': PUBLISHED}

_COLUMN = {name: i for i, name in enumerate(STEP_FIELDS)}


class StepRecordError(TissueSimError, ValueError):
    """A step record or loop event that cannot be read (says which and why)."""


def layout_label() -> str:
    """Column labels as stored in the message layout (comma separated)."""
    return ','.join(STEP_FIELDS)


def pack_rows(rows: Iterable[tuple]) -> list[float]:
    """Flatten rows of :data:`STEP_FIELDS` into the float list of one message."""
    out: list[float] = []
    for r in rows:
        out.extend(r)
    return out


def unpack_rows(data, label: str | None = None, where: str = 'step record') -> np.ndarray:
    """Rows (n, len(STEP_FIELDS)) of one message's flat ``data``; checks the layout label."""
    if label is not None and label != layout_label():
        raise StepRecordError(
            f'{where}: columns {label!r}; this version reads {layout_label()!r}')
    a = np.asarray(data, dtype=float)
    if a.size % N_FIELDS:
        raise StepRecordError(
            f'{where}: {a.size} values, not a multiple of {N_FIELDS} columns')
    return a.reshape(-1, N_FIELDS)


def encode_event(kind: str, after_step: int, **values) -> str:
    """JSON text of one loop event: ``kind`` happened after step ``after_step``.

    Kinds: ``state`` (a snapshot: ``engine_state``, ``params``, ``max_force_n``, ``gain``,
    ``force_N``, ``last_output_N``, ``start_ns``, ``step_s``) and ``apply`` (live changes
    applied between two steps: any of ``params``, ``max_force_n``, ``reset``).
    """
    return json.dumps({'version': STEP_RECORD_VERSION, 'kind': kind,
                       'after_step': int(after_step), **values})


def decode_event(text: str, where: str = 'loop event') -> dict:
    """Return the dict of one :func:`encode_event` text, checked."""
    try:
        ev = json.loads(text)
    except json.JSONDecodeError as exc:
        raise StepRecordError(f'{where}: not JSON ({exc})') from None
    if not isinstance(ev, dict) or ev.get('kind') not in ('state', 'apply') or not isinstance(
            ev.get('after_step'), int):
        raise StepRecordError(f'{where}: expected a loop event with kind and after_step, got '
                              f'{text[:80]!r}')
    if ev.get('version', 0) > STEP_RECORD_VERSION:
        raise StepRecordError(f'{where}: version {ev["version"]}; this version reads up to '
                              f'{STEP_RECORD_VERSION}')
    return ev


def state_event(loop, params: Mapping[str, float], start_ns: int | None) -> str:
    """Return a ``state`` snapshot of ``loop`` (a ForceLoop whose engine has ``state()``).

    ``params`` are the values the engine runs with; ``start_ns`` the clock time of model
    time 0 (what the wrench stamps count from).
    """
    return encode_event('state', loop.steps, model_time_s=loop.model_time_s,
                        engine_state=loop.engine.state().tolist(), params=dict(params),
                        start_ns=start_ns, step_s=loop.step_s, **loop.snapshot())


def apply_event(loop, applied: Mapping) -> str:
    """Return an ``apply`` event: live ``params``, ``max_force_n``, ``reset`` before a step.

    Stamped with the loop's step count and model time (s) at which they took effect.
    """
    return encode_event('apply', loop.steps, model_time_s=loop.model_time_s, **applied)


def describe_record() -> dict:
    """Layout and version, as stored in a bag's custom_data."""
    return {'version': STEP_RECORD_VERSION, 'fields': list(STEP_FIELDS), 'flags': FLAGS}


@dataclass
class StepReplay:
    """Outcome of :func:`replay_steps`.

    Attributes
    ----------
    step : ndarray of int
        Step indices replayed.
    recorded_N, replayed_N : ndarray
        The stepper's force per step, recorded and replayed (N).
    out_recorded_N, out_replayed_N : ndarray
        Force after limits at the steps that computed one (N).
    out_step : ndarray of int
        Their step indices.
    first_step : int
        Step of the snapshot replay started from.
    skipped_rows : int
        Recorded rows not replayed (before the first usable snapshot, or between a gap and
        the next snapshot).
    missing_steps : int
        Steps absent from the record that are not resyncs (a recorder that lost
        messages): replay stops at a gap and resumes from the next snapshot after it.
    """

    step: np.ndarray
    recorded_N: np.ndarray
    replayed_N: np.ndarray
    out_step: np.ndarray
    out_recorded_N: np.ndarray
    out_replayed_N: np.ndarray
    first_step: int
    skipped_rows: int = 0
    missing_steps: int = 0
    notes: list = field(default_factory=list)


def replay_steps(rows: np.ndarray, events: list[dict],
                 make_engine: Callable[[Mapping[str, float]], object],
                 make_limits: Callable[[Mapping, object], object],
                 scale: Mapping[str, float] | None = None) -> StepReplay:
    """Replay recorded steps from the first snapshot on; return both force series.

    Parameters
    ----------
    rows : ndarray (n, len(STEP_FIELDS))
        The record, any order (sorted by step here; duplicates dropped).
    events : list of dict
        Decoded loop events.
    make_engine : callable
        ``make_engine(params)`` -> an engine with ``step``, ``reset``, ``set_state`` and
        ``set_values`` (params by name), the same stepper the node ran.
    make_limits : callable
        ``make_limits(snapshot, engine)`` -> an object with ``gain``, ``max_force_n``,
        ``_last_output_N`` and ``output(force_N)`` (the loop's limits: the node's ForceLoop
        around ``engine``).
    scale : mapping, optional
        Factor per parameter name applied to every recorded value (a perturbed replay).

    Raises
    ------
    StepRecordError
        No snapshot to start from.
    """
    scale = dict(scale or {})
    order = np.argsort(rows[:, 0], kind='stable')
    rows = rows[order]
    keep = np.concatenate([[True], np.diff(rows[:, 0]) > 0]) if len(rows) else np.array([], bool)
    rows = rows[keep]
    snaps = sorted((e for e in events if e['kind'] == 'state' and 'engine_state' in e),
                   key=lambda e: e['after_step'])
    applies = sorted((e for e in events if e['kind'] == 'apply'), key=lambda e: e['after_step'])
    steps = rows[:, 0].astype(np.int64)
    present = set(steps.tolist())

    def next_snapshot(min_step: int):
        """Return the first snapshot replay can start from at or after ``min_step``."""
        return next((s for s in snaps if s['after_step'] + 1 >= min_step
                     and s['after_step'] + 1 in present), None)

    snap = next_snapshot(int(steps.min()) if steps.size else 0)
    if snap is None:
        raise StepRecordError(
            'no loop state snapshot before a recorded step: the record cannot be replayed '
            f'exactly ({len(snaps)} snapshot(s), steps {steps.min() if steps.size else "-"}..'
            f'{steps.max() if steps.size else "-"})')
    first_step = int(snap['after_step']) + 1

    def scaled(params: Mapping[str, float]) -> dict:
        return {k: float(v) * scale.get(k, 1.0) for k, v in params.items()}

    done_idx, rep, out_idx, out_rep, notes = [], [], [], [], []
    missing = 0
    while snap is not None:
        # one segment: from a snapshot to the end of the record or to the first gap
        engine = make_engine(scaled(snap['params']))
        engine.set_state(np.asarray(snap['engine_state'], dtype=float))
        limits = make_limits(snap, engine)
        seg = [a for a in applies if a['after_step'] >= snap['after_step']]
        ai = 0
        prev = snap['after_step']
        gap_at = None
        for i in range(int(np.searchsorted(steps, prev + 1)), len(rows)):
            row = rows[i]
            k = int(row[0])
            if k != prev + 1 and not (int(row[7]) & RESYNCED):
                gap_at = k
                missing += k - prev - 1
                notes.append(f'{k - prev - 1} step(s) missing from the record after step '
                             f'{prev} (lost by the recorder?): replay resumes at the next '
                             'snapshot')
                break
            while ai < len(seg) and seg[ai]['after_step'] < k:
                a = seg[ai]
                if 'params' in a:
                    engine.set_values(scaled(a['params']))
                if 'max_force_n' in a:
                    limits.max_force_n = float(a['max_force_n'])
                if a.get('reset'):
                    engine.reset()
                    limits.force_N = 0.0
                    limits._last_output_N = 0.0
                ai += 1
            f = engine.step(float(row[2]))
            done_idx.append(i)
            rep.append(f)
            if not math.isnan(row[5]):
                limits.gain = float(row[6])
                out_idx.append(i)
                out_rep.append(limits.output(f))
            prev = k
        snap = next_snapshot(gap_at) if gap_at is not None else None
    done = np.array(done_idx, dtype=np.int64)
    out_idx = np.array(out_idx, dtype=np.int64)
    return StepReplay(
        step=steps[done], recorded_N=rows[done, 4], replayed_N=np.array(rep),
        out_step=steps[out_idx] if out_idx.size else np.array([], np.int64),
        out_recorded_N=rows[out_idx, 5] if out_idx.size else np.array([]),
        out_replayed_N=np.array(out_rep), first_step=first_step,
        skipped_rows=len(rows) - done.size, missing_steps=missing, notes=notes)
