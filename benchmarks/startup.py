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

``--against REV`` adds the same commands for an earlier revision of granflow, side by side in
the same rounds (its tree exported with ``git archive`` to a scratch folder and put first on
``PYTHONPATH``, run as ``python -m granflow.cli``; the current tree is then timed that way
too, so both are started alike).

    python benchmarks/startup.py [--repeats 9] [--against REV] [--out .../startup.json]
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


def commands(tmp: Path, against: Path | None = None, rev: str = "") -> dict[str, Cmd]:
    gf = _console_script()
    store = str(tmp / "dilation.zarr")
    out: dict[str, Cmd] = {name: Cmd(argv) for name, argv in _current(gf, store).items()}
    if against is not None:
        module = [sys.executable, "-m", "granflow.cli"]
        run = ["run", "dilation", "-o", store, "--overwrite", "--quiet"]
        out["run dilation (python -m)"] = Cmd([*module, *run])
        env = {"PYTHONPATH": str(against)}
        out[f"run dilation @{rev}"] = Cmd([*module, *run], env)
        out[f"import granflow @{rev}"] = Cmd([sys.executable, "-c", "import granflow"], env)
    return out


class Cmd:
    """A command line and the environment variables it adds."""

    def __init__(self, argv: list[str], env: dict[str, str] | None = None):
        self.argv = argv
        self.env = env or {}

    def __str__(self) -> str:
        pre = " ".join(f"{k}={v}" for k, v in self.env.items())
        return (pre + " " if pre else "") + " ".join(self.argv)


def _current(gf: list[str], store: str) -> dict[str, list[str]]:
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


def wall(cmd: Cmd, env: dict[str, str], cwd: str) -> float:
    """The wall time of ``cmd``, started in ``cwd`` (a scratch folder: a source tree in the
    working folder would shadow the installed package, ``-c`` and ``-m`` put it first)."""
    t0 = time.perf_counter()
    proc = subprocess.run(
        cmd.argv,
        env={**env, **cmd.env},
        cwd=cwd,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
    )
    t = time.perf_counter() - t0
    if proc.returncode != 0:
        raise SystemExit(f"{cmd} failed:\n{proc.stderr.decode()[-2000:]}")
    return t


def export(rev: str, where: Path) -> Path:
    """The tree of ``rev`` (``git archive``) in ``where``; its ``granflow`` package is then
    importable with ``PYTHONPATH=where``."""
    archive = subprocess.run(
        ["git", "-C", str(HERE.parent), "archive", "--format=tar", rev, "granflow"],
        capture_output=True,
        check=True,
    ).stdout
    where.mkdir(parents=True, exist_ok=True)
    subprocess.run(["tar", "-x", "-C", str(where)], input=archive, check=True)
    return where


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


def measure(repeats: int, against: str | None = None) -> dict:
    env = dict(os.environ, MPLBACKEND="Agg")
    with tempfile.TemporaryDirectory() as d:
        tree = None
        if against:
            tree = export(against, Path(d) / "against")
        cmds = commands(Path(d), tree, against or "")
        # warm-up (untimed): compiles or loads the numba kernels, fills the page cache
        for cmd in cmds.values():
            wall(cmd, env, d)
        times: dict[str, list[float]] = {name: [] for name in cmds}
        for _ in range(repeats):
            for name, cmd in cmds.items():
                times[name].append(wall(cmd, env, d))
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
    return {"commands": {k: str(v).replace(d, "TMP") for k, v in cmds.items()}, "rows": rows}


def table(rows: dict) -> str:
    w = max(16, *(len(name) for name in rows))
    head = f"{'command':<{w}} {'median s':>9} {'min s':>7} {'max s':>7} {'ratio':>6} {'ratio*':>7}"
    lines = [head, "-" * len(head)]
    for name, r in rows.items():
        lines.append(
            f"{name:<{w}} {r['median_s']:9.3f} {r['min_s']:7.3f} {r['max_s']:7.3f} "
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
    ap.add_argument("--against", metavar="REV", help="also time this git revision, side by side")
    args = ap.parse_args(argv)
    load = list(os.getloadavg()) if hasattr(os, "getloadavg") else None
    result = measure(args.repeats, args.against)
    rows = result["rows"]
    print(table(rows))
    ratio = rows["run dilation"]["median_ratio"]
    verdict = "meets" if ratio <= TARGET else "misses"
    print(f"granflow run dilation: {ratio:.2f}x the baseline ({verdict} the {TARGET}x target)")
    if args.against:
        old = rows[f"run dilation @{args.against}"]["median_ratio"]
        new = rows["run dilation (python -m)"]["median_ratio"]
        print(f"python -m granflow.cli run dilation: {old:.2f}x at {args.against}, {new:.2f}x now")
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
        "against": args.against,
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
