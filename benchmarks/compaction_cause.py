"""Why the particles' compaction outruns Darcy–Reynolds: the early response against the strain
and against the time in the final pressure's viscous units, ``t P_f/eta = strain/J_f``.

Darcy–Reynolds ties every change of the volume fraction to the shear: phi relaxes towards
``phi_SS(J)`` over a strain gamma0, so after a compaction step the particles can only take the
new load as fast as the shear compacts them, and the layer's response is a function of the
strain (nearly the same for any small ``J_f``). A loose layer under a sudden load much larger
than its viscous stress can also compact without shear, at a rate set by the load itself and
by the drainage of the fluid: a process on the time ``eta/P_f``, whose strain scale is
proportional to ``J_f``. The two are told apart by the step size: on the same pre-step states
(``J_i = 1e-2``), steps to ``J_f`` = 1e-3, 1e-4 and 1e-5 change ``P_f`` 100-fold. If the
particles' early compaction (``H_i - H`` and ``P_p(0)/P_ext``) collapses on ``t P_f/eta`` rather
than on the strain, the load-driven consolidation that the model does not have is the cause.

Reads the N = 150 compaction branch stores of ``rigid_limit.py`` (the auto stiffness at the
2 % overlap bound): ``k1.zarr`` (``J_f`` = 1e-4) and the ingredient runs ``k1_Jf1e-3.zarr``,
``k1_Jf1e-5.zarr``::

    python benchmarks/rigid_limit.py branch --case compaction --count 150 --factor 1 \\
        --tag Jf1e-3 --set protocol.J_final=1e-3
    python benchmarks/rigid_limit.py branch --case compaction --count 150 --factor 1 \\
        --tag Jf1e-5 --strain 0.01 --set protocol.J_final=1e-5 --set protocol.first_record=1e-4
    python benchmarks/compaction_cause.py

and runs both continuum closures (the paper's rheology and gamma0 = 0.28) and
``darcy-reynolds-load`` (:mod:`granflow.laws.load_driven`, the paper's closure with a
load-driven relaxation) on the source's own pre-step state (H_i, the top wall's kappa) for
each ``J_f``; fits both Darcy–Reynolds closures to the compactions and the N = 600 dilation
(8 k_ref) jointly; tabulates the same step at other stiffnesses and with one ingredient
changed. Prints the table and writes
``benchmarks/results/compaction_cause.json`` and ``.png``.
"""

from __future__ import annotations

import json
import math
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
import rigid_limit as rl

J_I = 1e-2
STORES = {1e-3: "k1_Jf1e-3.zarr", 1e-4: "k1.zarr", 1e-5: "k1_Jf1e-5.zarr"}
#: the same step (J_f = 1e-4) at other stiffnesses (overlap bounds) and with one ingredient
#: changed (rigid_limit.py's ingredient runs)
VARIANTS = {
    "overlap bound 1 %": "k2.zarr",
    "overlap bound 0.5 %": "k4.zarr",
    "kappa = 0": "k1_kappa0.zarr",
    "unshifted gap functions": "k1_unshifted.zarr",
    "LF_DEM contact dashpot": "k1_dashpot.zarr",
}
#: darcy-reynolds-load's (gamma0, alpha), fitted jointly to the particle dilation and the
#: three compactions (granflow calibrate gamma0, module docstring); --load overrides
LOAD = (0.31, 2.1e-3)
#: the comparison points: times t P_f/eta and strains
TIMES = (1.0, 3.0, 10.0, 30.0, 100.0, 300.0, 1000.0)
STRAINS = (1e-3, 3e-3, 1e-2, 3e-2, 1e-1)


def _compaction(run, strain: float) -> float:
    """``H_i - H`` of a run or member at ``strain`` (``H_i`` its height at the step)."""
    return run.at_strain("H_over_a", 0.0) - run.at_strain("H_over_a", strain)


