"""Speed against accuracy for the continuum engine, and granflow against what a user would
otherwise write.

Part 1 (trade-off): for both closures on the default ``dilation`` scene, the error in
``P_p(0)/P_ext`` at strains 0.01, 1, 10 and in ``H`` at strain 50 against a converged
reference (6400 cells, rtol 1e-9), versus solver time, for 25 to 3200 cells and tolerances
1e-3 to 1e-7.

Part 2 (peers, side by side in one run): the steady-state model of the default scene at 200
cells with granflow, a plain scipy ``solve_ivp`` (BDF, sparse Jacobian) method of lines and
py-pde (``benchmarks/continuum_peers.py``), each over a range of tolerances. All three use the
same finite volumes, so the reference is the 200-cell solution at a very tight tolerance and
the error measures time integration alone; times are compared at equal error.

Times are the best of several repetitions, after numba compilation (warm-up runs first).

    python benchmarks/continuum_tradeoff.py [--quick]
"""

from __future__ import annotations

import argparse
import json
import math
import platform
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).parent))
import itertools

import continuum_peers

import granflow

RESULTS = Path(__file__).parent / "results"
STRAINS = (0.01, 1.0, 10.0, 50.0)


def observables(run) -> dict[str, float]:
    out = {f"P0_over_Pext@{s:g}": run.at_strain("Pp_bottom_over_Pext", s) for s in STRAINS[:3]}
    out["H@50"] = run.at_strain("H_over_a", 50.0)
    return out


#: overrides asking granflow for what the peers are asked for: the four benchmark strains
#: (the default scene also records 145 series points, each landed on exactly)
PEER_OUTPUTS = ["protocol.records_per_decade=1", "protocol.record_profiles_at=[0.01, 1, 10, 50]"]


def granflow_run(closure, cells, rtol, atol=None, reps=1, extra=()):
    ov = [
        f"closure.law={closure}",
        f"engine.cells={cells}",
        f"engine.rtol={rtol}",
        f"engine.atol={atol if atol is not None else rtol * 1e-2}",
        *extra,
    ]
    scene = granflow.load_scene("dilation", ov)
    best, run = math.inf, None
    for _ in range(reps):
        run = granflow.run(scene, progress=False)
        best = min(best, float(run.attrs["solver_seconds"]))
    return observables(run), best


KEYS = ("P0_over_Pext@0.01", "P0_over_Pext@1", "P0_over_Pext@10", "H@50")


def max_rel_error(obs, ref):
    """Largest relative error over the benchmark's observables (:data:`KEYS`)."""
    return max(abs(obs[k] / ref[k] - 1.0) for k in KEYS)


def time_at_error(points, target):
    """Log-log interpolation of solver time at a given error from (error, time) points."""
    pts = sorted((e, t) for e, t in points if e > 0 and math.isfinite(e))
    for (e1, t1), (e2, t2) in itertools.pairwise(pts):
        if e1 <= target <= e2:
            w = (math.log(target) - math.log(e1)) / (math.log(e2) - math.log(e1))
            return math.exp((1 - w) * math.log(t1) + w * math.log(t2))
    return math.nan


def part1(quick):
    cells_list = (25, 50, 100, 200, 400) if quick else (25, 50, 100, 200, 400, 800, 1600, 3200)
    rtols = (1e-3, 1e-5, 1e-7) if quick else (1e-3, 1e-4, 1e-5, 1e-6, 1e-7)
    ref_cells = 1600 if quick else 6400
    out = {}
    for closure in ("darcy-reynolds", "steady-state"):
        granflow_run(closure, 50, 1e-4)  # warm-up (numba cache load / compile)
        ref, ref_t = granflow_run(closure, ref_cells, 1e-9, 1e-12)
        rows = []
        print(
            f"\n== {closure}: error against the reference ({ref_cells} cells, rtol 1e-9, "
            f"{ref_t:.2f} s)"
        )
        print(f"{'cells':>6} {'rtol':>7} {'seconds':>9} " + " ".join(f"{k:>17}" for k in ref))
        for cells in cells_list:
            for rtol in rtols:
                reps = 3 if cells <= 400 else 1
                obs, t = granflow_run(closure, cells, rtol, reps=reps)
                errs = {k: abs(obs[k] / ref[k] - 1.0) for k in ref}
                rows.append(
                    {"cells": cells, "rtol": rtol, "seconds": t, "errors": errs, "values": obs}
                )
                print(
                    f"{cells:6d} {rtol:7.0e} {t:9.4f} " + " ".join(f"{errs[k]:17.2e}" for k in ref)
                )
        # observed order in space: time errors made negligible (rtol 1e-10)
        tight = {}
        for cells in cells_list[:-1] if not quick else cells_list:
            obs, _ = granflow_run(closure, cells, 1e-10, 1e-13)
            tight[cells] = {k: abs(obs[k] / ref[k] - 1.0) for k in ref}
        orders = {}
        cs = sorted(tight)
        for k in ref:
            e = [tight[c][k] for c in cs]
            orders[k] = [
                math.log(e[i] / e[i + 1]) / math.log(cs[i + 1] / cs[i])
                if e[i] > 0 and e[i + 1] > 0
                else math.nan
                for i in range(len(cs) - 1)
            ]
        print("observed order in space (successive doublings of the cells, rtol 1e-10):")
        for k, o in orders.items():
            print(f"  {k:>17}: " + " ".join(f"{x:5.2f}" for x in o))
        default = next(r for r in rows if r["cells"] == 200 and r["rtol"] == 1e-5)
        print(
            f"default options (200 cells, rtol 1e-5): {default['seconds']:.4f} s, "
            f"max error {max(default['errors'].values()):.2e}"
        )
        out[closure] = {
            "reference": {"cells": ref_cells, "values": ref, "seconds": ref_t},
            "rows": rows,
            "space_orders": orders,
            "default_seconds": default["seconds"],
        }
    return out


