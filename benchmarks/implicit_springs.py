"""Implicit against explicit contact springs in the lubricated particle engine (issue 4).

Six tables, every ratio measured side by side in this one process:

1. ``cost``: N = 600 (``--quick``: 150), box 66 a * N / 600; a layer grown and sheared 1 strain
   drag-only at J, then sheared with lubrication, explicit (Heun, ``engine.springs =
   "explicit"``), implicit (ROS2, ``"implicit"``) and ``"auto"``, each from the same state:
   steps and seconds per strain, microseconds per particle-step, the mean step, stage-1
   retries per step, and the factorisations per step (of the explicit kernel's state, or of
   the implicit kernel's stage-1 and plain states). At J = 1.6e-3 (the pre-shear of
   ``particles-dilation``), 1e-2 and 1e-1 at the auto stiffness, and at J = 1.6e-3 with the
   stiffness raised 10 and 100 times (as the auto stiffness does at lower J: the explicit
   bound shrinks as 1/k_n, the implicit step stays set by the displacement limit).
2. ``solver``: the explicit kernel at J = 1.6e-3 with the old CG-reuse defaults (12 iterations
   to 1e-12) and the new ones (6 to 1e-9): time per strain, and how far the two trajectories
   drift apart in 0.02 strain next to the drift between two step sizes (dt and dt/2).
3. ``gamma``: a small layer (N = 80) stiffened to k_n = 5e5 and 5e6, stepped at fixed
   multiples m of the explicit stability bound 2/(k_n mu_c) with both L-stable roots of ROS2's
   gamma, against a resolved explicit run: the error in the layer's height change and in the
   disks' positions after 0.01 strain; the explicit step at m = 1.5, 2, 3 for comparison.
4. ``fraction``: the explicit (Heun) kernel at J = 1.6e-3 with ``engine.contact_time_fraction``
   0.25, 0.5, 0.8 (the lubricated "auto") and 0.95 of the proven bound 2/(k_n max mu_c): steps
   per strain and the drift of positions and H from the 0.25 run after 0.05 strain.
5. ``order``: the default ROS2 at fixed steps h, h/2, h/4, h/8 (h = 0.4 explicit bounds,
   k_n = 5e5, N = 80, 0.005 strain): the change of the positions between successive halvings
   and their ratios (4 for second order).
6. ``dilation``: the engine end to end on a small lubricated dilation (N = 150, 0.3 strain of
   pre-shear at J = 1e-3, step to 1e-2, 0.2 strain after it: single trajectories of a sheared
   dense layer decorrelate within about a strain, so the comparison is kept shorter than
   that): H(strain) of the two schemes, their largest difference against the change of H,
   and their cost.

    python benchmarks/implicit_springs.py [--quick] [--tables cost,solver,...]

``--tables`` (some of cost, solver, gamma, fraction, order, dilation) runs only those and
updates them in the existing results file.

Writes ``benchmarks/results/implicit_springs.json`` (``implicit_springs_quick.json``).
"""

from __future__ import annotations

import argparse
import itertools
import json
import os
import platform
import sys
import time
from pathlib import Path

import attrs
import numpy as np

import granflow
from granflow.particles.solver import Simulation
from granflow.particles.stepper_implicit import GAMMA, GAMMA_SMALL
from granflow.particles.stepper_lubricated import LubricatedStepper

RESULTS = Path(__file__).parent / "results"
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from tests.particles.conftest import small_scene  # noqa: E402
from tests.particles.test_stepper_implicit import (  # noqa: E402
    copy_sim,
    distance,
    explicit_bound,
    fixed_steps,
    positions,
)


def scene(N, J, springs):
    return granflow.load_scene(
        "particles-dilation",
        {
            "particles.count": N,
            "particles.width_over_a": 66.0 * N / 600,
            "protocol.J_initial": J,
            "particles.preshear_strain": 5.0,
            "engine.springs": springs,
        },
    )


def prepared_state(N, J):
    sim = Simulation(scene(N, J, "explicit"))
    sim.compress()
    part = sim.part
    sim.part = attrs.evolve(part, lubrication=False)  # a drag-only preparation
    sim.advance_to(1.0, J)
    return sim.state_dict()