def particles(store: Path) -> dict:
    """Per comparison point, mean and standard error over the members of ``H_i - H`` (in a)
    and ``P_p(0)/P_ext``; the member's own ``H`` at the step is its ``H_i``."""
    run = rl._Pooled([store])
    out: dict = {"members": len(run.members), "by_time": {}, "by_strain": {}}
    jf = float(run.scene["protocol"]["J_final"])
    strain = run.members[0].series["strain"]
    first = float(strain[strain > 0].min())
    for kind, pts, to_strain in (
        ("by_time", TIMES, lambda t: t * jf),
        ("by_strain", STRAINS, lambda s: s),
    ):
        for p in pts:
            g = to_strain(p)
            if g < first * (1 - 1e-9):  # between the step and the first record: not measured
                dH = pp = [math.nan]
            else:
                dH = [_compaction(m, g) for m in run.members]
                pp = [m.at_strain("Pp_bottom_over_Pext", g) for m in run.members]
            out[kind][f"{p:g}"] = {"dH": rl.mean_se(dH), "Pp": rl.mean_se(pp)}
    return out


#: the same step J 1e-2 -> 1e-3 in layers of two heights (the narrow Figs. 5/7 branches of
#: paper_figures.py, 5 realisations each, 0.5 % overlap bound): drainage from the top gives an
#: early compaction independent of H, a compaction spread through the layer one that grows as H
HEIGHTS = {36: "branch-J0.01-0.001-H36.zarr", 72: "branch-J0.01-0.001-H72.zarr"}
HEIGHT_TIMES = (1.0, 2.0, 5.0, 10.0)


def heights() -> dict:
    """``H_i - H`` at ``t P_f/eta`` (J_f = 1e-3) for the two layer heights, particles and
    Darcy–Reynolds (gamma0 = 0.28) on each layer's mean pre-step height."""
    d = rl.RESULTS / "paper_figures" / "narrow"
    out = {}
    for h, name in HEIGHTS.items():
        if not (d / name).exists():
            continue
        run = rl._Pooled([d / name])
        H0 = [m.at_strain("H_over_a", 0.0) for m in run.members]
        row = {"store": name, "members": len(run.members), "H_i": float(np.mean(H0)), "t": {}}
        dr = rl.continuum_run("darcy-reynolds", J_I, 1e-3, row["H_i"], KAPPA, 0.01,
                              extra=("protocol.first_record=1e-4",))  # fmt: skip
        for t in HEIGHT_TIMES:
            g = t * 1e-3
            dH = [_compaction(m, g) for m in run.members]
            row["t"][f"{t:g}"] = {
                "dH": rl.mean_se(dH),
                "dH_darcy_reynolds": _compaction(dr, g),
            }
        out[str(h)] = row
    return out


#: drag resistance of the bidisperse mix (3 abar (1/a_s + 1/a_l) at size ratio 1.4) and the
#: top wall's kappa of these layers (state_summary of the source's kept states)
R_MIX, KAPPA = 6.17, 9.14


def paired_ratio(a: Path, b: Path, t: float) -> list[float]:
    """Mean and standard error over members of ``dH_b / dH_a`` at ``t P_f/eta``, member k of
    each store from the same pre-step state."""
    ra, rb = rl._Pooled([a]), rl._Pooled([b])
    ja, jb = (float(r.scene["protocol"]["J_final"]) for r in (ra, rb))
    out = []
    for ma, mb in zip(ra.members, rb.members):
        out.append(_compaction(mb, t * jb) / _compaction(ma, t * ja))
    return rl.mean_se(out)


def drainage(store: Path, t: float) -> dict:
    """The share of the new load the drag carries, ``1 - P_p(0)/P_ext``, measured, against
    the drag a compaction at the measured rate ``dH/dt`` needs if it were spread uniformly
    through the layer (``u(y) = (dH/dt) y/H``: ``phi R |dH/dt| H/2`` on the disks plus
    ``kappa |dH/dt|`` on the top wall, over ``P_f``); a larger estimate than the measured
    share means the compaction is concentrated near the top wall."""
    run = rl._Pooled([store])
    jf = float(run.scene["protocol"]["J_final"])
    g = t * jf
    meas, est = [], []
    for m in run.members:
        s, H = m.series["strain"], m.series["H_over_a"]
        phi = m.at_strain("phi_mean", g)
        v = float(np.interp(g, s[1:], np.gradient(H, s)[1:]))  # a per unit strain
        Hg = m.at_strain("H_over_a", g)
        est.append((phi * R_MIX * abs(v) * Hg / 2 + KAPPA * abs(v)) * jf)
        meas.append(1.0 - m.at_strain("Pp_bottom_over_Pext", g))
    return {"measured": rl.mean_se(meas), "uniform_estimate": rl.mean_se(est)}


