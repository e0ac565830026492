"""Measurement-like synthetic data with hidden effects (for testing the diagnosis).

The seed's protocols on one specimen, in the order performed: 20 mm/min and 100 mm/min
ramps to 3.6 mm, a near-step (750 mm/min) to 4 mm, then the 100 mm/min ramp again (a
repeated loading, where damage shows), each with a hold and an unloading at the same
rate, sampled at the seed's 62.5 Hz DAQ rate, Gaussian noise added.
"""

from __future__ import annotations

import math

import numpy as np

from tissue_sim_ros.core.identification.effects import ModelSpec, parameters_for, split_effect
from tissue_sim_ros.core.identification.fitting import initial_guess
from tissue_sim_ros.core.io.experiment import Experiment
from tissue_sim_ros.core.mechanics import trajectories as P
from tissue_sim_ros.core.mechanics.presets import default_parameters, preset


__all__ = ['seed_experiment_protocols', 'synthesize', 'TRUE_EFFECT_VALUES', 'DAQ_RATE_HZ',
           'ar1_noise', 'load_hold_unload', 'load_hold']

DAQ_RATE_HZ = 62.5


def load_hold_unload(rate_m_per_s: float, depth_m: float, hold_s: float, name: str) -> P.Protocol:
    """Return a ramp at ``rate_m_per_s`` (m/s) to ``depth_m`` (m), a hold and an unloading.

    0.3 s at rest before and after; the unloading at the loading rate.
    """
    t_in = depth_m / rate_m_per_s
    knots = np.array(
        [
            0.0,
            0.3,
            0.3 + t_in,
            0.3 + t_in + hold_s,
            0.3 + 2 * t_in + hold_s,
            0.6 + 2 * t_in + hold_s,
        ]
    )
    depth = np.array([0.0, 0.0, depth_m, depth_m, 0.0, 0.0])
    return P.Protocol(name, float(knots[-1]), knots, depth)


def load_hold(rate_m_per_s: float, depth_m: float, hold_s: float, name: str) -> P.Protocol:
    """Return a ramp at ``rate_m_per_s`` (m/s) to ``depth_m`` (m) and a hold, no unloading.

    0.3 s at rest before: a loading-only test (relaxation, or a step into a hold).
    """
    t_in = depth_m / rate_m_per_s
    knots = np.array([0.0, 0.3, 0.3 + t_in, 0.3 + t_in + hold_s])
    return P.Protocol(name, float(knots[-1]), knots, np.array([0.0, 0.0, depth_m, depth_m]))


def seed_experiment_protocols(depth_scale: float = 1.0, hold_s: float = 8.0) -> list[P.Protocol]:
    """Return the four experiments of one synthetic specimen (see module docstring)."""
    mm_min = P.MM_PER_MIN
    return [
        load_hold_unload(20 * mm_min, 3.6e-3 * depth_scale, hold_s, 'ramp20'),
        load_hold_unload(100 * mm_min, 3.6e-3 * depth_scale, hold_s, 'ramp100'),
        load_hold_unload(750 * mm_min, 4.0e-3 * depth_scale, 2.5 * hold_s, 'step750'),
        load_hold_unload(100 * mm_min, 3.6e-3 * depth_scale, hold_s, 'ramp100-repeat'),
    ]


# Ground truth of the base models: Table 10.1-sized stiffness, but relaxation times that
# differ (0.3 s and 100 s; Table 10.1's linear set has 173 s and 196 s, which a fit cannot
# tell apart), so that a missing third time scale or rate dependence is visible.
SYNTH_BASE_VALUES = {
    'wiechert-linear': {
        'k0': 4.86,
        'k1': 57.81,
        'b1': 57.81 * 0.3,
        'k2': 53.32,
        'b2': 53.32 * 100.0,
    },
    'wiechert-nonlinear': {
        'k0': 2.03,
        'k1': 2.0,
        'b1': 2.0 * 0.6,
        'k2': 1.0,
        'b2': 60.0,
        'kappa0': 909.9,
        'kappa1': 900.0,
        'kappa2': 500.0,
    },
    'maxwell': {'k1': 57.81, 'b1': 57.81 * 3.0},
    'sls': {'k0': 4.86, 'k1': 57.81, 'b1': 57.81 * 3.0},
}

