"""The lubricated velocity solve's CG settings against the time-step error (issue 14).

Every lubricated step solves ``R V = F`` (twice with explicit springs, three times with implicit
ones) by a conjugate gradient preconditioned by the last factorisation of the matrix, warm
started from the last solution, to the relative residual ``reuse_tol``; when that needs more
than ``refactor_iterations`` iterations the matrix is factorised afresh
(:class:`granflow.particles.resistance.LubricatedSystem`). A factorisation costs tens of CG
iterations at N = 600, so the tolerance sets how often a step pays for one.

For one sheared state per N (a layer grown, sheared 1 strain drag-only at J = 1.5e-3 and
0.005 strain lubricated), every setting continues from the same state dict for ``--strain``
(0.02) strain:

* ``engine.springs`` "explicit" (Heun, displacement limit 1e-3) and "implicit" (ROS2,
  displacement limit 2e-3);
* ``reuse_tol`` 1e-12 (the reference), 1e-9 (the default before this study), 1e-8 ... 1e-5,
  with ``refactor_iterations`` 6, and at the chosen tolerance also 4 and 10.

Per setting: the CPU seconds per strain relative to the 1e-9 setting of the same scheme (one
process, side by side), factorisations per step, and the trajectory error (RMS over the mobile
disks of the position difference, periodic in x, in units of a, and the height H) against the
1e-12 run of the same scheme. The time-step error of the scheme is shown beside it: the same
difference between the reference and a run at half the step (explicit: contact-time fraction
0.4 instead of 0.8; implicit: displacement limit 1e-3 instead of 2e-3), both at 1e-12.

    python benchmarks/solver_tolerance.py [--quick] [--N 150,600] [--strain 0.02]

``--quick``: N = 150, 0.005 strain. Writes ``benchmarks/results/solver_tolerance.json``
(``solver_tolerance_quick.json``).
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import sheared_layer

import granflow
from granflow.particles.solver import Simulation
from granflow.particles.stepper_lubricated import LubricatedStepper

RESULTS = Path(__file__).parent / "results"
J = 1.5e-3
DMAX = {"explicit": 1e-3, "implicit": 2e-3}
TOLS = (1e-9, 1e-8, 1e-7, 1e-6, 1e-5)
REF_TOL = 1e-12


def scene(N, springs, dmax, frac="auto"):
    return granflow.load_scene(
        "particles-dilation",
        {
            "particles.count": N,
            "particles.width_over_a": 66.0 * N / 600,
            "protocol.J_initial": J,
            "particles.preshear_strain": 5.0,
            "particles.displacement_limit": dmax,
            "engine.springs": springs,
            "engine.contact_time_fraction": frac,
        },
    )


def prepared_state(N):
    return sheared_layer.prepared_state(scene(N, "explicit", 1e-3), J, 1.0, 0.005)


def run(N, state, springs, strain, tol, iters, dmax=None, frac="auto"):
    dmax = DMAX[springs] if dmax is None else dmax
    sim = Simulation.from_state(scene(N, springs, dmax, frac), state)
    lay = sim.layout
    sim._lubricated = LubricatedStepper(
        lay.n_mobile, lay.top_start, lay.n_total, reuse_tol=tol, refactor_iterations=iters
    )
    sim.control.auto = False  # the stiffness of the state, frozen
    sim.control.contact_time()
    s0, n0 = sim.strain, sim.out.steps
    fact = sheared_layer.factorisation_counter(sim)
    c0 = time.process_time()
    sim.advance_to(s0 + strain, J)
    cpu = time.process_time() - c0
    steps = int(sim.out.steps - n0)
    pos = sim.pos[: lay.n_mobile].copy()
    return {
        "N": N,
        "springs": springs,
        "dmax": dmax,
        "fraction": frac,
        "reuse_tol": tol,
        "refactor_iterations": iters,
        "steps_per_strain": steps / strain,
        "cpu_per_strain": cpu / strain,
        "factorisations_per_step": fact() / steps,
        "_pos": pos,
        "_H": float(sim.wall.H),
        "_width": float(sim.prm.width),
    }


def error(a, b):
    return sheared_layer.rms_distance(a["_width"], a["_pos"], b["_pos"]), a["_H"] - b["_H"]


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--N", default="150,600")
    ap.add_argument("--strain", type=float, default=0.02)
    args = ap.parse_args(argv)
    Ns = [150] if args.quick else [int(v) for v in args.N.split(",")]
    strain = 0.005 if args.quick else args.strain
    t0 = time.perf_counter()
    rows = []
    print(f"{'N':>5} {'springs':>9} {'dmax':>7} {'frac':>5} {'tol':>7} {'it':>3} "
          f"{'steps/strain':>12} {'CPU/1e-9':>8} {'fact/step':>9} {'pos err':>9} "
          f"{'H err':>9}", flush=True)  # fmt: skip
    for N in Ns:
        state = prepared_state(N)
        for springs in ("explicit", "implicit"):
            ref = run(N, state, springs, strain, REF_TOL, 6)
            if springs == "explicit":
                half = run(N, state, springs, strain, REF_TOL, 6, frac=0.4)
            else:
                half = run(N, state, springs, strain, REF_TOL, 6, dmax=DMAX[springs] / 2)
            half["label"] = "half step"
            ref["label"] = "reference"
            here = [ref, half]
            for tol in TOLS:
                here.append(run(N, state, springs, strain, tol, 6))
            for iters in (4, 10):
                here.append(run(N, state, springs, strain, 1e-6, iters))
            base = next(r for r in here if r["reuse_tol"] == 1e-9)["cpu_per_strain"]
            for r in here:
                r["position_error"], r["H_error"] = error(r, ref)
                r["cpu_relative_to_1e-9"] = r["cpu_per_strain"] / base
                print(f"{N:5d} {springs:>9} {r['dmax']:7.0e} {r['fraction']!s:>5} "
                      f"{r['reuse_tol']:7.0e} {r['refactor_iterations']:3d} "
                      f"{r['steps_per_strain']:12.0f} {r['cpu_relative_to_1e-9']:8.2f} "
                      f"{r['factorisations_per_step']:9.3f} {r['position_error']:9.1e} "
                      f"{r['H_error']:9.1e}", flush=True)  # fmt: skip
            rows += here
    out = {
        "J": J,
        "strain": strain,
        "rows": [{k: v for k, v in r.items() if not k.startswith("_")} for r in rows],
        "meta": sheared_layer.run_meta(t0),
    }
    RESULTS.mkdir(exist_ok=True)
    name = "solver_tolerance_quick.json" if args.quick else "solver_tolerance.json"
    (RESULTS / name).write_text(json.dumps(out, indent=1))
    print(f"wrote {RESULTS / name}")


if __name__ == "__main__":
    main()
