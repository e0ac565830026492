"""Closed-loop teleoperation benchmark, headless and in simulated time (ROS-free).

A scripted operator follows a reference palpation through a spring-damper hand holding
the master (mass ``hand.mass_kg``); the master pose goes through the forward link
(:class:`~tissue_sim_ros.core.runtime.latency.LatencyProcess`, the delay_node's core) to the slave,
whose tissue is a :class:`~tissue_sim_ros.core.runtime.force_loop.ForceLoop` (the
tissue_force_node's core) around the "real" tissue (nonlinear Wiechert with lateral
tension, which the predictor's model lacks, and a surface that is not where the master
believes); the slave's (tool position, force) go back through the return link. The force
the operator feels is one of these schemes:

* ``direct``: the latest force that came back (delayed direct feedback);
* ``direct_passive``: the same through the passivity controller;
* ``predictor``: :class:`~tissue_sim_ros.core.teleop.predictor.ModelMediatedPredictor` on the
  master's own pose;
* ``predictor_passive``: the predictor through the passivity controller;
* ``predictor_two_port``: the predictor through the two-port controller
  (:mod:`~tissue_sim_ros.core.teleop.two_port`), whose budget is the energy the slave's
  tissue returned, carried on the return link with the slave's data, plus the operator's
  work on the master-side model (its ``net`` budget; ``direct_two_port``, not in the default
  set: delayed direct feedback through it, with the ``split`` budget);
* ``predictor_prior`` (not in the default set): the predictor started with a prior, shown
  from the first step (``PredictorConfig.start_with_prior``): ``cfg.predictor``'s own prior
  if it names one, else the real tissue's nominal springs (without its unmodelled effect
  and before ``tissue_stiffness_scale``), so a scaled tissue makes the prior wrong by that
  much. Its ``first_contact_rms_N`` against the predictor's is the prior's gain.

Each scheme is one closed-loop run with the same network realisation (same link seeds).
Its error is measured against the real tissue's force at the operator's own pose (a
second copy of the real tissue driven by the master without delay): what an ideal,
delay-free system would display. The same core objects as the nodes are used; only the
clock is simulated, so one run is exactly repeatable.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field, replace
import math
import time
from typing import Callable

import numpy as np

from tissue_sim_ros.core.identification.effects import ModelSpec, parameters_for
from tissue_sim_ros.core.identification.parallel import default_workers, parallel_map
from tissue_sim_ros.core.identification.synth import SYNTH_BASE_VALUES, TRUE_EFFECT_VALUES
from tissue_sim_ros.core.mechanics import trajectories as P
from tissue_sim_ros.core.mechanics.simulate import Stepper
from tissue_sim_ros.core.runtime.force_loop import ForceLoop, SurfacePlane
from tissue_sim_ros.core.runtime.latency import LatencyConfig, LatencyProcess
from tissue_sim_ros.core.runtime.release_queue import ReleaseQueue
from tissue_sim_ros.core.teleop.interface import Predictor, PredictorConfig
from tissue_sim_ros.core.teleop.passivity import PassivityController
from tissue_sim_ros.core.teleop.predictor import ModelMediatedPredictor
from tissue_sim_ros.core.teleop.recursive import RecursivePredictor
from tissue_sim_ros.core.teleop.two_port import SlaveEnergyObserver, TwoPortPassivity
from tissue_sim_ros.errors import ConfigurationError


__all__ = [
    'HandModel',
    'TeleopConfig',
    'SCHEMES',
    'EXTRA_SCHEMES',
    'run_scheme',
    'teleop_bench',
    'real_tissue',
]

SCHEMES = ('direct', 'direct_passive', 'predictor', 'predictor_passive', 'predictor_two_port')
#: Extra schemes for comparison (not in the default set): the RLS polynomial baseline,
#: delayed direct feedback through the two-port controller, the predictor with a prior.
EXTRA_SCHEMES = ('predictor_recursive', 'direct_two_port', 'predictor_prior')
#: The predictor each predictor scheme runs (the direct schemes run none).
PREDICTOR_OF_SCHEME = {
    'predictor': ModelMediatedPredictor,
    'predictor_passive': ModelMediatedPredictor,
    'predictor_two_port': ModelMediatedPredictor,
    'predictor_recursive': RecursivePredictor,
    'predictor_prior': ModelMediatedPredictor,
}


@dataclass(frozen=True)
class HandModel:
    """Operator: reference trajectory through a spring-damper grip on a master of mass m.

    ``m x'' = k (x_ref - x) + b (v_ref - v) - f_feedback`` along the depth axis.
    """

    mass_kg: float = 0.3
    stiffness_n_per_m: float = 2000.0
    damping_ns_per_m: float = 25.0


@dataclass
class TeleopConfig:
    """One benchmark configuration (SI units; delays one way).

    Attributes
    ----------
    delay_s, jitter_s, loss_probability : float
        Both links (forward and return) use these; jitter is normal with AR(1) correlation
        0.5, order kept, losses correlated 0.5. Default jitter: min(10 % of delay, 20 ms).
    duration_s : float
        Length of the run (s): palpation cycles with pauses above the surface.
    surface_m : float
        True surface position along the normal (m); the master believes 0.
    tissue : str
        Real-tissue spec: the base model and effects (``base+effect+...``).
    tissue_stiffness_scale : float
        Multiplies the real tissue's spring moduli (what a prior gets wrong).
    max_damping_ns_per_m : float
        Passivity controller bound.
    link_preset : str or None
        A delay_node link preset (``lan``, ``intercontinental``, ``space``) for both links,
        instead of ``delay_s``, ``jitter_s`` and ``loss_probability``.
    two_port_rise_n_per_s : float
        After the two-port controller cut the force, it returns no faster than this (N/s;
        the predictor's own handover rate). Without the bound (inf) the cut force came back
        whenever the hand reversed: 6.8 switches between zero and the wanted force per
        second of contact at 200 ms, 10.5 at 1000 ms (20 s runs); with 5 N/s, 0.1.
    """

    delay_s: float = 0.2
    jitter_s: float | None = None
    loss_probability: float = 0.01
    duration_s: float = 20.0
    step_s: float = 1e-3
    surface_m: float = -0.5e-3
    tissue: str = 'wiechert-nonlinear+lateral_tension'
    tissue_stiffness_scale: float = 1.0
    max_damping_ns_per_m: float = 200.0
    two_port_rise_n_per_s: float = 5.0
    link_preset: str | None = None
    hand: HandModel = field(default_factory=HandModel)
    predictor: PredictorConfig = field(default_factory=PredictorConfig)
    seed: int = 1

    def __post_init__(self) -> None:
        if self.jitter_s is None:
            # the sweep's jitter preset: 10 % of the delay, at most 20 ms (config/delay_*.yaml
            # scale)
            self.jitter_s = min(0.1 * self.delay_s, 0.02)
        for name in ('delay_s', 'jitter_s', 'loss_probability'):
            v = getattr(self, name)
            if not (math.isfinite(v) and v >= 0):
                raise ConfigurationError(f'{name} = {v!r} must be a finite number >= 0')
        if not (self.duration_s > 0 and self.step_s > 0):
            raise ConfigurationError(
                f'duration_s = {self.duration_s!r} and step_s = {self.step_s!r} must be > 0 s'
            )

    def link(self, seed: int) -> LatencyConfig:
        if self.link_preset:  # both directions as a delay_node with that preset would be
            from tissue_sim_ros.core.io.link_report import link_config

            return replace(link_config(preset=self.link_preset), seed=seed)
        return LatencyConfig(
            delay_s=self.delay_s,
            jitter_s=self.jitter_s,
            jitter_distribution='normal',
            jitter_model='time',  # the delay a process in time: the figures hold at 1 kHz
            jitter_correlation_s=0.1,
            loss_probability=self.loss_probability,
            loss_correlation=0.5,
            seed=seed,
        )


#: the real tissue's parameters a stiffness scale multiplies (the springs' moduli)
STIFFNESS_NAMES = ('k0', 'k1', 'k2')


def real_tissue(spec_name: str, stiffness_scale: float = 1.0):
    """(model, parameters) of the real tissue: synthetic base truth plus effect truths.

    ``stiffness_scale`` multiplies the springs' moduli (STIFFNESS_NAMES) of the base.
    """
    base, *effects = spec_name.split('+')
    built = ModelSpec(base, tuple(effects)).build()
    values = {k: v * stiffness_scale if k in STIFFNESS_NAMES else v
              for k, v in SYNTH_BASE_VALUES[base].items()}
    for e in effects:
        values.update(
            {k: v for k, v in TRUE_EFFECT_VALUES[e].items() if k in built.parameter_names}
        )
    if built.wrappers:
        raise ConfigurationError(
            f'real tissue {spec_name}: only structural effects can run in the loop, not'
            f' {built.wrappers}'
        )
    return built.model, parameters_for(built, values, f'real tissue ({spec_name})')


def nominal_prior(spec_name: str) -> dict:
    """Return the real tissue's nominal base values (``predictor_prior``'s default prior)."""
    return dict(SYNTH_BASE_VALUES[spec_name.split('+')[0]])


def reference_depth(t_s: np.ndarray) -> np.ndarray:
    """Operator's intended depth below the believed surface (m): palpations with pauses."""
    cycle = P.palpation()
    period = cycle.duration_s + 0.5
    phase = np.mod(t_s, period)
    return np.where(
        phase <= cycle.duration_s,
        cycle.depth(np.minimum(phase, cycle.duration_s)),
        cycle.depth(np.array([cycle.duration_s]))[0],
    )


