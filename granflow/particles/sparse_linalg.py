"""Sparse linear algebra of the lubricated velocity solve, in numba.

The CSR product (:func:`csr_matvec`), the block-Jacobi preconditioner (:func:`block_jacobi`),
Davis' up-looking sparse ``L D L^T``, scalar (:func:`ldl_symbolic`, :func:`ldl_numeric`,
:func:`ldl_solve`) and on 3x3 blocks (:func:`block_pattern`, :func:`block_ldl_numeric`,
:func:`block_ldl_solve`: the engine's, with the elimination tree of :func:`ldl_symbolic` on the
block graph), and one preconditioned conjugate gradient (:func:`conjugate_gradient`, with the
block-Jacobi :func:`pcg` of ``LubricatedSystem(method="cg")`` and the factor-reusing
:func:`pcg_ldl` of the time loop, on the block factorisation). Matrices are symmetric with
both triangles stored, so their CSR arrays are also their CSC arrays.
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


@njit(inline="always")
def _etree_reach(i, k, flag, parent, pattern, top):
    """Row ``k``'s pattern in ``L`` from an entry in column ``i < k`` (up-looking LDL): the path
    from ``i`` up the elimination tree ``parent`` to the first node already flagged for ``k``,
    pushed onto ``pattern[top:]`` in topological order (``pattern[:length]`` is the scratch
    stack); returns the new ``top``."""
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
    return top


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
                top = _etree_reach(i, k, flag, parent, pattern, top)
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
def pcg_ldl(indptr, indices, data, b, x, lp, li, lx, dfac, perm, tol, maxiter):
    """:func:`conjugate_gradient` preconditioned by a 3x3-block ``L D L^T`` factorisation
    (:func:`block_ldl_numeric`, of a nearby matrix: the factor reuse of the time loop), without
    the stall test. Status 0 converged, 2 not within ``maxiter``, 3 broke down."""
    work = np.empty(3 * perm.shape[0])
    return conjugate_gradient(apply_block_ldl, (lp, li, lx, dfac, perm, work), indptr, indices,
                              data, b, x, tol, maxiter, maxiter)  # fmt: skip


@njit(cache=True)
def pcg_scalar_ldl(indptr, indices, data, b, x, lp, li, lx, d, perm, tol, maxiter):
    """:func:`pcg_ldl` with the scalar factorisation of :func:`ldl_numeric` (the engine's
    before the block one; kept for the comparisons of ``benchmarks/ldl_kernels.py``)."""
    work = np.empty(b.shape[0])
    return conjugate_gradient(apply_ldl, (lp, li, lx, d, perm, work), indptr, indices, data, b,
                              x, tol, maxiter, maxiter)  # fmt: skip


# --- the 3x3-block L D L^T (the engine's factorisation) --------------------------------------
#
# The unknowns are grouped in consecutive triples (a mobile disk's u_x, u_y, omega; the top
# wall's v_y padded with two dummy unknowns of identity diagonal, so that every block is 3x3).
# P A P^T = L D L^T with a block permutation P, L unit block-lower (its strictly lower 3x3
# blocks stored by block column) and D block-diagonal with dense symmetric 3x3 blocks, held as
# their own 3x3 L D L^T (whose pivots decide positive definiteness). The same up-looking
# algorithm as the scalar ldl_numeric, on the block graph: each update is a dense 3x3 product
# instead of a scalar one, with a ninth of the index traffic.


@njit(cache=True)
def block_pattern(n, indptr, indices):
    """The 3x3 block graph of a symmetric CSR matrix (both triangles) of size ``n``.

    Returns ``(bptr, bidx, bslot)``: block row ``I`` holds the blocks ``bidx[bptr[I]:bptr[I+1]]``
    (its diagonal block always among them) and ``bslot[p, 3 r + c]`` is the position in the
    CSR data of entry ``(3 I + r, 3 bidx[p] + c)`` (``-1``: structurally zero). There are
    ``ceil(n / 3)`` blocks; unknowns ``>= n`` are the padding (identity on the diagonal).
    """
    nb = (n + 2) // 3
    mark = np.full(nb, -1, dtype=np.int64)
    bptr = np.zeros(nb + 1, dtype=np.int64)
    for bi in range(nb):
        mark[bi] = bi
        cnt = 1
        for r in range(3 * bi, min(3 * bi + 3, n)):
            for p in range(indptr[r], indptr[r + 1]):
                bj = indices[p] // 3
                if mark[bj] != bi:
                    mark[bj] = bi
                    cnt += 1
        bptr[bi + 1] = bptr[bi] + cnt
    bidx = np.empty(bptr[nb], dtype=np.int64)
    bslot = np.full((bptr[nb], 9), -1, dtype=np.int64)
    where = np.empty(nb, dtype=np.int64)
    mark[:] = -1
    for bi in range(nb):
        fill = bptr[bi]
        mark[bi] = bi
        where[bi] = fill
        bidx[fill] = bi
        fill += 1
        for r in range(3 * bi, min(3 * bi + 3, n)):
            for p in range(indptr[r], indptr[r + 1]):
                c = indices[p]
                bj = c // 3
                if mark[bj] != bi:
                    mark[bj] = bi
                    where[bj] = fill
                    bidx[fill] = bj
                    fill += 1
                bslot[where[bj], 3 * (r - 3 * bi) + c - 3 * bj] = p
    return bptr, bidx, bslot


@njit(cache=True)
def block_ldl_numeric(n, bptr, bidx, bslot, data, perm, iperm, lp, parent, li, lx, dfac):
    """Numerical 3x3-block ``L D L^T`` of ``P A P^T`` (module comment above) into ``li, lx,
    dfac``: ``lx[p]`` the 3x3 block (row-major) of ``L`` in block row ``li[p]`` of block column
    ``j`` for ``lp[j] <= p < lp[j+1]``, ``dfac[k]`` the 3x3 ``L D L^T`` of ``D``'s ``k``-th
    block (:func:`_factor_d3`).

    ``(bptr, bidx, bslot)`` from :func:`block_pattern`, ``perm[k]`` the block eliminated
    ``k``-th, ``iperm`` its inverse, ``(lp, parent)`` from :func:`ldl_symbolic` on the block
    graph. Returns the number of blocks on success, else the first step ``k`` whose block of
    ``D`` is not positive definite (a scalar pivot ``<= 0``) or not finite.
    """
    nb = perm.shape[0]
    y = np.zeros((nb, 9))
    pattern = np.empty(nb, dtype=np.int64)
    flag = np.empty(nb, dtype=np.int64)
    lnz = np.zeros(nb, dtype=np.int64)
    for k in range(nb):
        top = nb
        flag[k] = k
        lnz[k] = 0
        kk = perm[k]
        for p in range(bptr[kk], bptr[kk + 1]):
            i = iperm[bidx[p]]
            if i <= k:
                # y[i] = A[block i, block k] = A[block k, block i]^T
                for r in range(3):
                    for c in range(3):
                        s = bslot[p, 3 * c + r]
                        if s >= 0:
                            y[i, 3 * r + c] += data[s]
                top = _etree_reach(i, k, flag, parent, pattern, top)
        for c in range(3):
            if 3 * kk + c >= n:  # padding
                y[k, 4 * c] = 1.0
        # lower triangle of D_k
        d00 = y[k, 0]
        d10 = y[k, 3]
        d11 = y[k, 4]
        d20 = y[k, 6]
        d21 = y[k, 7]
        d22 = y[k, 8]
        for c in range(9):
            y[k, c] = 0.0
        for t in range(top, nb):
            i = pattern[t]
            y0 = y[i, 0]
            y1 = y[i, 1]
            y2 = y[i, 2]
            y3 = y[i, 3]
            y4 = y[i, 4]
            y5 = y[i, 5]
            y6 = y[i, 6]
            y7 = y[i, 7]
            y8 = y[i, 8]
            for c in range(9):
                y[i, c] = 0.0
            p2 = lp[i] + lnz[i]
            for p in range(lp[i], p2):
                r = li[p]
                a0 = lx[p, 0]
                a1 = lx[p, 1]
                a2 = lx[p, 2]
                a3 = lx[p, 3]
                a4 = lx[p, 4]
                a5 = lx[p, 5]
                a6 = lx[p, 6]
                a7 = lx[p, 7]
                a8 = lx[p, 8]
                y[r, 0] -= a0 * y0 + a1 * y3 + a2 * y6
                y[r, 1] -= a0 * y1 + a1 * y4 + a2 * y7
                y[r, 2] -= a0 * y2 + a1 * y5 + a2 * y8
                y[r, 3] -= a3 * y0 + a4 * y3 + a5 * y6
                y[r, 4] -= a3 * y1 + a4 * y4 + a5 * y7
                y[r, 5] -= a3 * y2 + a4 * y5 + a5 * y8
                y[r, 6] -= a6 * y0 + a7 * y3 + a8 * y6
                y[r, 7] -= a6 * y1 + a7 * y4 + a8 * y7
                y[r, 8] -= a6 * y2 + a7 * y5 + a8 * y8
            # L[k, i] = Y^T D_i^{-1}: row c of it solves D_i u = column c of Y
            l0, l1, l2 = _solve_d3(dfac, i, y0, y3, y6)
            l3, l4, l5 = _solve_d3(dfac, i, y1, y4, y7)
            l6, l7, l8 = _solve_d3(dfac, i, y2, y5, y8)
            # D_k -= L[k, i] Y (its lower triangle)
            d00 -= l0 * y0 + l1 * y3 + l2 * y6
            d10 -= l3 * y0 + l4 * y3 + l5 * y6
            d11 -= l3 * y1 + l4 * y4 + l5 * y7
            d20 -= l6 * y0 + l7 * y3 + l8 * y6
            d21 -= l6 * y1 + l7 * y4 + l8 * y7
            d22 -= l6 * y2 + l7 * y5 + l8 * y8
            li[p2] = k
            lx[p2, 0] = l0
            lx[p2, 1] = l1
            lx[p2, 2] = l2
            lx[p2, 3] = l3
            lx[p2, 4] = l4
            lx[p2, 5] = l5
            lx[p2, 6] = l6
            lx[p2, 7] = l7
            lx[p2, 8] = l8
            lnz[i] += 1
        if not _factor_d3(d00, d10, d11, d20, d21, d22, dfac, k):
            return k
    return nb


@njit(inline="always")
def _factor_d3(d00, d10, d11, d20, d21, d22, dfac, k):
    """``dfac[k] = (l10, l20, l21, 1/p0, 1/p1, 1/p2)``: the ``L D L^T`` of the symmetric 3x3
    matrix of lower triangle ``d..`` (``L`` unit lower, pivots ``p``); False (``dfac[k]`` not
    all written) unless the three pivots are positive and finite."""
    p0 = d00
    if not (p0 > 0.0 and math.isfinite(p0)):
        return False
    l10 = d10 / p0
    l20 = d20 / p0
    p1 = d11 - l10 * d10
    if not (p1 > 0.0 and math.isfinite(p1)):
        return False
    t = d21 - l20 * d10
    l21 = t / p1
    p2 = d22 - l20 * d20 - l21 * t
    if not (p2 > 0.0 and math.isfinite(p2)):
        return False
    dfac[k, 0] = l10
    dfac[k, 1] = l20
    dfac[k, 2] = l21
    dfac[k, 3] = 1.0 / p0
    dfac[k, 4] = 1.0 / p1
    dfac[k, 5] = 1.0 / p2
    return True


@njit(inline="always")
def _solve_d3(dfac, k, v0, v1, v2):
    """``D_k^{-1} v`` from the 3x3 ``L D L^T`` ``dfac[k]`` of :func:`_factor_d3` (triangular
    solves, as the scalar factorisation would do, rather than an explicit inverse: the blocks
    of near-contact pairs are ill-conditioned)."""
    l10 = dfac[k, 0]
    l20 = dfac[k, 1]
    l21 = dfac[k, 2]
    w0 = v0
    w1 = v1 - l10 * w0
    w2 = (v2 - l20 * w0 - l21 * w1) * dfac[k, 5]
    w1 = w1 * dfac[k, 4] - l21 * w2
    w0 = w0 * dfac[k, 3] - l10 * w1 - l20 * w2
    return w0, w1, w2


@njit(cache=True)
def block_ldl_solve(n, lp, li, lx, dfac, perm, b, x, y):
    """``x = A^{-1} b`` from the block factorisation of :func:`block_ldl_numeric` (``y``: work
    array of size ``3 nb``, ``nb`` the number of blocks)."""
    nb = perm.shape[0]
    for k in range(nb):
        base = 3 * perm[k]
        for c in range(3):
            y[3 * k + c] = b[base + c] if base + c < n else 0.0
    for j in range(nb):
        y0 = y[3 * j]
        y1 = y[3 * j + 1]
        y2 = y[3 * j + 2]
        for p in range(lp[j], lp[j + 1]):
            r = 3 * li[p]
            y[r] -= lx[p, 0] * y0 + lx[p, 1] * y1 + lx[p, 2] * y2
            y[r + 1] -= lx[p, 3] * y0 + lx[p, 4] * y1 + lx[p, 5] * y2
            y[r + 2] -= lx[p, 6] * y0 + lx[p, 7] * y1 + lx[p, 8] * y2
    for j in range(nb - 1, -1, -1):
        z0, z1, z2 = _solve_d3(dfac, j, y[3 * j], y[3 * j + 1], y[3 * j + 2])
        for p in range(lp[j], lp[j + 1]):
            r = 3 * li[p]
            w0 = y[r]
            w1 = y[r + 1]
            w2 = y[r + 2]
            z0 -= lx[p, 0] * w0 + lx[p, 3] * w1 + lx[p, 6] * w2
            z1 -= lx[p, 1] * w0 + lx[p, 4] * w1 + lx[p, 7] * w2
            z2 -= lx[p, 2] * w0 + lx[p, 5] * w1 + lx[p, 8] * w2
        y[3 * j] = z0
        y[3 * j + 1] = z1
        y[3 * j + 2] = z2
    for k in range(nb):
        base = 3 * perm[k]
        for c in range(3):
            if base + c < n:
                x[base + c] = y[3 * k + c]


@njit(inline="always")
def apply_block_ldl(pre, r, z):
    """``z = A^{-1} r`` from the block factorisation ``pre = (lp, li, lx, dfac, perm, work)``
    (:func:`block_ldl_numeric`; ``work``: an array of size ``3 nb``)."""
    lp, li, lx, dfac, perm, work = pre
    block_ldl_solve(r.shape[0], lp, li, lx, dfac, perm, r, z, work)
