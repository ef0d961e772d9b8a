"""Cold start: the first continuum and particle runs in a fresh process (issue 14, item 4).

Each measurement is a new Python process importing granflow from one tree, with its own
``NUMBA_CACHE_DIR``:

- ``empty``: an empty cache (a fresh install, or CI from a fresh venv: everything compiles);
- ``warm``: a second process on the same cache (everything loads);
- ``second run``: the same run again in the process of the ``empty`` measurement;
- ``new law``: the cache already holds what the built-in Darcy–Reynolds run needs (one
  untimed run first), then the law's first run (what a user pays the first time a law is
  used; for the built-in steady-state closure too).

Continuum: the ``dilation`` scene (200 cells, strain 50) per law: ``darcy-reynolds`` (the
scene's), ``steady-state``, the ``granflow-gamma0-phi`` plugin closure (``alpha = 1``), the
``granflow-hindered-drag`` plugin (``n = 3``). Particles: ``particles-dilation`` at a tiny
size (the ``--quick`` scene with N = 40, a box 12 a wide, pre-shear and strain 0.05), so that
the compile is what is measured. Wall and CPU seconds of the run itself (the solver call, after
the imports) and of the whole process; ``compiled``: the outermost numba compilations of the
first run (numba's ``numba:compile`` events; a callee compiled inside its caller's is not
listed, so a warm cache lists none).

``--before REV`` (default: the commit before the continuum loop compiled each function once)
is checked out with ``git worktree add`` under /tmp; ``--after REV`` likewise (default: this
working tree). The trees alternate for every measurement.

    python benchmarks/cold_start.py [--before a70c7d05] [--after REV] [--only continuum]

Writes ``benchmarks/results/cold_start.json``.
"""

from __future__ import annotations

import argparse
import datetime
import json
import os
import platform
import subprocess
import sys
import tempfile
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
BEFORE = "a70c7d05"

LAWS = {
    "darcy-reynolds": [],
    "steady-state": ["closure.law=steady-state"],
    "gamma0-phi": ["closure.law=darcy-reynolds-phi", "closure.alpha=1"],
    "hindered": ["drag.law=hindered", "drag.n=3"],
}
PARTICLES = {
    "particles.count": 40,
    "particles.width_over_a": 12,
    "particles.preshear_strain": 0.05,
    "protocol.strain": 0.05,
    "protocol.first_record": 0.05,
    "protocol.record_profiles_at": [0, 0.05],
}

CHILD = """
import json, resource, sys, time
def cpu():
    r = resource.getrusage(resource.RUSAGE_SELF)
    return r.ru_utime + r.ru_stime
from numba.core import event
compiles = []
class Compiles(event.Listener):  # the outermost compilations (a callee's is inside its caller's)
    depth = 0
    def on_start(self, ev):
        self.depth += 1
    def on_end(self, ev):
        self.depth -= 1
        if self.depth == 0:
            compiles.append(ev.data["dispatcher"].py_func.__qualname__)
event.register("numba:compile", Compiles())
import granflow
from granflow.hooks import MemoryHook
kind, over = sys.argv[1], json.loads(sys.argv[2])
if kind == "continuum":
    from granflow.continuum.solver import ContinuumEngine
    sc = granflow.load_scene("dilation", over)
    go = lambda: ContinuumEngine(sc).run(MemoryHook())
else:
    from granflow.particles.solver import ParticleSolver, quick_scene
    sc = quick_scene(granflow.load_scene("particles-dilation")).with_overrides(over)
    go = lambda: ParticleSolver().run(sc, [MemoryHook()])
c0, t0 = cpu(), time.perf_counter()
go()
wall, used = time.perf_counter() - t0, cpu() - c0
first = list(compiles)
c1, t1 = cpu(), time.perf_counter()
go()
again_s, again_cpu = time.perf_counter() - t1, cpu() - c1
print(json.dumps({"run_s": wall, "run_cpu_s": used, "process_cpu_s": c1,
                  "second_run_s": again_s, "second_run_cpu_s": again_cpu, "compiled": first}))
"""


def tree(rev):
    """A checkout of ``rev`` (``git worktree add`` under /tmp), or this tree for None."""
    if rev is None:
        return ROOT
    sha = subprocess.run(
        ["git", "rev-parse", "--short", rev], cwd=ROOT, check=True, capture_output=True, text=True
    ).stdout.strip()
    path = Path(tempfile.gettempdir()) / f"granflow-cold-start-{sha}"
    if not path.exists():
        subprocess.run(
            ["git", "worktree", "add", "--detach", str(path), sha],
            cwd=ROOT,
            check=True,
            capture_output=True,
        )
    return path