def _count_factorisations(sim):
    """Count the numba LDL factorisations of the lubricated solve states from now on (the
    states are rebuilt at every pair-list rebuild: counted per state object, each held so that
    its id is not reused). Returns a function giving the totals ``(stage-1 or explicit state,
    implicit plain state)``."""
    lub = sim._lubricated
    held = {}  # id -> (slot, state, count at the start)

    def note(st, slot, start):
        if st is not None and id(st) not in held:
            held[id(st)] = (slot, st, float(st.prm.factorisations) if start else 0.0)

    note(lub.state, 0, True)
    note(lub.state_m, 1, True)
    original = lub.advance

    def advance(*args):
        note(lub.state, 0, False)  # a state made at a rebuild starts from zero
        note(lub.state_m, 1, False)
        original(*args)
        note(lub.state, 0, False)
        note(lub.state_m, 1, False)

    lub.advance = advance

    def totals():
        lub.advance = original
        out = [0.0, 0.0]
        for slot, st, start in held.values():
            out[slot] += float(st.prm.factorisations) - start
        return out

    return totals


def timed(N, J, springs, state, strain, k_factor=1.0, solver=None):
    sim = Simulation.from_state(scene(N, J, springs), state)
    if solver is not None:
        lay = sim.layout
        sim._lubricated = LubricatedStepper(lay.n_mobile, lay.top_start, lay.n_total, **solver)
    if k_factor != 1.0:
        sim.control.set_stiffness(sim.k_n * k_factor)
        sim.control.auto = False
    sim.control.contact_time()
    sim.advance_to(sim.strain + 0.005, J)  # compile, settle the step
    s0, n0, r0 = sim.strain, sim.out.steps, sim.out.retries
    counts = _count_factorisations(sim)
    t0 = time.perf_counter()
    sim.advance_to(s0 + strain, J)
    elapsed = time.perf_counter() - t0
    n = int(sim.out.steps - n0)
    fact = counts()
    return sim, {
        "N": N,
        "J": J,
        "springs": springs,
        "k_factor": k_factor,
        "implicit_used": bool(sim.control.implicit_springs),
        "stiffness": sim.k_n,
        "steps_per_strain": n / strain,
        "seconds_per_strain": elapsed / strain,
        "us_per_particle_step": elapsed / n / N * 1e6,
        "mean_dt": strain / n,
        "contact_time_bound": float(sim.prm.dt_c),
        "retries_per_step": float(sim.out.retries - r0) / n,
        "factorisations_per_step_stage1": fact[0] / n,
        "factorisations_per_step_plain": fact[1] / n,
    }


def cost_table(N, strain):
    rows = []
    cases = [(1.6e-3, 1.0), (1e-2, 1.0), (1e-1, 1.0), (1.6e-3, 10.0), (1.6e-3, 100.0)]
    states = {}
    print(f"{'J':>8} {'k x':>5} {'springs':>9} {'steps/strain':>12} {'s/strain':>9} "
          f"{'us/p-step':>9} {'dt':>9} {'dt_c':>9} {'fact/step':>9}  implicit?")  # fmt: skip
    for J, kf in cases:
        if J not in states:
            states[J] = prepared_state(N, J)
        for springs in ("explicit", "implicit", "auto"):
            strain_here = strain / (4 if (kf >= 100 and springs == "explicit") else 1)
            _, r = timed(N, J, springs, states[J], strain_here, kf)
            rows.append(r)
            print(f"{J:8.1e} {kf:5.0f} {springs:>9} {r['steps_per_strain']:12.0f} "
                  f"{r['seconds_per_strain']:9.1f} {r['us_per_particle_step']:9.2f} "
                  f"{r['mean_dt']:9.2e} {r['contact_time_bound']:9.2e} "
                  f"{r['factorisations_per_step_stage1']:4.2f}+{r['factorisations_per_step_plain']:4.2f}"
                  f"  {r['implicit_used']}", flush=True)  # fmt: skip
    print("\n  J      k x   time per strain implicit/explicit   auto/best")
    for J, kf in cases:
        sel = {r["springs"]: r for r in rows if r["J"] == J and r["k_factor"] == kf}
        e, i, a = (sel[s]["seconds_per_strain"] for s in ("explicit", "implicit", "auto"))
        print(f"{J:7.1e} {kf:5.0f}   {i / e:8.2f}   {a / min(e, i):8.2f}")
    return rows


