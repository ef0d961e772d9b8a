"""``granflow calibrate``: the steady law and closure parameters from run stores.

Self-contained: :func:`add_parser` adds the ``calibrate`` command (sub-commands ``steady``
and ``gamma0``) to an argparse sub-parser group, :func:`cmd_calibrate` runs it and returns
the exit status; errors are :class:`~granflow.errors.GranflowError` (the ``granflow``
command prints their one line and exits 2).

    granflow calibrate steady INPUT... [--fix NAME=VALUE] [--from-strain S] [-o rheology.toml]
                                       [--json]
    granflow calibrate gamma0 RUN.zarr... [--closure LAW] [--fit NAME] [--fix NAME=VALUE]
                                          [--start NAME=VALUE] [--rheology rheology.toml]
                                          [--set SECTION.KEY=VALUE] [--compare LIST]
                                          [--min-strain S] [--max-strain S]
                                          [--group all|dilation|compaction] [-o closure.toml]
                                          [--json]

``-o`` writes a TOML file holding one ``[rheology]`` or ``[closure]`` table (the errors as
comments): ``granflow.load_scene(scene, tomllib.load(f))`` takes it as overrides (the table
replaces the scene's), and ``granflow calibrate gamma0 --rheology`` reads it.
``--json`` prints ``{"parameters", "errors", "chi2_per_dof", "n_points", ...}`` instead of
the table.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import tomllib
from pathlib import Path
from typing import Any

from granflow.errors import GranflowError


def add_parser(subparsers) -> argparse.ArgumentParser:
    """Add ``calibrate`` (with ``steady`` and ``gamma0``) to ``subparsers``."""
    c = subparsers.add_parser(
        "calibrate",
        help="fit the steady law or closure parameters to run stores",
        description=(
            "Fit the power-law rheology phi_SS(J), mu(J) to steady states (steady) or closure "
            "parameters such as gamma0 to step responses (gamma0), with errors, correlations "
            "and chi2/dof."
        ),
    )
    sub = c.add_subparsers(dest="calibrate_what", metavar="WHAT")
    sub.required = True

    def add_common(sp, out_help):
        sp.add_argument(
            "--fix",
            action="append",
            default=[],
            metavar="NAME=VALUE",
            help="keep a parameter at a value (repeatable)",
        )
        sp.add_argument("-o", "--out", metavar="FILE.toml", help=out_help)
        sp.add_argument(
            "--json", action="store_true", help="print the result as JSON instead of a table"
        )

    s = sub.add_parser(
        "steady",
        help="phi_SS(J) = phi_c - K J^beta and mu(J) from steady runs or a CSV table",
        description=(
            "Fit phi_c, K, beta, mu_c, mu_2, J_0 of the power-law rheology to steady states: "
            "run stores (the second half of the last stretch at constant J_ext; J = "
            "J_ext/(P_p/P_ext), mu = tau/P_p, the bulk phi from the central half of the "
            "profiles; errors from the Sokal correlation time) or CSV tables (columns J, phi, "
            "mu, optional J_err, phi_err, mu_err; J = eta_f gammadot / P_p)."
        ),
    )
    s.add_argument("inputs", nargs="+", metavar="INPUT", help="run store or .csv table")
    s.add_argument(
        "--from-strain",
        type=float,
        metavar="S",
        help="start of the steady window (strain since the step; default: the middle of "
        "the last stretch at constant J_ext)",
    )
    add_common(s, "write the fitted [rheology] table here")

    g = sub.add_parser(
        "gamma0",
        help="gamma0 (or any closure's parameters) from step responses",
        description=(
            "Fit closure parameters (default gamma0 of the Darcy-Reynolds closure) to the "
            "step responses of run stores, particle or continuum: each run's continuum twin "
            "(its own scene, H_i, kappa and J schedule) is run per trial and compared on "
            "P_p(0)/P_ext, H - H_i and the P_p(y) profiles; per run, per kind (dilations, "
            "compactions) and jointly."
        ),
    )
    g.add_argument("runs", nargs="+", metavar="RUN.zarr")
    g.add_argument("--closure", metavar="LAW", help="closure law (default: the run's scene's)")
    g.add_argument(
        "--fit",
        action="append",
        metavar="NAME",
        help="a closure parameter to fit (repeatable; default gamma0)",
    )
    g.add_argument(
        "--start",
        action="append",
        default=[],
        metavar="NAME=VALUE",
        help="starting value of a fitted parameter (default: the run's scene's)",
    )
    g.add_argument(
        "--rheology",
        metavar="rheology.toml",
        help="a [rheology] table (granflow calibrate steady -o) for the twins",
    )
    g.add_argument(
        "--set",
        dest="overrides",
        action="append",
        default=[],
        metavar="SECTION.KEY=VALUE",
        help="override a key of every twin's scene (repeatable), e.g. engine.cells=100",
    )
    g.add_argument(
        "--compare",
        default="bottom,height,profiles",
        metavar="LIST",
        help="what to compare: bottom (P_p(0)/P_ext), height (H - H_i), profiles (P_p(y))",
    )
    g.add_argument(
        "--min-strain",
        type=float,
        default=0.01,
        metavar="S",
        help="first strain compared (default 0.01: earlier values depend on the stiffness)",
    )
    g.add_argument(
        "--max-strain", type=float, metavar="S", help="last strain compared (shortens twins)"
    )
    g.add_argument(
        "--group",
        choices=("all", "dilation", "compaction"),
        default="all",
        help="which joint fit goes to -o and the top of --json (default all)",
    )
    add_common(g, "write the fitted [closure] table here")
    return c


def cmd_calibrate(args) -> int:
    """Run ``granflow calibrate steady|gamma0``; returns the exit status."""
    if args.calibrate_what == "steady":
        return _steady(args)
    if args.calibrate_what == "gamma0":
        return _gamma0(args)
    raise GranflowError(  # pragma: no cover - argparse refuses other choices
        f"calibrate: expected steady or gamma0, got {args.calibrate_what!r}"
    )


# ----------------------------------------------------------------------------- steady


def _steady(args) -> int:
    from granflow.study import calibrate as cal

    fix = cal.parse_fix(args.fix)
    points = cal.steady_points(args.inputs, args.from_strain)
    result = cal.fit_steady(points, fix)
    table = cal.rheology_table(result) if args.out else None
    if args.out:
        _write_toml(args.out, "rheology", table, result, "granflow calibrate steady")
    if args.json:
        out = result.to_json()
        out["rheology"] = cal.rheology_table(result) if table is None else table
        out["points"] = [_point_json(p) for p in points]
        _print_json(out)
        return 0
    lines = [
        f"granflow calibrate steady: power-law rheology from {len(points)} points "
        f"(phi: {result.blocks.get('phi', (0, 0))[1]}, mu: {result.blocks.get('mu', (0, 0))[1]})",
        "",
        *_point_table(points),
        "",
        *_result_table(result),
    ]
    if args.out:
        lines += ["", f"wrote [rheology] to {args.out}"]
    print("\n".join(lines))
    return 0


def _point_json(p) -> dict[str, Any]:
    def num(x):
        return float(x) if math.isfinite(x) else None

    return {
        "J": num(p.J),
        "J_err": num(p.J_err),
        "phi": num(p.phi),
        "phi_err": num(p.phi_err),
        "mu": num(p.mu),
        "mu_err": num(p.mu_err),
        "source": p.source,
        "notes": list(p.notes),
    }


def _fmt(x: float, spec: str = ".6g") -> str:
    return format(x, spec) if math.isfinite(x) else "-"


def _point_table(points) -> list[str]:
    head = f"  {'J':>11} {'J_err':>9} {'phi':>9} {'phi_err':>9} {'mu':>9} {'mu_err':>9}  source"
    rows = [head]
    for p in points:
        rows.append(
            f"  {_fmt(p.J, '.5g'):>11} {_fmt(p.J_err, '.2g'):>9} {_fmt(p.phi, '.5g'):>9} "
            f"{_fmt(p.phi_err, '.2g'):>9} {_fmt(p.mu, '.5g'):>9} {_fmt(p.mu_err, '.2g'):>9}  "
            f"{p.source}" + (f" [{'; '.join(p.notes)}]" if p.notes else "")
        )
    return rows


def _result_table(result) -> list[str]:
    rows = [f"  {'parameter':<10} {'value':>13} {'error':>11}"]
    for k, v in result.parameters.items():
        err = "(fixed)" if k in result.fixed else _fmt(result.errors[k], ".3g")
        rows.append(f"  {k:<10} {_fmt(v, '.7g'):>13} {err:>11}")
    rows.append(
        f"  chi2/dof = {_fmt(result.chi2_per_dof, '.4g')} (chi2 {result.chi2:.4g}, dof "
        f"{result.dof}, {result.n_points} points); errors x {result.error_scale:.3g}"
    )
    free = list(result.free)
    if len(free) > 1:
        rows.append("  correlation:")
        rows.append("  " + " " * 10 + "".join(f"{k:>8}" for k in free))
        for i, k in enumerate(free):
            rows.append(f"  {k:<10}" + "".join(f"{c:>8.3f}" for c in result.correlation[i]))
    rows += [f"  note: {n}" for n in result.notes]
    return rows


# ----------------------------------------------------------------------------- gamma0


def read_law_table(path, kind: str) -> dict[str, Any]:
    """The ``[rheology]`` or ``[closure]`` table of a TOML file (what ``-o`` writes), checked
    by building the law; a one-line :class:`GranflowError` naming ``--<kind>`` otherwise."""
    p = Path(path)
    try:
        table = tomllib.loads(p.read_text(encoding="utf-8"))
    except OSError as exc:
        raise GranflowError(f"--{kind} {str(p)!r}: cannot be read: {exc}") from None
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
        raise GranflowError(f"--{kind} {str(p)!r}: invalid TOML: {exc}") from None
    law = table.get(kind, table if "law" in table else None)
    if not isinstance(law, dict):
        raise GranflowError(
            f"--{kind} {str(p)!r}: expected a [{kind}] table, found {', '.join(table) or 'nothing'}"
        )
    from granflow import registry

    registry.build(kind, dict(law), kind)
    return dict(law)


def _gamma0(args) -> int:
    from granflow.study import calibrate as cal

    fix = cal.parse_fix(args.fix)
    start = cal.parse_fix(args.start)
    rheology = read_law_table(args.rheology, "rheology") if args.rheology else None
    quantities = tuple(q.strip() for q in str(args.compare).split(",") if q.strip())
    result = cal.calibrate_closure(
        args.runs,
        law=args.closure,
        fit=args.fit,
        fix=fix,
        start=start,
        rheology=rheology,
        overrides=args.overrides,
        quantities=quantities,
        min_strain=args.min_strain,
        max_strain=args.max_strain,
    )
    chosen = result.pick(args.group)
    table = result.closure_table(args.group)
    if args.out:
        _write_toml(args.out, "closure", table, chosen, "granflow calibrate gamma0")
    if args.json:
        _print_json(result.to_json(args.group))
        return 0
    names = list(result.joint.free)
    lines = [
        f"granflow calibrate gamma0: closure {result.law!r}, {', '.join(names)} from "
        f"{len(result.data)} runs (compared: {', '.join(result.data[0].quantities)})",
        "",
        f"  {'run':<34} {'kind':<11} {'H_i':>7} "
        + "".join(f"{k:>12} {'error':>9}" for k in names)
        + f" {'chi2/dof':>9} {'points':>7}",
    ]

    def row(label, kind, H, fit):
        vals = "".join(f"{_fmt(fit.parameters[k], '.5g'):>12} {_fmt(fit.errors[k], '.2g'):>9}"
                       for k in names)  # fmt: skip
        return (
            f"  {label:<34} {kind:<11} {H:>7} {vals} {_fmt(fit.chi2_per_dof, '.3g'):>9} "
            f"{fit.n_points:>7}"
        )

    for d, fit in zip(result.data, result.runs):
        label = d.name if len(d.name) <= 34 else "..." + d.name[-31:]
        lines.append(row(label, d.kind, f"{d.H_i:.4g}", fit))
    for kind, fit in result.groups.items():
        n = sum(1 for d in result.data if d.kind == kind)
        if n > 1:
            lines.append(row(f"joint: {n} {kind}s", kind, "", fit))
    if len(result.groups) > 1:
        lines.append(row(f"joint: all {len(result.data)}", "all", "", result.joint))
    lines.append("")
    for d in result.data:
        lines.append(f"  {d.name}: H_i from {d.source}; errors: {d.errors_from}")
    lines += [f"  note: {n}" for n in chosen.notes]
    if args.out:
        lines += ["", f"wrote [closure] ({args.group}) to {args.out}"]
    print("\n".join(lines))
    return 0


# ----------------------------------------------------------------------------- output


def _print_json(obj) -> None:
    json.dump(obj, sys.stdout, indent=2, allow_nan=False)
    sys.stdout.write("\n")


def _write_toml(path, section: str, table: dict[str, Any], result, what: str) -> None:
    """One ``[section]`` table, the fit's errors and chi2/dof as comments."""
    from granflow import tomlwrite

    head = [f"# {what}: chi2/dof = {_fmt(result.chi2_per_dof, '.4g')}, "
            f"{result.n_points} points, errors x {result.error_scale:.3g}"]  # fmt: skip
    for k in result.parameters:
        err = "fixed" if k in result.fixed else f"+- {_fmt(result.errors[k], '.3g')}"
        head.append(f"#   {k} = {_fmt(result.parameters[k], '.7g')} {err}")
    text = "\n".join(head) + "\n" + tomlwrite.dumps({section: table})
    try:
        Path(path).write_text(text, encoding="utf-8")
    except OSError as exc:
        raise GranflowError(f"-o {str(path)!r}: cannot be written: {exc}") from None


__all__ = ["add_parser", "cmd_calibrate"]
