"""The ``granflow`` command line: ``run``, ``plot``, ``scenes``, ``show``, ``info``, ``plugins``,
``calibrate``, ``compare``.

Every :class:`~granflow.errors.GranflowError` (bad scene, unknown key, wrong units, missing
file, solver failure) prints one line ``granflow: error: <message>`` on stderr and exits with
its ``exit_code`` (2 for input errors, 3 for solver failures); Ctrl-C exits with 130 and leaves
the run store ``interrupted``.
"""

from __future__ import annotations

import argparse
import math
import sys
from collections.abc import Sequence
from pathlib import Path

from granflow.errors import GranflowError

DEMO_SCENE = "dilation"
DEMO_CLOSURES = ("darcy-reynolds", "steady-state")
DEMO_OUT = "granflow-demo"


class _Version(argparse.Action):
    """``--version``: granflow's version, read (from its distribution's metadata) only when
    asked for, not on every command's start."""

    def __init__(self, option_strings, dest=argparse.SUPPRESS, default=argparse.SUPPRESS, **kw):
        super().__init__(option_strings, dest=dest, default=default, nargs=0, **kw)

    def __call__(self, parser, namespace, values, option_string=None):
        from granflow import __version__

        print(f"granflow {__version__}")
        parser.exit()


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="granflow",
        description="Transient flows of dense granular suspensions (continuum and particles).",
    )
    p.add_argument("--version", action=_Version, help="print granflow's version and exit")
    sub = p.add_subparsers(dest="command", metavar="COMMAND")
    sub.required = True

    def add_set(sp):
        sp.add_argument(
            "--set",
            dest="overrides",
            action="append",
            default=[],
            metavar="SECTION.KEY=VALUE",
            help="override a scene key (repeatable), e.g. --set protocol.J_final=0.05",
        )

    r = sub.add_parser(
        "run",
        help="run a scene (no scene: the demo, both closures side by side)",
        description=(
            "Run SCENE (a TOML file or a built-in name) into one run store. Without SCENE, "
            f"the demo: the '{DEMO_SCENE}' scene once per closure ({', '.join(DEMO_CLOSURES)}), "
            f"two run stores and a comparison figure in one folder (default {DEMO_OUT}/)."
        ),
    )
    r.add_argument("scene", nargs="?", help="scene file or built-in name (granflow scenes)")
    r.add_argument(
        "-o",
        "--out",
        help="run store to write (default <scene-name>.zarr; for the demo: its folder)",
    )
    add_set(r)
    r.add_argument("--quiet", action="store_true", help="no progress bar, no summary")
    r.add_argument("--overwrite", action="store_true", help="replace existing run stores")
    r.add_argument(
        "--resume", metavar="OUT.zarr", help="continue a killed run from its last checkpoint"
    )
    r.add_argument("--quick", action="store_true", help="a reduced size (engines that have one)")
    r.add_argument(
        "--from",
        dest="start_from",
        action="append",
        default=[],
        metavar="RUN.zarr[:STRAIN]",
        help=(
            "branch a particle run from a state kept by another run (at the step, or STRAIN "
            "relative to it, negative in the pre-shear); repeat it once per realisation; "
            "recorded in the scene as particles.start_from"
        ),
    )

    pl = sub.add_parser("plot", help="figures from one or several run stores")
    pl.add_argument("runs", nargs="+", metavar="RUN.zarr")
    pl.add_argument("-o", "--out", metavar="FIG.png", help="figure file (default RUN.png)")
    from granflow.plot_particles import add_arguments as add_particle_options

    add_particle_options(pl)  # --particles S, --color-by, --movie, --member

    sub.add_parser("scenes", help="list the built-in scenes")

    sh = sub.add_parser(
        "show",
        help="print a resolved scene (or a run store's) as TOML, or the scene reference",
        description=(
            "Print SCENE resolved (defaults filled, laws built) as TOML that loads again; "
            "SCENE may be a run store (RUN.zarr): its stored scene, as the run ran it. "
            "--doc KEY prints the reference of a scene key or section instead (--doc alone: "
            "all of it), --schema a JSON Schema of scenes; both are generated from the "
            "validators and include the installed plugins' laws."
        ),
    )
    sh.add_argument("scene", nargs="?", help="scene file, built-in name or run store")
    add_set(sh)
    sh.add_argument(
        "--doc",
        nargs="?",
        const="",
        metavar="KEY",
        help="the reference of a key (protocol.J_final), a section (closure) or all keys",
    )
    sh.add_argument("--schema", action="store_true", help="a JSON Schema of scenes")

    info = sub.add_parser(
        "info",
        help="status, progress, records and timings of a run store (also while it runs)",
    )
    info.add_argument("store", metavar="RUN.zarr", help="a run store")

    sub.add_parser("plugins", help="list the registered laws and solvers")

    from granflow.study.cli import add_parser as add_calibrate

    add_calibrate(sub)

    from granflow.runs.sweep_cli import add_parser as add_sweep

    add_sweep(sub)

    from granflow.export import add_parser as add_export

    add_export(sub)

    c = sub.add_parser(
        "compare",
        help="a particle scene against both continuum models, started from its own state",
        description=(
            "Run the particle scene SCENE (its realisations), then the Darcy-Reynolds and "
            "steady-state continuum models on its continuum twin (the particles' layer height "
            "and top-wall resistance at the step, the same J schedule): one run store per "
            "engine and closure in DIR, the figure compare.png and the table compare.json."
        ),
    )
    c.add_argument("scene", help="a particle scene (file or built-in name)")
    c.add_argument("-o", "--out", required=True, metavar="DIR", help="output folder")
    add_set(c)
    c.add_argument("--quick", action="store_true", help="the particle engine's reduced size")
    c.add_argument("--rheology", metavar="rheology.toml", help="a calibrated [rheology] table")
    c.add_argument("--closure", metavar="closure.toml", help="a calibrated [closure] table")
    c.add_argument("--overwrite", action="store_true", help="replace the stores in DIR")
    c.add_argument("--quiet", action="store_true", help="no progress bar, no table")
    return p