def measure(root, cache, kind, over):
    """One fresh process of ``root``'s granflow on the numba cache ``cache``."""
    plugins = root / "plugins"
    paths = [root, plugins / "granflow-gamma0-phi/src", plugins / "granflow-hindered-drag/src"]
    env = dict(
        os.environ,
        PYTHONPATH=os.pathsep.join(map(str, paths)),
        PYTHONWARNINGS="ignore",
        NUMBA_CACHE_DIR=str(cache),
    )
    t0 = time.perf_counter()
    out = subprocess.run(
        [sys.executable, "-c", CHILD, kind, json.dumps(over)],
        env=env,
        capture_output=True,
        text=True,
        cwd=tempfile.gettempdir(),
    )
    wall = time.perf_counter() - t0
    if out.returncode:
        raise RuntimeError(f"{root} {kind} {over}: {out.stderr[-2000:]}")
    res = json.loads(out.stdout.strip().splitlines()[-1])
    res["process_s"] = wall
    return res


def write(path, args, res):
    result = {
        "benchmark": "cold_start",
        "date": datetime.datetime.now().isoformat(timespec="seconds"),
        "machine": {
            "platform": platform.platform(),
            "cpus": os.cpu_count(),
            "load_at_end": os.getloadavg(),
        },
        "before": args.before,
        "after": args.after or "working tree",
        "continuum_scene": "dilation",
        "particle_scene": {"scene": "particles-dilation", "quick": True, "overrides": PARTICLES},
        "seconds": "run_s / run_cpu_s: the solver call (compile + run); process_s: the whole "
        "process (interpreter, imports, run); process_cpu_s: CPU of the process to the end",
        "cases": res,
    }
    Path(path).parent.mkdir(parents=True, exist_ok=True)
    Path(path).write_text(json.dumps(result, indent=1) + "\n")


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--before", default=BEFORE)
    ap.add_argument("--after", default=None, help="a revision (default: this working tree)")
    ap.add_argument("--only", choices=("continuum", "particles"), default=None)
    ap.add_argument("--out", default=str(HERE / "results" / "cold_start.json"))
    args = ap.parse_args()
    trees = {"before": tree(args.before), "after": tree(args.after)}
    cases = []
    if args.only != "particles":
        cases += [("continuum", law, over) for law, over in LAWS.items()]
    if args.only != "continuum":
        cases += [("particles", "particles-dilation (tiny)", PARTICLES)]
    res: dict = {}
    flip = False
    with tempfile.TemporaryDirectory(prefix="cold-start-") as tmp:
        for kind, name, over in cases:
            for tag in list(trees)[:: -1 if flip else 1]:
                cache = Path(tmp) / f"{tag}-{name}"
                empty = measure(trees[tag], cache, kind, over)
                warm = measure(trees[tag], cache, kind, over)
                res.setdefault(name, {})[tag] = {"empty": empty, "warm": warm}
                write(args.out, args, res)
                print(f"{name:28s} {tag:6s} empty {empty['run_s']:7.2f} s "
                      f"({empty['run_cpu_s']:6.2f} CPU)  warm {warm['run_s']:6.2f} s "
                      f"({warm['run_cpu_s']:5.2f} CPU)", flush=True)  # fmt: skip
                flip = not flip
        if args.only != "particles":  # a new law on a cache holding the built-in DR run's code
            for tag in trees:
                cache = Path(tmp) / f"{tag}-new-law"
                measure(trees[tag], cache, "continuum", LAWS["darcy-reynolds"])
                for law in ("steady-state", "gamma0-phi", "hindered"):
                    r = measure(trees[tag], cache, "continuum", LAWS[law])
                    res[law][tag]["new_law"] = r
                    write(args.out, args, res)
                    print(f"{law:28s} {tag:6s} new law {r['run_s']:7.2f} s "
                          f"({r['run_cpu_s']:6.2f} CPU)", flush=True)  # fmt: skip

    cols = [
        ("empty", "run_s", "empty cache"),
        ("empty", "second_run_s", "second run"),
        ("warm", "run_s", "warm cache"),
        ("new_law", "run_s", "built-ins cached"),
    ]
    print("\nfirst run in a fresh process: CPU s (wall s) of the run, before -> after")
    print(f"{'case':26s}" + "".join(f"{c:>30s}" for *_, c in cols) + f"{'compiled':>12s}")
    for name, by in res.items():
        line = f"{name:26s}"
        for key, wall, _ in cols:
            cpu = wall.replace("_s", "_cpu_s")
            if key in by["after"]:
                b, a = by["before"][key], by["after"][key]
                cell = (f"{b[cpu]:.1f} ({b[wall]:.1f}) -> "
                        f"{a[cpu]:.1f} ({a[wall]:.1f})")  # fmt: skip
            else:
                cell = "-"
            line += f"{cell:>30s}"
        n = [len(by[t]["empty"].get("compiled", [])) for t in ("before", "after")]
        print(line + f"{n[0]:>6d} -> {n[1]:<3d}")
    write(args.out, args, res)
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
