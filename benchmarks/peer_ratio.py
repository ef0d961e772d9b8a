"""granflow's cost per particle and strain against the C++ peer (LF_DEM), issue 14 item 1.

The peer's numbers were measured on another machine (2-D lubricated frictional monolayer,
N = 500, rate-controlled, overlaps under 2 %, CPU seconds): 0.104 CPU s per particle and
strain at phi 0.77 (J ~ 1.5e-3 in granflow's convention, 7 800-8 000 steps per strain) and
0.23 at phi 0.80 (J ~ 1.7e-4, 17 000-18 000 steps per strain). On that machine granflow's
``benchmarks/lubricated_run.py --quick`` row N = 150, J = 1e-3 (lubricated) took 15.2 s per
strain, with the code of commit ``3c8ed195`` (:data:`CALIBRATION_COMMIT`).

So the machine factor is measured here, in the same run: that commit's own ``measure`` on that
row (a git worktree of the commit, in a subprocess), whose s/strain on this machine gives
``factor = 15.2 / t_here`` (the step count must match the one measured there, 14 200, to
show that it is the same computation). Then the present code at N = 600, J = 1.5e-3 and
1.7e-4 (box 66 a, friction 0.5, lubricated, the auto stiffness at max_overlap 2 %; grown,
``--prep`` strain drag-only at J, ``--settle`` strain lubricated, timed over ``--strain``),
with the default ``engine.springs = "auto"`` and with the springs forced implicit: steps per
strain (machine-independent), CPU s per strain, and

    ratio = CPU s per strain * factor / N / peer's CPU s per particle and strain

(target: 0.5). The calibration row is timed here in CPU seconds (the 15.2 s were measured on
a 2-core machine shared by two runs, where wall and CPU time agree; here the machine may carry
more load, which inflates wall time only).

    python benchmarks/peer_ratio.py [--quick]   # --quick: N = 150, shorter; the factor alone

Writes ``benchmarks/results/peer_ratio.json`` (``peer_ratio_quick.json``).
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import sheared_layer

import granflow
from granflow.particles.solver import Simulation

HERE = Path(__file__).resolve().parent
RESULTS = HERE / "results"
CALIBRATION_COMMIT = "3c8ed195"
PEER_MACHINE_SECONDS = 15.2  # lubricated_run.py --quick, N = 150, J = 1e-3, on the peer's machine
PEER_MACHINE_STEPS = 14_200
PEER = {1.5e-3: (0.104, (7_800, 8_000)), 1.7e-4: (0.23, (17_000, 18_000))}

_CALIBRATE = """
import json, sys, time
time.perf_counter = time.process_time  # the row's seconds in CPU time
sys.path.insert(0, {bench!r})
from lubricated_run import measure
measure(150, 1e-2, True, 0.01, 0.001, 0.001)  # compile outside the timing
r = measure(150, 1e-3, True, 1.0, 0.2, 0.1)
print("RESULT" + json.dumps(r))
"""


def calibrate() -> dict:
    """The calibration row with the code of :data:`CALIBRATION_COMMIT`, on this machine."""
    repo = HERE.parent
    with tempfile.TemporaryDirectory() as tmp:
        wt = Path(tmp) / "calibration"
        subprocess.run(["git", "-C", str(repo), "worktree", "add", "-q", "--detach", str(wt),
                        CALIBRATION_COMMIT], check=True)  # fmt: skip
        try:
            env = {**os.environ, "PYTHONPATH": str(wt), "OMP_NUM_THREADS": "1",
                   "NUMBA_CACHE_DIR": str(Path(tmp) / "numba")}  # fmt: skip
            code = _CALIBRATE.format(bench=str(wt / "benchmarks"))
            out = subprocess.run([sys.executable, "-c", code], env=env, cwd=tmp,
                                 capture_output=True, text=True, check=True)  # fmt: skip
        finally:
            subprocess.run(["git", "-C", str(repo), "worktree", "remove", "--force", str(wt)],
                           check=False)  # fmt: skip
    line = next(v for v in out.stdout.splitlines() if v.startswith("RESULT"))
    r = json.loads(line[len("RESULT") :])
    return {
        "commit": CALIBRATION_COMMIT,
        "steps_per_strain": r["steps_per_strain"],
        "cpu_seconds_per_strain": r["seconds_per_strain"],
        "peer_machine_seconds_per_strain": PEER_MACHINE_SECONDS,
        "factor": PEER_MACHINE_SECONDS / r["seconds_per_strain"],
    }


def scene(N, J, springs):
    return granflow.load_scene(
        "particles-dilation",
        {
            "particles.count": N,
            "particles.width_over_a": 66.0 * N / 600,
            "particles.friction": 0.5,
            "particles.lubrication": True,
            "particles.max_overlap": 0.02,
            "protocol.J_initial": J,
            "particles.preshear_strain": 10.0,
            "engine.springs": springs,
        },
    )


def prepared(N, J, prep, settle):
    return sheared_layer.prepared_state(scene(N, J, "auto"), J, prep, settle)


def timed(N, J, springs, state, strain):
    sim = Simulation.from_state(scene(N, J, springs), state)
    sim.control.contact_time()
    sim.advance_to(sim.strain + 2e-3, J)  # compile, settle the step
    sim.measure(J)  # (starts the largest-overlap record afresh)
    s0, n0, ov = sim.strain, sim.out.steps, 0.0
    c0, w0 = time.process_time(), time.perf_counter()
    pieces = 10
    implicit = 0
    for k in range(1, pieces + 1):
        sim.advance_to(s0 + strain * k / pieces, J)
        ov = max(ov, sim.measure(J)["max_overlap"])
        implicit += bool(sim.control.implicit_springs)
    cpu, wall = time.process_time() - c0, time.perf_counter() - w0
    steps = int(sim.out.steps - n0)
    return {
        "N": N,
        "J": J,
        "springs": springs,
        "implicit_share": implicit / pieces,
        "displacement_limit": float(sim.prm.dmax),
        "stiffness": float(sim.k_n),
        "steps_per_strain": steps / strain,
        "cpu_per_strain": cpu / strain,
        "wall_per_strain": wall / strain,
        "us_per_particle_step_cpu": cpu / steps / N * 1e6,
        "max_overlap": ov,
    }


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--prep", type=float, default=1.0)
    ap.add_argument("--settle", type=float, default=0.3)
    ap.add_argument("--strain", type=float, default=0.05)
    ap.add_argument("--J", default="1.5e-3,1.7e-4")
    args = ap.parse_args(argv)
    N = 150 if args.quick else 600
    if args.quick:
        args.settle, args.strain = 0.05, 0.01
    t0 = time.perf_counter()
    cal = calibrate()
    print(f"calibration (commit {cal['commit']}, N = 150, J = 1e-3): "
          f"{cal['steps_per_strain']:.0f} steps/strain (peer machine {PEER_MACHINE_STEPS}), "
          f"{cal['cpu_seconds_per_strain']:.2f} CPU s/strain here, {PEER_MACHINE_SECONDS} there: "
          f"factor {cal['factor']:.2f}", flush=True)  # fmt: skip
    rows = []
    for J in (float(v) for v in args.J.split(",")):
        state = prepared(N, J, args.prep, args.settle)
        peer_cost, peer_steps = PEER[min(PEER, key=lambda j: abs(j - J))]
        for springs in ("auto", "implicit", "explicit"):
            if springs == "explicit" and J < 1e-3:
                continue  # (the contact bound: 57 600 steps per strain at N = 150)
            r = timed(N, J, springs, state, args.strain)
            r["peer_cpu_per_particle_strain"] = peer_cost
            r["peer_steps_per_strain"] = list(peer_steps)
            r["cpu_per_particle_strain_peer_machine"] = r["cpu_per_strain"] * cal["factor"] / N
            r["ratio_to_peer"] = r["cpu_per_particle_strain_peer_machine"] / peer_cost
            r["step_ratio_to_peer"] = r["steps_per_strain"] / (sum(peer_steps) / 2)
            rows.append(r)
            print(f"N {N} J {J:.1e} {springs:>8} (implicit {r['implicit_share']:.0%}, dmax "
                  f"{r['displacement_limit']:.0e}): {r['steps_per_strain']:7.0f} steps/strain "
                  f"({r['step_ratio_to_peer']:.2f}x peer), CPU {r['cpu_per_strain']:6.1f} "
                  f"s/strain, {r['us_per_particle_step_cpu']:.2f} us/p-step, max overlap "
                  f"{r['max_overlap']:.3f}: {r['ratio_to_peer']:.2f}x the peer",
                  flush=True)  # fmt: skip
    out = {
        "calibration": cal,
        "rows": rows,
        "meta": sheared_layer.run_meta(t0, prep=args.prep, settle=args.settle, strain=args.strain),
    }
    RESULTS.mkdir(exist_ok=True)
    path = RESULTS / ("peer_ratio_quick.json" if args.quick else "peer_ratio.json")
    path.write_text(json.dumps(out, indent=1))
    print(f"wrote {path}")


if __name__ == "__main__":
    main()