# ----------------------------------------------------------------------------- helpers


def _table(rows: list[list[str]], header: list[str]) -> str:
    widths = [max(len(str(x)) for x in col) for col in zip(header, *rows)]
    lines = ["  ".join(str(h).ljust(w) for h, w in zip(header, widths))]
    lines.append("  ".join("-" * w for w in widths))
    for row in rows:
        lines.append("  ".join(str(x).ljust(w) for x, w in zip(row, widths)))
    return "\n".join(line.rstrip() for line in lines)


def _fmt(x: float, spec: str = ".4g") -> str:
    return "-" if x is None or not math.isfinite(x) else format(x, spec)


def summary(runs) -> str:
    """The summary table of runs: H_i, H_f, P_p(0)/P_ext at strain 0 and 0.01, the largest
    Pp_mean/P_ext and the solver time."""
    import numpy as np

    header = [
        "run",
        "status",
        "H_i/a",
        "H_f/a",
        "Pp(0)/Pext@0",
        "Pp(0)/Pext@0.01",
        "max Pp_mean/Pext",
        "solver s",
    ]
    rows = []
    for run in runs:
        s = run.series
        H = s.get("H_over_a", np.array([]))
        pm = s.get("Pp_mean_over_Pext", np.array([]))
        finite = pm[np.isfinite(pm)] if pm.size else pm
        rows.append(
            [
                run.label,
                run.status,
                _fmt(float(H[0]) if H.size else math.nan),
                _fmt(float(H[-1]) if H.size else math.nan),
                _fmt(run.at_strain("Pp_bottom_over_Pext", 0.0)),
                _fmt(run.at_strain("Pp_bottom_over_Pext", 0.01)),
                _fmt(float(finite.max()) if finite.size else math.nan),
                _fmt(float(run.attrs.get("solver_seconds", math.nan)), ".3f"),
            ]
        )
    return _table(rows, header)


def _scene_name(scene: str) -> str:
    return Path(scene).stem if scene.endswith(".toml") else Path(scene).name