@dataclass
class _Loop:
    """One closed-loop run: the time series and the parts whose counters the metrics read."""

    series: dict
    forward: LatencyProcess
    back: LatencyProcess
    passivity: PassivityController | TwoPortPassivity
    predictor: Predictor | None
    wall_s: float


def _closed_loop(scheme: str, cfg: TeleopConfig, progress: Callable[[str], None] | None) -> _Loop:
    """Run operator, master, links, the slave ForceLoop on the real tissue, and the feedback."""
    h = cfg.step_s
    n = int(round(cfg.duration_s / h))
    t = np.arange(n) * h
    d_ref = reference_depth(t)
    v_ref = np.gradient(d_ref, h)
    model, params = real_tissue(cfg.tissue, cfg.tissue_stiffness_scale)
    slave = ForceLoop(
        Stepper(model, params, h),
        h,
        SurfacePlane((0.0, 0.0, cfg.surface_m)),
        max_force_n=50.0,
        input_timeout_s=0.1,
        fade_s=0.5,
        max_rate_n_per_s=1000.0,
        max_jump_m=0.01,
    )
    slave.start(0.0)
    truth = Stepper(model, params, h)
    forward, back = LatencyProcess(cfg.link(cfg.seed)), LatencyProcess(cfg.link(cfg.seed + 1))
    fwd_q: ReleaseQueue = ReleaseQueue()  # (sent time s, tool z m)
    ret_q: ReleaseQueue = ReleaseQueue()  # (model time s, tool z m, force N, E_in_S J)
    pcfg = PredictorConfig(**{**asdict(cfg.predictor), 'step_s': h})
    if scheme == 'predictor_prior':
        named = bool(pcfg.prior or pcfg.prior_set)
        pcfg = replace(pcfg, start_with_prior=True,
                       prior=pcfg.prior if named else nominal_prior(cfg.tissue))
    predictor_class = PREDICTOR_OF_SCHEME.get(scheme)
    predictor: Predictor | None = predictor_class(pcfg) if predictor_class else None
    two_port = scheme.endswith('two_port')
    # the predictor's force is its master-side model's: the operator's work on it counts
    budget = 'net' if predictor is not None else 'split'
    pc = (TwoPortPassivity(max_rise_n_per_s=cfg.two_port_rise_n_per_s, budget=budget)
          if two_port else
          PassivityController(cfg.max_damping_ns_per_m, enabled=scheme.endswith('passive')))
    slave_energy = SlaveEnergyObserver()
    hand = cfg.hand
    d, v, f_fb, direct = float(d_ref[0]), 0.0, 0.0, 0.0
    names = ('depth_m', 'felt_N', 'true_N', 'slave_N', 'energy_J', 'mode', 'wanted_N')
    out = {k: np.zeros(n) for k in names}
    t_wall = time.perf_counter()
    for k in range(n):
        tk = t[k]
        # operator + master (semi-implicit Euler)
        acc = (
            hand.stiffness_n_per_m * (d_ref[k] - d) + hand.damping_ns_per_m * (v_ref[k] - v) - f_fb
        ) / hand.mass_kg
        v += acc * h
        d += v * h
        z_master = -d  # position along the normal; the master believes the surface at 0
        f_true = truth.step(cfg.surface_m - z_master)
        # forward link -> slave
        for r in forward.on_message(tk).release_s:
            fwd_q.push(r, (tk, z_master))
        for _, (sent, z) in fwd_q.pop_due(tk + 1e-12):
            slave.on_pose(sent, (0.0, 0.0, z), tk)
        res = slave.tick(tk + 1e-9)
        if res.steps:
            d_slave = slave.depth_at(res.model_time_s)
            e_slave = slave_energy.step(res.force_N, d_slave, res.steps * h)
            for r in back.on_message(tk).release_s:
                ret_q.push(r, (res.model_time_s, cfg.surface_m - d_slave, res.force_N, e_slave))
        # return link -> master
        for _, (ts, zs, fs, es) in ret_q.pop_due(tk + 1e-12):
            direct = fs
            if two_port:
                pc.on_slave_energy(es)
            if predictor is not None:
                predictor.on_slave_sample(ts, zs, fs)
        wanted = predictor.step(z_master, tk) if predictor is not None else direct
        if two_port and predictor is not None:  # the delayed force came through the channel
            f_fb = pc.step(wanted, v, h, from_model=predictor.using_model).force_N
        else:
            f_fb = pc.step(wanted, v, h).force_N
        out['depth_m'][k], out['felt_N'][k], out['true_N'][k] = d, f_fb, f_true
        out['slave_N'][k], out['energy_J'][k] = direct, pc.energy_J
        out['wanted_N'][k] = wanted
        out['mode'][k] = 1.0 if (predictor is not None and predictor.using_model) else 0.0
        if progress and k and k % 5000 == 0:
            progress(f'    {scheme}: {tk:.0f} of {cfg.duration_s:g} s simulated')
    series = dict(out, time_s=t, reference_depth_m=d_ref)
    return _Loop(series, forward, back, pc, predictor, time.perf_counter() - t_wall)


