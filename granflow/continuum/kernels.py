"""Numba kernels of the continuum engine: fluxes, Jacobian bands and banded solves.

Everything here is a pure function over contiguous float arrays (no Python objects), compiled
once with ``cache=True``. The object layer (:mod:`granflow.continuum.solver`) calls the closure
between :func:`flux_divergence` and :func:`assemble_step`, because a closure is a Python object.

Discretisation (engine units, Lagrangian particle-content coordinate ``z``; physics.md):
cell-centred finite volumes of width ``dz``, unknowns ``v_i = 1/phi_i`` and ``q_i = ln P_i``.
Face velocity ``u_{i+1/2} = -m_{i+1/2} (P_{i+1} - P_i)/dz`` with the mobility
``m = 1/R(phi)`` averaged arithmetically on interior faces, ``u_{-1/2} = 0`` (impermeable
bottom), and at the top face the discrete wall balance
``P_top + kappa m_{N-1} (P_top - P_{N-1})/(dz/2) = P_ext``, which gives
``u_{N-1/2} = -(P_ext - P_{N-1}) / (dz/(2 m_{N-1}) + kappa)``.
The volume rate is the flux divergence ``f_i = dv_i/dt = (u_{i+1/2} - u_{i-1/2})/dz``; its sum
telescopes, ``sum_i f_i dz = u_top``, so ``dH/dt = u_top`` holds to round-off.
"""

from __future__ import annotations

import numpy as np
from numba import njit


@njit(cache=True, error_model="numpy")
def flux_divergence(v, q, m, dm, dz, Pext, kappa, f, fvL, fvD, fvU, fqL, fqD, fqU):
    """Flux divergence ``f = dv/dt`` and its Jacobian bands; returns the top-wall velocity.

    Parameters
    ----------
    v, q : (N,) arrays
        ``1/phi`` and ``ln P`` per cell.
    m, dm : (N,) arrays
        Mobility ``1/R(phi)`` per cell and ``dm/dv``.
    dz : float
        Cell width in particle content (length ``a``).
    Pext, kappa : float
        Imposed pressure ``1/J_ext`` and top-wall resistance ``kappa`` (>= 0).
    f, fvL, fvD, fvU, fqL, fqD, fqU : (N,) arrays, written
        ``f_i`` and ``df_i/dv_{i-1}, df_i/dv_i, df_i/dv_{i+1}`` (and the same in ``q``).

    Returns
    -------
    float
        ``u_top``, the velocity of the top wall (``dH/dt``).
    """
    P = np.exp(q)
    return flux_divergence_p(v, P, m, dm, dz, Pext, kappa, f, fvL, fvD, fvU, fqL, fqD, fqU)


@njit(cache=True, error_model="numpy")
def flux_divergence_p(v, P, m, dm, dz, Pext, kappa, f, fvL, fvD, fvU, fqL, fqD, fqU):
    """:func:`flux_divergence` with ``P = exp(q)`` given (the derivatives are still in q)."""
    n = v.size
    inv = 1.0 / dz
    for i in range(n):
        f[i] = 0.0
        fvL[i] = 0.0
        fvD[i] = 0.0
        fvU[i] = 0.0
        fqL[i] = 0.0
        fqD[i] = 0.0
        fqU[i] = 0.0
    Plo = P[0]
    for k in range(1, n):
        Phi = P[k]
        mf = 0.5 * (m[k - 1] + m[k])
        dP = Phi - Plo
        u = -mf * dP * inv
        a_hi = -mf * inv * inv * Phi  # d(u/dz)/dq_k
        a_lo = mf * inv * inv * Plo  # d(u/dz)/dq_{k-1}
        b_hi = -0.5 * dm[k] * dP * inv * inv  # d(u/dz)/dv_k
        b_lo = -0.5 * dm[k - 1] * dP * inv * inv  # d(u/dz)/dv_{k-1}
        # upper face of cell k-1 (+), lower face of cell k (-)
        f[k - 1] += u * inv
        f[k] -= u * inv
        fqU[k - 1] += a_hi
        fqD[k - 1] += a_lo
        fqD[k] -= a_hi
        fqL[k] -= a_lo
        fvU[k - 1] += b_hi
        fvD[k - 1] += b_lo
        fvD[k] -= b_hi
        fvL[k] -= b_lo
        Plo = Phi
    top = n - 1
    Ptop = Plo
    D = 0.5 * dz / m[top] + kappa
    ut = -(Pext - Ptop) / D
    f[top] += ut * inv
    fqD[top] += Ptop / D * inv
    fvD[top] += -(Pext - Ptop) * 0.5 * dz / (m[top] * m[top] * D * D) * dm[top] * inv
    return ut


