"""Does the implicit springs' "auto" displacement limit (2e-3) change the paper's quantities?

``particles.displacement_limit = "auto"`` gives the implicit springs 2e-3 a per step (1e-3
before). Single trajectories differ (the error of one realisation after 0.01 strain is
~1e-3 a in position at 8 k_ref: ``stiff_springs.py``); what matters for the paper's question is
the ensemble. On the N = 150 dilation of ``rigid_limit.py`` (J 1.6e-3 -> 0.1, 8 k_ref: the
implicit springs, the same 10 pre-step states for each store), two branches differ only in the
limit::

    python benchmarks/rigid_limit.py branch --case dilation --count 150 --factor 8 \\
        --tag dmax1 --set particles.displacement_limit=1e-3
    python benchmarks/rigid_limit.py branch --case dilation --count 150 --factor 8 \\
        --tag dmax2 --set particles.displacement_limit=2e-3
    python benchmarks/displacement_limit_ensemble.py

Per strain after the step (0.01, 0.03, 0.1, 1): the mean and standard error over the
realisations of ``P_p(0)/P_ext`` and ``H/a`` for each limit, and their difference paired member
by member (each pair starts from the same state, so the paired error is the one that counts),
in units of its standard error. Writes ``benchmarks/results/displacement_limit_ensemble.json``.
"""

from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np

from granflow.runs.statistics import mean_stderr
from granflow.runs.store import open_run

HERE = Path(__file__).resolve().parent
RESULTS = Path(os.environ.get("GRANFLOW_BENCH_RESULTS", HERE / "results"))
STORES = RESULTS / "rigid_limit" / "dilation_N150"
STRAINS = (0.01, 0.03, 0.1, 1.0)
NAMES = ("Pp_bottom_over_Pext", "H_over_a")


def values(store: Path, name: str, strain: float) -> np.ndarray:
    run = open_run(store)
    return np.array([m.at_strain(name, strain) for m in run.members])


def main() -> None:
    a, b = STORES / "k8_dmax1.zarr", STORES / "k8_dmax2.zarr"
    out = {"stores": [str(a.relative_to(RESULTS)), str(b.relative_to(RESULTS))], "rows": []}
    print(f"N = 150 dilation, 8 k_ref, implicit springs: displacement limit 1e-3 vs 2e-3 "
          f"({len(open_run(a).members)} / {len(open_run(b).members)} realisations)")  # fmt: skip
    print(f"{'quantity':>20} {'strain':>6} {'1e-3':>16} {'2e-3':>16} {'paired 2e-3 - 1e-3':>22} "
          f"{'sigma':>6}")  # fmt: skip
    for name in NAMES:
        for s in STRAINS:
            x, y = values(a, name, s), values(b, name, s)
            mx, ex = mean_stderr(x)
            my, ey = mean_stderr(y)
            md, ed = mean_stderr(y - x)
            row = {
                "quantity": name,
                "strain": s,
                "dmax_1e-3": [float(mx), float(ex)],
                "dmax_2e-3": [float(my), float(ey)],
                "paired_difference": [float(md), float(ed)],
                "sigma": float(md / ed) if ed > 0 else float("nan"),
                "n": int(min(x.size, y.size)),
            }
            out["rows"].append(row)
            print(f"{name:>20} {s:6g} {mx:9.4g} +- {ex:<5.2g} {my:9.4g} +- {ey:<5.2g} "
                  f"{md:+12.3g} +- {ed:<7.2g} {row['sigma']:+6.1f}")  # fmt: skip
    path = RESULTS / "displacement_limit_ensemble.json"
    path.write_text(json.dumps(out, indent=1))
    print(f"wrote {path}")


if __name__ == "__main__":
    main()
