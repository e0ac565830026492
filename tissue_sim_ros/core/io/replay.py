"""Replay a recorded bag against the current core and compare with the recorded wrench.

The node's configuration (model, parameter values, step, surface, limits) is stored in
the bag's rosbag2 ``custom_data`` under ``tissue_sim_ros.*`` keys by our recorders.
Two modes:

* ``record`` (exact): the bag has the node's per-step record (``/tissue/steps``) and loop
  events (``/tissue/loop_events``, core.runtime.step_record): the same stepper and output
  limits are driven with the depth and gain the node used at each step, from a state
  snapshot on, with live parameter changes and resets at the step they preceded. A
  wall-clock bag replays bit for bit unless the physics changed.
* ``approximate``: an old or third-party bag without the record. Replay rebuilds the same
  :class:`~tissue_sim_ros.core.runtime.force_loop.ForceLoop`, feeds the recorded tool
  poses/twists in the order they were logged and ticks at every recorded wrench stamp.
  Exact for sim-time bags (the golden ones); for a wall-clock bag only approximate,
  because the recorder saw the poses at other times than the node did.
"""

from __future__ import annotations

from dataclasses import dataclass, field
import math
from pathlib import Path

import numpy as np

from tissue_sim_ros.core.io.bag_read import BagError, BagReader
from tissue_sim_ros.core.io.node_config import NodeConfig
from tissue_sim_ros.core.mechanics.models import template_parameter
from tissue_sim_ros.core.mechanics.params import parameter_set, ParameterSet
from tissue_sim_ros.core.mechanics.presets import preset
from tissue_sim_ros.core.runtime import step_record
from tissue_sim_ros.core.runtime.engines import point_engine
from tissue_sim_ros.core.runtime.force_loop import SurfacePlane


__all__ = ['ReplayResult', 'replay_bag', 'read_step_record', 'replay_record', 'StepRecord',
           'POSE_TOPIC', 'WRENCH_TOPIC', 'STEPS_TOPIC', 'LOOP_EVENTS_TOPIC', 'REPLAY_MODES']

POSE_TOPIC = '/tool/pose'
TWIST_TOPIC = '/tool/twist'
WRENCH_TOPIC = '/tissue/wrench'
STEPS_TOPIC = '/tissue/steps'
LOOP_EVENTS_TOPIC = '/tissue/loop_events'
REPLAY_MODES = ('auto', 'record', 'approximate')


