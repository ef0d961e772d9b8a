"""Tutorial 4 — writing a closure plugin.

A closure is one local residual F(phi, phidot, P) = 0 (phidot the material strain rate of phi,
P the particle pressure in units of eta_f * gammadot). granflow's continuum solver needs nothing
else: no solver change for a new law. This script

1. writes a closure in a few lines (a Darcy–Reynolds law whose relaxation strain grows with
   the pressure, gamma0(P) = gamma0_1 * (P / P_1)^m — only ``residual`` is written, the partial
   derivatives come from granflow's finite-difference default),
2. checks it with the contract checks granflow ships to plugin authors,
3. runs the ``dilation`` scene with it, beside the built-in Darcy–Reynolds closure,
4. and shows the packaged example plugin ``granflow-gamma0-phi`` (``plugins/``), which
   registers a gamma0(phi) closure under the entry-point group ``granflow.closures`` so that a
   scene can select it by name: ``[closure] law = "darcy-reynolds-phi"``.

To package your own closure, copy ``plugins/granflow-gamma0-phi``: its pyproject.toml declares

    [project.entry-points."granflow.closures"]
    darcy-reynolds-phi = "granflow_gamma0_phi:Gamma0OfPhi"

then ``pip install -e plugins/granflow-gamma0-phi`` and ``granflow plugins`` lists it.

    python tutorials/04_closure_plugin.py
"""

import attrs
import numpy as np

import granflow
from granflow import registry
from granflow.laws.base import non_negative, positive
from granflow.testing import check_closure


@attrs.frozen
class PressureDependentGamma0(granflow.Closure):
    """Darcy–Reynolds with gamma0(P) = gamma0_1 (P/P_1)^m (illustration only)."""

    name = "darcy-reynolds-pressure"
    gamma0_1: float = attrs.field(default=0.48, validator=positive)
    P_1: float = attrs.field(default=100.0, validator=positive)
    m: float = attrs.field(default=0.2, validator=non_negative)

    def residual(self, phi, phidot, P, rheology):
        gamma0 = self.gamma0_1 * np.power(np.asarray(P, dtype=float) / self.P_1, self.m)
        return gamma0 * phidot + phi - rheology.phi_ss_of_P(P)


# 2. the contract: steady states are fixed points, derivatives match, vectorised = scalar ...
law = PressureDependentGamma0()
check_closure(law)
print("contract checks passed for", law.name)

# 3. run it: a scene is a frozen attrs tree, so swap the closure in (an unregistered law can be
# run from Python; only a registered one can be named in a scene file)
scene = granflow.load_scene("dilation")
mine = granflow.run(attrs.evolve(scene, closure=law), progress=False)
builtin = granflow.run(scene, progress=False)
print(f"\n{'strain':>8} {'darcy-reynolds':>15} {law.name:>24}   P_p(0)/P_ext")
for strain in (0.0, 0.01, 1.0, 10.0, 50.0):
    print(
        f"{strain:8g} {builtin.at_strain('Pp_bottom_over_Pext', strain):15.3f} "
        f"{mine.at_strain('Pp_bottom_over_Pext', strain):24.3f}"
    )

# 4. the packaged plugin, selected by name like a built-in
if "darcy-reynolds-phi" in registry.available("closure"):
    entry = registry.available("closure")["darcy-reynolds-phi"]
    print(f"\nplugin found: {entry.name} from {entry.distribution} {entry.version}")
    for alpha in (0.0, 2.0):
        sc = granflow.load_scene(
            "dilation",
            ["closure.law=darcy-reynolds-phi", "closure.gamma0_c=0.48", f"closure.alpha={alpha}"],
        )
        r = granflow.run(sc, progress=False)
        print(
            f"  alpha = {alpha}: P_p(0)/P_ext at strain 0.01 = "
            f"{r.at_strain('Pp_bottom_over_Pext', 0.01):.3f}, H/a at 50 = "
            f"{r.at_strain('H_over_a', 50):.2f}"
        )
    print("  (alpha = 0 is the built-in darcy-reynolds closure)")
else:
    print("\nthe example plugin is not installed: pip install -e plugins/granflow-gamma0-phi")
