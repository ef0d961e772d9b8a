"""The time-step kernel: Heun (predictor–corrector) steps of the overdamped dynamics.

One step from ``(x, xi, H)``: forces at the state, the velocity solve
(:mod:`granflow.particles.resistance`), the top wall's vertical velocity (below), the
tangential-spring rates; an Euler predictor; the same at the predicted state; the trapezoidal
corrector. Second order in ``dt`` for positions, wall height and springs.

Time step: ``dt = min(displacement_limit / max|U - U_inf|, P_DTC)`` (and short enough that
the top wall moves at most ``displacement_limit``), truncated to land on the next event
strain. The engine sets the contact-time bound ``P_DTC`` (``Simulation._contact_time``:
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

# indices of the wall state array
W_H, W_OFFSET, W_VY, W_FW, W_STRAIN_SINCE_BUILD, W_NA_Y = range(6)
WALL_STATE_SIZE = 6

# indices of the parameter array
(
    P_WIDTH,
    P_KN,
    P_KT,
    P_MU,
    P_PEXT,
    P_KAPPA,
    P_DMAX,
    P_DTC,
    P_SHEAR,
    P_SKIN,
    P_REACH,
    P_ABORT,
) = range(12)
PARAM_SIZE = 12

# indices of the output array
(
    O_STRAIN,
    O_STEPS,
    O_OVERLAP,
    O_DT,
    O_STATUS,
    O_CAPPED,
    O_FW,
    O_KW,
    O_G,
    O_VY,
    O_RETRIES,
) = range(11)
OUT_SIZE = 11

STATUS_GOAL, STATUS_REBUILD, STATUS_MAX_STEPS, STATUS_OVERLAP = 0, 1, 2, 3


@njit(cache=True)
def set_top_wall(pos, top_start, top_base_x, offset, H, width):
    """Place the top-wall disks at ``x = base + offset (mod l_x)``, ``y = H``."""
    for k in range(top_base_x.shape[0]):
        x = top_base_x[k] + offset
        pos[top_start + k, 0] = x - width * math.floor(x / width)
        pos[top_start + k, 1] = H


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


@njit(cache=True)
def _mobile_nonaffine_max(na, n_mobile):
    m = 0.0
    for i in range(n_mobile):
        v = na[i, 0] * na[i, 0] + na[i, 1] * na[i, 1]
        if v > m:
            m = v
    return math.sqrt(m)


# ---- the stages both kernels share (this one and stepper_lubricated's lubricated twin)


@njit(inline="always")
def parameters(prm):
    """The kernel's parameters from ``prm``: ``(l_x, k_n, k_t, mu_p, P_ext l_x, kappa l_x,
    dmax, P_DTC, shear, skin, reach, abort)``."""
    width = prm[P_WIDTH]
    return (
        width, prm[P_KN], prm[P_KT], prm[P_MU], prm[P_PEXT] * width, prm[P_KAPPA] * width,
        prm[P_DMAX], prm[P_DTC], prm[P_SHEAR], prm[P_SKIN], prm[P_REACH], prm[P_ABORT],
    )  # fmt: skip


@njit(inline="always")
def set_wall_velocity(vel, top_start, u_x, v_y):
    """The top-wall disks move as one rigid body with ``(u_x, v_y)``."""
    for k in range(top_start, vel.shape[0]):
        vel[k, 0] = u_x
        vel[k, 1] = v_y


@njit(inline="always")
def predictor(pos, xi, vel0, rate0, dt, n_mobile, pos1, xi1):
    """Euler predictor of the mobile disks and the springs into ``pos1, xi1``."""
    for i in range(n_mobile):
        pos1[i, 0] = pos[i, 0] + dt * vel0[i, 0]
        pos1[i, 1] = pos[i, 1] + dt * vel0[i, 1]
    for p in range(xi.shape[0]):
        xi1[p, 0] = xi[p, 0] + dt * rate0[p, 0]
        xi1[p, 1] = xi[p, 1] + dt * rate0[p, 1]


@njit(inline="always")
def corrector(pos, pos1, xi, na, wall, vel0, vel1, rate0, rate1, vy0, vy1, H0, H1, off0, Fw,
              dt, shear, width, n_mobile):  # fmt: skip
    """Trapezoidal corrector of positions (wrapped in x), springs, the non-affine
    displacement ``na`` and the wall state, in place."""
    h = 0.5 * dt
    for i in range(n_mobile):
        y0 = pos[i, 1]
        y1 = pos1[i, 1]
        vx = vel0[i, 0] + vel1[i, 0]
        vy = vel0[i, 1] + vel1[i, 1]
        na[i, 0] += h * (vx - shear * (y0 + y1))
        na[i, 1] += h * vy
        x = pos[i, 0] + h * vx
        pos[i, 0] = x - width * math.floor(x / width)
        pos[i, 1] = y0 + h * vy
    for p in range(xi.shape[0]):
        xi[p, 0] += h * (rate0[p, 0] + rate1[p, 0])
        xi[p, 1] += h * (rate0[p, 1] + rate1[p, 1])
    wall[W_H] = H0 + h * (vy0 + vy1)
    wall[W_OFFSET] = off0 + h * shear * (H0 + H1)
    wall[W_OFFSET] -= width * math.floor(wall[W_OFFSET] / width)
    wall[W_VY] = 0.5 * (vy0 + vy1)
    wall[W_FW] = Fw
    wall[W_NA_Y] += h * (vy0 + vy1)
    wall[W_STRAIN_SINCE_BUILD] += dt * shear


@njit(inline="always")
def needs_rebuild(na, n_mobile, wall, reach, skin):
    """Pair-list validity: twice the largest non-affine displacement since the build plus the
    affine shear of the listed pairs must stay within the skin."""
    na_max = max(_mobile_nonaffine_max(na, n_mobile), abs(wall[W_NA_Y]))
    return 2.0 * na_max + (reach + skin) * wall[W_STRAIN_SINCE_BUILD] > skin


@njit(nogil=True)
def _advance_impl(
    pair_forces,
    spring_rates,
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
):
    """Heun steps until ``out[O_STRAIN]`` reaches ``strain_goal``, the pair list needs a
    rebuild, an overlap passes ``prm[P_ABORT]`` (the caller stiffens the springs), or
    ``max_steps`` steps were taken.

    ``pos, xi, wall, na`` are updated in place; ``out[O_STRAIN]`` is the strain counter of
    the caller (advanced here), ``out[O_STATUS]`` says why the call returned. ``na`` is the
    non-affine displacement since the last pair-list build.
    """
    n = pos.shape[0]
    m = pairs.shape[0]
    width, k_n, k_t, mu, P_lx, kappa_lx, dmax, dt_c, shear, skin, reach, abort = parameters(prm)
    force = np.zeros((n, 2))
    torque = np.zeros(n)
    fpair = np.zeros((m, 2))
    vel0 = np.zeros((n, 2))
    om0 = np.zeros(n)
    vel1 = np.zeros((n, 2))
    om1 = np.zeros(n)
    rate0 = np.zeros((m, 2))
    rate1 = np.zeros((m, 2))
    pos1 = pos.copy()
    xi1 = xi.copy()
    worst = out[O_OVERLAP]
    steps = 0
    out[O_STATUS] = STATUS_MAX_STEPS
    while steps < max_steps:
        remaining = strain_goal - out[O_STRAIN]
        if remaining <= 0.0:
            out[O_STATUS] = STATUS_GOAL
            break
        H0 = wall[W_H]
        off0 = wall[W_OFFSET]
        set_top_wall(pos, top_start, top_base_x, off0, H0, width)
        ov = pair_forces(pos, radii, pairs, xi, width, k_n, k_t, mu, force, torque, fpair)
        worst = max(worst, ov)
        vmax = solve_drag_only(force, torque, pos, c_t, c_r, n_mobile, shear, vel0, om0)
        Fw, Kw, G = wall_terms(pos, radii, pairs, top_pairs, fpair, vel0, width, k_n, shear * H0)
        dt = dt_c
        if vmax * dt > dmax:
            dt = dmax / vmax
        vy0, capped, free = wall_velocity(Fw, Kw, G, dt, P_lx, kappa_lx, dmax)
        if capped and kappa_lx > 0.0:  # a resisted wall sets the step instead
            dt = dmax / abs(free) * 0.999
            vy0, capped, free = wall_velocity(Fw, Kw, G, dt, P_lx, kappa_lx, dmax)
        last = dt >= remaining
        if last:
            dt = remaining
            vy0, capped, free = wall_velocity(Fw, Kw, G, dt, P_lx, kappa_lx, dmax)
        if capped:
            out[O_CAPPED] += 1
        out[O_FW] = Fw
        out[O_KW] = Kw
        out[O_G] = G
        out[O_VY] = vy0
        set_wall_velocity(vel0, top_start, shear * H0, vy0)
        spring_rates(pos, radii, pairs, vel0, om0, width, rate0)
        predictor(pos, xi, vel0, rate0, dt, n_mobile, pos1, xi1)
        H1 = H0 + dt * vy0
        off1 = off0 + dt * shear * H0
        set_top_wall(pos1, top_start, top_base_x, off1, H1, width)
        ov = pair_forces(pos1, radii, pairs, xi1, width, k_n, k_t, mu, force, torque, fpair)
        worst = max(worst, ov)
        solve_drag_only(force, torque, pos1, c_t, c_r, n_mobile, shear, vel1, om1)
        Fw1, Kw1, G1 = wall_terms(
            pos1, radii, pairs, top_pairs, fpair, vel1, width, k_n, shear * H1
        )
        vy1, _capped1, _free1 = wall_velocity(Fw1, Kw1, G1, dt, P_lx, kappa_lx, dmax)
        set_wall_velocity(vel1, top_start, shear * H1, vy1)
        spring_rates(pos1, radii, pairs, vel1, om1, width, rate1)
        corrector(pos, pos1, xi, na, wall, vel0, vel1, rate0, rate1, vy0, vy1, H0, H1, off0, Fw,
                  dt, shear, width, n_mobile)  # fmt: skip
        out[O_STRAIN] = strain_goal if last else out[O_STRAIN] + dt
        if not last:  # the last full step (not one cut short to land on the goal)
            out[O_DT] = dt
        steps += 1
        if needs_rebuild(na, n_mobile, wall, reach, skin):
            out[O_STATUS] = STATUS_REBUILD
            break
        if worst > abort:
            out[O_STATUS] = STATUS_OVERLAP
            break
    set_top_wall(pos, top_start, top_base_x, wall[W_OFFSET], wall[W_H], width)
    out[O_STEPS] += steps
    out[O_OVERLAP] = worst


@njit(cache=True, nogil=True)
def advance_frictional(
    pos, radii, c_t, c_r, n_mobile, top_start, top_base_x, wall, pairs, top_pairs, xi, na, prm,
    strain_goal, max_steps, out,
):  # fmt: skip
    """:func:`_advance_impl` with Cundall–Strack friction (tangential springs, torques)."""
    _advance_impl(
        forces.pair_forces_frictional, forces.spring_rates_frictional,
        pos, radii, c_t, c_r, n_mobile, top_start, top_base_x, wall, pairs, top_pairs, xi, na,
        prm, strain_goal, max_steps, out,
    )  # fmt: skip


@njit(cache=True, nogil=True)
def advance_frictionless(
    pos, radii, c_t, c_r, n_mobile, top_start, top_base_x, wall, pairs, top_pairs, xi, na, prm,
    strain_goal, max_steps, out,
):  # fmt: skip
    """:func:`_advance_impl` with normal springs only (``mu_p = 0``)."""
    _advance_impl(
        forces.pair_forces_frictionless, forces.spring_rates_none,
        pos, radii, c_t, c_r, n_mobile, top_start, top_base_x, wall, pairs, top_pairs, xi, na,
        prm, strain_goal, max_steps, out,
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