@dataclass
class ReplayResult:
    """Replayed against recorded force along the surface normal.

    Attributes
    ----------
    time_s : ndarray
        Wrench stamps relative to the first (s).
    recorded_N, replayed_N : ndarray
    max_abs_N, rms_N : float
    first_divergence_s : float or None
        First time |difference| exceeds the tolerance.
    tolerance_N : float
    mode : str
        ``record`` (exact, from the per-step record: the series are the stepper's force at
        every step) or ``approximate`` (from the recorded poses: the series are the
        published force at every wrench).
    mode_reason : str
        Why replay is approximate ('' in record mode).
    wire : dict
        Record mode: the replayed output force against the recorded wrench messages
        (``n`` matched, ``max_abs_N``, ``rms_N``) and against the record's own output
        column (``record_max_abs_N``); included in ``max_abs_N`` and the verdict.
    notes : list of str
        What the replay skipped and why (rows before the first snapshot, a gap).
    """

    time_s: np.ndarray
    recorded_N: np.ndarray
    replayed_N: np.ndarray
    tolerance_N: float
    config: NodeConfig
    mode: str = 'approximate'
    mode_reason: str = ''
    wire: dict = field(default_factory=dict)
    notes: list = field(default_factory=list)
    max_abs_N: float = field(init=False)
    rms_N: float = field(init=False)
    first_divergence_s: float | None = field(init=False)

    def __post_init__(self) -> None:
        diff = np.abs(self.replayed_N - self.recorded_N)
        self.max_abs_N = max(float(diff.max()) if diff.size else 0.0,
                             self.wire.get('max_abs_N', 0.0),
                             self.wire.get('record_max_abs_N', 0.0))
        self.rms_N = float(np.sqrt(np.mean(diff**2))) if diff.size else 0.0
        bad = np.flatnonzero(diff > self.tolerance_N)
        self.first_divergence_s = float(self.time_s[bad[0]]) if bad.size else None
        wire_bad = self.wire.get('first_divergence_s')
        if wire_bad is not None and (self.first_divergence_s is None
                                     or wire_bad < self.first_divergence_s):
            self.first_divergence_s = wire_bad

    @property
    def passed(self) -> bool:
        return self.first_divergence_s is None

    @property
    def exact(self) -> bool:
        """Record mode and not one bit of difference."""
        return self.mode == 'record' and self.max_abs_N == 0.0

    def summary(self) -> str:
        verdict = 'OK' if self.passed else f'DIVERGES from t = {self.first_divergence_s:.3f} s'
        if self.exact:
            verdict += ', exact (0.0 N difference)'
        if self.mode == 'record':
            what = (f'record mode: {self.time_s.size} model steps replayed from the per-step '
                    f'record, {self.wire.get("n", 0)} wrenches compared')
        else:
            what = f'approximate mode ({self.mode_reason}): {self.time_s.size} wrenches'
        return (
            f'{what}, peak {np.max(self.recorded_N, initial=0.0):.4f} N: max'
            f' |diff| {self.max_abs_N:.3e} N, RMS {self.rms_N:.3e} N (tolerance'
            f' {self.tolerance_N:g} N): {verdict}'
        )

    def as_dict(self) -> dict:
        """Return the figures of ``--json``."""
        return {'mode': self.mode, 'mode_reason': self.mode_reason, 'passed': self.passed,
                'exact': self.exact, 'samples': int(self.time_s.size),
                'max_abs_N': self.max_abs_N, 'rms_N': self.rms_N,
                'first_divergence_s': self.first_divergence_s, 'tolerance_N': self.tolerance_N,
                'wire': self.wire, 'notes': list(self.notes)}


def _vec(v) -> tuple[float, float, float]:
    return (float(v.x), float(v.y), float(v.z))


def _stamp_ns(header) -> int:
    return int(header.stamp.sec) * 1_000_000_000 + int(header.stamp.nanosec)


class _ReplayEngine:
    """The node's point-contact Stepper behind the interface replay_steps drives.

    The parameter values come from the record itself (snapshots and live changes hold all
    of them), built the way the node's configuration is built from its ROS parameters, so
    a bag whose custom_data lacks them still replays.
    """

    def __init__(self, cfg: NodeConfig, values) -> None:
        self._model, self._name = preset(cfg.model), cfg.params.name
        # the node's engine: a Stepper, with the output stages of the spec's wrappers
        self.stepper = point_engine(self._model, self._params(values), cfg.step_s)
        self.step, self.reset, self.set_state = (
            self.stepper.step, self.stepper.reset, self.stepper.set_state)

    def _params(self, values) -> ParameterSet:
        return parameter_set(self._name, [template_parameter(n, float(v), False)
                                          for n, v in values.items()])

    def set_values(self, values) -> None:
        self.stepper.set_parameters(self._params(values))