@njit(cache=True, error_model="numpy")
def assemble_step(v, q, psi, c, f, fvL, fvD, fvU, fqL, fqD, fqU, F, Fphi, Fdot, FP, A, B, C, r):
    """Residual and 2x2 block-tridiagonal Jacobian of one implicit step.

    Equations per cell: ``R1 = v - psi - c f(v, q)`` (the BDF formula; ``c`` multiplies ``f``) and
    ``R2 = F(phi, phidot, P)`` with ``phidot = -phi^2 f`` (the closure with the material rate
    of the discrete flux divergence substituted: the semi-explicit index-1 DAE).
    ``A[i]``, ``B[i]``, ``C[i]`` couple cell ``i`` to ``i-1``, ``i``, ``i+1``; rows are
    ``(R1, R2)``, columns ``(v, q)``. ``r`` gets the residual. Returns the max-norm of ``R2``.
    """
    return assemble_step_p(
        v, np.exp(q), psi, c, f, fvL, fvD, fvU, fqL, fqD, fqU, F, Fphi, Fdot, FP, A, B, C, r
    )


@njit(cache=True, error_model="numpy")
def assemble_step_p(v, Pc, psi, c, f, fvL, fvD, fvU, fqL, fqD, fqU, F, Fphi, Fdot, FP, A, B, C, r):
    """:func:`assemble_step` with ``P = exp(q)`` given."""
    n = v.size
    g = 0.0
    for i in range(n):
        phi = 1.0 / v[i]
        phi2 = phi * phi
        P = Pc[i]
        r[i, 0] = v[i] - psi[i] - c * f[i]
        r[i, 1] = F[i]
        if abs(F[i]) > g:
            g = abs(F[i])
        B[i, 0, 0] = 1.0 - c * fvD[i]
        B[i, 0, 1] = -c * fqD[i]
        B[i, 1, 0] = -Fphi[i] * phi2 + Fdot[i] * (2.0 * phi2 * phi * f[i] - phi2 * fvD[i])
        B[i, 1, 1] = -Fdot[i] * phi2 * fqD[i] + FP[i] * P
        A[i, 0, 0] = -c * fvL[i]
        A[i, 0, 1] = -c * fqL[i]
        A[i, 1, 0] = -Fdot[i] * phi2 * fvL[i]
        A[i, 1, 1] = -Fdot[i] * phi2 * fqL[i]
        C[i, 0, 0] = -c * fvU[i]
        C[i, 0, 1] = -c * fqU[i]
        C[i, 1, 0] = -Fdot[i] * phi2 * fvU[i]
        C[i, 1, 1] = -Fdot[i] * phi2 * fqU[i]
    return g


@njit(cache=True, error_model="numpy")
def block_thomas(A, B, C, r, x):
    """Solve the 2x2 block-tridiagonal system ``J x = r`` (block Thomas algorithm).

    ``A[0]`` and ``C[-1]`` are ignored. Returns False if a pivot block is singular or the
    result is not finite (the caller then falls back to a pivoting banded solve).
    """
    n = B.shape[0]
    return block_thomas_work(A, B, C, r, x, np.empty((n, 2, 2)), np.empty((n, 2)))