def continuum(law: str, J_f: float, H_i: float, kappa: float, params=()) -> dict:
    """The same points from one continuum run on the layer's pre-step state."""
    extra = (f"protocol.first_record={min(TIMES) * J_f / 2:g}", *params)
    run = rl.continuum_run(law, J_I, J_f, H_i, kappa, 0.1, extra=extra)
    out: dict = {"by_time": {}, "by_strain": {}}
    for kind, pts, scale in (("by_time", TIMES, J_f), ("by_strain", STRAINS, 1.0)):
        for p in pts:
            g = p * scale
            out[kind][f"{p:g}"] = {
                "dH": _compaction(run, g),
                "Pp": run.at_strain("Pp_bottom_over_Pext", g),
            }
    return out


#: the dilation of the rigid-limit study at its stiffest (N = 600, 8 k_ref), fitted with the
#: compactions: one set of parameters for both kinds of step
DILATION = ("dilation", "k8.zarr")


def fits(d: Path) -> list[dict]:
    """``darcy-reynolds`` (gamma0) and ``darcy-reynolds-load`` (gamma0, alpha) fitted
    (``granflow calibrate gamma0``: P_p(0), H - H_i and the profiles) to the dilation and the
    three compactions, per run, per kind and jointly, from strain 1e-3 and from 1e-2."""
    from granflow.study.calibrate import calibrate_closure

    runs = [rl.RESULTS / "rigid_limit" / DILATION[0] / DILATION[1]]
    runs += [d / n for n in STORES.values()]
    runs = [r for r in runs if r.exists()]
    out = []
    for law, fit, start in (
        ("darcy-reynolds", ["gamma0"], {"gamma0": 0.3}),
        ("darcy-reynolds-load", ["gamma0", "alpha"], {"gamma0": 0.3, "alpha": 3e-3}),
    ):
        for lo in (1e-3, 1e-2):
            cal = calibrate_closure(runs, law=law, fit=fit, start=start, min_strain=lo,
                                    max_strain=1.0)  # fmt: skip
            named = [("all", cal.joint), *cal.groups.items()]
            named += [(str(r.relative_to(rl.RESULTS)), f) for r, f in zip(runs, cal.runs)]
            for which, f in named:
                out.append({
                    "law": law, "min_strain": lo, "fit": which,
                    "parameters": {k: float(v) for k, v in f.parameters.items()},
                    "errors": {k: float(v) for k, v in f.errors.items()},
                    "chi2_per_dof": float(f.chi2_per_dof), "n_points": int(f.n_points),
                    "notes": list(f.notes),
                })  # fmt: skip
    return out


def _fmt(v) -> str:
    if isinstance(v, list):
        return "–" if not np.isfinite(v[0]) else f"{v[0]:.3f} ± {v[1]:.3f}"
    return "–" if not np.isfinite(v) else f"{v:.3f}"


