"""Dense output of the continuum engine: records interpolated from the BDF polynomial against
records landed on exactly (``engine.dense_output``), for accuracy and for speed.

Part 1 (accuracy): on the ``dilation`` (both closures), ``compaction`` and ``jammed`` scenes
at the default 200 cells, the largest relative error over all 145 series records of
``P_p(0)/P_ext``, ``P_mean/P_ext`` and ``H`` against a reference on the same grid (time
integration error only): for the steady-state dilation scipy ``solve_ivp`` (BDF, rtol 1e-11,
the independent method of lines of ``continuum_peers.py``, evaluated at every record strain),
for the others granflow landing on every record at rtol 1e-10. Both modes at rtol 1e-4, 1e-5,
1e-6, with their step counts. The same runs with only the four benchmark strains recorded show
that the records do not change the steps of the dense-output runs (the same steps and the same
values at those strains).

``interp`` is dense output with the records' ``q`` interpolated as well (no constraint solve at
the record; ``ContinuumEngine.record_constraint = False``).

Part 2 (speed, side by side in one run, the methods interleaved at each tolerance): the
steady-state model of the default scene at 200 cells, as in ``continuum_tradeoff.py`` part 2:
granflow with the default records and with four outputs, landing on the records and with dense
output (and dense output with ``q`` interpolated), against ``solve_ivp``; wall time of the
engine's run (in-memory hook), at equal largest error over the four benchmark observables
(log-interpolated between tolerances), best of several repetitions after a warm-up.

    python benchmarks/continuum_dense_output.py [--quick]
"""

from __future__ import annotations

import argparse
import json
import math
import os
import platform
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).parent))
import continuum_peers
from continuum_tradeoff import KEYS, PEER_OUTPUTS, STRAINS, _best, max_rel_error, time_at_error

import granflow
from granflow.continuum.solver import ContinuumEngine
from granflow.hooks import MemoryHook

RESULTS = Path(__file__).parent / "results"
QUANTITIES = ("Pp_bottom_over_Pext", "Pp_mean_over_Pext", "H_over_a")
SCENES = {
    "dilation/steady-state": ("dilation", ["closure.law=steady-state"]),
    "dilation/darcy-reynolds": ("dilation", []),
    "compaction/darcy-reynolds": ("compaction", []),
    "jammed/darcy-reynolds": ("jammed", []),
}
MODES = {"landed": "engine.dense_output=false", "dense": "engine.dense_output=true"}
#: (label, override, records' q solved from the constraint)
PART1_MODES = (
    ("landed", MODES["landed"], True),
    ("dense", MODES["dense"], True),
    ("interp", MODES["dense"], False),
)


def series(scene, overrides, record_constraint=True):
    """The series records of one run and its engine (steps)."""
    engine = ContinuumEngine(granflow.load_scene(scene, overrides))
    engine.record_constraint = record_constraint
    hook = MemoryHook()
    engine.run(hook)
    return {k: np.asarray(v) for k, v in hook.series.items()}, engine


def solve_ivp_records(strains):
    """The steady-state dilation scene's ``P_p(0)/P_ext`` and ``H`` at ``strains`` from scipy
    ``solve_ivp`` at rtol 1e-11 (the independent reference; it has no ``P_mean``)."""
    prob = continuum_peers.ss_problem()
    s = [float(x) for x in strains if x > 0]
    obs, _ = continuum_peers.solve_ivp_mol(prob, 200, rtol=1e-11, atol=1e-14, strains=s)
    P0 = [obs[f"P0_over_Pext@{x:g}"] for x in s]
    H = [obs[f"H@{x:g}"] for x in s]
    return {"strain": np.array(s), "Pp_bottom_over_Pext": np.array(P0), "H_over_a": np.array(H)}


def errors(run, ref):
    """Largest relative error per quantity over the records the reference has (strain > 0)."""
    keep = np.isin(run["strain"], ref["strain"]) & (run["strain"] > 0)
    at = np.searchsorted(ref["strain"], run["strain"][keep])
    return {
        k: float(np.max(np.abs(run[k][keep] / ref[k][at] - 1.0))) for k in QUANTITIES if k in ref
    }


