"""The velocity solve ``R_FU (U - U_inf) = F`` of the overdamped force and torque balance.

Mari et al. (2014), paper appendix A: ``F_H + F_C + F_ext = 0`` with the hydrodynamic force
``F_H = -R_FU (U - U_inf) + R_FE : E_inf``. ``F`` here is every non-hydrodynamic force and
torque on the mobile disks (contact springs), in engine units (length ``a``, ``eta_f = 1``,
time ``1/gammadot``; the Stokes drag is ``6 pi a_i`` and ``8 pi a_i^3``). Background flow:
``U_inf = (shear * y, 0)``, ``Omega_inf = -shear / 2`` (``shear`` is 1 while sheared, 0 during
the preparatory compression).

With Stokes drag only ``R_FU`` is diagonal and the solve is :func:`solve_drag_only`, per
particle inside the time-step kernel (the fast path). With lubrication
(:mod:`granflow.particles.lubrication`) ``R_FU`` is a sparse symmetric positive-definite matrix:
:class:`LubricatedSystem` assembles it (numba, sparsity pattern reused while the pair list is
unchanged) together with the top wall's vertical velocity as one more unknown of the same SPD
system (the Schur complement of appendix A, without forming it), and solves it with a sparse
Cholesky (CHOLMOD through scikit-sparse, symbolic analysis reused), a numba ``L D L^T``
(:func:`ldl_numeric`, SciPy's ordering once per pattern; the fallback without scikit-sparse),
SciPy's SuperLU (fill-reducing permutation reused) or a block-Jacobi preconditioned conjugate
gradient warm-started from the last solution that falls back to a direct solve when it stalls.
By default the direct solvers also reuse their last numerical factorisation as the
preconditioner of a warm-started CG (the matrix changes little from one step to the next) and
refactorise only when that CG needs more than 6 iterations to a relative residual of 1e-9: at
N = 600 this halves the cost of a step at the same accuracy (``benchmarks/lubrication_solver.py``;
6 iterations to 1e-9 instead of 12 to 1e-12: 0.76 (N = 600) and 0.69 (N = 150) times the time
per strain of a lubricated layer at J = 1.6e-3, one pair of runs each with about 15 % timing
noise, ``benchmarks/implicit_springs.py``; a direct solve is accepted at a relative residual of
1e-8). :func:`solve_lubricated`
does the whole step (assembly, numba LDL, factor reuse) inside numba, for a numba time loop.

Particle layout (the engine's): mobile disks ``[0, N)``, bottom-wall disks ``[N, top_start)``
(fixed, at rest), top-wall disks ``[top_start, n_total)`` (one rigid body: horizontal velocity
imposed, vertical velocity ``v_y`` unknown, no rotation). Pairs are ``(m, 2)`` index arrays with
the minimum image in x over the box width; wall-wall pairs carry no force on the walls' free
degree of freedom and are ignored.

Unknowns ``x = (U'_0, ..., U'_{N-1}, v_y)`` with ``U'_i = (u_x - shear*y_i, u_y, omega + shear/2)``
the non-affine velocities. The system is ``A x = b`` with ``A = P^T R P + kappa l_x e_W e_W^T``
(``P`` maps ``x`` to the particles' non-affine velocities; ``R`` holds the Stokes drag of the
mobile disks and the pair lubrication; the top wall's own drag ``kappa l_x`` replaces the Stokes
drag of its disks) and ``b = P^T (R_FE:E_inf + F - R V'_0) + F_wall,y``, ``V'_0`` being the imposed
non-affine velocities of the wall disks.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla
from numba import njit

from granflow.errors import SolverError
from granflow.particles.lubrication import (
    DELTA,
    FROZEN_CONTACT,
    GAP_CUTOFF,
    fill_pair_block,
    pair_coefficients,
    pair_gap,
    pair_strain_forces,
)


@njit(cache=True)
def solve_drag_only(force, torque, pos, c_t, c_r, n_mobile, shear, vel, omega):
    """Diagonal resistance solve for the mobile disks.

    ``U_i = U_inf(y_i) + F_i / c_i`` and ``Omega_i = -shear/2 + T_i / c_rot,i``
    (``c_i = 6 pi a_i``, ``c_rot,i = 8 pi a_i^3`` for Stokes drag, units ``eta_f a``).

    Returns the largest non-affine speed ``max |U_i - U_inf(y_i)|`` (units ``gammadot a``).
    """
    vmax = 0.0
    for i in range(n_mobile):
        ux = force[i, 0] / c_t[i]
        uy = force[i, 1] / c_t[i]
        vel[i, 0] = shear * pos[i, 1] + ux
        vel[i, 1] = uy
        omega[i] = -0.5 * shear + torque[i] / c_r[i]
        sp = math.sqrt(ux * ux + uy * uy)
        if sp > vmax:
            vmax = sp
    return vmax


# ---------------------------------------------------------------------------------------------
# numba kernels: pattern, assembly, matrix-vector product, preconditioned CG
# ---------------------------------------------------------------------------------------------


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
    vertical velocity (as returned by :meth:`LubricatedSystem.solve`). Writes ``fpair (m, 2)``,
    the lubrication force on ``j`` exerted through the pair (on ``i`` it is the opposite, the
    engine's contact convention), and ``tpair (m, 2)``, the lubrication torques on ``i`` and
    ``j``. Inactive pairs get zeros. For the method of planes, and for the stresses: the pair's
    leading-order hydrodynamic stresslet is the dipole ``-(a_i + a_j) sym(n (x) fpair)``
    (branch vector at contact distance; :mod:`granflow.particles.lubrication`).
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


@njit(cache=True)
def csr_matvec(indptr, indices, data, x, out):
    """``out = A x`` for a CSR matrix."""
    for r in range(indptr.shape[0] - 1):
        acc = 0.0
        for k in range(indptr[r], indptr[r + 1]):
            acc += data[k] * x[indices[k]]
        out[r] = acc


@njit(cache=True)
def block_jacobi(data, diag_slots, wall_slot, n, inv_blocks, inv_wall):
    """Inverses of the 3x3 diagonal blocks (and of the wall's diagonal) for the preconditioner.

    Returns False when a block is not positive definite (then the matrix is not SPD).
    """
    for i in range(diag_slots.shape[0]):
        a = data[diag_slots[i, 0]]
        b = data[diag_slots[i, 1]]
        c = data[diag_slots[i, 2]]
        d = data[diag_slots[i, 4]]
        e = data[diag_slots[i, 5]]
        f = data[diag_slots[i, 8]]
        # symmetric [[a b c] [b d e] [c e f]]: cofactors
        c00 = d * f - e * e
        c01 = c * e - b * f
        c02 = b * e - c * d
        det = a * c00 + b * c01 + c * c02
        if not (a > 0.0 and a * d - b * b > 0.0 and det > 0.0):
            return False
        inv = 1.0 / det
        inv_blocks[i, 0] = c00 * inv
        inv_blocks[i, 1] = c01 * inv
        inv_blocks[i, 2] = c02 * inv
        inv_blocks[i, 3] = c01 * inv
        inv_blocks[i, 4] = (a * f - c * c) * inv
        inv_blocks[i, 5] = (b * c - a * e) * inv
        inv_blocks[i, 6] = c02 * inv
        inv_blocks[i, 7] = (b * c - a * e) * inv
        inv_blocks[i, 8] = (a * d - b * b) * inv
    inv_wall[0] = 0.0
    if wall_slot >= 0:
        w = data[wall_slot]
        if not w > 0.0:
            return False
        inv_wall[0] = 1.0 / w
    return True


@njit(cache=True)
def _apply_preconditioner(inv_blocks, inv_wall, n, r, z):
    nm = inv_blocks.shape[0]
    for i in range(nm):
        r0 = r[3 * i]
        r1 = r[3 * i + 1]
        r2 = r[3 * i + 2]
        z[3 * i] = inv_blocks[i, 0] * r0 + inv_blocks[i, 1] * r1 + inv_blocks[i, 2] * r2
        z[3 * i + 1] = inv_blocks[i, 3] * r0 + inv_blocks[i, 4] * r1 + inv_blocks[i, 5] * r2
        z[3 * i + 2] = inv_blocks[i, 6] * r0 + inv_blocks[i, 7] * r1 + inv_blocks[i, 8] * r2
    if n > 3 * nm:
        z[n - 1] = inv_wall[0] * r[n - 1]


@njit(cache=True)
def _final_status(indptr, indices, data, b, x, q, n, bnorm, tol, status, it):
    """The true relative residual ``|b - A x| / |b|`` after a CG loop and the final status:
    a converged loop whose true residual is above ``10 tol`` becomes 1 (stalled), a non-finite
    residual 3. Returns ``(status, it, rel)``."""
    csr_matvec(indptr, indices, data, x, q)
    rr = 0.0
    for k in range(n):
        rk = b[k] - q[k]
        rr += rk * rk
    rel = math.sqrt(rr) / bnorm
    if status == 0 and not rel <= 10.0 * tol:
        status = 1
    if not math.isfinite(rel):
        status = 3
    return status, it, rel


@njit(cache=True)
def pcg(indptr, indices, data, b, x, inv_blocks, inv_wall, tol, maxiter, stall_window):
    """Block-Jacobi preconditioned conjugate gradient, in place on the initial guess ``x``.

    Stops when ``|b - A x| <= tol |b|`` (the true residual, recomputed at the end). Returns
    ``(status, iterations, relative_residual)``: status 0 converged, 1 stalled (the best
    residual did not fall by 10 % over ``stall_window`` iterations), 2 hit ``maxiter``,
    3 broke down (``p.A p <= 0`` or a non-finite value: the matrix is not SPD).
    """
    n = b.shape[0]
    r = np.empty(n)
    z = np.empty(n)
    q = np.empty(n)
    csr_matvec(indptr, indices, data, x, q)
    bnorm = 0.0
    for k in range(n):
        r[k] = b[k] - q[k]
        bnorm += b[k] * b[k]
    bnorm = math.sqrt(bnorm)
    if bnorm == 0.0:
        x[:] = 0.0
        return 0, 0, 0.0
    target = tol * bnorm
    _apply_preconditioner(inv_blocks, inv_wall, n, r, z)
    d = z.copy()
    rz = 0.0
    rr = 0.0
    for k in range(n):
        rz += r[k] * z[k]
        rr += r[k] * r[k]
    best = math.sqrt(rr)
    best_it = 0
    it = 0
    status = 2
    while it < maxiter:
        if math.sqrt(rr) <= target:
            status = 0
            break
        csr_matvec(indptr, indices, data, d, q)
        dq = 0.0
        for k in range(n):
            dq += d[k] * q[k]
        if not (dq > 0.0) or not math.isfinite(dq):
            status = 3
            break
        alpha = rz / dq
        rr = 0.0
        for k in range(n):
            x[k] += alpha * d[k]
            r[k] -= alpha * q[k]
            rr += r[k] * r[k]
        it += 1
        res = math.sqrt(rr)
        if res < 0.9 * best:
            best = res
            best_it = it
        elif it - best_it > stall_window:
            status = 1
            break
        _apply_preconditioner(inv_blocks, inv_wall, n, r, z)
        rz_new = 0.0
        for k in range(n):
            rz_new += r[k] * z[k]
        beta = rz_new / rz
        rz = rz_new
        for k in range(n):
            d[k] = z[k] + beta * d[k]
    return _final_status(indptr, indices, data, b, x, q, n, bnorm, tol, status, it)


@njit(cache=True)
def ldl_symbolic(n, indptr, indices, perm, iperm):
    """Elimination tree and column counts of ``L`` for ``P A P^T = L D L^T`` (Davis' LDL).

    ``A`` symmetric with both triangles stored (CSR = CSC); ``perm[k]`` is the row/column of
    ``A`` eliminated ``k``-th and ``iperm`` its inverse. Returns ``(Lp, parent)``.
    """
    parent = np.empty(n, dtype=np.int64)
    flag = np.empty(n, dtype=np.int64)
    lnz = np.zeros(n, dtype=np.int64)
    for k in range(n):
        parent[k] = -1
        flag[k] = k
        kk = perm[k]
        for p in range(indptr[kk], indptr[kk + 1]):
            i = iperm[indices[p]]
            if i < k:
                while flag[i] != k:
                    if parent[i] == -1:
                        parent[i] = k
                    lnz[i] += 1
                    flag[i] = k
                    i = parent[i]
    lp = np.zeros(n + 1, dtype=np.int64)
    for k in range(n):
        lp[k + 1] = lp[k] + lnz[k]
    return lp, parent


@njit(cache=True)
def ldl_numeric(n, indptr, indices, data, perm, iperm, lp, parent, li, lx, d):
    """Numerical ``L D L^T`` of ``P A P^T`` (up-looking, Davis' LDL) into ``li, lx, d``.

    Returns ``n`` on success, else the first step ``k`` with a pivot ``d[k] <= 0`` (the matrix
    is not positive definite) or a non-finite one.
    """
    y = np.zeros(n)
    pattern = np.empty(n, dtype=np.int64)
    flag = np.empty(n, dtype=np.int64)
    lnz = np.zeros(n, dtype=np.int64)
    for k in range(n):
        top = n
        flag[k] = k
        lnz[k] = 0
        kk = perm[k]
        for p in range(indptr[kk], indptr[kk + 1]):
            i = iperm[indices[p]]
            if i <= k:
                y[i] += data[p]
                length = 0
                while flag[i] != k:
                    pattern[length] = i
                    length += 1
                    flag[i] = k
                    i = parent[i]
                while length > 0:
                    top -= 1
                    length -= 1
                    pattern[top] = pattern[length]
        dk = y[k]
        y[k] = 0.0
        for t in range(top, n):
            i = pattern[t]
            yi = y[i]
            y[i] = 0.0
            p2 = lp[i] + lnz[i]
            for p in range(lp[i], p2):
                y[li[p]] -= lx[p] * yi
            l_ki = yi / d[i]
            dk -= l_ki * yi
            li[p2] = k
            lx[p2] = l_ki
            lnz[i] += 1
        if not (dk > 0.0 and math.isfinite(dk)):
            return k
        d[k] = dk
    return n


@njit(cache=True)
def ldl_solve(n, lp, li, lx, d, perm, b, x, y):
    """``x = A^{-1} b`` from ``P A P^T = L D L^T`` (``y``: work array of size ``n``)."""
    for k in range(n):
        y[k] = b[perm[k]]
    for j in range(n):
        yj = y[j]
        for p in range(lp[j], lp[j + 1]):
            y[li[p]] -= lx[p] * yj
    for j in range(n - 1, -1, -1):
        acc = y[j] / d[j]
        for p in range(lp[j], lp[j + 1]):
            acc -= lx[p] * y[li[p]]
        y[j] = acc
    for k in range(n):
        x[perm[k]] = y[k]


@njit(cache=True)
def pcg_ldl(indptr, indices, data, b, x, lp, li, lx, d, perm, tol, maxiter):
    """CG on ``A x = b`` preconditioned by an ``L D L^T`` factorisation (of a nearby matrix).

    In place on the initial guess ``x``. Returns ``(status, iterations, relative_residual)``:
    status 0 converged (true residual ``<= 10 tol``), 1 not within ``maxiter``, 3 broke down.
    """
    n = b.shape[0]
    r = np.empty(n)
    q = np.empty(n)
    z = np.empty(n)
    work = np.empty(n)
    csr_matvec(indptr, indices, data, x, q)
    bnorm = 0.0
    for k in range(n):
        r[k] = b[k] - q[k]
        bnorm += b[k] * b[k]
    bnorm = math.sqrt(bnorm)
    if bnorm == 0.0:
        x[:] = 0.0
        return 0, 0, 0.0
    target = tol * bnorm
    ldl_solve(n, lp, li, lx, d, perm, r, z, work)
    dd = z.copy()
    rz = 0.0
    rr = 0.0
    for k in range(n):
        rz += r[k] * z[k]
        rr += r[k] * r[k]
    it = 0
    status = 1
    while True:
        if math.sqrt(rr) <= target:
            status = 0
            break
        if it >= maxiter:
            break
        csr_matvec(indptr, indices, data, dd, q)
        dq = 0.0
        for k in range(n):
            dq += dd[k] * q[k]
        if not (dq > 0.0 and math.isfinite(dq)):
            status = 3
            break
        alpha = rz / dq
        rr = 0.0
        for k in range(n):
            x[k] += alpha * dd[k]
            r[k] -= alpha * q[k]
            rr += r[k] * r[k]
        it += 1
        ldl_solve(n, lp, li, lx, d, perm, r, z, work)
        rz_new = 0.0
        for k in range(n):
            rz_new += r[k] * z[k]
        beta = rz_new / rz
        rz = rz_new
        for k in range(n):
            dd[k] = z[k] + beta * dd[k]
    return _final_status(indptr, indices, data, b, x, q, n, bnorm, tol, status, it)


#: slots of the parameter array of a numba solve state (:meth:`LubricatedSystem.numba_state`)
(
    L_DELTA,
    L_CUTOFF,
    L_CONTINUOUS,
    L_REUSE,
    L_REUSE_TOL,
    L_REFACTOR_IT,
    L_WALL_SLOT,
    L_CHECK_TOL,
    L_FACTORED,
    L_ITERATIONS,
    L_FACTORISATIONS,
    L_RESIDUAL,
    L_CURRENT,
) = range(13)
LUB_PARAM_SIZE = 13


@njit(cache=True)
def solve_state(state):
    """Solve the system assembled in ``state`` (its ``data`` and ``rhs``) into its ``x``.

    With factor reuse on and a factorisation held, first a CG preconditioned by it, warm-started
    from ``x``; else (or when that needs more than ``refactor_iterations``) a fresh numba
    ``L D L^T`` factorisation. Returns 0 (solved), 1 (matrix not positive definite) or 2
    (residual above ``check_tol``); ``prm[L_CURRENT]`` says whether the held factorisation is
    that of the present ``data``.
    """
    (indptr, indices, _, _, perm, _, lp, _, li, lx, d, data, rhs, x, prm) = state
    n = rhs.shape[0]
    done = False
    if prm[L_REUSE] != 0.0 and prm[L_FACTORED] != 0.0:
        xs = x.copy()
        status, it, res = pcg_ldl(
            indptr,
            indices,
            data,
            rhs,
            xs,
            lp,
            li,
            lx,
            d,
            perm,
            prm[L_REUSE_TOL],
            np.int64(prm[L_REFACTOR_IT]),
        )
        if status == 0:
            x[:] = xs
            prm[L_CURRENT] = 0.0
            prm[L_ITERATIONS] = it
            prm[L_RESIDUAL] = res
            done = True
    if not done:
        if not _factor(state):
            return 1
        prm[L_ITERATIONS] = 0.0
        xs = np.empty(n)
        res = _direct_solve(state, rhs, xs)
        if not res <= prm[L_CHECK_TOL]:
            return 2
        prm[L_RESIDUAL] = res
        x[:] = xs
    return 0


@njit(cache=True)
def _factor(state):
    """Factorise ``state``'s matrix afresh; False if it is not positive definite."""
    (indptr, indices, _, _, perm, iperm, lp, parent, li, lx, d, data, _, _, prm) = state
    n = state[12].shape[0]
    prm[L_FACTORED] = 0.0
    prm[L_CURRENT] = 0.0
    if ldl_numeric(n, indptr, indices, data, perm, iperm, lp, parent, li, lx, d) < n:
        return False
    prm[L_FACTORED] = 1.0
    prm[L_CURRENT] = 1.0
    prm[L_FACTORISATIONS] += 1.0
    return True


@njit(cache=True)
def _direct_solve(state, b, x):
    """``x`` from the held factorisation for ``b``; returns the relative residual with the
    present matrix."""
    (indptr, indices, _, _, perm, _, lp, _, li, lx, d, data, _, _, _) = state
    n = b.shape[0]
    work = np.empty(n)
    ldl_solve(n, lp, li, lx, d, perm, b, x, work)
    q = np.empty(n)
    csr_matvec(indptr, indices, data, x, q)
    rr = 0.0
    bb = 0.0
    for k in range(n):
        rr += (b[k] - q[k]) ** 2
        bb += b[k] * b[k]
    return math.sqrt(rr / bb) if bb > 0.0 else math.sqrt(rr)


@njit(cache=True)
def solve_again(state, b, x):
    """Solve the matrix already in ``state`` for another right-hand side ``b`` into ``x``.

    The held factorisation is used directly when it is that of the present ``data``
    (``prm[L_CURRENT]``), else as the preconditioner of a CG started from ``x``; if that does
    not converge within ``refactor_iterations`` the matrix is factorised afresh. Returns the
    status of :func:`solve_state`.
    """
    (indptr, indices, _, _, perm, _, lp, _, li, lx, d, data, _, _, prm) = state
    if prm[L_FACTORED] != 0.0 and prm[L_CURRENT] == 0.0:
        status, it, _ = pcg_ldl(
            indptr, indices, data, b, x, lp, li, lx, d, perm, prm[L_REUSE_TOL],
            np.int64(prm[L_REFACTOR_IT]),
        )  # fmt: skip
        prm[L_ITERATIONS] += it
        if status == 0:
            return 0
    if prm[L_CURRENT] == 0.0 and not _factor(state):
        return 1
    if not _direct_solve(state, b, x) <= prm[L_CHECK_TOL]:
        return 2
    return 0


@njit(cache=True)
def write_velocities(x, pos, n_mobile, top_start, shear, vel, omega):
    """Full velocities ``vel, omega`` of the mobile disks from the non-affine unknowns ``x``;
    returns ``(vmax, v_y)``: the largest non-affine speed and the top wall's velocity."""
    n = x.shape[0]
    vmax = 0.0
    for i in range(n_mobile):
        ux = x[3 * i]
        uy = x[3 * i + 1]
        vel[i, 0] = shear * pos[i, 1] + ux
        vel[i, 1] = uy
        omega[i] = x[3 * i + 2] - 0.5 * shear
        sp_ = math.sqrt(ux * ux + uy * uy)
        if sp_ > vmax:
            vmax = sp_
    vy = x[n - 1] if top_start < pos.shape[0] else 0.0
    return vmax, vy


@njit(cache=True)
def assemble_state(state, pos, radii, pairs, width, c_t, c_r, n_mobile, top_start, shear, u_top,
                   force, torque, wall_force_y, kappa_lx, contact_lub=-1.0):  # fmt: skip
    """:func:`assemble_system` into the ``data`` and ``rhs`` of a numba solve ``state``, with
    its lubrication parameters and scatter map; ``contact_lub`` the squeeze function in contact
    (it depends on ``k_n``, so the caller passes it: negative, the default, for the lubrication
    frozen at zero gap)."""
    prm = state[14]
    assemble_system(
        pos, radii, pairs, width, n_mobile, top_start, shear, u_top, c_t, c_r, force, torque,
        wall_force_y, kappa_lx, prm[L_DELTA], prm[L_CUTOFF], prm[L_CONTINUOUS] != 0.0,
        state[2], state[3], np.int64(prm[L_WALL_SLOT]), state[11], state[12], contact_lub,
    )  # fmt: skip


@njit(cache=True)
def solve_lubricated(
    force,
    torque,
    pos,
    radii,
    pairs,
    width,
    c_t,
    c_r,
    n_mobile,
    top_start,
    shear,
    u_top,
    wall_force_y,
    kappa_lx,
    state,
    vel,
    omega,
    contact_lub=-1.0,
):
    """Lubricated velocity solve callable from a numba time loop (the drop-in for
    :func:`solve_drag_only`, plus the top wall).

    ``state`` is :meth:`LubricatedSystem.numba_state` for the current pair list (its numba LDL
    factorisation is reused as a CG preconditioner while that converges within
    ``refactor_iterations``). Writes the full velocities ``vel (>=N, 2)`` and ``omega (>=N,)``
    of the mobile disks. Returns ``(vmax, v_y, status)``: the largest non-affine speed, the top
    wall's vertical velocity, and 0 (solved), 1 (matrix not positive definite) or 2 (residual
    above ``check_tol``): on a non-zero status nothing is written and the caller must stop.
    ``contact_lub``: the squeeze function in contact (:func:`assemble_state`).
    """
    assemble_state(
        state, pos, radii, pairs, width, c_t, c_r, n_mobile, top_start, shear, u_top, force,
        torque, wall_force_y, kappa_lx, contact_lub,
    )  # fmt: skip
    status = solve_state(state)
    if status != 0:
        return 0.0, 0.0, status
    vmax, vy = write_velocities(state[13], pos, n_mobile, top_start, shear, vel, omega)
    return vmax, vy, 0


# ---------------------------------------------------------------------------------------------
# linear solvers (object layer)
# ---------------------------------------------------------------------------------------------


def cholmod_available() -> bool:
    """Whether scikit-sparse's CHOLMOD can be imported here."""
    try:
        import sksparse.cholmod  # noqa: F401
    except ImportError:
        return False
    return True


def _csc(indptr, indices, data, n):
    # A is symmetric: its CSR arrays are also its CSC arrays.
    return sp.csc_matrix((data, indices, indptr), shape=(n, n))


class _DirectSolver:
    """A direct solver: ``new_pattern`` once per sparsity pattern, ``factor`` once per matrix
    (raises :class:`SolverError` unless the matrix is positive definite), ``solve`` per
    right-hand side with the last factorisation."""

    name = ""

    def new_pattern(self, indptr, indices, n):
        raise NotImplementedError

    def factor(self, data):
        raise NotImplementedError

    def solve(self, rhs):
        raise NotImplementedError

    def factor_solve(self, data, rhs):
        self.factor(data)
        return self.solve(rhs)


class CholmodSolver(_DirectSolver):
    """Sparse Cholesky through CHOLMOD (scikit-sparse): symbolic analysis once per pattern.

    ``mode`` is CHOLMOD's ``"simplicial"`` (no BLAS threads; the default, fastest measured
    here on these matrices) or ``"supernodal"``.
    """

    name = "cholmod"

    def __init__(self, mode: str = "simplicial"):
        from sksparse import cholmod

        self._cholmod = cholmod
        self.mode = mode
        self._factor = None

    def new_pattern(self, indptr, indices, n):
        self._indptr, self._indices, self._n = indptr, indices, n
        self._factor = None

    def factor(self, data):
        a = _csc(self._indptr, self._indices, data, self._n)
        try:
            if self._factor is None:
                self._factor = self._cholmod.analyze(a, mode=self.mode, ordering_method="amd")
            self._factor.cholesky_inplace(a)
        except self._cholmod.CholmodError as exc:
            raise SolverError(f"resistance matrix is not positive definite ({exc})") from exc
        # the simplicial factorisation is L D L^T and accepts indefinite matrices: check D
        if self.mode == "simplicial" and not np.all(self._factor.D() > 0.0):
            raise SolverError("resistance matrix is not positive definite (CHOLMOD pivot <= 0)")

    def solve(self, rhs):
        return self._factor.solve_A(rhs)


class SuperLUSolver(_DirectSolver):
    """SciPy's SuperLU without pivoting on the symmetrically permuted matrix.

    The fill-reducing permutation (SuperLU's ``MMD_AT_PLUS_A``) is computed once per pattern;
    later factorisations run on ``P A P^T`` with the natural order.
    """

    name = "superlu"

    def new_pattern(self, indptr, indices, n):
        self._indptr, self._indices, self._n = indptr, indices, n
        self._perm = None

    def _setup(self, data):
        a = _csc(self._indptr, self._indices, data, self._n)
        lu = spla.splu(
            a,
            permc_spec="MMD_AT_PLUS_A",
            diag_pivot_thresh=0.0,
            options={"SymmetricMode": True},
        )
        perm = lu.perm_c
        inv = np.empty_like(perm)
        inv[perm] = np.arange(perm.size)
        # pattern of P A P^T with the map from its data to A's data
        ones = np.arange(1, data.size + 1, dtype=float)
        marker = _csc(self._indptr, self._indices, ones, self._n)
        b = marker[inv][:, inv].tocsc()
        b.sort_indices()
        self._perm = inv
        self._bmap = b.data.astype(np.int64) - 1
        self._bind, self._bptr = b.indices, b.indptr

    def factor(self, data):
        if self._perm is None:
            self._setup(data)
        b = sp.csc_matrix((data[self._bmap], self._bind, self._bptr), shape=(self._n, self._n))
        try:
            lu = spla.splu(
                b,
                permc_spec="NATURAL",
                diag_pivot_thresh=0.0,
                options={"SymmetricMode": True},
            )
        except RuntimeError as exc:
            raise SolverError(f"resistance matrix is singular ({exc})") from exc
        # no pivoting on a symmetric matrix: A = L D L^T with D = diag(U); SPD iff D > 0
        if not np.all(lu.U.diagonal() > 0.0):
            raise SolverError("resistance matrix is not positive definite (SuperLU pivot <= 0)")
        self._lu = lu

    def solve(self, rhs):
        x = np.empty_like(rhs)
        x[self._perm] = self._lu.solve(rhs[self._perm])
        return x


class CholespySolver(_DirectSolver):
    """CHOLMOD bundled in the ``cholespy`` wheel (analysis and factorisation at every step)."""

    name = "cholespy"

    def __init__(self):
        import cholespy

        self._mod = cholespy

    def new_pattern(self, indptr, indices, n):
        self._indptr = indptr.astype(np.int32)
        self._indices = indices.astype(np.int32)
        self._n = n

    def factor(self, data):
        try:
            self._s = self._mod.CholeskySolverD(
                self._n, self._indptr, self._indices, data, self._mod.MatrixType.CSR
            )
        except (RuntimeError, ValueError) as exc:
            raise SolverError(f"resistance matrix is not positive definite ({exc})") from exc

    def solve(self, rhs):
        x = np.zeros_like(rhs)
        self._s.solve(np.ascontiguousarray(rhs), x)
        return x


class NumbaLDLSolver(_DirectSolver):
    """Sparse ``L D L^T`` in numba (Davis' up-looking LDL): no dependency beyond SciPy.

    The fill-reducing ordering is SuperLU's minimum degree on ``A + A^T`` (computed once per
    pattern, from the first matrix), then the elimination tree; each step is one numerical
    factorisation (:func:`ldl_numeric`), whose kernels can also be called from a numba loop.
    """

    name = "ldl"

    def new_pattern(self, indptr, indices, n):
        self._indptr, self._indices, self._n = indptr, indices, n
        self.perm = None

    def _setup(self, data):
        a = _csc(self._indptr, self._indices, data, self._n)
        lu = spla.splu(
            a, permc_spec="MMD_AT_PLUS_A", diag_pivot_thresh=0.0, options={"SymmetricMode": True}
        )
        # SuperLU factorises A[:, q] with q[perm_c] = arange: the k-th eliminated is q[k]
        self.iperm = np.ascontiguousarray(lu.perm_c, dtype=np.int64)
        self.perm = np.empty_like(self.iperm)
        self.perm[self.iperm] = np.arange(self._n)
        self.lp, self.parent = ldl_symbolic(
            self._n, self._indptr, self._indices, self.perm, self.iperm
        )
        nnz = int(self.lp[-1])
        self.li = np.empty(nnz, dtype=np.int32)
        self.lx = np.empty(nnz)
        self.d = np.empty(self._n)
        self._work = np.empty(self._n)

    def factor(self, data):
        if self.perm is None:
            self._setup(data)
        k = ldl_numeric(
            self._n,
            self._indptr,
            self._indices,
            data,
            self.perm,
            self.iperm,
            self.lp,
            self.parent,
            self.li,
            self.lx,
            self.d,
        )
        if k < self._n:
            raise SolverError(
                f"resistance matrix is not positive definite (LDL pivot {k} <= 0 or not finite)"
            )

    def solve(self, rhs):
        x = np.empty(self._n)
        ldl_solve(self._n, self.lp, self.li, self.lx, self.d, self.perm, rhs, x, self._work)
        return x


def make_direct_solver(name: str = "auto") -> _DirectSolver:
    """A direct solver by name: ``"cholmod"``, ``"superlu"``, ``"ldl"``, ``"cholespy"``, ``"auto"``.

    ``"auto"`` is CHOLMOD when scikit-sparse is installed, the numba LDL otherwise (faster than
    SuperLU here: ``benchmarks/lubrication_solver.py``).
    """
    if name == "auto":
        name = "cholmod" if cholmod_available() else "ldl"
    if name == "cholmod":
        return CholmodSolver()
    if name == "cholmod-supernodal":
        return CholmodSolver(mode="supernodal")
    if name == "superlu":
        return SuperLUSolver()
    if name == "cholespy":
        return CholespySolver()
    if name == "ldl":
        return NumbaLDLSolver()
    raise ValueError(f"unknown direct solver {name!r}")


@dataclass
class SolveInfo:
    """What the last solve did: method used, CG iterations, relative residual, fallbacks."""

    method: str = ""
    iterations: int = 0
    residual: float = 0.0
    fallback: bool = False
    n_lubricated: int = 0
    stats: dict = field(
        default_factory=lambda: {"solves": 0, "fallbacks": 0, "patterns": 0, "factorisations": 0}
    )


class LubricatedSystem:
    """Resistance matrix of the lubricated monolayer and its solve (paper appendix A).

    Parameters
    ----------
    n_mobile, top_start, n_total : int
        The engine's layout (module docstring). ``top_start == n_total``: no top wall unknown.
    method : str
        ``"auto"`` (CHOLMOD if installed, else the numba LDL), ``"cholmod"``, ``"ldl"``,
        ``"superlu"``, ``"cholespy"``, or ``"cg"`` (block-Jacobi PCG, warm-started, with a
        direct fallback).
    reuse_factor, refactor_iterations, reuse_tol :
        Direct methods only: with ``reuse_factor`` a step first tries a conjugate gradient
        preconditioned by the last factorisation (of a slightly different matrix), warm-started
        from the last solution, to the relative residual ``reuse_tol``; when that needs more than
        ``refactor_iterations`` iterations (or fails) the matrix is factorised afresh.
    delta, gap_cutoff, continuous :
        Lubrication regularisation, cut-off reduced gap and cut-off continuity
        (:mod:`granflow.particles.lubrication`).
    contact_lub : float
        The squeeze gap function in contact used by :meth:`assemble` and :meth:`pair_forces`
        (:func:`granflow.particles.lubrication.contact_squeeze_function`, proportional to
        ``k_n``: set it again when the stiffness changes); negative (the default) for the
        lubrication frozen at zero gap. The numba solve of :meth:`numba_state` takes it as an
        argument instead (:func:`solve_lubricated`).
    cg_tol, cg_maxiter, cg_stall :
        CG relative-residual tolerance, iteration cap and stall window.
    check_tol : float
        A direct solve whose relative residual exceeds this raises :class:`SolverError`.
    """

    def __init__(
        self,
        n_mobile: int,
        top_start: int,
        n_total: int,
        *,
        method: str = "auto",
        delta: float = DELTA,
        gap_cutoff: float = GAP_CUTOFF,
        continuous: bool = True,
        contact_lub: float = FROZEN_CONTACT,
        cg_tol: float = 1e-10,
        cg_maxiter: int = 2000,
        cg_stall: int = 200,
        check_tol: float = 1e-8,
        reuse_factor: bool = True,
        refactor_iterations: int = 6,
        reuse_tol: float = 1e-9,
    ):
        if not (0 <= n_mobile <= top_start <= n_total):
            raise ValueError("need 0 <= n_mobile <= top_start <= n_total")
        self.n_mobile, self.top_start, self.n_total = n_mobile, top_start, n_total
        self.has_wall = top_start < n_total
        self.n = 3 * n_mobile + (1 if self.has_wall else 0)
        self.delta, self.gap_cutoff, self.continuous = float(delta), float(gap_cutoff), continuous
        self.contact_lub = float(contact_lub)
        self.method = method
        self.cg = method == "cg"
        self.direct = make_direct_solver("auto" if self.cg else method)
        self.cg_tol, self.cg_maxiter, self.cg_stall = cg_tol, cg_maxiter, cg_stall
        self.check_tol = check_tol
        self.reuse_factor = bool(reuse_factor) and not self.cg
        self.refactor_iterations, self.reuse_tol = int(refactor_iterations), float(reuse_tol)
        self._factored = False
        self._pairs = None
        self.data = np.zeros(0)
        self.rhs = np.zeros(self.n)
        self._x = np.zeros(self.n)
        self.info = SolveInfo()

    # -- pattern --------------------------------------------------------------------------
    def set_pairs(self, pairs: np.ndarray) -> bool:
        """Use this pair list; rebuild the pattern only if it changed. Returns True if rebuilt."""
        pairs = np.ascontiguousarray(pairs, dtype=np.int64)
        if self._pairs is not None and np.array_equal(pairs, self._pairs):
            return False
        lo, hi = np.minimum(pairs[:, 0], pairs[:, 1]), np.maximum(pairs[:, 0], pairs[:, 1])
        if np.any(lo == hi) or np.unique(lo * self.n_total + hi).shape[0] != pairs.shape[0]:
            raise ValueError("pairs must be distinct (i, j) with i != j, each pair listed once")
        self._pairs = pairs
        ind = build_pattern(self.n_mobile, self.top_start, self.n_total, pairs)
        self.indptr, self.indices, self.slots, self.diag_slots, self.wall_slot = ind
        self.data = np.zeros(self.indices.shape[0])
        self.direct.new_pattern(self.indptr, self.indices, self.n)
        self._factored = False
        self.info.stats["patterns"] += 1
        return True

    # -- assembly -------------------------------------------------------------------------
    def assemble(
        self,
        pos,
        radii,
        pairs,
        width,
        *,
        shear=1.0,
        u_top=0.0,
        drag_t=None,
        drag_r=None,
        force=None,
        torque=None,
        wall_force_y=0.0,
        kappa_lx=0.0,
    ) -> None:
        """Assemble ``A`` and ``b`` (engine units; see :func:`assemble_system`).

        ``drag_t``/``drag_r`` default to the Stokes drag ``6 pi a_i``/``8 pi a_i^3``;
        ``force``/``torque`` (given forces on the mobile disks) default to zero.
        """
        self.set_pairs(pairs)
        nm = self.n_mobile
        radii = np.ascontiguousarray(radii, dtype=float)
        if drag_t is None:
            drag_t = 6.0 * np.pi * radii[:nm]
        if drag_r is None:
            drag_r = 8.0 * np.pi * radii[:nm] ** 3
        if force is None:
            force = np.zeros((nm, 2))
        if torque is None:
            torque = np.zeros(nm)
        drag_t = np.ascontiguousarray(drag_t, dtype=float)
        drag_r = np.ascontiguousarray(drag_r, dtype=float)
        if not (np.all(drag_t > 0) and np.all(drag_r > 0) and kappa_lx >= 0):
            # with positive drags the matrix is SPD by construction (PSD pair blocks)
            raise SolverError(
                "resistance: drag coefficients must be positive and kappa*l_x >= 0, got "
                f"min drag {min(drag_t.min(initial=1.0), drag_r.min(initial=1.0)):.3g}, "
                f"kappa*l_x {kappa_lx:.3g}"
            )
        self.info.n_lubricated = assemble_system(
            np.ascontiguousarray(pos, dtype=float),
            radii,
            self._pairs,
            float(width),
            nm,
            self.top_start,
            float(shear),
            float(u_top),
            drag_t,
            drag_r,
            np.ascontiguousarray(force, dtype=float),
            np.ascontiguousarray(torque, dtype=float),
            float(wall_force_y),
            float(kappa_lx),
            self.delta,
            self.gap_cutoff,
            self.continuous,
            self.slots,
            self.diag_slots,
            self.wall_slot,
            self.data,
            self.rhs,
            self.contact_lub,
        )

    def pair_forces(self, pos, radii, width, u_na, v_y, *, shear=1.0, u_top=0.0):
        """Lubrication force on ``j`` ``(m, 2)`` and torques on ``(i, j)`` ``(m, 2)`` per pair.

        For the pair list of the last :meth:`assemble`, given the solved velocities
        (see :func:`lubrication_pair_forces`).
        """
        m = self._pairs.shape[0]
        fpair, tpair = np.zeros((m, 2)), np.zeros((m, 2))
        lubrication_pair_forces(
            np.ascontiguousarray(pos, dtype=float),
            np.ascontiguousarray(radii, dtype=float),
            self._pairs,
            float(width),
            self.n_mobile,
            self.top_start,
            float(shear),
            float(u_top),
            np.ascontiguousarray(u_na, dtype=float),
            float(v_y),
            self.delta,
            self.gap_cutoff,
            self.continuous,
            fpair,
            tpair,
            self.contact_lub,
        )
        return fpair, tpair

    def numba_state(self, pairs=None) -> tuple:
        """The arrays :func:`solve_lubricated` needs, for ``pairs`` (or the current pair list).

        Build it again after every pair-list rebuild (cost: the pattern, SuperLU's ordering of
        a surrogate SPD matrix with the same pattern, and the elimination tree: a few ms at
        N = 600). The last element is the parameter array (``L_*`` slots), where
        ``solve_lubricated`` also counts iterations and factorisations.
        """
        if pairs is not None:
            self.set_pairs(pairs)
        n = self.n
        lengths = np.diff(self.indptr)
        rows = np.repeat(np.arange(n), lengths)
        surrogate = np.where(self.indices == rows, lengths[rows] + 1.0, -1.0)  # SPD, same pattern
        ldl = NumbaLDLSolver()
        ldl.new_pattern(self.indptr, self.indices, n)
        ldl._setup(surrogate)
        prm = np.zeros(LUB_PARAM_SIZE)
        prm[L_DELTA] = self.delta
        prm[L_CUTOFF] = self.gap_cutoff
        prm[L_CONTINUOUS] = 1.0 if self.continuous else 0.0
        prm[L_REUSE] = 1.0 if self.reuse_factor else 0.0
        prm[L_REUSE_TOL] = self.reuse_tol
        prm[L_REFACTOR_IT] = self.refactor_iterations
        prm[L_WALL_SLOT] = self.wall_slot
        prm[L_CHECK_TOL] = self.check_tol
        return (
            self.indptr,
            self.indices,
            self.slots,
            self.diag_slots,
            ldl.perm,
            ldl.iperm,
            ldl.lp,
            ldl.parent,
            ldl.li,
            ldl.lx,
            ldl.d,
            np.zeros(self.indices.shape[0]),
            np.zeros(n),
            np.zeros(n),
            prm,
        )

    def matrix(self) -> sp.csr_matrix:
        """The assembled matrix ``A`` as a SciPy CSR matrix (a copy)."""
        return sp.csr_matrix((self.data.copy(), self.indices, self.indptr), shape=(self.n, self.n))

    # -- solve ----------------------------------------------------------------------------
    def _direct(self):
        self._factored = False
        self.direct.factor(self.data)
        self.info.stats["factorisations"] += 1
        self._factored = True
        x = self.direct.solve(self.rhs)
        res = self._residual(x)
        if not res <= self.check_tol:
            raise SolverError(
                f"resistance solve ({self.direct.name}) failed: relative residual {res:.3g} "
                f"> {self.check_tol:.3g} (matrix not SPD or singular)"
            )
        return x, res

    def _stale_pcg(self, x0):
        """CG preconditioned by the last factorisation; ``(x, it, res)`` or None on failure."""
        b = self.rhs
        bn = float(np.linalg.norm(b))
        if bn == 0.0:
            return np.zeros(self.n), 0, 0.0
        q = np.empty(self.n)
        x = np.array(x0, dtype=float)
        csr_matvec(self.indptr, self.indices, self.data, x, q)
        r = b - q
        target = self.reuse_tol * bn
        z = self.direct.solve(r)
        d = z.copy()
        rz = float(r @ z)
        it = 0
        while float(np.linalg.norm(r)) > target:
            if it >= self.refactor_iterations:
                return None
            csr_matvec(self.indptr, self.indices, self.data, d, q)
            dq = float(d @ q)
            if not (dq > 0.0 and np.isfinite(dq)):
                return None
            alpha = rz / dq
            x += alpha * d
            r -= alpha * q
            z = self.direct.solve(r)
            rz_new = float(r @ z)
            d *= rz_new / rz
            d += z
            rz = rz_new
            it += 1
        res = self._residual(x)
        if not res <= 10.0 * self.reuse_tol:
            return None
        return x, it, res

    def _stale_pcg_ldl(self, x0):
        """As :meth:`_stale_pcg`, all in numba (:func:`pcg_ldl`)."""
        d = self.direct
        x = np.array(x0, dtype=float)
        status, it, res = pcg_ldl(
            self.indptr,
            self.indices,
            self.data,
            self.rhs,
            x,
            d.lp,
            d.li,
            d.lx,
            d.d,
            d.perm,
            self.reuse_tol,
            self.refactor_iterations,
        )
        return (x, it, res) if status == 0 else None

    def _residual(self, x):
        q = np.empty(self.n)
        csr_matvec(self.indptr, self.indices, self.data, x, q)
        bn = np.linalg.norm(self.rhs)
        if bn == 0.0:
            return float(np.linalg.norm(q))
        return float(np.linalg.norm(self.rhs - q) / bn)

    def solve(self, x0: np.ndarray | None = None) -> tuple[np.ndarray, float]:
        """Solve the assembled system. Returns ``(U' (N, 3), v_y)``.

        ``U'`` are the non-affine velocities ``(u_x - shear y, u_y, omega + shear/2)``; ``v_y``
        the top wall's vertical velocity (0 without a top wall). CG starts from ``x0`` if given,
        else from the last solution. Raises :class:`SolverError` when no solver reaches the
        requested accuracy (never returns a wrong velocity silently).
        """
        if not np.all(np.isfinite(self.data)) or not np.all(np.isfinite(self.rhs)):
            raise SolverError("resistance system has non-finite entries (check positions/forces)")
        info = self.info
        info.fallback = False
        info.iterations = 0
        info.stats["solves"] += 1
        if self.cg:
            x = np.array(x0 if x0 is not None else self._x, dtype=float)
            inv_blocks = np.empty((self.n_mobile, 9))
            inv_wall = np.zeros(1)
            spd = block_jacobi(
                self.data, self.diag_slots, self.wall_slot, self.n, inv_blocks, inv_wall
            )
            status = 3
            if spd:
                status, it, res = pcg(
                    self.indptr,
                    self.indices,
                    self.data,
                    self.rhs,
                    x,
                    inv_blocks,
                    inv_wall,
                    self.cg_tol,
                    self.cg_maxiter,
                    self.cg_stall,
                )
                info.iterations = it
            if status == 0:
                info.method, info.residual = "cg", res
            else:
                info.fallback = True
                info.stats["fallbacks"] += 1
                x, info.residual = self._direct()
                info.method = f"cg->{self.direct.name}"
        else:
            out = None
            if self.reuse_factor and self._factored:
                x_start = x0 if x0 is not None else self._x
                if isinstance(self.direct, NumbaLDLSolver):
                    out = self._stale_pcg_ldl(x_start)
                else:
                    out = self._stale_pcg(x_start)
            if out is not None:
                x, info.iterations, info.residual = out
                info.method = f"{self.direct.name}+stale-pcg"
            else:
                x, info.residual = self._direct()
                info.method = self.direct.name
        self._x = x
        u = x[: 3 * self.n_mobile].reshape(self.n_mobile, 3)
        vy = float(x[-1]) if self.has_wall else 0.0
        return u, vy