@njit(cache=True, error_model="numpy")
def block_thomas_work(A, B, C, r, x, Cp, dp):
    """:func:`block_thomas` with its work arrays ``Cp (N, 2, 2)``, ``dp (N, 2)`` given."""
    n = B.shape[0]
    p00 = 0.0
    p01 = 0.0
    p10 = 0.0
    p11 = 0.0
    d0 = 0.0
    d1 = 0.0
    for i in range(n):
        b00 = B[i, 0, 0]
        b01 = B[i, 0, 1]
        b10 = B[i, 1, 0]
        b11 = B[i, 1, 1]
        r0 = r[i, 0]
        r1 = r[i, 1]
        if i > 0:
            a00 = A[i, 0, 0]
            a01 = A[i, 0, 1]
            a10 = A[i, 1, 0]
            a11 = A[i, 1, 1]
            b00 -= a00 * p00 + a01 * p10
            b01 -= a00 * p01 + a01 * p11
            b10 -= a10 * p00 + a11 * p10
            b11 -= a10 * p01 + a11 * p11
            r0 -= a00 * d0 + a01 * d1
            r1 -= a10 * d0 + a11 * d1
        det = b00 * b11 - b01 * b10
        scale = abs(b00 * b11) + abs(b01 * b10)
        if not (abs(det) > 1e-300 and abs(det) > 1e-14 * scale):
            return False
        idet = 1.0 / det
        i00 = b11 * idet
        i01 = -b01 * idet
        i10 = -b10 * idet
        i11 = b00 * idet
        c00 = C[i, 0, 0]
        c01 = C[i, 0, 1]
        c10 = C[i, 1, 0]
        c11 = C[i, 1, 1]
        p00 = i00 * c00 + i01 * c10
        p01 = i00 * c01 + i01 * c11
        p10 = i10 * c00 + i11 * c10
        p11 = i10 * c01 + i11 * c11
        d0 = i00 * r0 + i01 * r1
        d1 = i10 * r0 + i11 * r1
        Cp[i, 0, 0] = p00
        Cp[i, 0, 1] = p01
        Cp[i, 1, 0] = p10
        Cp[i, 1, 1] = p11
        dp[i, 0] = d0
        dp[i, 1] = d1
    x[n - 1, 0] = dp[n - 1, 0]
    x[n - 1, 1] = dp[n - 1, 1]
    for i in range(n - 2, -1, -1):
        x0 = x[i + 1, 0]
        x1 = x[i + 1, 1]
        x[i, 0] = dp[i, 0] - (Cp[i, 0, 0] * x0 + Cp[i, 0, 1] * x1)
        x[i, 1] = dp[i, 1] - (Cp[i, 1, 0] * x0 + Cp[i, 1, 1] * x1)
    for i in range(n):
        if not (np.isfinite(x[i, 0]) and np.isfinite(x[i, 1])):
            return False
    return True


@njit(cache=True, error_model="numpy")
def blocks_to_banded(A, B, C):
    """The interleaved ``(v_0, q_0, v_1, q_1, ...)`` system in LAPACK banded storage
    ``(l, u) = (3, 3)``, the form :func:`scipy.linalg.solve_banded` takes."""
    n = B.shape[0]
    m = 2 * n
    ab = np.zeros((7, m))
    for i in range(n):
        for a in range(2):
            row = 2 * i + a
            for b in range(2):
                col = 2 * i + b
                ab[3 + row - col, col] = B[i, a, b]
                if i > 0:
                    col = 2 * (i - 1) + b
                    ab[3 + row - col, col] = A[i, a, b]
                if i < n - 1:
                    col = 2 * (i + 1) + b
                    ab[3 + row - col, col] = C[i, a, b]
    return ab


@njit(cache=True, error_model="numpy")
def thomas(a, b, c, r, x):
    """Scalar tridiagonal solve ``a_i x_{i-1} + b_i x_i + c_i x_{i+1} = r_i``; False if a
    pivot vanishes or the result is not finite."""
    n = b.size
    cp = np.empty(n)
    dp = np.empty(n)
    for i in range(n):
        bb = b[i]
        rr = r[i]
        if i > 0:
            bb -= a[i] * cp[i - 1]
            rr -= a[i] * dp[i - 1]
        if not abs(bb) > 1e-300:
            return False
        cp[i] = c[i] / bb
        dp[i] = rr / bb
    x[n - 1] = dp[n - 1]
    for i in range(n - 2, -1, -1):
        x[i] = dp[i] - cp[i] * x[i + 1]
    for i in range(n):
        if not np.isfinite(x[i]):
            return False
    return True