def _output(option: str, value: str | None, what: str) -> Path | None:
    """The path given to ``option`` (None if not given), refused when it cannot be one: an
    empty string (which would silently mean the current folder or the default), or something
    that is neither a folder nor a regular file (``/dev/null``, a pipe, a socket)."""
    if value is None:
        return None
    if not value.strip():
        raise GranflowError(f"{option} {value!r}: expected a path for {what}, got an empty name")
    from granflow.scenetable import file_kind

    kind = file_kind(value)
    if kind and kind not in ("a directory", "a regular file"):
        raise GranflowError(f"{option} {value!r} is {kind}: expected a path for {what}")
    return Path(value)


# ----------------------------------------------------------------------------- commands


def cmd_run(args) -> int:
    from granflow.runs.run import run
    from granflow.scene import load_scene

    progress = not args.quiet
    _output("--resume", args.resume, "the run store to resume")
    if args.resume is not None:
        if args.overrides or args.scene:
            raise GranflowError(
                "--resume takes the scene from the run store: give no SCENE and no --set"
            )
        result = run(None, args.resume, resume=True, quick=args.quick, progress=progress)
        if not args.quiet:
            print(summary([result]))
            print(f"granflow: resumed and wrote {args.resume}")
        return 0
    if args.scene is None:
        return _demo(args)
    out = _output("-o", args.out, "the run store (a folder such as out.zarr)")
    overrides = list(args.overrides)
    if args.start_from:
        import json

        specs = args.start_from
        value = json.dumps(specs[0] if len(specs) == 1 else specs)  # a TOML string or array
        overrides.append(f"particles.start_from={value}")
        if len(specs) > 1 and not any(o.startswith("particles.realizations") for o in overrides):
            overrides.append(f"particles.realizations={len(specs)}")
    scene = load_scene(args.scene, overrides)
    if args.start_from and scene.particles is None:
        raise GranflowError(
            f"--from branches a particle run: scene {args.scene!r} has no [particles] section"
        )
    if out is None:
        out = Path(f"{_scene_name(args.scene)}.zarr")
    result = run(scene, out, overwrite=args.overwrite, quick=args.quick, progress=progress)
    if not args.quiet:
        print(summary([result]))
        print(f"granflow: wrote {out}")
    return 0


def _demo(args) -> int:
    from granflow.plot import plot_runs
    from granflow.runs.run import run
    from granflow.scene import load_scene

    if any(o.split("=", 1)[0].strip().startswith("closure") for o in args.overrides):
        raise GranflowError(
            "the demo runs both closures: --set closure.* is not allowed here "
            "(run a scene instead: granflow run dilation --set closure.law=...)"
        )
    folder = _output("-o", args.out, "the demo's folder") or Path(DEMO_OUT)
    if folder.exists() and not folder.is_dir():
        raise GranflowError(f"demo output {str(folder)!r} exists and is not a folder")
    stores = [folder / f"{DEMO_SCENE}-{law}.zarr" for law in DEMO_CLOSURES]
    # the demo replaces its own run stores (so its command can be run again); anything else
    # already at those paths is refused
    from granflow.runs.store import is_store

    for store in stores:
        if store.exists() and not is_store(store):
            raise GranflowError(f"{str(store)!r} exists and is not a run store: use another -o")
    scenes = [
        load_scene(DEMO_SCENE, [*args.overrides, f"closure.law={law}"])
        if law != "darcy-reynolds"
        else load_scene(DEMO_SCENE, args.overrides)
        for law in DEMO_CLOSURES
    ]
    folder.mkdir(parents=True, exist_ok=True)
    runs = []
    for scene, store in zip(scenes, stores):
        if not args.quiet:
            print(f"granflow: running {DEMO_SCENE} with the {scene.closure.name} closure")
        runs.append(run(scene, store, overwrite=True, quick=args.quick, progress=not args.quiet))
    fig_path = folder / f"{DEMO_SCENE}.png"
    plot_runs(runs, fig_path)
    if not args.quiet:
        print(summary(runs))
        print(f"granflow: wrote {', '.join(str(s) for s in stores)} and {fig_path}")
    return 0


