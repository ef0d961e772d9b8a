"""The paper's Figs. 5 and 7 with particle points (granflow.study.collapse), resumable.

For each J_i and layer size one lubricated pre-shear (the source) keeps restart states
``--spacing`` strain apart; for each J_f a branch ensemble of ``--realizations`` members (one
per kept state) re-equilibrates at ``--factor`` times the source's auto stiffness and steps to
J_f; P_p(0)/P_ext at strain 0.01 (mean and standard error over the members) is compared with
both continuum models on each branch's own pre-step state (H_i, kappa). The module docstring of
``granflow.study.collapse`` says how and why.

    python benchmarks/paper_figures.py                     # the paper's grid: days of CPU
    python benchmarks/paper_figures.py --size 36=150,16.5 --size 72=300,16.5 --tag narrow \\
        --pair 1.6e-3,0.1 --pair 1.6e-3,1e-4 --pair 1e-2,0.1 --pair 1e-2,1e-3  # about an hour
    python benchmarks/paper_figures.py --quick             # 40 disks: a minute

Sizes ``--size H=N,W``: nominal H/a (a label), the disk count N and the box width l_x/a (the
paper: 33=600,66 68=1000,53.4 140=1500,38.9). Results: ``benchmarks/results/paper_figures_<tag>
.json`` and ``.png`` (the table, the settings, the CPU time per store), the stores under
``benchmarks/results/paper_figures/<tag>/`` (rerunning the same command resumes or reuses them).
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

from granflow.runs.store import open_run
from granflow.study import collapse as C

HERE = Path(__file__).resolve().parent
RESULTS = Path(os.environ.get("GRANFLOW_BENCH_RESULTS", HERE / "results"))


def _size(text: str) -> tuple[float, tuple[int, float]]:
    try:
        h, _, nw = text.partition("=")
        n, w = nw.split(",")
        return float(h), (int(n), float(w))
    except ValueError:
        raise SystemExit(f"--size: expected H=N,W such as 33=600,66, got {text!r}") from None


def _pair(text: str) -> tuple[float, float]:
    try:
        a, b = (float(x) for x in text.split(","))
    except ValueError:
        raise SystemExit(f"--pair: expected J_i,J_f such as 1.6e-3,0.1, got {text!r}") from None
    return a, b


def cpu_seconds(out_dir: Path) -> dict[str, float]:
    """Solver seconds of each store (the members' sum for an ensemble)."""
    out = {}
    for p in sorted(out_dir.glob("*.zarr")):
        run = open_run(p)
        members = run.members or [run]
        out[p.name] = float(sum(m.attrs.get("solver_seconds", 0.0) for m in members))
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--quick", action="store_true", help="40 disks, 2 realisations")
    ap.add_argument("--pair", type=_pair, action="append", help="J_i,J_f (repeatable)")
    ap.add_argument("--J-initial", type=float, nargs="+", help="with --ratio: a product grid")
    ap.add_argument("--ratio", type=float, nargs="+", help="J_f/J_i (default: PAPER_PAIRS)")
    ap.add_argument("--size", type=_size, action="append", help="H=N,W (repeatable)")
    ap.add_argument("--realizations", type=int, default=5)
    ap.add_argument("--spacing", type=float, default=2.0)
    ap.add_argument("--settle", type=float, default=10.0)
    ap.add_argument("--reeq", type=float, default=0.5)
    ap.add_argument("--factor", type=float, default=4.0, help="stiffness / k_ref (module doc)")
    ap.add_argument("--workers", type=int, default=1, help="> 1: local worker processes")
    ap.add_argument("--scheduler", help="a dask.distributed scheduler address or file")
    ap.add_argument("--tag", default="")
    args = ap.parse_args(argv)
    if args.quick:
        sizes = {15.0: (40, 10.0)}
        st = C.Settings(realizations=2, spacing=0.1, settle=0.2, reeq=0.05, strain=0.01,
                        factor=args.factor, workers=args.workers)  # fmt: skip
        steps = C.grid([1e-2], [0.1, 10.0], sizes)
        tag = "quick"
    else:
        sizes = dict(args.size) if args.size else dict(C.SIZES)
        st = C.Settings(realizations=args.realizations, spacing=args.spacing,
                        settle=args.settle, reeq=args.reeq, factor=args.factor,
                        workers=args.workers)  # fmt: skip
        if args.pair:
            steps = C.steps(args.pair, sizes)
        elif args.J_initial or args.ratio:
            steps = C.grid(args.J_initial or [1.6e-3], args.ratio or [10.0], sizes)
        else:
            steps = C.steps(C.PAPER_PAIRS, sizes)
        tag = args.tag or "paper"
    out_dir = RESULTS / "paper_figures" / tag
    t0 = time.perf_counter()
    result = C.run_collapse(
        out_dir, steps, settings=st, sizes=sizes, progress=False, client=args.scheduler
    )
    result["wall_seconds_this_call"] = time.perf_counter() - t0
    result["solver_seconds"] = cpu_seconds(out_dir)
    print(C.format_table(result))
    total = sum(result["solver_seconds"].values())
    print(f"\nsolver time summed over stores and members: {total:.0f} s")
    path = RESULTS / f"paper_figures_{tag}.json"
    path.write_text(json.dumps(result, indent=1, default=float))
    C.figure(result, path.with_suffix(".png"))
    print(f"written {path} and its figure")
    return 0


if __name__ == "__main__":
    sys.exit(main())