def part2(quick):
    prob = continuum_peers.ss_problem()
    cells = 200
    # the same 200 cells at a very tight tolerance: the time-integration reference
    ref, _ = continuum_peers.solve_ivp_mol(prob, cells, rtol=1e-11, atol=1e-14)
    g_ref, _ = granflow_run("steady-state", cells, 1e-10, 1e-13)
    ref_gap = max_rel_error(g_ref, ref)
    print(f"\n== peers: steady-state model, {cells} cells (same finite volumes)")
    print(
        f"granflow (rtol 1e-10) vs solve_ivp (rtol 1e-11) at equal grids: {ref_gap:.1e} "
        "(agreement of two independent integrators)"
    )
    rtols = (1e-3, 1e-5, 1e-7) if quick else (1e-2, 1e-3, 1e-4, 1e-5, 1e-6, 1e-7, 1e-8)
    continuum_peers.solve_pypde(prob, cells)  # warm-up: py-pde compiles for this grid
    reps = 3
    methods = {
        "granflow": lambda r: granflow_run("steady-state", cells, r, reps=reps),
        "granflow-4out": lambda r: granflow_run(
            "steady-state", cells, r, reps=reps, extra=PEER_OUTPUTS
        ),
        # the fixed-ramp order 3 of the earlier versions, for a side-by-side ratio
        "granflow-o3": lambda r: granflow_run(
            "steady-state", cells, r, reps=reps, extra=["engine.max_order=3"]
        ),
        "solve_ivp": lambda r: _best(continuum_peers.solve_ivp_mol, prob, cells, r, reps),
        "py-pde": lambda r: _best(continuum_peers.solve_pypde, prob, cells, r, reps),
    }
    table = {}
    print(f"{'method':>10} {'rtol':>7} {'seconds':>9} {'max rel error':>14}")
    for name, fn in methods.items():
        pts = []
        for r in rtols:
            obs, t = fn(r)
            e = max_rel_error(obs, ref)
            pts.append({"rtol": r, "seconds": t, "error": e})
            print(f"{name:>10} {r:7.0e} {t:9.4f} {e:14.2e}")
        table[name] = pts
    print(
        "granflow: the default records (145 series points and 6 profiles, each landed on "
        "exactly); granflow-4out: only the 4 strains the peers are asked for (their t_eval)"
    )
    print(
        f"\n{'error':>8} "
        + " ".join(f"{m:>13}" for m in methods)
        + f" {'ivp/granflow':>13} {'pde/granflow':>13} {'ivp/4out':>9} {'pde/4out':>9}"
        + f" {'ivp/o3':>7} {'pde/o3':>7}"
    )
    equal = []
    for target in (1e-3, 1e-4, 1e-5, 1e-6):
        ts = {
            m: time_at_error([(p["error"], p["seconds"]) for p in table[m]], target)
            for m in methods
        }
        row = {
            "error": target,
            **{m: ts[m] for m in methods},
            "solve_ivp_over_granflow": ts["solve_ivp"] / ts["granflow"],
            "pypde_over_granflow": ts["py-pde"] / ts["granflow"],
            "solve_ivp_over_granflow_4out": ts["solve_ivp"] / ts["granflow-4out"],
            "pypde_over_granflow_4out": ts["py-pde"] / ts["granflow-4out"],
            "solve_ivp_over_granflow_order3": ts["solve_ivp"] / ts["granflow-o3"],
            "pypde_over_granflow_order3": ts["py-pde"] / ts["granflow-o3"],
        }
        equal.append(row)
        print(
            f"{target:8.0e} "
            + " ".join(f"{ts[m]:13.4f}" for m in methods)
            + f" {row['solve_ivp_over_granflow']:13.1f} {row['pypde_over_granflow']:13.1f}"
            + f" {row['solve_ivp_over_granflow_4out']:9.1f} {row['pypde_over_granflow_4out']:9.1f}"
            + f" {row['solve_ivp_over_granflow_order3']:7.1f}"
            + f" {row['pypde_over_granflow_order3']:7.1f}"
        )
    return {
        "cells": cells,
        "reference": ref,
        "granflow_vs_solve_ivp_reference_gap": ref_gap,
        "runs": table,
        "equal_accuracy": equal,
    }


def _best(fn, prob, cells, rtol, reps):
    best, obs = math.inf, None
    for _ in range(reps):
        obs, t = fn(prob, cells, rtol=rtol, atol=rtol * 1e-2)
        best = min(best, t)
    return obs, best


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="fewer points (a smoke run)")
    args = ap.parse_args()
    t0 = time.perf_counter()
    results = {
        "machine": {
            "python": platform.python_version(),
            "processor": platform.processor(),
            "numpy": np.__version__,
        },
        "granflow_version": granflow.__version__,
        "tradeoff": part1(args.quick),
        "peers": part2(args.quick),
    }
    results["wall_seconds"] = time.perf_counter() - t0
    RESULTS.mkdir(exist_ok=True)
    name = "continuum_tradeoff_quick.json" if args.quick else "continuum_tradeoff.json"
    (RESULTS / name).write_text(json.dumps(results, indent=1))
    print(f"\nwrote {RESULTS / name} ({results['wall_seconds']:.0f} s)")


if __name__ == "__main__":
    main()
