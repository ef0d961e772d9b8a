"""``granflow sweep``: a parameter sweep (with realisations) into one sweep store.

Self-contained: :func:`add_parser` adds the ``sweep`` command to an argparse sub-parser group,
:func:`cmd_sweep` runs it and returns the exit status (0: every member complete; 3: some
failed, each named with its error; errors of the command line are
:class:`~granflow.errors.GranflowError`, exit 2; Ctrl-C exits 130 keeping what finished)::

    granflow sweep SCENE --vary KEY=V1,V2,... [--vary ...] [--set KEY=VALUE ...]
                   [--realizations N] [--scheduler ADDRESS|SCHEDULER_FILE] [--workers N]
                   [--transport store|client] -o SWEEP.zarr [--overwrite] [--quiet]

Without ``--scheduler`` the members run in ``--workers`` local processes (default: one per
CPU); with it, on that dask.distributed cluster. Without ``--vary`` the sweep has one point:
the realisations of one scene, run on those workers (``granflow run`` runs a scene's
realisations in threads of one process). Running the same command again resumes the
sweep: only members that are not complete run.
"""

from __future__ import annotations

import argparse
import math
import sys

from granflow.errors import GranflowError, SolverError


def add_parser(subparsers) -> argparse.ArgumentParser:
    """Add ``sweep`` to ``subparsers``."""
    s = subparsers.add_parser(
        "sweep",
        help="run a scene over a grid of keys (and realisations) into one sweep store",
        description=(
            "Run SCENE once per point of the grid of the --vary keys (and per realisation), "
            "in local processes or on a dask.distributed cluster, into one sweep store: a "
            "group per point and member, a manifest written as members end, and the combined "
            "result (granflow.open_sweep(SWEEP.zarr).to_dataset(): the swept keys as "
            "dimensions, means and standard errors over realisations). A failed member does "
            "not stop the others; running the same command again runs only the members that "
            "are not complete (a particle member continues from its last checkpoint)."
        ),
    )
    s.add_argument("scene", help="scene file or built-in name (granflow scenes)")
    s.add_argument(
        "--vary",
        action="append",
        default=[],
        metavar="SECTION.KEY=V1,V2,...",
        help=(
            "a swept key and its values (repeatable: the points are the grid of all; none: "
            "one point, the scene's realisations, e.g. on a cluster)"
        ),
    )
    s.add_argument(
        "--set",
        dest="overrides",
        action="append",
        default=[],
        metavar="SECTION.KEY=VALUE",
        help="override a key of the base scene (repeatable)",
    )
    s.add_argument(
        "--realizations",
        type=_count("--realizations"),
        metavar="N",
        help="realisations per point (sets particles.realizations; default: the scene's)",
    )
    s.add_argument(
        "--scheduler",
        metavar="ADDRESS|SCHEDULER_FILE",
        help="run on this dask.distributed cluster (tcp://host:8786 or a scheduler file; "
        "needs pip install 'granflow[dask]'); without it, local processes",
    )
    s.add_argument(
        "--workers",
        type=_count("--workers"),
        metavar="N",
        help="local worker processes without --scheduler (default: one per CPU; 1: in "
        "this process)",
    )
    s.add_argument(
        "--transport",
        choices=("store", "client"),
        default="store",
        help="store: members write into the store (a file system shared by all workers, "
        "the default); client: members come back through dask and this process writes them "
        "(no shared file system, no checkpoints)",
    )
    s.add_argument("-o", "--out", required=True, metavar="SWEEP.zarr", help="the sweep store")
    s.add_argument(
        "--overwrite", action="store_true", help="replace an existing store instead of resuming it"
    )
    s.add_argument("--quiet", action="store_true", help="no progress bar, no summary")
    return s


def _count(option: str):
    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(
                f"expected a whole number >= 1, got {text!r}"
            ) from None
        if value < 1:
            raise argparse.ArgumentTypeError(f"expected a whole number >= 1, got {value}")
        return value

    parse.__name__ = option
    return parse


def _fmt(x) -> str:
    if isinstance(x, float):
        return "-" if not math.isfinite(x) else f"{x:.4g}"
    return str(x)


def summary(result) -> str:
    """One line per point: its overrides, complete members / members, status, first error."""
    from granflow.cli import _table

    keys = list(result.axes) or sorted({k for ov in result.overrides for k in ov})
    per_point: dict[int, list[dict]] = {}
    for e in result.manifest:
        per_point.setdefault(int(e["point"]), []).append(e)
    rows = []
    for p in result.points:
        es = per_point.get(p.index, [])
        done = sum(1 for e in es if e.get("status") == "complete")
        secs = sum(float(e.get("seconds") or 0.0) for e in es)
        error = " ".join(p.error.split())
        rows.append(
            [str(p.index)]
            + [_fmt(p.overrides.get(k, "")) for k in keys]
            + [f"{done}/{len(es)}", p.status, f"{secs:.1f}", error[:70]]
        )
    return _table(rows, ["point", *keys, "members", "status", "seconds", "error"])


def cmd_sweep(args) -> int:
    from granflow.cli import _output
    from granflow.runs.ensemble import sweep
    from granflow.runs.sweep import parse_vary, product
    from granflow.scene import load_scene

    out = _output("-o", args.out, "the sweep store (a folder such as sweep.zarr)")
    axes = parse_vary(args.vary)
    if args.scheduler is not None and args.workers is not None:
        raise GranflowError(
            "--workers sets the local processes of a sweep without --scheduler; a dask "
            f"cluster has its own workers (got --workers {args.workers} with --scheduler)"
        )
    if args.transport == "client" and args.scheduler is None:
        raise GranflowError(
            "--transport client sends members back through dask: it needs --scheduler "
            "(local processes always share this machine's file system)"
        )
    scene = load_scene(args.scene, args.overrides)
    result = sweep(
        scene,
        product(axes),
        out,
        client=args.scheduler,
        workers=args.workers,
        realizations=args.realizations,
        transport=args.transport,
        progress=not args.quiet,
        overwrite=args.overwrite,
    )
    counts = result.counts()
    total = sum(counts.values())
    if not args.quiet:
        print(summary(result))
        print(
            f"granflow: wrote {out} ({counts['complete']} of {total} members complete); "
            "granflow.open_sweep(path).to_dataset() reads the combined result"
        )
    if counts["failed"]:
        first = result.failures()[0]
        raise SolverError(
            f"{counts['failed']} of {total} members failed (the others are kept; run the same "
            f"command again to retry them); first: point {first['point']} member "
            f"{first['member']}: {first['message']}"
        )
    if counts["complete"] < total:
        print(
            f"granflow: {total - counts['complete']} members did not finish: run the same "
            "command again to continue them",
            file=sys.stderr,
        )
        return 1
    return 0
