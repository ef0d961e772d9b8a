"""The drag-only time-step kernel: Heun (predictor–corrector) steps of the overdamped dynamics.

A scheme of the one step loop (:func:`granflow.particles.step_loop.run_steps`).

One step from ``(x, xi, H)``: forces at the state, the velocity solve
(:mod:`granflow.particles.resistance`), the top wall's vertical velocity (below), the
tangential-spring rates; an Euler predictor; the same at the predicted state; the trapezoidal
corrector. Second order in ``dt`` for positions, wall height and springs.

Time step: ``dt = min(displacement_limit / max|U - U_inf|, prm.dt_c)`` (and short enough that
the top wall moves at most ``displacement_limit``), truncated to land on the next event
strain. The engine sets the contact-time bound ``prm.dt_c`` (``StepController.contact_time``:
``contact_time_fraction * c_min / k_n`` here; the lubricated twin gets the slower relaxation
of contacts against their frozen-gap lubrication).

Top wall (paper appendix A, drag only). The wall is a rigid row of frozen disks at ``y = H``
moving with ``(shear * H, v_y)``. Its force balance ``F_w - P_ext l_x - kappa l_x v_y = 0``
(``F_w``: vertical contact force of the mobile disks on it) is written at the end of the step,
with the contact force linearised over the step,
``F_w + dt (G - K_w v_y)``, ``K_w = sum k_n n_y^2`` and ``G = sum k_n n_y (n . U_i - n_x U_wall)``
over the wall contacts, so that

    v_y = (F_w + dt G - P_ext l_x) / (kappa l_x + dt K_w).

With drag only the mobile disks do not couple to the wall velocity (``R^bw = 0``), so this is
the exact Schur complement of the linearised step; for ``kappa = 0`` it is the quasi-static
limit of a force-free wall (the wall displacement per step is then capped at the displacement
limit while it has no contact).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from granflow.particles import forces
from granflow.particles.resistance import solve_drag_only
from granflow.particles.step_loop import (  # noqa: F401  (the engine's records and kept layout)
    O_CAPPED,
    O_DT,
    O_FW,
    O_G,
    O_KW,
    O_OVERLAP,
    O_RETRIES,
    O_STATUS,
    O_STEPS,
    O_STRAIN,
    O_VY,
    OUT_DTYPE,
    OUT_SIZE,
    P_ABORT,
    P_DMAX,
    P_DTC,
    P_KAPPA,
    P_KN,
    P_KT,
    P_MU,
    P_PEXT,
    P_REACH,
    P_SHEAR,
    P_SKIN,
    P_WIDTH,
    PARAM_DTYPE,
    PARAM_SIZE,
    STATUS_GOAL,
    STATUS_MAX_STEPS,
    STATUS_OVERLAP,
    STATUS_REBUILD,
    STATUS_SOLVE_FAILED,
    W_FW,
    W_H,
    W_NA_Y,
    W_OFFSET,
    W_STRAIN_SINCE_BUILD,
    W_VY,
    WALL_DTYPE,
    WALL_STATE_SIZE,
    Layer,
    from_array,
    no_correction,
    record,
    run_steps,
    set_top_wall,
    to_array,
)


@njit(cache=True)
def wall_terms(pos, radii, pairs, top_pairs, fpair, vel, width, k_n, u_wall_x):
    """``(F_w, K_w, G)`` of the top wall's linearised force balance (see module doc)."""
    Fw = 0.0
    Kw = 0.0
    G = 0.0
    for q in range(top_pairs.shape[0]):
        p = top_pairs[q]
        Fw += fpair[p, 1]
        i = pairs[p, 0]
        j = pairs[p, 1]
        rx = pos[j, 0] - pos[i, 0]
        rx -= width * np.rint(rx / width)
        ry = pos[j, 1] - pos[i, 1]
        d2 = rx * rx + ry * ry
        s = radii[i] + radii[j]
        if d2 >= s * s or d2 == 0.0:
            continue
        d = math.sqrt(d2)
        nx = rx / d
        ny = ry / d
        Kw += k_n * ny * ny
        G += k_n * ny * (nx * vel[i, 0] + ny * vel[i, 1] - nx * u_wall_x)
    return Fw, Kw, G


@njit(cache=True)
def wall_velocity(Fw, Kw, G, dt, P_lx, kappa_lx, dmax):
    """Vertical top-wall velocity from its end-of-step force balance, capped at
    ``dmax / dt``; returns ``(v_y, capped, uncapped v_y)`` (the last inf when unresisted)."""
    num = Fw + dt * G - P_lx
    den = kappa_lx + dt * Kw
    if den > 0.0 and abs(num) * dt <= dmax * den:
        return num / den, False, num / den
    free = num / den if den > 0.0 else math.copysign(math.inf, num)
    return math.copysign(dmax / dt, num), True, free


