"""mu(J) and phi_SS(J) of the drag-only particle engine from steady runs (issue 3).

For each viscous number J and seed: a layer prepared and pre-sheared at J, then sampled every
``SAMPLE`` strain. Per sample, from the contact forces (drag-only: the drag on disk ``i`` is
minus its pair-force sum, :mod:`granflow.particles.wall_stress`):

- ``mu_tot = mu_vir + J``: the shear stress on the top wall by the momentum balance of
  particles and fluid (the depth average of the total stress; the fluid's is exactly
  ``eta_f gammadot`` for the imposed wall velocities, ``J`` in units of ``P_ext`` at unit
  depth ``a``); the engine's ``tau_mean_over_Pext`` from ed7a7e4 on;
- ``mu_vir``: the depth-averaged contact virial ``-(1/(l_x H)) sum r_y F_x / P_ext`` (all
  pairs, wall pairs included; ``Simulation.measure``'s ``tau_virial_over_Pext``, its
  ``tau_mean_over_Pext`` before 0a3b502);
- ``mu_top`` / ``mu_bot``: the horizontal contact force of the mobile disks on the top /
  bottom wall disks per length, over ``P_ext`` (the particles' part of the wall stress only:
  the fluid passes the rest to the disks that slip along the walls; ``mu_top`` is
  ``tau_top_pairs_over_Pext``);
- ``drag_tot``: ``(1/l_x) sum f^D_x / P_ext`` (= ``mu_bot - mu_top``, momentum balance);
- ``drag_mom``: ``(1/(l_x H)) sum y_i f^D_x,i / P_ext`` (= ``mu_vir - mu_top``, exactly);
- the time-averaged horizontal drag density profile ``f^D_x(y) / (P_ext / a)`` in
  ``PROFILE_SLABS`` equal slabs of ``[0, H]``.

Errors: the standard error of a time average is ``s sqrt(2 tau_int / n)`` with ``tau_int`` the
integrated autocorrelation time (Sokal's automatic window ``m >= 5 tau``); seeds are combined
by their mean, with the larger of the propagated error and the seed-to-seed scatter over
sqrt(n_seeds) (wall roughness differs between seeds). The fluid's own viscous stress is not
in any column but ``mu_tot``.

Usage: ``python benchmarks/particles_mu_of_J.py [--quick]`` (default 4.5-8 min on the shared
machine; ``--quick`` ~1.5 min). Prints a table and writes
``benchmarks/results/particles_mu_of_J.json``.
"""

from __future__ import annotations

import argparse
import itertools
import json
import time
from pathlib import Path

import numpy as np

import granflow
from granflow.particles import wall_stress
from granflow.particles.solver import PHASE_RUN, Simulation
from granflow.timeseries import correlation_time

SAMPLE = 0.02  # strain between samples
PROFILE_SLABS = 8
COUNT, WIDTH = 150, 20.0
#: the preparation grows the disks to the scene rheology's phi_SS(J) = phi_c - K J^beta: with
#: K = 0.55 (phi_c = 0.8, beta = 0.44) that is near the engine's measured phi_SS (0.60 at
#: J = 0.1, 0.74 at 1e-2), so that the pre-shear starts near the steady state (with the
#: paper's K = 0.67 the layer at J = 0.1 starts at 0.557 and is still compacting after 40
#: strain: phi and the virial drift by 3-4 standard errors)
PREP_K = 0.55
KEYS = ("phi", "mu_tot", "mu_vir", "mu_top", "mu_bot", "drag_tot", "drag_mom", "max_overlap")

#: J: (seeds, pre-shear strain, sampled strain); the cost per strain grows ~ 1/J
PLAN = {
    1e-4: (2, 0.4, 0.6),
    1e-3: (3, 1.5, 3.0),
    1e-2: (3, 3.0, 20.0),
    3e-2: (3, 3.0, 40.0),
    1e-1: (3, 3.0, 80.0),
}
QUICK_PLAN = {
    1e-4: (1, 0.3, 0.4),
    1e-3: (2, 1.0, 1.5),
    1e-2: (2, 2.0, 4.0),
    3e-2: (2, 2.0, 6.0),
    1e-1: (2, 2.0, 8.0),
}


def time_average(x) -> tuple[float, float, float]:
    """``(mean, standard error, tau_int in samples)`` of a stationary series."""
    x = np.asarray(x, float)
    tau = correlation_time(x)
    return float(x.mean()), float(x.std(ddof=1) * np.sqrt(2.0 * tau / len(x))), tau


def _drift_z(x) -> float:
    h = len(x) // 2
    (m1, e1, _), (m2, e2, _) = time_average(x[:h]), time_average(x[h:])
    return (m2 - m1) / max(np.hypot(e1, e2), 1e-300)


