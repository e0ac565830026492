"""Compiled time-stepping kernels.

Compiled time-stepping kernels: the one physics behind simulate(), the Stepper and
the distributed model.

Model (parallel form, see models.py): tissue surface deformation ``x0`` (m), equilibrium
springs ``g_e(x0)``, an equilibrium damper ``c``, and Maxwell branches whose spring
deformation ``d_i`` obeys ``dd_i/dt = dx0/dt - g_i(d_i)/b_i`` (seed Eq. 10.17 written
in spring deformations ``d_i = x0 - x_i``). Force (Eq. 10.18 generalised)::

    F = sum_e g_e(x0) + c dx0/dt + sum_i g_i(d_i),   g(x) = k x exp(kappa |x|).

Time discretisation (fixed step h, depth linear within a step):

* A branch step is an exponential Rosenbrock-Euler step: with ``lam = g'(d)/b`` and
  ``r = v - g(d)/b``, ``d+ = d + h phi1(-h lam) r``, ``phi1(z) = (e^z - 1)/z``. For a
  linear spring this is the exact solution (so linear models are exact for
  piecewise-linear input), and it is unconditionally stable: as ``b/k -> 0`` it tends
  to the quasi-static branch instead of blowing up. For exponential springs the step
  is split so that ``kappa |dd| <= DELTA_MAX`` per sub-step (accuracy, not stability).
* Unilateral contact: the force is monotone in the end-of-step surface position X.
  If the tool position gives F >= 0 the tissue follows the tool; otherwise the surface
  is free and X solves F(X) = 0 (a scalar, bracketed root), i.e. the surface moves on
  the tissue's own dynamics and the force is exactly 0.

Parameter vector ``p``: ``[ne, nb, c, bonded, k_e(ne), kappa_e(ne), onset_e(ne), k_i(nb),
kappa_i(nb), b_i(nb), n_i(nb), nh, nh x (family, A0, H0, c0..c5)]``; ``bonded = 1`` glues
the tool to the surface (bilateral: the tissue may pull); ``onset_e >= 0`` makes an
equilibrium element a gated quadratic spring (eq_force); ``n_i != 1`` makes a branch
dashpot a power law (force b v_ref (|u|/v_ref)^n); the ``nh`` trailing blocks are
finite-strain equilibrium springs (hyper_force: an incompressible cylinder of area A0 and
height H0 in uniaxial stress, law family and coefficients as in hyperelastic.py). User
element laws (element_laws.py) follow: ``nl, nl x (slot, npar, c_0..c_npar-1)``, read by
``user_total`` in the kernel family compiled for those laws.
State vector ``s``: ``[x0, in_contact, d_i(nb), scratch d_i(nb), e_i(nb), scratch e_i(nb)]``
with ``e_i = exp(kappa_i |d_i|)`` kept so each step costs one exponential per branch.
"""

from __future__ import annotations

import math

from numba import njit
import numpy as np


# Beyond kappa*|x| = EXP_ARG_MAX an exponential spring continues along its tangent, so
# forces stay finite for any input (e^40 ~ 2e17: far beyond any physical force).
EXP_ARG_MAX = 40.0
# Largest kappa*|dd| per sub-step of an exponential branch, and the cap on sub-steps.
DELTA_MAX = 0.02
SUBSTEPS_MAX = 4096
ROOT_ITER_MAX = 200
# Free-surface probe below the last surface position (m): more than a surface moves in a step.
FREE_PROBE_M = 1e-5