def solver_table(N, strain):
    J = 1.6e-3
    state = prepared_state(N, J)
    out = {}
    for name, opts in (("old (12 it, 1e-12)", {"refactor_iterations": 12, "reuse_tol": 1e-12}),
                       ("new (6 it, 1e-9)", {})):  # fmt: skip
        sim, r = timed(N, J, "explicit", state, strain, solver=opts)
        out[name] = (sim, r)
        print(f"explicit, {name}: {r['seconds_per_strain']:.1f} s/strain, "
              f"{r['us_per_particle_step']:.2f} us/p-step", flush=True)  # fmt: skip
    (s_old, r_old), (s_new, r_new) = out.values()
    drift_solver = distance(s_old, positions(s_old), positions(s_new))
    # the drift between two step sizes over the same strain, for scale
    halves = []
    for frac in (0.5, 0.25):
        sim = Simulation.from_state(scene(N, J, "explicit"), state)
        sim.opts = attrs.evolve(sim.opts, contact_time_fraction=frac)
        sim.control.contact_time()
        sim.advance_to(sim.strain + 0.005 + strain, J)
        halves.append(sim)
    drift_dt = distance(halves[0], positions(halves[0]), positions(halves[1]))
    ratio = r_new["seconds_per_strain"] / r_old["seconds_per_strain"]
    print(
        f"new/old time per strain {ratio:.2f}; trajectories after {strain} strain differ by "
        f"{drift_solver:.2e} a (solver settings) and {drift_dt:.2e} a (dt vs dt/2)"
    )
    return {
        "old": r_old,
        "new": r_new,
        "time_ratio_new_over_old": ratio,
        "position_drift_solver_settings": drift_solver,
        "position_drift_dt_halved": drift_dt,
    }


def gamma_table():
    sim0 = Simulation(small_scene(**{"particles.lubrication": True}))
    sim0.compress()
    sim0.advance_to(0.3, 1e-2)
    rows = []
    print(f"{'k_n':>8} {'m':>5} {'scheme':>16} {'steps':>6} {'dH err / dH':>12} {'pos err':>9}")
    for k in (5e5, 5e6):
        base = copy_sim(sim0)
        base.control.set_stiffness(k)
        hb = explicit_bound(base)
        ref = copy_sim(base)
        H0 = ref.H
        fixed_steps(ref, 0.01, 0.25 * hb, implicit=False)
        runs = [("explicit", m, None) for m in (1.0, 1.5, 2.0, 3.0)]
        schemes = (("implicit 1+1/v2", GAMMA), ("implicit 1-1/v2", GAMMA_SMALL))
        runs += [(name, m, g) for m in (1, 3, 10, 30, 100) for name, g in schemes]
        for name, m, g in runs:
            sim = copy_sim(base)
            with np.errstate(all="ignore"):
                n = fixed_steps(sim, 0.01, m * hb, implicit=g is not None, gamma=g)
            row = {
                "k_n": k,
                "m": m,
                "scheme": name,
                "steps": n,
                "H_error_over_H_change": float((sim.H - ref.H) / (ref.H - H0)),
                "position_error": distance(base, positions(sim), positions(ref)),
            }
            rows.append(row)
            print(f"{k:8.0e} {m:5.1f} {name:>16} {n:6d} {row['H_error_over_H_change']:+12.2e} "
                  f"{row['position_error']:9.2e}", flush=True)  # fmt: skip
    return rows


def fraction_table(N):
    J = 1.6e-3
    state = prepared_state(N, J)
    res = {}
    for frac in (0.25, 0.5, 0.8, 0.95):
        sim = Simulation.from_state(scene(N, J, "explicit"), state)
        sim.opts = attrs.evolve(sim.opts, contact_time_fraction=frac)
        sim.control.auto = False
        sim.control.contact_time()
        n0 = sim.out.steps
        t0 = time.perf_counter()
        sim.advance_to(sim.strain + 0.05, J)
        res[frac] = (sim, int(sim.out.steps - n0), time.perf_counter() - t0)
    ref = res[0.25][0]
    rows = []
    for frac, (sim, n, sec) in res.items():
        row = {
            "fraction": frac,
            "steps_per_strain": n / 0.05,
            "seconds_per_strain": sec / 0.05,
            "position_drift_from_0.25": distance(ref, positions(sim), positions(ref)),
            "H_drift_from_0.25": float(sim.H - ref.H),
        }
        rows.append(row)
        print(f"fraction {frac:4.2f}: {row['steps_per_strain']:8.0f} steps/strain "
              f"{row['seconds_per_strain']:7.1f} s/strain, drift from 0.25: positions "
              f"{row['position_drift_from_0.25']:.2e} a, H {row['H_drift_from_0.25']:+.2e} a",
              flush=True)  # fmt: skip
    return rows


