"""Scaling of a sweep of short particle runs over 1 and 2 workers, side by side in one run.

The sweep: ``particles-dilation`` reduced to N = 80 disks (drag only, pre-shear 0.3, strain
0.4 after the step), ``--points`` values of ``protocol.J_final`` times ``--realizations``
members each, into a sweep store. It runs

- on a dask.distributed cluster (``LocalCluster(processes=True)``, one thread per worker) of
  1 and of 2 workers, and
- on the embedded executor: in this process (``workers=1``) and in 2 local worker processes,

after one warm-up member (numba's cache compiled and loaded). Each case is timed
``--repeat`` times, interleaved, and the median kept. Reported: the wall time of the sweep,
the members' own seconds summed (from the manifest), the speed-up ``T(1) / T(2)`` and the
scaling efficiency ``T(1) / (2 T(2))``, and the overhead ``T(1) - sum(member seconds)`` of
the one-worker cases, and how busy two workers were, ``sum(member seconds) / (2 T(2))``.
Writes ``benchmarks/results/sweep_scaling.json``.

    python benchmarks/sweep_scaling.py [--points 4] [--realizations 2] [--repeat 3]

The machine's own load (``os.getloadavg`` before and after) is stored beside the numbers: on a
machine whose cores are busy with other jobs two workers cannot run twice as fast.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import tempfile
import time
from pathlib import Path

import granflow
from granflow.runs.ensemble import sweep
from granflow.runs.sweep import product

OVERRIDES = {
    "particles.lubrication": False,
    "particles.count": 80,
    "particles.width_over_a": 14.0,
    "particles.preshear_strain": 0.3,
    "protocol.J_initial": 1e-2,
    "protocol.strain": 0.4,
    "protocol.record_profiles_at": [0.0, 0.4],
    "protocol.first_record": 1e-3,
    "protocol.records_per_decade": 5,
}


def one_sweep(scene, points, realizations, tmp: Path, label: str, **where) -> dict:
    out = tmp / f"{label}-{time.monotonic_ns()}.zarr"
    t0 = time.perf_counter()
    res = sweep(scene, points, out, realizations=realizations, progress=False, **where)
    wall = time.perf_counter() - t0
    assert res.stored_status == "complete", res.manifest
    members = sum(float(e["seconds"]) for e in res.manifest)
    workers = sorted({e["worker"] for e in res.manifest})
    return {"wall": wall, "member_seconds": members, "workers_used": len(workers)}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--points", type=int, default=4)
    ap.add_argument("--realizations", type=int, default=2)
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument(
        "-o", "--out", default=str(Path(__file__).parent / "results" / "sweep_scaling.json")
    )
    args = ap.parse_args(argv)

    from distributed import Client, LocalCluster

    scene = granflow.load_scene("particles-dilation", OVERRIDES)
    Js = [1e-2 * (1 + k) for k in range(args.points)]
    points = product({"protocol.J_final": Js})
    load_before = os.getloadavg()
    with tempfile.TemporaryDirectory() as d:
        tmp = Path(d)
        granflow.run(scene, progress=False)  # warm-up: numba's cache
        clusters = {}
        for n in (1, 2):
            cl = LocalCluster(
                n_workers=n, threads_per_worker=1, processes=True, dashboard_address=None
            )
            clusters[n] = (cl, Client(cl))
            clusters[n][1].run(lambda: granflow.run(scene, progress=False) and None)  # warm
        cases = {
            "dask-1": {"client": None},
            "dask-2": {"client": None},
            "local-1": {"workers": 1},
            "local-2": {"workers": 2},
        }
        times: dict[str, list[dict]] = {k: [] for k in cases}
        for rep in range(args.repeat):
            for name in cases:
                where = dict(cases[name])
                if name.startswith("dask"):
                    where["client"] = clusters[int(name[-1])][1]
                r = one_sweep(scene, points, args.realizations, tmp, name, **where)
                times[name].append(r)
                secs = r["member_seconds"]
                print(f"repeat {rep}: {name:8s} {r['wall']:7.2f} s  (members {secs:.1f} s)")
        for cl, client in clusters.values():
            client.close()
            cl.close()
    load_after = os.getloadavg()

    def med(name, key):
        return statistics.median(r[key] for r in times[name])

    summary = {}
    for kind in ("dask", "local"):
        t1, t2 = med(f"{kind}-1", "wall"), med(f"{kind}-2", "wall")
        summary[kind] = {
            "wall_1_worker_s": t1,
            "wall_2_workers_s": t2,
            "speedup": t1 / t2,
            "efficiency": t1 / (2 * t2),
            "member_seconds_1_worker": med(f"{kind}-1", "member_seconds"),
            "member_seconds_2_workers": med(f"{kind}-2", "member_seconds"),
            "overhead_1_worker_s": t1 - med(f"{kind}-1", "member_seconds"),
            "workers_used_with_2": max(r["workers_used"] for r in times[f"{kind}-2"]),
        }
        # how busy the two workers were: their members' seconds over 2 T(2) (1: no idle
        # worker; the members' own seconds grow when the cores are shared with other jobs)
        summary[kind]["busy_fraction_2_workers"] = summary[kind]["member_seconds_2_workers"] / (
            2 * t2
        )
    result = {
        "benchmark": "sweep_scaling",
        "granflow_version": granflow.__version__,
        "scene": "particles-dilation",
        "overrides": OVERRIDES,
        "points": len(points),
        "realizations": args.realizations,
        "members": len(points) * args.realizations,
        "repeat": args.repeat,
        "cpu_count": os.cpu_count(),
        "loadavg_before": load_before,
        "loadavg_after": load_after,
        "runs": times,
        "summary": summary,
    }
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    Path(args.out).write_text(json.dumps(result, indent=1))
    print()
    print(f"{'executor':8s} {'T(1) s':>8s} {'T(2) s':>8s} {'speed-up':>9s} {'efficiency':>10s}")
    for kind, s in summary.items():
        print(f"{kind:8s} {s['wall_1_worker_s']:8.2f} {s['wall_2_workers_s']:8.2f} "
              f"{s['speedup']:9.2f} {s['efficiency']:10.2f}")  # fmt: skip
    print(f"load average before {load_before}, after {load_after}; wrote {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
