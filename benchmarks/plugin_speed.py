"""Plugin laws on the fast path: continuum solver time of built-in laws against plugin laws.

Issue 12: a plugin closure or drag written as in the README's "Writing a plugin" must run
within 1.2x of the built-in law's solver time for the same physics. On the ``dilation`` scene
(200 cells, strain 50) this times ``ContinuumEngine(scene).run(hook)``, a memory hook, for:

- ``darcy-reynolds`` (built-in) against ``darcy-reynolds-phi`` (the granflow-gamma0-phi
  plugin) at ``alpha = 0, gamma0_c = 0.48``, the same physics, with its kernel and on the
  Python fallback (the plugin's class with ``kernel = None``: a plugin that gives no kernel);
- ``stokes`` (built-in, R = 6) against ``hindered`` (granflow-hindered-drag) at ``n = 0``
  (the same physics through the phi-dependent drag path) and at ``n = 3``, with its kernel and
  on the fallback.

Each tree is timed by a worker process that warms the numba cache and its kernels first (an
untimed run of every case); rounds alternate between the workers and go through the cases in
a rotating order, ``--repeats`` rounds; medians are reported and ratios are taken to the
built-in law of the same tree. ``--before REV`` adds a worker on ``git archive REV``
(granflow and the plugins as they were), the same cases, interleaved with the current tree.

Cold start (``--cold``, default on): the first run of one scene per law in a fresh process with
an empty numba cache (``NUMBA_CACHE_DIR`` a new temporary directory), wall and CPU time, and
the time the law adds in a fresh process whose cache already holds the built-in laws' code
(what a user pays the first time a plugin is used). ``benchmarks/cold_start.py`` measures the
cold start in full (before/after trees, particles too); the committed result was run with
``--no-cold``.

    python benchmarks/plugin_speed.py [--repeats 15] [--before HEAD~3] [--no-cold]

Writes ``benchmarks/results/plugin_speed.json``.
"""

from __future__ import annotations

import argparse
import datetime
import json
import os
import platform
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
SCENE = "dilation"

#: case name -> (overrides, fallback: run the plugin class with ``kernel = None``)
CASES = {
    "darcy-reynolds (built-in)": (["closure.law=darcy-reynolds", "closure.gamma0=0.48"], False),
    "gamma0-phi alpha=0": (
        ["closure.law=darcy-reynolds-phi", "closure.alpha=0", "closure.gamma0_c=0.48"],
        False,
    ),
    "gamma0-phi alpha=0, fallback": (
        ["closure.law=darcy-reynolds-phi", "closure.alpha=0", "closure.gamma0_c=0.48"],
        True,
    ),
    "stokes (built-in)": (["drag.law=stokes", "drag.resistance=6"], False),
    "hindered n=0+": (["drag.law=hindered", "drag.n=1e-300", "drag.R0=6"], False),
    "hindered n=3": (["drag.law=hindered", "drag.n=3", "drag.R0=6"], False),
    "hindered n=3, fallback": (["drag.law=hindered", "drag.n=3", "drag.R0=6"], True),
}
BASELINE = {
    "gamma0-phi alpha=0": "darcy-reynolds (built-in)",
    "gamma0-phi alpha=0, fallback": "darcy-reynolds (built-in)",
    "hindered n=0+": "stokes (built-in)",
    "hindered n=3": "stokes (built-in)",
    "hindered n=3, fallback": "stokes (built-in)",
}
TARGET = 1.2


# ----------------------------------------------------------------------------- worker


def _scene(overrides, fallback):
    import attrs

    import granflow

    sc = granflow.load_scene(SCENE, overrides)
    if fallback:
        for section in ("closure", "drag"):
            law = getattr(sc, section)
            if type(law).__module__.startswith("granflow_"):
                # the same plugin law, as a plugin author would write it without a kernel
                slow = attrs.frozen(type(type(law).__name__ + "NoKernel", (type(law),), {}))
                slow.kernel = None
                values = {f.name: getattr(law, f.name) for f in attrs.fields(type(law)) if f.init}
                sc = attrs.evolve(sc, **{section: slow(**values)})
    return sc


