"""What the zarr run store costs beside the solver, side by side in one run.

For the default ``dilation`` scene with both closures (continuum engine, 200 cells, strain 50)
this runs each case ``--repeat`` times in memory (``granflow.run(scene)``, a MemoryHook) and
into a run store (``granflow.run(scene, out)``), and reports the solver time (without hooks),
the time in the hooks (store writer + progress), and the whole wall time, as medians. Then the
cost of the writer's primitives: ``start`` (creating the store), one flush of a batch of
records, one profile. Writes ``benchmarks/results/store_overhead.json``.

    python benchmarks/store_overhead.py [--repeat 5]
"""

from __future__ import annotations

import argparse
import json
import statistics
import tempfile
import time
from pathlib import Path

import numpy as np

from granflow import load_scene
from granflow.hooks import ProfileRecord, RunInfo
from granflow.runs.run import run
from granflow.runs.store import StoreWriter


def _median(xs):
    return statistics.median(xs)


def whole_runs(repeat: int, tmp: Path) -> list[dict]:
    rows = []
    for law in ("darcy-reynolds", "steady-state"):
        overrides = [] if law == "darcy-reynolds" else [f"closure.law={law}"]
        scene = load_scene("dilation", overrides)
        run(scene, progress=False)  # warm-up: numba cache load, imports
        for where in ("memory", "store"):
            solver, hooks, wall = [], [], []
            for k in range(repeat):
                out = None if where == "memory" else tmp / f"{law}-{k}.zarr"
                t0 = time.perf_counter()
                r = run(scene, out, progress=False)
                wall.append(time.perf_counter() - t0)
                solver.append(r.attrs["solver_seconds"])
                hooks.append(r.attrs["hook_seconds"])
            rows.append(
                {
                    "closure": law,
                    "output": where,
                    "records": int(r.series["strain"].size),
                    "profiles": int(r.profiles["strain"].size),
                    "solver_s": _median(solver),
                    "hooks_s": _median(hooks),
                    "wall_s": _median(wall),
                }
            )
    return rows


def primitives(repeat: int, tmp: Path) -> dict:
    scene = load_scene("dilation")
    info = RunInfo("continuum", scene.to_dict(), 200, extra_series=("dt",))
    rec = {"strain": 0.1, "J_ext": 0.1, "H_over_a": 33.0, "phi_mean": 0.7, "dt": 1e-3}
    prof = ProfileRecord(0.1, np.linspace(0, 33, 200), np.full(200, 0.7), np.ones(200))
    start, flush, profile = [], [], []
    for k in range(repeat):
        w = StoreWriter(tmp / f"prim-{k}.zarr", flush_seconds=3600.0)
        t0 = time.perf_counter()
        w.start(info)
        start.append(time.perf_counter() - t0)
        for _ in range(100):
            w.record(rec)
        t0 = time.perf_counter()
        w.flush()
        flush.append(time.perf_counter() - t0)
        t0 = time.perf_counter()
        w.profile(prof)
        profile.append(time.perf_counter() - t0)
        w.finish("complete")
    return {
        "start_s": _median(start),
        "flush_100_records_s": _median(flush),
        "profile_s": _median(profile),
        "series_arrays": 7 + 1 + 1,
    }


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=5)
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as d:
        rows = whole_runs(args.repeat, Path(d))
        prim = primitives(args.repeat, Path(d))
    print(
        f"{'closure':16s} {'output':7s} {'records':>7s} {'solver s':>9s} {'hooks s':>8s} "
        f"{'wall s':>7s}"
    )
    for r in rows:
        print(
            f"{r['closure']:16s} {r['output']:7s} {r['records']:7d} {r['solver_s']:9.4f} "
            f"{r['hooks_s']:8.4f} {r['wall_s']:7.4f}"
        )
    for law in ("darcy-reynolds", "steady-state"):
        mem = next(r for r in rows if r["closure"] == law and r["output"] == "memory")
        st = next(r for r in rows if r["closure"] == law and r["output"] == "store")
        print(f"{law}: wall(store)/wall(memory) = {st['wall_s'] / mem['wall_s']:.2f}")
    print(
        f"writer: start {prim['start_s'] * 1e3:.1f} ms, flush of 100 records "
        f"{prim['flush_100_records_s'] * 1e3:.1f} ms ({prim['series_arrays']} arrays), "
        f"one profile {prim['profile_s'] * 1e3:.1f} ms"
    )
    out = Path(__file__).parent / "results" / "store_overhead.json"
    out.parent.mkdir(exist_ok=True)
    out.write_text(json.dumps({"runs": rows, "writer": prim, "repeat": args.repeat}, indent=2))
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