#: a felt force below this fraction of the wanted one counts as "zero", above 1 - it as "the
#: value", for :func:`chatter_per_s`: the metric's definition of the issue's "switches
#: between zero and its value" (a reporting convention, no code decides by it)
CHATTER_FRACTION = 0.1


def chatter_per_s(felt_N: np.ndarray, wanted_N: np.ndarray, step_s: float,
                  contact_force_n: float = 0.02) -> float:
    """Return how often per second of contact the felt force switches between 0 and its value.

    In the steps where the wanted force exceeds ``contact_force_n`` (N), the felt force is
    "zero" below CHATTER_FRACTION of the wanted and "the value" above 1 - CHATTER_FRACTION
    of it; every change between the two counts once.
    """
    on = wanted_N > contact_force_n
    if not on.any():
        return 0.0
    ratio = felt_N[on] / wanted_N[on]
    state = np.where(ratio < CHATTER_FRACTION, -1, np.where(ratio > 1 - CHATTER_FRACTION, 1, 0))
    state = state[state != 0]
    switches = int(np.count_nonzero(np.diff(state) != 0))
    return switches / (np.count_nonzero(on) * step_s)


def first_contact_rms(error_N: np.ndarray, t_s: np.ndarray, t_contact_s: float) -> float:
    """Return the RMS error (N) over the first palpation cycle from the first contact."""
    if not math.isfinite(t_contact_s):
        return math.nan
    cycle = P.palpation().duration_s
    sel = (t_s >= t_contact_s) & (t_s < t_contact_s + cycle)
    return float(np.sqrt(np.mean(error_N[sel] ** 2)))