def worker(names):
    """Time the cases on request: one line ``go`` on stdin -> one JSON line of seconds."""
    import numpy as np

    from granflow.continuum.solver import ContinuumEngine
    from granflow.hooks import MemoryHook

    scenes = {}
    for name in names:
        over, fallback = CASES[name]
        if fallback and not _has_kernels():
            continue  # the tree before the kernels: every plugin is on the Python path
        scenes[name] = _scene(over, fallback)
    checks = {}
    for name, sc in scenes.items():  # warm: compile or load every kernel, check the result
        hook = MemoryHook()
        ContinuumEngine(sc).run(hook)
        checks[name] = float(np.asarray(hook.series["Pp_bottom_over_Pext"])[-1])
    print(json.dumps({"ready": True, "checks": checks}), flush=True)
    for line in sys.stdin:
        order = json.loads(line)
        out = {}
        for name in order:
            if name not in scenes:
                continue
            engine = ContinuumEngine(scenes[name])
            t0 = time.perf_counter()
            engine.run(MemoryHook())
            out[name] = time.perf_counter() - t0
        print(json.dumps(out), flush=True)


def _has_kernels():
    try:
        import granflow.laws.kernels  # noqa: F401
    except ImportError:
        return False
    return True


def _start(env, names):
    p = subprocess.Popen(
        [sys.executable, __file__, "--worker", *names],
        stdin=subprocess.PIPE,
        stdout=subprocess.PIPE,
        text=True,
        env=env,
        cwd=tempfile.gettempdir(),
    )
    ready = json.loads(p.stdout.readline())
    return p, ready["checks"]


def _tree_env(rev):
    """An environment importing granflow and the plugins from ``git archive rev``."""
    tmp = Path(tempfile.mkdtemp(prefix="plugin-speed-"))
    archive = subprocess.run(
        ["git", "archive", rev, "granflow", "plugins"], cwd=ROOT, check=True, capture_output=True
    ).stdout
    subprocess.run(["tar", "-x", "-C", str(tmp)], input=archive, check=True)
    paths = [
        tmp,
        tmp / "plugins/granflow-gamma0-phi/src",
        tmp / "plugins/granflow-hindered-drag/src",
    ]
    env = dict(os.environ, PYTHONPATH=os.pathsep.join(map(str, paths)), PYTHONWARNINGS="ignore")
    return env


# ----------------------------------------------------------------------------- cold start

COLD = {
    "darcy-reynolds": ["closure.law=darcy-reynolds"],
    "steady-state": ["closure.law=steady-state"],
    "gamma0-phi": ["closure.law=darcy-reynolds-phi", "closure.alpha=1"],
    "hindered": ["drag.law=hindered", "drag.n=3"],
}
COLD_CHILD = """
import sys, time, resource
import granflow
from granflow.continuum.solver import ContinuumEngine
from granflow.hooks import MemoryHook
sc = granflow.load_scene({scene!r}, {over!r})
c0, t0 = resource.getrusage(resource.RUSAGE_SELF), time.perf_counter()
ContinuumEngine(sc).run(MemoryHook())
t1, c1 = time.perf_counter(), resource.getrusage(resource.RUSAGE_SELF)
engine = ContinuumEngine(sc); t2 = time.perf_counter(); engine.run(MemoryHook())
print(t1 - t0, (c1.ru_utime + c1.ru_stime) - (c0.ru_utime + c0.ru_stime), time.perf_counter() - t2)
"""


def cold_start(law, cache_dir):
    code = COLD_CHILD.format(scene=SCENE, over=COLD[law])
    env = dict(os.environ, NUMBA_CACHE_DIR=str(cache_dir))
    out = subprocess.run(
        [sys.executable, "-c", code], env=env, capture_output=True, text=True, check=True
    ).stdout.split()
    first, cpu, warm = map(float, out[-3:])
    return {"first_run_s": first, "first_run_cpu_s": cpu, "warm_run_s": warm}