def replay_bag(
    path: str | Path,
    tolerance_N: float = 1e-6,
    config: NodeConfig | None = None,
    pose_topic: str = POSE_TOPIC,
    wrench_topic: str = WRENCH_TOPIC,
    mode: str = 'auto',
) -> ReplayResult:
    """Replay ``path`` through the core.

    Parameters
    ----------
    path : str or Path
        Bag directory or ``.mcap`` file.
    tolerance_N : float
        Largest |replayed - recorded| force that passes (N).
    config : NodeConfig, optional
        Replaces the recorded configuration (e.g. a perturbed parameter). In record mode a
        parameter that differs from the recorded one scales every recorded value of it.
    mode : str
        ``auto`` (record mode where the bag has the per-step record, else approximate),
        ``record`` (fail if it cannot) or ``approximate``.
    """
    if mode not in REPLAY_MODES:
        raise BagError(f"replay mode = {mode!r}; expected one of {', '.join(REPLAY_MODES)}")
    reader = BagReader(path)
    recorded = NodeConfig.from_custom_data(reader.custom_data, str(path))
    cfg = config or recorded
    reason = ''
    if mode != 'approximate':
        if STEPS_TOPIC in reader.topics:
            try:
                return _replay_record(reader, cfg, recorded, tolerance_N, wrench_topic, path)
            except step_record.StepRecordError as exc:
                reason = f'the step record cannot be replayed: {exc}'
        else:
            reason = (f'no {STEPS_TOPIC} record in the bag (a sim-time golden bag, an older or a '
                      'third-party one): from the recorded poses, exact in sim time, '
                      'approximate for a wall-clock bag')
        if mode == 'record':
            raise BagError(f'{path}: record mode impossible: {reason}')
    else:
        reason = 'asked for'
    res = _replay_approximate(reader, cfg, tolerance_N, pose_topic, wrench_topic, path)
    res.mode_reason = reason
    return res


def _scale_of(cfg: NodeConfig, recorded: NodeConfig) -> dict[str, float]:
    """Factor per parameter where ``cfg`` differs from the recorded configuration."""
    out = {}
    for name, value in cfg.params.values().items():
        ref = recorded.params.value(name) if name in recorded.params.names else value
        if value != ref and ref != 0.0:
            out[name] = value / ref
    return out


@dataclass
class StepRecord:
    """What a bag holds of the node's step record (see core.runtime.step_record).

    Attributes
    ----------
    rows : ndarray (n, len(STEP_FIELDS))
        Every recorded step.
    events : list of dict
        Decoded loop events (snapshots, live changes, resets).
    wrenches : list of (int, float)
        Stamp (ns) and force magnitude (N) of every recorded wrench.
    """

    rows: np.ndarray
    events: list
    wrenches: list


def read_step_record(path: str | Path, wrench_topic: str = WRENCH_TOPIC) -> StepRecord:
    """Read the per-step record, loop events and wrenches of a bag."""
    return _read_record(BagReader(path), wrench_topic, path)


def _replay_record(reader: BagReader, cfg: NodeConfig, recorded: NodeConfig,
                   tolerance_N: float, wrench_topic: str, path) -> ReplayResult:
    return replay_record(_read_record(reader, wrench_topic, path), cfg, recorded, tolerance_N)


def _read_record(reader: BagReader, wrench_topic: str, path) -> StepRecord:
    chunks, events, wrenches = [], [], []
    topics = [t for t in (STEPS_TOPIC, LOOP_EVENTS_TOPIC, wrench_topic) if t in reader.topics]
    for m in reader.messages(topics):
        if m.topic == STEPS_TOPIC:
            dims = m.message.layout.dim
            label = dims[1].label if len(dims) > 1 else None
            chunks.append(step_record.unpack_rows(m.message.data, label,
                                                  f'{path}: {STEPS_TOPIC}'))
        elif m.topic == LOOP_EVENTS_TOPIC:
            events.append(step_record.decode_event(m.message.data, f'{path}: {m.topic}'))
        else:
            f = m.message.wrench.force
            wrenches.append((_stamp_ns(m.message.header),
                             math.sqrt(f.x * f.x + f.y * f.y + f.z * f.z)))
    rows = np.concatenate(chunks) if chunks else np.empty((0, step_record.N_FIELDS))
    if rows.size == 0:
        raise step_record.StepRecordError(f'{STEPS_TOPIC} holds no steps')
    return StepRecord(rows, events, wrenches)


