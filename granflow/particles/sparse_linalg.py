"""Sparse linear algebra of the lubricated velocity solve, in numba.

The CSR product (:func:`csr_matvec`), the block-Jacobi preconditioner (:func:`block_jacobi`),
Davis' up-looking sparse ``L D L^T`` (:func:`ldl_symbolic`, :func:`ldl_numeric`,
:func:`ldl_solve`) and one preconditioned conjugate gradient (:func:`conjugate_gradient`, with
the block-Jacobi :func:`pcg` of ``LubricatedSystem(method="cg")`` and the factor-reusing
:func:`pcg_ldl` of the time loop). Matrices are symmetric with both triangles stored, so their
CSR arrays are also their CSC arrays.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit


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


@njit(inline="always")
def apply_block_jacobi(pre, r, z):
    """``z = M^{-1} r`` with the block-Jacobi preconditioner ``pre = (inv_blocks, inv_wall)``
    of :func:`block_jacobi`."""
    inv_blocks, inv_wall = pre
    n = r.shape[0]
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


@njit(inline="always")
def apply_ldl(pre, r, z):
    """``z = A^{-1} r`` from the ``L D L^T`` factorisation ``pre = (lp, li, lx, d, perm, work)``
    (:func:`ldl_numeric`; ``work``: an array of the system's size)."""
    lp, li, lx, d, perm, work = pre
    ldl_solve(r.shape[0], lp, li, lx, d, perm, r, z, work)


@njit(inline="always")
def conjugate_gradient(precondition, pre, indptr, indices, data, b, x, tol, maxiter, stall_window):
    """Preconditioned conjugate gradient on ``A x = b`` (CSR ``A``), in place on the initial
    guess ``x``: the one CG of the engine, for any preconditioner ``precondition(pre, r, z)``
    (``z = M^{-1} r``: :func:`apply_block_jacobi`, :func:`apply_ldl`).

    Stops when ``|r| <= tol |b|`` (the recurrence's residual; the true one is recomputed at the
    end, :func:`_final_status`). Returns ``(status, iterations, relative_residual)``: status 0
    converged (true residual ``<= 10 tol``), 1 stalled (the best residual did not fall by 10 %
    over ``stall_window`` iterations) or converged only in the recurrence, 2 hit ``maxiter``,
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
    precondition(pre, r, z)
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
    while True:
        if math.sqrt(rr) <= target:
            status = 0
            break
        if it >= maxiter:
            break
        csr_matvec(indptr, indices, data, d, q)
        dq = 0.0
        for k in range(n):
            dq += d[k] * q[k]
        if not (dq > 0.0 and math.isfinite(dq)):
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
        precondition(pre, r, z)
        rz_new = 0.0
        for k in range(n):
            rz_new += r[k] * z[k]
        beta = rz_new / rz
        rz = rz_new
        for k in range(n):
            d[k] = z[k] + beta * d[k]
    return _final_status(indptr, indices, data, b, x, q, n, bnorm, tol, status, it)


@njit(cache=True)
def pcg(indptr, indices, data, b, x, inv_blocks, inv_wall, tol, maxiter, stall_window):
    """:func:`conjugate_gradient` preconditioned by the 3x3 diagonal blocks of :func:`block_jacobi`
    (``LubricatedSystem(method="cg")``)."""
    return conjugate_gradient(apply_block_jacobi, (inv_blocks, inv_wall), indptr, indices, data,
                              b, x, tol, maxiter, stall_window)  # fmt: skip


@njit(cache=True)
def pcg_ldl(indptr, indices, data, b, x, lp, li, lx, d, perm, tol, maxiter):
    """:func:`conjugate_gradient` preconditioned by an ``L D L^T`` factorisation (of a nearby
    matrix: the factor reuse of the time loop), without the stall test. Status 0 converged,
    2 not within ``maxiter``, 3 broke down."""
    work = np.empty(b.shape[0])
    return conjugate_gradient(apply_ldl, (lp, li, lx, d, perm, work), indptr, indices, data, b,
                              x, tol, maxiter, maxiter)  # fmt: skip
