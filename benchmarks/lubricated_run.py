"""Cost of the lubricated particle engine per strain unit, beside the drag-only engine (issue 4).

For N = 150 and 600 (box width 66 a * N / 600, as ``particles_throughput.py``) and
J = 1e-3, 1e-2, 1e-1: a layer is prepared (growth, ``--prep`` strain of drag-only shear at J),
then sheared ``--settle`` strain with the engine under test (lubricated or drag-only, auto
stiffness retuning itself) and timed over ``--strain`` strain more: steps per strain unit,
seconds per strain unit, microseconds per particle-step, the mean step, the stiffness and
which bound set the step (contact time ``prm.dt_c`` or the displacement limit). Both engines run
in the same process one after the other (side by side); the machine is shared, so the times
carry its load (the step counts do not).

``--full-run`` then runs the built-in ``particles-dilation`` scene (lubricated: the scene's
default; N = 600, pre-shear 20 + strain 50) end to end through ``ParticleSolver.run`` and
reports its wall and CPU time (the machine is shared: CPU time is the part independent of
the load), split into the pre-shear and the run after the step; ``--full-run --pre P
--post S`` runs a shortened copy (pre-shear P, strain S, same N) and extrapolates
each part linearly in strain to 20 + 50 (said as such in the output).

    python benchmarks/lubricated_run.py [--quick] [--full-run [--scene NAME] [--pre 2 --post 5]]

(``--scene particles-compaction``: ``results/lubricated_full_run_particles-compaction.json``;
``--springs S`` adds ``_S`` to the name.)

Writes ``benchmarks/results/lubricated_run.json`` (the table) and
``benchmarks/results/lubricated_full_run.json``.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import time
from pathlib import Path

import attrs
import numpy as np

import granflow
from granflow.hooks import Hook
from granflow.particles.solver import Simulation

RESULTS = Path(__file__).parent / "results"


def measure(N: int, J: float, lubricated: bool, prep: float, settle: float, strain: float):
    scene = granflow.load_scene(
        "particles-dilation",
        {
            "particles.count": N,
            "particles.width_over_a": 66.0 * N / 600,
            "particles.lubrication": lubricated,
            "protocol.J_initial": J,
            "particles.preshear_strain": prep + settle + strain,
        },
    )
    sim = Simulation(scene)
    t0 = time.perf_counter()
    sim.compress()
    part = sim.part
    sim.part = attrs.evolve(part, lubrication=False)  # the same drag-only preparation
    sim.advance_to(prep, J)
    sim.part = part
    sim.control.contact_time()  # the bound of the engine under test from here on
    sim.advance_to(prep + settle, J)
    t_prep = time.perf_counter() - t0
    steps0, s0 = sim.out.steps, sim.strain
    dtc, n_contact = [], 0
    t0 = time.perf_counter()
    pieces = 10
    for k in range(1, pieces + 1):
        n_before = sim.out.steps
        sim.advance_to(s0 + strain * k / pieces, J)
        dtc.append(sim.prm.dt_c)
        mean_dt = strain / pieces / max(sim.out.steps - n_before, 1)
        n_contact += mean_dt > 0.9 * sim.prm.dt_c
    elapsed = time.perf_counter() - t0
    steps = int(sim.out.steps - steps0)
    return {
        "N": N,
        "J": J,
        "lubricated": lubricated,
        "steps": steps,
        "seconds": elapsed,
        "steps_per_strain": steps / strain,
        "seconds_per_strain": elapsed / strain,
        "us_per_particle_step": elapsed / steps / N * 1e6,
        "mean_dt": strain / steps,
        "contact_time_bound": float(np.median(dtc)),
        "contact_bound_sets_step_share": n_contact / pieces,
        "stiffness": sim.k_n,
        "pairs": int(sim.pairs.shape[0]),
        "H_over_a": sim.H,
        "prepare_seconds": t_prep,
    }


def table(args):
    sizes = [150] if args.quick else [150, 600]
    Js = [1e-3, 1e-2, 1e-1]
    measure(150, 1e-2, True, 0.01, 0.001, 0.001)  # compile outside the timings
    measure(150, 1e-2, False, 0.01, 0.001, 0.001)
    rows = []
    for N in sizes:
        for J in Js:
            pair = []
            for lub in (False, True):
                strain = args.strain * (0.5 if (N >= 600 and J < 5e-3) else 1.0)
                r = measure(N, J, lub, args.prep, args.settle, strain)
                rows.append(r)
                pair.append(r)
                print(
                    f"N={N:4d} J={J:.0e} {'lubricated' if lub else 'drag-only '}: "
                    f"{r['steps_per_strain']:9.0f} steps/strain {r['seconds_per_strain']:8.1f} "
                    f"s/strain {r['us_per_particle_step']:6.2f} us/p-step  dt {r['mean_dt']:.2e} "
                    f"(dt_c {r['contact_time_bound']:.2e}, sets it in "
                    f"{100 * r['contact_bound_sets_step_share']:.0f} %)  k_n {r['stiffness']:.3g}",
                    flush=True,
                )
    print()
    print("    N      J   steps/strain (drag, lub, lub/drag)   s/strain (drag, lub, lub/drag)")
    for N in sizes:
        for J in Js:
            d = next(r for r in rows if r["N"] == N and r["J"] == J and not r["lubricated"])
            w = next(r for r in rows if r["N"] == N and r["J"] == J and r["lubricated"])
            print(
                f"{N:5d} {J:6.0e}   {d['steps_per_strain']:9.0f} {w['steps_per_strain']:9.0f} "
                f"{w['steps_per_strain'] / d['steps_per_strain']:6.2f}     "
                f"{d['seconds_per_strain']:8.1f} {w['seconds_per_strain']:8.1f} "
                f"{w['seconds_per_strain'] / d['seconds_per_strain']:6.1f}"
            )
    meta = {
        "machine": platform.platform(),
        "cpu_count": os.cpu_count(),
        "load_average": os.getloadavg(),
        "prep": args.prep,
        "settle": args.settle,
        "strain": args.strain,
    }
    RESULTS.mkdir(exist_ok=True)
    name = "lubricated_run_quick.json" if args.quick else "lubricated_run.json"
    (RESULTS / name).write_text(json.dumps({"meta": meta, "rows": rows}, indent=1))


class _Clock(Hook):
    """A hook that notes the wall time of the first record (strain 0: the pre-shear done)."""

    def __init__(self):
        self.t0 = time.perf_counter()
        self.c0 = time.process_time()
        self.first = None
        self.first_cpu = None
        self.rows = []

    def start(self, info):
        pass

    def record(self, rec):
        if self.first is None:
            self.first = time.perf_counter()
            self.first_cpu = time.process_time()
        self.rows.append(dict(rec))

    def profile(self, prof):
        pass

    def checkpoint(self, state):
        pass

    def finish(self, status, message=""):
        pass


def full_run(pre: float | None, post: float | None, name: str = "particles-dilation", springs=None):
    from granflow.particles.solver import ParticleSolver

    scene = granflow.load_scene(name, {"engine.springs": springs} if springs else None)
    full_pre, full_post = scene.particles.preshear_strain, scene.protocol.strain
    shortened = pre is not None or post is not None
    if shortened:
        pre = full_pre if pre is None else pre
        post = full_post if post is None else post
        rps = [s for s in scene.protocol.record_profiles_at if s < post] + [post]
        scene = scene.with_overrides(
            {"particles.preshear_strain": pre, "protocol.strain": post,
             "protocol.record_profiles_at": rps}
        )  # fmt: skip
    else:
        pre, post = full_pre, full_post
    clock = _Clock()
    ParticleSolver().run(scene, [clock])
    end, end_cpu = time.perf_counter(), time.process_time()
    t_pre = clock.first - clock.t0  # preparation + pre-shear (+ the record at 0)
    t_post = end - clock.first
    c_pre, c_post = clock.first_cpu - clock.c0, end_cpu - clock.first_cpu
    s = {k: np.array([r[k] for r in clock.rows]) for k in clock.rows[0]}
    i = int(np.argmin(np.abs(s["strain"] - 0.01)))
    row = {
        "scene": name,
        "springs": scene.engine.options.springs,
        "lubrication": scene.particles.lubrication,
        "N": scene.particles.count,
        "preshear_strain": pre,
        "strain": post,
        "seconds": end - clock.t0,
        "seconds_preparation_and_preshear": t_pre,
        "seconds_after_step": t_post,
        "cpu_seconds": end_cpu - clock.c0,
        "cpu_seconds_preparation_and_preshear": c_pre,
        "cpu_seconds_after_step": c_post,
        "H_over_a_0": float(s["H_over_a"][0]),
        "H_over_a_end": float(s["H_over_a"][-1]),
        "Pp_bottom_over_Pext_0": float(s["Pp_bottom_over_Pext"][0]),
        "Pp_bottom_over_Pext_0.01": float(s["Pp_bottom_over_Pext"][i]),
        "max_overlap_after_step": float(np.max(s["max_overlap"][1:])),
        "load_average": os.getloadavg(),
    }
    if shortened:
        # linear in strain for each part (the preparation by growth is counted in the
        # pre-shear part: an overestimate of it)
        row["extrapolated_full_seconds"] = t_pre * full_pre / pre + t_post * full_post / post
        row["extrapolated_full_cpu_seconds"] = c_pre * full_pre / pre + c_post * full_post / post
        row["note"] = (
            f"EXTRAPOLATED from a shortened run (pre-shear {pre}, strain {post}, same N): "
            f"each part scaled linearly in strain to {full_pre:g} + {full_post:g}"
        )
    print(json.dumps(row, indent=1))
    RESULTS.mkdir(exist_ok=True)
    out = "lubricated_full_run" + ("" if name == "particles-dilation" else f"_{name}")
    out += ("" if springs is None else f"_{springs}") + ".json"
    (RESULTS / out).write_text(json.dumps(row, indent=1))
    return row


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="N = 150 only")
    ap.add_argument("--prep", type=float, default=1.0, help="drag-only preparation strain")
    ap.add_argument("--settle", type=float, default=0.2, help="strain before the timing")
    ap.add_argument("--strain", type=float, default=0.1, help="timed strain (halved N=600, J<5e-3)")
    ap.add_argument("--full-run", action="store_true", help="a built-in scene end to end")
    ap.add_argument("--scene", default="particles-dilation", help="the --full-run scene")
    ap.add_argument("--springs", default=None, help="--full-run: engine.springs override")
    ap.add_argument("--pre", type=float, default=None, help="shortened full run: pre-shear")
    ap.add_argument("--post", type=float, default=None, help="shortened full run: strain")
    args = ap.parse_args(argv)
    if args.full_run:
        return full_run(args.pre, args.post, args.scene, args.springs)
    return table(args)


if __name__ == "__main__":
    main()
