"""What a user would otherwise write: the steady-state (suspension balance) model of a granflow
continuum scene solved with a plain scipy ``solve_ivp`` method of lines and with py-pde.

Both peers use the same Lagrangian particle-content grid as granflow (``z = int phi dy``, so the
moving top wall is a fixed boundary), finite volumes for ``d_t (1/phi) = -d_z(R^-1 d_z P)``
with ``P = 1/J(phi)`` from the power-law rheology, ``d_z P = 0`` at the bottom and the Robin
condition ``P + (kappa/R) d_z P = 1/J_f`` at the top. Observables: ``P_p(0)/P_ext`` (second-
order extrapolation to the wall, ``(9 P_1 - P_2)/8``) at given strains and ``H`` at the end.

Used by ``continuum_tradeoff.py``; run this file alone for a quick self-check of the two peers
against each other.
"""

from __future__ import annotations

import math
import time

import numpy as np


def ss_problem(
    J_i=1.6e-3, J_f=0.1, H=33.0, K=0.67, beta=0.44, phi_c=0.80, R=6.0, kappa=3 * math.pi
):
    """Parameters of the steady-state model of the default ``dilation`` scene."""
    phi_i = phi_c - K * J_i**beta
    return dict(
        J_i=J_i,
        J_f=J_f,
        H=H,
        K=K,
        beta=beta,
        phi_c=phi_c,
        R=R,
        kappa=kappa,
        phi_i=phi_i,
        Z=phi_i * H,
    )


def _pressure(v, p):
    phi = 1.0 / v
    return (p["K"] / (p["phi_c"] - phi)) ** (1.0 / p["beta"])


def _observables(strains, v_rows, p, cells):
    dz = p["Z"] / cells
    out = {}
    for s, v in zip(strains, v_rows):
        P = _pressure(v, p)
        out[f"P0_over_Pext@{s:g}"] = float((9 * P[0] - P[1]) / 8 * p["J_f"])
        out[f"H@{s:g}"] = float(np.sum(v) * dz)
    return out


def solve_ivp_mol(p, cells=200, rtol=1e-6, atol=1e-9, strains=(0.01, 1.0, 10.0, 50.0)):
    """scipy ``solve_ivp(method="BDF")`` with a tridiagonal ``jac_sparsity``.

    Returns (observables, seconds).
    """
    from scipy.integrate import solve_ivp
    from scipy.sparse import diags_array as diags

    N = cells
    dz = p["Z"] / N
    R, kappa, Pext = p["R"], p["kappa"], 1.0 / p["J_f"]
    c = 2 * kappa / (R * dz)

    def rhs(t, v):
        P = _pressure(v, p)
        u = np.empty(N + 1)
        u[0] = 0.0
        u[1:N] = -(P[1:] - P[:-1]) / (R * dz)
        u[N] = -(2.0 / (R * dz)) * (Pext - P[-1]) / (1.0 + c)
        return (u[1:] - u[:-1]) / dz

    sparsity = diags([np.ones(N - 1), np.ones(N), np.ones(N - 1)], offsets=[-1, 0, 1], shape=(N, N))
    v0 = np.full(N, 1.0 / p["phi_i"])
    t0 = time.perf_counter()
    sol = solve_ivp(
        rhs,
        (0.0, max(strains)),
        v0,
        method="BDF",
        t_eval=list(strains),
        jac_sparsity=sparsity,
        rtol=rtol,
        atol=atol,
        first_step=1e-8,
    )
    dt = time.perf_counter() - t0
    if not sol.success:
        raise RuntimeError(f"solve_ivp failed: {sol.message}")
    return _observables(strains, sol.y.T, p, N), dt


_PYPDE_CACHE: dict = {}


def _pypde_equation(p, cells):
    """The py-pde equation and grid for a problem, built once (py-pde compiles its right-hand
    side with numba on first use; a user would build it once too)."""
    import pde

    key = (tuple(sorted(p.items())), cells)
    if key not in _PYPDE_CACHE:
        grid = pde.CartesianGrid([[0.0, p["Z"]]], [cells])
        R, kappa, Pext = p["R"], p["kappa"], 1.0 / p["J_f"]
        K, beta, phi_c = p["K"], p["beta"], p["phi_c"]

        def P_of_v(v):
            return (K / (phi_c - 1.0 / v)) ** (1.0 / beta)

        top = (
            {"type": "mixed", "value": R / kappa, "const": R / kappa * Pext}
            if kappa > 0
            else {"value": Pext}
        )
        eq = pde.PDE(
            {"v": "-laplace(P(v))/R"},
            user_funcs={"P": P_of_v},
            consts={"R": R},
            bc={"x-": {"derivative": 0}, "x+": top},
        )
        _PYPDE_CACHE[key] = (grid, eq)
    return _PYPDE_CACHE[key]


def solve_pypde(p, cells=200, rtol=1e-6, atol=1e-9, strains=(0.01, 1.0, 10.0, 50.0)):
    """py-pde: ``PDE({"v": "-laplace(P(v))/R"})`` on a 1-D Cartesian grid, boundary conditions
    on ``P``, ``ScipySolver(method="BDF")`` with a tridiagonal ``jac_sparsity``.

    Returns (observables, seconds). The equation is built once per problem and grid size
    (:func:`_pypde_equation`); call once to warm up (numba compilation) before timing.
    """
    import pde
    from scipy.sparse import diags_array as diags

    N = cells
    grid, eq = _pypde_equation(p, cells)
    v0 = pde.ScalarField(grid, 1.0 / p["phi_i"])
    storage = pde.MemoryStorage()
    sparsity = diags([np.ones(N - 1), np.ones(N), np.ones(N - 1)], offsets=[-1, 0, 1], shape=(N, N))
    solver = pde.ScipySolver(
        eq,
        backend="numba",
        method="BDF",
        rtol=rtol,
        atol=atol,
        jac_sparsity=sparsity,
        first_step=1e-8,
    )
    controller = pde.Controller(
        solver, t_range=max(strains), tracker=[storage.tracker(list(strains))]
    )
    t0 = time.perf_counter()
    controller.run(v0)
    dt = time.perf_counter() - t0
    rows = {}
    for t, field in storage.items():
        for s in strains:
            if abs(t - s) < 1e-9 * max(1.0, s):
                rows[s] = np.array(field.data)
    missing = [s for s in strains if s not in rows]
    if missing:
        raise RuntimeError(f"py-pde did not store strains {missing}")
    return _observables(strains, [rows[s] for s in strains], p, N), dt


if __name__ == "__main__":
    prob = ss_problem()
    solve_pypde(prob, cells=50)  # warm-up (numba compilation)
    a, ta = solve_ivp_mol(prob, rtol=1e-8, atol=1e-11)
    b, tb = solve_pypde(prob, rtol=1e-8, atol=1e-11)
    print(f"{'observable':>22} {'solve_ivp':>14} {'py-pde':>14}")
    for k in a:
        print(f"{k:>22} {a[k]:14.8g} {b[k]:14.8g}")
    print(f"{'seconds':>22} {ta:14.3f} {tb:14.3f}")
