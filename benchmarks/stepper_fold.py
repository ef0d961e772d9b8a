"""Drag-only kernel speed before/after a change of granflow/particles/stepper.py, side by side.

The stepper module of ``--old`` (a git revision) is loaded from ``git show`` as a separate
module and both kernels advance copies of the same prepared state (particles-dilation at
``J = 1.6e-3``, as ``particles_throughput.py --quick``), interleaved, ``--rounds`` times; the
fastest round of each is kept (the machine is shared: the minimum is the least disturbed).
Checks that both give the same trajectory bit-for-bit.

    python benchmarks/stepper_fold.py --old 738e35b

Writes ``benchmarks/results/stepper_fold.json``.
"""

from __future__ import annotations

import argparse
import importlib.util
import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

import granflow
from granflow.particles import stepper
from granflow.particles.solver import Simulation

ROOT = Path(__file__).resolve().parent.parent
RESULTS = Path(__file__).parent / "results"


def load_old(rev: str):
    src = subprocess.run(
        ["git", "show", f"{rev}:granflow/particles/stepper.py"],
        cwd=ROOT, check=True, capture_output=True, text=True,
    ).stdout  # fmt: skip
    path = Path(tempfile.mkdtemp()) / "stepper_old.py"
    path.write_text(src)
    spec = importlib.util.spec_from_file_location("stepper_old", path)
    mod = importlib.util.module_from_spec(spec)
    sys.modules["stepper_old"] = mod
    spec.loader.exec_module(mod)
    return mod


def run(sim, kernel, goal, J):
    """``Simulation.advance_to`` with the given drag-only kernel."""
    sim.prm.P_ext = 1.0 / J
    sim.prm.shear = 1.0
    sim.prm.dmax = sim.part.displacement_limit
    while sim.out.strain < goal:
        sim.call_kernel(kernel, goal)
        sim.control.retune(float(sim.out.overlap))
        if sim.out.status in (stepper.STATUS_REBUILD, stepper.STATUS_OVERLAP):
            sim.rebuild()


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--old", default="HEAD", help="git revision of the old stepper.py")
    ap.add_argument("--rounds", type=int, default=6)
    ap.add_argument("--strain", type=float, default=0.03)
    args = ap.parse_args(argv)
    old = load_old(args.old)
    J = 1.6e-3
    rows = []
    print(f"{'N':>5} {'mu_p':>5} {'old us/p-step':>14} {'new us/p-step':>14} {'new/old':>8}")
    for N, fr in ((150, 0.5), (600, 0.5), (600, 0.0)):
        scene = granflow.load_scene(
            "particles-dilation",
            {"particles.count": N, "particles.width_over_a": 66.0 * N / 600,
             "particles.friction": fr, "protocol.J_initial": J},
        )  # fmt: skip
        base = Simulation(scene)
        base.compress()
        base.advance_to(0.3, J)
        times = {"old": [], "new": []}
        for rnd in range(args.rounds):
            order = [("old", old.advance), ("new", stepper.advance)]
            done = {}
            for tag, kernel in order if rnd % 2 == 0 else order[::-1]:
                sim = Simulation.from_state(scene, base.state_dict())
                run(sim, kernel, sim.strain + 1e-6, J)  # compile / warm up
                s0, t0 = sim.out.steps, time.perf_counter()
                run(sim, kernel, base.strain + args.strain, J)
                el = time.perf_counter() - t0
                times[tag].append(el / (sim.out.steps - s0) / N * 1e6)
                done[tag] = sim
            same = np.array_equal(done["old"].pos, done["new"].pos) and np.array_equal(
                done["old"].xi, done["new"].xi
            )
            if not same:
                raise SystemExit("old and new kernels differ: not a pure refactoring")
        best = {k: min(v) for k, v in times.items()}
        rows.append({"N": N, "friction": fr, **{f"{k}_us": v for k, v in best.items()},
                     "ratio": best["new"] / best["old"], "rounds": times})  # fmt: skip
        print(f"{N:5d} {fr:5.2f} {best['old']:14.4f} {best['new']:14.4f} "
              f"{best['new'] / best['old']:8.3f}")  # fmt: skip
    RESULTS.mkdir(exist_ok=True)
    out = {"old": args.old, "J": J, "strain": args.strain, "bit_for_bit": True, "rows": rows}
    (RESULTS / "stepper_fold.json").write_text(json.dumps(out, indent=1))


if __name__ == "__main__":
    main()