P_HEAD = 4  # ne, nb, c, bonded
# Power-law dashpots: reference velocity at which b is the linear damping (m/s), and the
# force below which the damper law is regularised (its slope is singular at 0 for n > 1),
# as a fraction of the branch's b * V_REF at most POWER_RATE_FLOOR_MAX: on its own the
# floor in newtons made a branch of negligible stiffness and damping (b ~ 1e-12 N s/m,
# where fits wander) creep at ~1 m/s, which cost POWER_SUBSTEPS_MAX sub-steps per step and
# made one candidate fit 60x slower. Below the cap (b > 1 N s/m) the floor is unchanged.
V_REF_M_PER_S = 1e-3
POWER_FORCE_FLOOR_N = 1e-12
POWER_RATE_FLOOR_MAX = 1e-9
POWER_DELTA_MAX = 0.05
POWER_D_FLOOR_M = 1e-4
POWER_SUBSTEPS_MAX = 256
# Finite-strain springs: block layout and law families (coefficients c0..c5, in Pa):
# invariant  W1 = C10 + 2 C20 x + 3 C30 x^2, W2 = C01 (x = I1 - 3): c = C10, C01, C20, C30;
# ogden      sigma = sum mu_i (lam^(a_i - 1) - lam^(-a_i/2 - 1)): c = mu1..mu3, a1..a3;
# exponential W1 = C1 C2 exp(C2 x), W2 = -w C1 C2 / 2: c = C1, C2, w (1 Veronda-Westmann,
#             0 Humphrey).
HYPER_SLOTS = 9
FAMILY_INVARIANT = 0
FAMILY_OGDEN = 1
FAMILY_EXPONENTIAL = 2
# Outside this stretch range the force continues along its tangent (finite for any input;
# 90 % compression is beyond any indentation these laws are fitted to).
LAM_MIN = 0.1
LAM_MAX = 3.0
LAM_DIFF = 1e-6
STATE_X0 = 0
STATE_CONTACT = 1
STATE_D = 2
STATE_SIZE_BASE = 2


@njit(cache=True, inline='always', error_model='numpy')
def spring_force(k, kappa, x):
    """Force (N) of a spring with stiffness k (N/m), exponent kappa (1/m) at deformation x (m)."""
    ax = abs(x)
    z = kappa * ax
    if z <= EXP_ARG_MAX:
        return k * x * math.exp(z)
    xc = EXP_ARG_MAX / kappa
    fc = k * xc * math.exp(EXP_ARG_MAX)
    slope = k * math.exp(EXP_ARG_MAX) * (1.0 + EXP_ARG_MAX)
    f = fc + slope * (ax - xc)
    return f if x >= 0.0 else -f


@njit(cache=True, inline='always', error_model='numpy')
def spring_slope(k, kappa, x):
    """Tangent stiffness dF/dx (N/m) of the same spring."""
    z = min(kappa * abs(x), EXP_ARG_MAX)
    return k * math.exp(z) * (1.0 + z)


@njit(cache=True, inline='always', error_model='numpy')
def eq_force(k, kappa, onset, x):
    """Return the force of an equilibrium element (N).

    Equilibrium element: a spring, or (onset >= 0) a gated quadratic spring
    ``k (x - onset)^2`` for x > onset, 0 below (stiffening that sets in at a depth).
    """
    if onset >= 0.0:
        s = x - onset
        return k * s * s if s > 0.0 else 0.0
    return spring_force(k, kappa, x)


@njit(cache=True, error_model='numpy')
def hyper_stress(family, c, o, lam):
    """Engineering stress (Pa) of a finite-strain law at stretch lam (coefficients c[o:o+6])."""
    if family == FAMILY_OGDEN:
        s = 0.0
        for i in range(3):
            mu = c[o + i]
            if mu != 0.0:
                a = c[o + 3 + i]
                s += mu * (lam ** (a - 1.0) - lam ** (-0.5 * a - 1.0))
        return s
    i1 = lam * lam + 2.0 / lam
    x = i1 - 3.0
    if family == FAMILY_INVARIANT:
        w1 = c[o] + 2.0 * c[o + 2] * x + 3.0 * c[o + 3] * x * x
        w2 = c[o + 1]
    else:
        g = c[o] * c[o + 1]
        w1 = g * math.exp(min(c[o + 1] * x, EXP_ARG_MAX))
        w2 = -0.5 * c[o + 2] * g
    return 2.0 * (lam - 1.0 / (lam * lam)) * (w1 + w2 / lam)


