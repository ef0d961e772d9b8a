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

and runs both continuum closures (the paper's rheology and gamma0 = 0.28) on the source's own
pre-step state (H_i, the top wall's kappa) for each ``J_f``. Prints the table and writes
``benchmarks/results/compaction_cause.json`` and ``.png``.
"""

from __future__ import annotations

import json
import math
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
import rigid_limit as rl  # noqa: E402

J_I = 1e-2
STORES = {1e-3: "k1_Jf1e-3.zarr", 1e-4: "k1.zarr", 1e-5: "k1_Jf1e-5.zarr"}
#: the comparison points: times t P_f/eta and strains
TIMES = (1.0, 3.0, 10.0, 30.0, 100.0, 300.0, 1000.0)
STRAINS = (1e-3, 3e-3, 1e-2, 3e-2, 1e-1)


def _mean_se(v) -> list[float]:
    v = np.asarray(v, float)
    v = v[np.isfinite(v)]
    if v.size == 0:
        return [math.nan, math.nan, 0]
    se = float(v.std(ddof=1) / math.sqrt(v.size)) if v.size > 1 else math.nan
    return [float(v.mean()), se, int(v.size)]


def particles(store: Path) -> dict:
    """Per comparison point, mean and standard error over the members of ``H_i - H`` (in a)
    and ``P_p(0)/P_ext``; the member's own ``H`` at the step is its ``H_i``."""
    run = rl._Pooled([store])
    out: dict = {"members": len(run.members), "by_time": {}, "by_strain": {}}
    jf = float(run.scene["protocol"]["J_final"])
    for kind, pts, to_strain in (
        ("by_time", TIMES, lambda t: t * jf),
        ("by_strain", STRAINS, lambda s: s),
    ):
        for p in pts:
            g = to_strain(p)
            dH = [m.at_strain("H_over_a", 0.0) - m.at_strain("H_over_a", g) for m in run.members]
            pp = [m.at_strain("Pp_bottom_over_Pext", g) for m in run.members]
            out[kind][f"{p:g}"] = {"dH": _mean_se(dH), "Pp": _mean_se(pp)}
    return out


def continuum(law: str, J_f: float, H_i: float, kappa: float) -> dict:
    """The same points from one continuum run on the layer's pre-step state."""
    extra = (f"protocol.first_record={min(TIMES) * J_f / 2:g}",)
    run = rl.continuum_run(law, J_I, J_f, H_i, kappa, 0.1, extra=extra)
    H0 = run.at_strain("H_over_a", 0.0)
    out: dict = {"by_time": {}, "by_strain": {}}
    for kind, pts, scale in (("by_time", TIMES, J_f), ("by_strain", STRAINS, 1.0)):
        for p in pts:
            g = p * scale
            out[kind][f"{p:g}"] = {
                "dH": H0 - run.at_strain("H_over_a", g),
                "Pp": run.at_strain("Pp_bottom_over_Pext", g),
            }
    return out


def _fmt(v) -> str:
    if isinstance(v, list):
        return "–" if not np.isfinite(v[0]) else f"{v[0]:.3f} ± {v[1]:.3f}"
    return "–" if not np.isfinite(v) else f"{v:.3f}"


def main() -> dict:
    d = rl.RESULTS / "rigid_limit" / "compaction_N150"
    src = d / "source.zarr"
    kept = rl._kept(src, 10, 2.0)
    H_i, kappa, phi_i = rl.pre_step_state(src, kept, "particles-compaction")
    out = {"J_i": J_I, "H_i": H_i, "kappa": kappa, "phi_i": phi_i, "gamma0": 0.28, "J_f": {}}
    for jf, name in STORES.items():
        if not (d / name).exists():
            print(f"{name} missing: run its branch first (module docstring)")
            continue
        out["J_f"][f"{jf:g}"] = {
            "store": name,
            "particles": particles(d / name),
            "darcy-reynolds": continuum("darcy-reynolds", jf, H_i, kappa),
            "steady-state": continuum("steady-state", jf, H_i, kappa),
        }
    _print(out)
    path = rl.RESULTS / "compaction_cause.json"
    path.write_text(json.dumps(out, indent=1, default=float))
    figure(out, path.with_suffix(".png"))
    print(f"written {path} and its figure")
    return out


def _print(out: dict) -> None:
    print(f"N = 150, J_i = {out['J_i']:g}, H_i/a = {out['H_i']:.1f}, auto stiffness (2 %)")
    for kind, label in (("by_time", "t P_f/eta"), ("by_strain", "strain")):
        print(f"\n| J_f | n | {label} | H_i - H particles | DR | SS "
              f"| P_p(0)/P_ext particles | DR | SS |")  # fmt: skip
        print("|---|---|---|---|---|---|---|---|---|")
        for jf, r in out["J_f"].items():
            p, dr, ss = r["particles"], r["darcy-reynolds"], r["steady-state"]
            for pt, v in p[kind].items():
                if not np.isfinite(v["dH"][0]):
                    continue
                print(
                    f"| {jf} | {p['members']} | {pt} | {_fmt(v['dH'])} | {_fmt(dr[kind][pt]['dH'])}"
                    f" | {_fmt(ss[kind][pt]['dH'])} | {_fmt(v['Pp'])} | {_fmt(dr[kind][pt]['Pp'])}"
                    f" | {_fmt(ss[kind][pt]['Pp'])} |"
                )


def figure(out: dict, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(10, 4), sharey=True)
    colors = {"0.001": "C0", "0.0001": "C1", "1e-05": "C2"}
    for ax, kind, label in zip(axes, ("by_time", "by_strain"), ("t P_f / eta", "strain")):
        for jf, r in out["J_f"].items():
            c = colors.get(jf, "k")
            pts = [float(k) for k in r["particles"][kind]]
            v = np.array([r["particles"][kind][f"{k:g}"]["dH"] for k in pts], float)
            ok = np.isfinite(v[:, 0])
            x = np.array(pts)
            ax.errorbar(x[ok], v[ok, 0], yerr=v[ok, 1], fmt="o", color=c,
                        label=f"particles J_f = {jf}")  # fmt: skip
            dr = np.array([r["darcy-reynolds"][kind][f"{k:g}"]["dH"] for k in pts], float)
            ax.plot(x, dr, "-", color=c, label=f"Darcy–Reynolds J_f = {jf}")
        ax.set_xscale("log")
        ax.set_xlabel(label)
        ax.grid(alpha=0.3)
    axes[0].set_ylabel("H_i - H  [a]")
    axes[1].legend(fontsize=7)
    fig.suptitle(f"compaction from J_i = {out['J_i']:g}, N = 150: does it collapse on t P_f/eta?")
    fig.tight_layout()
    fig.savefig(path, dpi=120)


if __name__ == "__main__":
    main()