def replay_record(record: StepRecord, cfg: NodeConfig, recorded: NodeConfig | None = None,
                  tolerance_N: float = 1e-6) -> ReplayResult:
    """Record mode: the stepper driven with the node's own per-step input.

    ``cfg`` is the configuration to replay with; where its parameters differ from
    ``recorded`` (the bag's), every recorded value of that parameter is scaled alike.
    """
    rows, events, wrenches = record.rows, record.events, record.wrenches
    recorded = recorded or cfg

    def make_limits(snapshot, engine):
        loop = cfg.build_loop(engine.stepper)
        loop.restore(snapshot)
        return loop

    rep = step_record.replay_steps(rows, events, lambda v: _ReplayEngine(cfg, v), make_limits,
                                   scale=_scale_of(cfg, recorded))
    snap = next(e for e in events if e['kind'] == 'state'
                and e['after_step'] + 1 == rep.first_step)
    step_ns = round(snap['step_s'] * 1e9)
    t = rep.step * snap['step_s']
    wire: dict = {'n': 0, 'max_abs_N': 0.0, 'rms_N': 0.0, 'first_divergence_s': None,
                  'record_max_abs_N': float(np.max(np.abs(rep.out_replayed_N
                                                          - rep.out_recorded_N), initial=0.0))}
    if wrenches and rep.out_step.size:
        by_step = dict(zip(rep.out_step.tolist(), rep.out_replayed_N.tolist()))
        at_step = ((round((ns - snap['start_ns']) / step_ns), f) for ns, f in wrenches)
        pairs = [(k, f, by_step[k]) for k, f in at_step if k in by_step]
        if pairs:
            k, got, want = (np.array(c) for c in zip(*pairs))
            d = np.abs(want - got)
            bad = np.flatnonzero(d > tolerance_N)
            wire.update(n=int(k.size), max_abs_N=float(d.max()),
                        rms_N=float(np.sqrt(np.mean(d**2))),
                        first_divergence_s=(float((k[bad[0]] - rep.first_step) * snap['step_s'])
                                            if bad.size else None))
    notes = list(rep.notes)
    if rep.skipped_rows:
        notes.append(f'{rep.skipped_rows} recorded step(s) not replayed (before the first state '
                     'snapshot, or after a gap before the next one)')
    return ReplayResult(t - t[0] if t.size else t, rep.recorded_N, rep.replayed_N, tolerance_N,
                        cfg, mode='record', wire=wire, notes=notes)


def _replay_approximate(reader: BagReader, cfg: NodeConfig, tolerance_N: float,
                        pose_topic: str, wrench_topic: str, path) -> ReplayResult:
    """Approximate mode: the recorded poses ticked at the recorded wrench stamps."""
    topics = [t for t in (pose_topic, TWIST_TOPIC, wrench_topic) if t in reader.topics]
    if wrench_topic not in reader.topics or pose_topic not in reader.topics:
        raise BagError(
            f'{path}: needs {pose_topic} and {wrench_topic}; it has'
            f' {", ".join(sorted(reader.topics))}'
        )
    # log-time order; ties keep the file's order, which is the order the recorder received them
    events = sorted(reader.messages(topics), key=lambda m: m.log_time_ns)
    wrenches = [m for m in events if m.topic == wrench_topic]
    if not wrenches:
        raise BagError(f'{path}: no {wrench_topic} messages')
    step_ns = round(cfg.step_s * 1e9)
    start_ns = (
        cfg.start_ns
        if cfg.start_ns is not None
        else _stamp_ns(wrenches[0].message.header) - step_ns
    )
    surface = SurfacePlane(cfg.surface_point_m, cfg.surface_normal)
    loop = cfg.build_loop()
    loop.start(0.0)
    rel = lambda ns: (ns - start_ns) * 1e-9  # noqa: E731
    times, recorded, replayed = [], [], []
    n = surface.normal
    for m in events:
        if m.topic == pose_topic:
            ns = _stamp_ns(m.message.header) or m.log_time_ns
            # the node times input age by arrival; the recorder's log time stands in for it
            loop.on_pose(
                rel(ns),
                _vec(m.message.pose.position),
                rel(m.log_time_ns) if math.isfinite(cfg.input_timeout_s) else None,
            )
        elif m.topic == TWIST_TOPIC:
            ns = _stamp_ns(m.message.header) or m.log_time_ns
            loop.on_twist(rel(ns), _vec(m.message.twist.linear))
        else:
            ns = _stamp_ns(m.message.header)
            r = loop.tick(rel(ns))
            f = m.message.wrench.force
            times.append(rel(ns))
            recorded.append(f.x * n[0] + f.y * n[1] + f.z * n[2])
            replayed.append(r.force_N)
    t = np.array(times)
    return ReplayResult(t - t[0], np.array(recorded), np.array(replayed), tolerance_N, cfg)


