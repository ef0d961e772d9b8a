"""Accuracy for steps of the lubricated particle engine's step controls (issue 14, item 1).

For a lubricated layer (N = 150, box 16.5 a, friction 0.5, auto stiffness frozen at the
value the pre-shear reached) at each viscous number J, one common pre-sheared state is made
(growth, 1 strain drag-only at J, 0.3 strain lubricated with the defaults) and every setting
continues from that same state dict (``Simulation.state_dict``/``from_state``):

* ``particles.displacement_limit`` 2e-3, 1e-3 (default), 5e-4;
* ``engine.contact_time_fraction`` "auto" (0.8 lubricated) and half of it (0.4);
* ``engine.springs`` "explicit" (Heun) and "implicit" (ROS2, second order, L-stable).

Per setting: the steps and CPU seconds per strain; the **trajectory error** after
``--traj`` strain (RMS over the mobile disks of the position difference, periodic in x, in
units of a; the height H and the bottom pressure P_p(0)/P_ext) against a reference at a 4x
smaller displacement limit (2.5e-4) and a quarter of the "auto" step fraction (0.2: half of the
grid's 0.4, with which the explicit reference would coincide where the contact bound sets the
step), explicit; then, continuing
the same run, the **steady-state means** of P_p(0)/P_ext, phi and mu = tau/P_ext over
``--window`` strain after ``--settle`` strain, sampled every 0.02 strain, with block-averaged
standard errors (10 blocks) and an integrated autocorrelation time. Single trajectories of a
sheared dense layer decorrelate within ~1 strain, so each window is an independent realisation:
the steady-state error of a setting is its difference from the finest setting of the grid in
units of the combined standard error.

The settings run on ``--workers`` processes (default 2); step counts are machine-independent,
the CPU seconds are per process (``time.process_time``) and only their ratios within one run
mean anything.

    python benchmarks/particles_step_accuracy.py [--quick] [--J 1.5e-3,1.7e-4] [--workers 2]

``--quick`` (~1 minute): J = 1.5e-3 only, two displacement limits, explicit only, 0.005 strain of
trajectory and a 0.1-strain window. Writes ``benchmarks/results/particles_step_accuracy.json``
(``particles_step_accuracy_quick.json``).
"""

from __future__ import annotations

import argparse
import itertools
import json
import os
import platform
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import attrs
import numpy as np
from sheared_layer import block_stats, rms_distance

import granflow
from granflow.particles.solver import Simulation

RESULTS = Path(__file__).parent / "results"
N = 150
WIDTH = 16.5
REFERENCE = ("explicit", 2.5e-4, 0.2)
KEYS = ("Pp_bottom_over_Pext", "phi_mean", "tau_mean_over_Pext")
LABEL = dict(zip(KEYS, ("Pp0", "phi", "mu"), strict=True))


def scene(J, springs="auto", dmax=1e-3, frac="auto"):
    return granflow.load_scene(
        "particles-dilation",
        {
            "particles.count": N,
            "particles.width_over_a": WIDTH,
            "particles.friction": 0.5,
            "protocol.J_initial": J,
            "particles.preshear_strain": 10.0,
            "particles.displacement_limit": dmax,
            "engine.contact_time_fraction": frac,
            "engine.springs": springs,
        },
    )


def prepared_state(J, lubricated_strain=0.3):
    """Growth, 1 strain drag-only at J, then ``lubricated_strain`` with the defaults."""
    sim = Simulation(scene(J, "explicit"))
    sim.compress()
    part = sim.part
    sim.part = attrs.evolve(part, lubrication=False)
    sim.advance_to(1.0, J)
    sim.part = part
    sim.control.contact_time()
    sim.advance_to(1.0 + lubricated_strain, J)
    return sim.state_dict()


def mobile_positions(sim):
    return sim.pos[: sim.layout.n_mobile].copy()