def cmd_plot(args) -> int:
    if args.particles is not None or args.movie is not None:
        from granflow.plot_particles import cmd_particles

        return cmd_particles(args)
    from granflow.plot import plot_runs
    from granflow.runs.store import open_run

    out = _output("-o", args.out, "the figure file (such as fig.png)")
    runs = [open_run(p) for p in args.runs]
    if out is None:
        out = Path(args.runs[0].rstrip("/")).with_suffix(".png")
    if out.is_dir():
        out = out / (Path(args.runs[0].rstrip("/")).stem + ".png")
    if not out.suffix:
        out = out.with_suffix(".png")
    formats = ("png", "pdf", "svg", "jpg", "jpeg", "eps", "ps", "tif", "tiff", "webp")
    if out.suffix.lower().lstrip(".") not in formats:
        raise GranflowError(
            f"-o {str(out)!r}: expected a figure file ending in .{', .'.join(formats)}"
        )
    plot_runs(runs, out)
    print(f"granflow: wrote {out}")
    return 0


def cmd_scenes(args) -> int:
    from granflow.scenetable import builtin_scenes, read_scene_table

    rows = []
    for name in sorted(builtin_scenes()):
        table, _ = read_scene_table(name)
        rows.append([name, str(table.get("title", ""))])
    print(_table(rows, ["scene", "title"]))
    return 0


def cmd_show(args) -> int:
    if args.doc is not None or args.schema:
        if args.scene is not None or args.overrides or (args.doc is not None and args.schema):
            raise GranflowError(
                "show --doc KEY and show --schema describe every scene: give no SCENE, no "
                "--set, and one of the two"
            )
        from granflow import scenedoc

        if args.schema:
            import json

            sys.stdout.write(json.dumps(scenedoc.json_schema(), indent=1) + "\n")
        else:
            sys.stdout.write(scenedoc.describe(args.doc) + "\n")
        return 0
    if args.scene is None:
        raise GranflowError(
            "show: give a SCENE (a TOML file or a built-in name), --doc or --schema"
        )
    from granflow.scene import load_scene
    from granflow.tomlwrite import dumps

    stored = _stored_run(args.scene)
    if stored is not None:
        head = (
            f"# the scene of run store {args.scene} ({stored.label}, {stored.status}; "
            f"{stored.attrs.get('scene_digest', 'no digest')})\n"
        )
        if not args.overrides:  # as stored: what the run ran
            sys.stdout.write(head + dumps(stored.scene))
            return 0
        scene = load_scene(stored.scene, args.overrides, source_name=str(args.scene))
        sys.stdout.write(head + "# with " + " ".join(args.overrides) + "\n")
        sys.stdout.write(dumps(scene.to_dict()))
        return 0
    scene = load_scene(args.scene, args.overrides)
    sys.stdout.write(dumps(scene.to_dict()))
    return 0


def _stored_run(name: str):
    """The run stored at ``name`` when it is a run store (None for a scene file or name)."""
    from granflow.runs.store import is_store, open_run

    if not is_store(name):
        return None
    return open_run(name)


def cmd_info(args) -> int:
    from granflow.runs.store import open_run, summary_rows

    r = open_run(args.store)
    rows = summary_rows(r)
    width = max(len(k) for k, _ in rows)
    lines = [f"{args.store}"] + [f"  {k:<{width}}  {v}" for k, v in rows]
    ck = r.checkpoint()
    if ck is not None:
        lines.append(f"  {'checkpoint':<{width}}  at record {ck.get('n_records', '?')}")
    snaps = r.snapshot_strains
    if snaps:
        lines.append(
            f"  {'snapshots':<{width}}  {len(snaps)} (strain {snaps[0]:.4g} .. {snaps[-1]:.4g})"
        )
    sys.stdout.write("\n".join(lines) + "\n")
    return 0


def cmd_plugins(args) -> int:
    from granflow import registry

    rows = []
    for kind, group in registry.GROUPS.items():
        for name, entry in sorted(registry.available(kind).items()):
            try:
                problem = registry.kind_problem(kind, entry.load())
                state = f"broken: {problem}" if problem else "ok"
            except Exception as exc:
                state = f"broken: {type(exc).__name__}: {exc}"
            rows.append([group, name, entry.distribution, entry.version, state])
        for entry in registry.shadowed(kind):
            winner = registry.available(kind)[entry.name].distribution
            rows.append(
                [
                    group,
                    entry.name,
                    entry.distribution,
                    entry.version,
                    f"shadowed by {winner} (not used)",
                ]
            )
    print(_table(rows, ["group", "name", "distribution", "version", "status"]))
    return 0


