"""The contact springs' stiffness in the lubricated resistance system (implicit springs).

For a pair in contact, with ``n`` the unit vector from ``i`` to ``j``, ``t = (-n_y, n_x)`` and
the pair's six velocities ``u = (U_i, Omega_i, U_j, Omega_j)``, the overlap and the tangential
spring (its component ``s = t . xi`` along the tangent) change at the rates

    d delta / dt = b_n . u,   b_n = ( n, 0, -n, 0),
    d s / dt     = b_t . u,   b_t = (-t, -a_i, t, -a_j),

and the springs exert the generalised forces ``-k_n delta b_n`` and ``-k_t s b_t``
(:mod:`granflow.particles.forces`), so that over a time ``h`` they change by
``-h (k_n b_n b_n^T + k_t b_t b_t^T) u``. This module adds ``h K`` (``K``: the sum of those
rank-one stiffnesses over the contacts, projected on the unknowns of
:mod:`granflow.particles.resistance`: the mobile disks' velocities and the top wall's vertical
one) to the resistance matrix, and applies ``K`` to a velocity field, for the linearly implicit
(Rosenbrock) steps of :mod:`granflow.particles.stepper_implicit`. A sliding contact (its spring
at the Coulomb cap) gets its normal stiffness only: the cap does not depend on the slip. The
rotation of ``n`` with the pair (the "geometric" stiffness ``f_n / r``, at most a few % of
``k_n``) is left out; the Rosenbrock method keeps its order for any such approximation.

Every matrix added is a sum of ``h k b b^T`` with ``h, k >= 0``: the system stays symmetric
positive definite.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from granflow.particles.assembly import _local_dofs

#: per-pair contact kinds written by :func:`add_contact_stiffness`
APART, NORMAL_ONLY, STICKING = 0, 1, 2
#: a spring within this relative distance of the Coulomb cap counts as sliding
SLIDING_TOLERANCE = 1e-9


@njit(cache=True, inline="always")
def _pair_vectors(rx, ry, ai, aj, bn, bt):
    """``b_n`` and ``b_t`` of a pair with branch vector ``(rx, ry)`` (module docstring)."""
    d = math.sqrt(rx * rx + ry * ry)
    nx = rx / d
    ny = ry / d
    bn[0] = nx
    bn[1] = ny
    bn[2] = 0.0
    bn[3] = -nx
    bn[4] = -ny
    bn[5] = 0.0
    bt[0] = ny
    bt[1] = -nx
    bt[2] = -ai
    bt[3] = -ny
    bt[4] = nx
    bt[5] = -aj
    return nx, ny


@njit(cache=True)
def add_contact_stiffness(
    pos,
    radii,
    pairs,
    xi,
    width,
    n_mobile,
    top_start,
    k_n,
    k_t,
    mu,
    with_friction,
    h,
    shear,
    u_top,
    slots,
    data,
    rhs,
    kind,
):
    """Add ``h K`` to the assembled ``data`` and ``-h (K_n U_aff + K_t (U_aff + V_w))`` to ``rhs``.

    ``data, rhs`` are those of :func:`granflow.particles.assembly.assemble_system` (unknowns:
    non-affine velocities), ``slots`` its scatter map. ``U_aff`` is the affine velocity of the
    unknowns (``(shear y_i, 0, -shear/2)`` for a mobile disk, 0 for the wall's ``v_y``): with
    it the solution of the modified system is still a non-affine velocity. ``V_w`` are the
    imposed velocities of the wall disks (``(u_top, 0, 0)`` on the top wall, at rest at the
    bottom): the tangential springs of the wall contacts are driven by them (the stage-1
    system of the Rosenbrock step, :mod:`granflow.particles.stepper_implicit`, is
    ``(R + h K) k = R V + h K_t V_w``-consistent only with it). ``xi`` must be the
    springs as the contact kernel left them at ``pos`` (projected, capped). Writes ``kind[p]``
    (:data:`APART`, :data:`NORMAL_ONLY`, :data:`STICKING`) for :func:`apply_contact_stiffness`.
    Returns the number of contacts.
    """
    n_total = pos.shape[0]
    wall_dof = 3 * n_mobile if top_start < n_total else -1
    bn = np.empty(6)
    bt = np.empty(6)
    ua = np.empty(6)
    g = np.empty(6, dtype=np.int64)
    count = 0
    for p in range(pairs.shape[0]):
        kind[p] = APART
        i = pairs[p, 0]
        j = pairs[p, 1]
        if i >= n_mobile and j >= n_mobile:
            continue
        ai = radii[i]
        aj = radii[j]
        rx = pos[j, 0] - pos[i, 0]
        rx -= width * np.rint(rx / width)
        ry = pos[j, 1] - pos[i, 1]
        s = ai + aj
        d2 = rx * rx + ry * ry
        if d2 >= s * s or d2 == 0.0:
            continue
        count += 1
        _pair_vectors(rx, ry, ai, aj, bn, bt)
        stick = False
        if with_friction:
            cap = mu * k_n * (s - math.sqrt(d2))
            stick = k_t * math.sqrt(xi[p, 0] ** 2 + xi[p, 1] ** 2) < cap * (1.0 - SLIDING_TOLERANCE)
        kind[p] = STICKING if stick else NORMAL_ONLY
        _local_dofs(i, n_mobile, top_start, wall_dof, g, 0)
        _local_dofs(j, n_mobile, top_start, wall_dof, g, 3)
        for k in range(2):
            q = i if k == 0 else j
            if q < n_mobile:
                ua[3 * k] = shear * pos[q, 1]
                ua[3 * k + 1] = 0.0
                ua[3 * k + 2] = -0.5 * shear
            else:
                ua[3 * k] = 0.0
                ua[3 * k + 1] = 0.0
                ua[3 * k + 2] = 0.0
        sn = 0.0
        st = 0.0
        for a in range(6):
            sn += bn[a] * ua[a]
            st += bt[a] * ua[a]
        if i >= top_start:  # the imposed sliding of the top wall drives the tangential spring
            st += bt[0] * u_top
        if j >= top_start:
            st += bt[3] * u_top
        hn = h * k_n
        ht = h * k_t if stick else 0.0
        for a in range(6):
            ga = g[a]
            if ga < 0:
                continue
            rhs[ga] -= hn * sn * bn[a] + ht * st * bt[a]
            for b in range(6):
                if g[b] >= 0:
                    data[slots[p, 6 * a + b]] += hn * bn[a] * bn[b] + ht * bt[a] * bt[b]
    return count


@njit(cache=True)
def apply_contact_stiffness(
    pos, radii, pairs, width, n_mobile, top_start, k_n, k_t, kind, vel, omega, v_y, rate_xi, out
):
    """``out = P^T sum_c [k_n (b_n . P r) b_n + k_t (t . rate_xi_c) b_t]`` over the contacts
    of ``kind`` (the tangential term for :data:`STICKING` ones only).

    ``r = (vel, omega, v_y)``: a velocity field of the unknowns (mobile disks' ``vel, omega``,
    the top wall's ``v_y``; the imposed ones count as zero); ``rate_xi (m, 2)``: a rate of the
    tangential springs. ``out`` has the size of the system's unknowns.
    """
    n_total = pos.shape[0]
    wall_dof = 3 * n_mobile if top_start < n_total else -1
    out[:] = 0.0
    bn = np.empty(6)
    bt = np.empty(6)
    u = np.empty(6)
    g = np.empty(6, dtype=np.int64)
    for p in range(pairs.shape[0]):
        if kind[p] == APART:
            continue
        i = pairs[p, 0]
        j = pairs[p, 1]
        rx = pos[j, 0] - pos[i, 0]
        rx -= width * np.rint(rx / width)
        ry = pos[j, 1] - pos[i, 1]
        nx, ny = _pair_vectors(rx, ry, radii[i], radii[j], bn, bt)
        _local_dofs(i, n_mobile, top_start, wall_dof, g, 0)
        _local_dofs(j, n_mobile, top_start, wall_dof, g, 3)
        for k in range(2):
            q = i if k == 0 else j
            if q < n_mobile:
                u[3 * k] = vel[q, 0]
                u[3 * k + 1] = vel[q, 1]
                u[3 * k + 2] = omega[q]
            else:
                u[3 * k] = 0.0
                u[3 * k + 1] = v_y if (q >= top_start and wall_dof >= 0) else 0.0
                u[3 * k + 2] = 0.0
        sn = 0.0
        for a in range(6):
            sn += bn[a] * u[a]
        cn = k_n * sn
        ct = 0.0
        if kind[p] == STICKING:
            ct = k_t * (-ny * rate_xi[p, 0] + nx * rate_xi[p, 1])
        for a in range(6):
            ga = g[a]
            if ga >= 0:
                out[ga] += cn * bn[a] + ct * bt[a]
