"""A springpot (Scott-Blair fractional element) in parallel with the tissue: a wrapper.

Soft tissues and muscle relax as power laws of time, not as a few exponentials: the
springpot's stress is ``c D^alpha strain`` (a fractional derivative of order alpha between
a spring, 0, and a dashpot, 1), i.e. a relaxation modulus ``G(t) = c t^-alpha / Gamma(1 -
alpha)``. For a strain that is linear between samples, the stress at each sample is exact
in closed form (the convolution of G with each interval's constant rate), so no history
grid is needed. O(n^2) in the samples: meant for records of hundreds of samples.

``tissue-sim diagnose ../shared/data/external/titin-muscle --model wiechert-nonlinear
--effects examples/effects/springpot.py`` (docs/effects.md).
"""

from math import gamma

import numpy as np

from tissue_sim_ros.core.identification.effect_api import Effect, EffectParameter, Wrapper


def springpot_stress(time_s, strain, c, alpha):
    """Return ``c D^alpha strain`` at the samples for a strain linear between them."""
    t = np.asarray(time_s, dtype=float)
    rate = np.diff(strain) / np.diff(t)  # constant on each interval
    out = np.zeros_like(t)
    for n in range(1, t.size):
        a, b = t[n] - t[:n], t[n] - t[1:n + 1]  # each interval's ends, measured back from t_n
        out[n] = np.sum(rate[:n] * (a ** (1.0 - alpha) - b ** (1.0 - alpha)))
    return c * out / gamma(2.0 - alpha)


def with_springpot(force_N, ctx):
    """Return the tissue's force plus the springpot's on the experiment's depth history."""
    ex, v = ctx.experiment, ctx.values
    return force_N + springpot_stress(ex.time_s, ex.depth_m, v['c_sp'], v['alpha_sp'])


EFFECTS = [
    Effect(
        'springpot',
        'Power-law relaxation (springpot, fractional element)',
        'Hierarchical structures (titin, collagen networks) relax over every time scale at'
        ' once: a fractional element c D^alpha in parallel, whose relaxation modulus falls'
        ' like t^-alpha, instead of one more exponential.',
        'Residual that changes with the loading rate over decades and, in holds, decays'
        ' like a power of time: too high early and too low late for any few exponentials.',
        "Scott Blair (1947); Nekouzadeh et al. (2007) J Biomech 40:3070; the data set's"
        ' authors fit power laws (beards-lab/TitinViscoelasticity, evalPowerFit.m).',
        'wrapper',
        parameters=(
            EffectParameter('c_sp', 'N s^alpha/m', 0.0, 1e9,
                            lambda d: 0.3 * d.peak_force_N / d.peak_depth_m,
                            'springpot coefficient'),
            EffectParameter('alpha_sp', '-', 0.01, 0.99, 0.2,
                            'fractional order: 0 a spring, 1 a dashpot'),
        ),
        wrapper=Wrapper(force=with_springpot),
    ),
]