def cmd_compare(args) -> int:
    from granflow.scene import load_scene
    from granflow.study.cli import read_law_table
    from granflow.study.compare import compare, format_table

    out = _output("-o", args.out, "the comparison's folder")
    scene = load_scene(args.scene, args.overrides)
    result = compare(
        scene,
        out,
        quick=args.quick,
        rheology=read_law_table(args.rheology, "rheology") if args.rheology else None,
        closure=read_law_table(args.closure, "closure") if args.closure else None,
        overwrite=args.overwrite,
        progress=not args.quiet,
    )
    if not args.quiet:
        print(format_table(result.table))
        print(f"granflow: continuum twins from {result.twin_source}")
        print(f"granflow: wrote {', '.join(str(p) for p in result.stores.values())}")
        print(f"granflow: figure {result.figure}")
    return 0


def _cmd_sweep(args) -> int:
    from granflow.runs.sweep_cli import cmd_sweep

    return cmd_sweep(args)


def _cmd_export(args) -> int:
    from granflow.export import cmd_export

    return cmd_export(args)


def _cmd_calibrate(args) -> int:
    from granflow.study.cli import cmd_calibrate

    return cmd_calibrate(args)


COMMANDS = {
    "run": cmd_run,
    "plot": cmd_plot,
    "scenes": cmd_scenes,
    "show": cmd_show,
    "info": cmd_info,
    "plugins": cmd_plugins,
    "calibrate": _cmd_calibrate,
    "compare": cmd_compare,
    "sweep": _cmd_sweep,
    "export": _cmd_export,
}


class Terminated(KeyboardInterrupt):
    """SIGTERM (``kill``, ``timeout``, batch schedulers): handled like Ctrl-C, so the run store
    is finished as ``interrupted`` with everything recorded so far."""


def _on_sigterm(signum, frame):
    raise Terminated("terminated (SIGTERM)")


def _one_line_warning(message, category, filename, lineno, file=None, line=None):
    """Warnings (a plugin skipped, a name registered twice) as one ``granflow: warning:``
    line on stderr, not the two-line source excerpt."""
    text = " ".join(str(message).split())
    text = text.removeprefix("granflow: ")
    try:
        print(f"granflow: warning: {text}", file=sys.stderr if file is None else file)
    except (OSError, ValueError):  # pragma: no cover - stderr closed
        pass


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``granflow`` console script; returns the exit status.

    From the first line of ``import granflow`` until here, Ctrl-C exits 130 with one line
    (see :mod:`granflow`); here the usual :exc:`KeyboardInterrupt` takes over, so that a run
    interrupted later finishes its store as ``interrupted``.
    """
    import signal
    import threading
    import warnings

    import granflow

    previous = None
    try:
        if threading.current_thread() is threading.main_thread():
            if signal.getsignal(signal.SIGINT) is granflow._interrupted_while_importing:
                signal.signal(signal.SIGINT, signal.default_int_handler)
            previous = signal.signal(signal.SIGTERM, _on_sigterm)
        with warnings.catch_warnings():
            warnings.showwarning = _one_line_warning
            args = _parser().parse_args(argv)
            return COMMANDS[args.command](args)
    except Terminated:
        print("granflow: terminated (SIGTERM)", file=sys.stderr)
        return 143
    except GranflowError as exc:
        msg = " ".join(str(exc).split())  # one line
        print(f"granflow: error: {msg}", file=sys.stderr)
        return int(getattr(exc, "exit_code", 2) or 2)
    except KeyboardInterrupt:
        print("granflow: interrupted", file=sys.stderr)
        return 130
    except OSError as exc:  # a file that cannot be read or written (permissions, disk full)
        if isinstance(exc, BrokenPipeError):  # `granflow show ... | head`
            return 0
        print(f"granflow: error: {' '.join(str(exc).split())}", file=sys.stderr)
        return 2
    finally:
        if previous is not None:
            signal.signal(signal.SIGTERM, previous)


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
