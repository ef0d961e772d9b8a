"""Tutorial 3 — a jammed start (J_i = 0, phi_i = phi_c) and the H^(4/3) law.

With a jammed initial state the non-local length diverges: the step is felt over the whole
layer at once, and for beta = 1/2 the Darcy–Reynolds pressure at strain 0+ has a closed form
(the paper's appendix B, with its missing factor A^2 restored). The bottom pressure grows as
(9 A H^2 / 16)^(2/3), i.e. as H^(4/3), for thick layers. Only rate closures can start from a
jammed state: the steady-state closure is undefined at phi_c, and granflow refuses it.

    python tutorials/03_jammed_start.py [OUTDIR]
"""

import sys
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

import granflow
from granflow.continuum import analytic
from granflow.continuum.solver import initial_state

out = Path(sys.argv[1] if len(sys.argv) > 1 else "tutorial-output")
out.mkdir(parents=True, exist_ok=True)

scene = granflow.load_scene("jammed")
n = analytic.from_scene(scene)
heights = np.logspace(0, 3, 10)
print(f"A = R K / gamma0 = {n.A:.3f}, J_f = {n.J_f:g}, kappa = {n.kappa:g}")
print(f"{'H/a':>8} {'granflow':>12} {'closed form':>12} {'(9AH^2/16)^(2/3)':>18}   P_p(0)/P_ext")
num, exact = [], []
for H in heights:
    sc = granflow.load_scene("jammed", [f"layer.height_over_a={H}", "engine.cells=400"])
    y, phi, P = initial_state(sc)
    P0 = (9 * P[0] - P[1]) / 8  # second-order extrapolation to the wall, dP/dy(0) = 0
    num.append(P0 * n.J_f)
    exact.append(analytic.jammed_bottom_pressure(H, n.J_f, n.A) * n.J_f)
    large = analytic.jammed_bottom_pressure_large_H(H, n.A) * n.J_f
    print(f"{H:8.1f} {num[-1]:12.4f} {exact[-1]:12.4f} {large:18.4f}")
rel = np.max(np.abs(np.array(num) / np.array(exact) - 1))
slope = np.polyfit(np.log(heights[-4:]), np.log(num[-4:]), 1)[0]
print(f"largest relative difference granflow vs closed form: {rel:.1e}")
print(f"log-log slope over the four thickest layers: {slope:.3f} (H^(4/3): 1.333)")

try:
    granflow.load_scene("jammed", ["closure.law=steady-state"])
except granflow.SceneError as exc:
    print(f"\nthe steady-state closure is refused: {exc}")

fig, ax = plt.subplots(figsize=(5.5, 4), layout="constrained")
ax.loglog(heights, exact, "k-", label="closed form (appendix B, corrected)")
ax.loglog(heights, num, "o", mfc="none", label="granflow, 400 cells")
ax.loglog(
    heights,
    analytic.jammed_bottom_pressure_large_H(heights, n.A) * n.J_f,
    "k:",
    label=r"$(9AH^2/16)^{2/3}$",
)
ax.set_xlabel("H/a")
ax.set_ylabel(r"$P_\mathrm{p}(0)/P_\mathrm{ext}$ at strain $0^+$")
ax.legend()
fig.savefig(out / "03_jammed_start.png", dpi=120)
print(f"figure: {out / '03_jammed_start.png'}")
