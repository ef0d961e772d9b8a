"""Throughput of the particle engine: time per particle-step and per strain unit.

For N from 150 to 2400 (box width scaled with N, so the layer height stays about 30 a: the
O(N) scaling shows as a flat time per particle-step), with friction on and off, on the
drag-only path (``particles.lubrication = false``; the lubricated path:
``benchmarks/lubricated_run.py``). Each case is prepared (growth,
pre-shear ``--preshear`` strain at ``J = 1.6e-3``, the dilation scene's J_i) and then timed
over ``--strain`` strain at the same J, in one process on one core, side by side.

    python benchmarks/particles_throughput.py [--quick]
    python benchmarks/particles_throughput.py --full-run   # particles-dilation end to end

Writes ``benchmarks/results/particles_throughput.json`` (``particles_full_run.json``).
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import time
from pathlib import Path

import numpy as np

import granflow
from granflow.particles.solver import Simulation

RESULTS = Path(__file__).parent / "results"


def measure(N: int, friction: float, preshear: float, strain: float, J: float = 1.6e-3):
    scene = granflow.load_scene(
        "particles-dilation",
        {
            "particles.count": N,
            "particles.width_over_a": 66.0 * N / 600,
            "particles.friction": friction,
            "protocol.J_initial": J,
        },
    )
    sim = Simulation(scene)
    t0 = time.perf_counter()
    sim.compress()
    sim.advance_to(preshear, J)
    t_prep = time.perf_counter() - t0
    steps0 = sim.out.steps
    t0 = time.perf_counter()
    sim.advance_to(preshear + strain, J)
    elapsed = time.perf_counter() - t0
    steps = sim.out.steps - steps0
    return {
        "N": N,
        "friction": friction,
        "n_total": sim.layout.n_total,
        "pairs": int(sim.pairs.shape[0]),
        "H_over_a": sim.H,
        "steps": int(steps),
        "seconds": elapsed,
        "us_per_particle_step": elapsed / steps / N * 1e6,
        "seconds_per_strain": elapsed / strain,
        "steps_per_strain": steps / strain,
        "stiffness": sim.k_n,
        "prepare_seconds": t_prep,
    }


def full_run():
    """The built-in particles-dilation scene on the drag-only path (N = 600, pre-shear 20,
    strain 50) through ``ParticleSolver.run``: wall and CPU time and the headline
    observables."""
    from granflow.hooks import MemoryHook
    from granflow.particles.solver import ParticleSolver

    scene = granflow.load_scene("particles-dilation", ["particles.lubrication=false"])
    hook = MemoryHook()
    t0, c0 = time.perf_counter(), time.process_time()
    ParticleSolver().run(scene, [hook])
    elapsed, cpu = time.perf_counter() - t0, time.process_time() - c0
    s = hook.series
    i = int(np.argmin(np.abs(s["strain"] - 0.01)))
    row = {
        "scene": "particles-dilation",
        "lubrication": False,
        "seconds": elapsed,
        "cpu_seconds": cpu,
        "H_over_a_0": float(s["H_over_a"][0]),
        "H_over_a_end": float(s["H_over_a"][-1]),
        "Pp_bottom_over_Pext_0": float(s["Pp_bottom_over_Pext"][0]),
        "Pp_bottom_over_Pext_0.01": float(s["Pp_bottom_over_Pext"][i]),
        "max_overlap_after_step": float(np.max(s["max_overlap"][1:])),
    }
    print(json.dumps(row, indent=1))
    RESULTS.mkdir(exist_ok=True)
    (RESULTS / "particles_full_run.json").write_text(json.dumps(row, indent=1))
    return row


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="N up to 600, shorter timing")
    ap.add_argument("--full-run", action="store_true", help="time particles-dilation end to end")
    ap.add_argument("--preshear", type=float, default=0.3)
    ap.add_argument("--strain", type=float, default=0.05)
    args = ap.parse_args(argv)
    if args.full_run:
        return full_run()
    sizes = [150, 300, 600] if args.quick else [150, 300, 600, 1200, 2400]
    strain = args.strain / (2 if args.quick else 1)
    measure(150, 0.5, 0.01, 0.001)  # compile outside the timings
    measure(150, 0.0, 0.01, 0.001)
    rows = []
    for N in sizes:
        for friction in (0.5, 0.0):
            rows.append(measure(N, friction, args.preshear, strain))
            r = rows[-1]
            print(
                f"N={N:5d} mu_p={friction:.1f}  {r['us_per_particle_step']:.3f} us/particle-step"
                f"  {r['seconds_per_strain']:8.2f} s/strain  ({r['steps']} steps,"
                f" {r['pairs']} pairs, k_n={r['stiffness']:.3g})",
                flush=True,
            )
    base = {r["friction"]: r["us_per_particle_step"] for r in rows if r["N"] == sizes[0]}
    print()
    print("    N  mu_p  us/particle-step  ratio to N=150  s/strain  steps/strain")
    for r in rows:
        ratio = r["us_per_particle_step"] / base[r["friction"]]
        print(
            f"{r['N']:5d}  {r['friction']:.1f}   {r['us_per_particle_step']:10.3f}"
            f"        {ratio:8.2f}     {r['seconds_per_strain']:8.2f}  {r['steps_per_strain']:.3g}"
        )
    fr = {r["N"]: r["us_per_particle_step"] for r in rows if r["friction"] == 0.5}
    fl = {r["N"]: r["us_per_particle_step"] for r in rows if r["friction"] == 0.0}
    print("friction cost (mu_p 0.5 / 0):", {N: round(fr[N] / fl[N], 2) for N in fr})
    RESULTS.mkdir(exist_ok=True)
    name = "particles_throughput_quick.json" if args.quick else "particles_throughput.json"
    out = RESULTS / name
    meta = {
        "machine": platform.platform(),
        "python": platform.python_version(),
        "cpu_count": os.cpu_count(),
        "J": 1.6e-3,
        "timed_strain": strain,
        "preshear": args.preshear,
        "date": time.strftime("%Y-%m-%d %H:%M:%S"),
        "note": "one process, one core, drag-only path; numba kernels compiled beforehand",
    }
    out.write_text(json.dumps({"meta": meta, "rows": rows}, indent=1))
    print(f"wrote {out}")
    return rows


if __name__ == "__main__":
    np.seterr(all="raise")
    main()