def steady_run(J: float, seed: int, pre: float, run: float, count=COUNT, width=WIDTH) -> dict:
    """Prepare and pre-shear at ``J`` for ``pre``, then sample ``run`` strain: the series."""
    over = {
        "particles.lubrication": False,  # the drag-only engine
        "engine.skin": 0.4,
        "rheology.K": PREP_K,
        "particles.count": count,
        "particles.width_over_a": width,
        "particles.preshear_strain": pre,
        "particles.seed": seed,
        "protocol.J_initial": J,
        "protocol.J_final": J,
    }
    sim = Simulation(granflow.load_scene("particles-dilation", over))
    t0 = time.perf_counter()
    sim.compress()
    sim.advance_to(pre, J)
    sim.start_phase(PHASE_RUN)
    sim.measure(J)  # resets the overlap record
    lay = sim.layout
    rows = []
    prof = []
    steps0 = sim.out.steps
    for s in np.arange(1, round(run / SAMPLE) + 1) * SAMPLE:
        sim.advance_to(s, J)
        rec = sim.measure(J)
        force, fpair = sim.contact_forces()
        w = wall_stress.wall_stresses(
            sim.pos, sim.pairs, fpair, force, lay.n_mobile, lay.top_start, lay.width, sim.H
        )
        rows.append(
            [rec["phi_mean"], w["tau_virial"] * J + J, w["tau_virial"] * J, w["tau_top"] * J,
             w["tau_bottom"] * J, w["drag_total"] * J, w["drag_moment"] * J, rec["max_overlap"]]
        )  # fmt: skip
        edges = np.linspace(0.0, sim.H, PROFILE_SLABS + 1)
        drag = -np.ascontiguousarray(force[: lay.n_mobile])
        prof.append(
            wall_stress.slab_drag_density(sim.pos, drag, lay.n_mobile, lay.width, edges) * J
        )
    a = np.array(rows)
    out = {k: a[:, i] for i, k in enumerate(KEYS)}
    out["profile"] = np.array(prof)
    out["seconds"] = time.perf_counter() - t0
    out["steps"] = float(sim.out.steps - steps0)
    return out


def summarise(runs: list[dict]) -> dict:
    res = {"seeds": len(runs), "seconds": float(sum(r["seconds"] for r in runs))}
    for k in KEYS[:-1]:
        per = [time_average(r[k]) for r in runs]
        means = np.array([p[0] for p in per])
        ses = np.array([p[1] for p in per])
        se_in = float(np.sqrt(np.sum(ses**2)) / len(per))
        se_between = float(means.std(ddof=1) / np.sqrt(len(per))) if len(per) > 1 else 0.0
        res[k] = {
            "mean": float(means.mean()),
            "se": max(se_in, se_between),
            "se_within": se_in,
            "se_between_seeds": se_between,
            "per_seed": means.tolist(),
            "tau_int_samples": [p[2] for p in per],
            # stationarity: second-half minus first-half mean, in units of its standard error
            "drift_z": float(np.mean([_drift_z(r[k]) for r in runs])),
        }
    res["max_overlap"] = float(max(r["max_overlap"].max() for r in runs))
    prof = np.concatenate([r["profile"] for r in runs])
    res["drag_profile"] = {
        "y_over_H": ((np.arange(PROFILE_SLABS) + 0.5) / PROFILE_SLABS).tolist(),
        "mean": prof.mean(axis=0).tolist(),
        "se": [time_average(prof[:, k])[1] / np.sqrt(len(runs)) for k in range(PROFILE_SLABS)],
    }
    return res


def fit_mu(Js, mu, se) -> dict:
    """Weighted fit ``mu = mu_c + (mu_2 - mu_c) / (1 + J_0 / J)`` (grid in log J_0, linear
    least squares in ``mu_c, mu_2``): ``{mu_c, mu_2, J_0, chi2, dof}``."""
    Js, mu, w = np.asarray(Js), np.asarray(mu), 1.0 / np.asarray(se)
    best = None
    for J0 in np.logspace(-5, 1, 601):
        s = 1.0 / (1.0 + J0 / Js)
        A = np.stack([1.0 - s, s], axis=1) * w[:, None]
        coef, *_ = np.linalg.lstsq(A, mu * w, rcond=None)
        chi2 = float(np.sum((A @ coef - mu * w) ** 2))
        if best is None or chi2 < best["chi2"]:
            best = {"mu_c": float(coef[0]), "mu_2": float(coef[1]), "J_0": float(J0),
                    "chi2": chi2, "dof": len(Js) - 3}  # fmt: skip
    return best