def _metrics(cfg: TeleopConfig, run: _Loop) -> dict:
    """Return the felt-force error against the real tissue at the operator's pose.

    And the energy, link and predictor counters.
    """
    out, t, pc, predictor = run.series, run.series['time_s'], run.passivity, run.predictor
    err = out['felt_N'] - out['true_N']
    contact = np.flatnonzero(out['true_N'] > 0.02)
    t_contact = float(t[contact[0]]) if contact.size else math.nan
    metrics = {
        'rms_N': float(np.sqrt(np.mean(err**2))),
        'peak_N': float(np.max(np.abs(err))),
        # energy the feedback channel handed to the operator beyond what it received
        'energy_J': float(max(0.0, -np.min(out['energy_J']))),
        'observed_energy_min_J': float(np.min(out['energy_J'])),
        'observed_energy_final_J': float(out['energy_J'][-1]),
        'peak_felt_N': float(np.max(out['felt_N'])),
        'finite': bool(np.all(np.isfinite(out['felt_N']))),
        'passivity_active_steps': pc.active_steps,
        'passivity_limited_steps': pc.limited_steps,
        'passivity_dissipated_J': pc.dissipated_J,
        'chatter_per_s': chatter_per_s(out['felt_N'], out['wanted_N'], cfg.step_s),
        'first_contact_s': t_contact,
        'first_contact_rms_N': first_contact_rms(err, t, t_contact),
        'link_forward': {'received': run.forward.received, 'dropped': run.forward.dropped},
        'link_return': {'received': run.back.received, 'dropped': run.back.dropped},
        'wall_s': run.wall_s,
    }
    if predictor is not None:
        model_on = np.flatnonzero(out['mode'] > 0)
        t_model = float(t[model_on[0]]) if model_on.size else math.nan
        st = predictor.status()
        metrics.update(
            {
                'converged_after_contact_s': t_model - t_contact if model_on.size else math.nan,
                'rms_after_convergence_N': (
                    float(np.sqrt(np.mean(err[model_on[0]:] ** 2))) if model_on.size else math.nan
                ),
                'model_share': float(np.mean(out['mode'])),
                'updates': st['updates'],
                'fits': st['fits'],
                'fallbacks': st['fallbacks'],
                'final_nrmse': st['nrmse'],
                'surface_error_m': st['surface_m'] - cfg.surface_m
                if predictor.estimate
                else math.nan,
                'warnings': predictor.warnings[:5],
            }
        )
    return metrics