@njit(cache=True, error_model='numpy')
def hyper_force(p, o, x):
    """Force (N, positive in compression) of the finite-strain block at p[o:] at depth x (m).

    ``F = -A0 sigma_eng(1 - x / H0)``; beyond [LAM_MIN, LAM_MAX] along the tangent.
    """
    family = int(p[o])
    area = p[o + 1]
    height = p[o + 2]
    lam = 1.0 - x / height
    if lam < LAM_MIN or lam > LAM_MAX:
        edge = LAM_MIN if lam < LAM_MIN else LAM_MAX
        s0 = hyper_stress(family, p, o + 3, edge)
        ds = (hyper_stress(family, p, o + 3, edge + LAM_DIFF)
              - hyper_stress(family, p, o + 3, edge - LAM_DIFF)) / (2.0 * LAM_DIFF)
        return -area * (s0 + ds * (lam - edge))
    return -area * hyper_stress(family, p, o + 3, lam)


@njit(cache=True, inline='always', error_model='numpy')
def hyper_total(p, x):
    """Sum of the finite-strain blocks' forces (N) at depth x (m)."""
    ne = int(p[0])
    nb = int(p[1])
    o = P_HEAD + 3 * ne + 4 * nb
    if o >= p.size:
        return 0.0
    f = 0.0
    for j in range(int(p[o])):
        f += hyper_force(p, o + 1 + HYPER_SLOTS * j, x)
    return f


@njit(cache=True, inline='always', error_model='numpy')
def user_total(p, x, v):
    """Force (N) of the user element laws at depth x (m) and rate v (m/s): none here.

    element_laws.py compiles a kernel family per set of user laws from this module's
    source, with this name bound to the laws' sum (the user blocks follow the finite-strain
    ones in p); in the catalog's kernels it is 0 and compiles away.
    """
    return 0.0


@njit(cache=True, inline='always', error_model='numpy')
def _phi1_neg(z):
    """Return (1 - exp(-z))/z for z >= 0.

    (1 - exp(-z))/z for z >= 0; a series below 1e-4 (relative error < 1e-14), where
    slow branches (tau >> h) spend nearly all their steps.
    """
    if z < 1e-4:
        return 1.0 - z * (0.5 - z / 6.0)
    return -math.expm1(-z) / z


@njit(cache=True, inline='always', error_model='numpy')
def _exp_of(kappa, d):
    return math.exp(min(kappa * abs(d), EXP_ARG_MAX))


@njit(cache=True, inline='always', error_model='numpy')
def _force_e(k, kappa, d, e):
    """Spring force from a precomputed e = exp(min(kappa |d|, EXP_ARG_MAX))."""
    if kappa * abs(d) <= EXP_ARG_MAX:
        return k * d * e
    return spring_force(k, kappa, d)


@njit(cache=True, inline='always', error_model='numpy')
def _rosenbrock(d, e, v, h, k, kappa, b):
    """Increment of d over h: one exponential Rosenbrock-Euler step, e = exp(kappa |d|)."""
    z = min(kappa * abs(d), EXP_ARG_MAX)
    g = _force_e(k, kappa, d, e)
    lam = k * e * (1.0 + z) / b
    return h * _phi1_neg(h * lam) * (v - g / b)


@njit(cache=True, inline='always', error_model='numpy')
def _power_rate(d, v, k, kappa, b, n):
    """Return (r, lam) of a power-law dashpot branch.

    (r, lam) of a branch whose damper force is b v_ref (|u|/v_ref)^n sign(u):
    damper velocity u(g) = v_ref (|g|/(b v_ref))^(1/n) sign(g), r = v - u, lam = u'(g) g'(d).
    """
    g = spring_force(k, kappa, d)
    f_ref = b * V_REF_M_PER_S
    q = max(abs(g) / f_ref, min(POWER_FORCE_FLOOR_N / f_ref, POWER_RATE_FLOOR_MAX))
    u = V_REF_M_PER_S * q ** (1.0 / n)
    if g < 0.0:
        u = -u
    elif g == 0.0:
        u = 0.0
    du_dg = (1.0 / n) * q ** (1.0 / n - 1.0) / b
    return v - u, du_dg * spring_slope(k, kappa, d)