# Values that make each hidden effect clearly present (for a Table 10.1-sized specimen).
TRUE_EFFECT_VALUES = {
    'progressive_stiffness': {'kappa0': 700.0, 'kappa1': 900.0, 'kappa2': 500.0, 'kappa3': 500.0},
    'extra_relaxation': {'k3': 150.0, 'b3': 150.0 * 5.0, 'kappa3': 600.0},
    'residual_stress': {'k0': 40.0, 'kappa0': 600.0},
    'lateral_tension': {'klat': 6e4, 'xlat': 2.4e-3},
    'damage_softening': {'damage': 0.12},
    'contact_offset': {'offset': 3e-4},
    'sensor_lag': {'tau_sensor': 0.25},
    'force_bias': {'bias': 0.03, 'bias_rate': 1e-3},  # bias_rate: the drift form only
    'rate_dependent_damping': {'nrate': 0.45},
}


def true_parameters(spec: ModelSpec, base_values: dict | None = None, scale: dict | None = None):
    """Return the ground truth for a spec.

    Ground truth for a spec: the base preset's defaults (or ``base_values``) plus each
    effect's TRUE_EFFECT_VALUES, each multiplied by ``scale[name]`` if given.
    """
    built = spec.build()
    values = dict(default_parameters(preset(spec.base)).values())
    values.update(SYNTH_BASE_VALUES.get(spec.base, {}))
    values.update(base_values or {})
    kinds = [split_effect(e)[0] for e in spec.effects]  # in order; the values serve every form
    for e in kinds:
        for k, v in TRUE_EFFECT_VALUES.get(e, {}).items():
            (
                values.setdefault(k, v)
                if k.startswith(('k', 'b')) and k in values
                else values.__setitem__(k, v)
            )
    for n in built.parameter_names:
        if n not in values:
            values[n] = TRUE_EFFECT_VALUES.get(
                next((e for e in kinds if n in TRUE_EFFECT_VALUES.get(e, {})), ''), {}
            ).get(n, initial_guess(built, [_dummy()])[n])
    for k, f in (scale or {}).items():
        values[k] *= f
    return parameters_for(built, {n: values[n] for n in built.parameter_names}, 'truth')


def _dummy() -> Experiment:
    t = np.linspace(0, 10, 11)
    return Experiment('', '', 0, t, t * 4e-4, t * 0.1)


def ar1_noise(rng: np.random.Generator, n: int, sigma_N: float, rho: float) -> np.ndarray:
    """Return ``n`` samples of stationary AR(1) noise of standard deviation ``sigma_N`` (N).

    ``e[i] = rho e[i-1] + sqrt(1 - rho^2) sigma w[i]`` with white Gaussian ``w``, started
    from the stationary distribution: lag-1 correlation ``rho`` between samples (a sensor
    filter or a drifting amplifier sampled faster than it settles).
    """
    if not 0.0 <= rho < 1.0:
        raise ValueError(f'noise lag-1 correlation rho = {rho!r}: expected 0 <= rho < 1')
    w = rng.normal(0.0, sigma_N, n)
    if rho == 0.0 or n == 0:
        return w
    from scipy.signal import lfilter

    w[1:] *= math.sqrt(1.0 - rho * rho)
    return lfilter([1.0], [1.0, -rho], w)


def synthesize(
    spec: ModelSpec,
    noise_N: float = 0.005,
    seed: int = 0,
    params=None,
    protocols: list[P.Protocol] | None = None,
    specimen: str = 'S1',
    rate_hz: float = DAQ_RATE_HZ,
    noise_rho: float = 0.0,
    specimens: list[str] | None = None,
) -> tuple[list[Experiment], object]:
    """Experiments simulated with ``spec`` (its effects hidden in the data) plus noise.

    ``noise_N`` is the noise's standard deviation (N), ``noise_rho`` its lag-1 correlation
    between samples (0: white; see :func:`ar1_noise`), ``rate_hz`` the sampling rate.
    ``specimens`` names each protocol's specimen (default: all ``specimen``); each
    specimen's experiments are numbered in order from 0 (what damage counts).

    Returns
    -------
    experiments : list of Experiment
    params : ParameterSet
        The ground truth used.
    """
    protocols = protocols or seed_experiment_protocols()
    params = params if params is not None else true_parameters(spec)
    names = list(specimens) if specimens is not None else [specimen] * len(protocols)
    if len(names) != len(protocols):
        raise ValueError(f'{len(names)} specimen names for {len(protocols)} protocols')
    exps = []
    for proto, name in zip(protocols, names):
        t, depth = proto.sample(rate_hz, include_knots=False)
        index = sum(e.specimen == name for e in exps)
        exps.append(Experiment(name, proto.name, index, t, depth, np.zeros_like(t), 'synthetic'))
    clean = spec.build().simulate(params, exps, max_step_s=1e-3)
    rng = np.random.default_rng(seed)
    out = [e.with_force(f + ar1_noise(rng, f.size, noise_N, noise_rho), f'synthetic {spec.name}')
           for e, f in zip(exps, clean)]
    return out, params