def run_scheme(
    scheme: str, cfg: TeleopConfig, progress: Callable[[str], None] | None = None
) -> dict:
    """One closed-loop run; returns ``{"metrics": ..., "series": time series (arrays)}``."""
    if scheme not in SCHEMES + EXTRA_SCHEMES:
        raise ConfigurationError(
            f'scheme {scheme!r}; expected one of {", ".join(SCHEMES + EXTRA_SCHEMES)}'
        )
    run = _closed_loop(scheme, cfg, progress)
    return {'metrics': _metrics(cfg, run), 'series': run.series}


def _scheme_job(job: tuple) -> dict:
    """``run_scheme(scheme, cfg)`` for a parallel_map job ``(scheme, cfg)``."""
    scheme, cfg = job
    return run_scheme(scheme, cfg)


def teleop_bench(
    cfg: TeleopConfig, schemes=SCHEMES, progress: Callable[[str], None] | None = None,
    workers: int | None = None,
) -> dict:
    """Every scheme at one configuration, the schemes on up to ``workers`` processes.

    ``{"delay_ms", "schemes": {name: metrics}, "series": ...}``. Each scheme is a closed
    loop in simulated time, independent of the others and exactly repeatable, so where
    they run does not change a figure (``workers`` None: every core this process may use;
    1: one after the other, with a progress line every 5 s of simulated time).
    """
    result = {
        'delay_ms': cfg.delay_s * 1e3,
        'jitter_ms': cfg.jitter_s * 1e3,
        'loss': cfg.loss_probability,
        'duration_s': cfg.duration_s,
        'tissue': cfg.tissue,
        'tissue_stiffness_scale': cfg.tissue_stiffness_scale,
        'surface_m': cfg.surface_m,
        'max_damping_ns_per_m': cfg.max_damping_ns_per_m,
        'schemes': {},
        'series': {},
    }
    schemes = tuple(schemes)
    workers = min(default_workers() if workers is None else max(1, int(workers)), len(schemes))
    if workers <= 1:
        for s in schemes:
            if progress:
                progress(f'  {s}: {cfg.duration_s:g} s closed loop at {cfg.delay_s * 1e3:g} ms'
                         ' one way ...')
            r = run_scheme(s, cfg, progress)
            result['schemes'][s] = r['metrics']
            result['series'][s] = r['series']
    else:
        if progress:
            progress(f'  {len(schemes)} schemes ({", ".join(schemes)}): {cfg.duration_s:g} s'
                     f' closed loop each at {cfg.delay_s * 1e3:g} ms one way, {workers} at a'
                     ' time ...')

        def finished(job, r):
            if progress:
                progress(f'  {job[0]}: done, RMS {r["metrics"]["rms_N"] * 1e3:.1f} mN')

        # results arrive in finishing order; the report keeps the schemes' order
        runs = parallel_map(_scheme_job, [(s, cfg) for s in schemes], workers, finished)
        for s, r in zip(schemes, runs):
            result['schemes'][s] = r['metrics']
            result['series'][s] = r['series']
    d, p = result['schemes'].get('direct'), result['schemes'].get('predictor')
    if d and p and p['rms_N'] > 0:
        result['predictor_vs_direct_rms_ratio'] = d['rms_N'] / p['rms_N']
    with_prior = result['schemes'].get('predictor_prior')
    if p and with_prior and with_prior['first_contact_rms_N'] > 0:
        result['prior_first_contact_ratio'] = (p['first_contact_rms_N']
                                               / with_prior['first_contact_rms_N'])
    return result