def run_setting(task):
    J, state, springs, dmax, frac, traj, settle, window, steady = task
    sc = scene(J, springs, dmax, frac)
    warm = Simulation.from_state(sc, state)  # compile this scheme's kernels outside the timing
    warm.control.auto = False
    warm.control.contact_time()
    warm.advance_to(warm.strain + 2e-4, J)
    sim = Simulation.from_state(sc, state)
    sim.control.auto = False  # the stiffness of the common state for every setting
    sim.control.contact_time()
    s0, n0 = sim.strain, sim.out.steps
    c0 = time.process_time()
    sim.advance_to(s0 + traj, J)
    cpu = time.process_time() - c0
    steps = int(sim.out.steps - n0)
    m = sim.measure(J)
    row = {
        "J": J,
        "springs": springs,
        "displacement_limit": dmax,
        "contact_time_fraction": frac,
        "implicit_used": bool(sim.control.implicit_springs),
        "stiffness": sim.k_n,
        "contact_time_bound": float(sim.prm.dt_c),
        "traj_steps": steps,
        "traj_steps_per_strain": steps / traj,
        "traj_cpu_per_strain": cpu / traj,
        "pos": mobile_positions(sim).tolist(),
        "width": sim.layout.width,
        "H_over_a": m["H_over_a"],
        "Pp_bottom_over_Pext": m["Pp_bottom_over_Pext"],
    }
    if not steady:
        return row
    sim.advance_to(sim.strain + settle, J)
    n1, c1, s1 = sim.out.steps, time.process_time(), sim.strain
    samples = {k: [] for k in KEYS}
    overlap = 0.0
    for s in np.arange(s1 + 0.02, s1 + window + 1e-9, 0.02):
        sim.advance_to(s, J)
        rec = sim.measure(J)
        overlap = max(overlap, rec["max_overlap"])
        for k in KEYS:
            samples[k].append(rec[k])
    row["steady_steps_per_strain"] = (sim.out.steps - n1) / (sim.strain - s1)
    row["steady_cpu_per_strain"] = (time.process_time() - c1) / (sim.strain - s1)
    for k in KEYS:
        mean, err, tau = block_stats(samples[k])
        row[k + "_mean"], row[k + "_stderr"], row[k + "_tau_samples"] = mean, err, tau
    row["max_overlap_window"] = float(overlap)
    return row


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--J", default="1.5e-3,1.7e-4")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--traj", type=float, default=0.01, help="strain of the trajectory test")
    ap.add_argument("--settle", type=float, default=0.2)
    ap.add_argument("--window", type=float, default=1.5)
    args = ap.parse_args(argv)
    Js = [float(v) for v in args.J.split(",")]
    fracs = ("auto", 0.4)
    dmaxes = {"explicit": (2e-3, 1e-3, 5e-4), "implicit": (4e-3, 2e-3, 1e-3, 5e-4)}
    if args.quick:
        Js, fracs, dmaxes = [1.5e-3], ("auto",), {"explicit": (2e-3, 1e-3)}
        args.traj, args.settle, args.window = 0.005, 0.02, 0.1
    t_start = time.perf_counter()
    with ProcessPoolExecutor(args.workers) as pool:
        states = dict(zip(Js, pool.map(prepared_state, Js), strict=True))
        print(f"states ready after {time.perf_counter() - t_start:.0f} s", flush=True)
        tasks = []
        for J in Js:
            tasks.append((J, states[J], *REFERENCE, args.traj, 0, 0, False))
            for springs, dms in dmaxes.items():
                for dmax in dms:
                    for frac in fracs:
                        tasks.append(
                            (J, states[J], springs, dmax, frac, args.traj, args.settle,
                             args.window, True)
                        )  # fmt: skip
        rows = []
        for r in pool.map(run_setting, tasks):
            rows.append(r)
            print(
                f"J {r['J']:.1e} {r['springs']:8s} dmax {r['displacement_limit']:.1e} "
                f"frac {r['contact_time_fraction']!s:4s}: {r['traj_steps_per_strain']:8.0f} "
                f"steps/strain",
                flush=True,
            )
    RESULTS.mkdir(exist_ok=True)
    raw = RESULTS / f"particles_step_accuracy{'_quick' if args.quick else ''}_raw.json"
    raw.write_text(json.dumps(rows))  # before the report: nothing is lost if it fails
    report(rows, Js, args)
    raw.unlink()
    meta = {
        "machine": platform.platform(),
        "cpu_count": os.cpu_count(),
        "load_average_end": os.getloadavg(),
        "N": N,
        "width_over_a": WIDTH,
        "friction": 0.5,
        "preparation": "growth, 1 strain drag-only at J, 0.3 strain lubricated (defaults)",
        "trajectory_strain": args.traj,
        "settle": args.settle,
        "window": args.window,
        "sample_every": 0.02,
        "reference": dict(zip(("springs", "displacement_limit", "fraction"), REFERENCE)),
        "wall_seconds": time.perf_counter() - t_start,
        "date": time.strftime("%F %T"),
    }
    for r in rows:
        r.pop("pos")
    RESULTS.mkdir(exist_ok=True)
    out = RESULTS / f"particles_step_accuracy{'_quick' if args.quick else ''}.json"
    out.write_text(json.dumps({"meta": meta, "rows": rows}, indent=1))
    print(f"wrote {out}")


