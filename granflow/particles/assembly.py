"""Assembly of the lubricated resistance system ``A x = b`` (paper appendix A), in numba.

Particle layout (the engine's): mobile disks ``[0, N)``, bottom-wall disks ``[N, top_start)``
(fixed, at rest), top-wall disks ``[top_start, n_total)`` (one rigid body: horizontal velocity
imposed, vertical velocity ``v_y`` unknown, no rotation). Pairs are ``(m, 2)`` index arrays with
the minimum image in x over the box width; wall-wall pairs carry no force on the walls' free
degree of freedom and are ignored.

Unknowns ``x = (U'_0, ..., U'_{N-1}, v_y)`` with ``U'_i = (u_x - shear*y_i, u_y, omega + shear/2)``
the non-affine velocities. The system is ``A x = b`` with ``A = P^T R P + kappa l_x e_W e_W^T``
(``P`` maps ``x`` to the particles' non-affine velocities; ``R`` holds the Stokes drag of the
mobile disks and the pair lubrication of :mod:`granflow.particles.lubrication`; the top wall's
own drag ``kappa l_x`` replaces the Stokes drag of its disks) and
``b = P^T (R_FE:E_inf + F - R V'_0) + F_wall,y``, ``V'_0`` being the imposed non-affine
velocities of the wall disks. :func:`build_pattern` gives the sparsity pattern (CSR, reused
while the pair list is unchanged), :func:`assemble_system` the values,
:func:`lubrication_pair_forces` the pairs' lubrication forces at solved velocities.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from granflow.particles.lubrication import (
    fill_pair_block,
    pair_coefficients,
    pair_gap,
    pair_strain_forces,
)


@njit(cache=True)
def _local_dofs(p, n_mobile, top_start, wall_dof, out, k):
    """Global unknowns of particle ``p``'s three dofs (``-1``: imposed) into ``out[k:k+3]``."""
    if p < n_mobile:
        out[k] = 3 * p
        out[k + 1] = 3 * p + 1
        out[k + 2] = 3 * p + 2
    elif p >= top_start and wall_dof >= 0:
        out[k] = -1
        out[k + 1] = wall_dof
        out[k + 2] = -1
    else:
        out[k] = -1
        out[k + 1] = -1
        out[k + 2] = -1


@njit(cache=True)
def _block_position(adj, lo, hi, j):
    """Index of ``j`` in the sorted ``adj[lo:hi]`` (it is there)."""
    return np.searchsorted(adj[lo:hi], j)


