"""Tutorial 2 — the H/ell collapse of the rescaled bottom pressure (the paper's Fig. 7 kind).

Many Darcy–Reynolds runs (a sweep over the initial viscous number J_i, the step J_f/J_i and the
layer height H, chosen so that H_i/ell spans four decades) give the bottom pressure just after
the step. Rescaled as DeltaP = (P_p(0)/P_ext - 1)/(J_f/J_i - 1) it collapses on a master curve
of H_i/ell; the linear theory predicts DeltaP = 1 - 1/cosh(H_i/ell) (with kappa = 0 here).
Small steps sit on it; large steps depart from it — the linear theory is an oracle for small
steps only. With kappa = 0 and the power law phi_SS = phi_c - K J^beta the problem in
y/ell and P/P_i does not depend on J_i, so runs with the same J_f/J_i collapse exactly: the
figure draws them as nested open markers of three sizes (one per J_i), the colour and shape
giving the step.

    python tutorials/02_nonlocal_collapse.py [OUTDIR]
"""

import sys
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

import granflow
from granflow.continuum import analytic
from granflow.runs.sweep import sweep

out = Path(sys.argv[1] if len(sys.argv) > 1 else "tutorial-output")
out.mkdir(parents=True, exist_ok=True)

base = granflow.load_scene(
    "dilation",
    [
        "walls.top.kappa=0",
        "protocol.strain=0.01",
        "protocol.record_profiles_at=[0, 0.01]",
        "engine.cells=400",
    ],
)
K, beta, gamma0 = base.rheology.K, base.rheology.beta, base.closure.gamma0
R = float(base.drag.resistance(0.5))

points = []
for J_i in (1e-4, 1e-3, 1e-2):
    ell = analytic.nonlocal_length(J_i, gamma0, K, beta, R)
    for factor in (1.05, 10.0, 0.1):
        for H_over_ell in np.logspace(-1.5, 1.5, 9):
            points.append(
                {
                    "protocol.J_initial": J_i,
                    "protocol.J_final": J_i * factor,
                    "layer.height_over_a": float(H_over_ell * ell),
                }
            )

results = sweep(base, points, workers=2, progress=True)
failed = [p for p in results if not p.ok]
for p in failed:
    print("failed:", p.overrides, p.error)
if failed:
    raise SystemExit(f"{len(failed)} of {len(results)} runs failed")

# colour and marker: the step J_f/J_i (the legend); marker size: J_i. Runs that differ only
# in J_i sit on one another exactly, so they are drawn as nested open markers (large for
# 1e-4, middle for 1e-3, small for 1e-2): a point with three rings is three runs.
STEPS = {1.05: ("o", "C0", "small step"), 10.0: ("^", "C3", "dilation"), 0.1: ("v", "C2",
         "compaction")}  # fmt: skip
SIZES = {1e-4: 11, 1e-3: 7.5, 1e-2: 4}
fig, ax = plt.subplots(figsize=(7, 5), layout="constrained")
x = np.logspace(-1.6, 1.6, 200)
ax.plot(x, analytic.linear_rescaled_bottom_pressure(x), "k-", lw=2, zorder=1)
for p in results:
    if not p.ok:
        continue
    J_i, J_f = p.overrides["protocol.J_initial"], p.overrides["protocol.J_final"]
    ell = analytic.nonlocal_length(J_i, gamma0, K, beta, R)
    H_over_ell = p.overrides["layer.height_over_a"] / ell
    dP = analytic.rescaled_bottom_pressure(p.run.at_strain("Pp_bottom_over_Pext", 0.0), J_i, J_f)
    marker, color, _ = STEPS[round(J_f / J_i, 2)]
    ax.plot(H_over_ell, dP, marker, color=color, ms=SIZES[J_i], mfc="none", mew=1.3, zorder=2)
ax.set_xscale("log")
ax.set_xlabel(r"$H_\mathrm{i}/\ell$ (layer height over the non-local length at $J_\mathrm{i}$)")
ax.set_ylabel(
    r"$\Delta P = \dfrac{P_\mathrm{p}(0)/P_\mathrm{ext} - 1}{J_\mathrm{f}/J_\mathrm{i} - 1}$"
    r" at strain $0^+$"
)
ax.set_title(
    r"Darcy–Reynolds runs ($\kappa = 0$) against the linear theory "
    r"$\Delta P = 1 - 1/\cosh(H_\mathrm{i}/\ell)$",
    fontsize=10,
)
from matplotlib.lines import Line2D  # noqa: E402

step_handles = [Line2D([], [], color="k", lw=2, label="linear theory")] + [
    Line2D([], [], ls="", marker=m, color=c, mfc="none", mew=1.3, ms=8,
           label=rf"$J_\mathrm{{f}}/J_\mathrm{{i}} = {r:g}$ ({what})")
    for r, (m, c, what) in STEPS.items()
]  # fmt: skip
size_handles = [
    Line2D([], [], ls="", marker="o", color="0.3", mfc="none", mew=1.3, ms=ms,
           label=rf"$J_\mathrm{{i}} = 10^{{{int(np.log10(J))}}}$")
    for J, ms in SIZES.items()
]  # fmt: skip
legend = ax.legend(handles=step_handles, loc="upper left", fontsize=9)
ax.add_artist(legend)
ax.legend(handles=size_handles, loc="lower right", fontsize=9, title="marker size",
          title_fontsize=9)  # fmt: skip
fig.savefig(out / "02_nonlocal_collapse.png", dpi=120)

small = [
    p
    for p in results
    if p.ok
    and round(p.overrides["protocol.J_final"] / p.overrides["protocol.J_initial"], 2) == 1.05
]
err = []
for p in small:
    J_i, J_f = p.overrides["protocol.J_initial"], p.overrides["protocol.J_final"]
    ell = analytic.nonlocal_length(J_i, gamma0, K, beta, R)
    dP = analytic.rescaled_bottom_pressure(p.run.at_strain("Pp_bottom_over_Pext", 0.0), J_i, J_f)
    err.append(
        abs(dP - analytic.linear_rescaled_bottom_pressure(p.overrides["layer.height_over_a"] / ell))
    )
print(
    f"{len(results) - len(failed)} runs; small steps (x1.05) differ from the linear theory by "
    f"at most {max(err):.3f} in DeltaP"
)
print(f"figure: {out / '02_nonlocal_collapse.png'}")