@njit(cache=True, error_model="numpy")
def constraint_bands(v, Fdot, FP, P, fqL, fqD, fqU, a, b, c):
    """Bands of ``dR2/dq`` at fixed ``v`` (the elliptic problem for ``ln P``)."""
    n = v.size
    for i in range(n):
        phi2 = 1.0 / (v[i] * v[i])
        a[i] = -Fdot[i] * phi2 * fqL[i]
        b[i] = -Fdot[i] * phi2 * fqD[i] + FP[i] * P[i]
        c[i] = -Fdot[i] * phi2 * fqU[i]


@njit(cache=True, error_model="numpy")
def weighted_rms(dv, dq, v, rtol, atol):
    """RMS of ``dv / (atol + rtol |v|)`` and ``dq / (atol + rtol)`` over all cells
    (``q = ln P``: an absolute error in ``q`` is a relative error in ``P``)."""
    n = v.size
    s = 0.0
    wq = atol + rtol
    for i in range(n):
        e = dv[i] / (atol + rtol * abs(v[i]))
        s += e * e
        e = dq[i] / wq
        s += e * e
    return np.sqrt(s / (2 * n))


@njit(cache=True, error_model="numpy")
def reduced_thomas(A, B, C, r, x, cp, dp):
    """Solve the step system when ``v`` couples only within a cell (constant drag).

    With ``A[:, :, 0] = C[:, :, 0] = 0`` (no ``dv`` of a neighbour in any row: ``f`` does not
    depend on ``v`` when ``R`` is constant), the first row of each cell gives ``dv_i`` from the
    ``dq``; substituted into the second it leaves a scalar tridiagonal system for ``dq``,
    solved by the Thomas algorithm (one division per cell, instead of a 2x2 block inverse).
    ``cp, dp`` are (N,) work arrays. Returns False if a pivot vanishes or the result is not
    finite.
    """
    n = B.shape[0]
    for i in range(n):
        b00 = B[i, 0, 0]
        if not abs(b00) > 1e-300:
            return False
        g = B[i, 1, 0] / b00
        lo = A[i, 1, 1] - g * A[i, 0, 1]
        di = B[i, 1, 1] - g * B[i, 0, 1]
        up = C[i, 1, 1] - g * C[i, 0, 1]
        rr = r[i, 1] - g * r[i, 0]
        if i > 0:
            di -= lo * cp[i - 1]
            rr -= lo * dp[i - 1]
        if not abs(di) > 1e-300:
            return False
        inv = 1.0 / di
        cp[i] = up * inv
        dp[i] = rr * inv
    x[n - 1, 1] = dp[n - 1]
    for i in range(n - 2, -1, -1):
        x[i, 1] = dp[i] - cp[i] * x[i + 1, 1]
    for i in range(n):
        s = r[i, 0] - B[i, 0, 1] * x[i, 1]
        if i > 0:
            s -= A[i, 0, 1] * x[i - 1, 1]
        if i < n - 1:
            s -= C[i, 0, 1] * x[i + 1, 1]
        x[i, 0] = s / B[i, 0, 0]
        if not (np.isfinite(x[i, 0]) and np.isfinite(x[i, 1])):
            return False
    return True


@njit(cache=True, error_model="numpy")
def inverse_weights(v, rtol, atol, iw):
    """``iw_i = 1 / (atol + rtol |v_i|)``: the error weights of ``v`` for one step (taken at
    the last accepted state, as BDF codes do); ``q = ln P`` has the constant weight
    ``1 / (atol + rtol)``."""
    for i in range(v.size):
        iw[i] = 1.0 / (atol + rtol * abs(v[i]))


@njit(cache=True, error_model="numpy")
def rms_weighted(dv, dq, iw, iwq):
    """RMS over all cells of ``dv iw`` and ``dq iwq`` (see :func:`inverse_weights`)."""
    n = dv.size
    s = 0.0
    for i in range(n):
        e = dv[i] * iw[i]
        s += e * e
        e = dq[i] * iwq
        s += e * e
    return np.sqrt(s / (2 * n))