@njit(cache=True, error_model='numpy')
def _power_branch(d, v, h, k, kappa, b, n):
    """Advance a power-law dashpot branch in exponential Rosenbrock sub-steps.

    Power-law dashpot branch: exponential Rosenbrock sub-steps sized so the spring force
    changes by at most DELTA_MAX relative (the law is nonlinear even for a linear spring).
    """
    r, lam = _power_rate(d, v, k, kappa, b, n)
    dd = h * _phi1_neg(h * lam) * r
    # relative change of the spring deformation per sub-step <= POWER_DELTA_MAX (deformations
    # below POWER_D_FLOOR_M count as that floor, so a sign change does not explode the count)
    scale = max(kappa, 1.0 / max(abs(d), POWER_D_FLOOR_M))
    m = int(scale * abs(dd) / POWER_DELTA_MAX) + 1
    if m > POWER_SUBSTEPS_MAX:
        m = POWER_SUBSTEPS_MAX
    hs = h / m
    for _ in range(m):
        r, lam = _power_rate(d, v, k, kappa, b, n)
        d = d + hs * _phi1_neg(hs * lam) * r
    return d, _exp_of(kappa, d)


@njit(cache=True, error_model='numpy')
def branch_advance(d, e, v, h, k, kappa, b, n=1.0):
    """One Maxwell branch over a step h (s) at surface rate v (m/s).

    Returns the new spring deformation (m) and its exp(kappa |d|), which the caller
    keeps so the next step needs no second exponential.
    """
    if k == 0.0:
        return d + v * h, 1.0
    if n != 1.0:
        return _power_branch(d, v, h, k, kappa, b, n)
    if kappa == 0.0:
        # exact solution for a linear branch, time constant b/k
        tau = b / k
        return d + (v * tau - d) * -math.expm1(-h / tau), 1.0
    dd = _rosenbrock(d, e, v, h, k, kappa, b)
    n = int(kappa * abs(dd) / DELTA_MAX) + 1
    if n == 1:
        d = d + dd
        return d, _exp_of(kappa, d)
    if n > SUBSTEPS_MAX:
        n = SUBSTEPS_MAX
    hs = h / n
    for _ in range(n):
        d = d + _rosenbrock(d, e, v, hs, k, kappa, b)
        e = _exp_of(kappa, d)
    return d, e


@njit(cache=True, inline='always', error_model='numpy')
def _unbranched_force(p, x, v):
    """Force (N) of the damper, equilibrium and finite-strain elements and user laws.

    At surface position x (m) and rate v (m/s); a trial adds the branches' forces to it in
    their order (replay_history sums in the same order, so its forces are bit for bit).
    """
    ne = int(p[0])
    f = p[2] * v
    for e in range(ne):
        f += eq_force(p[P_HEAD + e], p[P_HEAD + ne + e], p[P_HEAD + 2 * ne + e], x)
    f += hyper_total(p, x)
    f += user_total(p, x, v)
    return f


@njit(cache=True, error_model='numpy')
def _trial_force(p, s, x_end, h):
    """Return the force (N) if the surface moves linearly to x_end over h.

    Force (N) if the surface moves linearly from s[x0] to x_end over h; the branch
    deformations (and their exponentials) at the end go to the scratch part of s.
    """
    ne = int(p[0])
    nb = int(p[1])
    v = (x_end - s[STATE_X0]) / h
    f = _unbranched_force(p, x_end, v)
    base = P_HEAD + 3 * ne
    for i in range(nb):
        k = p[base + i]
        kappa = p[base + nb + i]
        b = p[base + 2 * nb + i]
        di, ei = branch_advance(
            s[STATE_D + i], s[STATE_D + 2 * nb + i], v, h, k, kappa, b, p[base + 3 * nb + i]
        )
        s[STATE_D + nb + i] = di
        s[STATE_D + 3 * nb + i] = ei
        f += _force_e(k, kappa, di, ei)
    return f


@njit(cache=True, error_model='numpy')
def _commit(s, nb, x_end, contact):
    s[STATE_X0] = x_end
    s[STATE_CONTACT] = contact
    for i in range(nb):
        s[STATE_D + i] = s[STATE_D + nb + i]
        s[STATE_D + 2 * nb + i] = s[STATE_D + 3 * nb + i]


