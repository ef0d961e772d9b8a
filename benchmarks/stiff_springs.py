"""Cost and accuracy of stiffer springs (issue 14, item 2: "stiffness is cheap").

The convergence study of the paper's question runs the particles at 2, 4 and 8 times the auto
stiffness (max_overlap 2 % / f). With explicit springs the step falls as 1/k_n; with the
implicit springs (ROS2) it stays set by the displacement limit. Two tables, each side by side
in one process, from one sheared state per N at J = 1.5e-3 (grown, 1 strain drag-only, 0.3
strain lubricated), the stiffness frozen at f times that state's auto stiffness:

1. ``cost`` (N = 600, ``--quick``: 150): per f in 1, 2, 4, 8 and per ``engine.springs`` (the
   "auto" choice, explicit, implicit; displacement limit 1e-3), steps and CPU per strain over
   ``--strain`` (0.02), relative to "auto" at f = 1.
2. ``accuracy`` (N = 150, f = 8): the trajectory error after 0.01 strain (RMS position, H,
   P_p(0)/P_ext) of "auto" (implicit, displacement limit 1e-3), implicit at 5e-4 and explicit
   (fraction 0.8) against an explicit run at a small step (fraction 0.2), and the steady means of
   P_p(0)/P_ext, phi and mu over ``--window`` (1.5) strain after 0.2 strain, in units of the
   combined block standard error against the explicit run at fraction 0.8.

    python benchmarks/stiff_springs.py [--quick] [--tables cost,accuracy]

Writes ``benchmarks/results/stiff_springs.json`` (``stiff_springs_quick.json``).
"""

from __future__ import annotations

import argparse
import json
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np
import sheared_layer

import granflow
from granflow.particles.solver import Simulation

RESULTS = Path(__file__).parent / "results"
J = 1.5e-3
KEYS = ("Pp_bottom_over_Pext", "phi_mean", "tau_mean_over_Pext")


def scene(N, springs="auto", frac="auto", dmax=1e-3):
    return granflow.load_scene(
        "particles-dilation",
        {
            "particles.count": N,
            "particles.width_over_a": 66.0 * N / 600,
            "protocol.J_initial": J,
            "particles.preshear_strain": 10.0,
            "particles.displacement_limit": dmax,
            "engine.contact_time_fraction": frac,
            "engine.springs": springs,
        },
    )


def prepared_state(N):
    return sheared_layer.prepared_state(scene(N, "explicit"), J, 1.0, 0.3)


def start(N, state, f, springs="auto", frac="auto", dmax=1e-3):
    sim = Simulation.from_state(scene(N, springs, frac, dmax), state)
    sim.control.auto = False
    sim.control.set_stiffness(sim.k_n * f)
    return sim


def cost_row(task):
    N, state, f, springs, strain = task
    warm = start(N, state, f, springs)  # compile outside the timing
    warm.advance_to(warm.strain + 2e-4, J)
    sim = start(N, state, f, springs)
    s0, n0 = sim.strain, sim.out.steps
    c0 = time.process_time()
    sim.advance_to(s0 + strain, J)
    cpu = time.process_time() - c0
    steps = int(sim.out.steps - n0)
    return {
        "N": N,
        "factor": f,
        "springs": springs,
        "implicit_used": bool(sim.control.implicit_springs),
        "displacement_limit": float(sim.prm.dmax),
        "stiffness": float(sim.k_n),
        "steps_per_strain": steps / strain,
        "cpu_per_strain": cpu / strain,
        "retries_per_step": float(sim.out.retries) / max(steps, 1),
    }


def cost_table(N, strain, workers):
    state = prepared_state(N)
    schemes = ("auto", "explicit", "implicit")
    tasks = [(N, state, f, s, strain) for f in (1, 2, 4, 8) for s in schemes]
    with ProcessPoolExecutor(workers) as pool:
        rows = list(pool.map(cost_row, tasks))
    base = next(r for r in rows if r["factor"] == 1 and r["springs"] == "auto")["cpu_per_strain"]
    print(f"\ncost, N = {N}, J = {J:g}, {strain} strain (CPU relative to auto at f = 1)")
    print(f"{'f':>3} {'springs':>9} {'scheme':>9} {'dmax':>7} {'steps/strain':>12} {'CPU rel':>8}")
    for r in rows:
        r["cpu_relative"] = r["cpu_per_strain"] / base
        scheme = "implicit" if r["implicit_used"] else "explicit"
        print(f"{r['factor']:3d} {r['springs']:>9} {scheme:>9} {r['displacement_limit']:7.0e} "
              f"{r['steps_per_strain']:12.0f} {r['cpu_relative']:8.2f}")  # fmt: skip
    return rows


