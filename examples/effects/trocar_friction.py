"""Trocar friction: a user's effect that the catalog does not have (a wrapper).

In minimally invasive surgery the tool reaches the tissue through a port (trocar); its
seal grips the shaft, so the force sensor outside the body also measures a dry friction
that opposes the tool's motion, in and out of contact alike. The tissue model cannot
produce it: it is no force of the tissue.

Use it with ``tissue-sim diagnose DATA --effects examples/effects/trocar_friction.py``; in
tissue_force_node with ``effects_modules:=examples/effects/trocar_friction.py
model:=wiechert-nonlinear+trocar_friction`` (the per-step form, compiled with numba).
"""

import numpy as np

from tissue_sim_ros.core.identification.effect_api import (Effect, EffectParameter,
                                                           StepUpdate, Wrapper)

#: speed (m/s) over which the friction changes sign: tanh(v / V_SMOOTH) smooths the
#: Coulomb step so that the fit has a derivative (0.2 mm/s, a tenth of the slowest ramp)
V_SMOOTH_M_PER_S = 2e-4


def friction_force(force_N, ctx):
    """Return the measured force: the tissue's plus the port's friction against the motion."""
    ex = ctx.experiment
    speed = np.gradient(ex.depth_m, ex.time_s)  # m/s, > 0 pressing in
    return force_N + ctx.values['friction_N'] * np.tanh(speed / V_SMOOTH_M_PER_S)


def friction_step(force_N, depth_m, step_s, state, friction_N):
    """Return the same per step (tissue_force_node): the speed from the last depth."""
    speed = (depth_m - state[0]) / step_s if state[1] else 0.0  # state[1] = 1: state[0] is set
    state[0], state[1] = depth_m, 1.0
    return force_N + friction_N * np.tanh(speed / V_SMOOTH_M_PER_S)


EFFECTS = [
    Effect(
        'trocar_friction',
        'Friction of the tool shaft in its port (trocar)',
        "The port's seal grips the tool shaft: a dry friction against the motion adds to"
        ' the measured force while the tool moves, in contact or not.',
        'A step of one size at every change of direction: positive while the tool presses'
        ' in, negative while it retracts, zero in holds, also out of contact.',
        'van den Dobbelsteen et al. (2007), Indirect measurement of pinch and pull forces'
        ' at the shaft of laparoscopic graspers, Med Biol Eng Comput 45:1.',
        'wrapper',
        parameters=(
            EffectParameter('friction_N', 'N', 0.0, 5.0, lambda d: 0.05 * d.peak_force_N,
                            'dry friction of the shaft in the port'),
        ),
        wrapper=Wrapper(force=friction_force, step=StepUpdate(friction_step, 2, jit=True)),
    ),
]