@njit(cache=True, error_model='numpy')
def step(p, s, depth_m, h):
    """Advance state s by h (s) with the tool at depth_m (m) at the end; return force (N) >= 0."""
    nb = int(p[1])
    x_prev = s[STATE_X0]
    have_hi = False
    hi, f_hi = x_prev, 0.0
    if p[3] != 0.0 or depth_m >= x_prev - FREE_PROBE_M:
        f = _trial_force(p, s, depth_m, h)
        if f >= 0.0 or p[3] != 0.0:
            _commit(s, nb, depth_m, 1.0)
            return f
        lo, f_lo = depth_m, f
    else:
        # Tool well above the last surface: probe just below the surface, not at the tool,
        # so no trial runs at an absurd surface speed. F increases with X, hence
        # F(probe) < 0 already proves the tool is off the surface.
        lo = x_prev - FREE_PROBE_M
        f_lo = _trial_force(p, s, lo, h)
        span = FREE_PROBE_M
        while f_lo >= 0.0:  # the surface sank faster than the probe: walk down towards the tool
            have_hi, hi, f_hi = True, lo, f_lo
            span *= 2.0
            lo = max(depth_m, lo - span)
            f_lo = _trial_force(p, s, lo, h)
            if lo == depth_m and f_lo >= 0.0:
                _commit(s, nb, depth_m, 1.0)
                return f_lo
    # Free surface: bracket the root of F(X) = 0 above lo, then Illinois false position.
    if not have_hi:
        hi = max(x_prev, lo)
        f_hi = _trial_force(p, s, hi, h)
        span = max(abs(hi - lo), 1e-9)
        it = 0
        while f_hi < 0.0 and it < ROOT_ITER_MAX:
            lo, f_lo = hi, f_hi
            hi = hi + span
            span *= 2.0
            f_hi = _trial_force(p, s, hi, h)
            it += 1
    side = 0
    for _ in range(ROOT_ITER_MAX):
        if f_hi == 0.0 or hi - lo <= 1e-15 + 1e-13 * abs(hi):
            break
        x = (lo * f_hi - hi * f_lo) / (f_hi - f_lo)
        if not (lo < x < hi):
            x = 0.5 * (lo + hi)
        fx = _trial_force(p, s, x, h)
        if fx < 0.0:
            lo, f_lo = x, fx
            if side == -1:
                f_hi *= 0.5
            side = -1
        else:
            hi, f_hi = x, fx
            if side == 1:
                f_lo *= 0.5
            side = 1
    _trial_force(p, s, hi, h)
    _commit(s, nb, hi, 0.0)
    return 0.0


@njit(cache=True, error_model='numpy')
def step_through(p, s, depths_m, h):
    """``step`` once per depth in depths_m (m); return the last force (N), 0 for none."""
    f = 0.0
    for i in range(depths_m.size):
        f = step(p, s, depths_m[i], h)
    return f


@njit(cache=True, error_model='numpy')
def step_through_forces(p, s, depths_m, h, forces):
    """``step`` once per depth in depths_m (m), each step's force (N) into ``forces``."""
    for i in range(depths_m.size):
        forces[i] = step(p, s, depths_m[i], h)


@njit(cache=True, error_model='numpy')
def rest(p, s, depth_m):
    """Put s at rest, every element undeformed, and apply depth_m instantly; return force (N).

    An instantaneous indentation deforms the springs only (dampers cannot move in zero
    time), so every branch spring takes the whole depth.
    """
    ne = int(p[0])
    nb = int(p[1])
    x0 = depth_m if p[3] != 0.0 else max(depth_m, 0.0)
    s[STATE_X0] = x0
    s[STATE_CONTACT] = 1.0 if (depth_m > 0.0 or p[3] != 0.0) else 0.0
    f = 0.0
    for e in range(ne):
        f += eq_force(p[P_HEAD + e], p[P_HEAD + ne + e], p[P_HEAD + 2 * ne + e], x0)
    f += hyper_total(p, x0)
    f += user_total(p, x0, 0.0)  # an instantaneous indentation: laws at zero rate
    base = P_HEAD + 3 * ne
    for i in range(nb):
        e = _exp_of(p[base + nb + i], x0)
        s[STATE_D + i] = x0
        s[STATE_D + nb + i] = x0
        s[STATE_D + 2 * nb + i] = e
        s[STATE_D + 3 * nb + i] = e
        f += spring_force(p[base + i], p[base + nb + i], x0)
    return f


