"""Lubricated steps with implicit contact springs: the two-stage Rosenbrock method ROS2.

With lubrication the explicit Heun step (:mod:`granflow.particles.stepper_lubricated`) is
bounded by the fastest contact mode, the tangential spring relaxing against the
``ln(1/delta)`` shear resistance of its pair (about 120 times faster than the normal spring
against its ``1/delta`` dashpot). Here the springs enter the velocity solve implicitly, through
the linearly implicit, L-stable, second-order ROS2 of Verwer et al. (1999), which keeps its order
two for any approximation ``W`` of the Jacobian (a W-method). For the state
``y = (x, H, xi)`` (positions, wall height, tangential springs) with ``dy/dt = f(y)``:

    (I - g h W) k1 = f(y_n)
    (I - g h W) k2 = f(y_n + h k1) - 2 k1
    y_{n+1}        = y_n + h (3/2 k1 + 1/2 k2),

with ``W`` the springs' part of the Jacobian, ``-R^{-1} K`` (``R``: the resistance matrix of
:mod:`granflow.particles.resistance` at ``y_n``, ``K``: the contacts' stiffness of
:mod:`granflow.particles.contact_stiffness`). Written out, one step is

1. ``(R_n + g h K_n) k1 = b_n`` (the usual right-hand side, with ``-g h K U_aff`` for the
   non-affine unknowns): the velocities with the springs' response over ``g h`` included;
2. the usual lubricated solve ``R_1 V_1 = b_1`` at the predicted state ``y_n + h k1``;
3. ``(R_n + g h K_n) z = K_n r``, ``r = V_1 - 2 k1`` (velocities; the spring part from the
   spring rates), on the matrix of stage 1 (its factorisation is reused);

and ``y_{n+1} = y_n + h/2 (k1 + V_1 - g h z)`` for the positions and the wall (the trapezoidal
corrector of the explicit kernel with the second velocity corrected by ``-g h z``), the springs
likewise with the spring rates. Per step: two assemblies, two matrices, three solves (the
explicit step: two and two); the imposed motions (the top wall's ``x``, the shear) are
explicit. Stage 1 carries the imposed sliding of the top wall in the tangential springs of its
contacts (``V_w`` of :func:`add_contact_stiffness`): without it the method is only first order.

``g``: the stability function ``(1 + (1 - 2g) z) / (1 - g z)^2`` vanishes at ``z -> -inf``
(L-stable) for both roots of ``g^2 - 2 g + 1/2 = 0``. Verwer et al.'s ``1 + 1/sqrt(2)``
(:data:`GAMMA`, the default) keeps the stage value ``y_n + h k1`` between ``y_n`` and the stiff
limit; with ``1 - 1/sqrt(2)`` (:data:`GAMMA_SMALL`) it overshoots that limit 2.4 times (a
spring stretched the other way, a contact opened). Measured side by side
(``benchmarks/implicit_springs.py``, the ``gamma`` table: the error of a stiffened layer's
height change after 0.01 strain against a resolved run): at up to 10 explicit bounds the small
root errs 2 to 10 times less (both under 0.5 %); at 30 bounds Verwer's errs 7 % against 13 %
(k_n = 5e5) and 0.9 % against 19 % (5e6); at 100 bounds it depends on the case (one step over
the whole transient at 5e5: 30 % against 4 %; eight steps at 5e6: 1.3 % against 16 %). The
engine's ``"auto"`` choice runs the implicit path at many bounds, hence Verwer's. Both stay
stable at every step tried (up to 100 bounds).

Time step: ``dt <= P_DTC`` (the engine's bound, see :meth:`Simulation._contact_time`), and
the displacement limit on the stage-1 velocities ``k1`` (which depend on ``dt``: a step whose
``k1`` moves a disk, or a resisted top wall, by more than the limit is shortened and its stage 1
solved again; the step is chosen from the last one's velocities, with a 10 % slack on the
limit so that a step is rarely solved twice, ``out[O_RETRIES]`` counts those). The next step
is at most 1.25 times the last one, and stays the same when the last velocities would not
allow that.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from granflow.particles import forces
from granflow.particles import stepper as st
from granflow.particles.contact_stiffness import add_contact_stiffness, apply_contact_stiffness
from granflow.particles.resistance import (
    assemble_state,
    solve_again,
    solve_state,
    write_velocities,
)
from granflow.particles.stepper_lubricated import (
    FREE_WALL_DRAG,
    STATUS_SOLVE_FAILED,
    _top_wall_force,
)

#: ROS2's ``gamma``: Verwer et al.'s root of ``g^2 - 2 g + 1/2`` (the default), and the other
#: one (both L-stable; module docstring)
GAMMA = 1.0 + 1.0 / math.sqrt(2.0)
GAMMA_SMALL = 1.0 - 1.0 / math.sqrt(2.0)
#: growth of the step from one step to the next, and the tries of a step's stage 1
DT_GROWTH = 1.25
MAX_TRIES = 8
#: a stage-1 velocity may move a disk by up to this times the displacement limit before the
#: step is shortened (the step is chosen from the last step's velocities, which change a
#: little from one step to the next: without the slack every other step would be solved twice)
DT_SLACK = 1.1


@njit(nogil=True)
def _advance_implicit_impl(
    pair_forces,
    spring_rates,
    with_friction,
    pos,
    radii,
    c_t,
    c_r,
    n_mobile,
    top_start,
    top_base_x,
    wall,
    pairs,
    top_pairs,
    xi,
    na,
    prm,
    strain_goal,
    max_steps,
    out,
    state_a,
    state_m,
    gamma,
    contact_lub,
):
    """ROS2 steps; arguments and returns as the lubricated Heun kernel, with two solve states
    for the same pair list (``state_a``: the stage-1 matrix ``R + g h K``, ``state_m``: the
    plain ``R`` of stage 2; each keeps its own factorisation) and the squeeze function in
    contact ``contact_lub`` of both stages (at this call's ``k_n``; negative: the lubrication
    frozen at zero gap)."""
    n = pos.shape[0]
    m = pairs.shape[0]
    width, k_n, k_t, mu, P_lx, kappa_lx, dmax, dt_c, shear, skin, reach, abort = st.parameters(prm)
    kappa_eff = kappa_lx
    if kappa_eff <= 0.0:
        kappa_eff = FREE_WALL_DRAG * np.sum(c_t[:n_mobile])
    x_a = state_a[13]
    x_m = state_m[13]
    rhs_a = state_a[12]
    n_unknown = rhs_a.shape[0]
    force = np.zeros((n, 2))
    torque = np.zeros(n)
    fpair = np.zeros((m, 2))
    vel0 = np.zeros((n, 2))
    om0 = np.zeros(n)
    vel1 = np.zeros((n, 2))
    om1 = np.zeros(n)
    zvel = np.zeros((n, 2))
    zom = np.zeros(n)
    rvel = np.zeros((n, 2))
    rom = np.zeros(n)
    rate0 = np.zeros((m, 2))
    rate1 = np.zeros((m, 2))
    rate_r = np.zeros((m, 2))
    rate_z = np.zeros((m, 2))
    kind = np.zeros(m, dtype=np.int8)
    b2 = np.zeros(n_unknown)
    z = np.zeros(n_unknown)
    pos1 = pos.copy()
    xi1 = xi.copy()
    worst = out[st.O_OVERLAP]
    dt_next = dt_c
    if out[st.O_DT] > 0.0:
        dt_next = min(dt_c, DT_GROWTH * out[st.O_DT])
    steps = 0
    failed = False
    out[st.O_STATUS] = st.STATUS_MAX_STEPS
    while steps < max_steps:
        remaining = strain_goal - out[st.O_STRAIN]
        if remaining <= 0.0:
            out[st.O_STATUS] = st.STATUS_GOAL
            break
        H0 = wall[st.W_H]
        off0 = wall[st.W_OFFSET]
        st.set_top_wall(pos, top_start, top_base_x, off0, H0, width)
        ov = pair_forces(pos, radii, pairs, xi, width, k_n, k_t, mu, force, torque, fpair)
        worst = max(worst, ov)
        Fw = _top_wall_force(fpair, top_pairs)
        dt = min(dt_c, dt_next)
        vy0 = 0.0
        vmax = 0.0
        for attempt in range(MAX_TRIES):
            dt = min(dt, remaining)
            assemble_state(state_a, pos, radii, pairs, width, c_t, c_r, n_mobile, top_start,
                           shear, shear * H0, force, torque, Fw - P_lx, kappa_eff,
                           contact_lub)  # fmt: skip
            add_contact_stiffness(
                pos, radii, pairs, xi, width, n_mobile, top_start, k_n, k_t, mu, with_friction,
                gamma * dt, shear, shear * H0, state_a[2], state_a[11], rhs_a, kind,
            )  # fmt: skip
            if solve_state(state_a) != 0:
                failed = True
                break
            vmax, vy0 = write_velocities(x_a, pos, n_mobile, top_start, shear, vel0, om0)
            shorter = dt
            if vmax * dt > DT_SLACK * dmax:
                shorter = dmax / vmax
            if kappa_lx > 0.0 and abs(vy0) * dt > DT_SLACK * dmax:
                shorter = min(shorter, dmax / abs(vy0))
            if shorter >= dt or attempt == MAX_TRIES - 1:
                break
            out[st.O_RETRIES] += 1
            dt = shorter
        if failed:
            break
        last = dt >= remaining
        if last:
            dt = remaining
        capped = False
        if kappa_lx <= 0.0 and abs(vy0) * dt > dmax:
            vy0 = math.copysign(dmax / dt, vy0)
            capped = True
        if capped:
            out[st.O_CAPPED] += 1
        out[st.O_FW] = Fw
        out[st.O_KW] = 0.0
        out[st.O_G] = 0.0
        out[st.O_VY] = vy0
        # stage 1 done: k1 = (vel0, om0, vy0), its spring rates at y_n
        st.set_wall_velocity(vel0, top_start, shear * H0, vy0)
        spring_rates(pos, radii, pairs, vel0, om0, width, rate0)
        st.predictor(pos, xi, vel0, rate0, dt, n_mobile, pos1, xi1)
        H1 = H0 + dt * vy0
        off1 = off0 + dt * shear * H0
        st.set_top_wall(pos1, top_start, top_base_x, off1, H1, width)
        # stage 2: f at the predicted state (the plain lubricated solve)
        ov = pair_forces(pos1, radii, pairs, xi1, width, k_n, k_t, mu, force, torque, fpair)
        worst = max(worst, ov)
        Fw1 = _top_wall_force(fpair, top_pairs)
        assemble_state(state_m, pos1, radii, pairs, width, c_t, c_r, n_mobile, top_start, shear,
                       shear * H1, force, torque, Fw1 - P_lx, kappa_eff, contact_lub)  # fmt: skip
        if solve_state(state_m) != 0:
            failed = True
            break
        _, vy1 = write_velocities(x_m, pos1, n_mobile, top_start, shear, vel1, om1)
        if kappa_lx <= 0.0 and abs(vy1) * dt > dmax:
            vy1 = math.copysign(dmax / dt, vy1)
        st.set_wall_velocity(vel1, top_start, shear * H1, vy1)
        spring_rates(pos1, radii, pairs, vel1, om1, width, rate1)
        # stage 3: (R_n + g h K_n) z = K_n (V_1 - 2 k1)
        for i in range(n_mobile):
            rvel[i, 0] = vel1[i, 0] - 2.0 * vel0[i, 0]
            rvel[i, 1] = vel1[i, 1] - 2.0 * vel0[i, 1]
            rom[i] = om1[i] - 2.0 * om0[i]
        for p in range(m):
            rate_r[p, 0] = rate1[p, 0] - 2.0 * rate0[p, 0]
            rate_r[p, 1] = rate1[p, 1] - 2.0 * rate0[p, 1]
        apply_contact_stiffness(pos, radii, pairs, width, n_mobile, top_start, k_n, k_t, kind,
                                rvel, rom, vy1 - 2.0 * vy0, rate_r, b2)  # fmt: skip
        if solve_again(state_a, b2, z) != 0:
            failed = True
            break
        for i in range(n_mobile):
            zvel[i, 0] = z[3 * i]
            zvel[i, 1] = z[3 * i + 1]
            zom[i] = z[3 * i + 2]
        z_vy = z[n_unknown - 1] if top_start < n else 0.0
        for k in range(top_start, n):
            zvel[k, 0] = 0.0
            zvel[k, 1] = z_vy
        spring_rates(pos, radii, pairs, zvel, zom, width, rate_z)
        gh = gamma * dt
        for i in range(n_mobile):
            vel1[i, 0] -= gh * zvel[i, 0]
            vel1[i, 1] -= gh * zvel[i, 1]
            om1[i] -= gh * zom[i]
        for p in range(m):
            rate1[p, 0] -= gh * rate_z[p, 0]
            rate1[p, 1] -= gh * rate_z[p, 1]
        vy1 -= gh * z_vy
        if kappa_lx <= 0.0 and abs(vy1) * dt > dmax:
            vy1 = math.copysign(dmax / dt, vy1)
        st.corrector(pos, pos1, xi, na, wall, vel0, vel1, rate0, rate1, vy0, vy1, H0, H1, off0,
                     Fw, dt, shear, width, n_mobile)  # fmt: skip
        out[st.O_STRAIN] = strain_goal if last else out[st.O_STRAIN] + dt
        if not last:
            out[st.O_DT] = dt
        # the next step: DT_GROWTH longer if this one's velocities allow it, else the same
        dt_next = DT_GROWTH * dt
        speed = max(vmax, abs(vy0)) if kappa_lx > 0.0 else vmax
        if speed * dt_next > dmax:
            dt_next = dt
        steps += 1
        if st.needs_rebuild(na, n_mobile, wall, reach, skin):
            out[st.O_STATUS] = st.STATUS_REBUILD
            break
        if worst > abort:
            out[st.O_STATUS] = st.STATUS_OVERLAP
            break
    if failed:
        out[st.O_STATUS] = STATUS_SOLVE_FAILED
    st.set_top_wall(pos, top_start, top_base_x, wall[st.W_OFFSET], wall[st.W_H], width)
    out[st.O_STEPS] += steps
    out[st.O_OVERLAP] = worst


@njit(cache=True, nogil=True)
def advance_implicit_frictional(
    pos, radii, c_t, c_r, n_mobile, top_start, top_base_x, wall, pairs, top_pairs, xi, na, prm,
    strain_goal, max_steps, out, state_a, state_m, gamma, contact_lub=-1.0,
):  # fmt: skip
    """:func:`_advance_implicit_impl` with Cundall–Strack friction."""
    _advance_implicit_impl(
        forces.pair_forces_frictional, forces.spring_rates_frictional, True,
        pos, radii, c_t, c_r, n_mobile, top_start, top_base_x, wall, pairs, top_pairs, xi, na,
        prm, strain_goal, max_steps, out, state_a, state_m, gamma, contact_lub,
    )  # fmt: skip


@njit(cache=True, nogil=True)
def advance_implicit_frictionless(
    pos, radii, c_t, c_r, n_mobile, top_start, top_base_x, wall, pairs, top_pairs, xi, na, prm,
    strain_goal, max_steps, out, state_a, state_m, gamma, contact_lub=-1.0,
):  # fmt: skip
    """:func:`_advance_implicit_impl` with normal springs only."""
    _advance_implicit_impl(
        forces.pair_forces_frictionless, forces.spring_rates_none, False,
        pos, radii, c_t, c_r, n_mobile, top_start, top_base_x, wall, pairs, top_pairs, xi, na,
        prm, strain_goal, max_steps, out, state_a, state_m, gamma, contact_lub,
    )  # fmt: skip