def law_fits(Js, results) -> dict:
    """The fit of :func:`fit_mu` to each measure of mu, and (``"law: mu_tot - J"``) to
    ``mu_tot - J``: the scene law's ``mu(J) = mu_c + (mu_2 - mu_c)/(1 + J_0/J) + J
    + 2.5 phi_c sqrt(J)`` (granflow.laws.rheology.PowerLaw) without its 3-D suspension term
    ``2.5 phi_c sqrt(J)``, so that only that entry's ``mu_c, mu_2, J_0`` are the law's
    parameters (with ``2.5 phi_c sqrt(J)`` left out); the others are fits of the form alone."""
    Js = list(Js)
    fits = {}
    for k in ("mu_tot", "mu_top", "mu_vir"):
        fits[k] = fit_mu(Js, [results[J][k]["mean"] for J in Js], [results[J][k]["se"] for J in Js])
    fits["law: mu_tot - J"] = fit_mu(
        Js, [results[J]["mu_tot"]["mean"] - J for J in Js], [results[J]["mu_tot"]["se"] for J in Js]
    )
    return fits


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--quick", action="store_true", help="shorter runs, fewer seeds (~1 min)")
    ap.add_argument("--long", type=float, default=1.0, help="sampled strain x this factor")
    ap.add_argument("--seeds", type=int, default=0, help="seeds per J (default: the plan's)")
    ap.add_argument("--count", type=int, default=COUNT, help="mobile disks")
    ap.add_argument("--width", type=float, default=WIDTH, help="box width l_x / a")
    args = ap.parse_args(argv)
    plan = QUICK_PLAN if args.quick else PLAN
    plan = {J: (args.seeds or n, pre, run * args.long) for J, (n, pre, run) in plan.items()}
    results = {}
    for J, (n_seeds, pre, run) in plan.items():
        runs = [
            steady_run(J, seed, pre, run, args.count, args.width) for seed in range(1, n_seeds + 1)
        ]
        results[J] = summarise(runs)
        results[J]["plan"] = {"seeds": n_seeds, "preshear": pre, "sampled_strain": run}
        print(f"J={J:.0e} done in {results[J]['seconds']:.0f} s", flush=True)

    def fmt(d):
        return f"{d['mean']:7.4f} ± {d['se']:.4f}"

    print(f"\nN = {args.count}, l_x = {args.width} a, sample every {SAMPLE} strain", end="")
    print("; mean ± standard error")
    head = ["J", "phi_SS", "mu_tot", "mu_vir", "mu_top", "mu_bot", "drag_tot", "drag_mom", "max ov"]
    print("  ".join(f"{h:>16}" for h in head))
    for J, r in results.items():
        cells = [f"{J:16.0e}"] + [f"{fmt(r[k]):>16}" for k in KEYS[:-1]]
        cells.append(f"{r['max_overlap']:16.4f}")
        print("  ".join(cells))
    print("\nneighbouring J: difference / combined standard error")
    Js = list(results)
    comps = []
    for a, b in itertools.pairwise(Js):
        row = {"J_low": a, "J_high": b}
        for k in ("phi", "mu_tot", "mu_vir", "mu_top", "mu_bot"):
            ra, rb = results[a][k], results[b][k]
            d = rb["mean"] - ra["mean"]
            row[k] = {"diff": d, "z": d / np.hypot(ra["se"], rb["se"])}
        comps.append(row)
        print(
            f"{a:.0e} -> {b:.0e}: "
            + "  ".join(f"{k} {row[k]['diff']:+.4f} ({row[k]['z']:+.1f} se)" for k in row
                        if k not in ("J_low", "J_high"))
        )  # fmt: skip
    print("\nstationarity: (second half - first half) / se, averaged over seeds")
    for J, r in results.items():
        print(f"{J:8.0e} " + "  ".join(f"{k} {r[k]['drift_z']:+.1f}" for k in KEYS[:-1]))
    print("\ndrag density f_x(y) / (P_ext / a), slabs of y/H (bottom to top)")
    for J, r in results.items():
        p = r["drag_profile"]
        print(f"{J:8.0e} " + " ".join(f"{m:+.4f}" for m in p["mean"]))
    name = "particles_mu_of_J" + ("_quick" if args.quick else "")
    name += f"_long{args.long:g}" if args.long != 1.0 else ""
    if (args.count, args.width) != (COUNT, WIDTH):
        name += f"_N{args.count}_w{args.width:g}"
    out = Path(__file__).parent / "results" / f"{name}.json"
    fits = law_fits(Js, results)
    for k, f in fits.items():
        print(f"fit {k}: mu_c {f['mu_c']:.3f}  mu_2 {f['mu_2']:.3f}  J_0 {f['J_0']:.3g}  "
              f"chi2 {f['chi2']:.2f} ({f['dof']} dof)")  # fmt: skip
    out.parent.mkdir(exist_ok=True)
    payload = {
        "count": args.count,
        "width_over_a": args.width,
        "preparation_rheology_K": PREP_K,
        "sample_strain": SAMPLE,
        "quick": args.quick,
        "long": args.long,
        "results": {f"{J:.0e}": r for J, r in results.items()},
        "neighbours": comps,
        "fits": fits,  # "law: mu_tot - J" holds the law's parameters
    }
    out.write_text(json.dumps(payload, indent=1))
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