def main(load=LOAD) -> dict:
    d = rl.RESULTS / "rigid_limit" / "compaction_N150"
    src = d / "source.zarr"
    kept = rl._kept(src, 10, 2.0)
    H_i, kappa, phi_i = rl.pre_step_state(src, kept, "particles-compaction")
    out = {"J_i": J_I, "H_i": H_i, "kappa": kappa, "phi_i": phi_i, "gamma0": 0.28, "J_f": {},
           "load": {"gamma0": load[0], "alpha": load[1]}, "variants": {}}  # fmt: skip
    load_params = (f"closure.gamma0={load[0]}", f"closure.alpha={load[1]}")
    for jf, name in STORES.items():
        if not (d / name).exists():
            print(f"{name} missing: run its branch first (module docstring)")
            continue
        out["J_f"][f"{jf:g}"] = {
            "store": name,
            "particles": particles(d / name),
            "darcy-reynolds": continuum("darcy-reynolds", jf, H_i, kappa),
            "steady-state": continuum("steady-state", jf, H_i, kappa),
            "darcy-reynolds-load": continuum("darcy-reynolds-load", jf, H_i, kappa, load_params),
        }
    for label, name in VARIANTS.items():
        if (d / name).exists():
            out["variants"][label] = {"store": name, "particles": particles(d / name)}
    out["paired"] = {}
    for jf in (1e-3, 1e-5):
        if (d / STORES[jf]).exists():
            out["paired"][f"{jf:g}/1e-4"] = {
                f"{t:g}": paired_ratio(d / STORES[1e-4], d / STORES[jf], t)
                for t in (10.0, 30.0, 100.0)
            }
    out["drainage"] = {
        f"{jf:g}": {f"{t:g}": drainage(d / STORES[jf], t) for t in (10.0, 100.0, 300.0)}
        for jf in (1e-4, 1e-5)
        if (d / STORES[jf]).exists()
    }
    out["heights"] = heights()
    out["fits"] = fits(d)
    _print(out)
    path = rl.RESULTS / "compaction_cause.json"
    path.write_text(json.dumps(out, indent=1, default=float))
    figure(out, path.with_suffix(".png"))
    print(f"written {path} and its figure")
    return out


def _print(out: dict) -> None:
    print(f"N = 150, J_i = {out['J_i']:g}, H_i/a = {out['H_i']:.1f}, auto stiffness (2 %)")
    for kind, label in (("by_time", "t P_f/eta"), ("by_strain", "strain")):
        print(f"\n| J_f | n | {label} | H_i - H particles | DR | SS | DR-load "
              f"| P_p(0)/P_ext particles | DR | SS | DR-load |")  # fmt: skip
        print("|---|---|---|---|---|---|---|---|---|---|---|")
        for jf, r in out["J_f"].items():
            p = r["particles"]
            models = [r[m][kind] for m in ("darcy-reynolds", "steady-state", "darcy-reynolds-load")]
            for pt, v in p[kind].items():
                if not np.isfinite(v["dH"][0]):
                    continue
                dH = " | ".join(_fmt(m[pt]["dH"]) for m in models)
                Pp = " | ".join(_fmt(m[pt]["Pp"]) for m in models)
                print(
                    f"| {jf} | {p['members']} | {pt} | {_fmt(v['dH'])} | {dH} "
                    f"| {_fmt(v['Pp'])} | {Pp} |"
                )
    print("\nH_i - H paired member by member against J_f = 1e-4, at t P_f/eta = 10, 30, 100")
    for key, r in out.get("paired", {}).items():
        print(f"  {key}: " + ", ".join(f"{v[0]:.3f} ± {v[1]:.3f}" for v in r.values()))
    print("\nthe drag's share of the new load, measured / if the compaction were uniform")
    for jf, r in out.get("drainage", {}).items():
        cells = [f"t {t}: {_fmt(v['measured'])} / {_fmt(v['uniform_estimate'])}"
                 for t, v in r.items()]  # fmt: skip
        print(f"  J_f = {jf}: " + "; ".join(cells))
    hs = out.get("heights", {})
    if hs:
        print("\nJ 1e-2 -> 1e-3 in two layer heights: H_i - H at t P_f/eta (particles / DR 0.28)")
        print("| H/a (N) | n | " + " | ".join(f"{t:g}" for t in HEIGHT_TIMES) + " |")
        print("|---|---|" + "---|" * len(HEIGHT_TIMES))
        for r in hs.values():
            cells = [r["t"][f"{t:g}"] for t in HEIGHT_TIMES]
            cells = [f"{c['dH'][0]:.3f} ± {c['dH'][1]:.3f} / {c['dH_darcy_reynolds']:.3f}"
                     for c in cells]  # fmt: skip
            print(f"| {r['H_i']:.1f} | {r['members']} | " + " | ".join(cells) + " |")
    print("\nclosures fitted (calibrate gamma0; N = 600 dilation at 8 k_ref + the compactions)")
    print("| closure | from strain | fit | gamma0 | alpha | chi2/dof | points |")
    print("|---|---|---|---|---|---|---|")
    for f in out.get("fits", []):
        p, e = f["parameters"], f["errors"]
        a = f"{p['alpha']:.2g} ± {e['alpha']:.1g}" if "alpha" in p else "–"
        print(f"| {f['law']} | {f['min_strain']:g} | {f['fit']} | {p['gamma0']:.3g} ± "
              f"{e['gamma0']:.2g} | {a} | {f['chi2_per_dof']:.1f} | {f['n_points']} |")  # fmt: skip
    g, a = out["load"]["gamma0"], out["load"]["alpha"]
    print(f"\n(DR: gamma0 = 0.28; DR-load: darcy-reynolds-load, gamma0 = {g:g}, alpha = {a:g})")
    print("\nJ_f = 1e-4, one change at a time: H_i - H / P_p(0)/P_ext at t P_f/eta")
    pts = list(TIMES)
    print("| run | n | " + " | ".join(f"{t:g}" for t in pts) + " |")
    print("|---|---|" + "---|" * len(pts))
    rows = [("default (2 %)", out["J_f"].get("0.0001", {}).get("particles"))]
    rows += [(k, v["particles"]) for k, v in out["variants"].items()]
    for label, p in rows:
        if p is None:
            continue
        cells = [p["by_time"][f"{t:g}"] for t in pts]
        cells = [
            f"{c['dH'][0]:.2f} ± {c['dH'][1]:.2f} / {c['Pp'][0]:.2f}"
            if np.isfinite(c["dH"][0])
            else "–"
            for c in cells
        ]
        print(f"| {label} | {p['members']} | " + " | ".join(cells) + " |")


