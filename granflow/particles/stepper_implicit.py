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
spring stretched the other way, a contact opened). Which root is the more accurate depends
on how many explicit bounds a step spans (``benchmarks/README.md``, the ``gamma`` table of
``implicit_springs.py``: the small root at a few bounds, Verwer's at tens); the engine's
``"auto"`` choice runs the implicit path at many bounds, hence Verwer's.

Time step: ``dt <= prm.dt_c`` (the engine's bound,
:meth:`~granflow.particles.controller.StepController.contact_time`), and the displacement limit on
the stage-1 velocities ``k1`` (which depend on ``dt``: a step whose ``k1`` moves a disk, or a
resisted top wall, by more than the limit is shortened and its stage 1 solved again; the step is
chosen from the last one's velocities, with a 10 % slack on the limit so that a step is rarely
solved twice, ``out.retries`` counts those). The next step is at most 1.25 times the last one, and
stays the same when the last velocities would not allow that.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
from numba import njit

from granflow.particles import forces
from granflow.particles.contact_stiffness import add_contact_stiffness, apply_contact_stiffness
from granflow.particles.lubricated_solve import (
    SolveState,
    assemble_state,
    solve_again,
    solve_state,
    write_velocities,
)
from granflow.particles.step_loop import (
    parameters,
    run_steps,
    top_wall_force,
    wall_drag,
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


@njit(inline="always")
def first_stage(pair_forces, s, aux, H0, remaining, worst, out):
    """``first`` of ROS2: stage 1, ``(R_n + g h K_n) k1 = b_n``, solved again on a
    shorter step while ``k1`` moves a disk (or a resisted wall) past the displacement limit;
    the next step's length (``aux.work.dt_next``) from this one's velocities."""
    state_a, gamma, kappa_eff, contact_lub, ws = (
        aux.state_a,
        aux.gamma,
        aux.kappa_eff,
        aux.contact_lub,
        aux.work,
    )
    p = s.par
    dmax = p.dmax
    kappa_lx = p.kappa_lx
    ov = pair_forces(s.pos, s.radii, s.pairs, s.xi, p.width, p.k_n, p.k_t, p.mu, s.force,
                     s.torque, s.fpair)  # fmt: skip
    worst = max(worst, ov)
    Fw = top_wall_force(s.fpair, s.top_pairs)
    dt = min(p.dt_c, ws.dt_next[0])
    vy0 = 0.0
    vmax = 0.0
    for attempt in range(MAX_TRIES):
        dt = min(dt, remaining)
        assemble_state(state_a, s.pos, s.radii, s.pairs, p.width, s.c_t, s.c_r, s.n_mobile,
                       s.top_start, p.shear, p.shear * H0, s.force, s.torque, Fw - p.P_lx,
                       kappa_eff, contact_lub)  # fmt: skip
        add_contact_stiffness(
            s.pos, s.radii, s.pairs, s.xi, p.width, s.n_mobile, s.top_start, p.k_n, p.k_t, p.mu,
            aux.with_friction, gamma * dt, p.shear, p.shear * H0, state_a.slots,
            state_a.data, state_a.rhs, ws.kind,
        )  # fmt: skip
        if solve_state(state_a) != 0:
            return False, dt, False, vy0, Fw, worst
        vmax, vy0 = write_velocities(state_a.x, s.pos, s.n_mobile, s.top_start, p.shear,
                                     s.vel0, s.om0)  # fmt: skip
        shorter = dt
        if vmax * dt > DT_SLACK * dmax:
            shorter = dmax / vmax
        if kappa_lx > 0.0 and abs(vy0) * dt > DT_SLACK * dmax:
            shorter = min(shorter, dmax / abs(vy0))
        if shorter >= dt or attempt == MAX_TRIES - 1:
            break
        out.retries += 1
        dt = shorter
    last = dt >= remaining
    if last:
        dt = remaining
    capped = False
    if kappa_lx <= 0.0 and abs(vy0) * dt > dmax:
        vy0 = math.copysign(dmax / dt, vy0)
        capped = True
    if capped:
        out.capped += 1
    out.F_w = Fw
    out.K_w = 0.0
    out.G = 0.0
    out.v_y = vy0
    # the next step: DT_GROWTH longer if this one's velocities allow it, else the same
    dt_next = DT_GROWTH * dt
    speed = max(vmax, abs(vy0)) if kappa_lx > 0.0 else vmax
    if speed * dt_next > dmax:
        dt_next = dt
    ws.dt_next[0] = dt_next
    return True, dt, last, vy0, Fw, worst


@njit(inline="always")
def second_stage(pair_forces, s, aux, H1, dt, worst):
    """``second`` of ROS2: stage 2, the plain lubricated solve at ``y_n + h k1``."""
    state_m, kappa_eff, contact_lub = aux.state_m, aux.kappa_eff, aux.contact_lub
    p = s.par
    ov = pair_forces(s.pos1, s.radii, s.pairs, s.xi1, p.width, p.k_n, p.k_t, p.mu, s.force,
                     s.torque, s.fpair)  # fmt: skip
    worst = max(worst, ov)
    Fw1 = top_wall_force(s.fpair, s.top_pairs)
    assemble_state(state_m, s.pos1, s.radii, s.pairs, p.width, s.c_t, s.c_r, s.n_mobile,
                   s.top_start, p.shear, p.shear * H1, s.force, s.torque, Fw1 - p.P_lx,
                   kappa_eff, contact_lub)  # fmt: skip
    if solve_state(state_m) != 0:
        return False, 0.0, worst
    _, vy1 = write_velocities(state_m.x, s.pos1, s.n_mobile, s.top_start, p.shear, s.vel1,
                              s.om1)  # fmt: skip
    if p.kappa_lx <= 0.0 and abs(vy1) * dt > p.dmax:
        vy1 = math.copysign(p.dmax / dt, vy1)
    return True, vy1, worst


@njit(inline="always")
def third_stage(spring_rates, s, aux, dt, vy0, vy1):
    """``correct`` of ROS2: stage 3, ``(R_n + g h K_n) z = K_n (V_1 - 2 k1)`` on the
    matrix of stage 1, and the second velocities corrected by ``-g h z``."""
    state_a, gamma, ws = aux.state_a, aux.gamma, aux.work
    p = s.par
    n = s.pos.shape[0]
    m = s.pairs.shape[0]
    n_mobile = s.n_mobile
    top_start = s.top_start
    vel0, om0, vel1, om1 = s.vel0, s.om0, s.vel1, s.om1
    rate0, rate1 = s.rate0, s.rate1
    rvel, rom, zvel, zom, rate_r, rate_z, b2, z = (
        ws.rvel, ws.rom, ws.zvel, ws.zom, ws.rate_r, ws.rate_z, ws.b2, ws.z,
    )  # fmt: skip
    n_unknown = b2.shape[0]
    for i in range(n_mobile):
        rvel[i, 0] = vel1[i, 0] - 2.0 * vel0[i, 0]
        rvel[i, 1] = vel1[i, 1] - 2.0 * vel0[i, 1]
        rom[i] = om1[i] - 2.0 * om0[i]
    for q in range(m):
        rate_r[q, 0] = rate1[q, 0] - 2.0 * rate0[q, 0]
        rate_r[q, 1] = rate1[q, 1] - 2.0 * rate0[q, 1]
    apply_contact_stiffness(s.pos, s.radii, s.pairs, p.width, n_mobile, top_start, p.k_n, p.k_t,
                            ws.kind, rvel, rom, vy1 - 2.0 * vy0, rate_r, b2)  # fmt: skip
    if solve_again(state_a, b2, z) != 0:
        return False, vy1
    for i in range(n_mobile):
        zvel[i, 0] = z[3 * i]
        zvel[i, 1] = z[3 * i + 1]
        zom[i] = z[3 * i + 2]
    z_vy = z[n_unknown - 1] if top_start < n else 0.0
    for k in range(top_start, n):
        zvel[k, 0] = 0.0
        zvel[k, 1] = z_vy
    spring_rates(s.pos, s.radii, s.pairs, zvel, zom, p.width, rate_z)
    gh = gamma * dt
    for i in range(n_mobile):
        vel1[i, 0] -= gh * zvel[i, 0]
        vel1[i, 1] -= gh * zvel[i, 1]
        om1[i] -= gh * zom[i]
    for q in range(m):
        rate1[q, 0] -= gh * rate_z[q, 0]
        rate1[q, 1] -= gh * rate_z[q, 1]
    vy1 -= gh * z_vy
    if p.kappa_lx <= 0.0 and abs(vy1) * dt > p.dmax:
        vy1 = math.copysign(p.dmax / dt, vy1)
    return True, vy1


class Work(NamedTuple):
    """ROS2's own work arrays (beside the loop's :class:`~granflow.particles.step_loop.Step`)."""

    dt_next: np.ndarray  #: (1,) the next step's length
    kind: np.ndarray  #: (m,) int8: the contact state of each pair (add_contact_stiffness)
    rvel: np.ndarray  #: stage 3's right-hand side velocities V_1 - 2 k1
    rom: np.ndarray
    rate_r: np.ndarray
    zvel: np.ndarray  #: stage 3's solution z
    zom: np.ndarray
    rate_z: np.ndarray
    b2: np.ndarray
    z: np.ndarray


class Implicit(NamedTuple):
    """The ROS2 scheme's data (``aux`` of :func:`~granflow.particles.step_loop.run_steps`)."""

    state_a: SolveState  #: solve state of the stage-1 matrix R + g h K
    state_m: SolveState  #: solve state of the plain R of stage 2
    gamma: float  #: ROS2's gamma
    kappa_eff: float  #: the top wall's drag (:func:`~granflow.particles.step_loop.wall_drag`)
    contact_lub: float  #: the squeeze function in contact
    with_friction: bool
    work: Work


@njit(inline="always")
def _work(n, m, n_unknown, out, dt_c):
    dt_next = np.empty(1)
    dt_next[0] = dt_c
    if out.dt > 0.0:
        dt_next[0] = min(dt_c, DT_GROWTH * out.dt)
    return Work(
        dt_next, np.zeros(m, dtype=np.int8), np.zeros((n, 2)), np.zeros(n), np.zeros((m, 2)),
        np.zeros((n, 2)), np.zeros(n), np.zeros((m, 2)), np.zeros(n_unknown),
        np.zeros(n_unknown),
    )  # fmt: skip


@njit(cache=True, nogil=True)
def advance_implicit_frictional(
    layer, wall, prm, strain_goal, max_steps, out, state_a, state_m, gamma, contact_lub=-1.0
):
    """ROS2 steps (:func:`~granflow.particles.step_loop.run_steps`) with Cundall–Strack
    friction; arguments as the lubricated Heun kernel's, with two solve states for the same
    pair list (``state_a``: the stage-1 matrix ``R + g h K``, ``state_m``: the plain ``R`` of
    stage 2; each keeps its own factorisation) and the squeeze function in contact
    ``contact_lub`` of both stages (at this call's ``k_n``; negative: the lubrication frozen at
    zero gap)."""
    par = parameters(prm)
    ws = _work(layer.pos.shape[0], layer.pairs.shape[0], state_a.rhs.shape[0], out, par.dt_c)
    kappa_eff = wall_drag(par.kappa_lx, layer.c_t, layer.n_mobile)
    run_steps(
        first_stage, second_stage, third_stage,
        forces.pair_forces_frictional, forces.spring_rates_frictional,
        layer, wall, prm, strain_goal, max_steps, out,
        Implicit(state_a, state_m, gamma, kappa_eff, contact_lub, True, ws),
    )  # fmt: skip


@njit(cache=True, nogil=True)
def advance_implicit_frictionless(
    layer, wall, prm, strain_goal, max_steps, out, state_a, state_m, gamma, contact_lub=-1.0
):
    """:func:`advance_implicit_frictional` with normal springs only."""
    par = parameters(prm)
    ws = _work(layer.pos.shape[0], layer.pairs.shape[0], state_a.rhs.shape[0], out, par.dt_c)
    kappa_eff = wall_drag(par.kappa_lx, layer.c_t, layer.n_mobile)
    run_steps(
        first_stage, second_stage, third_stage,
        forces.pair_forces_frictionless, forces.spring_rates_none,
        layer, wall, prm, strain_goal, max_steps, out,
        Implicit(state_a, state_m, gamma, kappa_eff, contact_lub, False, ws),
    )  # fmt: skip