def order_table():
    sim0 = Simulation(small_scene(**{"particles.lubrication": True}))
    sim0.compress()
    sim0.advance_to(0.3, 1e-2)
    base = copy_sim(sim0)
    base.control.set_stiffness(5e5)
    h = 0.4 * explicit_bound(base)
    ends = []
    for scale in (1, 2, 4, 8):
        sim = copy_sim(base)
        fixed_steps(sim, 0.005, h / scale, implicit=True)
        ends.append(positions(sim))
    changes = [distance(base, a, b) for a, b in itertools.pairwise(ends)]
    ratios = [a / b for a, b in itertools.pairwise(changes)]
    print(
        "position changes between successive halvings:",
        ", ".join(f"{c:.2e}" for c in changes),
        "; ratios",
        ", ".join(f"{r:.2f}" for r in ratios),
    )
    return {"h": h, "changes": changes, "ratios": ratios}


def dilation_table(quick):
    from tests.particles.test_solver import run

    # short: single trajectories of a sheared dense layer decorrelate within ~1 strain
    # (chaos), after which only their statistics can be compared
    N = 80 if quick else 150
    post = 0.2
    out = {}
    for springs in ("explicit", "implicit"):
        sc = small_scene(**{"particles.lubrication": True, "engine.springs": springs,
                            "particles.count": N, "particles.width_over_a": 14.0 * N / 80,
                            "protocol.J_initial": 1e-3, "protocol.J_final": 1e-2,
                            "particles.preshear_strain": 0.3, "protocol.strain": post,
                            "protocol.record_profiles_at": [0.0, post]})  # fmt: skip
        t0 = time.perf_counter()
        s = run(sc).series
        out[springs] = (s, time.perf_counter() - t0)
    (e, te), (i, ti) = out["explicit"], out["implicit"]
    change = float(e["H_over_a"][-1] - e["H_over_a"][0])
    diff = float(np.abs(i["H_over_a"] - e["H_over_a"]).max())
    print(
        f"dilation N={N}: H change {change:.3f} a, largest H difference {diff:.4f} a "
        f"({diff / change:.1%}); time implicit/explicit {ti / te:.2f} "
        f"({te:.1f} s, {ti:.1f} s); final dt {e['dt'][-1]:.2e} / {i['dt'][-1]:.2e}"
    )
    return {
        "N": N,
        "strain_after_step": post,
        "H_change": change,
        "largest_H_difference": diff,
        "seconds_explicit": te,
        "seconds_implicit": ti,
        "strain": e["strain"].tolist(),
        "H_explicit": e["H_over_a"].tolist(),
        "H_implicit": i["H_over_a"].tolist(),
        "max_overlap_explicit": float(np.max(e["max_overlap"])),
        "max_overlap_implicit": float(np.max(i["max_overlap"])),
    }


TABLES = ("cost", "solver", "gamma", "fraction", "order", "dilation")


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="N = 150, shorter timings")
    ap.add_argument("--tables", default=",".join(TABLES), help="comma-separated subset")
    args = ap.parse_args(argv)
    tables = [t for t in args.tables.split(",") if t]
    unknown = set(tables) - set(TABLES)
    if unknown:
        ap.error(f"--tables: expected some of {', '.join(TABLES)}, got {', '.join(unknown)}")
    N = 150 if args.quick else 600
    strain = 0.01 if args.quick else 0.02
    RESULTS.mkdir(exist_ok=True)
    path = RESULTS / ("implicit_springs_quick.json" if args.quick else "implicit_springs.json")
    result = json.loads(path.read_text()) if path.exists() and len(tables) < len(TABLES) else {}
    meta = {
        "machine": platform.platform(),
        "cpu_count": os.cpu_count(),
        "load_average_start": os.getloadavg(),
        "N": N,
        "timed_strain": strain,
    }
    result.setdefault("meta", {})
    result["meta"].update({f"{t}_run": meta for t in tables} if len(tables) < len(TABLES) else meta)
    runs = {
        "cost": lambda: cost_table(N, strain),
        "solver": lambda: solver_table(N, strain),
        "gamma": gamma_table,
        "fraction": lambda: fraction_table(N),
        "order": order_table,
        "dilation": lambda: dilation_table(args.quick),
    }
    for name in tables:
        print(f"\n== {name} ==")
        result[name] = runs[name]()
    result["meta"]["load_average_end"] = os.getloadavg()
    path.write_text(json.dumps(result, indent=1))


if __name__ == "__main__":
    main()