def part1(quick):
    rtols = (1e-5,) if quick else (1e-4, 1e-5, 1e-6)
    out = {}
    for label, (scene, ov) in SCENES.items():
        ref, _ = series(scene, [*ov, "engine.rtol=1e-10", "engine.atol=1e-12", MODES["landed"]])
        ref_name = "granflow landing on every record, rtol 1e-10"
        if label == "dilation/steady-state":
            ref = solve_ivp_records(ref["strain"])
            ref_name = "scipy solve_ivp BDF, rtol 1e-11"
        print(f"\n== {label}: largest error over the records against {ref_name}")
        print(f"{'rtol':>7} {'mode':>7} {'steps':>6} " + " ".join(f"{k:>20}" for k in QUANTITIES))
        rows = []
        for rtol in rtols:
            tol = [f"engine.rtol={rtol}", f"engine.atol={rtol * 1e-2}"]
            row = {"rtol": rtol}
            for mode, key, constraint in PART1_MODES:
                run, eng = series(scene, [*ov, *tol, key], constraint)
                few, eng_few = series(scene, [*ov, *tol, key, *PEER_OUTPUTS], constraint)
                err = errors(run, ref)
                # the values at the strains both runs record (the four benchmark strains)
                shared = np.isin(run["strain"], few["strain"])
                same = bool(
                    eng.steps == eng_few.steps
                    and np.array_equal(
                        run["Pp_bottom_over_Pext"][shared], few["Pp_bottom_over_Pext"]
                    )
                )
                row[mode] = {
                    "steps": eng.steps,
                    "rejected": eng.rejected,
                    "errors": err,
                    "steps_four_outputs": eng_few.steps,
                    "records_change_nothing": same,
                }
                print(
                    f"{rtol:7.0e} {mode:>7} {eng.steps:6d} "
                    + " ".join(f"{err.get(k, math.nan):20.2e}" for k in QUANTITIES)
                    + f"   (4 outputs: {eng_few.steps} steps, same values: {same})"
                )
            rows.append(row)
        out[label] = {"reference": ref_name, "rows": rows}
    return out


def timed_run(rtol, extra, reps, record_constraint=True):
    """The steady-state dilation scene at 200 cells: (observables, best wall seconds of the
    engine's run with an in-memory hook)."""
    ov = [
        "closure.law=steady-state",
        "engine.cells=200",
        f"engine.rtol={rtol}",
        f"engine.atol={rtol * 1e-2}",
        *extra,
    ]
    scene = granflow.load_scene("dilation", ov)
    best = math.inf
    for _ in range(reps):
        hook = MemoryHook()
        t0 = time.perf_counter()
        engine = ContinuumEngine(scene)
        engine.record_constraint = record_constraint
        engine.run(hook)
        best = min(best, time.perf_counter() - t0)
    s = {k: np.asarray(v) for k, v in hook.series.items()}

    def at(name, strain):
        return float(s[name][np.argmin(np.abs(s["strain"] - strain))])

    obs = {f"P0_over_Pext@{x:g}": at("Pp_bottom_over_Pext", x) for x in STRAINS[:3]}
    obs["H@50"] = at("H_over_a", 50.0)
    assert set(obs) == set(KEYS)
    return obs, best


