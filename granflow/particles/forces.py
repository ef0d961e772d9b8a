"""Contact kernels (Cundall–Strack) and the local area fraction, made for the scene.

Engine units: length ``a``, time ``1/gammadot``, force ``eta_f gammadot a`` (per unit depth).
For a pair ``(i, j)`` with branch vector ``r = x_j - x_i`` (minimum image in x), ``n = r/|r|``
and overlap ``delta = a_i + a_j - |r|`` > 0:

- normal spring: force on ``j`` is ``k_n delta n`` (on ``i`` the opposite);
- tangential spring ``k_t xi`` (``xi``: accumulated tangential displacement of ``j``'s contact
  point relative to ``i``'s, rotated with the pair so that it stays perpendicular to ``n``),
  force ``+k_t xi`` on ``i`` and ``-k_t xi`` on ``j``, capped by the Coulomb slider
  ``|k_t xi| <= mu_p k_n delta`` (the spring is shortened when it slides);
- torques ``(a_i n) x (k_t xi)`` on ``i`` and ``(-a_j n) x (-k_t xi)`` on ``j``.

Every kernel is a plain function over contiguous arrays. :func:`make_pair_forces` picks the
kernel for the scene: a frictionless scene gets a kernel without tangential springs or
torques (compiled separately, not branched per pair).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit


@njit(cache=True, inline="always")
def contact_pair(rx, ry, ai, aj, k_n, k_t, mu, xi, p, with_friction):
    """Force on ``j`` and the (shared) tangential torque factor of one pair.

    Updates ``xi[p]`` (projected on the tangent, capped by Coulomb, zeroed when apart).
    Returns ``(fx, fy, tq, rel_overlap)`` with ``tq`` the torque on ``i`` divided by ``a_i``
    (also the torque on ``j`` divided by ``a_j``).
    """
    d2 = rx * rx + ry * ry
    s = ai + aj
    if d2 >= s * s or d2 == 0.0:  # apart (or coincident centres: no direction)
        if with_friction:
            xi[p, 0] = 0.0
            xi[p, 1] = 0.0
        return 0.0, 0.0, 0.0, 0.0
    d = math.sqrt(d2)
    nx = rx / d
    ny = ry / d
    delta = s - d
    fn = k_n * delta
    fx = fn * nx
    fy = fn * ny
    tq = 0.0
    if with_friction:
        x0 = xi[p, 0]
        x1 = xi[p, 1]
        mag = math.sqrt(x0 * x0 + x1 * x1)
        if mag > 0.0:
            dot = x0 * nx + x1 * ny
            t0 = x0 - dot * nx
            t1 = x1 - dot * ny
            tm = math.sqrt(t0 * t0 + t1 * t1)
            if tm > 0.0:
                scale = mag / tm
                cap = mu * fn / k_t
                if mag > cap:
                    scale = cap / tm
                x0 = t0 * scale
                x1 = t1 * scale
            else:
                x0 = 0.0
                x1 = 0.0
            xi[p, 0] = x0
            xi[p, 1] = x1
            # force on j: normal spring minus the tangential spring
            fx -= k_t * x0
            fy -= k_t * x1
            tq = k_t * (nx * x1 - ny * x0)
    return fx, fy, tq, delta / s


@njit(cache=True)
def pair_forces_frictional(pos, radii, pairs, xi, width, k_n, k_t, mu, force, torque, fpair):
    """Contact forces and torques on every particle (walls included) with friction.

    Writes ``force (n, 2)``, ``torque (n,)`` and ``fpair (m, 2)`` (force on ``j`` by ``i``);
    updates the springs ``xi (m, 2)``. Returns the largest overlap over the pair's mean
    diameter, ``max delta / (a_i + a_j)``.
    """
    force[:] = 0.0
    torque[:] = 0.0
    worst = 0.0
    for p in range(pairs.shape[0]):
        i = pairs[p, 0]
        j = pairs[p, 1]
        rx = pos[j, 0] - pos[i, 0]
        rx -= width * np.rint(rx / width)
        ry = pos[j, 1] - pos[i, 1]
        fx, fy, tq, ov = contact_pair(rx, ry, radii[i], radii[j], k_n, k_t, mu, xi, p, True)
        fpair[p, 0] = fx
        fpair[p, 1] = fy
        force[j, 0] += fx
        force[j, 1] += fy
        force[i, 0] -= fx
        force[i, 1] -= fy
        torque[i] += radii[i] * tq
        torque[j] += radii[j] * tq
        if ov > worst:
            worst = ov
    return worst


@njit(cache=True)
def pair_forces_frictionless(pos, radii, pairs, xi, width, k_n, k_t, mu, force, torque, fpair):
    """Normal springs only (``mu_p = 0``): no tangential history, no torques."""
    force[:] = 0.0
    torque[:] = 0.0
    worst = 0.0
    for p in range(pairs.shape[0]):
        i = pairs[p, 0]
        j = pairs[p, 1]
        rx = pos[j, 0] - pos[i, 0]
        rx -= width * np.rint(rx / width)
        ry = pos[j, 1] - pos[i, 1]
        fx, fy, _tq, ov = contact_pair(rx, ry, radii[i], radii[j], k_n, k_t, mu, xi, p, False)
        fpair[p, 0] = fx
        fpair[p, 1] = fy
        force[j, 0] += fx
        force[j, 1] += fy
        force[i, 0] -= fx
        force[i, 1] -= fy
        if ov > worst:
            worst = ov
    return worst


@njit(cache=True)
def spring_rates_frictional(pos, radii, pairs, vel, omega, width, rate):
    """``d xi / dt``: tangential relative velocity of the contact points (zero when apart).

    ``v_c = U_j - U_i + (a_i Omega_i + a_j Omega_j) (n_y, -n_x)``, projected on the tangent.
    """
    for p in range(pairs.shape[0]):
        i = pairs[p, 0]
        j = pairs[p, 1]
        rx = pos[j, 0] - pos[i, 0]
        rx -= width * np.rint(rx / width)
        ry = pos[j, 1] - pos[i, 1]
        d2 = rx * rx + ry * ry
        s = radii[i] + radii[j]
        if d2 >= s * s or d2 == 0.0:
            rate[p, 0] = 0.0
            rate[p, 1] = 0.0
            continue
        d = math.sqrt(d2)
        nx = rx / d
        ny = ry / d
        w = radii[i] * omega[i] + radii[j] * omega[j]
        vx = vel[j, 0] - vel[i, 0] + w * ny
        vy = vel[j, 1] - vel[i, 1] - w * nx
        dot = vx * nx + vy * ny
        rate[p, 0] = vx - dot * nx
        rate[p, 1] = vy - dot * ny


@njit(cache=True)
def spring_rates_none(pos, radii, pairs, vel, omega, width, rate):
    """No tangential springs: nothing to integrate."""
    return


def make_pair_forces(friction: bool):
    """``(pair_forces, spring_rates)`` kernels for the scene (STYLE: kernels made for the scene)."""
    if friction:
        return pair_forces_frictional, spring_rates_frictional
    return pair_forces_frictionless, spring_rates_none


@njit(cache=True)
def local_area_fraction(pos, radii, pairs, n_mobile, width, reach):
    """Local area fraction around each mobile disk (kernel density estimate).

    ``phi_i = sum_j pi a_j^2 w(r_ij) / (pi R^2 / 2)`` over ``j = i`` and its listed neighbours
    (walls included), with ``w = 1 - (r/R)^2`` for ``r < R = reach``; unbiased in a uniform
    layer. ``reach`` must not exceed the pair list's guaranteed radius.
    """
    phi = np.zeros(n_mobile)
    norm = 2.0 / (reach * reach)  # pi a^2 / (pi R^2 / 2) = 2 a^2 / R^2
    for i in range(n_mobile):
        phi[i] = radii[i] * radii[i] * norm
    r2max = reach * reach
    for p in range(pairs.shape[0]):
        i = pairs[p, 0]
        j = pairs[p, 1]
        rx = pos[j, 0] - pos[i, 0]
        rx -= width * np.rint(rx / width)
        ry = pos[j, 1] - pos[i, 1]
        d2 = rx * rx + ry * ry
        if d2 < r2max:
            w = 1.0 - d2 / r2max
            phi[i] += w * radii[j] * radii[j] * norm
            if j < n_mobile:
                phi[j] += w * radii[i] * radii[i] * norm
    return phi