# ----------------------------------------------------------------------------- main


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--repeats", type=int, default=15)
    ap.add_argument("--before", default=None, help="git revision to time beside this tree")
    ap.add_argument("--no-cold", action="store_true", help="skip the cold-start compile times")
    ap.add_argument("--out", default=str(HERE / "results" / "plugin_speed.json"))
    ap.add_argument("--worker", nargs="*", default=None, help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.worker is not None:
        worker(args.worker)
        return

    names = list(CASES)
    trees = {"after": dict(os.environ)}
    if args.before:
        trees["before"] = _tree_env(args.before)
    workers, checks = {}, {}
    for tag, env in trees.items():
        workers[tag], checks[tag] = _start(env, names)
    times = {tag: {n: [] for n in names} for tag in trees}
    for r in range(args.repeats):
        order = names[r % len(names) :] + names[: r % len(names)]
        tags = list(trees) if r % 2 == 0 else list(trees)[::-1]
        for tag in tags:
            p = workers[tag]
            p.stdin.write(json.dumps(order) + "\n")
            p.stdin.flush()
            for n, t in json.loads(p.stdout.readline()).items():
                times[tag][n].append(t)
    for p in workers.values():
        p.stdin.close()
        p.wait()

    med = {tag: {n: statistics.median(v) for n, v in tt.items() if v} for tag, tt in times.items()}
    rows = []
    print(f"solver time of the {SCENE} scene, median of {args.repeats} interleaved rounds (ms)")
    head = f"{'case':32s}" + "".join(f"{tag:>10s} {'ratio':>7s}" for tag in trees)
    print(head)
    for n in names:
        line = f"{n:32s}"
        row = {"case": n}
        for tag in trees:
            t = med[tag].get(n)
            base = med[tag].get(BASELINE.get(n, n))
            ratio = t / base if t is not None and base else None
            line += f"{t * 1e3:10.2f} {ratio:7.2f}" if t is not None else f"{'-':>10s} {'':>7s}"
            row[tag] = {"median_s": t, "ratio_to_builtin": ratio, "all_s": times[tag][n]}
        rows.append(row)
        print(line)
    if "before" in trees:
        print("after/before:", {n: round(med["after"][n] / med["before"][n], 2)
                                for n in names if n in med["before"]})  # fmt: skip

    cold = {}
    if not args.no_cold:
        print("\ncold start: first run in a fresh process (s; CPU s)")
        for law in COLD:
            with tempfile.TemporaryDirectory() as d:
                cold[law] = {"empty_cache": cold_start(law, d)}
        with tempfile.TemporaryDirectory() as d:
            cold_start("darcy-reynolds", d)  # the built-ins' code in the cache
            for law in ("steady-state", "gamma0-phi", "hindered"):
                cold[law]["builtins_cached"] = cold_start(law, d)
        for law, v in cold.items():
            e = v["empty_cache"]
            line = (
                f"{law:16s} empty cache {e['first_run_s']:7.2f} ({e['first_run_cpu_s']:6.2f} CPU)"
            )
            if "builtins_cached" in v:
                b = v["builtins_cached"]
                line += (
                    f"   built-ins cached {b['first_run_s']:7.2f} ({b['first_run_cpu_s']:6.2f} CPU)"
                )
            print(line + f"   warm {e['warm_run_s'] * 1e3:.1f} ms")

    result = {
        "benchmark": "plugin_speed",
        "date": datetime.datetime.now().isoformat(timespec="seconds"),
        "machine": {
            "platform": platform.platform(),
            "cpus": os.cpu_count(),
            "load": os.getloadavg(),
        },
        "scene": SCENE,
        "repeats": args.repeats,
        "before": args.before,
        "target_ratio": TARGET,
        "cases": rows,
        "checks_Pp_bottom_over_Pext_at_end": checks,
        "cold_start": cold,
    }
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    Path(args.out).write_text(json.dumps(result, indent=1) + "\n")
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
