"""Does a longer step of the implicit springs change the paper's quantities?

The accuracy-for-steps table (``particles_step_accuracy.py``, one realisation per setting)
suggested a displacement limit of 2e-3 a for the implicit springs (1e-3 is the default), at
half the steps. Single trajectories differ (the error of one realisation after 0.01 strain is
~1e-3 a in position at 8 k_ref: ``stiff_springs.py``); what matters for the paper's question is
the ensemble. On the N = 150 dilation of ``rigid_limit.py`` (J 1.6e-3 -> 0.1, 8 k_ref: the
implicit springs, the same 10 pre-step states for each store), the branches differ only in the
limit (a third at 5e-4, if present, is compared with 1e-3 the same way)::

    python benchmarks/rigid_limit.py branch --case dilation --count 150 --factor 8 \\
        --tag dmax1 --set particles.displacement_limit=1e-3
    python benchmarks/rigid_limit.py branch --case dilation --count 150 --factor 8 \\
        --tag dmax2 --set particles.displacement_limit=2e-3
    python benchmarks/rigid_limit.py branch --case dilation --count 150 --factor 8 \\
        --tag dmax05 --set particles.displacement_limit=5e-4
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
    base = STORES / "k8_dmax1.zarr"
    others = [
        (lim, STORES / f"k8_{tag}.zarr") for lim, tag in (("2e-3", "dmax2"), ("5e-4", "dmax05"))
    ]
    others = [(lim, p) for lim, p in others if (p / "zarr.json").exists()]
    out = {"stores": [str(p.relative_to(RESULTS)) for p in (base, *(p for _, p in others))],
           "rows": []}  # fmt: skip
    print(
        "N = 150 dilation, 8 k_ref, implicit springs: each limit against 1e-3, paired member "
        "by member (mean +- standard error over the realisations)"
    )
    print(f"{'limit':>5} {'quantity':>20} {'strain':>6} {'1e-3':>16} {'this limit':>16} "
          f"{'paired difference':>20} {'sigma':>6}")  # fmt: skip
    for lim, store in others:
        for name in NAMES:
            for s in (0.0, *STRAINS):
                x, y = values(base, name, s), values(store, name, s)
                mx, ex = mean_stderr(x)
                my, ey = mean_stderr(y)
                md, ed = mean_stderr(y - x)
                row = {
                    "limit": float(lim),
                    "quantity": name,
                    "strain": s,
                    "dmax_1e-3": [float(mx), float(ex)],
                    "this_limit": [float(my), float(ey)],
                    "paired_difference": [float(md), float(ed)],
                    "sigma": float(md / ed) if ed > 0 else float("nan"),
                    "n": int(min(x.size, y.size)),
                }
                out["rows"].append(row)
                print(f"{lim:>5} {name:>20} {s:6g} {mx:9.4g} +- {ex:<5.2g} {my:9.4g} +- "
                      f"{ey:<5.2g} {md:+10.3g} +- {ed:<7.2g} {row['sigma']:+6.1f}")  # fmt: skip
    path = RESULTS / "displacement_limit_ensemble.json"
    path.write_text(json.dumps(out, indent=1))
    print(f"wrote {path}")


if __name__ == "__main__":
    main()