@njit(inline="always")
def first_stage(pair_forces, s, aux, H0, remaining, worst, out):
    """``first`` of the scheme: contact forces, the diagonal drag solve, the step and the wall's
    end-of-step velocity at the state."""
    p = s.par
    ov = pair_forces(s.pos, s.radii, s.pairs, s.xi, p.width, p.k_n, p.k_t, p.mu, s.force,
                     s.torque, s.fpair)  # fmt: skip
    worst = max(worst, ov)
    vmax = solve_drag_only(s.force, s.torque, s.pos, s.c_t, s.c_r, s.n_mobile, p.shear, s.vel0,
                           s.om0)  # fmt: skip
    Fw, Kw, G = wall_terms(s.pos, s.radii, s.pairs, s.top_pairs, s.fpair, s.vel0, p.width, p.k_n,
                           p.shear * H0)  # fmt: skip
    dmax = p.dmax
    dt = p.dt_c
    if vmax * dt > dmax:
        dt = dmax / vmax
    vy0, capped, free = wall_velocity(Fw, Kw, G, dt, p.P_lx, p.kappa_lx, dmax)
    if capped and p.kappa_lx > 0.0:  # a resisted wall sets the step instead
        dt = dmax / abs(free) * 0.999
        vy0, capped, free = wall_velocity(Fw, Kw, G, dt, p.P_lx, p.kappa_lx, dmax)
    last = dt >= remaining
    if last:
        dt = remaining
        vy0, capped, free = wall_velocity(Fw, Kw, G, dt, p.P_lx, p.kappa_lx, dmax)
    if capped:
        out.capped += 1
    out.F_w = Fw
    out.K_w = Kw
    out.G = G
    out.v_y = vy0
    return True, dt, last, vy0, Fw, worst


@njit(inline="always")
def second_stage(pair_forces, s, aux, H1, dt, worst):
    """``second`` of the scheme: the same at the predicted state, with the step's ``dt``."""
    p = s.par
    ov = pair_forces(s.pos1, s.radii, s.pairs, s.xi1, p.width, p.k_n, p.k_t, p.mu, s.force,
                     s.torque, s.fpair)  # fmt: skip
    worst = max(worst, ov)
    solve_drag_only(s.force, s.torque, s.pos1, s.c_t, s.c_r, s.n_mobile, p.shear, s.vel1, s.om1)
    Fw1, Kw1, G1 = wall_terms(s.pos1, s.radii, s.pairs, s.top_pairs, s.fpair, s.vel1, p.width,
                              p.k_n, p.shear * H1)  # fmt: skip
    vy1, _capped1, _free1 = wall_velocity(Fw1, Kw1, G1, dt, p.P_lx, p.kappa_lx, p.dmax)
    return True, vy1, worst


@njit(cache=True, nogil=True)
def advance_frictional(layer, wall, prm, strain_goal, max_steps, out):
    """Drag-only steps (:func:`~granflow.particles.step_loop.run_steps`) with Cundall–Strack
    friction (tangential springs, torques): of the :class:`~granflow.particles.step_loop.Layer`
    ``layer`` and the ``wall`` record, with the parameters ``prm``, until ``out.strain``
    reaches ``strain_goal`` (or the loop stops earlier, ``out.status``)."""
    run_steps(
        first_stage, second_stage, no_correction,
        forces.pair_forces_frictional, forces.spring_rates_frictional,
        layer, wall, prm, strain_goal, max_steps, out, (),
    )  # fmt: skip


@njit(cache=True, nogil=True)
def advance_frictionless(layer, wall, prm, strain_goal, max_steps, out):
    """Drag-only steps with normal springs only (``mu_p = 0``)."""
    run_steps(
        first_stage, second_stage, no_correction,
        forces.pair_forces_frictionless, forces.spring_rates_none,
        layer, wall, prm, strain_goal, max_steps, out, (),
    )  # fmt: skip


def advance(pair_forces, spring_rates, *args):
    """:func:`advance_frictional` or :func:`advance_frictionless`, picked by the pair-force
    kernel given (the signature the lubricated twin shares); ``args`` as theirs."""
    if pair_forces is forces.pair_forces_frictional:
        advance_frictional(*args)
    else:
        advance_frictionless(*args)


def make_advance(friction: bool):
    """The time-step kernel for the scene (STYLE: kernels made for the scene).

    Each variant is its own cached kernel calling its pair-force kernel directly, so the
    physics a scene does not ask for is not compiled in (and no kernel takes another kernel
    as an argument, which numba's cache cannot share between processes).
    """
    return advance_frictional if friction else advance_frictionless
