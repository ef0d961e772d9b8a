"""Tutorial 1 — the step response of both continuum models, with profiles.

The built-in ``dilation`` scene (H/a = 33, J_ext stepped from 1.6e-3 to 0.1) is run once with
the Darcy–Reynolds closure and once with the steady-state closure; both runs go to run stores,
a figure of the paper's kinds is drawn from them, and the early bottom pressure is compared with
what each model predicts at strain 0+ in closed form.

    python tutorials/01_step_response.py [OUTDIR]        (default: tutorial-output/)
"""

import sys
from pathlib import Path

import granflow
from granflow.continuum import analytic
from granflow.plot import plot_runs

out = Path(sys.argv[1] if len(sys.argv) > 1 else "tutorial-output")
out.mkdir(parents=True, exist_ok=True)

runs = {}
for closure in ("darcy-reynolds", "steady-state"):
    scene = granflow.load_scene("dilation", [f"closure.law={closure}"])
    runs[closure] = granflow.run(scene, out / f"dilation-{closure}.zarr", overwrite=True)
    print(f"{closure:>15}: {runs[closure].attrs['solver_seconds']:.3f} s of solver time")

fig_path = out / "01_step_response.png"
plot_runs(list(runs.values()), fig_path)  # titled from the runs' resolved scene
print(f"figure: {fig_path}")

# closed forms at strain 0+ (granflow.continuum.analytic, each checked against solve_bvp)
numbers = analytic.from_scene(granflow.load_scene("dilation"))
print(f"\nnon-local length ell/a = {numbers.ell:.1f}, H_i/ell = {numbers.H_over_ell:.2f}")
print(
    f"steady-state model at 0+:   P_p(0)/P_ext = J_f/J_i = "
    f"{numbers.steady_state_bottom_pressure_ratio:.1f}"
)
print(
    f"Darcy-Reynolds, linear theory (small steps only): {numbers.linear_bottom_pressure_ratio:.1f}"
)

print(f"\n{'strain':>8} {'Darcy-Reynolds':>16} {'steady-state':>14}   P_p(0)/P_ext")
for strain in (0.0, 0.01, 0.1, 1.0, 10.0, 50.0):
    dr = runs["darcy-reynolds"].at_strain("Pp_bottom_over_Pext", strain)
    ss = runs["steady-state"].at_strain("Pp_bottom_over_Pext", strain)
    print(f"{strain:8g} {dr:16.3f} {ss:14.3f}")
H_f = numbers.phi_i * numbers.H / float(granflow.load_scene("dilation").rheology.phi_ss(0.1))
print(
    f"\nH/a at strain 50: DR {runs['darcy-reynolds'].at_strain('H_over_a', 50):.2f}, "
    f"SS {runs['steady-state'].at_strain('H_over_a', 50):.2f}; final steady state {H_f:.2f}"
)
