"""Replay a recorded bag against the current core and compare with the recorded wrench.

The node's configuration (model, parameter values, step, surface, limits) is stored in
the bag's rosbag2 ``custom_data`` under ``tissue_sim_ros.*`` keys by our recorders.
Replay rebuilds the same :class:`~tissue_sim_ros.core.runtime.force_loop.ForceLoop` around the
same Stepper, feeds the recorded tool poses/twists in the order they were logged and
ticks at every recorded wrench stamp, so a bag recorded from the node reproduces its
forces to rounding error unless the physics changed.
"""

from __future__ import annotations

from dataclasses import dataclass, field
import math
from pathlib import Path

import numpy as np

from tissue_sim_ros.core.io.bag_read import BagError, BagReader
from tissue_sim_ros.core.io.node_config import NodeConfig
from tissue_sim_ros.core.runtime.force_loop import SurfacePlane


__all__ = ['ReplayResult', 'replay_bag', 'POSE_TOPIC', 'WRENCH_TOPIC']

POSE_TOPIC = '/tool/pose'
TWIST_TOPIC = '/tool/twist'
WRENCH_TOPIC = '/tissue/wrench'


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
    """

    time_s: np.ndarray
    recorded_N: np.ndarray
    replayed_N: np.ndarray
    tolerance_N: float
    config: NodeConfig
    max_abs_N: float = field(init=False)
    rms_N: float = field(init=False)
    first_divergence_s: float | None = field(init=False)

    def __post_init__(self) -> None:
        diff = np.abs(self.replayed_N - self.recorded_N)
        self.max_abs_N = float(diff.max()) if diff.size else 0.0
        self.rms_N = float(np.sqrt(np.mean(diff**2))) if diff.size else 0.0
        bad = np.flatnonzero(diff > self.tolerance_N)
        self.first_divergence_s = float(self.time_s[bad[0]]) if bad.size else None

    @property
    def passed(self) -> bool:
        return self.first_divergence_s is None

    def summary(self) -> str:
        verdict = 'OK' if self.passed else f'DIVERGES from t = {self.first_divergence_s:.3f} s'
        return (
            f'{self.time_s.size} wrenches, peak {np.max(self.recorded_N, initial=0.0):.4f} N: max'
            f' |diff| {self.max_abs_N:.3e} N, RMS {self.rms_N:.3e} N (tolerance'
            f' {self.tolerance_N:g} N): {verdict}'
        )


def _vec(v) -> tuple[float, float, float]:
    return (float(v.x), float(v.y), float(v.z))


def _stamp_ns(header) -> int:
    return int(header.stamp.sec) * 1_000_000_000 + int(header.stamp.nanosec)


def replay_bag(
    path: str | Path,
    tolerance_N: float = 1e-6,
    config: NodeConfig | None = None,
    pose_topic: str = POSE_TOPIC,
    wrench_topic: str = WRENCH_TOPIC,
) -> ReplayResult:
    """Replay ``path`` through the core; ``config`` overrides the recorded one (e.g. perturbed)."""
    reader = BagReader(path)
    cfg = config or NodeConfig.from_custom_data(reader.custom_data, str(path))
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
    from tissue_sim_ros.core.io.plots import _pyplot, save_png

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
    fig.suptitle(result.summary(), fontsize=8)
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
