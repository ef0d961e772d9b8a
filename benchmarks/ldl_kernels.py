"""The scalar against the 3x3-block numba ``L D L^T`` of the lubricated solve, side by side.

On engine matrices: a ``particles-dilation`` layer of N = 150, 600 and 1500 disks (box
66 a * N / 600) grown and sheared 1 strain drag-only at J = 1.6e-3, then sheared 0.01 strain
with lubrication (explicit springs); the matrix, right-hand side and pattern of the last solve
of its solve state (``sim._lubricated.state``). On that one matrix, in this one process, the
old path (scalar :func:`ldl_numeric` / :func:`ldl_solve` / :func:`pcg_scalar_ldl` with SuperLU's
minimum degree on the scalar matrix) and the new one (:func:`block_ldl_numeric` /
:func:`block_ldl_solve` / :func:`pcg_ldl` with the minimum degree of the block graph, the wall
last): the numerical factorisation, one solve, and one iteration of the factor-reusing CG (the
cost of ``maxiter = 6`` less that of ``maxiter = 1``, over 5, at tolerance 0), each the best
of 15 interleaved batches; the fill of both orderings; the agreement of the two solutions and
their residuals.

    python benchmarks/ldl_kernels.py [--quick] [--step [--step-out FILE]] [--merge-step OLD NEW]

``--quick``: N = 150 and 600 only. ``--step``: instead of the kernels, one particle step end to
end with the granflow this script imports (the same lubricated N = 600 state, explicit and
``engine.springs = "implicit"``, 0.1 strain each, timed as ``implicit_springs.py``'s
``timed``), written to ``--step-out``: run it on two commits back to back to compare them
(``benchmarks/README.md``), then ``--merge-step OLD NEW`` adds the two to the results file.
Writes ``benchmarks/results/ldl_kernels.json``.
"""

from __future__ import annotations

import argparse
import json
import platform
import sys
import time
from pathlib import Path

import numpy as np
import scipy.sparse as sp

RESULTS = Path(__file__).parent / "results"
sys.path.insert(0, str(Path(__file__).resolve().parent))
from implicit_springs import prepared_state, scene, timed  # noqa: E402

import granflow  # noqa: E402
from granflow.particles.solver import Simulation  # noqa: E402

J = 1.6e-3


def engine_state(N):
    """A lubricated solve state of a sheared layer of ``N`` disks (module docstring)."""
    sim = Simulation.from_state(scene(N, J, "explicit"), prepared_state(N, J))
    sim.advance_to(sim.strain + 0.01, J)
    return sim._lubricated.state


def _batch_time(fn, reps):
    t0 = time.perf_counter()
    for _ in range(reps):
        fn()
    return (time.perf_counter() - t0) / reps


def compare(fns, reps, batches=15):
    """Seconds per call of each of ``fns`` (a dict): the best of ``batches`` batches of
    ``reps`` calls, the batches of the different ``fns`` interleaved (the machine is shared:
    the best batch is the least disturbed one)."""
    for fn in fns.values():
        fn()
    times = {k: [] for k in fns}
    for _ in range(batches):
        for k, fn in fns.items():
            times[k].append(_batch_time(fn, reps))
    return {k: float(np.min(v)) for k, v in times.items()}