def figure(out: dict, path: Path) -> None:
    """``H_i - H`` (top) and ``P_p(0)/P_ext`` (bottom) against ``t P_f/eta`` (left) and the
    strain (right): particles (points), Darcy–Reynolds (lines), darcy-reynolds-load (dashed)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(2, 2, figsize=(10, 7), sharex="col", sharey="row")
    colors = {"0.001": "C0", "0.0001": "C1", "1e-05": "C2"}
    for row, (q, qlabel) in enumerate((("dH", "H_i - H  [a]"), ("Pp", "P_p(0) / P_ext"))):
        for col, (kind, label) in enumerate((("by_time", "t P_f / eta"), ("by_strain", "strain"))):
            ax = axes[row, col]
            for jf, r in out["J_f"].items():
                c = colors.get(jf, "k")
                pts = list(r["particles"][kind])
                x = np.array([float(k) for k in pts])
                v = np.array([r["particles"][kind][k][q] for k in pts], float)
                ok = np.isfinite(v[:, 0])
                ax.errorbar(x[ok], v[ok, 0], yerr=v[ok, 1], fmt="o", color=c,
                            label=f"particles J_f = {jf}")  # fmt: skip
                for model, style, name in (("darcy-reynolds", "-", "DR 0.28"),
                                           ("darcy-reynolds-load", "--", "DR-load")):  # fmt: skip
                    m = np.array([r[model][kind][k][q] for k in pts], float)
                    ax.plot(x, m, style, color=c, label=f"{name}, J_f = {jf}")
            ax.set_xscale("log")
            ax.grid(alpha=0.3)
            if row == 1:
                ax.set_xlabel(label)
            if col == 0:
                ax.set_ylabel(qlabel)
    axes[0, 1].legend(fontsize=6, ncol=1)
    g, a = out["load"]["gamma0"], out["load"]["alpha"]
    fig.suptitle(f"compaction from J_i = {out['J_i']:g}, N = 150, 10 realisations: particles,\n"
                 f"Darcy–Reynolds (gamma0 0.28), darcy-reynolds-load (gamma0 {g:g}, alpha {a:g})",
                 fontsize=10)  # fmt: skip
    fig.tight_layout()
    fig.savefig(path, dpi=110)


if __name__ == "__main__":
    import argparse

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--load", nargs=2, type=float, metavar=("GAMMA0", "ALPHA"), default=LOAD,
                    help="darcy-reynolds-load's parameters for the comparison")  # fmt: skip
    main(tuple(ap.parse_args().load))
