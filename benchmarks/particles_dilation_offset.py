"""Open problem (issue 3): after a dilation step 1e-2 -> 5e-2, a small particle layer settles
below the height of a layer prepared at 5e-2 with the same walls (history dependence, or a very
slow last relaxation?). This script reproduces it: per seed, the time-averaged H of both layers,
their standard errors (Sokal's windowed correlation time) and the difference in standard errors.
N = 100, width 16 a; about 15 s per seed.

    python benchmarks/particles_dilation_offset.py
"""

import json
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from granflow.particles.solver import Simulation  # noqa: E402
from tests.particles.test_relaxation import (  # noqa: E402
    correlation_time,
    sheared,
    small_scene,
    time_average,
)


def layer(seed, J_i):
    sc = small_scene(
        **{
            "particles.count": 100,
            "particles.width_over_a": 16.0,
            "particles.seed": seed,
            "protocol.J_initial": J_i,
            "protocol.J_final": 5e-2,
            "rheology.K": 0.37,
        }
    )
    sim = Simulation(sc)
    sim.compress()
    return sim


rows = []
for seed in (1, 2, 3, 4, 5):
    ref = sheared(layer(seed, 5e-2), 5e-2, 22.0)[-200:]  # steady at 5e-2, strain 2-22
    sim = layer(seed, 1e-2)
    sheared(sim, 1e-2, 10.0)
    sim.start_phase(2)
    sim.measure(5e-2)
    end = sheared(sim, 5e-2, 26.0)[-200:]  # strain 6-26 after the step
    tau = correlation_time(ref, end)
    (a, ea), (b, eb) = time_average(ref, tau), time_average(end, tau)
    z = (b - a) / np.hypot(ea, eb)
    rows.append({"seed": seed, "H_steady": a, "se_steady": ea, "H_dilated": b, "se_dilated": eb,
                 "diff_in_se": z})  # fmt: skip
    print(f"seed {seed}: steady {a:.3f}+-{ea:.3f}  dilated {b:.3f}+-{eb:.3f}  "
          f"diff {b - a:+.3f} = {z:+.1f} se")  # fmt: skip
out = Path(__file__).parent / "results" / "particles_dilation_offset.json"
out.write_text(json.dumps({"N": 100, "width_over_a": 16.0, "rows": rows}, indent=1))
print(f"wrote {out}")
