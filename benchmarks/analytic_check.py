"""Closed forms of granflow.continuum.analytic against scipy's solve_bvp, side by side.

For random steps (J_i in [1e-4, 1e-1], J_f/J_i in [1e-3, 1e3], H/ell in [1e-2, 30], kappa in
{0, 3 pi, log-uniform up to 1e3}, beta = 1/2) it solves the strain-0+ elliptic problem with
solve_bvp (tol 1e-10) and compares P(0) with ``flowing_bottom_pressure_beta_half``; the same
for the jammed start (``jammed_bottom_pressure``, H in [1, 1e3]). Then it tabulates where the
linear theory's DeltaP stops being an oracle (error vs step size at H/ell = 0.3, 1, 3).

Prints tables and writes ``benchmarks/results/analytic_check.json``.
Run: ``/work/venv/bin/python benchmarks/analytic_check.py [n_cases]``.
"""

from __future__ import annotations

import json
import math
import sys
import time
from pathlib import Path

import numpy as np
from scipy.integrate import solve_bvp

from granflow.continuum import analytic as an

PHI_C, K, R = 0.80, 0.67, 6.0


def bvp_bottom_pressure(H, J_i, J_f, phi_i, gamma0, beta, kappa):
    k_top = kappa / (phi_i * R)

    def rhs(y, Y):
        P = np.exp(Y[0])
        return np.vstack([Y[1] / P, -R * (phi_i - PHI_C + K * P**-beta) / gamma0])

    def bc(Ya, Yb):
        return np.array([Ya[1] * J_f, (np.exp(Yb[0]) + k_top * Yb[1]) * J_f - 1.0])

    y = np.linspace(0.0, H, 200)
    P_guess = 1.0 / J_i if J_i > 0 else 1.0 / J_f
    Y0 = np.vstack([np.full_like(y, math.log(P_guess)), np.zeros_like(y)])
    sol = solve_bvp(rhs, bc, y, Y0, tol=1e-10, bc_tol=1e-12, max_nodes=200_000)
    return float(np.exp(sol.sol(0.0)[0])) if sol.success else math.nan


def timed(f, *args, **kw):
    t = time.perf_counter()
    out = f(*args, **kw)
    return out, time.perf_counter() - t


def flowing_sweep(n, rng):
    rows = []
    for _ in range(n):
        J_i = 10 ** rng.uniform(-4, -1)
        J_f = J_i * 10 ** rng.uniform(-3, 3)
        x = 10 ** rng.uniform(-2, math.log10(30))
        kappa = float(rng.choice([0.0, 3 * math.pi, 10 ** rng.uniform(-1, 3)]))
        gamma0 = 0.48 if J_f > J_i else 0.28
        phi_i = PHI_C - K * math.sqrt(J_i)
        H = x * an.nonlocal_length(J_i, gamma0, K, 0.5, R)
        with np.errstate(all="ignore"):
            ref, t_bvp = timed(bvp_bottom_pressure, H, J_i, J_f, phi_i, gamma0, 0.5, kappa)
        P0, t_cf = timed(
            an.flowing_bottom_pressure_beta_half, H, J_i, J_f, gamma0, K, R, kappa, phi_i
        )
        rows.append(
            {"J_i": J_i, "J_f": J_f, "H_over_ell": x, "kappa": kappa, "P0": P0, "P0_bvp": ref,
             "rel_err": abs(P0 / ref - 1) if math.isfinite(ref) else None,
             "t_closed_form": t_cf, "t_bvp": t_bvp}
        )  # fmt: skip
    return rows


def jammed_sweep(n, rng):
    rows = []
    gamma0 = 0.48
    A = R * K / gamma0
    for _ in range(n):
        H = 10 ** rng.uniform(0, 3)
        J_f = 10 ** rng.uniform(-4, -1)
        kappa = float(rng.choice([0.0, 3 * math.pi, 10 ** rng.uniform(-1, 3)]))
        with np.errstate(all="ignore"):
            ref, t_bvp = timed(bvp_bottom_pressure, H, 0.0, J_f, PHI_C, gamma0, 0.5, kappa)
        P0, t_cf = timed(an.jammed_bottom_pressure, H, J_f, A, kappa=kappa, phi_c=PHI_C, R=R)
        rows.append(
            {"H": H, "J_f": J_f, "kappa": kappa, "P0": P0, "P0_bvp": ref,
             "rel_err": abs(P0 / ref - 1) if math.isfinite(ref) else None,
             "t_closed_form": t_cf, "t_bvp": t_bvp}
        )  # fmt: skip
    return rows