def report(rows, Js, args):
    for J in Js:
        here = [r for r in rows if r["J"] == J]
        ref = here[0]
        steady = [r for r in here if "phi_mean_mean" in r]
        finest = min(
            (r for r in steady if r["springs"] == "explicit"),
            key=lambda r: (r["displacement_limit"], str(r["contact_time_fraction"]) != "0.4"),
        )
        default = next(
            r for r in steady
            if (r["springs"], r["displacement_limit"], r["contact_time_fraction"])
            == ("explicit", 1e-3, "auto")
        )  # fmt: skip
        print(f"\nJ = {J:.2e}, k_n = {ref['stiffness']:.3g}, trajectory {args.traj} strain; "
              f"reference {REFERENCE}: {ref['traj_steps_per_strain']:.0f} steps/str")  # fmt: skip
        print(f"{'springs':>8} {'dmax':>7} {'frac':>4} {'steps/str':>9} {'cpu/dflt':>8} "
              f"{'pos rms':>8} {'dH':>9} {'dPp0/Pp0':>9} | steady (vs finest, in sigma): "
              f"Pp0, phi, mu; steps/str")  # fmt: skip
        for r in here[1:]:
            r["pos_rms_error"] = rms_distance(r["width"], np.array(r["pos"]), np.array(ref["pos"]))
            r["H_error"] = r["H_over_a"] - ref["H_over_a"]
            r["Pp_bottom_rel_error"] = r["Pp_bottom_over_Pext"] / ref["Pp_bottom_over_Pext"] - 1
            r["cpu_over_default"] = r["steady_cpu_per_strain"] / default["steady_cpu_per_strain"]
            sig = []
            for k in KEYS:
                d = r[k + "_mean"] - finest[k + "_mean"]
                e = np.hypot(r[k + "_stderr"], finest[k + "_stderr"])
                r[k + "_diff_from_finest"] = d
                r[k + "_diff_over_sigma"] = float(d / e) if e > 0 else 0.0
                sig.append(r[k + "_diff_over_sigma"])
            print(f"{r['springs']:>8} {r['displacement_limit']:7.1e} "
                  f"{r['contact_time_fraction']!s:>4} {r['traj_steps_per_strain']:9.0f} "
                  f"{r['cpu_over_default']:8.2f} {r['pos_rms_error']:8.1e} "
                  f"{r['H_error']:+9.1e} {r['Pp_bottom_rel_error']:+9.1e} | "
                  + " ".join(f"{s:+5.1f}" for s in sig)
                  + f"; {r['steady_steps_per_strain']:.0f}")  # fmt: skip
        print("  steady means (+- block s.e., tau in 0.02-strain samples) per setting:")
        for r in steady:
            print(f"  {r['springs']:>8} {r['displacement_limit']:7.1e} "
                  f"{r['contact_time_fraction']!s:>4} "
                  + "  ".join(f"{LABEL[k]} {r[k + '_mean']:.4g}+-{r[k + '_stderr']:.2g}"
                              f" (tau {r[k + '_tau_samples']:.1f})" for k in KEYS))  # fmt: skip
        for springs in {r["springs"] for r in steady}:
            for frac in {r["contact_time_fraction"] for r in steady}:
                sel = sorted(
                    (r for r in steady if r["springs"] == springs
                     and r["contact_time_fraction"] == frac),
                    key=lambda r: -r["displacement_limit"],
                )  # fmt: skip
                errs = [r["pos_rms_error"] for r in sel]
                ratios = [a / b for a, b in itertools.pairwise(errs) if b > 0]
                print(f"  order ({springs}, frac {frac}): position error ratio on halving dmax "
                      + ", ".join(f"{x:.2f}" for x in ratios))  # fmt: skip
            for dmax in sorted({r["displacement_limit"] for r in steady}):
                sel = {str(r["contact_time_fraction"]): r for r in steady
                       if r["springs"] == springs and r["displacement_limit"] == dmax}  # fmt: skip
                if len(sel) == 2 and sel["0.4"]["pos_rms_error"] > 0:
                    x = sel["auto"]["pos_rms_error"] / sel["0.4"]["pos_rms_error"]
                    print(f"  order ({springs}, dmax {dmax:.0e}): error ratio fraction "
                          f"auto/half {x:.2f}")  # fmt: skip


if __name__ == "__main__":
    main()