def part2(quick):
    prob = continuum_peers.ss_problem()
    cells = 200
    ref, _ = continuum_peers.solve_ivp_mol(prob, cells, rtol=1e-11, atol=1e-14)
    rtols = (1e-3, 1e-5, 1e-7) if quick else (1e-2, 1e-3, 1e-4, 1e-5, 1e-6, 1e-7, 1e-8)
    reps = 5 if quick else 15
    timed_run(1e-4, [], 1)  # warm-up (numba cache load / compile)
    methods = {
        "landed": ([MODES["landed"]], True),
        "dense": ([MODES["dense"]], True),
        "dense-interp": ([MODES["dense"]], False),
        "landed-4out": ([MODES["landed"], *PEER_OUTPUTS], True),
        "dense-4out": ([MODES["dense"], *PEER_OUTPUTS], True),
    }
    table = {}
    print(f"\n== speed: steady-state model, {cells} cells, error against solve_ivp rtol 1e-11")
    print(f"{'method':>12} {'rtol':>7} {'seconds':>9} {'max rel error':>14}")
    # interleaved: every tolerance runs all methods one after the other (same machine load)
    for r in rtols:
        for name, (extra, constraint) in methods.items():
            obs, t = timed_run(r, extra, reps, constraint)
            table.setdefault(name, []).append(
                {"rtol": r, "seconds": t, "error": max_rel_error(obs, ref)}
            )
        obs, t = _best(continuum_peers.solve_ivp_mol, prob, cells, r, max(3, reps // 3))
        table.setdefault("solve_ivp", []).append(
            {"rtol": r, "seconds": t, "error": max_rel_error(obs, ref)}
        )
        for name in (*methods, "solve_ivp"):
            p = table[name][-1]
            print(f"{name:>12} {r:7.0e} {p['seconds']:9.4f} {p['error']:14.2e}")
    names = (*methods, "solve_ivp")
    print(
        f"\n{'error':>8} "
        + " ".join(f"{m:>12}" for m in names)
        + " ".join(f" {'ivp/' + m:>16}" for m in methods)
    )
    equal = []
    for target in (1e-3, 1e-4, 1e-5, 1e-6):
        ts = {
            m: time_at_error([(p["error"], p["seconds"]) for p in table[m]], target) for m in names
        }
        row = {"error": target, **ts}
        for m in methods:
            row[f"solve_ivp_over_{m}"] = ts["solve_ivp"] / ts[m]
        equal.append(row)
        print(
            f"{target:8.0e} "
            + " ".join(f"{ts[m]:12.4f}" for m in names)
            + " ".join(f" {row[f'solve_ivp_over_{m}']:16.1f}" for m in methods)
        )
    print(
        "landed: the steps land on every record (the 145 default records bound them); dense: "
        "records from the BDF polynomial, q solved from the constraint at the interpolated v "
        "(engine.dense_output = true); dense-interp: q interpolated too; -4out: only the 4 "
        "strains solve_ivp is asked for"
    )
    return {"cells": cells, "reference": ref, "runs": table, "equal_accuracy": equal}


def part3(quick):
    """Many records (500 per decade, about 2900): the run time of each mode at rtol 1e-5."""
    reps = 3 if quick else 7
    out = {}
    print("\n== many records: 500 per decade, rtol 1e-5, 200 cells")
    print(f"{'closure':>15} {'mode':>7} {'records':>8} {'steps':>6} {'seconds':>9}")
    for closure in ("steady-state", "darcy-reynolds"):
        for mode, key, constraint in PART1_MODES:
            ov = [f"closure.law={closure}", "protocol.records_per_decade=500", key]
            scene = granflow.load_scene("dilation", ov)
            best = math.inf
            for _ in range(reps):
                engine = ContinuumEngine(scene)
                engine.record_constraint = constraint
                hook = MemoryHook()
                t0 = time.perf_counter()
                engine.run(hook)
                best = min(best, time.perf_counter() - t0)
            n = len(hook.series["strain"])
            out[f"{closure}/{mode}"] = {"records": n, "steps": engine.steps, "seconds": best}
            print(f"{closure:>15} {mode:>7} {n:8d} {engine.steps:6d} {best:9.4f}")
    return out


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="fewer points (a smoke run)")
    ap.add_argument("--speed", action="store_true", help="part 2 only (no JSON written)")
    args = ap.parse_args()
    if args.speed:
        part2(args.quick)
        return
    t0 = time.perf_counter()
    load = os.getloadavg()
    print(f"load average at the start: {load[0]:.2f} {load[1]:.2f} {load[2]:.2f}")
    results = {
        "machine": {
            "python": platform.python_version(),
            "processor": platform.processor(),
            "numpy": np.__version__,
            "cpus": os.cpu_count(),
            "load_average_start": load,
        },
        "granflow_version": granflow.__version__,
        "accuracy": part1(args.quick),
        "speed": part2(args.quick),
        "many_records": part3(args.quick),
    }
    results["machine"]["load_average_end"] = os.getloadavg()
    results["wall_seconds"] = time.perf_counter() - t0
    print(f"load average at the end: {' '.join(f'{x:.2f}' for x in os.getloadavg())}")
    RESULTS.mkdir(exist_ok=True)
    name = "continuum_dense_output_quick.json" if args.quick else "continuum_dense_output.json"
    (RESULTS / name).write_text(json.dumps(results, indent=1))
    print(f"\nwrote {RESULTS / name} ({results['wall_seconds']:.0f} s)")


if __name__ == "__main__":
    main()
