"""The continuum engine's Newton solve: numba block-Thomas against LAPACK's banded solver.

The Jacobian of one implicit step is 2x2 block tridiagonal (unknowns ``(v_i, ln P_i)`` per
cell). ``granflow.continuum.kernels.block_thomas_work`` solves it in numba; the alternative is
:func:`scipy.linalg.solve_banded` (LAPACK ``gbsv``, partial pivoting) on the interleaved system
with bandwidths (3, 3). Both are timed side by side on the same systems (a real Jacobian of the
default dilation scene at strain 0+, assembled by the engine), for 50 to 3200 cells; the
solutions are compared. Times are the best of many repetitions.

    python benchmarks/continuum_banded.py
"""

from __future__ import annotations

import json
import time
from pathlib import Path

import numpy as np
import scipy.linalg

import granflow
from granflow.continuum import kernels
from granflow.continuum.solver import ContinuumEngine

RESULTS = Path(__file__).parent / "results"


def jacobian(cells):
    """A step Jacobian (strain 0+, step 1e-3) of the default scene, as blocks and residual."""
    eng = ContinuumEngine(granflow.load_scene("dilation", [f"engine.cells={cells}"]))
    v, q = eng.initial()
    eng.flux(v, q, 10.0)
    F, Fphi, Fdot, FP = eng.closure_terms(v, q, eng.f)
    kernels.assemble_step(
        v, q, v, 1e-3, eng.f, *eng.bands, F, Fphi, Fdot, FP, eng.A, eng.B, eng.C, eng.r
    )
    return eng.A.copy(), eng.B.copy(), eng.C.copy(), eng.r.copy()


def best(fn, args, reps):
    t = np.inf
    for _ in range(reps):
        t0 = time.perf_counter()
        fn(*args)
        t = min(t, time.perf_counter() - t0)
    return t


def main():
    rows = []
    print(f"{'cells':>6} {'block-Thomas us':>16} {'solve_banded us':>16} {'+ to banded us':>15}"
          f" {'ratio':>7} {'max rel diff':>13}")  # fmt: skip
    for cells in (50, 200, 800, 3200):
        A, B, C, r = jacobian(cells)
        x = np.zeros_like(r)
        Cp, dp = np.empty_like(A), np.empty_like(r)
        kernels.block_thomas_work(A, B, C, r, x, Cp, dp)
        ab = kernels.blocks_to_banded(A, B, C)
        ref = scipy.linalg.solve_banded((3, 3), ab, r.ravel())
        diff = float(np.max(np.abs(x.ravel() - ref)) / np.max(np.abs(ref)))
        reps = 2000 if cells <= 200 else 300
        t_bt = best(kernels.block_thomas_work, (A, B, C, r, x, Cp, dp), reps)
        t_sb = best(scipy.linalg.solve_banded, ((3, 3), ab, r.ravel()), reps)
        t_conv = best(kernels.blocks_to_banded, (A, B, C), reps)
        rows.append(
            {
                "cells": cells,
                "block_thomas_seconds": t_bt,
                "solve_banded_seconds": t_sb,
                "to_banded_seconds": t_conv,
                "max_rel_diff": diff,
            }
        )
        print(
            f"{cells:6d} {t_bt * 1e6:16.2f} {t_sb * 1e6:16.2f} {t_conv * 1e6:15.2f}"
            f" {(t_sb + t_conv) / t_bt:7.1f} {diff:13.1e}"
        )
    RESULTS.mkdir(exist_ok=True)
    out = RESULTS / "continuum_banded.json"
    out.write_text(json.dumps({"rows": rows}, indent=1))
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