@njit(cache=True, inline='always', error_model='numpy')
def _substeps(dt, max_step_s):
    """(m, h): a sample interval dt (s) split into m >= 1 equal steps h <= max_step_s."""
    m = int(math.ceil(dt / max_step_s - 1e-9))
    if m < 1:
        m = 1
    return m, dt / m


@njit(cache=True, error_model='numpy', nogil=True)
def simulate_history(p, t, depth, max_step_s, force, surface, contact):
    """Force (N) for a depth history; fills force, surface (m) and contact (0/1) arrays.

    Each sample interval is split into equal steps of at most max_step_s, with depth
    interpolated linearly.
    """
    nb = int(p[1])
    s = np.zeros(STATE_SIZE_BASE + 4 * nb)
    force[0] = rest(p, s, depth[0])
    surface[0] = s[STATE_X0]
    contact[0] = s[STATE_CONTACT]
    for j in range(1, t.size):
        m, h = _substeps(t[j] - t[j - 1], max_step_s)
        u0, du = depth[j - 1], depth[j] - depth[j - 1]
        for i in range(1, m):
            step(p, s, u0 + du * (i / m), h)
        f = step(p, s, depth[j], h)  # exactly the sample, not u0 + du rounded
        force[j] = f
        surface[j] = s[STATE_X0]
        contact[j] = s[STATE_CONTACT]


@njit(cache=True, inline='always', error_model='numpy')
def _substep_depth(depth, j, i, m):
    """Tool depth (m) at the end of sub-step i of m in sample interval j (linear within it).

    The last sub-step ends exactly at the sample, not at u0 + du rounded, as in
    simulate_history; the recorded run and its replay must step through the same depths.
    """
    if i == m:
        return depth[j]
    return depth[j - 1] + (depth[j] - depth[j - 1]) * (i / m)


@njit(cache=True, error_model='numpy', nogil=True)
def history_steps(t, max_step_s):
    """Return the number of kernel steps simulate_history takes over the sample times t (s)."""
    n = 0
    for j in range(1, t.size):
        m, _ = _substeps(t[j] - t[j - 1], max_step_s)
        n += m
    return n


@njit(cache=True, error_model='numpy', nogil=True)
def simulate_history_recorded(p, t, depth, max_step_s, force, d_steps, e_steps, contact_steps):
    """simulate_history's force (N), with each step's branch state kept for replay_history.

    Step k (of history_steps(t, max_step_s)) leaves the branch deformations in
    ``d_steps[k]`` (m), their exp(kappa |d|) in ``e_steps[k]`` and 1 in
    ``contact_steps[k]`` where the surface ended the step at the tool, 0 where it was free.
    """
    nb = int(p[1])
    s = np.zeros(STATE_SIZE_BASE + 4 * nb)
    force[0] = rest(p, s, depth[0])
    k = 0
    for j in range(1, t.size):
        m, h = _substeps(t[j] - t[j - 1], max_step_s)
        f = 0.0
        for i in range(1, m + 1):
            f = step(p, s, _substep_depth(depth, j, i, m), h)
            for b in range(nb):
                d_steps[k, b] = s[STATE_D + b]
                e_steps[k, b] = s[STATE_D + 2 * nb + b]
            contact_steps[k] = s[STATE_CONTACT]
            k += 1
        force[j] = f


