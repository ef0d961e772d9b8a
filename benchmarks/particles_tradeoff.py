"""Accuracy against cost of the particle engine's numerical choices.

For the overlap bound of the "auto" stiffness (2 %, 1 %), the displacement limit (1e-3,
halved), N and lubrication (off: the drag-only baseline; on: the scenes' default, issue 4),
measure side by side in one process: the steady area fraction phi_SS at
J = 1e-2 and 1e-1 (time average over ``--sample`` strain after ``--preshear``, with a block
standard error), and after a dilation step J 1e-2 -> 1e-1 the bottom pressure P_p(0)/P_ext at
strain 0.01 and H/a at strain 1; and the wall time of each. The question each row answers:
does the choice move the physics by more than its noise, and what does it cost?

    python benchmarks/particles_tradeoff.py [--quick]

Writes ``benchmarks/results/particles_tradeoff.json``.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np

import granflow
from granflow.hooks import MemoryHook
from granflow.particles.solver import ParticleSolver, Simulation

RESULTS = Path(__file__).parent / "results"


def scene(N, over):
    base = {
        "particles.count": N,
        "particles.width_over_a": 20.0 * N / 150,
        "protocol.J_initial": 1e-2,
        "protocol.J_final": 0.1,
        "protocol.strain": 1.0,
        "protocol.record_profiles_at": [0.0, 0.01, 1.0],
        "particles.preshear_strain": 2.0,
        "particles.lubrication": False,
    }
    base.update(over)
    return granflow.load_scene("particles-dilation", base)


def steady_phi(sc, J, preshear, sample):
    sim = Simulation(sc.with_overrides({"protocol.J_initial": J}))
    sim.compress()
    sim.advance_to(preshear, J)
    phis = []
    for s in np.arange(preshear + 0.05, preshear + sample + 1e-9, 0.05):
        sim.advance_to(s, J)
        phis.append(sim.measure(J)["phi_mean"])
    x = np.array(phis)
    blocks = x[: len(x) // 5 * 5].reshape(5, -1).mean(axis=1)
    return float(x.mean()), float(blocks.std(ddof=1) / np.sqrt(5))


def step_run(sc):
    h = MemoryHook()
    ParticleSolver().run(sc, [h])
    s = h.series
    i = int(np.argmin(np.abs(s["strain"] - 0.01)))
    return float(s["Pp_bottom_over_Pext"][i]), float(s["H_over_a"][-1]), float(s["H_over_a"][0])


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true")
    args = ap.parse_args(argv)
    N = 100 if args.quick else 150
    preshear, sample = (1.5, 1.5) if args.quick else (3.0, 3.0)
    cases = {
        "baseline (bound 2%, dmax 1e-3)": {},
        "bound 1% (stiffer)": {"particles.max_overlap": 0.01},
        "dmax 5e-4 (halved)": {"particles.displacement_limit": 5e-4},
        f"N x2 ({2 * N}, box 2x wider)": {
            "particles.count": 2 * N,
            "particles.width_over_a": 2 * 20.0 * N / 150,
        },
        "lubricated (bound 2%, dmax 1e-3)": {"particles.lubrication": True},
        "lubricated, dmax 5e-4 (halved)": {
            "particles.lubrication": True,
            "particles.displacement_limit": 5e-4,
        },
    }
    rows = []
    for name, over in cases.items():
        sc = scene(N, over)
        t0 = time.perf_counter()
        phi2, e2 = steady_phi(sc, 1e-2, preshear, sample)
        phi1, e1 = steady_phi(sc, 1e-1, preshear, sample)
        t_steady = time.perf_counter() - t0
        t0 = time.perf_counter()
        p001, H1, H0 = step_run(sc)
        t_step = time.perf_counter() - t0
        rows.append(
            {
                "case": name,
                "overrides": over,
                "phi_ss_J1e-2": phi2,
                "phi_ss_J1e-2_stderr": e2,
                "phi_ss_J1e-1": phi1,
                "phi_ss_J1e-1_stderr": e1,
                "Pp_bottom_over_Pext_at_0.01": p001,
                "H_over_a_at_0": H0,
                "H_over_a_at_1": H1,
                "seconds_steady": t_steady,
                "seconds_step": t_step,
            }
        )
        r = rows[-1]
        print(
            f"{name:32s} phi_SS(1e-2) {phi2:.4f}+-{e2:.4f}  phi_SS(1e-1) {phi1:.4f}+-{e1:.4f}"
            f"  Pp(0)/Pext@0.01 {p001:6.2f}  H {H0:.2f}->{H1:.2f}"
            f"  [{t_steady:6.1f} s steady, {t_step:6.1f} s step]",
            flush=True,
        )
    base = rows[0]
    print("\nchanges against the baseline (in units of the combined standard error):")
    for r in rows[1:]:
        d2 = (r["phi_ss_J1e-2"] - base["phi_ss_J1e-2"]) / np.hypot(
            r["phi_ss_J1e-2_stderr"], base["phi_ss_J1e-2_stderr"]
        )
        d1 = (r["phi_ss_J1e-1"] - base["phi_ss_J1e-1"]) / np.hypot(
            r["phi_ss_J1e-1_stderr"], base["phi_ss_J1e-1_stderr"]
        )
        cost = (r["seconds_steady"] + r["seconds_step"]) / (
            base["seconds_steady"] + base["seconds_step"]
        )
        print(f"  {r['case']:32s} dphi(1e-2) {d2:+.1f} sigma, dphi(1e-1) {d1:+.1f} sigma,"
              f" cost x{cost:.2f}")  # fmt: skip
    RESULTS.mkdir(exist_ok=True)
    name = "particles_tradeoff_quick.json" if args.quick else "particles_tradeoff.json"
    out = RESULTS / name
    meta = {"N": N, "preshear": preshear, "sample": sample, "date": time.strftime("%F %T")}
    out.write_text(json.dumps({"meta": meta, "rows": rows}, indent=1))
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