def plot_replay(result: ReplayResult, path: str | Path) -> Path:
    """PNG: recorded vs replayed force and their difference."""
    from tissue_sim_ros.core.io.plots import _pyplot, save_png, wrapped

    plt = _pyplot()
    fig, (a, b) = plt.subplots(2, 1, figsize=(7.0, 5.0), dpi=110, sharex=True)
    a.plot(result.time_s, result.recorded_N, label='recorded (node)', lw=1.6)
    a.plot(result.time_s, result.replayed_N, '--', label='replayed (core)', lw=1.2)
    a.set_ylabel('force [N]')
    a.legend(fontsize=8)
    a.grid(alpha=0.3)
    b.plot(result.time_s, result.replayed_N - result.recorded_N, lw=1.0)
    b.axhline(result.tolerance_N, color='r', lw=0.8, ls=':')
    b.axhline(-result.tolerance_N, color='r', lw=0.8, ls=':')
    if result.first_divergence_s is not None:
        b.axvline(result.first_divergence_s, color='r', lw=1.0)
    b.set_ylabel('replayed - recorded [N]')
    b.set_xlabel('time [s]')
    b.grid(alpha=0.3)
    fig.suptitle(wrapped(result.summary(), 110), fontsize=8)
    return save_png(fig, path)


def read_measurement_bag(
    path: str | Path,
    surface: SurfacePlane | None = None,
    pose_topic: str = POSE_TOPIC,
    wrench_topic: str = WRENCH_TOPIC,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Read a measurement bag as ``time_s, depth_m, force_N``.

    A measurement bag (tool pose + measured wrench, e.g. an F/T sensor) as
    ``time_s, depth_m, force_N`` at the wrench samples, like a measurement CSV.

    Depth is the pose's penetration through ``surface`` (default plane z = 0, normal +z),
    interpolated linearly to the wrench stamps; force is the wrench along the normal.
    """
    surface = surface or SurfacePlane()
    reader = BagReader(path)
    pose_t, depth, wt, force = [], [], [], []
    n = surface.normal
    for m in reader.messages([pose_topic, wrench_topic]):
        ns = _stamp_ns(m.message.header) or m.log_time_ns
        if m.topic == pose_topic:
            pose_t.append(ns)
            depth.append(surface.depth_m(_vec(m.message.pose.position)))
        else:
            f = m.message.wrench.force
            wt.append(ns)
            force.append(f.x * n[0] + f.y * n[1] + f.z * n[2])
    if len(pose_t) < 2 or not wt:
        raise BagError(f'{path}: needs at least 2 {pose_topic} and 1 {wrench_topic} messages')
    order = np.argsort(pose_t, kind='stable')
    pt = np.array(pose_t, dtype=np.int64)[order]
    d = np.array(depth)[order]
    w_ns = np.array(wt, dtype=np.int64)
    keep = (w_ns >= pt[0]) & (w_ns <= pt[-1])
    t0 = w_ns[keep][0] if keep.any() else pt[0]
    t = (w_ns[keep] - t0) * 1e-9
    dd = np.interp((w_ns[keep] - t0) * 1e-9, (pt - t0) * 1e-9, d)
    uniq = np.concatenate([[True], np.diff(t) > 0])
    if not math.isfinite(float(np.sum(dd))):
        raise BagError(f'{path}: non-finite tool positions')
    return t[uniq], dd[uniq], np.array(force)[keep][uniq]