@njit(cache=True, error_model='numpy', nogil=True)
def replay_history(p, t, depth, max_step_s, changed, d_steps, e_steps, contact_steps, force):
    """simulate_history's force (N) for p, integrating only the branches that changed.

    ``d_steps``, ``e_steps``, ``contact_steps``: a run of simulate_history_recorded on the
    same t, depth and max_step_s with a parameter vector that differs from p only in the
    damper, the equilibrium and finite-strain elements, user laws and the branches flagged
    in ``changed`` (one flag per branch). While both runs keep the surface at the tool, an
    unchanged branch goes through the same states from the same surface path, so its
    recorded state is its state here; a changed branch is integrated. From a step where
    either run's surface is free, every branch is stepped (``step``) to the end. The
    force is bit for bit simulate_history's: the same operations in the same order.
    """
    ne = int(p[0])
    nb = int(p[1])
    bonded = p[3] != 0.0
    base = P_HEAD + 3 * ne
    s = np.zeros(STATE_SIZE_BASE + 4 * nb)
    force[0] = rest(p, s, depth[0])
    synced = True
    k = 0
    for j in range(1, t.size):
        m, h = _substeps(t[j] - t[j - 1], max_step_s)
        f = 0.0
        for i in range(1, m + 1):
            x = _substep_depth(depth, j, i, m)
            x_prev = s[STATE_X0]
            if synced and contact_steps[k] != 0.0 and (bonded or x >= x_prev - FREE_PROBE_M):
                # step's first trial (at the tool), the unchanged branches read, not stepped
                v = (x - x_prev) / h
                f = _unbranched_force(p, x, v)
                for b in range(nb):
                    kb = p[base + b]
                    kappa = p[base + nb + b]
                    if changed[b]:
                        di, ei = branch_advance(s[STATE_D + b], s[STATE_D + 2 * nb + b], v, h,
                                                kb, kappa, p[base + 2 * nb + b],
                                                p[base + 3 * nb + b])
                    else:
                        di, ei = d_steps[k, b], e_steps[k, b]
                    s[STATE_D + nb + b] = di
                    s[STATE_D + 3 * nb + b] = ei
                    f += _force_e(kb, kappa, di, ei)
                if f >= 0.0 or bonded:
                    _commit(s, nb, x, 1.0)
                else:  # this run's surface comes free here: step finds where (trial again)
                    f = step(p, s, x, h)
                    synced = False
            else:
                f = step(p, s, x, h)
                # both surfaces at the tool again only if they never parted: the same states
                synced = synced and contact_steps[k] != 0.0 and s[STATE_CONTACT] != 0.0
            k += 1
        force[j] = f


@njit(cache=True, error_model='numpy')
def distributed_step(p, states, weights, areas, depth_m, h):
    """One step of independent surface cells; return total force (N).

    states: (ncell, 2 + 2 nb) per-cell states; weights: cell depth / tool depth (-);
    areas: cell area times multiplicity (m^2); p is per m^2 of surface.
    """
    total = 0.0
    for c in range(weights.size):
        total += areas[c] * step(p, states[c], depth_m * weights[c], h)
    return total


@njit(cache=True, error_model='numpy')
def rest_cells(p, states, weights, areas, depth_m):
    """Put every cell at rest and apply depth_m instantly; return total force (N)."""
    f = 0.0
    for c in range(weights.size):
        f += areas[c] * rest(p, states[c], depth_m * weights[c])
    return f


@njit(cache=True, error_model='numpy')
def distributed_history(p, t, depth, weights, areas, max_step_s, force):
    """Total force (N) of independent cells for a tool depth history."""
    nb = int(p[1])
    ncell = weights.size
    states = np.zeros((ncell, STATE_SIZE_BASE + 4 * nb))
    force[0] = rest_cells(p, states, weights, areas, depth[0])
    for j in range(1, t.size):
        m, h = _substeps(t[j] - t[j - 1], max_step_s)
        u0, du = depth[j - 1], depth[j] - depth[j - 1]
        for i in range(1, m):
            distributed_step(p, states, weights, areas, u0 + du * (i / m), h)
        f = distributed_step(p, states, weights, areas, depth[j], h)
        force[j] = f


@njit(cache=True, error_model='numpy', nogil=True)
def first_order_lag(t, u, tau):
    """Output (same unit as u) of tau dy/dt = u - y, y(t0) = u(t0), u linear between samples.

    Exact for piecewise-linear input: with slope s over a step of length dt,
    y1 = u1 - tau s + (y0 - u0 + tau s) exp(-dt / tau).
    """
    y = np.empty(u.size)
    y[0] = u[0]
    for j in range(1, u.size):
        dt = t[j] - t[j - 1]
        s = (u[j] - u[j - 1]) / dt
        a = math.exp(-dt / tau)
        y[j] = u[j] - tau * s + (y[j - 1] - u[j - 1] + tau * s) * a
    return y
