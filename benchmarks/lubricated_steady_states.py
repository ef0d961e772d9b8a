"""Steady states of the lubricated particle engine at J = 1e-3, 1e-2, 1e-1 (issue 4).

For each viscous number J and seed (realisation: the seed sets the packing and the frozen wall
roughness) a layer is prepared at J (disk growth between fixed walls, drag only, identical for
both engines; at J = 0.1 nearer the steady state, :data:`PREP_PHI`), pre-sheared at J until
its height ``H`` is stationary, then sampled every ``SAMPLE`` strain. The same seeds and N are
run with lubrication (``particles.lubrication = true``, the paper's model) and drag only
(``false``) so that the effect of lubrication shows.

Pre-shear: at least ``pre_min`` strain, then extended by ``pre_min / 2`` until the mean ``H``
of the last ``pre_min / 2`` strain differs from that of the ``pre_min / 2`` before it by less
than half the standard deviation of ``H`` over both (a trend, not a fluctuation; the layers
are prepared near the scene's ``phi_SS(J)``, which is close to the lubricated one), at most
``pre_max``. The length used is in the JSON; the drift of ``H`` inside the sampled window
(second half minus first half, in standard errors) is reported as a stationarity check.

Per sample (:meth:`Simulation.measure`, engine units, ``P_ext = 1/J``):

- ``phi``: ``N pi a^2 / (l_x H)`` of the mobile disks;
- ``Pp``: depth-averaged particle pressure (contact virial plus, with lubrication, the
  Jeffrey pair stresslets) over ``P_ext``: ~1 in a steady state (no mean vertical drag);
- ``Ptop``: the method-of-planes pressure just below the top wall (contact + lubrication
  forces across the line) over ``P_ext``: 1 on average if the wall is in balance;
- ``mu_vir``: depth-averaged particle shear stress (same stresslets) over ``P_ext``
  (``tau_virial_over_Pext``); ``mu_tot = mu_vir + J``: the total shear stress, uniform across
  the layer, hence the stress on the top wall (particles + the fluid's ``eta_f gammadot``;
  what ``Simulation.measure`` reports as ``tau_mean_over_Pext`` since ed7a7e4);
  ``mu_top`` / ``mu_bot``: the horizontal contact + lubrication force of the mobile disks on
  the top / bottom wall disks per length over ``P_ext`` (``tau_top_pairs_over_Pext``,
  ``tau_bottom_over_Pext``; they miss what the fluid passes to the layers next to the walls).

Errors: block means over ``block`` strain, pooled over the seeds: ``se = sd(block means) /
sqrt(n_blocks)`` (a block of 2-10 strain is longer than the correlation strain of ``H``, which
has slow metastable excursions); the seed-to-seed scatter ``sd(seed means)/sqrt(n_seeds)`` is
reported too and the larger is used. Sokal's automatic-window error of each seed's series is
reported for comparison only (it underestimates on short runs).

Fit: ``phi_SS = phi_c - K J^beta`` by weighted least squares (``scipy.optimize.curve_fit``,
absolute sigma). With 3 points and 3 parameters the fit interpolates (no degree of freedom;
``beta = log10(d2/d1)`` with ``d1 = phi(1e-3) - phi(1e-2)``, ``d2 = phi(1e-2) - phi(1e-1)``);
its errors are the linear propagation and, because ``beta`` is a log of a ratio of
differences, a Monte Carlo over the phi errors (16/50/84 percentiles). Also fits with ``phi_c``
fixed (the scene's/paper's 0.80 and the drag-only 3-parameter value): 2 parameters, 1 dof.

Usage: ``python benchmarks/lubricated_steady_states.py [--quick | --full] [--engine E]``
(default ~20-25 min of CPU on a shared 2-core machine; ``--quick`` ~3 min; ``--full`` ~1.5 h;
``--engine drag_only`` or ``lubricated`` reruns one engine, keeping the other's results;
``--J 1e-3 --long 2`` one J with 2x longer runs and blocks, to its own JSON, as a check).
Prints a table and writes ``benchmarks/results/lubricated_steady_states[_quick|_full].json``.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np
from scipy.optimize import curve_fit

import granflow
from granflow.particles.solver import PHASE_RUN, Simulation
from granflow.timeseries import correlation_time

SAMPLE = 0.05  # strain between samples
COUNT, WIDTH = 150, 20.0
PHI_C_PAPER = 0.80  # the scene's reference rheology (paper: K = 0.67, beta = 0.44)
K_PAPER, BETA_PAPER = 0.67, 0.44
#: the preparation's area fraction (the scene's ``phi_SS(J_initial)`` through ``rheology.K`` at
#: its ``phi_c = 0.80``, ``beta = 0.44``) where the scene's own (0.557 at J = 0.1) is far from
#: the steady state: a first run compacted 41.4 -> 39.7 a over 40 strain at J = 0.1. At 1e-2 and
#: 1e-3 the freed layer collapses within 0.1 strain to ~0.72 / ~0.78 whatever the preparation
#: (probed 0.73-0.77 at 1e-3) and the pre-shear takes it from there.
PREP_PHI = {1e-1: 0.585}
KEYS = ("phi", "H", "Pp", "Ptop", "mu_vir", "mu_tot", "mu_top", "mu_bot")

#: J: (seeds, pre_min, pre_max, sampled strain, block strain). Lubricated cost per strain at
#: N = 150 (one core of a loaded machine): ~2 s at 1e-1, ~7 s at 1e-2, ~22 s at 1e-3.
PLAN = {
    1e-1: (3, 4.0, 10.0, 30.0, 5.0),
    1e-2: (2, 4.0, 10.0, 20.0, 5.0),
    1e-3: (2, 2.0, 4.0, 8.0, 2.0),
}
QUICK_PLAN = {
    1e-1: (1, 2.0, 4.0, 6.0, 2.0),
    1e-2: (1, 2.0, 4.0, 4.0, 2.0),
    1e-3: (1, 1.0, 2.0, 2.0, 1.0),
}
#: the drag-only runs are ~25x cheaper per strain: their pre-shear cap and sampled strain are
#: this many times longer (same seeds, N, blocks); at J = 0.1 they compact slowly
DRAG_LONGER = 3.0
FULL_PLAN = {
    1e-1: (4, 5.0, 15.0, 60.0, 10.0),
    1e-2: (4, 5.0, 15.0, 40.0, 10.0),
    1e-3: (3, 3.0, 8.0, 20.0, 5.0),
}


def make_sim(J: float, seed: int, lubrication: bool) -> Simulation:
    over = {
        "particles.lubrication": lubrication,
        "particles.count": COUNT,
        "particles.width_over_a": WIDTH,
        "particles.seed": seed,
        "protocol.J_initial": J,
        "protocol.J_final": J,
    }
    if J in PREP_PHI:
        over["rheology.K"] = (PHI_C_PAPER - PREP_PHI[J]) / J**BETA_PAPER
    return Simulation(granflow.load_scene("particles-dilation", over))


def sample(sim: Simulation, J: float) -> list[float]:
    """One row of :data:`KEYS` at the current state."""
    rec = sim.measure(J)
    vir = rec["tau_virial_over_Pext"]
    return [
        rec["phi_mean"], rec["H_over_a"], rec["Pp_mean_over_Pext"], rec["Pp_top_over_Pext"],
        vir, vir + J, rec["tau_top_pairs_over_Pext"], rec["tau_bottom_over_Pext"],
    ]  # fmt: skip


def steady_run(J: float, seed: int, lubrication: bool, pre_min, pre_max, run) -> dict:
    """Prepare, pre-shear until ``H`` is stationary, sample ``run`` strain: the series."""
    sim = make_sim(J, seed, lubrication)
    t0 = time.perf_counter()
    sim.compress()
    H_pre = []
    chunk = pre_min / 2
    s = 0.0
    pre = pre_min
    while True:
        s += SAMPLE
        sim.advance_to(s, J)
        H_pre.append(sim.H)
        if s >= pre - 1e-9:
            n = round(chunk / SAMPLE)
            a, b = np.array(H_pre[-2 * n : -n]), np.array(H_pre[-n:])
            sd = np.std(np.concatenate([a, b]))
            if abs(b.mean() - a.mean()) < 0.5 * sd or pre >= pre_max - 1e-9:
                break
            pre += chunk
    sim.start_phase(PHASE_RUN)
    sim.measure(J)  # resets the overlap record
    rows, overlap = [], 0.0
    steps0 = sim.out.steps
    for s in np.arange(1, round(run / SAMPLE) + 1) * SAMPLE:
        sim.advance_to(s, J)
        overlap = max(overlap, float(sim.control.tune.record_max))
        rows.append(sample(sim, J))
    a = np.array(rows)
    out = {k: a[:, i] for i, k in enumerate(KEYS)}
    out["H_preshear"] = np.array(H_pre)
    out["preshear"] = pre
    out["max_overlap"] = overlap
    out["seconds"] = time.perf_counter() - t0
    out["steps_per_strain"] = float(sim.out.steps - steps0) / run
    return out


def summarise(runs: list[dict], block: float) -> dict:
    nb = round(block / SAMPLE)
    res = {
        "seeds": len(runs),
        "seconds": float(sum(r["seconds"] for r in runs)),
        "preshear": [r["preshear"] for r in runs],
        "max_overlap": float(max(r["max_overlap"] for r in runs)),
        "steps_per_strain": float(np.mean([r["steps_per_strain"] for r in runs])),
    }
    for k in KEYS:
        blocks, seed_means, sokal = [], [], []
        for r in runs:
            x = r[k]
            m = len(x) // nb
            blocks.extend(x[: m * nb].reshape(m, nb).mean(axis=1))
            seed_means.append(float(x.mean()))
            sokal.append(x.std(ddof=1) * np.sqrt(2.0 * correlation_time(x) / len(x)))
        blocks = np.array(blocks)
        se_blocks = float(blocks.std(ddof=1) / np.sqrt(len(blocks))) if len(blocks) > 1 else np.nan
        se_seeds = float(np.std(seed_means, ddof=1) / np.sqrt(len(runs))) if len(runs) > 1 else 0.0
        half = [(x[len(x) // 2 :].mean() - x[: len(x) // 2].mean()) for x in (r[k] for r in runs)]
        res[k] = {
            "mean": float(np.mean(seed_means)),
            "se": float(np.nanmax([se_blocks, se_seeds])),
            "se_blocks": se_blocks,
            "se_seeds": se_seeds,
            "se_sokal": float(np.sqrt(np.sum(np.square(sokal))) / len(runs)),
            "n_blocks": len(blocks),
            "per_seed": seed_means,
            # second-half minus first-half mean, in units of the standard error
            "drift_z": float(np.mean(half) / (se_blocks * 2.0)) if se_blocks > 0 else 0.0,
        }
    return res


def power_law(J, phi_c, K, beta):
    return phi_c - K * np.power(J, beta)


def fit(Js, phi, se, phi_c=None, n_mc=4000, rng=None) -> dict:
    """Weighted least-squares fit of ``phi = phi_c - K J^beta`` (``phi_c`` fixed if given)."""
    Js, phi, se = (np.asarray(v, float) for v in (Js, phi, se))
    if phi_c is None:
        d1, d2 = phi[0] - phi[1], phi[1] - phi[2]  # Js ascending, a decade apart
        b0 = np.log10(d2 / d1) if d1 > 0 and d2 > 0 else 0.5
        k0 = d2 / (Js[2] ** b0 - Js[1] ** b0)
        p0 = [phi[2] + k0 * Js[2] ** b0, k0, b0]

        def f(J, a, K, b):
            return power_law(J, a, K, b)
    else:
        p0 = [0.5, 0.5]

        def f(J, K, b):
            return power_law(J, phi_c, K, b)

    p, cov = curve_fit(f, Js, phi, p0=p0, sigma=se, absolute_sigma=True, maxfev=20000)
    chi2 = float(np.sum(((f(Js, *p) - phi) / se) ** 2))
    out = {
        "phi_c_fixed": phi_c,
        "params": dict(zip(["phi_c", "K", "beta"] if phi_c is None else ["K", "beta"], p.tolist())),
        "errors": dict(
            zip(["phi_c", "K", "beta"] if phi_c is None else ["K", "beta"], np.sqrt(np.diag(cov)))
        ),
        "chi2": chi2,
        "dof": len(Js) - len(p),
    }
    # Monte Carlo over the phi errors (the fit is non-linear in beta)
    rng = rng or np.random.default_rng(0)
    mc = []
    for _ in range(n_mc):
        y = phi + se * rng.standard_normal(len(phi))
        try:
            q, _ = curve_fit(f, Js, y, p0=p, sigma=se, absolute_sigma=True, maxfev=5000)
        except RuntimeError:
            continue
        if np.all(np.isfinite(q)):
            mc.append(q)
    mc = np.array(mc)
    names = list(out["params"])
    out["mc_percentiles_16_50_84"] = {
        n: np.percentile(mc[:, i], [16, 50, 84]).tolist() for i, n in enumerate(names)
    }
    out["mc_converged"] = len(mc) / n_mc
    out["errors"] = {k: float(v) for k, v in out["errors"].items()}
    return out


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    g = ap.add_mutually_exclusive_group()
    g.add_argument("--quick", action="store_true", help="1 seed, short runs (~3 min)")
    g.add_argument("--full", action="store_true", help="3-4 seeds, longer runs (~1.5 h)")
    ap.add_argument(
        "--engine",
        choices=("both", "lubricated", "drag_only"),
        default="both",
        help="run one engine only, keeping the other's results from the existing JSON",
    )
    ap.add_argument("--J", type=float, default=None, help="one J of the plan only (a check)")
    ap.add_argument(
        "--long", type=float, default=1.0, help="pre-shear cap, sampled strain, blocks x this"
    )
    ap.add_argument(
        "--prep-phi", type=float, default=None, help="with --J: the preparation's phi (a check)"
    )
    args = ap.parse_args(argv)
    if args.prep_phi is not None:
        if args.J is None:
            ap.error("--prep-phi needs --J")
        PREP_PHI[args.J] = args.prep_phi
    plan = QUICK_PLAN if args.quick else FULL_PLAN if args.full else PLAN
    name = "lubricated_steady_states" + ("_quick" if args.quick else "_full" if args.full else "")
    if (
        args.J is not None or args.long != 1.0 or args.prep_phi is not None
    ):  # a separate check, not the table's file
        plan = {J: v for J, v in plan.items() if args.J is None or np.isclose(J, args.J)}
        plan = {J: (n, p0, p1 * args.long, r * args.long, b * args.long)
                for J, (n, p0, p1, r, b) in plan.items()}  # fmt: skip
        name += (f"_J{args.J:.0e}" if args.J is not None else "") + f"_long{args.long:g}"
        name += f"_prep{args.prep_phi:g}" if args.prep_phi is not None else ""
    path = Path(__file__).parent / "results" / f"{name}.json"
    path.parent.mkdir(exist_ok=True)
    results: dict = {"lubricated": {}, "drag_only": {}}
    if args.engine != "both" and path.exists():
        results.update(json.loads(path.read_text())["results"])
        for key in results:  # results of before mu_tot: it is mu_vir + J exactly
            for Js, r in results[key].items():
                if "mu_tot" not in r:
                    r["mu_tot"] = dict(r["mu_vir"], derived="mu_vir + J")
                    r["mu_tot"]["mean"] += float(Js)
                    r["mu_tot"]["per_seed"] = [m + float(Js) for m in r["mu_vir"]["per_seed"]]
    payload = {
        "count": COUNT,
        "width_over_a": WIDTH,
        "sample_strain": SAMPLE,
        "plan": {f"{J:.0e}": list(v) for J, v in plan.items()},
        "drag_longer": DRAG_LONGER,
        "results": results,
    }
    t_all = time.perf_counter()
    for J, (n_seeds, pre_min, pre_max, run, block) in plan.items():
        for lub, key in ((True, "lubricated"), (False, "drag_only")):
            if args.engine not in ("both", key):
                continue
            f = 1.0 if lub else DRAG_LONGER
            runs = [
                steady_run(J, seed, lub, pre_min, f * pre_max, f * run)
                for seed in range(1, n_seeds + 1)
            ]
            results[key][f"{J:.0e}"] = summarise(runs, block)
            results[key][f"{J:.0e}"]["H_preshear"] = [r["H_preshear"].tolist() for r in runs]
            s = results[key][f"{J:.0e}"]
            print(
                f"{key:10s} J={J:.0e}: {s['seconds']:.0f} s, pre-shear {s['preshear']}, "
                f"phi {s['phi']['mean']:.4f} ± {s['phi']['se']:.4f}, "
                f"mu {s['mu_vir']['mean']:.3f} ± {s['mu_vir']['se']:.3f}",
                flush=True,
            )
            path.write_text(json.dumps(payload, indent=1))  # partial results survive
    Js = sorted(plan)
    fits = {}
    for key in ("lubricated", "drag_only"):
        if len(Js) == 3 and all(f"{J:.0e}" in results[key] for J in Js):
            ph = [results[key][f"{J:.0e}"]["phi"] for J in Js]
            m, e = [p["mean"] for p in ph], [p["se"] for p in ph]
            fits[key] = {"free": fit(Js, m, e), "paper_phi_c": fit(Js, m, e, phi_c=PHI_C_PAPER)}
    if len(fits) == 2:
        ph = [results["lubricated"][f"{J:.0e}"]["phi"] for J in Js]
        fits["lubricated"]["drag_phi_c"] = fit(
            Js,
            [p["mean"] for p in ph],
            [p["se"] for p in ph],
            phi_c=fits["drag_only"]["free"]["params"]["phi_c"],
        )
    payload["fits"] = fits
    payload["seconds"] = time.perf_counter() - t_all
    path.write_text(json.dumps(payload, indent=1))

    def pm(d, f=".4f"):
        return f"{d['mean']:{f}} ± {d['se']:{f}}"

    print(f"\nN = {COUNT}, l_x = {WIDTH} a, sample every {SAMPLE} strain; mean ± standard error")
    head = ["engine", "J", "phi_SS", "mu_vir", "mu_tot", "mu_top", "Pp/P_ext", "Ptop/P_ext", "H"]
    print(" | ".join(head))
    for key in ("lubricated", "drag_only"):
        for J in Js:
            if f"{J:.0e}" not in results[key]:
                continue
            r = results[key][f"{J:.0e}"]
            print(
                f"{key} | {J:.0e} | {pm(r['phi'])} | {pm(r['mu_vir'], '.3f')} | "
                f"{pm(r['mu_tot'], '.3f')} | "
                f"{pm(r['mu_top'], '.3f')} | {pm(r['Pp'], '.3f')} | {pm(r['Ptop'], '.3f')} | "
                f"{pm(r['H'], '.2f')} (drift {r['H']['drift_z']:+.1f} se)"
            )
    print(f"\nfits phi_SS = phi_c - K J^beta (paper: K = {K_PAPER}, beta = {BETA_PAPER})")
    for key, fs in fits.items():
        for label, f in fs.items():
            ps = "  ".join(
                f"{n} {v:.4f} ± {f['errors'][n]:.4f} (MC {f['mc_percentiles_16_50_84'][n][0]:.3f}"
                f"..{f['mc_percentiles_16_50_84'][n][2]:.3f})"
                for n, v in f["params"].items()
            )
            fixed = "" if f["phi_c_fixed"] is None else f" phi_c={f['phi_c_fixed']:.4f}"
            print(f"{key:10s} {label:12s}{fixed}: {ps}  chi2 {f['chi2']:.2f}/{f['dof']}")
    print(f"total {payload['seconds']:.0f} s; wrote {path}")


if __name__ == "__main__":
    main()
