"""Independent reference solutions for the continuum tests (scipy only, no granflow solver).

:func:`darcy_reynolds_bvp` solves the strain-0+ elliptic problem of the Darcy–Reynolds
closure in the Eulerian coordinate ``y`` with :func:`scipy.integrate.solve_bvp`:
``P'' = R (phi_SS(1/P) - phi_i) / gamma0`` on ``[0, H]`` (``phi = phi_i`` uniform at 0+),
``P'(0) = 0``, ``P(H) + kappa/(phi_i R) P'(H) = P_ext``, for the power law
``phi_SS(J) = phi_c - K J^beta`` and a constant ``R``. It works in ``x = y/H``,
``Q = ln(P/P_ext)`` and ``W = dQ/dx`` (so ``P > 0`` on every iterate and every unknown is of
order one), starts from the linearised (cosh) profile of a small step and continues in
``ln P_ext`` up to the requested step.
"""

from __future__ import annotations

import numpy as np
from scipy.integrate import solve_bvp


def darcy_reynolds_bvp(H, phi_i, P_start, P_ext, kappa, R, gamma0, phi_c, K, beta):
    """The strain-0+ pressure profile; returns a vectorised callable ``P(y)``.

    ``P_start`` is the bulk pressure before the step (``1/J_i``). solve_bvp can stall on the
    boundary layers of large steps; two formulations (scaled and unscaled) and two
    tolerances are tried in turn. Raises ``RuntimeError`` if none converges.
    """
    errors = []
    for tol in (1e-8, 1e-7):
        for solve in (_bvp_scaled, _bvp_unscaled):
            try:
                with np.errstate(over="ignore", invalid="ignore", divide="ignore"):
                    return solve(H, phi_i, P_start, P_ext, kappa, R, gamma0, phi_c, K, beta, tol)
            except RuntimeError as exc:
                errors.append(str(exc))
    raise RuntimeError("; ".join(errors))


def _stages(P_start, P_ext):
    return max(1, int(np.ceil(abs(np.log(P_ext / P_start)) / np.log(3.0))))


def _mesh(lam):
    d = np.geomspace(min(1e-4, 1e-3 / lam), 1.0, 300)
    x = np.unique(np.concatenate([np.linspace(0, 1, 300), 1 - d, [0.0, 1.0]]))
    return x[(x >= 0) & (x <= 1)]


def _bvp_scaled(H, phi_i, P_start, P_ext, kappa, R, gamma0, phi_c, K, beta, tol):
    """In ``x = y/H`` and ``Q = ln(P/P_ext_stage)``."""
    stages = _stages(P_start, P_ext)
    span = np.log(P_ext / P_start)
    c = H * H * R / gamma0

    def make(Pe):
        def rhs(x, s):
            Q, W = s
            P = Pe * np.exp(Q)
            return np.vstack([W, c * (phi_c - K * P**-beta - phi_i) / P - W * W])

        def jac(x, s):
            Q, W = s
            P = Pe * np.exp(Q)
            out = np.zeros((2, 2, x.size))
            out[0, 1] = 1.0
            out[1, 0] = c * (-(phi_c - phi_i) / P + K * (1 + beta) * P ** (-1 - beta))
            out[1, 1] = -2.0 * W
            return out

        def bc(s0, s1):
            return np.array([s0[1], s1[0] + np.log1p(kappa / (phi_i * R * H) * s1[1])])

        return rhs, jac, bc

    # linearised profile around the bulk state: P'' = (P - P_start)/ell^2
    ell = np.sqrt(gamma0 * P_start ** (1.0 - beta) / (R * K * beta))
    lam = H / ell
    x = _mesh(lam)
    ratio = (
        np.exp(lam * (x - 1))
        * (1 + np.exp(-2 * lam * x))
        / (1 + np.exp(-2 * lam) + kappa * lam / (phi_i * R * H) * (1 - np.exp(-2 * lam)))
    )
    Pe = P_start * np.exp(span / stages)
    Q = np.log(P_start / Pe) * (1 - ratio)
    s = np.vstack([Q, np.gradient(Q, x)])
    Pe_prev = P_start
    for k in range(1, stages + 1):
        Pe = P_start * np.exp(span * k / stages)
        s[0] += np.log(Pe_prev / Pe)
        rhs, jac, bc = make(Pe)
        sol = solve_bvp(rhs, bc, x, s, fun_jac=jac, tol=tol, max_nodes=30_000, bc_tol=1e-12)
        if not sol.success:
            raise RuntimeError(f"solve_bvp failed at stage {k}/{stages}: {sol.message}")
        x, s = sol.x, sol.y
        Pe_prev = Pe
    return lambda yy: P_ext * np.exp(sol.sol(np.asarray(yy) / H)[0])


def _bvp_unscaled(H, phi_i, P_start, P_ext, kappa, R, gamma0, phi_c, K, beta, tol):
    """In ``y`` and ``Q = ln P``, ``W = P'/P``."""
    stages = _stages(P_start, P_ext)
    span = np.log(P_ext / P_start)

    def rhs(y, s):
        Q, W = s
        e = np.exp(-Q)
        return np.vstack([W, R * (phi_c - K * e**beta - phi_i) * e / gamma0 - W * W])

    def jac(y, s):
        Q, W = s
        out = np.zeros((2, 2, y.size))
        out[0, 1] = 1.0
        out[1, 0] = (
            R / gamma0 * (-(phi_c - phi_i) * np.exp(-Q) + K * (1 + beta) * np.exp(-(1 + beta) * Q))
        )
        out[1, 1] = -2.0 * W
        return out

    def bc_of(Pe):
        def bc(s0, s1):
            return np.array([s0[1], s1[0] + np.log1p(kappa / (phi_i * R) * s1[1]) - np.log(Pe)])

        return bc

    ell = np.sqrt(gamma0 * P_start ** (1.0 - beta) / (R * K * beta))
    lam = 1.0 / ell
    y = H * _mesh(H / ell)
    ratio = (
        np.exp(lam * (y - H))
        * (1 + np.exp(-2 * lam * y))
        / (1 + np.exp(-2 * lam * H) + kappa * lam / (phi_i * R) * (1 - np.exp(-2 * lam * H)))
    )
    Pe = P_start * np.exp(span / stages)
    Q = np.log(P_start) + np.log(Pe / P_start) * ratio
    s = np.vstack([Q, np.gradient(Q, y)])
    for k in range(1, stages + 1):
        Pe = P_start * np.exp(span * k / stages)
        sol = solve_bvp(rhs, bc_of(Pe), y, s, fun_jac=jac, tol=tol, max_nodes=30_000, bc_tol=1e-12)
        if not sol.success:
            raise RuntimeError(f"solve_bvp (unscaled) failed at stage {k}/{stages}: {sol.message}")
        y, s = sol.x, sol.y
    return lambda yy: np.exp(sol.sol(yy)[0])