def kernel_row(N):
    from granflow.particles.direct_solvers import ScalarLDLSolver, block_ldl_setup
    from granflow.particles.sparse_linalg import (
        block_ldl_numeric,
        block_ldl_solve,
        csr_matvec,
        ldl_numeric,
        ldl_solve,
        ldl_symbolic,
        pcg_ldl,
        pcg_scalar_ldl,
    )

    st = engine_state(N)
    indptr, indices, data, b = st.indptr, st.indices, st.data.copy(), st.rhs.copy()
    n = b.shape[0]
    sc = ScalarLDLSolver()
    sc.new_pattern(indptr, indices, n)
    sc.factor(data)
    f = block_ldl_setup(indptr, indices, n)
    nb = f.perm.shape[0]
    args_b = (n, f.bptr, f.bidx, f.bslot, data, f.perm, f.iperm, f.lp, f.parent, f.li, f.lx,
              f.dfac)  # fmt: skip
    args_s = (n, indptr, indices, data, sc.perm, sc.iperm, sc.lp, sc.parent, sc.li, sc.lx, sc.d)
    assert block_ldl_numeric(*args_b) == nb and ldl_numeric(*args_s) == n
    # the fill of the block ordering counted on the scalar matrix (each disk's dofs together)
    sperm = np.array([3 * k + c for k in f.perm for c in range(3) if 3 * k + c < n])
    siperm = np.empty_like(sperm)
    siperm[sperm] = np.arange(n)
    nnz_l_block_order = int(ldl_symbolic(n, indptr, indices, sperm, siperm)[0][-1])
    xs, xb = np.empty(n), np.empty(n)
    ws, wb = np.empty(n), np.empty(3 * nb)
    ldl_solve(n, sc.lp, sc.li, sc.lx, sc.d, sc.perm, b, xs, ws)
    block_ldl_solve(n, f.lp, f.li, f.lx, f.dfac, f.perm, b, xb, wb)
    a = sp.csr_matrix((data, indices, indptr), shape=(n, n))
    bn = float(np.linalg.norm(b))
    agreement = float(np.linalg.norm(xs - xb) / np.linalg.norm(xs))
    res_s = float(np.linalg.norm(b - a @ xs) / bn)
    res_b = float(np.linalg.norm(b - a @ xb) / bn)

    fact = compare(
        {"scalar": lambda: ldl_numeric(*args_s), "block": lambda: block_ldl_numeric(*args_b)},
        reps=max(2, 6000 // N),
    )
    solve = compare(
        {
            "scalar": lambda: ldl_solve(n, sc.lp, sc.li, sc.lx, sc.d, sc.perm, b, xs, ws),
            "block": lambda: block_ldl_solve(n, f.lp, f.li, f.lx, f.dfac, f.perm, b, xb, wb),
        },
        reps=max(10, 60000 // N),
    )
    x0 = np.zeros(n)

    def cg(kind, iters):
        def run():
            x = x0.copy()
            if kind == "scalar":
                pcg_scalar_ldl(indptr, indices, data, b, x, sc.lp, sc.li, sc.lx, sc.d, sc.perm,
                               0.0, iters)  # fmt: skip
            else:
                pcg_ldl(indptr, indices, data, b, x, f.lp, f.li, f.lx, f.dfac, f.perm, 0.0, iters)

        return run

    cgt = compare({f"{k}{i}": cg(k, i) for k in ("scalar", "block") for i in (1, 6)},
                  reps=max(5, 20000 // N))  # fmt: skip
    it = {k: (cgt[f"{k}6"] - cgt[f"{k}1"]) / 5 for k in ("scalar", "block")}
    q = np.empty(n)
    mv = compare({"matvec": lambda: csr_matvec(indptr, indices, data, xs, q)},
                 reps=max(10, 60000 // N))  # fmt: skip
    row = {
        "N": N,
        "n": n,
        "blocks": nb,
        "nnz_A": int(indices.shape[0]),
        "nnz_L_scalar": int(sc.lp[-1]),
        "nnz_L_block_order": nnz_l_block_order,
        "L_blocks": int(f.lp[-1]),
        "L_block_entries": 9 * int(f.lp[-1]),
        "factor_ms": {k: 1e3 * v for k, v in fact.items()},
        "solve_ms": {k: 1e3 * v for k, v in solve.items()},
        "cg_iteration_ms": {k: 1e3 * v for k, v in it.items()},
        "matvec_ms": 1e3 * mv["matvec"],
        "factor_ratio": fact["scalar"] / fact["block"],
        "solve_ratio": solve["scalar"] / solve["block"],
        "cg_iteration_ratio": it["scalar"] / it["block"],
        "solution_rel_difference": agreement,
        "residual_scalar": res_s,
        "residual_block": res_b,
    }
    print(f"{N:5d} {n:6d} {row['nnz_A']:7d} {row['nnz_L_scalar']:8d} {nnz_l_block_order:8d} "
          f"{row['L_block_entries']:8d} | {row['factor_ms']['scalar']:7.2f} "
          f"{row['factor_ms']['block']:6.2f} {row['factor_ratio']:5.2f} | "
          f"{row['solve_ms']['scalar']:6.3f} {row['solve_ms']['block']:6.3f} "
          f"{row['solve_ratio']:5.2f} | {row['cg_iteration_ms']['scalar']:6.3f} "
          f"{row['cg_iteration_ms']['block']:6.3f} {row['cg_iteration_ratio']:5.2f} | "
          f"{agreement:8.1e} {res_s:8.1e} {res_b:8.1e}", flush=True)  # fmt: skip
    return row


def step_rows(N=600, strain=0.1):
    """One step end to end with this granflow (module docstring)."""
    state = prepared_state(N, J)
    rows = []
    for springs in ("explicit", "implicit"):
        _, r = timed(N, J, springs, state, strain)
        r["granflow"] = str(Path(granflow.__file__).parent)
        rows.append(r)
        print(f"{springs:>9}: {r['seconds_per_strain']:.2f} s/strain, "
              f"{r['steps_per_strain']:.0f} steps/strain, "
              f"{1e3 * r['seconds_per_strain'] / r['steps_per_strain']:.3f} ms/step, "
              f"factorisations/step {r['factorisations_per_step_stage1']:.2f}+"
              f"{r['factorisations_per_step_plain']:.2f}", flush=True)  # fmt: skip
    return rows


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--step", action="store_true")
    ap.add_argument("--step-out", default=None)
    ap.add_argument(
        "--merge-step",
        nargs=2,
        metavar=("OLD", "NEW"),
        default=None,
        help="put two --step-out files (old, new commit) into the results file",
    )
    args = ap.parse_args()
    path = RESULTS / "ldl_kernels.json"
    if args.merge_step:
        old, new = (json.loads(Path(p).read_text()) for p in args.merge_step)
        out = json.loads(path.read_text())
        out["step"] = {"old": old, "new": new, "ratios": [
            {"springs": o["springs"],
             "time_per_step_old_over_new": (o["seconds_per_strain"] / o["steps_per_strain"])
             / (w["seconds_per_strain"] / w["steps_per_strain"]),
             "time_per_strain_old_over_new": o["seconds_per_strain"] / w["seconds_per_strain"]}
            for o, w in zip(old, new)
        ]}  # fmt: skip
        for r in out["step"]["ratios"]:
            print(r)
        path.write_text(json.dumps(out, indent=1) + "\n")
        return
    print("granflow from", Path(granflow.__file__).parent)
    if args.step:
        rows = step_rows()
        if args.step_out:
            Path(args.step_out).write_text(json.dumps(rows, indent=1))
        return
    sizes = (150, 600) if args.quick else (150, 600, 1500)
    print("    N      n   nnz(A)  nnzL(s) nnzL(b-order) L blocks*9 | factor ms: scalar block "
          "ratio | solve ms: scalar block ratio | CG it ms: scalar block ratio | "
          "|xs-xb|/|xs| res_s res_b")  # fmt: skip
    rows = [kernel_row(N) for N in sizes]
    out = {
        "meta": {
            "python": platform.python_version(),
            "machine": platform.machine(),
            "numpy": np.__version__,
            "J": J,
            "what": "best of 15 interleaved batches, one process; engine matrices of a "
            "sheared lubricated layer (module docstring)",
        },
        "kernels": rows,
    }
    if not args.quick:
        RESULTS.mkdir(exist_ok=True)
        if path.exists():  # keep the end-to-end table of --merge-step
            old = json.loads(path.read_text())
            if "step" in old:
                out["step"] = old["step"]
        path.write_text(json.dumps(out, indent=1) + "\n")
        print("wrote", path)


if __name__ == "__main__":
    main()