def accuracy_row(task):
    N, state, f, springs, frac, dmax, traj, settle, window = task
    sim = start(N, state, f, springs, frac, dmax)
    s0, n0 = sim.strain, sim.out.steps
    c0 = time.process_time()
    sim.advance_to(s0 + traj, J)
    cpu = time.process_time() - c0
    m = sim.measure(J)
    row = {
        "factor": f,
        "springs": springs,
        "fraction": frac,
        "implicit_used": bool(sim.control.implicit_springs),
        "displacement_limit": float(sim.prm.dmax),
        "traj_steps_per_strain": (sim.out.steps - n0) / traj,
        "traj_cpu_per_strain": cpu / traj,
        "pos": sim.pos[: sim.layout.n_mobile].tolist(),
        "width": sim.layout.width,
        "H_over_a": m["H_over_a"],
        "Pp_bottom_over_Pext": m["Pp_bottom_over_Pext"],
    }
    if window <= 0:
        return row
    sim.advance_to(sim.strain + settle, J)
    samples = {k: [] for k in KEYS}
    overlap = 0.0
    s1 = sim.strain
    for s in np.arange(s1 + 0.02, s1 + window + 1e-9, 0.02):
        sim.advance_to(s, J)
        rec = sim.measure(J)
        overlap = max(overlap, rec["max_overlap"])
        for k in KEYS:
            samples[k].append(rec[k])
    for k in KEYS:
        row[k + "_mean"], row[k + "_stderr"], _ = sheared_layer.block_stats(samples[k])
    row["max_overlap_window"] = overlap
    return row


def accuracy_table(N, f, traj, settle, window, workers):
    state = prepared_state(N)
    tasks = [
        (N, state, f, "explicit", 0.2, 1e-3, traj, 0, 0),  # the reference
        (N, state, f, "explicit", "auto", 1e-3, traj, settle, window),
        (N, state, f, "auto", "auto", 1e-3, traj, settle, window),
        (N, state, f, "implicit", "auto", 5e-4, traj, settle, window),
    ]
    with ProcessPoolExecutor(workers) as pool:
        rows = list(pool.map(accuracy_row, tasks))
    ref, expl = rows[0], rows[1]
    print(f"\naccuracy, N = {N}, f = {f}, J = {J:g}: error after {traj} strain against "
          f"explicit at fraction 0.2; steady means over {window} strain against explicit at "
          "0.8 (sigma)")  # fmt: skip
    for r in rows:
        r["position_error"] = sheared_layer.rms_distance(r["width"], r["pos"], ref["pos"])
        r["H_error"] = r["H_over_a"] - ref["H_over_a"]
        r["Pp_rel_error"] = r["Pp_bottom_over_Pext"] / ref["Pp_bottom_over_Pext"] - 1.0
        sig = []
        if "phi_mean_mean" in r and r is not expl:
            for k in KEYS:
                e = np.hypot(r[k + "_stderr"], expl[k + "_stderr"])
                r[k + "_sigma"] = (r[k + "_mean"] - expl[k + "_mean"]) / e
                sig.append(f"{r[k + '_sigma']:+.1f}")
        scheme = "implicit" if r["implicit_used"] else "explicit"
        print(f"  {r['springs']:>9} ({scheme}, dmax {r['displacement_limit']:.0e}, frac "
              f"{r['fraction']!s:>4}): steps/strain {r['traj_steps_per_strain']:8.0f}, CPU/strain "
              f"{r['traj_cpu_per_strain']:7.1f}, pos {r['position_error']:.1e}, H "
              f"{r['H_error']:+.1e}, Pp0 {r['Pp_rel_error']:+.1e}  {' '.join(sig)}")  # fmt: skip
    if "phi_mean_mean" in expl:
        print("  explicit 0.8 steady: " + ", ".join(
            f"{k} {expl[k + '_mean']:.4g} +- {expl[k + '_stderr']:.2g}" for k in KEYS))  # fmt: skip
    for r in rows:
        r.pop("pos")
    return rows


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--tables", default="cost,accuracy")
    ap.add_argument("--strain", type=float, default=0.02)
    ap.add_argument("--window", type=float, default=1.5)
    ap.add_argument("--workers", type=int, default=2)
    args = ap.parse_args(argv)
    tables = args.tables.split(",")
    name = "stiff_springs_quick.json" if args.quick else "stiff_springs.json"
    path = RESULTS / name
    out = json.loads(path.read_text()) if path.exists() else {}
    t0 = time.perf_counter()
    if "cost" in tables:
        N = 150 if args.quick else 600
        out["cost"] = cost_table(N, 0.005 if args.quick else args.strain, args.workers)
    if "accuracy" in tables:
        traj, settle, window = (0.005, 0.02, 0.1) if args.quick else (0.01, 0.2, args.window)
        out["accuracy"] = accuracy_table(150, 8, traj, settle, window, args.workers)
    out["meta"] = sheared_layer.run_meta(t0, J=J)
    RESULTS.mkdir(exist_ok=True)
    path.write_text(json.dumps(out, indent=1))
    print(f"wrote {path}")


if __name__ == "__main__":
    main()
