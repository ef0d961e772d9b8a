"""Start-up: the wall time of ``granflow run dilation`` against a bare numpy + scipy import.

Issue 13 asks for ``granflow run dilation`` within 1.5x the wall time of
``python -c "import numpy, scipy.integrate"`` (the solve itself is milliseconds: what a user
waits for is the start-up). This script times, as fresh processes interleaved in each round
(so a loaded machine slows both sides alike):

- ``baseline``: ``python -c "import numpy, scipy.integrate"``;
- ``run dilation``: the ``granflow`` console script, ``granflow run dilation -o TMP.zarr
  --overwrite --quiet`` (the whole command: imports, scene, solve, run store);
- ``import granflow``: ``python -c "import granflow"``;
- ``show dilation``: ``granflow show dilation`` (scene loading and pint, no solver);
- ``--version``: ``granflow --version`` (the console script's floor);
- ``deps floor``: ``python -c "import numpy, scipy.integrate, scipy.linalg, numba, zarr, pint,
  attrs"``, the libraries ``granflow run dilation`` cannot do without (numba for the
  continuum kernels, zarr for the store, pint for the scene's units): what granflow itself
  adds is ``run dilation`` minus this row (numba's CPU-target set-up on the first call of a
  cached kernel, the registry, the scene, the solve and the store writes).

The numba cache is **warm**: one untimed ``granflow run dilation`` comes first, so the
kernels are compiled and cached (``__pycache__`` beside the modules) and only loaded in the
timed runs; the files are in the OS page cache too. The ratio reported is the median over
rounds of each round's ratio to that round's baseline (and, beside it, the ratio of the
medians). Writes ``benchmarks/results/startup.json``.

    python benchmarks/startup.py [--repeats 9] [--out benchmarks/results/startup.json]
"""

from __future__ import annotations

import argparse
import datetime
import json
import os
import platform
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
TARGET = 1.5


def _console_script() -> list[str]:
    """The ``granflow`` script of this interpreter's environment (as a user runs it)."""
    script = Path(sys.executable).with_name("granflow")
    if script.exists():
        return [str(script)]
    found = shutil.which("granflow")
    if found:
        return [found]
    return [sys.executable, "-m", "granflow.cli"]  # pragma: no cover - no script installed


def commands(tmp: Path) -> dict[str, list[str]]:
    gf = _console_script()
    store = str(tmp / "dilation.zarr")
    return {
        "baseline": [sys.executable, "-c", "import numpy, scipy.integrate"],
        "run dilation": [*gf, "run", "dilation", "-o", store, "--overwrite", "--quiet"],
        "import granflow": [sys.executable, "-c", "import granflow"],
        "show dilation": [*gf, "show", "dilation"],
        "--version": [*gf, "--version"],
        "deps floor": [
            sys.executable,
            "-c",
            "import numpy, scipy.integrate, scipy.linalg, numba, zarr, pint, attrs",
        ],
    }


def wall(cmd: list[str], env: dict[str, str]) -> float:
    t0 = time.perf_counter()
    proc = subprocess.run(cmd, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    t = time.perf_counter() - t0
    if proc.returncode != 0:
        raise SystemExit(f"{' '.join(cmd)} failed:\n{proc.stderr.decode()[-2000:]}")
    return t


def git_commit() -> str:
    try:
        out = subprocess.run(
            ["git", "-C", str(HERE.parent), "rev-parse", "--short", "HEAD"],
            capture_output=True,
            text=True,
            check=True,
        )
        dirty = subprocess.run(
            ["git", "-C", str(HERE.parent), "status", "--porcelain", "--", "granflow"],
            capture_output=True,
            text=True,
        ).stdout.strip()
        return out.stdout.strip() + ("+changes" if dirty else "")
    except (OSError, subprocess.CalledProcessError):
        return "unknown"


def measure(repeats: int) -> dict:
    env = dict(os.environ, MPLBACKEND="Agg")
    with tempfile.TemporaryDirectory() as d:
        cmds = commands(Path(d))
        # warm-up (untimed): compiles or loads the numba kernels, fills the page cache
        for cmd in cmds.values():
            wall(cmd, env)
        times: dict[str, list[float]] = {name: [] for name in cmds}
        for _ in range(repeats):
            for name, cmd in cmds.items():
                times[name].append(wall(cmd, env))
    base = times["baseline"]
    rows = {}
    for name, ts in times.items():
        ratios = [t / b for t, b in zip(ts, base)]
        rows[name] = {
            "median_s": statistics.median(ts),
            "min_s": min(ts),
            "max_s": max(ts),
            "median_ratio": statistics.median(ratios),
            "ratio_of_medians": statistics.median(ts) / statistics.median(base),
            "times_s": ts,
        }
    return {"commands": {k: " ".join(v) for k, v in cmds.items()}, "rows": rows}


def table(rows: dict) -> str:
    head = f"{'command':<16} {'median s':>9} {'min s':>7} {'max s':>7} {'ratio':>6} {'ratio*':>7}"
    lines = [head, "-" * len(head)]
    for name, r in rows.items():
        lines.append(
            f"{name:<16} {r['median_s']:9.3f} {r['min_s']:7.3f} {r['max_s']:7.3f} "
            f"{r['median_ratio']:6.2f} {r['ratio_of_medians']:7.2f}"
        )
    lines.append(
        "ratio: median over rounds of (time / that round's baseline); ratio*: median time / "
        "median baseline"
    )
    return "\n".join(lines)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--repeats", type=int, default=9, help="interleaved rounds (default 9)")
    ap.add_argument("--out", type=Path, default=HERE / "results" / "startup.json")
    args = ap.parse_args(argv)
    load = list(os.getloadavg()) if hasattr(os, "getloadavg") else None
    result = measure(args.repeats)
    rows = result["rows"]
    print(table(rows))
    ratio = rows["run dilation"]["median_ratio"]
    verdict = "meets" if ratio <= TARGET else "misses"
    print(f"granflow run dilation: {ratio:.2f}x the baseline ({verdict} the {TARGET}x target)")
    doc = {
        "benchmark": "startup",
        "date": datetime.datetime.now().isoformat(timespec="seconds"),
        "commit": git_commit(),
        "python": platform.python_version(),
        "cpus": os.cpu_count(),
        "load_average_before": load,
        "repeats": args.repeats,
        "numba_cache": "warm (one untimed run of every command first)",
        "target_ratio": TARGET,
        "run_dilation_ratio": ratio,
        "meets_target": ratio <= TARGET,
        **result,
    }
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(doc, indent=1) + "\n")
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
