"""Cost per particle-step of the lubricated particle engine against N (issue 14, item 3).

A flat cost per particle-step is what lets the paper's H/a = 140 (N = 1500) run at the cost
per particle of N = 600. Per N (box 66 a N / 600, J = 1.5e-3, friction 0.5, lubricated, auto
stiffness; grown, ``--prep`` strain drag-only at J, ``--settle`` strain lubricated), one process,
side by side: the explicit (Heun) and the implicit (ROS2) springs over ``--strain`` strain from
the same state, with the stiffness frozen: CPU microseconds per particle-step, steps per
strain, and the factorisations per step of the solve states.

    python benchmarks/particles_scaling.py [--quick] [--N 150,600,1500]

``--quick``: N = 150 and 300, shorter. Writes ``benchmarks/results/particles_scaling.json``
(``particles_scaling_quick.json``).
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import sheared_layer

import granflow
from granflow.particles.solver import Simulation

RESULTS = Path(__file__).parent / "results"
J = 1.5e-3


def scene(N, springs):
    return granflow.load_scene(
        "particles-dilation",
        {
            "particles.count": N,
            "particles.width_over_a": 66.0 * N / 600,
            "protocol.J_initial": J,
            "particles.preshear_strain": 10.0,
            "engine.springs": springs,
        },
    )


def prepared(N, prep, settle):
    return sheared_layer.prepared_state(scene(N, "explicit"), J, prep, settle)


def timed(N, state, springs, strain):
    sim = Simulation.from_state(scene(N, springs), state)
    sim.control.auto = False
    sim.control.contact_time()
    sim.advance_to(sim.strain + 1e-3, J)  # compile, settle the step
    count = sheared_layer.factorisation_counter(sim)
    s0, n0 = sim.strain, sim.out.steps
    c0 = time.process_time()
    sim.advance_to(s0 + strain, J)
    cpu = time.process_time() - c0
    steps = int(sim.out.steps - n0)
    return {
        "N": N,
        "springs": springs,
        "steps_per_strain": steps / strain,
        "cpu_per_strain": cpu / strain,
        "us_per_particle_step": cpu / steps / N * 1e6,
        "factorisations_per_step": count() / steps,
        "pairs": int(sim.pairs.shape[0]),
    }


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--N", default="150,600,1500")
    ap.add_argument("--prep", type=float, default=1.0)
    ap.add_argument("--settle", type=float, default=0.1)
    ap.add_argument("--strain", type=float, default=0.02)
    args = ap.parse_args(argv)
    Ns = [150, 300] if args.quick else [int(v) for v in args.N.split(",")]
    if args.quick:
        args.prep, args.settle, args.strain = 0.3, 0.02, 0.005
    t0 = time.perf_counter()
    rows = []
    print(f"{'N':>5} {'springs':>9} {'steps/strain':>12} {'us/p-step':>9} {'fact/step':>9}")
    for N in Ns:
        state = prepared(N, args.prep, args.settle)
        for springs in ("explicit", "implicit"):
            r = timed(N, state, springs, args.strain)
            rows.append(r)
            print(f"{N:5d} {springs:>9} {r['steps_per_strain']:12.0f} "
                  f"{r['us_per_particle_step']:9.2f} {r['factorisations_per_step']:9.3f}",
                  flush=True)  # fmt: skip
    for springs in ("explicit", "implicit"):
        sel = [r for r in rows if r["springs"] == springs]
        base = sel[0]["us_per_particle_step"]
        print(
            f"{springs}: cost per particle-step relative to N = {sel[0]['N']}: "
            + ", ".join(f"N {r['N']} {r['us_per_particle_step'] / base:.2f}" for r in sel)
        )
        for r in sel:
            r["relative_to_smallest"] = r["us_per_particle_step"] / base
    out = {
        "J": J,
        "rows": rows,
        "meta": sheared_layer.run_meta(t0, prep=args.prep, settle=args.settle, strain=args.strain),
    }
    RESULTS.mkdir(exist_ok=True)
    name = "particles_scaling_quick.json" if args.quick else "particles_scaling.json"
    (RESULTS / name).write_text(json.dumps(out, indent=1))
    print(f"wrote {RESULTS / name}")


if __name__ == "__main__":
    main()