@njit(cache=True)
def build_pattern(n_mobile, top_start, n_total, pairs):
    """Sparsity pattern (CSR, sorted, symmetric) of the resistance system and the scatter map.

    Returns ``indptr, indices, slots, diag_slots, wall_slot`` where ``slots[p, 6a+b]`` is the
    position in the CSR data of entry ``(a, b)`` of pair ``p``'s 6x6 block (``-1`` when the
    row or the column is imposed), ``diag_slots[i, 3a+b]`` that of the 3x3 diagonal block of
    mobile disk ``i`` and ``wall_slot`` that of the top wall's diagonal (``-1`` without a top
    wall). The unknowns are ``3 N`` (+1 for the top wall when ``top_start < n_total``; it is
    the last one). Built block-wise in O(m) (pairs must be unique; their order is free).
    """
    has_wall = top_start < n_total
    wall_dof = 3 * n_mobile if has_wall else -1
    n = 3 * n_mobile + (1 if has_wall else 0)
    m = pairs.shape[0]
    nm = n_mobile
    # block adjacency of the mobile disks (self included), and who touches the top wall
    deg = np.ones(nm, dtype=np.int64)
    touches = np.zeros(nm, dtype=np.bool_)
    for p in range(m):
        i = pairs[p, 0]
        j = pairs[p, 1]
        if i < nm and j < nm:
            deg[i] += 1
            deg[j] += 1
        elif has_wall and i < nm and j >= top_start:
            touches[i] = True
        elif has_wall and j < nm and i >= top_start:
            touches[j] = True
    bptr = np.zeros(nm + 1, dtype=np.int64)
    for i in range(nm):
        bptr[i + 1] = bptr[i] + deg[i]
    adj = np.empty(bptr[nm], dtype=np.int64)
    fill = bptr[:nm].copy()
    for i in range(nm):
        adj[fill[i]] = i
        fill[i] += 1
    for p in range(m):
        i = pairs[p, 0]
        j = pairs[p, 1]
        if i < nm and j < nm:
            adj[fill[i]] = j
            fill[i] += 1
            adj[fill[j]] = i
            fill[j] += 1
    for i in range(nm):
        adj[bptr[i] : bptr[i + 1]] = np.sort(adj[bptr[i] : bptr[i + 1]])
    wall_list = np.nonzero(touches)[0]
    nw = wall_list.shape[0]
    # scalar CSR
    indptr = np.zeros(n + 1, dtype=np.int64)
    for i in range(nm):
        length = 3 * deg[i] + (1 if touches[i] else 0)
        for a in range(3):
            indptr[3 * i + a + 1] = length
    if has_wall:
        indptr[n] = 3 * nw + 1
    for r in range(n):
        indptr[r + 1] += indptr[r]
    indices = np.empty(indptr[n], dtype=np.int32)
    for i in range(nm):
        for a in range(3):
            q = indptr[3 * i + a]
            for k in range(bptr[i], bptr[i + 1]):
                for b in range(3):
                    indices[q] = 3 * adj[k] + b
                    q += 1
            if touches[i]:
                indices[q] = wall_dof
    if has_wall:
        q = indptr[wall_dof]
        for k in range(nw):
            for b in range(3):
                indices[q] = 3 * wall_list[k] + b
                q += 1
        indices[q] = wall_dof
    # scatter map
    slots = np.full((m, 36), -1, dtype=np.int64)
    g = np.empty(6, dtype=np.int64)
    for p in range(m):
        i = pairs[p, 0]
        j = pairs[p, 1]
        if i >= nm and j >= nm:
            continue
        _local_dofs(i, nm, top_start, wall_dof, g, 0)
        _local_dofs(j, nm, top_start, wall_dof, g, 3)
        for a in range(6):
            ga = g[a]
            if ga < 0:
                continue
            for b in range(6):
                gb = g[b]
                if gb < 0:
                    continue
                if ga == wall_dof:
                    if gb == wall_dof:
                        slot = indptr[ga + 1] - 1
                    else:
                        k = np.searchsorted(wall_list, gb // 3)
                        slot = indptr[ga] + 3 * k + gb % 3
                elif gb == wall_dof:
                    slot = indptr[ga + 1] - 1
                else:
                    bi = ga // 3
                    k = _block_position(adj, bptr[bi], bptr[bi + 1], gb // 3)
                    slot = indptr[ga] + 3 * k + gb % 3
                slots[p, 6 * a + b] = slot
    diag_slots = np.empty((nm, 9), dtype=np.int64)
    for i in range(nm):
        k = _block_position(adj, bptr[i], bptr[i + 1], i)
        for a in range(3):
            for b in range(3):
                diag_slots[i, 3 * a + b] = indptr[3 * i + a] + 3 * k + b
    wall_slot = indptr[n] - 1 if has_wall else -1
    return indptr, indices, slots, diag_slots, wall_slot


@njit(cache=True)
def assemble_system(
    pos,
    radii,
    pairs,
    width,
    n_mobile,
    top_start,
    shear,
    u_top,
    drag_t,
    drag_r,
    force,
    torque,
    wall_force_y,
    kappa_lx,
    delta,
    gap_cutoff,
    continuous,
    slots,
    diag_slots,
    wall_slot,
    data,
    rhs,
    contact_lub=-1.0,
):
    """Fill the CSR ``data`` and the right-hand side ``rhs`` of ``A x = b`` (module docstring).

    Parameters (engine units)
    -------------------------
    pos (n_total, 2), radii (n_total,): every disk, walls included.
    pairs (m, 2): candidate pairs (as given to :func:`build_pattern`); width: box width l_x.
    shear: gammadot (``E_xy = shear/2``, ``Omega_inf = -shear/2``); u_top: the top wall's imposed
    horizontal velocity (``shear * H``); the bottom wall is at rest.
    drag_t, drag_r (N,): the mobile disks' translational and rotational drag coefficients.
    force (>=N, 2), torque (>=N,): given (non-hydrodynamic) forces and torques on mobile disks.
    wall_force_y: given vertical force on the top wall (its contact forces and ``-P_ext l_x``).
    kappa_lx: the top wall's drag coefficient ``kappa l_x``.
    delta, gap_cutoff, continuous, contact_lub: the gap functions
    (:func:`granflow.particles.lubrication.gap_functions`; ``contact_lub``: the squeeze
    function in contact, negative for the lubrication frozen at zero gap).

    Returns the number of lubricated pairs (reduced gap below the cut-off).
    """
    data[:] = 0.0
    rhs[:] = 0.0
    n_total = pos.shape[0]
    has_wall = top_start < n_total
    wall_dof = 3 * n_mobile if has_wall else -1
    for i in range(n_mobile):
        data[diag_slots[i, 0]] += drag_t[i]
        data[diag_slots[i, 4]] += drag_t[i]
        data[diag_slots[i, 8]] += drag_r[i]
        rhs[3 * i] += force[i, 0]
        rhs[3 * i + 1] += force[i, 1]
        rhs[3 * i + 2] += torque[i]
    if has_wall:
        data[wall_slot] += kappa_lx
        rhs[wall_dof] += wall_force_y
    exy = 0.5 * shear
    omega_inf = -0.5 * shear
    blk = np.empty((6, 6))
    fe = np.empty(6)
    g = np.empty(6, dtype=np.int64)
    v0 = np.zeros(6)
    n_active = 0
    for p in range(pairs.shape[0]):
        i = pairs[p, 0]
        j = pairs[p, 1]
        if i >= n_mobile and j >= n_mobile:
            continue
        ai = radii[i]
        aj = radii[j]
        nx, ny, lub, log_lub = pair_gap(
            pos, radii, i, j, width, delta, gap_cutoff, continuous, contact_lub
        )
        if lub == 0.0 and log_lub == 0.0:
            continue
        n_active += 1
        xa, ya, yb_i, yb_j, yc_ii, yc_ij, yc_jj = pair_coefficients(ai, aj, lub, log_lub)
        fill_pair_block(nx, ny, xa, ya, yb_i, yb_j, yc_ii, yc_ij, yc_jj, blk)
        pair_strain_forces(ai, aj, nx, ny, 0.0, exy, 0.0, xa, ya, yb_i, yb_j, fe)
        _local_dofs(i, n_mobile, top_start, wall_dof, g, 0)
        _local_dofs(j, n_mobile, top_start, wall_dof, g, 3)
        # imposed non-affine velocities of wall disks (mobile dofs: unknown, v0 unused)
        for k in range(2):
            q = i if k == 0 else j
            if q >= n_mobile:
                ux = u_top if q >= top_start else 0.0
                v0[3 * k] = ux - shear * pos[q, 1]
                v0[3 * k + 1] = 0.0
                v0[3 * k + 2] = -omega_inf
        for a in range(6):
            ga = g[a]
            if ga < 0:
                continue
            acc = fe[a]
            for b in range(6):
                if g[b] >= 0:
                    data[slots[p, 6 * a + b]] += blk[a, b]
                else:
                    acc -= blk[a, b] * v0[b]
            rhs[ga] += acc
    return n_active


@njit(cache=True)
def lubrication_pair_forces(
    pos,
    radii,
    pairs,
    width,
    n_mobile,
    top_start,
    shear,
    u_top,
    u_na,
    v_y,
    delta,
    gap_cutoff,
    continuous,
    fpair,
    tpair,
    contact_lub=-1.0,
):
    """Hydrodynamic pair forces ``-R_lub V' + R_FE : E_inf`` once the velocities are known.

    ``u_na (N, 3)`` are the mobile disks' non-affine velocities and ``v_y`` the top wall's
    vertical velocity (as returned by
    :meth:`~granflow.particles.resistance.LubricatedSystem.solve`). Writes ``fpair (m, 2)``, the
    lubrication force on ``j`` exerted through the pair (on ``i`` it is the opposite, the engine's
    contact convention), and ``tpair (m, 2)``, the lubrication torques on ``i`` and ``j``. Inactive
    pairs get zeros. For the method of planes, and for the stresses: the pair's leading-order
    hydrodynamic stresslet is the dipole ``-(a_i + a_j) sym(n (x) fpair)`` (branch vector at contact
    distance; :mod:`granflow.particles.lubrication`).
    """
    exy = 0.5 * shear
    omega_inf = -0.5 * shear
    blk = np.empty((6, 6))
    fe = np.empty(6)
    v = np.empty(6)
    for p in range(pairs.shape[0]):
        fpair[p, 0] = 0.0
        fpair[p, 1] = 0.0
        tpair[p, 0] = 0.0
        tpair[p, 1] = 0.0
        i = pairs[p, 0]
        j = pairs[p, 1]
        if i >= n_mobile and j >= n_mobile:
            continue
        ai = radii[i]
        aj = radii[j]
        nx, ny, lub, log_lub = pair_gap(
            pos, radii, i, j, width, delta, gap_cutoff, continuous, contact_lub
        )
        if lub == 0.0 and log_lub == 0.0:
            continue
        xa, ya, yb_i, yb_j, yc_ii, yc_ij, yc_jj = pair_coefficients(ai, aj, lub, log_lub)
        fill_pair_block(nx, ny, xa, ya, yb_i, yb_j, yc_ii, yc_ij, yc_jj, blk)
        pair_strain_forces(ai, aj, nx, ny, 0.0, exy, 0.0, xa, ya, yb_i, yb_j, fe)
        for k in range(2):
            q = i if k == 0 else j
            if q < n_mobile:
                v[3 * k] = u_na[q, 0]
                v[3 * k + 1] = u_na[q, 1]
                v[3 * k + 2] = u_na[q, 2]
            else:
                top = q >= top_start
                v[3 * k] = (u_top if top else 0.0) - shear * pos[q, 1]
                v[3 * k + 1] = v_y if top else 0.0
                v[3 * k + 2] = -omega_inf
        for a in (2, 3, 4, 5):
            acc = fe[a]
            for b in range(6):
                acc -= blk[a, b] * v[b]
            if a == 2:
                tpair[p, 0] = acc
            elif a == 5:
                tpair[p, 1] = acc
            else:
                fpair[p, a - 3] = acc