def linear_validity():
    """|DeltaP_linear - DeltaP_exact| (exact: the beta = 1/2 closed form) vs step size."""
    J_i, gamma0, kappa = 1e-2, 0.48, 3 * math.pi
    phi_i = PHI_C - K * math.sqrt(J_i)
    ell = an.nonlocal_length(J_i, gamma0, K, 0.5, R)
    out = []
    for q in (1.001, 1.01, 1.1, 2.0, 10.0, 100.0, 1 / 1.01, 1 / 2.0, 1 / 100.0):
        J_f = q * J_i
        row = {"J_f_over_J_i": q}
        for x in (0.3, 1.0, 3.0):
            P0 = an.flowing_bottom_pressure_beta_half(x * ell, J_i, J_f, gamma0, K, R, kappa, phi_i)
            exact = an.rescaled_bottom_pressure(P0 * J_f, J_i, J_f)
            lin = an.linear_rescaled_bottom_pressure(x, kappa / (phi_i * R * ell))
            row[f"H/ell={x}"] = {"exact": exact, "linear": lin, "abs_err": abs(exact - lin)}
        out.append(row)
    return out


def summary(rows, name):
    errs = [r["rel_err"] for r in rows if r["rel_err"] is not None]
    t_cf = np.array([r["t_closed_form"] for r in rows])
    t_bvp = np.array([r["t_bvp"] for r in rows])
    return {
        "case": name,
        "n": len(rows),
        "bvp_failures": len(rows) - len(errs),
        "max_rel_err": max(errs),
        "median_rel_err": float(np.median(errs)),
        "median_t_closed_form_s": float(np.median(t_cf)),
        "median_t_bvp_s": float(np.median(t_bvp)),
        "median_speedup": float(np.median(t_bvp / t_cf)),
    }


def main():
    n = int(sys.argv[1]) if len(sys.argv) > 1 else 100
    rng = np.random.default_rng(20261213)
    flowing = flowing_sweep(n, rng)
    jammed = jammed_sweep(n, rng)
    table = [summary(flowing, "flowing beta=1/2"), summary(jammed, "jammed beta=1/2")]
    print(f"{'case':18s} {'n':>4s} {'bvp fail':>8s} {'max rel err':>12s} {'median':>10s}"
          f" {'t closed (ms)':>14s} {'t bvp (ms)':>11s} {'speedup':>8s}")  # fmt: skip
    for s in table:
        print(f"{s['case']:18s} {s['n']:4d} {s['bvp_failures']:8d} {s['max_rel_err']:12.2e}"
              f" {s['median_rel_err']:10.2e} {1e3 * s['median_t_closed_form_s']:14.3f}"
              f" {1e3 * s['median_t_bvp_s']:11.2f} {s['median_speedup']:8.0f}")  # fmt: skip
    lin = linear_validity()
    print("\nlinear DeltaP = 1 - 1/Dn vs the exact beta = 1/2 DeltaP (J_i = 1e-2, kappa = 3 pi)")
    print(f"{'J_f/J_i':>9s}" + "".join(f" {k:>24s}" for k in lin[0] if k != "J_f_over_J_i"))
    for row in lin:
        cells = [v for k, v in row.items() if k != "J_f_over_J_i"]
        print(f"{row['J_f_over_J_i']:9.4g}" + "".join(
            f"   {c['exact']:.4f} vs {c['linear']:.4f} ({c['abs_err']:.0e})" for c in cells
        ))  # fmt: skip
    out = Path(__file__).parent / "results" / "analytic_check.json"
    out.parent.mkdir(exist_ok=True)
    out.write_text(
        json.dumps(
            {"summary": table, "linear_validity": lin, "flowing": flowing, "jammed": jammed},
            indent=1,
        )
    )
    print(f"\nwrote {out}")


if __name__ == "__main__":
    main()
